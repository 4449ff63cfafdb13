"""Stage 5, review: replay every step against the learned operators and revise."""

from __future__ import annotations

from collections import defaultdict

from popddl.learn.artifacts import (
    Concepts,
    EpisodeTrajectory,
    Grounding,
    GroundLiteral,
    LiftedLiteral,
    Operators,
    OperatorSpec,
    Reconstruction,
    Review,
    Revision,
)
from popddl.learn.concepts import TypeTree
from popddl.learn.data import fact_key, parse_fact
from popddl.learn.lifting import ground_literal
from popddl.learn.operators import derive_constraints, derive_precondition, support_steps
from popddl.learn.options import LearnOptions


def review_operators(
    grounding: Grounding,
    reconstruction: Reconstruction,
    operators: Operators,
    concepts: Concepts,
    options: LearnOptions,
) -> Review:
    """Replay every step with its operator's mode; revise, re-derive, verify.

    A mode literal that is already true in the replayed pre-state, on a fact no earlier
    step changed, means s_0 had it wrong (the evidence that the step changed the fact is
    the operator's mode): s_0 is revised and the episode replayed again. Preconditions
    and constraints are then derived again from the replayed pre-states (a literal that a
    revised pre-state violates is dropped, one that now holds everywhere is added), and
    every step is checked: applicable in its pre-state, effect one of the modes.
    """
    tree = TypeTree(concepts.types)
    models = {m.name: m for m in operators.operators}
    step_mode = {(sm.episode, sm.step): sm.mode for sm in operators.step_modes}
    trajs = {t.name: t for t in reconstruction.episodes}
    revisions: list[Revision] = []
    unresolved: list[Revision] = []
    replayed: list[EpisodeTrajectory] = []
    instances: dict[str, list[tuple]] = defaultdict(list)
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is None:
            continue
        modes = []
        for s in ep.steps:
            label = step_mode.get((ep.name, s.index))
            mode = next((m for m in models[s.operator].modes if m.label == label), None)
            if mode is None:
                unresolved.append(
                    Revision(
                        stage="review",
                        episode=ep.name,
                        step=s.index,
                        kind="effect not a mode",
                        detail=f"no mode {label!r} in {s.operator}",
                    )
                )
            modes.append(mode)
        initial = set(traj.initial)
        facts = list(traj.facts)
        flipped: set[str] = set()
        while True:
            states, effects, noop = _replay(ep, traj, modes, initial)
            if noop is None or noop[0] in flipped:
                break
            fact, value, step = noop
            flipped.add(fact)
            (initial.discard if value else initial.add)(fact)
            revisions.append(
                Revision(
                    stage="review",
                    episode=ep.name,
                    step=step,
                    kind="initial state revised",
                    detail=f"{fact} set to {int(not value)} in s_0: the step's mode sets it "
                    f"to {int(value)}, so it held the other value before",
                )
            )
        for eff in effects:
            for g in eff:
                if g.fact not in facts:
                    facts.append(g.fact)
        for t in range(len(ep.steps)):
            if sorted(states[t + 1]) != sorted(traj.states[t + 1]):
                revisions.append(
                    Revision(
                        stage="review",
                        episode=ep.name,
                        step=ep.steps[t].index,
                        kind="trajectory replayed",
                        detail="state after the step differs from the reconstruction",
                    )
                )
                break
        new = traj.model_copy(
            update={
                "facts": facts,
                "initial": sorted(initial),
                "effects": effects,
                "states": [sorted(st) for st in states],
            }
        )
        replayed.append(new)
        for t, s in enumerate(ep.steps):
            instances[s.operator].append((ep, s, set(states[t]), effects[t], new, t))
        goal = []
        for lit in traj.goal:
            if (lit.fact in states[-1]) == lit.value:
                goal.append(lit)
                continue
            # the replayed model contradicts the goal literal read from the final scene
            revisions.append(
                Revision(
                    stage="review",
                    episode=ep.name,
                    kind="goal revised",
                    detail=f"dropped {lit.fact}={int(lit.value)}: the replayed trajectory "
                    f"ends with {int(not lit.value)}",
                )
            )
        replayed[-1] = new.model_copy(update={"goal": goal})
    revised_models = []
    checked = 0
    for model in operators.operators:
        inst = instances.get(model.name, [])
        spec = OperatorSpec(name=model.name, param_types=model.param_types, kind=model.kind)
        pre, cons = model.precondition, model.constraints
        if inst and concepts.has_scene_data:
            changed = {(lit.predicate, tuple(lit.args)) for m in model.modes for lit in m.effect}
            pre = derive_precondition(spec, inst, concepts, tree, changed)
            cons = derive_constraints(spec, inst, concepts, tree)
            old_p = {_fmt_lifted(x) for x in model.precondition}
            new_p = {_fmt_lifted(x) for x in pre}
            old_c = {_fmt_constraint(c) for c in model.constraints}
            new_c = {_fmt_constraint(c) for c in cons}
            by_text = {_fmt_lifted(x): x for x in [*model.precondition, *pre]}
            for what, items in (
                ("dropped", sorted(old_p - new_p) + sorted(old_c - new_c)),
                ("added", sorted(new_p - old_p) + sorted(new_c - old_c)),
            ):
                for item in items:
                    lit = by_text.get(item)
                    causes = []
                    if lit is not None:
                        # the successful steps whose replayed pre-state changed on it
                        for ep, s, state, _e, _n, t in support_steps(inst):
                            fact = fact_key(ground_literal(lit, s.args))
                            old_traj = trajs.get(ep.name)
                            before = old_traj is not None and (fact in old_traj.states[t])
                            if (fact in state) != before:
                                causes.append(f"{ep.name}:{s.index}")
                    revisions.append(
                        Revision(
                            stage="review",
                            kind="precondition revised",
                            detail=f"{model.name}: {what} {item} (replayed pre-states"
                            + (f" of {len(causes)} step(s))" if causes else ")"),
                            steps=causes,
                        )
                    )
        new_model = model.model_copy(update={"precondition": pre, "constraints": cons})
        for ep, s, state, _eff, _, _ in inst:
            checked += 1
            if s.failed and any(not x[1].failed for x in inst):
                continue  # a failed attempt outside the precondition explains itself
            bad = [
                _fmt_lifted(lit)
                for lit in pre
                if (fact_key(ground_literal(lit, s.args)) in state) != lit.value
            ]
            bad += [_fmt_constraint(c) for c in cons if _blocked(c, s, state, ep, tree)]
            if bad:
                unresolved.append(
                    Revision(
                        stage="review",
                        episode=ep.name,
                        step=s.index,
                        kind="step not applicable",
                        detail=f"{model.name}: " + ", ".join(bad),
                    )
                )
        revised_models.append(new_model)
    return Review(
        operators=revised_models,
        trajectories=replayed,
        revisions=revisions,
        unresolved=unresolved,
        checked_steps=checked,
    )


