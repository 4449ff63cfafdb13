"""``learn --extend``: which demonstrations a run has already learned from (by content).

A run records the content hash of every episode it learned from in
``RUN_DIR/episodes_seen.json`` (the episode's annotations without its name, canonical JSON,
SHA-256), together with those of the run it extended. Extending a run with an episode it
has already seen would count that demonstration twice; :func:`check_extend` refuses it with
an error naming each repeated episode.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError

SEEN = "episodes_seen.json"


def episode_hashes(dataset_dir: str | Path) -> dict[str, str]:
    """Content hash -> episode file, for every episode of the dataset."""
    from popddl.dataset import load_dataset

    data = load_dataset(dataset_dir)
    out: dict[str, str] = {}
    for record, path in zip(data.episodes, data.paths, strict=True):
        body = record.model_dump(mode="json", exclude={"episode_name"})
        digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
        out.setdefault(digest, str(path))
    return out


def seen_by(run_dir: str | Path) -> dict[str, str] | None:
    """The hashes a run learned from, or None for a run written before they were kept."""
    path = Path(run_dir) / SEEN
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return {str(k): str(v) for k, v in data["episodes"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise PopddlError(Diagnostic(
            "error", "L090", "cannot read the run's record of its episodes", file=str(path),
            expected='{"episodes": {"<sha256>": "<episode file>", ...}}')) from None


def check_extend(dataset_dir: str | Path, source_run: str | Path, warn) -> dict[str, str]:
    """The new dataset's hashes; raises when an episode was already learned by the run."""
    new = episode_hashes(dataset_dir)
    old = seen_by(source_run)
    if old is None:
        warn(f"warning: {source_run} does not record its episodes ({SEEN}): cannot check "
             "whether the new demonstrations repeat the ones it learned from")
        return new
    repeated = [Diagnostic(
        "error", "L091", "this episode was already learned by the run being extended",
        file=path, breadcrumb=(Path(path).parent.name,),
        expected="demonstrations the run has not seen (they would count twice)",
        found=f"the same content as {old[digest]}") for digest, path in new.items()
        if digest in old]
    if repeated:
        shown = repeated[:5]
        shown.append(Diagnostic(
            "error", "L091", f"{len(repeated)} of {len(new)} episodes of {dataset_dir} were "
            f"already learned by {source_run}", file=str(dataset_dir),
            expected="a dataset of new demonstrations for --extend"))
        raise PopddlError(shown)
    return new


def record(run_dir: str | Path, hashes: dict[str, str], source_run: str | Path | None) -> None:
    from popddl.util.io import atomic_write_json

    episodes = dict(hashes)
    if source_run is not None:
        episodes = {**(seen_by(source_run) or {}), **episodes}
    atomic_write_json(Path(run_dir) / SEEN, {"episodes": episodes})
