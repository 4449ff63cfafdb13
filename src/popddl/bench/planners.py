"""Planner construction shared by the bench and ``popddl execute``.

DESPOT's upper bound is the fully observable MDP value when the model can enumerate its
reachable states (sound and tight: knowing the state never hurts), else the trivial bound
``r_max`` per remaining step with ``r_max`` the success reward.

The default (rollout) policy is :class:`BeliefQMDPRollout`: it acts on what the agent could
know at each rollout step (the scenarios that share its history, and the facts it sees for
certain), never on a scenario's hidden facts. An earlier policy read the scenario's state
(the MDP action with probability 0.9); such rollouts play omnisciently, so every action
but ``report_completion`` was valued as if the hidden facts were known afterwards, looking
was worth nothing, and the agent reported on 80%-sure beliefs or dithered with cheap
reversible moves (``docs/bench.md``, "The default policy").
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import PopddlError, error
from popddl.solvers.despot import Despot


def make_despot(
    model,
    *,
    K: int = 500,
    D: int = 50,
    rollout_depth: int = 20,
    time_per_move: float | None = 1.0,
    trials: int | None = None,
    clock: str = "wall",
    gamma: float = 0.95,
    r_max: float = 500.0,
    state_limit: int = 200_000,
    exploit: float | None = 0.9,
    useful_only: bool = True,
    rollout: str = "belief",
    step_limit: int | None = None,
    defer_report: bool = True,
):
    """DESPOT for ``model``. ``rollout`` picks the default policy: ``"belief"``
    (:class:`BeliefQMDPRollout`, the default), ``"mdp-exploit"`` (the MDP action for the
    scenario's true state with probability ``exploit``, the earlier default; kept to
    reproduce old figures) or ``"random"``. ``step_limit`` (the episode's, when known)
    lets the root rules of :class:`UsefulActionPlanner` report on the last step;
    ``defer_report=False`` drops its second rule (the earlier behaviour)."""
    from popddl.solvers.bounds import MDPUpperBound, TrivialUpperBound
    from popddl.solvers.despot import DespotConfig

    if rollout not in ROLLOUTS:
        raise ValueError(f"rollout must be one of {', '.join(ROLLOUTS)}, not {rollout!r}")
    config = DespotConfig(
        K=K,
        D=D,
        rollout_depth=rollout_depth,
        time_per_move=time_per_move,
        trials=trials,
        clock=clock,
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
    mdp = isinstance(upper, MDPUpperBound)
    if rollout == "belief" and mdp:
        despot = Despot(model, config, upper, BeliefQMDPRollout(model, upper, gamma))
    else:
        policy = (
            MDPExploitPolicy(upper, exploit)
            if rollout == "mdp-exploit" and exploit and mdp
            else None
        )
        despot = Despot(model, config, upper, policy)
    if not useful_only:
        return despot
    return UsefulActionPlanner(despot, model, step_limit=step_limit, defer_report=defer_report)


ROLLOUTS = ("belief", "mdp-exploit", "random")


def hidden_atom_mask(model) -> np.ndarray:
    """``uint64 (state_words,)``: the atoms the agent does not see for certain.

    A predicate is partially observable when the model declares an observable
    ``obs_<predicate>`` (the learner's naming, also the reference domain's); its atoms are
    hidden, every other atom is seen after each step (the closed loop conditions the belief
    on it). A model without atom or observable names hides everything (nothing is assumed
    visible).
    """
    words = model.state_words
    atoms = getattr(model, "atom_names", None)
    observables = getattr(model, "observable_names", None)
    if atoms is None or observables is None:
        return np.full(words, np.uint64(0xFFFFFFFFFFFFFFFF), dtype=np.uint64)
    hidden = set()
    for name in observables:
        head = name.strip("()").split()[0] if name.strip("()") else ""
        if head.startswith("obs_"):
            hidden.add(head[4:])
    mask = np.zeros(words, dtype=np.uint64)
    for i, name in enumerate(atoms):
        parts = name.strip("()").split()
        if parts and parts[0] in hidden:
            mask[i // 64] |= np.uint64(1) << np.uint64(i % 64)
    return mask


class BeliefQMDPRollout:
    """Default policy that acts only on what the agent could know (a QMDP policy tracked
    on DESPOT's scenarios).

    At each rollout step the scenarios of one new belief node are grouped by their history
    in the rollout: the observations the model gave so far and the facts the robot sees
    for certain (every atom not of a partially observable predicate). All scenarios of a
    group take the same action, ``argmax_a sum_{s in group} Q_MDP(s, a)``: the fully
    observable action values averaged over the group's belief. So a group reports
    completion only when the goal holds in enough of its scenarios to pay (+500 against
    -100), and a block hidden in one scenario is not fetched in that scenario alone. The
    action is a function of the history, so the rollout value is the value of a real policy
    (a lower bound up to sampling), unlike rollouts that read each scenario's hidden facts.

    QMDP never chooses an action for its information alone (knowing the state never
    hurts, so ``Q_MDP`` prices a look at its cost only); the search tree above the rollouts,
    which branches on observations, is what values looking.
    """

    name = "belief-qmdp"

    def __init__(self, model, bound, gamma: float):
        # Rollouts step on transition tables of the unadapted model (fast gathers instead
        # of one model.step per distinct action); online adaptation's extra no-effect
        # probability is applied on top, so they follow the adapted model. Observations
        # are drawn from the model itself (tabulating them costs seconds on the oracle's
        # model, which has observation rules after every action).
        from popddl.solvers.tabular import transition_tables

        inner = getattr(model, "inner", model)
        self.index = index = bound.index
        states = index.states
        self.term = term = model.is_terminal(states)
        self.app = model.applicable(states)
        self.nxt, self.cum, self.rew, self.prob = transition_tables(inner, index, term)
        v = np.where(term, 0.0, bound.v)
        live_next = np.where(term[self.nxt], 0.0, v[self.nxt])
        q = np.sum(self.prob * (self.rew + gamma * live_next), axis=2)
        q[term] = 0.0
        self.q = q
        # An adapted no-op pays the action's cost: its least rewarding outcome's reward.
        self.cost = np.where(self.prob > 0, self.rew, np.inf).min(axis=2)
        self.hidden = hidden_atom_mask(model)
        # What the robot sees of each state, as a small class id.
        seen = states & ~self.hidden[None, :]
        _, vis = np.unique(seen, axis=0, return_inverse=True)
        self.visible = vis.reshape(-1).astype(np.uint64)

    def _noop(self, model) -> np.ndarray:
        """Per action, the adapted extra probability of no effect (0 without adaptation)."""
        out = np.zeros(self.q.shape[1])
        for a, p in getattr(model, "noop", {}).items():
            out[a] = p
        return out

    def rollout(self, model, states, seeds, owner, start: int, steps: int, gamma: float):
        """Discounted return from each scenario (``seeds[i, start + t]`` its streams);
        ``owner[i]`` is the belief node scenario ``i`` belongs to."""
        from popddl.model.random import mix64, uniforms
        from popddl.solvers.policies import POLICY_DRAW

        n = len(states)
        values = np.zeros(n)
        if steps <= 0 or n == 0:
            return values
        ids_all = self.index.lookup(np.ascontiguousarray(states, dtype=np.uint64))
        if np.any(ids_all < 0):
            # The MDP bound cannot value such a state either (it raises the same error).
            raise error("R014", "state outside the reachable set in the default policy")
        alive = np.flatnonzero(~self.term[ids_all])
        ids = ids_all[alive]
        noop = self._noop(model)
        k_out = self.cum.shape[2] - 1
        # A history is a 64-bit hash of (node, facts seen and observations so far);
        # collisions are as unlikely as the state index's.
        history = mix64(np.asarray(owner, dtype=np.uint64)[alive] + np.uint64(1))
        discount = 1.0
        with np.errstate(over="ignore"):
            for t in range(steps):
                if len(alive) == 0:
                    break
                key = mix64(history ^ mix64(self.visible[ids] + np.uint64(7)))
                order = np.argsort(key, kind="stable")
                sk = key[order]
                first = np.r_[True, sk[1:] != sk[:-1]]
                group = np.empty(len(key), dtype=np.int64)
                group[order] = np.cumsum(first) - 1
                totals = np.add.reduceat(self.q[ids[order]], np.flatnonzero(first), axis=0)
                acts = np.argmax(totals, axis=1)[group]
                stream = seeds[alive, start + t]
                u = uniforms(stream, 2, offset=POLICY_DRAW + 1)
                j = np.minimum((u[:, :1] >= self.cum[ids, acts]).sum(axis=1), k_out)
                nxt = self.nxt[ids, acts, j]
                rew = self.rew[ids, acts, j]
                stay = (u[:, 1] < noop[acts]) & self.app[ids, acts]
                if stay.any():
                    nxt = np.where(stay, ids, nxt)
                    rew = np.where(stay, self.cost[ids, acts], rew)
                obs = np.empty(len(ids), dtype=np.uint64)
                for a in np.unique(acts):
                    sel = np.flatnonzero(acts == a)
                    o = model.observe(self.index.states[nxt[sel]], int(a), stream[sel])
                    obs[sel] = np.asarray(o).astype(np.uint64)
                values[alive] += discount * rew
                discount *= gamma
                history = mix64(key ^ mix64(obs + np.uint64(13)))
                keep = ~self.term[nxt]
                alive, ids, history = alive[keep], nxt[keep], history[keep]
        return values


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


def action_ends_episode(model, states, action: int, rng, samples: int = 128) -> bool:
    """Does ``action`` end the episode in every sampled state (``report_completion``)?"""
    from popddl.model.random import draw_seeds

    s = states[:samples]
    if len(s) == 0:
        return False
    return bool(np.all(model.step(s, action, draw_seeds(rng, len(s))).terminal))


class UsefulActionPlanner:
    """DESPOT with two rules on the root decision.

    **Useful actions only.** An action that can neither change the state nor inform (looking
    again at a cup whose content the belief already knows) is worth just its cost; it is
    skipped in favour of the best-valued useful root action.

    **End the episode only when the search proves it best.** DESPOT picks the root action
    with the largest lower bound. An action that ends the episode (``report_completion``)
    has an exact value, every other action only a default-policy lower bound, which is
    loose after the few trials a 0.15 s budget allows; so the comparison is biased toward
    stopping, and the agent reported on 58%-sure beliefs when acting on was worth more.
    Reporting is irreversible while any other action keeps it available one step later, so
    the agent reports only when no other useful action's *upper* bound (the value with the
    hidden state revealed after it, tightened by the search) exceeds the report's value;
    otherwise it takes the best other useful action by lower bound. With ``step_limit``
    known, the rule is lifted on the last step, where reporting is the only chance left.
    """

    def __init__(
        self,
        despot,
        model,
        samples: int = 128,
        step_limit: int | None = None,
        defer_report: bool = True,
    ):
        self.despot = despot
        self.model = model
        self.samples = samples
        self.step_limit = step_limit
        self.defer_report = defer_report
        self.steps = 0
        self.skipped = 0
        self.deferred = 0  # reports put off because another action might still be better
        self.work: list[int] = []  # DESPOT trials per decision (the bench's charged latency)

    def plan(self, belief, rng):
        action = self.despot.plan(belief, rng)
        self.steps += 1
        self.work.append(int(self.despot.stats.trials))
        states = belief.sample(self.samples, rng)
        values = self.despot.root_action_values()

        def useful(a):
            return action_is_useful(self.model, states, a, rng, self.samples)

        last_step = self.step_limit is not None and self.steps >= self.step_limit
        if (
            self.defer_report
            and not last_step
            and action in values
            and action_ends_episode(self.model, states, action, rng, self.samples)
        ):
            exact = values[action][0]
            rivals = [
                (lo, a)
                for a, (lo, up) in values.items()
                if a != action and up > exact + 1e-9 and useful(a)
            ]
            if rivals:
                self.deferred += 1
                return max(rivals)[1]
            return action
        if useful(action):
            return action
        for a, _ in sorted(values.items(), key=lambda kv: -kv[1][0]):
            if a != action and useful(a):
                self.skipped += 1
                return a
        return action
