"""Stepping: preconditions, outcome tables, conditional effects, goal and rewards.

Per action ``a``: precondition clauses ``pre_start[a]:pre_start[a+1]``, outcomes
``out_start[a]:out_start[a+1]`` (probability, add/delete masks, reward) and conditional
parts ``part_start[a]:part_start[a+1]`` (the outcome they belong to, a guard DNF evaluated
in the pre-state, add/delete masks, reward). Within one transition every delete is applied
before every add (PDDL's "add wins"). ``step`` draws the outcome with draw 0 of each
state's seed, then samples the observation (:mod:`popddl.model.observations`).

:class:`TransitionKernels` is a mixin of :class:`popddl.model.compiled.CompiledModel`: it
reads the arrays the model's constructor sets and holds no state of its own.
"""

from __future__ import annotations

import numpy as np

from popddl.model.bits import pair_uniforms
from popddl.model.clauses import ClauseSet
from popddl.model.protocol import StepBatch

_CHUNK = 1 << 21  # (states x clauses) evaluated in one pass by ``applicable``


class TransitionKernels:
    """Applicability, stepping and successors (mixin of ``CompiledModel``)."""

    def applicable(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        n = s.shape[0]
        step = max(1, _CHUNK // max(1, self._pre.n_clauses))
        if n <= step:
            return self._pre.eval(s)
        return np.concatenate([self._pre.eval(s[i:i + step]) for i in range(0, n, step)], axis=0)

    def _pre_set(self, action: int) -> ClauseSet:
        cs = self._pre_sets.get(action)
        if cs is None:
            a0, a1 = self._pre_start[action], self._pre_end[action]
            cs = self._pre_sets[action] = self._pre.clause_range(int(a0), int(a1))
        return cs

    def applicable_action(self, states: np.ndarray, action: int) -> np.ndarray:
        """``bool (n,)``: the precondition of one action."""
        sat = self._pre_set(action).sat(self._states(states))
        return sat[:, 0] if sat.shape[1] == 1 else sat.any(axis=1)

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        if self._goal is None:
            return np.zeros(s.shape[0], dtype=bool)
        return self._goal.eval(s)[:, 0]

    def _effects(self, s: np.ndarray, action: int, k: np.ndarray):
        """Add/delete masks and rewards of local outcome ``k[i]`` in state ``s[i]``."""
        o0 = self.out_start[action]
        add = self._masks["out_add"].take_dense(o0 + k)
        dele = self._masks["out_del"].take_dense(o0 + k)
        rew = self.out_reward[o0 + k].copy()
        p0, p1 = self.part_start[action], self.part_start[action + 1]
        if p1 > p0:
            hit = self._part_sets.get(action)
            if hit is None:
                c0 = self._part_cond.starts[p0]
                c1 = self._part_clause_end[p1 - 1]
                parts = np.arange(p0, p1)
                hit = self._part_sets[action] = (
                    self._part_cond.clause_range(int(c0), int(c1)),
                    self._part_cond.starts[p0:p1] - c0,
                    self._masks["part_add"].take_dense(parts),
                    self._masks["part_del"].take_dense(parts))
            cs, starts, part_add, part_del = hit
            held = np.logical_or.reduceat(cs.sat(s), starts, axis=1)
            active = held & (k[:, None] == self.part_outcome[p0:p1][None, :])
            m = active[:, :, None]
            add = add | np.bitwise_or.reduce(np.where(m, part_add[None], np.uint64(0)), axis=1)
            dele = dele | np.bitwise_or.reduce(np.where(m, part_del[None], np.uint64(0)), axis=1)
            rew += active @ self.part_reward[p0:p1]
        return add, dele, rew

    def step(self, states: np.ndarray, action: int, seeds: np.ndarray) -> StepBatch:
        seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
        nxt, rew, term, k = self._transition(states, action, seeds)
        obs = self._sample_obs(nxt, self._context(action), seeds, 1)
        return StepBatch(nxt, rew, obs, term, k)

    def transition(self, states: np.ndarray, action: int, seeds: np.ndarray):
        """``step`` without its observation: ``(next_states, rewards, terminal)``. The
        outcome is draw 0 of each seed and the observation draw 1, so the states and
        rewards are exactly ``step``'s; rollouts, which discard the observation, use this
        (sampling the observation was 95% of a rollout step on a 28-object tabletop)."""
        seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
        nxt, rew, term, _ = self._transition(states, action, seeds)
        return nxt, rew, term

    def _transition(self, states: np.ndarray, action: int, seeds: np.ndarray):
        s = self._states(states)
        u0 = pair_uniforms(seeds, np.zeros(len(seeds), dtype=np.uint64))  # draw 0: the outcome
        ok = self.applicable_action(s, action)
        o0, o1 = self.out_start[action], self.out_start[action + 1]
        k = np.minimum(np.searchsorted(self._out_cum[o0:o1], u0, side="right"), o1 - o0 - 1)
        add, dele, rew = self._effects(s, action, k)
        nxt = (s & ~dele) | add
        if not ok.all():
            bad = ~ok
            nxt[bad] = s[bad]
            rew[bad] = self.inapplicable_reward
            k = np.where(ok, k, -1)
        term = self.is_terminal(nxt)
        if self.goal_reward:
            rew = rew + np.where(term & ok, self.goal_reward, 0.0)
        return nxt, rew.astype(np.float64), term, k.astype(np.int32)

    def successors(self, states: np.ndarray, action: int):
        s = self._states(states)
        n = s.shape[0]
        o0, o1 = self.out_start[action], self.out_start[action + 1]
        K = max(1, o1 - o0)
        ok = self.applicable_action(s, action)
        nxt = np.empty((n, K, self.state_words), dtype=np.uint64)
        rew = np.zeros((n, K))
        for j in range(o1 - o0):
            add, dele, r = self._effects(s, action, np.full(n, j, dtype=np.int64))
            nxt[:, j] = (s & ~dele) | add
            rew[:, j] = r
        probs = np.tile(self.out_prob[o0:o1], (n, 1))
        if self.goal_reward:
            term = self.is_terminal(nxt.reshape(-1, self.state_words)).reshape(n, K)
            rew += np.where(term, self.goal_reward, 0.0)
        if not ok.all():
            bad = ~ok
            nxt[bad] = s[bad][:, None, :]
            probs[bad] = 0.0
            probs[bad, 0] = 1.0
            rew[bad] = 0.0
            rew[bad, 0] = self.inapplicable_reward
        return nxt, probs, rew

    # ------------------------------------------------------------------ convenience

    def outcome_count(self, action: int) -> int:
        return int(self.out_start[action + 1] - self.out_start[action])

    num_outcomes = outcome_count

    def action_key(self, action: int) -> str:
        """The key online adaptation counts outcomes under: the ground action's name."""
        return self.action_names[action]

    def outcome_probabilities(self, action: int) -> np.ndarray:
        return self.out_prob[self.out_start[action]:self.out_start[action + 1]].copy()

    def set_outcome_probabilities(self, action: int, probs) -> None:
        """Replace one action's outcome distribution (online adaptation of effect
        probabilities); ``probs`` must be a distribution over its outcomes."""
        o0, o1 = self.out_start[action], self.out_start[action + 1]
        p = np.asarray(probs, dtype=np.float64).reshape(-1)
        if p.shape != (o1 - o0,) or (p < 0).any() or abs(p.sum() - 1.0) > 1e-6:
            raise ValueError(
                f"{self.action_names[action]} has {o1 - o0} outcomes; expected a distribution "
                f"over them, got {p.tolist()}")
        p = p / p.sum()
        self.out_prob[o0:o1] = p
        c = np.cumsum(p)
        c[-1] = 1.0
        self._out_cum[o0:o1] = c
