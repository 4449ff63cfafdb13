"""Hand-written models on the model protocol: the paper's Tiger, the classic Tiger, RockSample.

They need no parser, so solvers and beliefs are tested and benchmarked on them alone. Each
satisfies :class:`popddl.model.protocol.POMDPModel` and ``EnumerableModel``; every method
works on a batch of packed ``uint64`` states.
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import error
from popddl.model.protocol import INIT, StepBatch
from popddl.model.random import uniforms


class TableBelief:
    """An initial belief given as an explicit support and its probabilities."""

    def __init__(self, states: np.ndarray, probs: np.ndarray):
        self.states = np.ascontiguousarray(states, dtype=np.uint64)
        self.probs = np.asarray(probs, dtype=np.float64) / float(np.sum(probs))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return self.states[rng.choice(len(self.probs), size=n, p=self.probs)]

    def enumerate(self, limit: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
        if len(self.probs) > limit:
            raise error("R001", "initial belief support too large to enumerate",
                        expected=f"at most {limit} states", found=f"{len(self.probs)}")
        return self.states.copy(), self.probs.copy()


# ---------------------------------------------------------------------------------------
# Tiger


class Tiger:
    """The paper's Tiger: listen (-1, 85% accurate), open a door (+10 / -100) and stop.

    State bit 0: the tiger is behind the right door; bit 1: a door was opened (the goal,
    so terminal). Actions: 0 listen, 1 open-left, 2 open-right. Observations: 0 hear-left,
    1 hear-right, 2 nothing (the initial observation and the one after opening).
    With ``terminating=False`` it is the classic Tiger: opening resets the tiger uniformly
    and never ends the episode; the observation after opening is uniform noise.
    """

    LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2
    HEAR_LEFT, HEAR_RIGHT, NOTHING = 0, 1, 2

    def __init__(self, accuracy: float = 0.85, terminating: bool = True):
        self.accuracy = accuracy
        self.terminating = terminating
        self.num_actions = 3
        self.state_words = 1
        self.inapplicable_reward = 0.0
        self.r_max = 10.0

    def action_name(self, action: int) -> str:
        return ("listen", "open-left", "open-right")[action]

    def observation_name(self, observation: int) -> str:
        return ("hear-left", "hear-right", "nothing")[observation]

    def describe_state(self, state: np.ndarray) -> str:
        s = int(np.asarray(state).reshape(-1)[0])
        return ("tiger-right" if s & 1 else "tiger-left") + (" opened" if s & 2 else "")

    def initial_belief(self) -> TableBelief:
        return TableBelief(np.array([[0], [1]], dtype=np.uint64), np.array([0.5, 0.5]))

    def true_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        return self.initial_belief().sample(1, rng)[0]

    def applicable(self, states: np.ndarray) -> np.ndarray:
        return np.ones((len(states), 3), dtype=bool)

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        return (states[:, 0] & np.uint64(2)) != 0

    def _reward(self, tiger_right: np.ndarray, action: int) -> np.ndarray:
        if action == self.LISTEN:
            return np.full(len(tiger_right), -1.0)
        opened_right = action == self.OPEN_RIGHT
        return np.where(tiger_right == opened_right, -100.0, 10.0)

    def step(self, states: np.ndarray, action: int, seeds: np.ndarray) -> StepBatch:
        n = len(states)
        u = uniforms(seeds, 2)
        tiger_right = (states[:, 0] & np.uint64(1)) != 0
        rewards = self._reward(tiger_right, action)
        if action == self.LISTEN:
            nxt = states.copy()
            hear_right = np.where(u[:, 0] < self.accuracy, tiger_right, ~tiger_right)
            obs = hear_right.astype(np.int64)
            outcomes = np.zeros(n, dtype=np.int32)
        else:
            # The reset is the effect's two-branch probabilistic: outcome 0 left, 1 right.
            right = u[:, 0] >= 0.5
            nxt = right.astype(np.uint64).reshape(-1, 1)
            if self.terminating:
                nxt |= np.uint64(2)
                obs = np.full(n, self.NOTHING, dtype=np.int64)
            else:
                obs = (u[:, 1] >= 0.5).astype(np.int64)
            outcomes = right.astype(np.int32)
        return StepBatch(nxt, rewards, obs, self.is_terminal(nxt), outcomes)

    def observe(self, states: np.ndarray, action: int, seeds: np.ndarray) -> np.ndarray:
        n = len(states)
        if action == INIT or (action != self.LISTEN and self.terminating):
            return np.full(n, self.NOTHING, dtype=np.int64)
        u = uniforms(seeds, 2)
        if action != self.LISTEN:
            return (u[:, 1] >= 0.5).astype(np.int64)
        tiger_right = (states[:, 0] & np.uint64(1)) != 0
        return np.where(u[:, 0] < self.accuracy, tiger_right, ~tiger_right).astype(np.int64)

    def observation_likelihood(self, states: np.ndarray, action: int, observation: int):
        n = len(states)
        if action == INIT or (action != self.LISTEN and self.terminating):
            return np.full(n, float(observation == self.NOTHING))
        if action != self.LISTEN:
            return np.full(n, 0.5 if observation in (0, 1) else 0.0)
        if observation == self.NOTHING:
            return np.zeros(n)
        tiger_right = (states[:, 0] & np.uint64(1)) != 0
        match = tiger_right == bool(observation == self.HEAR_RIGHT)
        return np.where(match, self.accuracy, 1.0 - self.accuracy)

    def successors(self, states: np.ndarray, action: int):
        n = len(states)
        tiger_right = (states[:, 0] & np.uint64(1)) != 0
        rewards = self._reward(tiger_right, action)
        if action == self.LISTEN:
            return states[:, None, :].copy(), np.ones((n, 1)), rewards[:, None]
        done = np.uint64(2 if self.terminating else 0)
        nxt = np.empty((n, 2, 1), dtype=np.uint64)
        nxt[:, 0, 0] = done
        nxt[:, 1, 0] = done | np.uint64(1)
        return nxt, np.full((n, 2), 0.5), np.repeat(rewards[:, None], 2, axis=1)

    def observation_distribution(self, state: np.ndarray, action: int):
        state = np.asarray(state, dtype=np.uint64).reshape(1, -1)
        ids = np.arange(3, dtype=np.int64)
        probs = np.array([self.observation_likelihood(state, action, o)[0] for o in ids])
        keep = probs > 0
        return ids[keep], probs[keep]


def classic_tiger() -> Tiger:
    """Tiger as DESPOT and SARSOP use it: no termination, reset after opening."""
    return Tiger(terminating=False)


# ---------------------------------------------------------------------------------------
# RockSample

# Rock positions (x, y) and start cells of the standard instances (Smith & Simmons 2004, as
# laid out in the DESPOT benchmarks).
ROCKSAMPLE_LAYOUTS: dict[tuple[int, int], tuple[tuple[tuple[int, int], ...], tuple[int, int]]] = {
    (7, 8): (((2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6)), (0, 3)),
    (11, 11): (
        ((0, 3), (0, 7), (1, 8), (2, 4), (3, 3), (3, 8), (4, 3), (5, 8), (6, 1), (9, 3),
         (9, 9)),
        (0, 5),
    ),
}


def rocksample_layout(n: int, k: int, seed: int = 0):
    """Rock positions and start cell: the standard layout if there is one, else seeded."""
    if (n, k) in ROCKSAMPLE_LAYOUTS:
        return ROCKSAMPLE_LAYOUTS[(n, k)]
    if k > n * n:
        raise error("R002", "more rocks than grid cells", expected=f"k <= {n * n}", found=str(k))
    rng = np.random.default_rng(seed)
    cells = rng.choice(n * n, size=k, replace=False)
    return tuple((int(c % n), int(c // n)) for c in cells), (0, n // 2)


class RockSample:
    """RockSample(n, k): move on an n x n grid, sample good rocks (+10, bad -10), exit east (+10).

    Bumping into the north, south or west wall, or sampling where there is no rock, pays
    -100 and changes nothing (as in the DESPOT code). ``check i`` reports the rock's true
    quality with efficiency (1 + 2^(-d/d0)) / 2, d the Euclidean distance and d0 = 20.
    State word: bits 0..k-1 rock i good, bits 16..23 x, bits 24..31 y, bit 32 exited.
    Actions: 0 north, 1 east, 2 south, 3 west, 4 sample, 5+i check rock i.
    Observations: 0 bad, 1 good, 2 none.
    """

    NORTH, EAST, SOUTH, WEST, SAMPLE = 0, 1, 2, 3, 4
    BAD, GOOD, NONE = 0, 1, 2
    _EXIT = np.uint64(1 << 32)
    _XY_MASK = np.uint64(0xFFFF << 16)

    def __init__(self, n: int = 7, k: int = 8, half_efficiency_distance: float = 20.0,
                 seed: int = 0):
        if not 1 <= k <= 16 or not 1 <= n <= 255:
            raise error("R002", "RockSample size out of range",
                        expected="1 <= k <= 16 and 1 <= n <= 255", found=f"n={n}, k={k}")
        self.n, self.k = n, k
        rocks, start = rocksample_layout(n, k, seed)
        self.rock_pos = np.array(rocks, dtype=np.int64)
        self.start = start
        self.half_efficiency_distance = half_efficiency_distance
        self.num_actions = k + 5
        self.state_words = 1
        self.inapplicable_reward = 0.0
        self.r_max = 10.0
        # rock index at each cell (x, y), -1 where there is none
        self.rock_at = np.full((n, n), -1, dtype=np.int64)
        for i, (x, y) in enumerate(rocks):
            self.rock_at[x, y] = i

    # packing -------------------------------------------------------------------------
    def pack(self, x, y, rocks, exited=False) -> np.ndarray:
        x = np.asarray(x, dtype=np.uint64)
        y = np.asarray(y, dtype=np.uint64)
        word = np.asarray(rocks, dtype=np.uint64) | (x << np.uint64(16)) | (y << np.uint64(24))
        if exited:
            word = word | self._EXIT
        return np.atleast_1d(word).reshape(-1, 1)

    def unpack(self, states: np.ndarray):
        w = states[:, 0]
        x = ((w >> np.uint64(16)) & np.uint64(0xFF)).astype(np.int64)
        y = ((w >> np.uint64(24)) & np.uint64(0xFF)).astype(np.int64)
        return x, y, w & np.uint64((1 << self.k) - 1), (w & self._EXIT) != 0

    # protocol ------------------------------------------------------------------------
    def action_name(self, action: int) -> str:
        if action < 5:
            return ("north", "east", "south", "west", "sample")[action]
        return f"check-{action - 5}"

    def observation_name(self, observation: int) -> str:
        return ("bad", "good", "none")[observation]

    def describe_state(self, state: np.ndarray) -> str:
        x, y, rocks, exited = self.unpack(np.asarray(state, dtype=np.uint64).reshape(1, -1))
        bits = "".join("G" if (int(rocks[0]) >> i) & 1 else "b" for i in range(self.k))
        return f"at ({x[0]},{y[0]}) rocks {bits}" + (" exited" if exited[0] else "")

    def initial_belief(self) -> TableBelief:
        rocks = np.arange(1 << self.k, dtype=np.uint64)
        states = self.pack(np.full(len(rocks), self.start[0]), np.full(len(rocks), self.start[1]),
                           rocks)
        return TableBelief(states, np.full(len(rocks), 1.0 / len(rocks)))

    def true_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        return self.initial_belief().sample(1, rng)[0]

    def applicable(self, states: np.ndarray) -> np.ndarray:
        return np.ones((len(states), self.num_actions), dtype=bool)

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        return (states[:, 0] & self._EXIT) != 0

    def _transition(self, states: np.ndarray, action: int):
        """Deterministic successor and reward of every state."""
        x, y, rocks, _ = self.unpack(states)
        n = len(states)
        rewards = np.zeros(n)
        nxt = states.copy()
        w = nxt[:, 0]
        if action == self.EAST:
            at_edge = x + 1 >= self.n
            rewards[at_edge] = 10.0
            w[at_edge] |= self._EXIT
            w[~at_edge] += np.uint64(1 << 16)
        elif action in (self.NORTH, self.SOUTH, self.WEST):
            if action == self.NORTH:
                blocked, delta = y + 1 >= self.n, np.uint64(1 << 24)
            elif action == self.SOUTH:
                blocked, delta = y == 0, np.uint64(1 << 24)
            else:
                blocked, delta = x == 0, np.uint64(1 << 16)
            rewards[blocked] = -100.0
            if action == self.NORTH:
                w[~blocked] += delta
            else:
                w[~blocked] -= delta
        elif action == self.SAMPLE:
            rock = self.rock_at[np.minimum(x, self.n - 1), np.minimum(y, self.n - 1)]
            here = rock >= 0
            bit = np.where(here, np.left_shift(np.uint64(1), np.maximum(rock, 0).astype(np.uint64)),
                           np.uint64(0)).astype(np.uint64)
            good = (rocks & bit) != 0
            rewards[:] = np.where(here, np.where(good, 10.0, -10.0), -100.0)
            w &= ~bit
        return nxt, rewards

    def _efficiency(self, states: np.ndarray, rock: int) -> np.ndarray:
        x, y, _, _ = self.unpack(states)
        d = np.hypot(x - self.rock_pos[rock, 0], y - self.rock_pos[rock, 1])
        return 0.5 * (1.0 + np.power(2.0, -d / self.half_efficiency_distance))

    def _rock_good(self, states: np.ndarray, rock: int) -> np.ndarray:
        return ((states[:, 0] >> np.uint64(rock)) & np.uint64(1)) != 0

    def observe(self, states: np.ndarray, action: int, seeds: np.ndarray) -> np.ndarray:
        if action == INIT or action < 5:
            return np.full(len(states), self.NONE, dtype=np.int64)
        rock = action - 5
        u = uniforms(seeds, 1)[:, 0]
        good = self._rock_good(states, rock)
        return np.where(u < self._efficiency(states, rock), good, ~good).astype(np.int64)

    def step(self, states: np.ndarray, action: int, seeds: np.ndarray) -> StepBatch:
        nxt, rewards = self._transition(states, action)
        obs = self.observe(nxt, action, seeds)
        return StepBatch(nxt, rewards, obs, self.is_terminal(nxt),
                         np.zeros(len(states), dtype=np.int32))

    def observation_likelihood(self, states: np.ndarray, action: int, observation: int):
        if action == INIT or action < 5:
            return np.full(len(states), float(observation == self.NONE))
        if observation == self.NONE:
            return np.zeros(len(states))
        rock = action - 5
        good = self._rock_good(states, rock)
        eff = self._efficiency(states, rock)
        return np.where(good == bool(observation == self.GOOD), eff, 1.0 - eff)

    def successors(self, states: np.ndarray, action: int):
        nxt, rewards = self._transition(states, action)
        return nxt[:, None, :], np.ones((len(states), 1)), rewards[:, None]

    def observation_distribution(self, state: np.ndarray, action: int):
        state = np.asarray(state, dtype=np.uint64).reshape(1, -1)
        if action == INIT or action < 5:
            return np.array([self.NONE], dtype=np.int64), np.array([1.0])
        ids = np.array([self.BAD, self.GOOD], dtype=np.int64)
        probs = np.array([self.observation_likelihood(state, action, int(o))[0] for o in ids])
        keep = probs > 0
        return ids[keep], probs[keep]

    def east_policy_action(self) -> int:
        return self.EAST


# ---------------------------------------------------------------------------------------
# A random tabular model, for differential tests of beliefs and solvers


class TableModel:
    """A random enumerable POMDP from explicit tables (seeded), with awkward corners.

    ``k`` successor columns per (action, state) may repeat a successor (beliefs must merge
    them); one state is terminal; observations are noisy in every state; the INIT
    observation is informative too. States are packed as ``id * 7 + 3`` so that code
    relying on states being small integers would fail.
    """

    def __init__(self, S: int = 6, A: int = 3, num_obs: int = 3, k: int = 3, seed: int = 0,
                 terminal: bool = True):
        rng = np.random.default_rng(seed)
        self.S, self.num_actions, self.O = S, A, num_obs
        self.state_words = 1
        self.inapplicable_reward = -5.0
        self.next = rng.integers(0, S, size=(A, S, k))
        self.next[:, :, 1] = self.next[:, :, 0]  # a duplicate successor in every row
        self.P = rng.dirichlet(np.ones(k), size=(A, S))
        self.R = rng.normal(0, 3, size=(A, S, k)).round(2)
        self.Z = rng.dirichlet(np.ones(num_obs), size=(A + 1, S))  # row A is INIT
        self.terminal_id = S - 1 if terminal else -1
        support = np.arange(min(3, S - 1))
        self.b0 = (support, rng.dirichlet(np.ones(len(support))))
        self.allowed = rng.random((S, A)) < 0.85
        self.allowed[:, 0] = True
        self.r_max = float(self.R.max())

    def _ids(self, states):
        return ((states[:, 0] - np.uint64(3)) // np.uint64(7)).astype(np.int64)

    def _pack(self, ids):
        return (np.asarray(ids, dtype=np.uint64) * np.uint64(7) + np.uint64(3)).reshape(-1, 1)

    def action_name(self, action):
        return f"a{action}"

    def observation_name(self, observation):
        return f"o{observation}"

    def describe_state(self, state):
        return f"s{self._ids(np.asarray(state, dtype=np.uint64).reshape(1, -1))[0]}"

    def initial_belief(self):
        return TableBelief(self._pack(self.b0[0]), self.b0[1])

    def applicable(self, states):
        return self.allowed[self._ids(states)]

    def is_terminal(self, states):
        return self._ids(states) == self.terminal_id

    def _zrow(self, action):
        return self.num_actions if action == INIT else action

    def successors(self, states, action):
        ids = self._ids(states)
        ok = self.allowed[ids, action]
        nxt = np.where(ok[:, None], self.next[action, ids], ids[:, None])
        probs = np.where(ok[:, None], self.P[action, ids], 0.0)
        probs[~ok, 0] = 1.0
        rewards = np.where(ok[:, None], self.R[action, ids], self.inapplicable_reward)
        return self._pack(nxt.reshape(-1)).reshape(len(ids), -1, 1), probs, rewards

    def step(self, states, action, seeds):
        ids = self._ids(states)
        u = uniforms(seeds, 2)
        nxt, probs, rewards = self.successors(states, action)
        col = np.minimum((u[:, :1] >= np.cumsum(probs, axis=1)).sum(axis=1), probs.shape[1] - 1)
        rows = np.arange(len(ids))
        ok = self.allowed[ids, action]
        nxt_states = nxt[rows, col]
        obs = self._sample_obs(nxt_states, action, u[:, 1])
        outcomes = np.where(ok, col, -1).astype(np.int32)
        return StepBatch(nxt_states, rewards[rows, col], obs, self.is_terminal(nxt_states), outcomes)

    def _sample_obs(self, states, action, u):
        z = self.Z[self._zrow(action), self._ids(states)]
        return np.minimum((u[:, None] >= np.cumsum(z, axis=1)).sum(axis=1), self.O - 1).astype(np.int64)

    def observe(self, states, action, seeds):
        return self._sample_obs(states, action, uniforms(seeds, 2)[:, 1])

    def observation_likelihood(self, states, action, observation):
        if not 0 <= observation < self.O:
            return np.zeros(len(states))
        return self.Z[self._zrow(action), self._ids(states), observation]

    def observation_distribution(self, state, action):
        z = self.Z[self._zrow(action), self._ids(np.asarray(state, dtype=np.uint64).reshape(1, -1))[0]]
        return np.arange(self.O, dtype=np.int64), z.copy()
