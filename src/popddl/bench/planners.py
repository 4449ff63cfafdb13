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
    exploit: float | None = 1.0,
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
    policy = (
        MDPExploitPolicy(upper, exploit) if exploit and isinstance(upper, MDPUpperBound) else None
    )
    return Despot(model, config, upper, policy)


class MDPExploitPolicy:
    """Rollout policy: with probability ``exploit`` the fully observable MDP policy's action
    for the scenario's state, else uniform over the applicable actions.

    This is the authors' runtime's default policy in spirit (``dp_exploit_prob: 0.7`` in
    their ``hyperparams.yaml``). It reads the scenario state, so the rollout value is a
    heuristic lower bound, not a sound one; it is what lets a 0.2 s search reach the
    report action's +500 on long tasks (a uniform rollout almost never does).
    """

    def __init__(self, bound, exploit: float = 0.7):
        from popddl.solvers.policies import RandomPolicy

        self.bound = bound
        self.exploit = float(exploit)
        self.random = RandomPolicy()
        self.name = f"mdp-exploit({self.exploit})"

    def actions(self, model, states, u):
        import numpy as np

        idx = self.bound.index.lookup(states)
        known = idx >= 0
        greedy = self.bound.policy[np.maximum(idx, 0)]
        # u < exploit: exploit; the rest of [0, 1) is rescaled for the random choice
        use = u < self.exploit
        rand = self.random.actions(
            model, states, np.clip((u - self.exploit) / max(1e-12, 1 - self.exploit), 0, 0.999999)
        )
        return np.where(use & known, greedy, rand).astype(np.int64)
