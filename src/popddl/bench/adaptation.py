"""The online-adaptation experiment (paper, appendix "Online Adaptation").

At test time grasping blocks in the right (green) drawer degrades (success 0.2 instead of
the world's usual rate, :func:`popddl.tabletop.skills.right_drawer_grasps_unreliable`).
PO-PDDL plans with the learned domain and the closed loop's :class:`AdaptedModel`: each
executed step updates the posterior of its ground action taking effect. We run the paper's
task, ``block_in_drawer`` (one block on a drawer's top, so the block in either drawer
will do; ``task_id="cups_then_blocks"`` is the earlier setting, blocks into one drawer) in
scenes where the blocks start in different drawers, with a longer step limit,
and record after every step the estimated success probability of each grasp action the
agent tried. The plot shows the right-drawer grasp's estimate falling with each failure
and the moment the planner turns to the left drawer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from popddl.bench.figure import matplotlib_available, write_adaptation_plot
from popddl.util.io import atomic_write_json, atomic_write_text

GRASP = "pick_up_object_in_object_on_"


def run_adaptation(
    artifacts: dict,
    out: Path,
    seed: int = 0,
    time_per_move: float | None = None,
    max_steps: int = 25,
    episodes: int = 3,
    gamma: float = 0.99,
    budget: str | None = None,
    task_id: str = "block_in_drawer",
    provenance_info: dict | None = None,
) -> dict:
    """``budget``: the search budget per decision (``trials:N``, ``time:S``, ``cpu:S``);
    default the bench's calibrated work for PO-PDDL on the task (reproducible);
    ``time_per_move`` is the deprecated ``time:S``."""
    from popddl.belief import ParticleBelief
    from popddl.bench.episode import _need
    from popddl.bench.latency import auto_trials
    from popddl.bench.planners import make_despot
    from popddl.execution import Agent, run_episode
    from popddl.execution.adaptation import AdaptedModel
    from popddl.lang import parse_file
    from popddl.problems import Scene, generate_problem, load_prior
    from popddl.solvers.budget import Budget, parse_budget
    from popddl.tabletop.environment import TabletopEnvironment
    from popddl.tabletop.perception import HIDDEN_PREDICATES
    from popddl.tabletop.skills import right_drawer_grasps_unreliable
    from popddl.tabletop.tasks import RewardScheme, get_task
    from popddl.tabletop.world import World

    if time_per_move is not None:
        chosen = Budget("time", float(time_per_move))
    elif budget is None or budget == "trials:auto":
        chosen = Budget("trials", auto_trials("po-pddl", task_id))
    else:
        chosen = parse_budget(budget)
    load_model = _need("popddl.ground", "load_model")
    task = get_task(task_id)
    art = artifacts["full"]
    domain = parse_file(art["domain"]).domains[0]
    prior = load_prior(art["prior"]) if art.get("prior") else None
    runs = []
    trial = 0
    while len(runs) < episodes and trial < 200:
        rng = np.random.default_rng(np.random.SeedSequence([seed, 77, trial]))
        trial += 1
        state = task.sample_initial(rng)
        drawers = {state.place(b) for b in ("blue_block", "red_block")}
        if len(drawers) < 2:
            continue  # the switch needs a block in each drawer
        world = World(state, rng, right_drawer_grasps_unreliable())
        scene_obs = world.observe_initial()
        scene = Scene.from_dict(
            {"objects": dict(scene_obs.objects), "visual_state": dict(scene_obs.visual_state)}
        )
        gen = generate_problem(domain, scene, task.goal_pddl(world.state), prior)
        path = out / "artifacts" / f"adaptation-problem-{len(runs)}.pddl"
        atomic_write_text(path, gen.text())
        model = AdaptedModel(load_model(str(path), str(path)))
        prng = np.random.default_rng(np.random.SeedSequence([seed, 78, trial]))
        planner = make_despot(model, **chosen.solver_fields(), gamma=gamma, step_limit=max_steps)
        agent = Agent(model, ParticleBelief.initial(model, 1000, prng), planner, prng)
        env = TabletopEnvironment(world, task, RewardScheme(), HIDDEN_PREDICATES, scene_obs)
        series: dict[str, list[float]] = {}
        actions: list[str] = []

        def on_step(rec, agent=agent, model=model, series=series, actions=actions):
            actions.append(rec.action)
            tried = {a for a in actions if GRASP in a}
            for a in tried:
                series.setdefault(a, [])
            for a, values in series.items():
                i = model.inner.action_index(a)
                p = model.success_probability(i)
                values.append(float(p) if p == p else None)  # None: no estimate yet (JSON null)

        trace = run_episode(agent, env, max_steps, on_step=on_step)
        # pad series that started late so every curve has one value per step
        for a, values in series.items():
            series[a] = [None] * (len(actions) - len(values)) + values
        first_left = next(
            (i + 1 for i, a in enumerate(actions) if "on_left" in a and GRASP in a), None
        )
        right_fails = sum(
            1
            for i, a in enumerate(actions)
            if "on_right" in a and GRASP in a and not trace.steps[i].feedback.success
        )
        runs.append(
            {
                "trial": trial - 1,
                "actions": actions,
                "success_estimates": series,
                "right_grasp_failures": right_fails,
                "first_left_grasp_step": first_left,
                "success": bool(env.reported and task.goal_holds(world.state)),
                "reward": trace.total_reward,
            }
        )
    result = {
        "setting": "right-drawer grasps succeed with probability 0.2 at test time",
        "task": task_id,
        "budget": str(chosen),
        "max_steps": max_steps,
        "seed": seed,
        "gamma": gamma,
        "provenance": provenance_info or {},
        "runs": runs,
    }
    atomic_write_json(out / "adaptation.json", result)
    if runs and matplotlib_available():
        # the run that shows adaptation most: the most failed right-drawer grasps
        best = max(runs, key=lambda r: (r["right_grasp_failures"], len(r["success_estimates"])))
        write_adaptation_plot(
            out / "adaptation.png",
            list(range(1, len(best["actions"]) + 1)),
            best["success_estimates"],
            f"Online adaptation on {task_id}: estimated grasp success\n"
            f"(right-drawer grasps degraded to 0.2; run {best['trial']}, budget {chosen})",
        )
    return result
