"""A stand-in trial for runner and CLI tests: the Tiger closed loop, seeded from the job.

It exercises the real runner, agent, loop and result plumbing on a toy model; the tabletop
trial itself needs the world, the learner and the grounder.
"""

import numpy as np

from popddl.belief import ParticleBelief
from popddl.bench.metrics import EpisodeResult
from popddl.bench.planners import make_despot
from popddl.execution import Agent, ModelEnvironment, run_episode
from popddl.solvers.toys import Tiger

INTERRUPT_AT: list[int] = []


def tiger_trial(job, artifacts):
    if INTERRUPT_AT and job.trial == INTERRUPT_AT[0]:
        raise KeyboardInterrupt
    model = Tiger()
    world_rng = np.random.default_rng(job.world_seed)
    env = ModelEnvironment(model, model.true_initial_state(world_rng), world_rng)
    rng = np.random.default_rng(job.planner_seed)
    planner = make_despot(model, K=50, D=10, time_per_move=None, trials=30)
    agent = Agent(model, ParticleBelief.initial(model, 200, rng), planner, rng)
    trace = run_episode(agent, env, job.task.max_steps, latency_cost=0.0)
    opened = [s for s in trace.steps if s.action.startswith("open")]
    success = bool(opened) and opened[-1].feedback.reward > 0
    outcome = "success" if success else ("false_report" if opened else "step_limit")
    return EpisodeResult(
        job.method.id,
        job.task.id,
        job.trial,
        job.world_seed,
        outcome,
        success,
        len(trace.steps),
        1.0 if success else 0.0,
        trace.total_reward,
        trace.discounted_reward,
        trace.planning_times,
        trace.observation_calls,
        outcome,
        [],
        [s.action for s in trace.steps],
    )


def no_prepare(config, out, methods):
    return {}
