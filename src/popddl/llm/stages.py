"""The LLM learning backend: the paper's model judgements by prompting, the counting offline.

:class:`LLMBackend` implements :class:`popddl.learn.backend.LearningBackend`. The stages it
puts on the model are chosen with ``stages`` (default ``("grounding", "goal")``;
``ALL_STAGES`` for every one):

``concepts``
    Stage 1 (prompt ``concepts``): types, object categories, predicates and operator
    interfaces from the instructions, step texts and scene descriptions (paper 4.1.1).
``grounding``
    Stage 2 action grounding (prompt ``grounding``): per step, the operator and objects.
``goal``
    Stage 2 goal formulation (prompt ``goal``): the instruction as ground facts.
``visual_state``
    Visual state parsing (prompt ``visual_state``, paper 4.2.1 a): a step without a
    perceived ``visual_state`` gets one, fact by fact 1/0/unknown, from its scene
    description, or else by the VLM from the frames at the end of the step (the episode's
    ``video_<camera>.mp4`` or frame manifest, see :mod:`popddl.llm.video`).
``effects``, ``initial_state``, ``review``, ``contradiction_check``, ``observables``,
``active_observation``
    Stages 3, 5, 6 and 7: see :mod:`popddl.llm.inference`.

Every answer is checked against what is known (operator and predicate names, arities, the
episode's objects, argument types, step indices, the fact universe, the goal) and problems
go back to the model through the client's repair loop. Stage 4 (operators) and the
bookkeeping of the others are the base backend's (the offline one by default): statistics
over the states, which the paper also computes without a model.

Without ``concepts`` the base backend's grounding supplies each step's data (outcome,
duration, perceived state) and the model replaces ``operator``, ``args``, ``kind`` and the
goal. With ``concepts`` the operator names are the model's, so the episodes are read here
directly.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict

from popddl.llm.client import LLMClient
from popddl.llm.errors import llm_error
from popddl.llm.messages import system_message, user_message
from popddl.llm.prompts import render


class StepChoice(BaseModel):
    model_config = ConfigDict(extra="forbid")
    index: int
    operator: str
    args: list[str]


class GroundingAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    steps: list[StepChoice]


class GoalLiteral(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fact: str
    value: bool


class GoalAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    goal: list[GoalLiteral]


class TypeAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    parent: str = "object"


class PredicateAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    param_types: list[str]


class OperatorAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    param_types: list[str]
    kind: Literal["manipulation", "perception"]
    phrases: list[str] = []


class ConceptsAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    types: list[TypeAnswer]
    categories: dict[str, str]  # object name -> type
    predicates: list[PredicateAnswer]
    operators: list[OperatorAnswer]


class VisualStateAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    facts: dict[str, Optional[Literal[0, 1]]]


class StepVisualState(BaseModel):
    model_config = ConfigDict(extra="forbid")
    step: int
    facts: dict[str, Optional[Literal[0, 1]]]


class VisualStatesAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    steps: list[StepVisualState]


STAGES = ("concepts", "grounding", "goal", "visual_state", "effects", "initial_state",
          "review", "contradiction_check", "observables", "active_observation")
# every stage the paper puts on a model (the rest, operators, is counting)
ALL_STAGES = STAGES


class Vocabulary:
    """What stage 1 allows, with the type hierarchy for argument checks."""

    def __init__(self, concepts):
        self.parent = {t.name: t.parent for t in concepts.types}
        self.operators = {o.name: o for o in concepts.operators}
        self.predicates = {p.name: p for p in concepts.predicates}

    def is_a(self, category: str, wanted: str) -> bool:
        seen = set()
        while category not in seen:
            if category == wanted or wanted == "object":
                return True
            seen.add(category)
            category = self.parent.get(category, "object")
        return False

    def check_args(self, what: str, types: list[str], args: list[str], objects: dict[str, str]):
        if len(args) != len(types):
            return [f"{what}: takes {len(types)} argument(s) ({', '.join(types)}), "
                    f"got {len(args)}"]
        problems = []
        for arg, wanted in zip(args, types, strict=True):
            if arg not in objects:
                problems.append(f"{what}: {arg!r} is not an object of this episode")
            elif not self.is_a(objects[arg], wanted):
                problems.append(f"{what}: {arg!r} is a {objects[arg]}, not a {wanted}")
        return problems


    def universe(self, objects: dict[str, str]) -> list[str]:
        """Every ground fact the predicates allow over ``objects``, type-correct."""
        names = sorted(objects)
        out = []
        for pred in self.predicates.values():
            slots = [[o for o in names if self.is_a(objects[o], t)] for t in pred.param_types]
            out += [f"{pred.name}({','.join(args)})" for args in itertools.product(*slots)]
        return out


def read_fact(text: str) -> tuple[str, list[str]] | None:
    """A model's fact ``pred(a,b)`` as (name, args), or None when it cannot be read."""
    from popddl.learn.data import parse_fact

    try:
        name, args = parse_fact(text)
    except ValueError:
        return None
    return name, list(args)


