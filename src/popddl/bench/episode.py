"""One bench trial on the simulated tabletop, and the preparation shared by all trials.

``prepare`` generates the demonstrations and runs the learner once per domain variant the
chosen methods need; ``run_trial`` plays one (method, task, trial): sample the scene from
the world seed, perceive it, generate the problem (:mod:`popddl.problems`), compile it,
and run the closed loop (:mod:`popddl.execution`) against :class:`TabletopEnvironment`.

The parts this needs from other packages are looked up when used; a missing one is a
clear error naming it (never a silent fallback).
"""

from __future__ import annotations

import importlib
import tempfile
from pathlib import Path

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.execution import Agent, run_episode
from popddl.execution.outcome import EpisodeResult, episode_outcome
from popddl.problems import Scene, generate_problem, load_prior
from popddl.tabletop.environment import TabletopEnvironment, sample_scene
from popddl.util.io import atomic_write_text


def _need(module: str, attr: str):
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError):
        raise PopddlError(
            Diagnostic(
                "error",
                "B030",
                f"the bench needs {module}.{attr}, which this build lacks",
                expected=f"{module}.{attr}",
                found="missing",
            )
        ) from None


class DetReplanner:
    """The UniDomain*-style planner: a deterministic, fully observable PDDL problem rebuilt
    from the current perception at every step, solved by Monte Carlo tree search (UCT with
    a uniform rollout policy, i.e. POMCP on a single known state).

    Every perceived fact is taken at face value: 1 is true, 0 and unknown are false (a
    fully observable model has no belief). Rebuilding and grounding the problem is part of
    this method's planning time, as re-planning is for the paper's baseline.
    """

    def __init__(
        self, domain, goal_text: str, env, agent_model, load_model, settings: dict, objects: dict
    ):
        self.domain = domain
        self.goal = goal_text
        self.env = env
        self.agent_model = agent_model
        self.load_model = load_model
        self.settings = settings
        self.objects = objects
        self.trials = settings.get("trials")
        self.work: list[int] = []  # UCT simulations per decision

    def __call__(self, belief, rng):
        from popddl.belief import ParticleBelief
        from popddl.solvers.pomcp import Pomcp, PomcpConfig

        visual = self.env.last_visual or dict(self.env.initial_scene.visual_state)
        seen = {k: (1 if v == 1 else 0) for k, v in visual.items()}
        scene = Scene.from_dict({"objects": self.objects, "visual_state": seen}, "perception")
        gen = generate_problem(self.domain, scene, self.goal, None, partially_observable=())
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "problem.pddl"
            path.write_text(gen.text(), encoding="utf-8")
            model = self.load_model(str(path), str(path))
        s = self.settings
        sims = self.trials
        cfg = PomcpConfig(
            c=100.0,
            depth=30,
            time_per_move=s.get("time_per_move"),
            trials=sims,
            clock=s.get("clock", "wall"),
            particles=1,
        )
        planner = Pomcp(model, cfg)
        start = ParticleBelief.initial(model, 1, rng)
        name = model.action_name(planner.plan(start, rng))
        self.work.append(int(planner.stats.simulations))
        return self.agent_model.action_index(name)


def s_adapt(settings: dict) -> bool:
    return bool(settings.get("adapt", True))


def prepare(config, out: Path, methods) -> dict:
    """Demonstrations and learned domains, once per variant: ``{variant: {domain, prior}}``."""
    variants = sorted({m.domain_variant for m in methods} - {"reference", "llm"})
    work = Path(out) / "artifacts"  # demonstrations and learned domains, kept for inspection
    work.mkdir(parents=True, exist_ok=True)
    artifacts: dict = {"work": str(work)}
    if variants:
        generate_demos = _need("popddl.tabletop.demos", "generate_dataset")
        learn = _need("popddl.learn.pipeline", "learn")
        options_cls = _need("popddl.learn.options", "LearnOptions")
        dataset = work / "demos"
        generate_demos(dataset, seed=config.seed, workers=1)
        flags = {
            "full": {},
            "open-pass": {"open_pass": True},
            "no-active-obs": {"no_active_obs": True},
            "deterministic": {"deterministic": True},
        }
        for v in variants:
            run_dir = work / f"learn-{v}"
            learn(dataset, run_dir, options_cls(**flags[v]))
            prior = run_dir / "initial_state_prior.json"
            artifacts[v] = {
                "domain": str(run_dir / "domain.pddl"),
                "prior": str(prior) if prior.exists() else None,
            }
    llm_methods = [m for m in methods if m.planner == "llm"]
    if llm_methods:
        dataset = work / "demos"
        if not dataset.is_dir():
            _need("popddl.tabletop.demos", "generate_dataset")(dataset, seed=config.seed, workers=1)
        full = work / "learn-full"  # pomdp_coder* reads its records from a learned run
        reuse = {"learn_run": full} if (full / "stages").is_dir() else {}
        for m in llm_methods:
            # found by name in the method registry: the bench imports no LLM code
            prepare_method = _need(*m.prepare_hook.split(":"))
            artifacts[m.id] = prepare_method(m.id, dataset, work / m.id, **reuse)
    if any(m.domain_variant == "reference" for m in methods):
        reference_domain = _need("popddl.tabletop.domain", "reference_domain")
        from popddl.lang.writer import write

        path = work / "reference-domain.pddl"
        text = reference_domain()
        atomic_write_text(path, text if isinstance(text, str) else write(text))
        artifacts["reference"] = {"domain": str(path), "prior": None}
    return artifacts