def _replay(ep, traj, modes, initial):
    """States and effects of an episode replayed with the steps' modes from ``initial``.

    Also returns the first mode literal that is a no-op on a fact no earlier step changed
    (fact, value, step index), or None."""
    state = set(initial)
    states = [set(state)]
    effects = []
    touched: set[str] = set()
    noop = None
    for t, (s, mode) in enumerate(zip(ep.steps, modes, strict=True)):
        if mode is None:
            eff = [(g.fact, g.value) for g in traj.effects[t]]
        else:
            eff = [(fact_key(ground_literal(lit, s.args)), lit.value) for lit in mode.effect]
        for fact, value in eff:
            if noop is None and fact not in touched and (fact in state) == value:
                noop = (fact, value, s.index)
        for fact, value in eff:
            (state.add if value else state.discard)(fact)
            touched.add(fact)
        effects.append([GroundLiteral.model_construct(fact=f, value=v) for f, v in sorted(eff)])
        states.append(set(state))
    return states, effects, noop


def _blocked(c, s, state, ep, tree) -> bool:
    target = s.args[int(c.param[4:])]
    for f in state:
        p, args = parse_fact(f)
        if p == c.predicate and args[1] == target and tree.is_sub(ep.objects.get(args[0], "object"), c.var_type):
            return True
    return False


def _fmt_constraint(c) -> str:
    return f"forall ?v - {c.var_type}: not {c.predicate}(?v,{c.param})"


def _fmt_lifted(lit: LiftedLiteral) -> str:
    return ("" if lit.value else "not ") + f"{lit.predicate}({','.join(lit.args)})"