class LLMBackend:
    """The stages named in ``stages`` by an LLM; the rest by ``base``."""

    name = "llm"

    def __init__(
        self,
        client: LLMClient,
        base=None,
        *,
        stages=("grounding", "goal"),
        cameras: Sequence[str] = ("head", "wrist"),
        frames_per_step: int = 1,
        max_side: int | None = 768,
        visual_batch: int = 1,
        review_rounds: int = 3,
        contradiction_limit: int | None = None,
    ):
        unknown = sorted(set(stages) - set(STAGES))
        if unknown:
            raise llm_error("M001", f"unknown LLM learning stage {unknown[0]!r}",
                            expected="some of " + ", ".join(STAGES), found=", ".join(stages))
        if "concepts" in stages and "grounding" not in stages:
            # the model's operator names mean nothing to the base backend's phrase reader
            raise llm_error("M001", "LLM concepts need LLM grounding too",
                            expected="stages with both 'concepts' and 'grounding'",
                            found=", ".join(stages))
        if "effects" in stages and "initial_state" not in stages:
            # the model's effects need the model's backward pass: the base backend's initial
            # states were inferred from its own effects and need not reach the goal with these
            raise llm_error("M001", "LLM effects need LLM backward inference too",
                            expected="stages with both 'effects' and 'initial_state'",
                            found=", ".join(stages))
        if review_rounds < 1:
            raise llm_error("M001", "review_rounds must be at least 1", found=str(review_rounds))
        self.review_rounds = review_rounds
        # VLM checks per predicate (None: every contradiction, as the paper does)
        if contradiction_limit is not None and contradiction_limit < 0:
            raise llm_error("M001", "contradiction_limit must be at least 0",
                            found=str(contradiction_limit))
        self.contradiction_limit = contradiction_limit
        if base is None:
            from popddl.learn.offline import OfflineBackend

            base = OfflineBackend()
        self.client = client
        self.base = base
        self.stages = tuple(stages)
        # visual state parsing from frames, for steps with neither a perceived state nor a
        # scene description: these cameras' videos (or frame manifests), if the folder has them
        self.cameras = tuple(cameras)
        self.frames_per_step = frames_per_step
        self.max_side = max_side
        # steps per visual-state call: 1 asks per step (as the paper does); more lists the
        # fact universe once for several scenes, which is most of the input tokens
        if visual_batch < 1:
            raise llm_error("M001", "visual_batch must be at least 1", found=str(visual_batch))
        self.visual_batch = visual_batch
        from popddl.llm.inference import Moments

        self.moments = Moments(self)

    def usage(self) -> dict:
        """The client's accounting summary (calls and tokens per stage) and the stages on
        the model, for the report and the run's ``llm_usage.json``."""
        return {**self.client.accounting.summary(), "stages_on_model": list(self.stages)}

    # stages 3-7: the model's judgements where chosen, the base backend's counting around them
    def reconstruction(self, grounding, concepts, options):
        if "initial_state" not in self.stages:
            return self.base.reconstruction(grounding, concepts, options)
        from popddl.llm import inference

        return inference.reconstruction(self, grounding, concepts, options)

    def operators(self, grounding, reconstruction, concepts, options):
        return self.base.operators(grounding, reconstruction, concepts, options)

    def review(self, grounding, reconstruction, operators, concepts, options):
        if "review" not in self.stages:
            return self.base.review(grounding, reconstruction, operators, concepts, options)
        from popddl.llm import inference

        return inference.review(self, grounding, reconstruction, operators, concepts, options)

    def observability(self, grounding, review, concepts, options):
        # the ablations keep their own rule: open-pass has no reconstruction to contradict,
        # the deterministic baseline has no observables at all
        if not {"contradiction_check", "observables"} & set(self.stages) \
                or options.open_pass or options.deterministic:
            return self.base.observability(grounding, review, concepts, options)
        from popddl.llm import inference

        return inference.observability(self, grounding, review, concepts, options)

    def observation(self, grounding, review, observability, concepts, options):
        if "active_observation" not in self.stages or not observability.observables \
                or options.open_pass or options.deterministic or options.no_active_obs:
            return self.base.observation(grounding, review, observability, concepts, options)
        from popddl.llm import inference

        return inference.observation(self, grounding, review, observability, concepts, options)

    # ------------------------------------------------------------------ stage 1
    def concepts(self, episodes, options):
        self.moments.remember(episodes)
        if "concepts" not in self.stages:
            return self.base.concepts(episodes, options)
        from popddl.learn.artifacts import Concepts, OperatorSpec, PredicateSpec, TypeSpec

        named = {o.lower() for rec, _ in episodes for o in (rec.objects or {})}

        def check(answer: ConceptsAnswer) -> list[str]:
            types = {t.name for t in answer.types} | {"object"}
            problems = [f"type {t.name!r}: parent {t.parent!r} is not a type"
                        for t in answer.types if t.parent not in types]
            problems += [f"object {o!r}: category {c!r} is not a type"
                         for o, c in answer.categories.items() if c not in types]
            problems += [f"object {o!r} of the demonstrations has no category"
                         for o in sorted(named - set(answer.categories))]
            for kind, items in (("predicate", answer.predicates), ("operator", answer.operators)):
                for item in items:
                    if not re.fullmatch(r"[a-z][a-z0-9_]*", item.name):
                        problems.append(f"{kind} {item.name!r}: use lower-case letters, "
                                        "digits and underscores")
                    problems += [f"{kind} {item.name!r}: parameter type {t!r} is not a type"
                                 for t in item.param_types if t not in types]
            if not answer.operators:
                problems.append("no operators")
            return problems

        answer = self.client.ask(
            "concepts",
            [system_message(render("system")),
             user_message(render("concepts", episodes=describe_episodes(episodes)))],
            ConceptsAnswer, check=check,
        )
        has_scene = any(self._has_scene(rec, path) for rec, path in episodes)
        return Concepts(
            types=[TypeSpec(name=t.name, parent=t.parent) for t in answer.types],
            categories=dict(sorted(answer.categories.items())),
            predicates=[PredicateSpec(name=p.name, param_types=list(p.param_types))
                        for p in answer.predicates],
            operators=[OperatorSpec(name=o.name, param_types=list(o.param_types), kind=o.kind,
                                    phrases=list(o.phrases)) for o in answer.operators],
            has_scene_data=has_scene,
        )

    def _has_scene(self, record, path: str) -> bool:
        """Whether the episode has, or this backend will produce, perceived states."""
        if any(s.visual_state is not None for s in record.steps):
            return True
        if "visual_state" not in self.stages:
            return False
        if any(s.scene_description for s in record.steps):
            return True
        from popddl.llm.video import cameras

        folder = Path(path) if Path(path).is_dir() else Path(path).parent
        return bool(set(self.cameras) & set(cameras(folder)))

    # ------------------------------------------------------------------ stage 2
    def grounding(self, episodes, concepts, options):
        from popddl.learn.artifacts import Grounding, GroundLiteral

        vocab = Vocabulary(concepts)
        self.moments.remember(episodes)
        records = {rec.episode_name: rec for rec, _ in episodes}
        if "concepts" in self.stages:
            skeletons = [_skeleton(rec, path, concepts) for rec, path in episodes]
        else:
            skeletons = list(self.base.grounding(episodes, concepts, options).episodes)
        model = self.client.config.text_model

        def one(episode):
            record = records[episode.name]
            update: dict = {}
            steps = list(episode.steps)
            if "grounding" in self.stages:
                choices = self._ground_steps(episode, vocab)
                steps = [s.model_copy(update={"operator": c.operator, "args": list(c.args),
                                              "kind": vocab.operators[c.operator].kind})
                         for s, c in zip(steps, choices, strict=True)]
            if "visual_state" in self.stages:
                by_index = {s.step_index: s for s in record.steps}
                frames = LazyFrames(self, record, episode.source)
                wanted = [s.index for s in steps if s.visual is None]
                if episode.initial_visual is None and 0 in by_index:
                    wanted.insert(0, 0)
                parsed = self._visuals(episode, [by_index[i] for i in wanted], vocab, frames)
                if 0 in parsed:
                    update["initial_visual"] = parsed[0]
                steps = [s.model_copy(update={"visual": parsed[s.index]})
                         if s.index in parsed else s for s in steps]
            update["steps"] = steps
            # without predicates there is nothing to say a goal with (a dataset without
            # scene data): keep the base backend's goal rather than ask for the impossible
            if "goal" in self.stages and vocab.predicates:
                goal = self._goal(episode.model_copy(update=update), vocab)
                update["goal"] = [GroundLiteral(fact=g.fact, value=g.value) for g in goal]
                update["goal_rule"] = f"formulated by {model} from the instruction (prompt 'goal')"
            return episode.model_copy(update=update)

        return Grounding(episodes=self.client.map(one, skeletons))

    def _visuals(self, episode, records, vocab: Vocabulary, frames) -> dict[int, dict | None]:
        """Perceived states for these step records, ``visual_batch`` steps per call."""
        if self.visual_batch == 1:
            return {r.step_index: self._visual(episode, r, vocab, frames) for r in records}
        out: dict[int, dict | None] = {}
        askable = []
        for record in records:
            if record.visual_state is not None:
                out[record.step_index] = _normalized(record.visual_state)
            elif record.scene_description or frames.at(record.step_index):
                askable.append(record)
            else:
                out[record.step_index] = None
        for start in range(0, len(askable), self.visual_batch):
            out.update(self._visual_batch(episode, askable[start:start + self.visual_batch],
                                          vocab, frames))
        return out

    def _visual_batch(self, episode, records, vocab: Vocabulary, frames) -> dict[int, dict]:
        universe = vocab.universe(episode.objects)
        known = set(universe)
        images: list = []
        scenes = []
        for record in records:
            when = "the initial scene" if record.step_index == 0 else f"after step {record.step_index}"
            if record.scene_description:
                scenes.append(f"Step {record.step_index} ({when}): {record.scene_description}")
            else:
                shown = frames.at(record.step_index)
                numbers = ", ".join(str(len(images) + k + 1) for k in range(len(shown)))
                images += shown
                scenes.append(f"Step {record.step_index} ({when}): image(s) {numbers}")
        wanted = [r.step_index for r in records]

        def check(answer: VisualStatesAnswer) -> list[str]:
            got = [s.step for s in answer.steps]
            if got != wanted:
                return [f"give one entry per scene, steps {wanted} in order; got {got}"]
            problems = []
            for entry in answer.steps:
                for key in entry.facts:
                    parsed = read_fact(key)
                    if parsed is None or f"{parsed[0]}({','.join(parsed[1])})" not in known:
                        problems.append(f"step {entry.step}: {key!r} is not one of the facts")
            return problems

        answer = self.client.ask(
            "visual_state",
            [system_message(render("system")),
             user_message(render("visual_states", facts="\n".join(universe),
                                 episode=episode.name, scenes="\n".join(scenes)),
                          images, detail=self.client.config.image_detail)],
            VisualStatesAnswer, check=check, role="vision" if images else "text",
        )
        return {entry.step: _normalized(entry.facts) for entry in answer.steps}

    def _visual(self, episode, step, vocab: Vocabulary, frames) -> dict[str, int | None] | None:
        """The perceived state after ``step``: parsed from its scene description, else by
        the VLM from the frames at the end of the step (step 0: the first frame)."""
        if step.visual_state is not None:
            return _normalized(step.visual_state)
        images: list = []
        if step.scene_description:
            scene = step.scene_description
        else:
            images = frames.at(step.step_index)
            if not images:
                return None
            scene = ("shown in the images (" + ", ".join(frames.cameras) + " camera, "
                     + ("the start of the episode)" if step.step_index == 0
                        else "at the end of the step)"))
        universe = vocab.universe(episode.objects)

        def check(answer: VisualStateAnswer) -> list[str]:
            problems = []
            for key in answer.facts:
                parsed = read_fact(key)
                canonical = f"{parsed[0]}({','.join(parsed[1])})" if parsed else None
                if canonical not in universe:
                    problems.append(f"{key!r} is not one of the facts to judge")
            return problems

        answer = self.client.ask(
            "visual_state",
            [system_message(render("system")),
             user_message(render("visual_state", facts="\n".join(universe),
                                 episode=episode.name, step=step.step_index, scene=scene),
                          images, detail=self.client.config.image_detail)],
            VisualStateAnswer, check=check, role="vision" if images else "text",
        )
        # a fact the answer leaves out counts as not perceived, like an unknown reading
        return _normalized(answer.facts)

    def _ground_steps(self, episode, vocab: Vocabulary) -> list[StepChoice]:
        operators = "\n".join(
            f"- {o.name}({', '.join(o.param_types)}) [{o.kind}]: "
            + "; ".join(f'"{p}"' for p in o.phrases)
            for o in vocab.operators.values()
        )
        steps = "\n".join(
            f"{s.index}. {s.text}" + (" (failed)" if s.failed else "") for s in episode.steps
        )
        wanted = [s.index for s in episode.steps]

        def check(answer: GroundingAnswer) -> list[str]:
            got = [c.index for c in answer.steps]
            if got != wanted:
                return [f"give one entry per step, indices {wanted} in order; got {got}"]
            problems = []
            for c in answer.steps:
                op = vocab.operators.get(c.operator)
                if op is None:
                    problems.append(f"step {c.index}: no operator named {c.operator!r}")
                    continue
                problems += vocab.check_args(f"step {c.index} ({c.operator})", op.param_types,
                                             c.args, episode.objects)
            return problems

        answer = self.client.ask(
            "grounding",
            [system_message(render("system")),
             user_message(render("grounding", operators=operators,
                                 objects=_objects_text(episode.objects),
                                 episode=episode.name, steps=steps))],
            GroundingAnswer, check=check,
        )
        return answer.steps

    def _goal(self, episode, vocab: Vocabulary) -> list[GoalLiteral]:
        predicates = "\n".join(
            f"- {p.name}({', '.join(p.param_types)})" for p in vocab.predicates.values()
        )
        context = f"The demonstration (episode {episode.name}) carried out these steps:\n" + "\n".join(
            f"{s.index}. {s.text}" + (" (failed)" if s.failed else "") for s in episode.steps
        )

        def check(answer: GoalAnswer) -> list[str]:
            problems = []
            if not answer.goal:
                problems.append("the goal is empty")
            for g in answer.goal:
                parsed = read_fact(g.fact)
                if parsed is None:
                    problems.append(f"{g.fact!r} is not written predicate(object,...)")
                    continue
                name, args = parsed
                pred = vocab.predicates.get(name)
                if pred is None:
                    problems.append(f"{g.fact!r}: no predicate named {name!r}")
                    continue
                problems += vocab.check_args(repr(g.fact), pred.param_types, args,
                                             episode.objects)
            return problems

        answer = self.client.ask(
            "goal",
            [system_message(render("system")),
             user_message(render("goal", predicates=predicates,
                                 objects=_objects_text(episode.objects),
                                 instruction=episode.instruction, context=context))],
            GoalAnswer, check=check,
        )
        # the canonical spelling the rest of the pipeline compares with
        out = []
        for g in answer.goal:
            name, args = read_fact(g.fact)  # type: ignore[misc]
            out.append(GoalLiteral(fact=f"{name}({','.join(args)})", value=g.value))
        return out


