"""Per-episode readings as numpy arrays, shared by the offline stages (and the LLM backend).

Readings are ``int8 (T+1, F)`` with -1 for unknown, states ``bool (T+1, F)``; an episode's
arrays are built once per process and kept (:func:`episode_arrays`, :func:`clear_caches`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from popddl.learn.artifacts import EpisodeGrounding, Grounding, Review
from popddl.learn.data import Fact, parse_fact


@dataclass
class EpisodeArrays:
    """An episode's readings and which facts each step's arguments cover or touch."""

    facts: list[str]
    parsed: list[Fact]
    index: dict[str, int]
    readings: np.ndarray  # int8 (T+1, F), -1 unknown
    covers: np.ndarray  # bool (T, F): step t+1 has every object of fact f among its args
    touches: np.ndarray  # bool (T, F): step t+1 has some object of fact f among its args


_ARRAY_CACHE: dict[int, tuple[EpisodeGrounding, tuple, EpisodeArrays]] = {}


def replayed_episodes(grounding: Grounding, review: Review):
    """Each grounded episode that has a replayed trajectory, with it and its readings."""
    trajs = {t.name: t for t in review.trajectories}
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is not None:
            yield ep, traj, episode_arrays(ep)


def truth_array(arr: EpisodeArrays, traj) -> np.ndarray:
    """The reconstructed truth of each read fact at each step, shaped like the readings."""
    col = {f: j for j, f in enumerate(arr.facts)}
    truth = np.zeros(arr.readings.shape, dtype=bool)
    for t, st in enumerate(traj.states):
        for f in st:
            if f in col:
                truth[t, col[f]] = True
    return truth


def episode_arrays(ep: EpisodeGrounding, extra: list[str] = ()) -> EpisodeArrays:
    """The episode's readings as arrays; stages 3, 6 and 7 read the same episode, so the
    arrays are kept (keyed by the episode object, which is immutable) for the process."""
    key = tuple(extra)
    hit = _ARRAY_CACHE.get(id(ep))
    if hit is not None and hit[0] is ep and hit[1] == key:
        return hit[2]
    if len(_ARRAY_CACHE) > 200_000:
        _ARRAY_CACHE.clear()
    arr = _build_arrays(ep, extra)
    _ARRAY_CACHE[id(ep)] = (ep, key, arr)
    return arr


def clear_caches() -> None:
    """Forget the per-episode arrays (the pipeline calls it after each run)."""
    _ARRAY_CACHE.clear()


def _build_arrays(ep: EpisodeGrounding, extra: list[str] = ()) -> EpisodeArrays:
    keys: dict[str, None] = {}
    visuals = [ep.initial_visual] + [s.visual for s in ep.steps]
    for v in visuals:
        if v:
            keys.update(dict.fromkeys(v))
    keys.update(dict.fromkeys(extra))
    facts = list(keys)
    parsed = [parse_fact(f) for f in facts]
    index = {f: i for i, f in enumerate(facts)}
    T = len(ep.steps)
    readings = np.full((T + 1, len(facts)), -1, dtype=np.int8)
    for t, v in enumerate(visuals):
        if v:
            for k, val in v.items():
                if val is not None:
                    readings[t, index[k]] = val
    covers = np.zeros((T, len(facts)), dtype=bool)
    touches = np.zeros((T, len(facts)), dtype=bool)
    for t, s in enumerate(ep.steps):
        args = set(s.args)
        for j, (_, fargs) in enumerate(parsed):
            covers[t, j] = all(a in args for a in fargs)
            touches[t, j] = any(a in args for a in fargs)
    return EpisodeArrays(facts, parsed, index, readings, covers, touches)


def visual_keys(ep: EpisodeGrounding) -> set[str]:
    """Every fact the episode's visual states mention."""
    keys = set(ep.initial_visual or ())
    for s in ep.steps:
        keys.update(s.visual or ())
    return keys


def states_from(initial: np.ndarray, effects: list[dict[int, bool]]) -> np.ndarray:
    """The states ``bool (T+1, F)`` from the initial values and each step's effects
    (column index -> new value)."""
    states = np.zeros((len(effects) + 1, initial.shape[0]), dtype=bool)
    states[0] = initial
    for t, eff in enumerate(effects, start=1):
        states[t] = states[t - 1]
        for j, v in eff.items():
            states[t, j] = v
    return states
