"""Default (rollout) policies for DESPOT's lower bound and POMCP's rollouts.

A policy maps a batch of states and one uniform per state to actions. It must not use
more of the state than the agent could know for the rollout value to be a sound lower
bound; the random and blind policies below use the state only to know which actions are
applicable (the agent knows that through the precondition).

A policy that acts on what a belief node's scenarios share (their history) may instead
define ``rollout(model, states, seeds, owner, start, steps, gamma)``, returning one
discounted value per scenario; ``owner[i]`` numbers the belief node of scenario ``i``.
DESPOT then calls it in place of :func:`rollout` (see
``popddl.bench.planners.BeliefQMDPRollout``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from popddl.model.random import draw_seeds, uniforms

# Rollout policies read their uniform at this draw index of the scenario stream, far from
# the draws a model makes (models use the first few).
POLICY_DRAW = 64


class RolloutPolicy(Protocol):
    name: str

    def actions(self, model, states: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``int64 (n,)`` one action per state; ``u`` is one uniform per state."""
        ...


class RandomPolicy:
    """Uniform over the actions applicable in each state."""

    name = "random"

    def actions(self, model, states: np.ndarray, u: np.ndarray) -> np.ndarray:
        ok = model.applicable(states)
        counts = ok.sum(axis=1)
        # States with nothing applicable still need an action: fall back to all actions.
        none = counts == 0
        if none.any():
            ok = ok.copy()
            ok[none] = True
            counts = ok.sum(axis=1)
        pick = np.minimum((u * counts).astype(np.int64), counts - 1)
        cum = np.cumsum(ok, axis=1)
        return np.argmax(cum > pick[:, None], axis=1).astype(np.int64)


class BlindPolicy:
    """Always the same action (Hauskrecht's blind policy): a sound, cheap lower bound."""

    def __init__(self, action: int):
        self.action = int(action)
        self.name = f"blind({self.action})"

    def actions(self, model, states: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.full(len(states), self.action, dtype=np.int64)

    @classmethod
    def best(cls, model, states: np.ndarray, gamma: float, steps: int,
             rng: np.random.Generator) -> BlindPolicy:
        """The blind policy with the highest mean rollout value from ``states``."""
        seeds = draw_seeds(rng, (len(states), steps))
        values = [rollout(model, cls(a), states, seeds, 0, steps, gamma).mean()
                  for a in range(model.num_actions)]
        return cls(int(np.argmax(values)))


class RelaxedPolicy:
    """The relaxed-plan default policy of the factored engine (``--rollout relaxed``).

    At each new belief node the factored kernels build the delete relaxation from the
    union of the node's scenarios, extract a relaxed plan toward the one-shot reward group
    with the best value weighted by the share of the node's scenarios that hold its
    consumed atom, and run it open loop in every scenario, then ``blind``; where the model
    has a terminal reward source (a goal-making outcome or part, such as a task's report
    action) it also makes a goal-directed plan on the node's first scenario, ending with
    the terminal step only when that pays there; the node keeps the best of these and the
    blind rollouts (``popddl.solvers.factored_kernels.relaxed_lower``;
    ``docs/planning.md``, "The factored engine"). Only the factored DESPOT runs it: it
    has no per-state ``actions``. ``FactoredDespot``'s default policy."""

    def __init__(self, blind: int):
        self.blind = int(blind)
        self.name = f"relaxed({self.blind})"


def step_mixed(model, states: np.ndarray, actions: np.ndarray, seeds: np.ndarray):
    """``model.step`` with one action per state: the model's ``step_many`` if it has one,
    else one ``step`` call per distinct action."""
    many = getattr(model, "step_many", None)
    if many is not None:
        return many(states, actions, seeds)
    first = int(actions[0])
    if np.all(actions == first):
        b = model.step(states, first, seeds)
        return b.next_states, b.rewards, b.observations, b.terminal
    nxt = np.empty_like(states)
    rew = np.empty(len(states))
    obs = np.empty(len(states), dtype=np.int64)
    term = np.empty(len(states), dtype=bool)
    for a in np.unique(actions):
        sel = np.flatnonzero(actions == a)
        b = model.step(states[sel], int(a), seeds[sel])
        nxt[sel], rew[sel], obs[sel], term[sel] = b.next_states, b.rewards, b.observations, b.terminal
    return nxt, rew, obs, term


def transition_mixed(model, states: np.ndarray, actions: np.ndarray, seeds: np.ndarray):
    """``(next_states, rewards, terminal)`` of one action per state: the model's
    observation-free ``transition`` where it has one (same states and rewards as ``step``),
    else :func:`step_mixed` without its observations."""
    one = getattr(model, "transition", None)
    if one is None or getattr(model, "step_many", None) is not None:
        nxt, rew, _, term = step_mixed(model, states, actions, seeds)
        return nxt, rew, term
    first = int(actions[0])
    if np.all(actions == first):
        return one(states, first, seeds)
    nxt = np.empty_like(states)
    rew = np.empty(len(states))
    term = np.empty(len(states), dtype=bool)
    for a in np.unique(actions):
        sel = np.flatnonzero(actions == a)
        nxt[sel], rew[sel], term[sel] = one(states[sel], int(a), seeds[sel])
    return nxt, rew, term


def rollout(model, policy, states: np.ndarray, seeds: np.ndarray, start: int, steps: int,
            gamma: float) -> np.ndarray:
    """Discounted return of ``policy`` from each state for ``steps`` steps.

    ``seeds[i, start + t]`` is the stream of state ``i``'s scenario at step ``t`` (DESPOT's
    fixed per-(scenario, depth) streams); returns ``float64 (n,)``, discounted from ``start``.
    """
    n = len(states)
    values = np.zeros(n)
    if steps <= 0 or n == 0:
        return values
    alive = np.flatnonzero(~model.is_terminal(states))
    cur = states[alive]
    discount = 1.0
    for t in range(steps):
        if len(alive) == 0:
            break
        s = seeds[alive, start + t]
        u = uniforms(s, 1, offset=POLICY_DRAW)[:, 0]
        acts = policy.actions(model, cur, u)
        nxt, rew, term = transition_mixed(model, cur, acts, s)
        values[alive] += discount * rew
        discount *= gamma
        keep = ~term
        alive, cur = alive[keep], nxt[keep]
    return values
