"""The LLM stages after grounding: reconstruction, domain review, partial observability.

Each function takes the :class:`popddl.llm.stages.LLMBackend` (its client, base backend and
frame settings) and the stage's inputs, and returns the stage's artifact. The judgements
are the model's; the bookkeeping around them (replaying effects, clustering modes,
counting readings, estimating likelihoods) is the base backend's code, called as it is:

``effects`` / ``initial_state`` (stage 3, paper 4.1.2 b)
    The forward pass asks, per step, which facts the step added and deleted, from what was
    seen before and after it. The backward pass asks, per episode, for the initial state
    given the effects, the first perception and the goal; the answer must reach the goal
    when the effects are applied (checked here, repaired by the model: it may change the
    initial state, a step's effect, or drop a goal fact it believes misread).
``review`` (stage 5, paper 4.1.3)
    After the base review, one representative step per effect mode is shown to the VLM
    with its pre-state and effect. Disagreements revise that step's trajectory, the base
    backend re-derives operators and review from it, and the loop repeats (at most
    ``review_rounds`` revision rounds, each checked again) until the model finds nothing.
``contradiction_check`` / ``observables`` (stage 6, paper 4.2.1 b, c)
    Every contradiction between a known reading and the reviewed state is shown to the VLM,
    which calls it a perception error, a reconstruction error, or partial observability.
    Only the last kind is kept as evidence; the base backend counts the rest as agreeing
    readings. The model then proposes observables among the predicates with confirmed
    contradictions (or that a perception operator is used to reveal).
``active_observation`` (stage 7, paper 4.2.2 b)
    For each perception step the VLM names the fact it was meant to reveal and its outcome.
    The most frequent lifted fact per operator becomes the operator's intent, the outcome
    becomes the step's reading of that fact, and the base backend estimates the rules.
"""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict

from popddl.llm.errors import llm_error
from popddl.llm.messages import system_message, user_message
from popddl.llm.prompts import render


