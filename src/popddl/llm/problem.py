"""Problem inputs from an image and an instruction (paper, section 5.1), by a VLM.

:func:`perceive_problem` shows the model the initial scene (images, or a text description)
with the domain's vocabulary and the task instruction. It gets back:

* the objects and their types (or uses the ones given);
* each ground fact as seen true, seen false, or unknown;
* groups of unknown facts that exclude each other (``exactly_one`` / ``at_most_one``);
* the goal, as one or more alternative conjunctions of ground facts.

Everything is checked against the domain (types, predicates, arities, argument types) and
the answer's own objects, and problems go back to the model through the repair loop. The
result is what :mod:`popddl.problems` takes. ``scene`` is the JSON form that
:meth:`popddl.problems.scene.Scene.from_dict` reads, and ``goal`` is a PDDL condition text.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict

from popddl.llm.client import LLMClient
from popddl.llm.images import Image
from popddl.llm.messages import system_message, user_message
from popddl.llm.prompts import render


class GroupAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: Literal["exactly_one", "at_most_one"]
    facts: list[str]


class GoalFact(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fact: str
    value: bool


class ProblemAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    objects: dict[str, str]
    facts: dict[str, Optional[Literal[0, 1]]]
    groups: list[GroupAnswer] = []
    goal: list[list[GoalFact]]  # alternatives; each a conjunction


@dataclass(frozen=True)
class PerceivedProblem:
    scene: dict  # {"objects", "visual_state", "constraints"}
    goal: str  # PDDL condition
    answer: ProblemAnswer


def _fact(text: str) -> tuple[str, tuple[str, ...]] | None:
    from popddl.problems.scene import parse_fact

    try:
        return parse_fact(text)
    except ValueError:
        return None


def _literal(fact: tuple[str, tuple[str, ...]], value: bool) -> str:
    atom = f"({' '.join((fact[0], *fact[1]))})"
    return atom if value else f"(not {atom})"


def perceive_problem(
    client: LLMClient,
    domain,
    instruction: str,
    *,
    images: Sequence[Image] = (),
    scene_text: str | None = None,
    objects: dict[str, str] | None = None,
    stage: str = "problem",
) -> PerceivedProblem:
    """Ask the VLM (``role="vision"`` when there are images) for the problem's inputs."""
    parent = {t.name: t.parent for t in domain.types}
    types = set(parent) | {"object"}
    predicates = {p.name: [v.type for v in p.params] for p in domain.predicates}
    observables = {o.name for o in domain.observables}

    def is_a(kind: str, wanted: str) -> bool:
        seen = set()
        while kind not in seen:
            if kind == wanted or wanted == "object":
                return True
            seen.add(kind)
            kind = parent.get(kind, "object")
        return False

    def check_fact(text: str, known: dict[str, str]) -> list[str]:
        fact = _fact(text)
        if fact is None:
            return [f"{text!r} is not written predicate(object,...)"]
        name, args = fact
        if name not in predicates:
            return [f"{text!r}: no predicate named {name!r}"]
        wanted = predicates[name]
        if len(args) != len(wanted):
            return [f"{text!r}: {name} takes {len(wanted)} argument(s)"]
        out = []
        for arg, kind in zip(args, wanted, strict=True):
            if arg not in known:
                out.append(f"{text!r}: {arg!r} is not one of the objects")
            elif not is_a(known[arg], kind):
                out.append(f"{text!r}: {arg!r} is a {known[arg]}, not a {kind}")
        return out

    def check(answer: ProblemAnswer) -> list[str]:
        known = {k.lower(): v.lower() for k, v in answer.objects.items()}
        problems = [f"object {o!r}: {t!r} is not a type of the domain"
                    for o, t in known.items() if t not in types]
        if objects is not None:
            problems += [f"object {o!r} is missing" for o in sorted(set(objects) - set(known))]
        for text in answer.facts:
            problems += check_fact(text, known)
        for i, group in enumerate(answer.groups):
            if len(group.facts) < 2:
                problems.append(f"group {i}: a group needs at least two facts")
            for text in group.facts:
                problems += check_fact(text, known)
                if answer.facts.get(text, "absent") is not None:
                    problems.append(f"group {i}: {text!r} must be a fact marked unknown (null)")
        if not answer.goal or not all(answer.goal):
            problems.append("the goal needs at least one alternative with at least one fact")
        for alternative in answer.goal:
            for g in alternative:
                problems += check_fact(g.fact, known)
        return problems

    pred_lines = "\n".join(
        f"- {name}({', '.join(args)})"
        + (" [partially observable]" if f"obs_{name}" in observables else "")
        for name, args in predicates.items()
    )
    if objects is not None:
        object_lines = "\n".join(f"- {o} - {t}" for o, t in sorted(objects.items()))
    else:
        object_lines = ("Name every object you see, lower case with underscores, with one of "
                        "these types: " + ", ".join(sorted(types - {"object"})))
    text = render("problem", predicates=pred_lines, objects=object_lines,
                  instruction=instruction)
    if scene_text:
        text += f"\nScene description: {scene_text}\n"
    answer = client.ask(
        stage,
        [system_message(render("system")), user_message(text, images,
                                                        detail=client.config.image_detail)],
        ProblemAnswer,
        role="vision" if images else "text",
        check=check,
    )
    known = {k.lower(): v.lower() for k, v in answer.objects.items()}
    canonical = {t: f"{f[0]}({','.join(f[1])})" for t in answer.facts if (f := _fact(t))}
    scene = {
        "objects": known,
        "visual_state": {canonical[t]: v for t, v in answer.facts.items()},
        "constraints": [{g.kind: [canonical.get(t, t) for t in g.facts]} for g in answer.groups],
    }
    conjunctions = []
    for alternative in answer.goal:
        literals = [_literal(_fact(g.fact), g.value) for g in alternative]  # type: ignore[arg-type]
        conjunctions.append(literals[0] if len(literals) == 1 else f"(and {' '.join(literals)})")
    goal = conjunctions[0] if len(conjunctions) == 1 else f"(or {' '.join(conjunctions)})"
    return PerceivedProblem(scene=scene, goal=goal, answer=answer)
