"""What the learner reads: episodes, facts and located errors.

The learner sees only the dataset on disk, read by the strict loader
(:func:`popddl.dataset.load.load_dataset`), which locates every malformed episode.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

from popddl.dataset.load import load_dataset
from popddl.dataset.schema import EpisodeRecord
from popddl.diagnostics import Diagnostic, PopddlError

# A ground fact: predicate name and object arguments.
Fact = tuple[str, tuple[str, ...]]

_FACT = re.compile(r"^\s*([A-Za-z][\w\-]*)\s*\(\s*([^()]*)\)\s*$")


def learn_error(
    code: str,
    message: str,
    *,
    episode: str | None = None,
    step: int | None = None,
    file: str | None = None,
    expected: str | None = None,
    found: str | None = None,
    breadcrumb: Sequence[str] = (),
) -> PopddlError:
    """A located learning error: the breadcrumb names the episode and the step."""
    crumbs = list(breadcrumb)
    if step is not None:
        crumbs.insert(0, f"step {step}")
    if episode is not None:
        crumbs.insert(0, f"episode {episode}")
    return PopddlError(
        Diagnostic(
            "error",
            code,
            message,
            file=file,
            breadcrumb=tuple(crumbs),
            expected=expected,
            found=found,
        )
    )


@lru_cache(maxsize=1 << 16)
def parse_fact(text: str) -> Fact:
    """``in(blue_block,green_drawer)`` -> ``("in", ("blue_block", "green_drawer"))``."""
    m = _FACT.match(text)
    if m is None:
        raise ValueError(text)
    inner = m.group(2).strip()
    args = tuple(a.strip().lower() for a in inner.split(",")) if inner else ()
    if any(not a or not re.fullmatch(r"[\w\-]+", a) for a in args):
        raise ValueError(text)
    return m.group(1).lower(), args


def fact_key(fact: Fact) -> str:
    return f"{fact[0]}({','.join(fact[1])})"


def _natural(name: str) -> tuple:
    # episode2 before episode10, as a person numbers them
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def load_episodes(dataset_dir: str | Path) -> list[tuple[EpisodeRecord, str]]:
    """Episodes in natural name order, each with the file it came from."""
    root = Path(dataset_dir)
    if not root.is_dir():
        raise learn_error(
            "L100", "dataset directory not found", file=str(root), expected="a directory"
        )
    loaded = load_dataset(root)  # the team's strict loader: located D-coded errors
    episodes = [(r, str(p)) for r, p in zip(loaded.episodes, loaded.paths, strict=True)]
    if not episodes:
        raise learn_error(
            "L100",
            "no episodes in dataset",
            file=str(root),
            expected="EPISODE/annotations.json folders",
            found="none",
        )
    return episodes
