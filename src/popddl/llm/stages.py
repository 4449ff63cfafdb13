"""A prototype LLM learning backend: the language stages by prompting, the rest offline.

:class:`LLMBackend` implements :class:`popddl.learn.backend.LearningBackend`. For stage 2
it asks the model, for each episode, which operator and objects each step carries out
(prompt ``grounding``), and what the instruction's goal is in the domain's predicates
(prompt ``goal``). Both answers are checked against the stage-1 vocabulary: operator names,
arities, the episode's objects, argument types and predicates. Any problem goes back to the
model through the client's repair loop. Every other stage, and stage 1 itself, is delegated
to a base backend (the offline one by default), because they are statistics over perceived
states, which the paper also computes without a model.

The base backend's grounding supplies the data each step carries (outcome, duration,
perceived state). The LLM replaces its ``operator``, ``args`` and ``kind`` and the episode
goal. This is a prototype of issue 7 item 4; the other LLM stages (effects from frames,
backward inference, review, visual parsing, observables, active-observation intent) have
prompts in ``popddl/llm/prompts`` but are not wired here yet.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from popddl.llm.client import LLMClient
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


class _Vocabulary:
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


def _parse_fact(text: str) -> tuple[str, list[str]] | None:
    from popddl.learn.data import parse_fact

    try:
        name, args = parse_fact(text)
    except ValueError:
        return None
    return name, list(args)


class LLMBackend:
    """Stage 2 (action grounding, goal formulation) by an LLM; the rest by ``base``."""

    name = "llm"

    def __init__(self, client: LLMClient, base=None):
        if base is None:
            from popddl.learn.offline import OfflineBackend

            base = OfflineBackend()
        self.client = client
        self.base = base

    def usage(self) -> dict:
        """The client's accounting summary (calls and tokens per stage), for the report."""
        return self.client.accounting.summary()

    # stages delegated as they are
    def concepts(self, episodes, options):
        return self.base.concepts(episodes, options)

    def reconstruction(self, grounding, concepts, options):
        return self.base.reconstruction(grounding, concepts, options)

    def operators(self, grounding, reconstruction, concepts, options):
        return self.base.operators(grounding, reconstruction, concepts, options)

    def review(self, grounding, reconstruction, operators, concepts, options):
        return self.base.review(grounding, reconstruction, operators, concepts, options)

    def observability(self, grounding, review, concepts, options):
        return self.base.observability(grounding, review, concepts, options)

    def observation(self, grounding, review, observability, concepts, options):
        return self.base.observation(grounding, review, observability, concepts, options)

    # stage 2 by the model
    def grounding(self, episodes, concepts, options):
        from popddl.learn.artifacts import Grounding, GroundLiteral

        base = self.base.grounding(episodes, concepts, options)
        vocab = _Vocabulary(concepts)
        model = self.client.config.text_model

        def one(episode):
            steps = self._ground_steps(episode, vocab)
            if not vocab.predicates:
                # no predicates to say it with (a dataset without scene data): keep the base
                # backend's goal rather than ask for the impossible
                return episode.model_copy(update={"steps": [
                    s.model_copy(update={"operator": c.operator, "args": list(c.args),
                                         "kind": vocab.operators[c.operator].kind})
                    for s, c in zip(episode.steps, steps, strict=True)]})
            goal = self._goal(episode, vocab)
            new_steps = [
                s.model_copy(update={"operator": c.operator, "args": list(c.args),
                                     "kind": vocab.operators[c.operator].kind})
                for s, c in zip(episode.steps, steps, strict=True)
            ]
            return episode.model_copy(update={
                "steps": new_steps,
                "goal": [GroundLiteral(fact=g.fact, value=g.value) for g in goal],
                "goal_rule": f"formulated by {model} from the instruction (prompt 'goal')",
            })

        return Grounding(episodes=self.client.map(one, base.episodes))

    def _ground_steps(self, episode, vocab: _Vocabulary) -> list[StepChoice]:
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

    def _goal(self, episode, vocab: _Vocabulary) -> list[GoalLiteral]:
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
                parsed = _parse_fact(g.fact)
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
            name, args = _parse_fact(g.fact)  # type: ignore[misc]
            out.append(GoalLiteral(fact=f"{name}({','.join(args)})", value=g.value))
        return out


def _objects_text(objects: dict[str, str]) -> str:
    return "\n".join(f"- {name} - {category}" for name, category in sorted(objects.items()))