def run_trial(job, artifacts: dict) -> EpisodeResult:
    if job.method.planner == "llm":
        return _need(*job.method.trial_hook.split(":"))(job, artifacts)
    from popddl.bench.planners import make_despot
    from popddl.lang import parse_file
    from popddl.tabletop.perception import HIDDEN_PREDICATES
    from popddl.tabletop.tasks import RewardScheme, get_task
    from popddl.tabletop.world import World

    load_model = _need("popddl.ground", "load_model")
    task = get_task(job.task.id)
    world_rng = np.random.default_rng(job.world_seed)
    drawn: dict = {}
    world = World(sample_scene(task, world_rng, job.settings, drawn), world_rng)
    scene_obs = world.observe_initial()
    scene = Scene.from_dict(
        {"objects": dict(scene_obs.objects), "visual_state": dict(scene_obs.visual_state)},
        f"{job.task.id} trial {job.trial}",
    )
    art = artifacts[job.method.domain_variant]
    # a Dask run ships the parsed domain and prior once (bench.executors.ship_artifacts)
    if "parsed_domain" in art:
        domain, prior = art["parsed_domain"], art["parsed_prior"]
    else:
        domain = parse_file(art["domain"]).domains[0]
        prior = load_prior(art["prior"]) if art.get("prior") else None
    gen = generate_problem(domain, scene, task.goal_pddl(world.state), prior)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "problem.pddl"
        path.write_text(gen.text(), encoding="utf-8")
        model = load_model(str(path), str(path))
    if s_adapt(job.settings) and job.method.planner != "det-mcts":
        from popddl.execution.adaptation import AdaptedModel

        model = AdaptedModel(model)
    rng = np.random.default_rng(job.planner_seed)
    s = job.settings
    from popddl.belief import ParticleBelief

    env = TabletopEnvironment(world, task, RewardScheme(), HIDDEN_PREDICATES, scene_obs)
    s = resolve_settings(s, job.method.id, job.task.id)
    if job.method.planner == "det-mcts":
        planner = DetReplanner(
            domain, task.goal_pddl(world.state), env, model, load_model, s, dict(scene_obs.objects)
        )
    else:
        planner = make_despot(
            model,
            K=s["K"],
            D=s["D"],
            rollout_depth=s["rollout_depth"],
            time_per_move=s.get("time_per_move"),
            trials=s.get("trials"),
            clock=s.get("clock", "wall"),
            gamma=s.get("gamma", 0.99),
            exploit=s.get("exploit", 0.9),
            useful_only=s.get("useful_only", True),
            rollout=s.get("rollout", "belief"),
            step_limit=task.step_limit,
            defer_report=s.get("defer_report", True),
        )
    particles = s.get("particles", max(s["K"], 1000))
    agent = Agent(model, ParticleBelief.initial(model, particles, rng), planner, rng)
    # The loop charges no latency; the bench charges the work done (reproducible), below.
    trace = run_episode(agent, env, task.step_limit, latency_cost=0.0)  # the world's limit
    goal = task.goal_holds(world.state)
    outcome, why = episode_outcome(env.reported, goal, env.irreversible, task.step_limit)
    work = list(planner.work)
    charged = charged_latency(job.method.id, job.task.id, work, trace, s)
    total, discounted = charge(trace, charged)
    return EpisodeResult(
        job.method.id,
        job.task.id,
        job.trial,
        job.world_seed,
        outcome,
        outcome == "success",
        len(trace.steps),
        task.progress(env.steps),
        total,
        discounted,
        trace.planning_times,
        trace.observation_calls,
        why,
        [],
        [st.action for st in trace.steps],
        work=work,
        charged_latency=charged,
        goal_at_start=drawn["goal_at_start"],
    )


def resolve_settings(settings: dict, method: str, task_id: str) -> dict:
    """``settings`` with the default budget (``trials: "auto"``) made a number for this
    method and task (:data:`popddl.bench.latency.AUTO_TRIALS`)."""
    from popddl.bench.latency import auto_trials

    if settings.get("trials") != "auto":
        return settings
    profile = settings.get("profile", "default")
    return {**settings, "trials": auto_trials(method, task_id, profile)}


def charged_latency(
    method: str, task_id: str, work: list[int], trace, settings: dict
) -> list[float]:
    """Seconds of planning latency charged per step: from the work done, not the clock."""
    from popddl.bench.latency import work_latency

    calls = [bool(st.consulted) for st in trace.steps]
    return [
        work_latency(method, task_id, n, c, settings)
        for n, c in zip(work[: len(calls)], calls, strict=True)
    ]


def charge(trace, charged: list[float], discount: float = 0.95) -> tuple[float, float]:
    """The episode's return and discounted return with ``charged`` seconds paid per step."""
    total = discounted = 0.0
    g = 1.0
    for st, c in zip(trace.steps, charged, strict=True):
        r = st.reward - c
        total += r
        discounted += g * r
        g *= discount
    return total, discounted
