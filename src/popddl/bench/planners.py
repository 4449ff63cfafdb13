"""Planner construction shared by the bench and ``popddl execute``.

DESPOT's upper bound is the fully observable MDP value when the model can enumerate its
reachable states (sound and tight: knowing the state never hurts), else the trivial bound
``r_max`` per remaining step with ``r_max`` the success reward.
"""

from __future__ import annotations

from popddl.diagnostics import PopddlError


def make_despot(
    model,
    *,
    K: int = 500,
    D: int = 50,
    rollout_depth: int = 20,
    time_per_move: float | None = 1.0,
    trials: int | None = None,
    gamma: float = 0.95,
    r_max: float = 500.0,
    state_limit: int = 200_000,
):
    from popddl.solvers.bounds import MDPUpperBound, TrivialUpperBound
    from popddl.solvers.despot import Despot, DespotConfig

    config = DespotConfig(
        K=K,
        D=D,
        rollout_depth=rollout_depth,
        time_per_move=time_per_move,
        trials=trials,
        gamma=gamma,
    )
    upper = None
    if hasattr(model, "successors"):
        try:
            upper = MDPUpperBound(model, gamma, horizon=D, limit=state_limit)
        except (PopddlError, MemoryError, NotImplementedError):
            upper = None
    if upper is None:
        upper = TrivialUpperBound(r_max, gamma)
    return Despot(model, config, upper)
