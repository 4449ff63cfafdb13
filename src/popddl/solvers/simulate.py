"""The episode runner: a planner acting in a model that is also its own environment.

The true state of each episode is drawn from b0 (the problem's ``:init-belief``) with the
episode's environment Generator (``true_state="belief"``, the default), or is the model's
``true_initial_state`` (the problem's ``:init``; ``true_state="init"``); each step the
planner picks an action for the current belief, the model
samples the true successor, reward and observation, and the belief is updated with the
action and observation only (the runner never shows the planner the state). An episode
ends when the true successor is terminal (the goal) or after ``max_steps``.

Randomness: ``seed`` is split by ``numpy.random.SeedSequence`` into one environment, one
planner and one belief Generator per episode, so episode i is reproducible on its own.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from popddl.belief.exact import ExactBelief
from popddl.belief.particle import ParticleBelief
from popddl.diagnostics import PopddlError
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds


@dataclass
class StepTrace:
    episode: int
    step: int
    action: int
    action_name: str
    observation: int
    observation_name: str
    reward: float
    belief: str
    planning_time: float
    warning: str | None = None
    belief_object: object = None  # the belief itself, for displays (popddl run --verbose)


@dataclass
class EpisodeResult:
    total_return: float
    discounted_return: float
    steps: int
    planning_times: list[float] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    reached_terminal: bool = False


@dataclass
class Summary:
    episodes: int
    mean_return: float
    se_return: float
    mean_discounted_return: float
    se_discounted_return: float
    mean_steps: float
    planning_time_per_step: dict
    warnings: int = 0

    def to_json(self) -> dict:
        return {
            "episodes": self.episodes,
            "mean_return": self.mean_return,
            "se_return": self.se_return,
            "mean_discounted_return": self.mean_discounted_return,
            "se_discounted_return": self.se_discounted_return,
            "mean_steps": self.mean_steps,
            "planning_time_per_step": self.planning_time_per_step,
            "warnings": self.warnings,
        }


def initial_belief(model, kind: str = "auto", particles: int = 2000,
                   rng: np.random.Generator | None = None, exact_limit: int = 100_000):
    """An exact belief when the model is enumerable and b0's support is small, else particles."""
    if kind not in ("auto", "exact", "particle"):
        raise ValueError(f"belief kind must be auto, exact or particle, not {kind!r}")
    if kind in ("auto", "exact") and hasattr(model, "successors"):
        try:
            return ExactBelief.initial(model, limit=exact_limit)
        except PopddlError:
            if kind == "exact":
                raise
    if rng is None:
        raise ValueError("a particle belief needs a Generator")
    return ParticleBelief.initial(model, particles, rng)


def run_episode(model, planner, belief, *, gamma: float, max_steps: int,
                env_rng: np.random.Generator, plan_rng: np.random.Generator,
                belief_rng: np.random.Generator, episode: int = 0,
                on_step: Callable[[StepTrace], None] | None = None,
                true_state: str = "belief") -> EpisodeResult:
    state = true_start_state(model, true_state, env_rng)
    result = EpisodeResult(0.0, 0.0, 0)
    # the initial observation (``:last-action init``) conditions b0 before the first plan
    o0 = int(model.observe(state, INIT, draw_seeds(env_rng, 1))[0])
    belief = belief.update(model, INIT, o0, belief_rng, step=f"episode {episode} > init")
    _note(result, belief)
    discount = 1.0
    for t in range(max_steps):
        if model.is_terminal(state)[0]:
            result.reached_terminal = True
            break
        start = time.perf_counter()
        action = int(planner.plan(belief, plan_rng))
        elapsed = time.perf_counter() - start
        batch = model.step(state, action, draw_seeds(env_rng, 1))
        reward = float(batch.rewards[0])
        obs = int(batch.observations[0])
        result.total_return += reward
        result.discounted_return += discount * reward
        discount *= gamma
        result.steps += 1
        result.planning_times.append(elapsed)
        state = batch.next_states
        warning = None
        if not batch.terminal[0]:
            belief = belief.update(model, action, obs, belief_rng,
                                   step=f"episode {episode} > step {t + 1}")
            warning = _note(result, belief)
        if on_step is not None:
            on_step(StepTrace(episode, t + 1, action, model.action_name(action), obs,
                              model.observation_name(obs), reward,
                              belief.summary(model) if hasattr(belief, "summary") else "",
                              elapsed, warning, belief))
        if batch.terminal[0]:
            result.reached_terminal = True
            break
    return result


TRUE_STATES = ("belief", "init")


def true_start_state(model, true_state: str, rng: np.random.Generator) -> np.ndarray:
    """``(1, state_words)``: the episode's hidden start state. ``"belief"`` draws it from
    b0 with ``rng``; ``"init"`` takes the model's ``true_initial_state`` (the problem's
    ``:init``; a model without one falls back to a draw from b0)."""
    if true_state not in TRUE_STATES:
        raise ValueError(f"true_state must be one of {', '.join(TRUE_STATES)}, not {true_state!r}")
    true_init = getattr(model, "true_initial_state", None) if true_state == "init" else None
    if true_init is not None:
        return np.asarray(true_init(rng), dtype=np.uint64).reshape(1, -1)
    return np.asarray(model.initial_belief().sample(1, rng), dtype=np.uint64).reshape(1, -1)


def _note(result: EpisodeResult, belief) -> str | None:
    recovery = getattr(belief, "recovery", None)
    if recovery is None:
        return None
    result.warnings.append(recovery.message)
    return recovery.message


def run_episodes(model, make_planner: Callable[[], object], *, episodes: int, seed: int,
                 gamma: float, max_steps: int, belief: str = "auto", particles: int = 2000,
                 on_step: Callable[[StepTrace], None] | None = None,
                 on_warning: Callable[[str], None] | None = None,
                 true_state: str = "belief") -> tuple[Summary, list[EpisodeResult]]:
    planner = make_planner()
    warmup = getattr(planner, "warmup", None)
    if warmup is not None:  # compile kernels before the clock starts on the first move
        warmup()
    results = []
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(episodes)):
        env_rng, plan_rng, belief_rng = (np.random.default_rng(s) for s in child.spawn(3))
        b0 = initial_belief(model, belief, particles, belief_rng)
        r = run_episode(model, planner, b0, gamma=gamma, max_steps=max_steps, env_rng=env_rng,
                        plan_rng=plan_rng, belief_rng=belief_rng, episode=i, on_step=on_step,
                        true_state=true_state)
        if on_warning is not None:
            for w in r.warnings:
                on_warning(f"episode {i}: warning[R101]: {w}")
        results.append(r)
    return summarize(results), results


def summarize(results: list[EpisodeResult]) -> Summary:
    n = len(results)
    ret = np.array([r.total_return for r in results])
    disc = np.array([r.discounted_return for r in results])
    steps = np.array([r.steps for r in results])
    times = np.array([t for r in results for t in r.planning_times])

    def se(x):
        return float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else 0.0

    return Summary(
        episodes=n,
        mean_return=float(ret.mean()) if n else 0.0,
        se_return=se(ret),
        mean_discounted_return=float(disc.mean()) if n else 0.0,
        se_discounted_return=se(disc),
        mean_steps=float(steps.mean()) if n else 0.0,
        planning_time_per_step={
            "median": float(np.median(times)) if len(times) else 0.0,
            "max": float(times.max()) if len(times) else 0.0,
        },
        warnings=sum(len(r.warnings) for r in results),
    )