def _objects_text(objects: dict[str, str]) -> str:
    return "\n".join(f"- {name} - {category}" for name, category in sorted(objects.items()))


class LazyFrames:
    """An episode's frames per step, decoded on first use (a text-only dataset never opens
    a video)."""

    def __init__(self, backend: LLMBackend, record, source: str):
        self.backend = backend
        self.record = record
        self.folder = Path(source) if Path(source).is_dir() else Path(source).parent
        self._frames: dict[str, dict[int, list]] | None = None

    @property
    def cameras(self) -> list[str]:
        return list(self._load())

    def _load(self) -> dict[str, dict[int, list]]:
        if self._frames is None:
            from popddl.llm.video import cameras, episode_frames

            present = set(cameras(self.folder))
            self._frames = {
                camera: episode_frames(self.folder, self.record, camera,
                                       per_step=self.backend.frames_per_step,
                                       max_side=self.backend.max_side)
                for camera in self.backend.cameras if camera in present
            }
        return self._frames

    def at(self, step_index: int) -> list:
        return [image for per in self._load().values() for image in per.get(step_index, [])]


def _normalized(visual) -> dict[str, int | None] | None:
    """Facts spelled canonically (lower case, no spaces), as the learner compares them."""
    if visual is None:
        return None
    out = {}
    for key, value in visual.items():
        parsed = read_fact(key)
        out[f"{parsed[0]}({','.join(parsed[1])})" if parsed else key] = value
    return out


