"""What a person wants to see of a belief: the probabilities of the facts it is unsure of.

A belief over full states is hard to read (the top states differ in one fact among forty);
:func:`marginals` gives ``P(atom)`` for every atom, and :func:`describe` prints the
uncertain ones (strictly between 0 and 1), most uncertain first, and on request the ``top``
most probable full states.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-9


def distribution(belief) -> tuple[np.ndarray, np.ndarray]:
    """Distinct states and their probabilities, for exact and particle beliefs alike."""
    dist = getattr(belief, "distribution", None)
    if dist is not None:
        states, w = dist()
    else:
        states = np.asarray(belief.states)
        w = np.asarray(getattr(belief, "probs", None)
                       if getattr(belief, "probs", None) is not None else belief.weights)
    w = np.asarray(w, dtype=np.float64)
    total = w.sum()
    return np.asarray(states, dtype=np.uint64), (w / total if total > 0 else w)


def marginals(belief, model) -> dict[str, float]:
    """``P(atom true)`` for every atom of ``model`` (``model.atom_names``)."""
    states, w = distribution(belief)
    names = getattr(model, "atom_names", ())
    out: dict[str, float] = {}
    for i, name in enumerate(names):
        bits = (states[:, i >> 6] >> np.uint64(i & 63)) & np.uint64(1)
        out[name] = float(w @ bits.astype(np.float64))
    return out


def uncertain(belief, model, eps: float = EPS) -> list[tuple[str, float]]:
    """The atoms whose probability is strictly between 0 and 1, most uncertain first."""
    rows = [(n, p) for n, p in marginals(belief, model).items() if eps < p < 1 - eps]
    rows.sort(key=lambda r: (abs(r[1] - 0.5), r[0]))
    return rows


def describe(belief, model, top: int = 0, limit: int = 12) -> str:
    """One line of uncertain facts with their probabilities, then ``top`` full states.

    With no uncertain fact the belief is a single state: the line says so.
    """
    if not hasattr(model, "atom_names"):
        summary = getattr(belief, "summary", None)
        return summary(model) if summary else repr(belief)
    rows = uncertain(belief, model)
    if rows:
        shown = ", ".join(f"P{name}={p:.2f}" for name, p in rows[:limit])
        more = f" (+{len(rows) - limit} more uncertain)" if len(rows) > limit else ""
        text = f"uncertain facts: {shown}{more}"
    else:
        text = "certain (one state, no uncertain fact)"
    if top > 0:
        states, w = distribution(belief)
        order = np.argsort(-w, kind="stable")[:top]
        describe_state = getattr(model, "describe_state", None)
        for rank, i in enumerate(order, 1):
            name = describe_state(states[i]) if describe_state else str(states[i].tolist())
            text += f"\n    state {rank}: {w[i]:.3f} {name}"
    return text


def changed(before: dict[str, float], after: dict[str, float], eps: float = 1e-3
            ) -> list[tuple[str, float, float]]:
    """Atoms whose marginal moved by more than ``eps``: ``(atom, before, after)``."""
    return [(n, before.get(n, 0.0), p) for n, p in after.items()
            if abs(p - before.get(n, 0.0)) > eps]
