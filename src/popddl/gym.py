"""A Gymnasium environment over any popddl model (optional extra ``popddl[gym]``).

    import gymnasium as gym
    import popddl.gym  # registers "popddl/Pomdp-v0"
    env = gym.make("popddl/Pomdp-v0", domain="examples/tiger/domain.pddl",
                   problem="examples/tiger/problem.pddl")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The model is the environment: the hidden state is drawn from the problem's true initial
state (``:init``, else the initial belief), ``step`` samples successor, reward and
observation with the model's own kernels, and every draw comes from the environment's
seeded ``numpy.random.Generator`` (``reset(seed=...)``). ``domain`` may also be a
``.pomdp`` or ``.pomdpx`` file (``problem`` omitted). Without the import,
``gym.make("popddl.gym:popddl/Pomdp-v0", ...)`` imports the module first (Gymnasium 1.x
has no plugin hook).

Spaces: ``Discrete(num_actions)`` for actions, in the model's ground action order
(``env.unwrapped.action_names``); ``Discrete(n)`` for observations, over the observations
that can occur (the initial one included), enumerated from the states reachable from b0
(``observation_names`` lists them). ``terminated``: the successor satisfies the goal;
``truncated``: ``max_steps`` steps were taken. ``info["action_mask"]`` says which actions
the state allows (an inapplicable action leaves the state unchanged and pays the model's
``inapplicable_reward``, as everywhere in popddl).
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from popddl.diagnostics import error
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds

ENV_ID = "popddl/Pomdp-v0"


class PopddlEnv(gymnasium.Env):
    metadata: ClassVar[dict] = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, domain, problem=None, *, fmt: str = "auto", max_steps: int = 90,
                 max_states: int = 100_000, render_mode: str | None = None, model=None):
        from popddl.solvers.bounds import StateIndex

        if model is None:
            from popddl.interop import load_any

            model = load_any(str(domain), None if problem is None else str(problem), fmt=fmt)
        self.model = model
        if max_steps < 1:
            raise error("E001", "max_steps must be positive", expected=">= 1",
                        found=str(max_steps))
        self.max_steps = int(max_steps)
        if render_mode not in (None, "ansi"):
            raise error("E002", "unknown render mode", expected="None or 'ansi'",
                        found=str(render_mode))
        self.render_mode = render_mode
        states = StateIndex.reachable(model, max_states).states
        ids: dict[int, int] = {}
        for s in states:
            for a in [INIT, *range(model.num_actions)]:
                for o in model.observation_distribution(s, a)[0]:
                    ids.setdefault(int(o), len(ids))
        self._obs_index = ids
        self.observation_names = [model.observation_name(o) for o in ids]
        self.action_names = [model.action_name(a) for a in range(model.num_actions)]
        self.action_space = spaces.Discrete(model.num_actions)
        self.observation_space = spaces.Discrete(len(ids))
        self._state = None
        self._steps = 0
        self._last = None

    def _observation(self, obs_id: int) -> int:
        try:
            return self._obs_index[int(obs_id)]
        except KeyError:  # cannot happen for a model that keeps its protocol
            raise error("E003", "the model produced an observation outside its enumeration",
                        found=str(obs_id)) from None

    def _info(self) -> dict:
        mask = self.model.applicable(self._state[None, :])[0]
        return {"action_mask": mask.astype(np.int8), "steps": self._steps}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        if hasattr(self.model, "true_initial_state"):
            self._state = np.asarray(self.model.true_initial_state(rng), dtype=np.uint64)
        else:
            self._state = self.model.initial_belief().sample(1, rng)[0]
        self._steps = 0
        o = self.model.observe(self._state[None, :], INIT, draw_seeds(rng, 1))[0]
        self._last = ("reset", None, int(o))
        return self._observation(o), self._info()

    def step(self, action):
        if self._state is None:
            raise error("E004", "step() before reset()", expected="env.reset() first")
        if not self.action_space.contains(action):
            raise error("E005", "action outside the action space",
                        expected=f"an integer in 0 .. {self.action_space.n - 1}",
                        found=repr(action))
        a = int(action)
        out = self.model.step(self._state[None, :], a, draw_seeds(self.np_random, 1))
        self._state = out.next_states[0]
        self._steps += 1
        terminated = bool(out.terminal[0])
        truncated = not terminated and self._steps >= self.max_steps
        o = int(out.observations[0])
        self._last = ("step", a, o)
        return (self._observation(o), float(out.rewards[0]), terminated, truncated,
                self._info())

    def render(self):
        if self.render_mode != "ansi" or self._last is None:
            return None
        kind, a, o = self._last
        state = (self.model.describe_state(self._state) if hasattr(self.model, "describe_state")
                 else str(int(self._state[0])))
        what = "reset" if kind == "reset" else f"{self.action_names[a]}"
        return f"{what} -> {self.model.observation_name(o)} | state {state}"


def register_envs() -> None:
    """Register ``popddl/Pomdp-v0`` (idempotent; importing this module calls it)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="popddl.gym:PopddlEnv")


register_envs()
