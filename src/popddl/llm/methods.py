"""The two bench methods that need a model: VLM-Planner and pomdp_coder*.

Both follow the bench's method interface: ``prepare(dataset_dir, work_dir)`` once per
bench run (its result must be JSON-friendly; it is handed back to every trial), and
``run_trial(job, prepared)`` for one (task, trial) on the simulated tabletop
(:class:`popddl.tabletop.environment.TabletopEnvironment`), returning an
:class:`popddl.execution.outcome.EpisodeResult`. The bench's method registry
(:mod:`popddl.bench.methods`) names :func:`prepare_llm_method` and :func:`run_llm_trial` as
``"popddl.llm.methods:..."`` and imports them only when a run selects one of
``LLM_METHOD_IDS``; this module never imports the bench (see ``docs/architecture.md``).

``VLMPlannerMethod``
    At every step the model picks the next skill from the current scene description, the
    history of the episode and the demonstrations (:class:`popddl.llm.planner.VLMPlanner`),
    or says the task is done (the world's report skill).
``PomdpCoderMethod``
    The model writes the POMDP as Python (:mod:`popddl.llm.coder`) from the demonstration
    records, repaired by coverage; the trial plans on it with a particle belief.

Without a configured endpoint (and no client passed in) either one raises M070 before any
work.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from popddl.diagnostics import PopddlError
from popddl.llm.errors import llm_error
from popddl.util.io import atomic_write_json, atomic_write_text

LLM_METHOD_IDS = ("vlm-planner", "pomdp-coder")
log = logging.getLogger("popddl.llm")


class _LLMMethod:
    id = ""

    def __init__(self, client=None, **settings):
        self._client = client
        self.settings = settings

    @property
    def client(self):
        if self._client is None:
            from popddl.llm.client import LLMClient
            from popddl.llm.config import endpoint_configured

            if not endpoint_configured():
                raise llm_error(
                    "M070", f"method '{self.id}' needs an LLM endpoint and none is configured",
                    expected="POPDDL_LLM_BASE_URL (a local server) or POPDDL_LLM_API_KEY / "
                    "OPENAI_API_KEY (the hosted API), or a config file ($POPDDL_LLM_CONFIG)",
                    found="no endpoint",
                )
            self._client = LLMClient()
        return self._client

    # ---------------------------------------------------------------- one tabletop trial
    def run_trial(self, job, prepared: dict):
        from popddl.tabletop.environment import TabletopEnvironment, sample_scene
        from popddl.tabletop.perception import HIDDEN_PREDICATES
        from popddl.tabletop.tasks import RewardScheme, get_task
        from popddl.tabletop.world import World

        client = self.client  # M070 before the world is built
        task = get_task(job.task.id)
        world_rng = np.random.default_rng(job.world_seed)
        world = World(sample_scene(task, world_rng, job.settings), world_rng)
        scene = world.observe_initial()
        env = TabletopEnvironment(world, task, RewardScheme(), HIDDEN_PREDICATES, scene)
        if prepared.get("failed"):  # the method could not be prepared: every trial fails
            raise llm_error(prepared.get("code", "M071"), prepared["failed"])
        decide = self._decider(client, job, prepared, task, world, scene, env)
        try:
            return self._play(job, task, world, env, decide)
        finally:
            getattr(decide, "close", lambda: None)()  # stop a sandboxed program's child

    def _play(self, job, task, world, env, decide):
        discount = 0.95
        gamma, total, discounted = 1.0, 0.0, 0.0
        times, actions = [], []
        calls = 0
        for _ in range(job.task.max_steps):
            t0 = time.perf_counter()
            action, label = decide.next()
            elapsed = time.perf_counter() - t0
            times.append(elapsed)
            feedback = env.execute(action)
            calls += 1  # the observation module reports after every step
            decide.seen(label, feedback)
            reward = feedback.reward - elapsed  # the planning latency is a cost, as in the loop
            total += reward
            discounted += gamma * reward
            gamma *= discount
            actions.append(action)
            if feedback.terminal:
                break
        from popddl.execution.outcome import EpisodeResult, episode_outcome

        goal = task.goal_holds(world.state)
        outcome, why = episode_outcome(env.reported, goal, env.irreversible, job.task.max_steps)

        return EpisodeResult(job.method.id, job.task.id, job.trial, job.world_seed, outcome,
                             outcome == "success", len(actions), task.progress(env.steps),
                             total, discounted, times, calls, why, [], actions)


def _world_action(skill: str, args) -> str:
    return f"{skill}({','.join(args)})"


class VLMPlannerMethod(_LLMMethod):
    """``settings``: ``max_demonstrations`` (default: all) limits the demonstrations shown."""

    id = "vlm-planner"

    def prepare(self, dataset_dir, work_dir, learn_run=None) -> dict:
        """The demonstrations as text (``learn_run`` is not needed: accepted so both methods
        take the same arguments)."""
        from popddl.learn.data import load_episodes
        from popddl.llm.stages import describe_episodes

        self.client  # noqa: B018 - fail with M070 before any work
        episodes = load_episodes(dataset_dir)
        limit = self.settings.get("max_demonstrations")
        text = describe_episodes(episodes[:limit] if limit else episodes)
        path = atomic_write_text(Path(work_dir) / "demonstrations.txt", text)
        return {"demonstrations": str(path)}

    def _decider(self, client, job, prepared, task, world, scene, env):
        return _VLMDecider(client, prepared, task, world, scene, env)


class _VLMDecider:
    def __init__(self, client, prepared, task, world, scene, env):
        from popddl.llm.planner import VLMPlanner
        from popddl.problems import REPORT_ACTION
        from popddl.tabletop.skills import action_text, trained_skills

        self.world = world
        self.env = env
        self.report = REPORT_ACTION
        self.skills = {action_text(s, a): _world_action(s, a) for s, a in trained_skills(world.state)}
        demos = Path(prepared["demonstrations"]).read_text(encoding="utf-8") \
            if prepared.get("demonstrations") else ""
        self.planner = VLMPlanner(client, list(self.skills), task.instruction, demos)
        self.scene = scene.description

    def next(self):
        text = self.planner.next_action(scene=self.scene)
        if text is None:
            return self.report + "()", "done (report completion)"
        return self.skills[text], text

    def seen(self, label, feedback):
        from popddl.tabletop.perception import describe

        status = feedback.info.get("status", "success" if feedback.success else "failure")
        self.planner.record(label, status)
        self.scene = describe(self.world.state, self.env.last_visual)


class PomdpCoderMethod(_LLMMethod):
    """``settings``: ``coverage_rounds`` (3), ``examples`` (12), ``particles`` (64),
    ``lookahead`` (12), ``depth`` (3), ``seed`` (0, the coverage sampling)."""

    id = "pomdp-coder"

    def prepare(self, dataset_dir, work_dir, learn_run=None) -> dict:
        """Learn the program from the dataset's records (from ``learn_run``'s saved stages,
        else a fresh offline learning run) and save it with its coverage."""
        from popddl.learn import pipeline
        from popddl.learn.artifacts import STAGES
        from popddl.llm.coder import learn_program, records_from_run

        client = self.client
        work = Path(work_dir)
        if learn_run is None:
            learn_run = work / "learn"
            artifacts = pipeline.learn(dataset_dir, learn_run).artifacts
        else:
            artifacts = {n: pipeline.load_stage(Path(learn_run), n) for n in STAGES
                         if n in ("concepts", "grounding", "review")}
        records = records_from_run(artifacts)
        s = self.settings
        learned = learn_program(client, records, np.random.default_rng(s.get("seed", 0)),
                                coverage_rounds=s.get("coverage_rounds", 3),
                                examples=s.get("examples", 12))
        learned.program.close()  # each trial starts its own sandboxed child
        program = atomic_write_text(work / "program.py", learned.program.code)
        cov = learned.coverage
        report = {"covered": cov.covered, "total": cov.total,
                  "by_component": {k: list(v) for k, v in cov.by_component.items()},
                  "coverage_history": learned.history, "chosen_round": learned.rounds,
                  "llm_usage": client.accounting.summary()["stages"].get("pomdp_coder", {})}
        atomic_write_json(work / "coverage.json", report)
        return {"program": str(program), **report}

    def _decider(self, client, job, prepared, task, world, scene, env):
        return _ProgramDecider(self.settings, job, prepared, task, world, scene, env)


class _ProgramDecider:
    def __init__(self, settings, job, prepared, task, world, scene, env):
        from popddl.llm.coder import Program, ProgramError, ProgramPlanner, goal_function
        from popddl.problems import REPORT_ACTION
        from popddl.tabletop.skills import trained_skills

        self.report = REPORT_ACTION
        self.env = env
        self.error = ProgramError
        code = Path(prepared["program"]).read_text(encoding="utf-8")
        skills = trained_skills(world.state)
        actions = [{"name": s, "args": list(a)} for s, a in skills]
        self.names = {json.dumps(a, sort_keys=True): _world_action(s, t)
                      for a, (s, t) in zip(actions, skills, strict=True)}
        rng = np.random.default_rng(job.planner_seed)
        self.program = None
        with self._guard():
            self.program = Program(code)
            self.planner = ProgramPlanner(
                self.program, actions, goal_function(task.goal_pddl(world.state)), rng,
                particles=settings.get("particles", 64), lookahead=settings.get("lookahead", 12),
                depth=settings.get("depth", 3))
            self.planner.update(None, dict(scene.visual_state))
        self.last = None

    def close(self):
        if self.program is not None:
            self.program.close()

    def _guard(self):
        from contextlib import contextmanager

        @contextmanager
        def guard():
            try:
                yield
            except self.error as exc:
                self.close()
                what = "was stopped by the sandbox" if exc.code == "M073" else "failed"
                raise llm_error(exc.code, f"the LLM-written POMDP program {what} while "
                                f"planning: {exc}", found=str(exc)) from None

        return guard()

    def next(self):
        with self._guard():
            action = self.planner.choose()
        self.last = action
        if action is None:
            return self.report + "()", "report completion"
        return self.names[json.dumps(action, sort_keys=True)], action["name"]

    def seen(self, label, feedback):
        if self.last is not None:
            with self._guard():
                self.planner.update(self.last, dict(self.env.last_visual))


METHOD_CLASSES = {"vlm-planner": VLMPlannerMethod, "pomdp-coder": PomdpCoderMethod}


def get_method(method_id: str, client=None, **settings):
    """The method object for ``method_id`` (``vlm-planner`` or ``pomdp-coder``)."""
    if method_id not in METHOD_CLASSES:
        raise llm_error("M070", f"no LLM method {method_id!r}",
                        expected=" or ".join(METHOD_CLASSES), found=method_id)
    return METHOD_CLASSES[method_id](client, **settings)


def prepare_llm_method(method_id: str, dataset_dir, work_dir, **options) -> dict:
    """The bench's preparation hook: ``artifacts[method_id] = prepare_llm_method(...)``.

    A method whose preparation fails (the model never wrote a usable program, the endpoint
    kept failing, the sandbox stopped every proposal) does not stop the bench: its result
    says why (``{"failed": reason, "code": M-code}``) and each of its trials fails with that
    reason. No endpoint at all (M070) is still an error of the whole run."""
    try:
        return get_method(method_id).prepare(dataset_dir, work_dir, **options)
    except PopddlError as exc:
        d = exc.diagnostics[0]
        if d.code == "M070":
            raise
        reason = "; ".join(f"{x.message}" + (f" ({x.found})" if x.found else "")
                           for x in exc.diagnostics)
        log.warning("%s could not be prepared: %s", method_id, reason)
        return {"failed": f"{method_id} could not be prepared ({d.code}): {reason}",
                "code": d.code}


def run_llm_trial(job, artifacts: dict):
    """The bench's trial hook for ``job.method.planner == "llm"``."""
    return get_method(job.method.id, **job.settings.get("llm", {})).run_trial(
        job, artifacts[job.method.id])
