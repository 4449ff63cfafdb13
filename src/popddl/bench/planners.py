"""Planner construction shared by the bench and ``popddl execute``.

DESPOT's upper bound is the fully observable MDP value when the model can enumerate its
reachable states (sound and tight: knowing the state never hurts), else the trivial bound
``r_max`` per remaining step with ``r_max`` the success reward.
"""

from __future__ import annotations

import numpy as np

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
    exploit: float | None = 0.9,
    useful_only: bool = True,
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
    despot = Despot(model, config, upper, policy)
    return UsefulActionPlanner(despot, model) if useful_only else despot


class MDPExploitPolicy:
    """Rollout policy: with probability ``exploit`` the fully observable MDP policy's action
    for the scenario's state, else uniform over the applicable actions.

    This is the authors' runtime's default policy in spirit (``dp_exploit_prob: 0.7`` in
    their ``hyperparams.yaml``). It reads the scenario state, so the rollout value is a
    heuristic lower bound, not a sound one; it is what lets a 0.2 s search reach the
    report action's +500 on long tasks (a uniform rollout almost never does).
    """

    def __init__(self, bound, exploit: float = 0.7, avoid: tuple[int, ...] = ()):
        from popddl.solvers.policies import RandomPolicy

        self.bound = bound
        self.exploit = float(exploit)
        self.random = RandomPolicy()
        self.avoid = tuple(avoid)  # never chosen by the random part (the report action)
        self.name = f"mdp-exploit({self.exploit})"

    def actions(self, model, states, u):
        import numpy as np

        idx = self.bound.index.lookup(states)
        known = idx >= 0
        greedy = self.bound.policy[np.maximum(idx, 0)]
        # u < exploit: exploit; the rest of [0, 1) is rescaled for the random choice
        use = u < self.exploit
        v = np.clip((u - self.exploit) / max(1e-12, 1 - self.exploit), 0, 0.999999)
        if self.avoid:
            ok = model.applicable(states)
            ok[:, list(self.avoid)] = False
            none = ~ok.any(axis=1)
            ok[none] = True
            counts = ok.sum(axis=1)
            pick = np.minimum((v * counts).astype(np.int64), counts - 1)
            rand = np.argmax(np.cumsum(ok, axis=1) > pick[:, None], axis=1)
        else:
            rand = self.random.actions(model, states, v)
        return np.where(use & known, greedy, rand).astype(np.int64)


def action_is_useful(model, states, action: int, rng, samples: int = 128) -> bool:
    """Can ``action`` change the state or inform the belief, for some state we hold?

    Useless: every sampled state is left unchanged (inapplicable, or no effect) and every
    possible observation has the same likelihood in all of them (nothing to learn).
    """
    from popddl.model.random import draw_seeds

    s = states[:samples]
    batch = model.step(s, action, draw_seeds(rng, len(s)))
    if np.any(batch.next_states != s):
        return True
    for o in np.unique(batch.observations):
        lik = model.observation_likelihood(batch.next_states, action, int(o))
        if np.ptp(lik) > 1e-12:
            return True
    return False


class UsefulActionPlanner:
    """DESPOT, never choosing an action that can neither change the state nor inform.

    With rollouts that read the scenario state, looking again at a cup whose content the
    belief already knows is valued like any step followed by omniscient play, which can beat
    reporting; the agent would then look forever. Such an action's true value is just its
    cost, so it is skipped in favour of the best-valued useful root action.
    """

    def __init__(self, despot, model, samples: int = 128):
        self.despot = despot
        self.model = model
        self.samples = samples
        self.skipped = 0

    def plan(self, belief, rng):
        action = self.despot.plan(belief, rng)
        states = belief.sample(self.samples, rng)
        if action_is_useful(self.model, states, action, rng, self.samples):
            return action
        values = self.despot.root_action_values()
        for a, _ in sorted(values.items(), key=lambda kv: -kv[1][0]):
            if a != action and action_is_useful(self.model, states, a, rng, self.samples):
                self.skipped += 1
                return a
        return action
