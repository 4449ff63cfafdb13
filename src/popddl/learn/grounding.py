"""Stage 2, grounding: each step an operator with arguments, a goal per episode."""

from __future__ import annotations

from popddl.learn.artifacts import Concepts, EpisodeGrounding, Grounding, GroundLiteral, GroundStep
from popddl.learn.backend import Episodes
from popddl.learn.concepts import action_steps, episode_objects, normalize_visual
from popddl.learn.data import learn_error, parse_fact
from popddl.learn.lifting import lift_action, tokens
from popddl.learn.options import LearnOptions


def ground_episodes(episodes: Episodes, concepts: Concepts, options: LearnOptions) -> Grounding:
    """Stage 2 offline: every step lifted to a known operator with its arguments, and a
    goal per episode from the final scene (:func:`_goal`)."""
    known_ops = {o.name: o for o in concepts.operators}
    out = []
    for rec, path in episodes:
        steps = action_steps(rec, path)
        objs = episode_objects(rec)
        ground_steps = []
        objects: dict[str, str] = dict(objs or {})
        for s in steps:
            lifted, cats = lift_action(
                s.action_text,
                objs,
                episode=rec.episode_name,
                step=s.step_index,
                nouns=options.category_nouns,
            )
            op = known_ops.get(lifted.operator)
            if op is None:
                raise learn_error(
                    "L103",
                    "unknown action phrase: no operator interface matches it",
                    episode=rec.episode_name,
                    step=s.step_index,
                    expected="one of: " + ", ".join(sorted(known_ops)),
                    found=f"{lifted.operator} from {s.action_text!r}",
                )
            for name, cat in cats.items():
                objects.setdefault(name, cat)
            ground_steps.append(
                GroundStep(
                    index=s.step_index,
                    text=s.action_text,
                    operator=op.name,
                    args=list(lifted.args),
                    kind=op.kind,
                    failed=s.failed,
                    duration=s.duration_sec,
                    visual=normalize_visual(s.visual_state, rec.episode_name, s.step_index, objs),
                )
            )
        first = rec.steps[0]
        initial = (
            normalize_visual(first.visual_state, rec.episode_name, 0, objs)
            if first.step_index == 0
            else None
        )
        ep = EpisodeGrounding(
            name=rec.episode_name,
            instruction=rec.instruction,
            source=path,
            objects=objects,
            initial_visual=initial,
            steps=ground_steps,
            goal=[],
        )
        goal, rule = _goal(ep)
        out.append(ep.model_copy(update={"goal": goal, "goal_rule": rule}))
    return Grounding(episodes=out)


def _goal(ep: EpisodeGrounding) -> tuple[list[GroundLiteral], str]:
    """Offline goal: the changed facts of the final scene that involve a mentioned object."""
    visuals = [ep.initial_visual] + [s.visual for s in ep.steps]
    final = next((v for v in reversed(visuals) if v), None)
    if final is None:
        return [], "no scene data: goal not derived"
    words = tokens(ep.instruction)
    text = " " + " ".join(words) + " "
    mentioned = {
        o for o in ep.objects if " " + " ".join(tokens(o.replace("_", " "))) + " " in text
    }
    initial = ep.initial_visual or {}
    goal = []
    for key, value in final.items():
        if value is None:
            continue
        _, args = parse_fact(key)
        if not args or (mentioned and not any(a in mentioned for a in args)):
            continue
        if initial.get(key) == value:
            continue
        goal.append(GroundLiteral(fact=key, value=bool(value)))
    rule = (
        "final-scene facts that changed since the initial scene and involve an object "
        "the instruction mentions (" + ", ".join(sorted(mentioned)) + ")"
        if mentioned
        else "final-scene facts that changed since the initial scene (instruction "
        "mentions no known object)"
    )
    return goal, rule
