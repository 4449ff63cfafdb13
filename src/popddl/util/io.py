"""File output that is never left half-written: write a temporary file, then rename."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates the file private (0600); give it the permissions an ordinary
        # open() would, so results can be read by others as usual.
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, data, *, indent: int = 2) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=indent, sort_keys=False) + "\n")


def read_json(path: str | os.PathLike, code: str, what: str):
    """Parse a JSON file the user named; any problem is a located ``PopddlError``.

    ``code`` is the caller's diagnostic code and ``what`` names the file's role
    ("scene", "prior") in the message.
    """
    from popddl.diagnostics import Diagnostic, PopddlError

    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        message = f"{what} file not found"
    except IsADirectoryError:
        message = f"{what} path is a directory, not a file"
    except UnicodeDecodeError as exc:
        message = f"{what} file is not UTF-8 text (byte {exc.start})"
    except json.JSONDecodeError as exc:
        raise PopddlError(Diagnostic("error", code, f"{what} is not valid JSON: {exc.msg}",
                                     file=str(path), line=exc.lineno, column=exc.colno)) from None
    except RecursionError:  # the json module recurses once per nesting level
        message = f"{what} file is nested too deeply to read"
    except ValueError as exc:  # e.g. an integer literal of more than 4300 digits
        message = f"{what} file cannot be read: {exc}"
    except OSError as exc:
        message = f"cannot read the {what} file: {exc.strerror or exc}"
    raise PopddlError(Diagnostic("error", code, message, file=str(path)))