class _Answer(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EffectsAnswer(_Answer):
    add: list[str]
    delete: list[str]


class EffectRevision(_Answer):
    step: int
    fact: str
    value: Optional[Literal[0, 1]]  # null: the step does not change the fact


class InitialStateAnswer(_Answer):
    facts: dict[str, Literal[0, 1]]
    sources: dict[str, Literal["observed", "backward", "default"]] = {}
    revise_effects: list[EffectRevision] = []
    drop_goal: list[str] = []


class Mismatch(_Answer):
    fact: str
    part: Literal["before", "effect"]
    model_value: Literal[0, 1]
    observed_value: Literal[0, 1]


class ReviewAnswer(_Answer):
    consistent: bool
    mismatches: list[Mismatch] = []


class ContradictionVerdict(_Answer):
    verdict: Literal["perception_error", "reconstruction_error", "partially_observable"]
    reason: str = ""


class ObservableProposal(_Answer):
    predicate: str
    name: str
    meaning: str = ""


class ObservablesAnswer(_Answer):
    observables: list[ObservableProposal]


class IntentAnswer(_Answer):
    fact: str
    outcome: Literal["positive", "negative", "unclear"]


# ---------------------------------------------------------------------------------------
# what was seen at a moment of an episode


class Moments:
    """What the model is shown of an episode at time ``t`` (0: the start, t: the end of
    step t): the step's scene description, else its frames, else the perceived state as
    text (a dataset with structured readings only)."""

    def __init__(self, backend):
        self.backend = backend
        self._records: dict[str, object] = {}
        self._frames: dict[str, object] = {}
        self._lock = threading.Lock()

    def remember(self, episodes) -> None:
        """The (record, path) pairs the pipeline loaded, so later stages need not reread."""
        with self._lock:
            for record, path in episodes:
                self._records.setdefault(str(path), record)

    def _record(self, source: str):
        with self._lock:
            if source not in self._records:
                # a run resumed at a later stage: read the episode again
                from pydantic import ValidationError

                from popddl.dataset.schema import EpisodeRecord

                path = Path(source)
                if path.is_dir():
                    path = path / "annotations.json"
                try:
                    self._records[source] = EpisodeRecord.model_validate_json(
                        path.read_text(encoding="utf-8"))
                except (OSError, ValidationError) as exc:
                    raise llm_error("M056", "cannot read the episode the grounding names",
                                    file=str(path), expected="the episode's annotations.json",
                                    found=str(exc).splitlines()[0][:200]) from None
            return self._records[source]

    def at(self, ep, t: int) -> tuple[str, list]:
        """``t`` counts the episode's steps from 1 (0: the start), whatever their indices."""
        index = ep.steps[t - 1].index if t else 0
        record = self._record(ep.source)
        step = next((s for s in record.steps if s.step_index == index), None)
        if step is not None and step.scene_description:
            return step.scene_description, []
        with self._lock:
            if ep.source not in self._frames:
                from popddl.llm.stages import LazyFrames

                self._frames[ep.source] = (threading.Lock(),
                                           LazyFrames(self.backend, record, ep.source))
            lock, frames = self._frames[ep.source]
        # one decoder per episode, even when its steps are asked in parallel; episodes decode
        # side by side
        with lock:
            if step is not None and set(self.backend.cameras) & set(_cameras(frames.folder)):
                images = frames.at(index)
                if images:
                    return f"image(s) from the {', '.join(frames.cameras)} camera", images
        visual = ep.initial_visual if t == 0 else ep.steps[t - 1].visual
        return "perceived state " + perceived_text(visual), []


def _cameras(folder: Path) -> list[str]:
    from popddl.llm.video import cameras

    return list(cameras(folder))


def perceived_text(visual) -> str:
    if not visual:
        return "(nothing perceived)"
    return "(1 true, 0 false, null unknown): " + ", ".join(
        f"{k}={'null' if v is None else v}" for k, v in visual.items())


def _canonical(text: str) -> str | None:
    from popddl.llm.stages import read_fact

    parsed = read_fact(text)
    return f"{parsed[0]}({','.join(parsed[1])})" if parsed else None


def _predicates_text(vocab) -> str:
    return "\n".join(f"- {p.name}({', '.join(p.param_types)})" for p in vocab.predicates.values())


def _outcome(step) -> str:
    return "failed" if step.failed else "succeeded"


# ---------------------------------------------------------------------------------------
# stage 3


def reconstruction(backend, grounding, concepts, options):
    """Stage 3 with the model's effects (``effects``) and initial states (``initial_state``);
    the other part, when not on the model, comes from the base backend's reconstruction."""
    from popddl.learn.artifacts import Reconstruction
    from popddl.llm.stages import Vocabulary

    vocab = Vocabulary(concepts)
    base = None
    base_conditions = None
    if "effects" not in backend.stages or "initial_state" not in backend.stages:
        offline = backend.base.reconstruction(grounding, concepts, options)
        base = {t.name: t for t in offline.episodes}
        base_conditions = offline.conditions
    moments = backend.moments
    if "effects" in backend.stages:
        pairs = [(ep, t) for ep in grounding.episodes for t in range(1, len(ep.steps) + 1)]
        answers = backend.client.map(lambda p: _effects(backend, vocab, moments, *p), pairs)
        effects = {(ep.name, t): eff for (ep, t), eff in zip(pairs, answers, strict=True)}
    else:
        effects = {(ep.name, t + 1): {g.fact: g.value for g in base[ep.name].effects[t]}
                   for ep in grounding.episodes for t in range(len(ep.steps))}

    def one(ep):
        eff = [effects[(ep.name, t)] for t in range(1, len(ep.steps) + 1)]
        if "initial_state" in backend.stages:
            return _backward(backend, vocab, ep, eff)
        return _trajectory(ep, eff, base[ep.name].initial, base[ep.name].initial_source,
                           list(ep.goal), [])

    done = backend.client.map(one, grounding.episodes)
    episodes = [d[0] for d in done]
    # the misreading rates of the later stages are split by each sometimes-unknown
    # predicate's condition atom: the base's when it reconstructed a part, else chosen by
    # the same test against the model's trajectories
    if base_conditions is None:
        from popddl.learn.reconstruction import reading_conditions

        base_conditions = reading_conditions(grounding, episodes, concepts)
    return Reconstruction(episodes=episodes, revisions=[r for d in done for r in d[1]],
                          conditions=base_conditions)


def _effects(backend, vocab, moments, ep, t) -> dict[str, bool]:
    step = ep.steps[t - 1]
    universe = set(vocab.universe(ep.objects))
    before_visual = ep.initial_visual if t == 1 else ep.steps[t - 2].visual
    true_before = [k for k, v in (before_visual or {}).items() if v == 1]
    scene_before, images_before = moments.at(ep, t - 1)
    scene_after, images_after = moments.at(ep, t)

    def check(answer: EffectsAnswer) -> list[str]:
        problems = []
        for part in ("add", "delete"):
            for text in getattr(answer, part):
                if _canonical(text) not in universe:
                    problems.append(f"{part}: {text!r} is not a ground fact of the predicates "
                                    "over this episode's objects")
        both = {_canonical(x) for x in answer.add} & {_canonical(x) for x in answer.delete}
        problems += [f"{f!r} is both added and deleted" for f in sorted(both - {None})]
        return problems

    images = images_before + images_after
    answer = backend.client.ask(
        "effects",
        [system_message(render("system")),
         user_message(render("effects", predicates=_predicates_text(vocab), step=step.index,
                             episode=ep.name, action_text=step.text, operator=step.operator,
                             args=", ".join(step.args) or "none", outcome=_outcome(step),
                             state_before="\n".join(true_before) or "(none)",
                             scene_before=scene_before, scene_after=scene_after,
                             before_count=len(images_before)),
                      images, detail=backend.client.config.image_detail)],
        EffectsAnswer, check=check, role="vision" if images else "text",
    )
    out = {_canonical(x): True for x in answer.add}
    out.update({_canonical(x): False for x in answer.delete})
    return out


def _facts_of(ep, effects) -> list[str]:
    """The episode's fact universe in the base backend's order (the perceived facts, then
    goal facts never perceived), and any fact only an effect mentions."""
    from popddl.learn.readings import episode_arrays

    goal = [g.fact for g in ep.goal]
    seen = set(ep.initial_visual or ())
    for s in ep.steps:
        seen.update(s.visual or ())
    facts = list(episode_arrays(ep, goal if any(g not in seen for g in goal) else ()).facts)
    known = set(facts)
    for eff in effects:
        for f in eff:
            if f not in known:
                facts.append(f)
                known.add(f)
    return facts


def _replayed(facts, initial: set[str], effects) -> list[set[str]]:
    from popddl.learn.readings import states_from

    index = {f: j for j, f in enumerate(facts)}
    start = np.array([f in initial for f in facts], dtype=bool)
    rows = states_from(start, [{index[f]: v for f, v in eff.items()} for eff in effects])
    return [{facts[j] for j in np.nonzero(row)[0]} for row in rows]


def _trajectory(ep, effects, initial, sources, goal, revisions):
    from popddl.learn.artifacts import EpisodeTrajectory, GroundLiteral

    facts = _facts_of(ep, effects)
    states = _replayed(facts, set(initial), effects)
    visuals = [ep.initial_visual, *(s.visual for s in ep.steps)]
    unexplained = []
    # a change between two known readings that no inferred effect accounts for
    for t in range(len(ep.steps)):
        a, b = visuals[t] or {}, visuals[t + 1] or {}
        for f, v in b.items():
            if v is not None and a.get(f) is not None and a[f] != v and effects[t].get(f) != bool(v):
                unexplained.append(f"step {ep.steps[t].index}: {f} {a[f]}->{v}")
    traj = EpisodeTrajectory(
        name=ep.name,
        facts=facts,
        initial=[f for f in facts if f in states[0]],
        initial_source={f: sources.get(f, "default") for f in facts},
        effects=[[GroundLiteral(fact=f, value=v) for f, v in sorted(eff.items())]
                 for eff in effects],
        states=[[f for f in facts if f in st] for st in states],
        unexplained=unexplained,
        goal=goal,
    )
    return traj, revisions


def _backward(backend, vocab, ep, effects):
    from popddl.learn.artifacts import Revision

    facts = _facts_of(ep, effects)
    known = set(facts)
    goal = {g.fact: g.value for g in ep.goal}
    steps = "\n".join(
        f"{s.index}. {s.text} ({s.operator}({', '.join(s.args)}), {_outcome(s)}): "
        + (", ".join(("+" if v else "-") + f for f, v in sorted(eff.items())) or "no change")
        for s, eff in zip(ep.steps, effects, strict=True)
    )
    indices = [s.index for s in ep.steps]

    def revised(answer: InitialStateAnswer):
        eff = [dict(e) for e in effects]
        for r in answer.revise_effects:
            k = indices.index(r.step)
            fact = _canonical(r.fact)
            if r.value is None:
                eff[k].pop(fact, None)
            else:
                eff[k][fact] = bool(r.value)
        return eff

    def check(answer: InitialStateAnswer) -> list[str]:
        problems = [f"facts: {f!r} is not one of the episode's facts"
                    for f in answer.facts if _canonical(f) not in known]
        problems += [f"sources: {f!r} is not one of the episode's facts"
                     for f in answer.sources if _canonical(f) not in known]
        for r in answer.revise_effects:
            if r.step not in indices:
                problems.append(f"revise_effects: there is no step {r.step}")
            if _canonical(r.fact) not in known:
                problems.append(f"revise_effects: {r.fact!r} is not one of the episode's facts")
        problems += [f"drop_goal: {f!r} is not a goal fact"
                     for f in answer.drop_goal if _canonical(f) not in goal]
        if problems:
            return problems
        initial = {_canonical(f) for f, v in answer.facts.items() if v == 1}
        final = _replayed(facts, initial, revised(answer))[-1]
        dropped = {_canonical(f) for f in answer.drop_goal}
        return [f"with this initial state and the effects, {f} is {int(f in final)} after the "
                f"last step but the goal needs {int(v)}: change the initial state, a step's "
                "effect (revise_effects) or drop the goal fact (drop_goal)"
                for f, v in goal.items() if f not in dropped and (f in final) != v]

    answer = backend.client.ask(
        "initial_state",
        [system_message(render("system")),
         user_message(render("initial_state", episode=ep.name, instruction=ep.instruction,
                             goal="\n".join(f"{f} = {int(v)}" for f, v in goal.items())
                             or "(none)",
                             facts="\n".join(facts),
                             observed_initial=perceived_text(ep.initial_visual),
                             steps=steps))],
        InitialStateAnswer, check=check,
    )
    revisions = []
    eff = revised(answer)
    for r in answer.revise_effects:
        revisions.append(Revision(stage="reconstruction", episode=ep.name, step=r.step,
                                  kind="effect revised",
                                  detail=f"{_canonical(r.fact)} "
                                  + ("no longer changed" if r.value is None else f"set to {r.value}")
                                  + " by the step (model, goal consistency)"))
    dropped = {_canonical(f) for f in answer.drop_goal}
    for f in sorted(dropped):
        revisions.append(Revision(stage="reconstruction", episode=ep.name, kind="goal revised",
                                  detail=f"dropped {f}={int(goal[f])} (model, goal consistency)"))
    initial = {_canonical(f) for f, v in answer.facts.items() if v == 1}
    sources = {_canonical(f): s for f, s in answer.sources.items()}
    for f in facts:
        sources.setdefault(f, _source(ep, f, f in initial))
    kept = [g for g in ep.goal if g.fact not in dropped]
    return _trajectory(ep, eff, initial, sources, kept, revisions)


def _source(ep, fact: str, value: bool) -> str:
    """Where an initial value came from, when the model did not say."""
    first = (ep.initial_visual or {}).get(fact)
    if first is not None and bool(first) == value:
        return "observed"
    later = any((s.visual or {}).get(fact) is not None for s in ep.steps)
    return "backward" if later or first is not None else "default"


# ---------------------------------------------------------------------------------------
# stage 5


def _lifted_text(lit) -> str:
    return ("" if lit.value else "not ") + f"{lit.predicate}({', '.join(lit.args)})"


def _operator_text(model) -> str:
    lines = [f"{model.name}({', '.join(f'?arg{k} - {t}' for k, t in enumerate(model.param_types))})"
             f" [{model.kind}]",
             "precondition: " + (", ".join(_lifted_text(x) for x in model.precondition) or "none")]
    for m in model.modes:
        lines.append(f"mode {m.label} (p={m.probability:g}): "
                     + (", ".join(_lifted_text(x) for x in m.effect) or "no change"))
    return "\n".join(lines)


def review(backend, grounding, reconstruction, operators, concepts, options):
    """The base review, then the VLM's check of one step per effect mode, revised until the
    model agrees (at most ``backend.review_rounds`` revisions, each checked again)."""
    from popddl.learn.artifacts import Reconstruction, Revision

    result = backend.base.review(grounding, reconstruction, operators, concepts, options)
    episodes = {ep.name: ep for ep in grounding.episodes}
    order = {(ep.name, s.index): k for k, ep in enumerate(grounding.episodes) for s in ep.steps}
    vlm_revisions: list[Revision] = []
    left: list = []
    # check, revise, check again: at most review_rounds revisions, then what the model
    # still disputes is left unresolved (and not applied: nothing would check it)
    for revision_round in range(backend.review_rounds + 1):
        trajs = {t.name: t for t in result.trajectories}
        chosen = {}
        for sm in sorted(operators.step_modes, key=lambda sm: order.get((sm.episode, sm.step), 0)):
            if sm.episode in trajs and sm.episode in episodes:
                chosen.setdefault((sm.operator, sm.mode), sm)
        models = {m.name: m for m in result.operators}
        items = [(models[op], mode, sm, episodes[sm.episode], trajs[sm.episode])
                 for (op, mode), sm in sorted(chosen.items()) if op in models]
        answers = backend.client.map(lambda it: _review_one(backend, *it), items)
        left = [(it[2], m) for it, answer in zip(items, answers, strict=True)
                for m in answer.mismatches]
        if not left or revision_round == backend.review_rounds:
            break
        revised = {}
        for sm, mismatch in left:
            traj = revised.get(sm.episode, trajs[sm.episode])
            revised[sm.episode], note = _revise(episodes[sm.episode], traj, sm.step, mismatch)
            vlm_revisions.append(Revision(stage="review", episode=sm.episode, step=sm.step,
                                          kind="vlm review revised", detail=note))
        reconstruction = Reconstruction(
            episodes=[revised.get(t.name, t) for t in result.trajectories],
            revisions=list(reconstruction.revisions) + vlm_revisions,  # (they stay as judged)
            conditions=dict(reconstruction.conditions))
        operators = backend.base.operators(grounding, reconstruction, concepts, options)
        result = backend.base.review(grounding, reconstruction, operators, concepts, options)
    unresolved = [Revision(stage="review", episode=sm.episode, step=sm.step,
                           kind="vlm review unresolved",
                           detail=f"{m.fact} ({m.part}): model {m.model_value}, seen "
                           f"{m.observed_value} after {backend.review_rounds} revision round(s)")
                  for sm, m in left]
    return result.model_copy(update={"revisions": vlm_revisions + list(result.revisions),
                                     "unresolved": list(result.unresolved) + unresolved})


def _review_one(backend, model, mode_label, sm, ep, traj) -> ReviewAnswer:
    k = next(i for i, s in enumerate(ep.steps) if s.index == sm.step)
    step = ep.steps[k]
    mode = next(m for m in model.modes if m.label == mode_label)
    from popddl.learn.lifting import ground_literal

    effect = [("" if lit.value else "not ") + _canonical_fact(ground_literal(lit, step.args))
              for lit in mode.effect]
    facts = set(traj.facts)
    scene_before, images_before = backend.moments.at(ep, k)
    scene_after, images_after = backend.moments.at(ep, k + 1)

    def check(answer: ReviewAnswer) -> list[str]:
        problems = [f"{m.fact!r} is not one of the episode's facts"
                    for m in answer.mismatches if _canonical(m.fact) not in facts]
        if answer.consistent == bool(answer.mismatches):
            problems.append("consistent must be true exactly when there are no mismatches")
        return problems

    images = images_before + images_after
    return backend.client.ask(
        "review",
        [system_message(render("system")),
         user_message(render("review", operator_model=_operator_text(model), mode=mode_label,
                             step=sm.step, episode=ep.name, action_text=step.text,
                             outcome=_outcome(step),
                             state_before="\n".join(traj.states[k]) or "(none)",
                             effect="\n".join(effect) or "no change",
                             scene_before=scene_before, scene_after=scene_after),
                      images, detail=backend.client.config.image_detail)],
        ReviewAnswer, check=check, role="vision" if images else "text",
    )


def _canonical_fact(fact) -> str:
    return f"{fact[0]}({','.join(fact[1])})"


def _revise(ep, traj, step_index: int, mismatch: Mismatch):
    """The trajectory with one step's symbolic description corrected as the VLM saw it."""
    from popddl.learn.artifacts import GroundLiteral

    k = next(i for i, s in enumerate(ep.steps) if s.index == step_index)
    fact = _canonical(mismatch.fact)
    value = bool(mismatch.observed_value)
    effects = [{g.fact: g.value for g in eff} for eff in traj.effects]
    initial = set(traj.initial)
    if mismatch.part == "effect":
        before = fact in traj.states[k]
        if before == value:
            effects[k].pop(fact, None)
        else:
            effects[k][fact] = value
        note = f"{fact} after the step: {value:d} as seen (was {mismatch.model_value})"
    else:
        earlier = [i for i in range(k) if fact in effects[i]]
        if earlier:
            effects[earlier[-1]][fact] = value
            note = (f"{fact} before the step: {value:d} as seen, set by step "
                    f"{ep.steps[earlier[-1]].index}")
        else:
            (initial.add if value else initial.discard)(fact)
            note = f"{fact} before the step: {value:d} as seen, so in s_0 as well"
    facts = list(traj.facts) + ([fact] if fact not in traj.facts else [])
    states = _replayed(facts, initial, effects)
    sources = dict(traj.initial_source)
    if fact in set(traj.initial) ^ initial:
        sources[fact] = "backward"
    new = traj.model_copy(update={
        "facts": facts,
        "initial": [f for f in facts if f in initial],
        "initial_source": sources,
        "effects": [[GroundLiteral(fact=f, value=v) for f, v in sorted(e.items())] for e in effects],
        "states": [[f for f in facts if f in st] for st in states],
    })
    return new, note


# ---------------------------------------------------------------------------------------
# stage 6


def contradictions(grounding, review) -> list[tuple]:
    """(episode, t, fact, reconstructed, perceived) for every known reading that differs
    from the reviewed state, t = 0 for the initial scene."""
    trajs = {t.name: t for t in review.trajectories}
    out = []
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is None:
            continue
        visuals = [ep.initial_visual, *(s.visual for s in ep.steps)]
        for t, visual in enumerate(visuals):
            state = set(traj.states[t])
            for fact, value in (visual or {}).items():
                if value is not None and bool(value) != (fact in state):
                    out.append((ep, t, fact, int(fact in state), int(value)))
    return out


def observability(backend, grounding, review, concepts, options):
    from popddl.learn.artifacts import Grounding

    notes: dict[str, Counter] = {}
    if "contradiction_check" in backend.stages:
        found = contradictions(grounding, review)
        limit = backend.contradiction_limit
        if limit is not None:
            # the first ``limit`` of each predicate, in dataset order, are checked; the rest
            # stand as found (confirmed), so the limit bounds the cost, not the evidence
            seen: Counter = Counter()
            checked = []
            for c in found:
                pred = c[2].split("(", 1)[0]
                seen[pred] += 1
                if seen[pred] <= limit:
                    checked.append(c)
                else:
                    notes.setdefault(pred, Counter())["unchecked"] += 1
            found = checked
        verdicts = backend.client.map(lambda c: _check_contradiction(backend, *c), found)
        corrected: dict[tuple[str, int], dict] = {}
        for (ep, t, fact, reconstructed, _), verdict in zip(found, verdicts, strict=True):
            pred = fact.split("(", 1)[0]
            notes.setdefault(pred, Counter())[verdict.verdict] += 1
            if verdict.verdict != "partially_observable":
                # not evidence of partial observability: the reading counts as agreeing
                visual = corrected.setdefault((ep.name, t), dict(
                    (ep.initial_visual if t == 0 else ep.steps[t - 1].visual) or {}))
                visual[fact] = reconstructed
        if corrected:
            episodes = []
            for ep in grounding.episodes:
                update = {}
                if (ep.name, 0) in corrected:
                    update["initial_visual"] = corrected[(ep.name, 0)]
                steps = [s.model_copy(update={"visual": corrected[(ep.name, t)]})
                         if (ep.name, t) in corrected else s
                         for t, s in enumerate(ep.steps, start=1)]
                if steps != list(ep.steps):
                    update["steps"] = steps
                episodes.append(ep.model_copy(update=update) if update else ep)
            grounding = Grounding(episodes=episodes)
    result = backend.base.observability(grounding, review, concepts, options)
    stats = []
    for p in result.predicates:
        if p.predicate in notes:
            n = notes[p.predicate]
            checked = (f"VLM check: {n['partially_observable']} of "
                       f"{sum(n.values()) - n['unchecked']} contradiction(s) confirmed, "
                       f"{n['perception_error']} perception error(s), "
                       f"{n['reconstruction_error']} reconstruction error(s)"
                       + (f", {n['unchecked']} not checked (limit)" if n["unchecked"] else ""))
            p = p.model_copy(update={"reason": "; ".join(x for x in (p.reason, checked) if x)})
        stats.append(p)
    result = result.model_copy(update={"predicates": stats})
    if "observables" in backend.stages:
        result = _form_observables(backend, result, concepts)
    return result


def _check_contradiction(backend, ep, t, fact, reconstructed, perceived) -> ContradictionVerdict:
    scene, images = backend.moments.at(ep, t)
    action = "the initial scene" if t == 0 else ep.steps[t - 1].text
    return backend.client.ask(
        "contradiction_check",
        [system_message(render("system")),
         user_message(render("contradiction_check", episode=ep.name,
                             step=ep.steps[t - 1].index if t else 0,
                             action_text=action, fact=fact, reconstructed=reconstructed,
                             perceived=perceived, scene=scene),
                      images, detail=backend.client.config.image_detail)],
        ContradictionVerdict, role="vision" if images else "text",
    )


def _form_observables(backend, result, concepts):
    candidates = [p for p in result.predicates if p.contradictions > 0 or p.observable]
    if not candidates:
        return result
    names = {p.predicate for p in candidates}
    lines = "\n".join(
        f"- {p.predicate}: {p.contradictions} contradiction(s) in {p.readings} known reading(s), "
        f"{p.unknown} unknown" + (f" ({p.reason})" if p.reason else "")
        for p in candidates)

    def check(answer: ObservablesAnswer) -> list[str]:
        problems = []
        for o in answer.observables:
            if o.predicate not in names:
                problems.append(f"{o.predicate!r} is not one of the listed predicates")
            elif o.name != f"obs_{o.predicate}":
                problems.append(f"the observable of {o.predicate} must be named obs_{o.predicate}")
        return problems

    answer = backend.client.ask(
        "observables",
        [system_message(render("system")),
         user_message(render("observables", candidates=lines))],
        ObservablesAnswer, check=check,
    )
    chosen = {o.predicate: o for o in answer.observables}
    stats = []
    for p in result.predicates:
        if p.predicate in chosen:
            meaning = chosen[p.predicate].meaning
            why = f"observable proposed by the model: {meaning}" if meaning else \
                "observable proposed by the model"
            p = p.model_copy(update={"observable": True,
                                     "reason": "; ".join(x for x in (p.reason, why) if x)})
        elif p.predicate in names:
            p = p.model_copy(update={"observable": False, "reason": "; ".join(
                x for x in (p.reason, "left out by the model (noise)") if x)})
        stats.append(p)
    order = [p.name for p in concepts.predicates]
    observables = [n for n in order if n in chosen]
    return result.model_copy(update={"predicates": stats, "observables": observables})


# ---------------------------------------------------------------------------------------
# stage 7


def observation(backend, grounding, review, observability, concepts, options):
    from popddl.learn.artifacts import Grounding
    from popddl.learn.lifting import fact_pattern
    from popddl.llm.stages import Vocabulary, read_fact

    hidden = set(observability.observables)
    vocab = Vocabulary(concepts)
    asks = []
    for ep in grounding.episodes:
        universe = vocab.universe(ep.objects)
        for t, step in enumerate(ep.steps, start=1):
            if step.kind != "perception":
                continue
            args = set(step.args)
            candidates = [f for f in universe if f.split("(", 1)[0] in hidden
                          and args & set(read_fact(f)[1])]
            if candidates:
                asks.append((ep, t, candidates))
    answers = backend.client.map(lambda a: _intent(backend, *a), asks)
    patterns: dict[str, Counter] = {}
    readings: dict[tuple[str, int], dict] = {}
    for (ep, t, _), answer in zip(asks, answers, strict=True):
        step = ep.steps[t - 1]
        pred, fargs = read_fact(answer.fact)
        patterns.setdefault(step.operator, Counter())[(pred, *fact_pattern(tuple(fargs), step.args))] += 1
        visual = readings.setdefault((ep.name, t), dict(step.visual or {}))
        visual[_canonical(answer.fact)] = {"positive": 1, "negative": 0}.get(answer.outcome)
    intents = dict(observability.intents)
    for op, counts in patterns.items():
        # the fact most often named; ties to the first in sorted order, for a stable domain
        best = max(sorted(counts), key=lambda k: counts[k])
        intents[op] = list(best)
    episodes = []
    for ep in grounding.episodes:
        steps = [s.model_copy(update={"visual": readings[(ep.name, t)]})
                 if (ep.name, t) in readings else s for t, s in enumerate(ep.steps, start=1)]
        episodes.append(ep.model_copy(update={"steps": steps})
                        if any((ep.name, t) in readings for t in range(1, len(steps) + 1)) else ep)
    return backend.base.observation(
        Grounding(episodes=episodes), review,
        observability.model_copy(update={"intents": intents}), concepts, options)


def _intent(backend, ep, t, candidates) -> IntentAnswer:
    step = ep.steps[t - 1]
    scene, images = backend.moments.at(ep, t)
    allowed = set(candidates)

    def check(answer: IntentAnswer) -> list[str]:
        if _canonical(answer.fact) in allowed:
            return []
        return [f"{answer.fact!r} is not one of the listed facts; copy one exactly"]

    return backend.client.ask(
        "active_observation",
        [system_message(render("system")),
         user_message(render("active_observation", action_text=step.text,
                             operator=step.operator, args=", ".join(step.args),
                             episode=ep.name, step=step.index,
                             candidates="\n".join(candidates),
                             scene=scene),
                      images, detail=backend.client.config.image_detail)],
        IntentAnswer, check=check, role="vision" if images else "text",
    )