def _skeleton(record, path: str, concepts):
    """An episode's grounding with its data filled in and the operators still to choose."""
    from popddl.learn.artifacts import EpisodeGrounding, GroundStep

    objects = {k.lower(): v.lower() for k, v in (record.objects or concepts.categories).items()}
    first = record.steps[0] if record.steps and record.steps[0].step_index == 0 else None
    return EpisodeGrounding(
        name=record.episode_name,
        instruction=record.instruction,
        source=path,
        objects=objects,
        initial_visual=_normalized(first.visual_state) if first is not None else None,
        steps=[
            GroundStep(index=s.step_index, text=s.action_text or "", operator="", args=[],
                       kind="manipulation", failed=s.failed, duration=s.duration_sec,
                       visual=_normalized(s.visual_state))
            for s in record.steps if s.step_index >= 1
        ],
        goal=[],
    )


def describe_episodes(episodes) -> str:
    """Demonstrations as prompt text: instruction, objects, steps with kind and outcome, and
    scene descriptions where the data has them. ``episodes``: (record, path) pairs."""
    blocks = []
    for record, _ in episodes:
        lines = [f"Episode {record.episode_name}: \"{record.instruction}\""]
        if record.objects:
            lines.append("Objects: " + ", ".join(sorted(record.objects)))
        for step in record.steps:
            if step.step_index == 0:
                if step.scene_description:
                    lines.append(f"  initial scene: {step.scene_description}")
                continue
            kind = "observation" if step.step_name == "observe" else "manipulation"
            failed = ", failed" if step.failed else ""
            lines.append(f"  {step.step_index}. {step.action_text} ({kind}{failed})")
            if step.scene_description:
                lines.append(f"     scene after: {step.scene_description}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def default_backend() -> LLMBackend:
    """The ``llm`` learning backend (:func:`popddl.learn.backend.get_backend`): every stage
    the paper gives a model, with a client for the configured endpoint (docs/llm.md)."""
    return LLMBackend(LLMClient(), stages=ALL_STAGES)


def learn_with_llm(dataset_dir, out, options=None, *, client: LLMClient | None = None,
                   stages: Sequence[str] = ALL_STAGES, **backend_options):
    """The learning pipeline with these stages on the model, and the model's bill in the
    learning report: ``report.json`` gains ``llm_usage`` (calls, cache hits, tokens and
    cost-equivalent tokens per stage, the stages on the model), also written alone as
    ``llm_usage.json``, which a failed run writes too (with ``"failed": true``); the pipeline
    writes both for any backend with ``usage()``."""
    from popddl.learn import pipeline

    backend = LLMBackend(client if client is not None else LLMClient(), stages=stages,
                         **backend_options)
    return pipeline.learn(dataset_dir, out, options, backend=backend)
