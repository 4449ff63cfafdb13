"""The offline backend: every stage as a deterministic algorithm over structured data.

Where the paper asks an LLM for a judgement (goal from the instruction, which quantified
constraint matters, whether a rare effect is a perception glitch, the intent of a look) this
backend applies a fixed, documented rule (see ``docs/learning.md``). Per-episode numeric
work runs on numpy arrays: readings are ``int8 (T+1, F)`` with -1 for unknown, states are
``bool (T+1, F)``.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import Counter, defaultdict
from dataclasses import dataclass

import numpy as np

from popddl.lang.writer import RESERVED
from popddl.learn.artifacts import (
    Concepts,
    EpisodeGrounding,
    EpisodeTrajectory,
    Grounding,
    GroundLiteral,
    GroundStep,
    LiftedLiteral,
    Mode,
    Observability,
    ObservationModel,
    ObservationRuleSpec,
    OperatorModel,
    Operators,
    OperatorSpec,
    PredicateObservability,
    PredicateSpec,
    QuantifiedConstraint,
    Reconstruction,
    Review,
    Revision,
    StepMode,
    TypeSpec,
)
from popddl.learn.backend import Episodes
from popddl.learn.data import Fact, fact_key, learn_error, parse_fact
from popddl.learn.emit import MARKER_TYPE
from popddl.learn.evidence import (
    JEFFREYS,
    MisreadRates,
    fit_failure_prior,
    split_test,
)
from popddl.learn.lifting import is_perception, lift_action, tokens
from popddl.learn.options import LearnOptions

MOVABLE = "movable_item"
FIXED = "fixed_item"
_PDDL_NAME = re.compile(r"[a-z][a-z0-9_\-]*\Z")
# condition and effect keywords, which cannot name a predicate (the writer's list)
_RESERVED = RESERVED
# type names the learned domain uses itself: a category may not take one of them
_RESERVED_TYPES = frozenset(["object", MOVABLE, FIXED, MARKER_TYPE])


# ---------------------------------------------------------------------------------------
# Types


class TypeTree:
    def __init__(self, types: list[TypeSpec]):
        self.parent = {t.name: t.parent for t in types}

    def ancestors(self, name: str) -> list[str]:
        out = [name]
        seen = {name}
        while name in self.parent and self.parent[name] not in seen:
            name = self.parent[name]
            out.append(name)
            seen.add(name)
        if out[-1] != "object":
            out.append("object")
        return out

    def is_sub(self, sub: str, sup: str) -> bool:
        return sup in self.ancestors(sub)

    def lca(self, names) -> str:
        names = sorted(set(names))
        if not names:
            return "object"
        common = self.ancestors(names[0])
        for n in names[1:]:
            anc = set(self.ancestors(n))
            common = [a for a in common if a in anc]
        return common[0] if common else "object"

    def subtypes(self, name: str) -> list[str]:
        return sorted(t for t in self.parent if t != name and self.is_sub(t, name))


def _norm_visual(
    visual: dict[str, int | None] | None, episode: str, step: int, objects: dict[str, str] | None
) -> dict[str, int | None] | None:
    if visual is None:
        return None
    out: dict[str, int | None] = {}
    for key, value in visual.items():
        try:
            fact = parse_fact(key)
        except ValueError:
            raise learn_error(
                "L104",
                "cannot read a visual-state fact",
                episode=episode,
                step=step,
                expected="pred(arg1,arg2) with object names",
                found=repr(key),
            ) from None
        if objects is not None:
            for a in fact[1]:
                if a not in objects:
                    raise learn_error(
                        "L104",
                        "visual-state fact names an object the episode does not list",
                        episode=episode,
                        step=step,
                        expected="one of: " + ", ".join(sorted(objects)),
                        found=f"{a!r} in {key!r}",
                    )
        out[fact_key(fact)] = value
    return out


def _action_steps(rec, path):
    indices = [s.step_index for s in rec.steps]
    if any(b <= a for a, b in itertools.pairwise(indices)):
        raise learn_error(
            "L105",
            "step indices are not increasing",
            episode=rec.episode_name,
            file=path,
            expected="0, 1, 2, ...",
            found=", ".join(map(str, indices)),
        )
    steps = [s for s in rec.steps if s.step_index >= 1]
    if not steps:
        raise learn_error(
            "L101",
            "episode has no steps",
            episode=rec.episode_name,
            file=path,
            expected="at least one step with step_index >= 1",
            found=f"{len(rec.steps)} step record(s), none an action",
        )
    for s in steps:
        if not s.action_text or not s.action_text.strip():
            raise learn_error(
                "L102",
                "step has no action text",
                episode=rec.episode_name,
                step=s.step_index,
                file=path,
                expected="action_text such as 'open the yellow drawer on the left'",
                found=repr(s.action_text),
            )
    return steps


def _objects(rec) -> dict[str, str] | None:
    if rec.objects is None:
        return None
    return {k.lower(): v.lower() for k, v in rec.objects.items()}


# ---------------------------------------------------------------------------------------
# Per-episode arrays


@dataclass
class _Arrays:
    facts: list[str]
    parsed: list[Fact]
    index: dict[str, int]
    readings: np.ndarray  # int8 (T+1, F), -1 unknown
    covers: np.ndarray  # bool (T, F): step t+1 has every object of fact f among its args
    touches: np.ndarray  # bool (T, F): step t+1 has some object of fact f among its args


_ARRAY_CACHE: dict[int, tuple[EpisodeGrounding, tuple, _Arrays]] = {}


def _replayed(grounding: Grounding, review: Review):
    """Each grounded episode that has a replayed trajectory, with it and its readings."""
    trajs = {t.name: t for t in review.trajectories}
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is not None:
            yield ep, traj, _arrays(ep)


def _truth(arr: _Arrays, traj) -> np.ndarray:
    """The reconstructed truth of each read fact at each step, shaped like the readings."""
    col = {f: j for j, f in enumerate(arr.facts)}
    truth = np.zeros(arr.readings.shape, dtype=bool)
    for t, st in enumerate(traj.states):
        for f in st:
            if f in col:
                truth[t, col[f]] = True
    return truth


def _arrays(ep: EpisodeGrounding, extra: list[str] = ()) -> _Arrays:
    """The episode's readings as arrays; stages 3, 6 and 7 read the same episode, so the
    arrays are kept (keyed by the episode object, which is immutable) for the process."""
    key = tuple(extra)
    hit = _ARRAY_CACHE.get(id(ep))
    if hit is not None and hit[0] is ep and hit[1] == key:
        return hit[2]
    if len(_ARRAY_CACHE) > 200_000:
        _ARRAY_CACHE.clear()
    arr = _build_arrays(ep, extra)
    _ARRAY_CACHE[id(ep)] = (ep, key, arr)
    return arr


def clear_caches() -> None:
    """Forget the per-episode arrays (the pipeline calls it after each run)."""
    _ARRAY_CACHE.clear()


def _build_arrays(ep: EpisodeGrounding, extra: list[str] = ()) -> _Arrays:
    keys: dict[str, None] = {}
    visuals = [ep.initial_visual] + [s.visual for s in ep.steps]
    for v in visuals:
        if v:
            keys.update(dict.fromkeys(v))
    keys.update(dict.fromkeys(extra))
    facts = list(keys)
    parsed = [parse_fact(f) for f in facts]
    index = {f: i for i, f in enumerate(facts)}
    T = len(ep.steps)
    readings = np.full((T + 1, len(facts)), -1, dtype=np.int8)
    for t, v in enumerate(visuals):
        if v:
            for k, val in v.items():
                if val is not None:
                    readings[t, index[k]] = val
    covers = np.zeros((T, len(facts)), dtype=bool)
    touches = np.zeros((T, len(facts)), dtype=bool)
    for t, s in enumerate(ep.steps):
        args = set(s.args)
        for j, (_, fargs) in enumerate(parsed):
            covers[t, j] = all(a in args for a in fargs)
            touches[t, j] = any(a in args for a in fargs)
    return _Arrays(facts, parsed, index, readings, covers, touches)


def _visual_keys(ep: EpisodeGrounding) -> set[str]:
    keys = set(ep.initial_visual or ())
    for s in ep.steps:
        keys.update(s.visual or ())
    return keys


def _states_from(initial: np.ndarray, effects: list[dict[int, bool]]) -> np.ndarray:
    states = np.zeros((len(effects) + 1, initial.shape[0]), dtype=bool)
    states[0] = initial
    for t, eff in enumerate(effects, start=1):
        states[t] = states[t - 1]
        for j, v in eff.items():
            states[t, j] = v
    return states


def _lift_literal(fact: Fact, value: bool, args: list[str]) -> LiftedLiteral:
    pos = {}
    for k, a in enumerate(args):
        pos.setdefault(a, f"?arg{k}")
    return LiftedLiteral(predicate=fact[0], args=[pos[a] for a in fact[1]], value=value)


def _ground_literal(lit: LiftedLiteral, args: list[str]) -> Fact:
    return lit.predicate, tuple(args[int(a[4:])] if a.startswith("?arg") else a for a in lit.args)


# ---------------------------------------------------------------------------------------
# The backend


class OfflineBackend:
    name = "offline"

    # -- stage 1 ------------------------------------------------------------------------
    def concepts(self, episodes: Episodes, options: LearnOptions) -> Concepts:
        has_scene = any(rec.has_scene_data for rec, _ in episodes)
        categories: dict[str, str] = {}
        pred_arity: dict[str, int] = {}
        pred_cats: dict[str, list[set[str]]] = {}
        movable: set[str] = set()
        op_cats: dict[str, list[set[str]]] = {}
        op_kind: dict[str, str] = {}
        op_phrases: dict[str, dict[str, None]] = defaultdict(dict)

        def add_category(name, cat, rec, path):
            old = categories.setdefault(name, cat)
            if old != cat:
                raise learn_error(
                    "L104",
                    "object has two categories across episodes",
                    episode=rec.episode_name,
                    file=path,
                    expected=f"{name} - {old}",
                    found=f"{name} - {cat}",
                )

        for rec, path in episodes:
            steps = _action_steps(rec, path)
            objs = _objects(rec)
            if rec.has_scene_data and objs is None:
                raise learn_error(
                    "L104",
                    "episode has visual states but no objects map",
                    episode=rec.episode_name,
                    file=path,
                    expected='"objects": {"pink_cup": "cup", ...}',
                    found="no objects",
                )
            for name, cat in (objs or {}).items():
                if cat in _RESERVED_TYPES:
                    raise learn_error(
                        "L104",
                        f"category {cat!r} is a type name the learned domain uses itself",
                        episode=rec.episode_name,
                        file=path,
                        expected="a category such as cup, drawer, block (not "
                        + ", ".join(sorted(_RESERVED_TYPES)) + ")",
                        found=f"{name} - {cat}",
                    )
                for word, what in ((name, "object name"), (cat, "category")):
                    if not _PDDL_NAME.match(word):
                        raise learn_error(
                            "L104",
                            f"{what} cannot be a PDDL name",
                            episode=rec.episode_name,
                            file=path,
                            expected="a letter, then letters, digits, '_' or '-'",
                            found=repr(word),
                        )
                add_category(name, cat, rec, path)
            seen_values: dict[str, set[int]] = defaultdict(set)
            for s in rec.steps:
                visual = _norm_visual(s.visual_state, rec.episode_name, s.step_index, objs)
                for key, value in (visual or {}).items():
                    pred, args = parse_fact(key)
                    if pred not in pred_arity and (
                        not _PDDL_NAME.match(pred)
                        or pred in _RESERVED
                        or pred.startswith(("obs_", "obs-", "last_action_"))
                    ):
                        raise learn_error(
                            "L104",
                            "predicate name cannot be used in the domain",
                            episode=rec.episode_name,
                            step=s.step_index,
                            expected="a PDDL name, not a keyword, not starting with obs_ or last_action_",
                            found=repr(pred),
                        )
                    arity = pred_arity.setdefault(pred, len(args))
                    if arity != len(args):
                        raise learn_error(
                            "L104",
                            "predicate used with two arities",
                            episode=rec.episode_name,
                            step=s.step_index,
                            expected=f"{pred} with {arity} argument(s)",
                            found=key,
                        )
                    cats = pred_cats.setdefault(pred, [set() for _ in args])
                    for i, a in enumerate(args):
                        cats[i].add(objs[a])
                    if value is not None:
                        seen_values[key].add(value)
            for key, vals in seen_values.items():
                pred, args = parse_fact(key)
                if len(vals) == 2 and len(args) == 2:
                    movable.add(objs[args[0]])
            for s in steps:
                lifted, cats = lift_action(
                    s.action_text,
                    objs,
                    episode=rec.episode_name,
                    step=s.step_index,
                    nouns=options.category_nouns,
                )
                if objs is None:
                    for name, cat in cats.items():
                        add_category(name, cat, rec, path)
                slots = op_cats.setdefault(lifted.operator, [set() for _ in lifted.args])
                for i, a in enumerate(lifted.args):
                    slots[i].add(categories[a])
                perception = is_perception(lifted.operator, s.step_name)
                if perception or lifted.operator not in op_kind:
                    op_kind[lifted.operator] = "perception" if perception else "manipulation"
                op_phrases[lifted.operator][lifted.template] = None

        cats_used = sorted(set(categories.values()))
        types: list[TypeSpec] = []
        fixed = [c for c in cats_used if c not in movable]
        if has_scene and movable and fixed:
            types += [TypeSpec(name=MOVABLE), TypeSpec(name=FIXED)]
            types += [TypeSpec(name=c, parent=MOVABLE) for c in cats_used if c in movable]
            types += [TypeSpec(name=c, parent=FIXED) for c in fixed]
        else:
            types += [TypeSpec(name=c) for c in cats_used]
        tree = TypeTree(types)
        predicates = [
            PredicateSpec(name=p, param_types=[tree.lca(c) for c in pred_cats[p]])
            for p in sorted(pred_cats)
        ]
        operators = [
            OperatorSpec(
                name=op,
                param_types=[tree.lca(c) for c in op_cats[op]],
                kind=op_kind[op],
                phrases=list(op_phrases[op]),
            )
            for op in sorted(op_cats)
        ]
        return Concepts(
            types=types,
            categories=dict(sorted(categories.items())),
            predicates=predicates,
            operators=operators,
            has_scene_data=has_scene,
        )

    # -- stage 2 ------------------------------------------------------------------------
    def grounding(self, episodes: Episodes, concepts: Concepts, options: LearnOptions) -> Grounding:
        known_ops = {o.name: o for o in concepts.operators}
        out = []
        for rec, path in episodes:
            steps = _action_steps(rec, path)
            objs = _objects(rec)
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
                        visual=_norm_visual(s.visual_state, rec.episode_name, s.step_index, objs),
                    )
                )
            first = rec.steps[0]
            initial = (
                _norm_visual(first.visual_state, rec.episode_name, 0, objs)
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
            goal, rule = self._goal(ep)
            out.append(ep.model_copy(update={"goal": goal, "goal_rule": rule}))
        return Grounding(episodes=out)

    @staticmethod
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

    # -- stage 3 ------------------------------------------------------------------------
    def reconstruction(
        self, grounding: Grounding, concepts: Concepts, options: LearnOptions
    ) -> Reconstruction:
        episodes = []
        revisions: list[Revision] = []
        hidden_preds = set()
        for ep in grounding.episodes:
            for v in [ep.initial_visual] + [st.visual for st in ep.steps]:
                for key, val in (v or {}).items():
                    if val is None:
                        hidden_preds.add(key.split("(", 1)[0])
        for ep in grounding.episodes:
            if ep.initial_visual is None and all(st.visual is None for st in ep.steps):
                # a text-only episode in a run with scene data (--extend across the two
                # kinds): nothing to reconstruct; later stages use its durations only
                revisions.append(Revision(
                    stage="reconstruction", episode=ep.name, kind="not reconstructed",
                    detail="no scene data: the episode counts for operator rewards only"))
                continue
            traj, revs = self._reconstruct(ep, hidden_preds)
            episodes.append(traj)
            revisions += revs
        # then each predicate's misreading rates against the reconstruction price the
        # readings, and a segment takes the value its readings make likelier (one sighting
        # of a block in an open drawer outweighs later misses when a block is never seen
        # where it is not). The rates are re-estimated on the first RATE_SAMPLE episodes
        # until they settle (at most EM_PASSES times: the first reconstruction's errors
        # bias them), then every episode is reconstructed once more with them.
        by_name = {t.name: t for t in episodes}
        sample = [ep for ep in grounding.episodes if ep.name in by_name][:RATE_SAMPLE]
        rates = _evidence_rates(grounding, by_name, hidden_preds, concepts)
        for _ in range(EM_PASSES - 1):
            redo = {ep.name: self._reconstruct(ep, hidden_preds, rates)[0] for ep in sample}
            new = _evidence_rates(grounding, redo, hidden_preds, concepts)
            settled = (new.wrong, new.total) == (rates.wrong, rates.total)
            rates = new
            if settled:
                break
        episodes, revisions = [], []
        for ep in grounding.episodes:
            if ep.initial_visual is None and all(st.visual is None for st in ep.steps):
                revisions.append(Revision(
                    stage="reconstruction", episode=ep.name, kind="not reconstructed",
                    detail="no scene data: the episode counts for operator rewards only"))
                continue
            traj, revs = self._reconstruct(ep, hidden_preds, rates)
            episodes.append(traj)
            revisions += revs
        return Reconstruction(
            episodes=episodes,
            revisions=revisions,
            conditions={p: [q, list(idx)] for p, (q, idx) in rates.conditions.items()},
        )

    def _reconstruct(
        self, ep: EpisodeGrounding, hidden_preds: set[str] = frozenset(), rates=None
    ) -> tuple[EpisodeTrajectory, list[Revision]]:
        goal_facts = [g.fact for g in ep.goal]
        arr = _arrays(ep, goal_facts if any(g not in _visual_keys(ep) for g in goal_facts) else ())
        R = arr.readings
        T, F = len(ep.steps), len(arr.facts)
        manip = np.array([s.kind == "manipulation" for s in ep.steps], dtype=bool)
        # Forward-backward inference per fact. Only a manipulation step whose arguments
        # include every object of the fact can change it, so the fact is constant between
        # two such steps: each of those segments takes one value, voted by its readings
        # (readings right after a look that touches the fact win). A segment with no reading
        # keeps the value before it; leading ones take the first later value (backward
        # pass); an effect is a change of value between segments.
        known = R >= 0
        changed = known[:-1] & known[1:] & (R[:-1] != R[1:])
        unexplained = [
            f"step {ep.steps[t].index}: {arr.facts[j]} {R[t, j]}->{R[t + 1, j]}"
            for t, j in zip(*np.nonzero(changed & ~(arr.covers & manip[:, None])), strict=True)
        ]
        perception = ~manip
        # a step labelled failure left the state as it was (the paper's failure mode): it
        # neither cuts a segment nor carries an effect
        failed = np.array([s.failed for s in ep.steps], dtype=bool)
        effects: list[dict[int, bool]] = [{} for _ in range(T)]
        initial = np.zeros(F, dtype=bool)
        source: dict[str, str] = {}
        can_change = arr.covers & (manip & ~failed)[:, None]
        reveal = arr.touches & perception[:, None]
        latest = np.array([p in hidden_preds for p, _ in arr.parsed], dtype=bool)
        err = None
        if rates is not None:
            table = rates.table()
            base = np.array([table[p][0] for p, _ in arr.parsed]).T.reshape(2, F)
            err = np.broadcast_to(base[:, None, :], (2, T + 1, F)).copy()
            for j, (p, fargs) in enumerate(arr.parsed):
                cond = rates.conditions.get(p)
                if cond is None:
                    continue
                q, idx = cond
                jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
                if jc is None:
                    continue
                # the condition atom's reading at each row (a visible fact: drawer open)
                c = R[:, jc]
                _, by_c = table[p]
                for row in (0, 1):
                    err[row, :, j] = np.where(
                        c < 0, base[row, j], np.where(c == 1, by_c[1][row], by_c[0][row]))
        margin = None
        if rates is not None:
            margin = np.array([p in rates.conditions for p, _ in arr.parsed], dtype=bool)
        initial, seen, eff = segment_values(R, can_change, reveal, latest, err, margin)
        for t, j in zip(*np.nonzero(eff >= 0), strict=True):
            effects[int(t)][int(j)] = bool(eff[t, j])
        for j in range(F):
            if not seen[j]:
                source[arr.facts[j]] = "default"
            elif R[0, j] >= 0 and bool(R[0, j]) == initial[j]:
                source[arr.facts[j]] = "observed"
            else:
                source[arr.facts[j]] = "backward"
        revisions: list[Revision] = []
        dropped: list[GroundLiteral] = []
        # goal consistency: s_T must satisfy the goal; revise s_0 or the effects, else fail
        for lit in ep.goal:
            j = arr.index[lit.fact]
            states = _states_from(initial, effects)
            if states[T, j] == lit.value:
                continue
            eff_steps = [t for t in range(T) if j in effects[t]]
            last = eff_steps[-1] if eff_steps else -1
            if last < 0 and source[lit.fact] == "default":
                initial[j] = lit.value
                revisions.append(
                    Revision(
                        stage="reconstruction",
                        episode=ep.name,
                        kind="initial state revised",
                        detail=f"{lit.fact} set to {int(lit.value)} in s_0 (no reading; goal)",
                    )
                )
                continue
            # a step after the last effect that touches the fact and whose after-reading
            # agrees with the goal, seen after a gap in the readings, carries the effect
            gap = [
                t
                for t in range(last + 1, T)
                if arr.covers[t, j]
                and manip[t]
                and R[t, j] < 0
                and (R[t + 1, j] < 0 or bool(R[t + 1, j]) == lit.value)
            ]
            if gap:
                t = gap[-1]
                effects[t][j] = lit.value
                revisions.append(
                    Revision(
                        stage="reconstruction",
                        episode=ep.name,
                        step=ep.steps[t].index,
                        kind="effect revised",
                        detail=f"effect {lit.fact}={int(lit.value)} added (unseen before; goal)",
                    )
                )
                continue
            if last >= 0:
                s = ep.steps[last]
                raise learn_error(
                    "L301",
                    "a step's observed effect contradicts the episode goal",
                    episode=ep.name,
                    step=s.index,
                    expected=f"{lit.fact} = {int(lit.value)} at the end (goal)",
                    found=f"step {s.index} ({s.text!r}) sets {lit.fact} = "
                    f"{int(not lit.value)} and no later step changes it",
                )
            # nothing changed the fact and s_0 saw it: the goal literal is the suspect
            # (a misread final scene); revise the goal
            dropped.append(lit)
            revisions.append(
                Revision(
                    stage="reconstruction",
                    episode=ep.name,
                    kind="goal revised",
                    detail=f"dropped {lit.fact}={int(lit.value)}: no step changes it and "
                    f"s_0 observed {int(not lit.value)}",
                )
            )
        states = _states_from(initial, effects)
        traj = EpisodeTrajectory(
            name=ep.name,
            facts=arr.facts,
            initial=[arr.facts[j] for j in np.nonzero(initial)[0]],
            initial_source=source,
            effects=[
                # built here from validated data: skip pydantic's per-object validation
                [GroundLiteral.model_construct(fact=arr.facts[j], value=v) for j, v in sorted(eff.items())]
                for eff in effects
            ],
            states=[[arr.facts[j] for j in np.nonzero(row)[0]] for row in states],
            unexplained=unexplained,
            goal=[g for g in ep.goal if g not in dropped],
        )
        return traj, revisions

    # -- stage 4 ------------------------------------------------------------------------
    def operators(
        self,
        grounding: Grounding,
        reconstruction: Reconstruction,
        concepts: Concepts,
        options: LearnOptions,
    ) -> Operators:
        tree = TypeTree(concepts.types)
        trajs = {t.name: t for t in reconstruction.episodes} if reconstruction else {}
        instances: dict[str, list[tuple]] = defaultdict(list)
        for ep in grounding.episodes:
            traj = trajs.get(ep.name)
            for t, s in enumerate(ep.steps):
                pre = set(traj.states[t]) if traj else set()
                eff = traj.effects[t] if traj else []
                instances[s.operator].append((ep, s, pre, eff, traj, t))
        conditions = {
            p: (q, tuple(idx)) for p, (q, idx) in (reconstruction.conditions if reconstruction else {}).items()
        }
        rates = _misread_rates(_rate_sample(grounding, trajs), trajs, conditions)
        # one Beta prior on failure probability for every operator (empirical Bayes over
        # their attempts and failures): a rarely tried operator borrows strength
        scene = {
            name: _with_scene(inst, concepts) for name, inst in instances.items()
        }
        prior = fit_failure_prior(
            [(len(v), sum(x[1].failed for x in v)) for v in scene.values()]
        )
        # steps whose effect a reviewer (the LLM backend's VLM) revised keep that effect: the
        # evidence rules below never move them to another mode
        judged = {
            (r.episode, r.step)
            for r in (reconstruction.revisions if reconstruction else [])
            if r.kind == "vlm review revised"
        }
        models = []
        step_modes = []
        revisions: list[Revision] = []
        for spec in concepts.operators:
            inst = instances.get(spec.name, [])
            model, smodes, revs = self._operator(
                spec, inst, concepts, tree, options, rates, prior, judged
            )
            models.append(model)
            step_modes += smodes
            revisions += revs
        return Operators(
            operators=models, step_modes=step_modes, revisions=revisions, prior=prior.to_json()
        )

    def _operator(self, spec, inst, concepts, tree, options, rates=None, prior=None, judged=()):
        revisions = []
        every = inst
        inst = _with_scene(inst, concepts)
        n = len(inst)
        keyed = [(not s.failed, _lifted_changes(s, eff)) for _ep, s, _, eff, *_ in inst]
        fixed = [(ep.name, s.index) in judged for ep, s, *_ in inst]
        target, revs = _cluster_modes(spec.name, inst, keyed, rates or MisreadRates(), fixed)
        revisions += revs
        merged = Counter(target)
        if options.deterministic and merged:
            top = max(merged, key=lambda k: (merged[k], k[0]))
            target = [top] * n
            merged = Counter({top: n})
        mode_keys = sorted(merged, key=lambda k: (not k[0], -merged[k], sorted(k[1])))
        if (
            n
            and not options.deterministic
            and options.estimate == "posterior"
            and not any(not k[0] for k in mode_keys)
        ):
            # never seen failing is not "cannot fail": the posterior keeps a failure mode
            mode_keys.append((False, frozenset()))
        labels = {}
        succ = fail = 0
        for k in mode_keys:
            if k[0]:
                labels[k] = f"success_{succ}"
                succ += 1
            else:
                labels[k] = f"fail_{fail}"
                fail += 1
        counts = [merged.get(k, 0) for k in mode_keys]
        if options.estimate == "posterior" and not options.deterministic:
            probs = _posterior_probabilities(counts, [k[0] for k in mode_keys], prior)
        else:
            probs = _rounded_probabilities(counts)
        modes = [
            Mode(
                label=labels[k],
                success=k[0],
                effect=[
                    LiftedLiteral(predicate=p, args=list(a), value=v) for p, a, v in sorted(k[1])
                ],
                count=merged.get(k, 0),
                probability=p,
            )
            for k, p in zip(mode_keys, probs, strict=True)
        ]
        step_modes = []
        for (ep, s, *_), t in zip(inst, target, strict=True):
            step_modes.append(
                StepMode(episode=ep.name, step=s.index, operator=spec.name, mode=labels[t])
            )
        changed_atoms = {(p, a) for k in mode_keys for p, a, _ in k[1]}
        precondition, constraints = [], []
        if concepts.has_scene_data and inst:
            precondition = self._precondition(spec, inst, concepts, tree, changed_atoms)
            constraints = self._constraints(spec, inst, concepts, tree)
        durations = [s.duration for _, s, *_ in every if s.duration is not None]
        mean = round(float(np.mean(durations)), 6) if durations else None
        model = OperatorModel(
            name=spec.name,
            param_types=spec.param_types,
            kind=spec.kind,
            precondition=precondition,
            constraints=constraints,
            modes=modes,
            reward=None if mean is None else -mean,
            instances=len(every),
            mean_duration=mean,
        )
        return model, step_modes, revisions

    @staticmethod
    def _candidate_atoms(spec, concepts, tree):
        params = [f"?arg{k}" for k in range(len(spec.param_types))]
        for pred in concepts.predicates:
            for combo in itertools.permutations(range(len(params)), len(pred.param_types)):
                if all(
                    tree.is_sub(spec.param_types[k], t)
                    for k, t in zip(combo, pred.param_types, strict=True)
                ):
                    yield pred.name, tuple(params[k] for k in combo)

    def _precondition(self, spec, inst, concepts, tree, changed_atoms):
        """Literals over the parameters that hold in the pre-state of every successful step.

        A failed attempt is no evidence against a literal (the attempt may have failed
        because the literal did not hold), so only successes count, unless the operator
        never succeeded. A literal true in every success stays, however few they are; only a
        success without it removes it. Kept: positive literals, and negative ones on atoms
        the operator changes (its effects' own preconditions, e.g. ``(not (open ?arg0))``
        for opening).
        """
        inst = _support(inst)
        out = []
        for pred, vargs in self._candidate_atoms(spec, concepts, tree):
            values = set()
            for _, s, pre, *_ in inst:
                fact = fact_key((pred, tuple(s.args[int(v[4:])] for v in vargs)))
                values.add(fact in pre)
                if len(values) > 1:
                    break
            if len(values) != 1:
                continue
            value = values.pop()
            if value or (pred, vargs) in changed_atoms:
                out.append(LiftedLiteral(predicate=pred, args=list(vargs), value=value))
        # a negative literal implied by a positive one (never both true in any demonstrated
        # state, e.g. holding ?arg0 excludes gripper_empty) is redundant
        index = _state_index(inst)
        positives = [lit for lit in out if lit.value]
        return [
            lit
            for lit in out
            if lit.value or not any(_never_together(a, lit, index) for a in positives)
        ]

    def _constraints(self, spec, inst, concepts, tree):
        """``forall ?v - T: not p(?v, ?argK)`` ("no cup in front of the drawer").

        Proposed when the demonstrations show the ordering: in some episode an object stood
        in relation p to the operator's argument earlier and was moved away before the
        operator ran (a cup picked from in front of the drawer, then the drawer opened; the
        box pushed off the drawer top, then a cup placed there), unless something else
        explains the move: the blocker is one of the operator's own arguments, or a later
        step of the episode puts something into the same relation with the target. T is the
        common type of those blockers; the constraint must hold in every pre-state of the
        operator.
        """
        out = []
        for pred in concepts.predicates:
            if len(pred.param_types) != 2:
                continue
            param_decl = pred.param_types[1]
            for k, ptype in enumerate(spec.param_types):
                if not tree.is_sub(ptype, param_decl):
                    continue
                blockers: set[str] = set()
                support = 0
                for ep, s, pre, _, traj, t in inst:
                    if traj is None:
                        continue
                    target = s.args[k]
                    # the ordering is explained otherwise when a later step puts something
                    # into the same relation with the target (the slot was cleared for it:
                    # the box pushed off the drawer top so that a cup can be placed there
                    # later says nothing about picking a cup in front of that drawer)
                    later = any(
                        g.value and parse_fact(g.fact)[0] == pred.name
                        and parse_fact(g.fact)[1][1] == target
                        for eff in traj.effects[t + 1:] for g in eff
                    )
                    if later:
                        continue
                    found = False
                    for st in traj.states[:t]:
                        for fact in st:
                            p, args = parse_fact(fact)
                            # a blocker that is one of the operator's own arguments was
                            # moved to be used (a block picked from the drawer, then placed
                            # on its top), not to make way
                            if (p == pred.name and args[1] == target and fact not in pre
                                    and args[0] not in s.args):
                                blockers.add(ep.objects.get(args[0], "object"))
                                found = True
                    support += found
                if not blockers:
                    continue
                common = tree.lca(blockers)
                for vtype in [common] if self._constraint_holds(pred.name, common, k, inst, tree) else sorted(blockers):
                    if self._constraint_holds(pred.name, vtype, k, inst, tree):
                        out.append(
                            QuantifiedConstraint(
                                var_type=vtype,
                                predicate=pred.name,
                                var_position=0,
                                param=f"?arg{k}",
                                support=support,
                            )
                        )
        return out

    @staticmethod
    def _constraint_holds(pred, vtype, k, inst, tree):
        for ep, s, pre, *_ in inst:
            target = s.args[k]
            for fact in pre:
                p, args = parse_fact(fact)
                if p == pred and args[1] == target and tree.is_sub(ep.objects.get(args[0], "object"), vtype):
                    return False
        return True

    # -- stage 5 ------------------------------------------------------------------------
    def review(
        self,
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
                pre = self._precondition(spec, inst, concepts, tree, changed)
                cons = self._constraints(spec, inst, concepts, tree)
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
                            for ep, s, state, _e, _n, t in _support(inst):
                                fact = fact_key(_ground_literal(lit, s.args))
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
                    if (fact_key(_ground_literal(lit, s.args)) in state) != lit.value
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

    # -- stage 6 ------------------------------------------------------------------------
    def observability(
        self, grounding: Grounding, review: Review, concepts: Concepts, options: LearnOptions
    ) -> Observability:
        readings = Counter()
        unknown = Counter()
        contra = Counter()
        for _ep, traj, arr in _replayed(grounding, review):
            pred = np.array([p for p, _ in arr.parsed] or [""], dtype=object)[: len(arr.parsed)]
            R = arr.readings
            if options.open_pass:
                # one stage, no reconstruction: the raw readings are the evidence; a
                # predicate is suspect when a reading is unknown or changes where no step
                # touches it
                known = R >= 0
                flips = known[:-1] & known[1:] & (R[:-1] != R[1:]) & ~arr.covers
                bad = flips.sum(axis=0)
                for j, p in enumerate(pred):
                    readings[p] += int(known[:, j].sum())
                    unknown[p] += int((~known[:, j]).sum())
                    contra[p] += int(bad[j])
                continue
            truth = _truth(arr, traj)
            known = R >= 0
            wrong = known & (R.astype(bool) != truth)
            for j, p in enumerate(pred):
                readings[p] += int(known[:, j].sum())
                unknown[p] += int((~known[:, j]).sum())
                contra[p] += int(wrong[:, j].sum())
        suspect = {p for p in readings if unknown[p] or contra[p]}
        intents = (
            {} if options.open_pass else _perception_intents(grounding, review, options, suspect)
        )
        intent_preds = {v[0]: op for op, v in intents.items()}
        stats = []
        observables = []
        for spec in concepts.predicates:
            p = spec.name
            n, c, u = readings[p], contra[p], unknown[p]
            rate = c / n if n else 0.0
            reason = ""
            if options.open_pass:
                obs = u > 0 or c > 0
                reason = "open-pass: raw readings unknown or inconsistent" if obs else ""
            else:
                obs = c >= options.min_contradictions and rate >= options.observability_threshold
                if obs:
                    reason = f"{c} contradictions in {n} readings"
                elif p in intent_preds:
                    obs = True
                    reason = f"what {intent_preds[p]} is used to reveal"
            if options.deterministic:
                obs, reason = False, ""
            stats.append(
                PredicateObservability(
                    predicate=p,
                    readings=n,
                    unknown=u,
                    contradictions=c,
                    rate=round(rate, 6),
                    observable=obs,
                    reason=reason,
                )
            )
            if obs:
                observables.append(p)
        return Observability(
            method="open-pass" if options.open_pass else "contradiction",
            threshold=options.observability_threshold,
            min_contradictions=options.min_contradictions,
            predicates=stats,
            observables=observables,
            intents={op: list(v) for op, v in intents.items()},
        )

    # -- stage 7 ------------------------------------------------------------------------
    def observation(
        self,
        grounding: Grounding,
        review: Review,
        observability: Observability,
        concepts: Concepts,
        options: LearnOptions,
    ) -> ObservationModel:
        hidden = set(observability.observables)
        if not hidden or options.deterministic:
            return ObservationModel(rules=[], skipped=[])
        models = {m.name: m for m in review.operators}
        pred_types = {p.name: p.param_types for p in concepts.predicates}
        raw_truth = observability.method == "open-pass"
        ctx_cache: dict = {}

        def contexts(op, pattern):
            key = (op, pattern)
            if key not in ctx_cache:
                ctx_cache[key] = _context(models[op], pattern) if op else []
            return ctx_cache[key]

        # a sample counts for a rule only where the rule applies: its context (what the
        # action guarantees) holds in the replayed state after the step (a failed opening
        # leaves the drawer closed, and the rule for a look into an open drawer says nothing
        # about a closed one)
        conditions, tests = ({}, {}) if raw_truth else _condition_templates(
            itertools.islice(_replayed(grounding, review), RATE_SAMPLE), hidden,
            lambda ep, t: t == 0 or models[ep.steps[t - 1].operator].kind == "manipulation",
            concepts,
        )
        samples = _observation_samples(
            grounding, review, hidden, raw_truth, None if raw_truth else contexts, conditions
        )
        pooled = {True: Counter(), False: Counter()}  # passive evidence per predicate
        for (op, p, _), (_, _, by, _) in samples.items():
            if op is None or models[op].kind == "manipulation":
                for truth in (True, False):
                    pooled[truth][(p, "n")] += by[truth][0]
                    pooled[truth][(p, "pos")] += by[truth][1]
                    pooled[truth][(p, "none")] += by[truth][2]
        noisy, persistent = _error_persistence(grounding, review, hidden, models)
        rules: list[ObservationRuleSpec] = []
        skipped: list[str] = []
        raw: dict = {}
        uninformative: list[str] = []
        # does a passive report depend on the truth at all? Tested once per predicate and
        # condition value over every passive reading (the perceiver's property, like the
        # pooling below): where it does not, both rules of a pattern get the pooled counts
        group: dict = defaultdict(lambda: {True: [0, 0, 0], False: [0, 0, 0]})
        for (o, p, _pat), (_n, _k, by, by_cond) in samples.items():
            if o is not None and models[o].kind != "manipulation":
                continue
            for cv, src in ((None, by), (True, by_cond[True]), (False, by_cond[False])):
                for truth in (True, False):
                    for i in range(3):
                        group[p, cv][truth][i] += src[truth][i]
        no_truth = set()
        dependence = {}
        for key, counts in group.items():
            stat, df, informative = _truth_dependence(counts)
            if df:
                dependence[f"{key[0]}" + ("" if key[1] is None else f" {key[1]}")] = {
                    "statistic": round(stat, 3), "df": df, "informative": informative}
            if df and not informative:
                no_truth.add(key)
        ops = [None, *sorted(models)]
        for op in ops:
            for p in sorted(hidden):
                if op is not None and models[op].kind == "manipulation" and p in persistent:
                    skipped.append(
                        f"{op}/{p}: a misreading persists after the step (the perceiver "
                        "repeats its judgement), so a passive report there is no new evidence"
                    )
                    continue
                cands = [(k, v) for k, v in samples.items() if k[0] == op and k[1] == p]
                if not cands:
                    continue
                active = op is not None and models[op].kind == "perception"
                as_passive = active and options.no_active_obs
                cands.sort(key=lambda kv: (-sum(a.startswith("?arg") for a in kv[0][2]), -kv[1][0]))
                chosen = None
                intent = observability.intents.get(op) if active and not as_passive else None
                for key, (n, k, *_) in cands:
                    if active and not as_passive and not any(a.startswith("?arg") for a in key[2]):
                        continue
                    if intent is not None and (key[1], *key[2]) != tuple(intent):
                        continue
                    if n and k / n >= options.known_fraction:
                        chosen = (key, samples[key])
                        break
                label = op or "init"
                if chosen is None:
                    skipped.append(
                        f"{label}/{p}: no pattern has a known reading in "
                        f"{options.known_fraction:.0%} of its steps"
                    )
                    continue
                (_, _, pattern), (_, _, by, by_cond) = chosen
                kind = "init" if op is None else ("active" if active and not as_passive else "passive")
                var_types = _var_types(pattern, pred_types[p], models.get(op))
                context = _context(models[op], pattern) if op else []
                for lit in context:
                    for a in lit.args:
                        if a not in var_types:
                            var_types[a] = models[op].param_types[int(a[4:])]
                # the rule is split by its predicate's chosen condition (passive and initial
                # rules): each value of the condition atom gets its own likelihoods, and a
                # value the data never shows gets no rule (no claim without samples)
                variants: list[tuple[list[LiftedLiteral], dict, str, bool | None]] = [
                    ([], by, "", None)]
                if kind != "active" and not as_passive and p in conditions:
                    q, idx = conditions[p]
                    atom_args = [pattern[i] for i in idx]
                    in_ctx = {(c.predicate, tuple(c.args)): c.value for c in context}
                    variants = []
                    for cv in (True, False):
                        fixed = in_ctx.get((q, tuple(atom_args)))
                        if fixed is not None and fixed != cv:
                            continue  # the action guarantees the other value
                        cond = [] if fixed is not None else [
                            LiftedLiteral(predicate=q, args=atom_args, value=cv)]
                        variants.append((cond, by_cond[cv], ("_" if cv else "_not_") + q, cv))
                for cond, vby, suffix, cv in variants:
                    if not as_passive and min(vby[True][0] + vby[True][2],
                                              vby[False][0] + vby[False][2]) == 0:
                        n_true = vby[True][0] + vby[True][2]
                        n_false = vby[False][0] + vby[False][2]
                        if not n_true and not n_false:
                            skipped.append(f"{label}/{p}{suffix}: no samples")
                        else:
                            skipped.append(
                                f"{label}/{p}{suffix}: samples only where the fact is "
                                f"{'true' if n_true else 'false'}; a one-sided rule would "
                                "claim evidence the data cannot support"
                            )
                        continue
                    if kind != "active" and not as_passive and (p, cv) in no_truth:
                        both = [vby[True][i] + vby[False][i] for i in range(3)]
                        vby = {True: list(both), False: list(both)}
                        uninformative.append(f"{label}/{p}{suffix}")
                    self._emit_rules(rules, skipped, kind, label, op, p, pattern, var_types,
                                     context, cond, suffix, vby, as_passive, pooled,
                                     kind != "active" and p not in noisy and not raw_truth,
                                     raw)
        pooling = {}
        if not raw_truth and not options.no_active_obs:
            rules, pooling = _shrink_rules(rules, raw)
        if uninformative or dependence:
            tests = {**tests, "truth_dependence": dependence,
                     "uninformative": {"rules": uninformative}}
        rules, replay = _replay_readings(rules, raw)
        return ObservationModel(
            rules=rules, skipped=skipped, conditions=tests, pooling=pooling, replay=replay
        )

    @staticmethod
    def _emit_rules(rules, skipped, kind, label, op, p, pattern, var_types, context, cond,
                    suffix, by, as_passive, pooled, smooth, raw):
        """The two rules (fact true, fact false) of one pattern and condition value.

        ``smooth``: a predicate partially observable only because a look is used to reveal
        it, with no misreading in the data, gets add-one smoothing for its passive reports,
        so the model does not claim a glance that the demonstrator did not trust."""
        for truth in (True, False):
            n, pos, none = by[truth]
            if as_passive:
                n, pos, none = (pooled[truth][(p, k)] for k in ("n", "pos", "none"))
            if n + none == 0:
                skipped.append(f"{label}/{p}{suffix}/{'true' if truth else 'false'}: no samples")
                continue
            if smooth:
                pos, n = pos + 1, n + 2
            # reported true / reported false / not reported (an unknown reading): the rule's
            # three branches, so an observation without the report keeps the likelihood the
            # data gave it
            p_pos, _p_neg, p_none = _rounded_probabilities([pos, n - pos, none])
            raw[f"{kind}_{label}_{p}{suffix}_{'true' if truth else 'false'}"] = (
                [pos, n - pos, none],
                ("active" if kind == "active" else "passive", p, truth,
                 tuple((c.predicate, c.value) for c in cond)),
            )
            rules.append(
                ObservationRuleSpec(
                    name=f"{kind}_{label}_{p}{suffix}_{'true' if truth else 'false'}",
                    kind=kind,
                    operator=op,
                    predicate=p,
                    pattern=list(pattern),
                    var_types=dict(sorted(var_types.items())),
                    context=context,
                    truth=truth,
                    condition=cond,
                    p_positive=p_pos,
                    p_unreported=p_none,
                    samples=n + none,
                )
            )


# ---------------------------------------------------------------------------------------
# helpers


def _state_index(inst) -> list[dict[str, list[tuple[str, ...]]]]:
    """Every distinct state of the trajectories behind ``inst``, by predicate."""
    seen = {}
    for *_, traj, _t in inst:
        if traj is None or id(traj) in seen:
            continue
        seen[id(traj)] = traj
    states = {frozenset(st) for traj in seen.values() for st in traj.states}
    out = []
    for st in states:
        by: dict[str, list[tuple[str, ...]]] = defaultdict(list)
        for f in st:
            p, args = parse_fact(f)
            by[p].append(args)
        out.append(by)
    return out


def _never_together(a: LiftedLiteral, b: LiftedLiteral, index) -> bool:
    """No demonstrated state has ``a`` and ``b`` (as atoms) true under one binding."""
    for by in index:
        for fa in by.get(a.predicate, ()):
            bind = dict(zip(a.args, fa, strict=True))
            for fb in by.get(b.predicate, ()):
                full = dict(bind)
                ok = True
                for v, o in zip(b.args, fb, strict=True):
                    if full.setdefault(v, o) != o:
                        ok = False
                # distinct parameters stand for distinct objects
                if ok and len(set(full.values())) == len(full):
                    return False
    return True


def _error_persistence(grounding, review, hidden, models):
    """Which hidden predicates are ever misread passively (``noisy``), and which repeat a
    misreading after a manipulation step that did not change the fact (``persistent``: in
    at least 90% of the cases seen)."""
    wrong = Counter()
    again = Counter()
    noisy = set()
    for ep, traj, arr in _replayed(grounding, review):
        truth = _truth(arr, traj)
        R = arr.readings
        for j, (p, _) in enumerate(arr.parsed):
            if p not in hidden:
                continue
            for t in range(R.shape[0]):
                passive = t == 0 or models[ep.steps[t - 1].operator].kind == "manipulation"
                bad = R[t, j] >= 0 and bool(R[t, j]) != truth[t, j]
                if bad and passive:
                    noisy.add(p)
                if t == 0 or not passive or truth[t, j] != truth[t - 1, j]:
                    continue
                if R[t - 1, j] >= 0 and bool(R[t - 1, j]) != truth[t - 1, j] and R[t, j] >= 0:
                    wrong[p] += 1
                    again[p] += bad
    persistent = {p for p in wrong if again[p] >= 0.9 * wrong[p]}
    return noisy, persistent


def _observation_samples(grounding, review, preds, raw_truth=False, contexts=None, conditions=None):
    """Per (operator or None for s_0, predicate, pattern): [steps, known readings,
    {truth: [n_reported, n_reported_true, n_unreported]}], from the visual readings
    against the replayed states. A failed step with no reading is not counted among the
    steps (for the known fraction) but is an unreported sample. ``contexts(op, pattern)``,
    when given, lists literals a sample's replayed state must satisfy to count.
    ``conditions`` (predicate -> (q, positions)) adds a fourth item: the same counts split
    by the value of the condition atom ``q(fact args at positions)`` in the state."""
    samples: dict[tuple, list] = {}
    for ep, traj, arr in _replayed(grounding, review):
        for t in range(len(ep.steps) + 1):
            step = ep.steps[t - 1] if t else None
            args = step.args if step else []
            op = step.operator if step else None
            state = set(traj.states[t])
            applies: dict[tuple, bool] = {}
            for j, (p, fargs) in enumerate(arr.parsed):
                if p not in preds:
                    continue
                pattern = _pattern(fargs, args)
                if contexts is not None and op is not None:
                    ok = applies.get(pattern)
                    if ok is None:
                        ok = applies[pattern] = all(
                            (fact_key(_ground_literal(lit, args)) in state) == lit.value
                            for lit in contexts(op, pattern)
                        )
                    if not ok:
                        continue
                entry = samples.get((op, p, pattern))
                if entry is None:
                    entry = samples[op, p, pattern] = [
                        0, 0, {True: [0, 0, 0], False: [0, 0, 0]},
                        {c: {True: [0, 0, 0], False: [0, 0, 0]} for c in (True, False)},
                    ]
                cond = None
                if conditions and p in conditions:
                    q, idx = conditions[p]
                    cond = fact_key((q, tuple(fargs[i] for i in idx))) in state
                r = int(arr.readings[t, j])
                # a failed step's missing reading is part of its failure (a look that did
                # not happen), not a sign that the pattern goes unseen: it does not count
                # against the known fraction
                failed = step is not None and step.failed
                if not (failed and r < 0):
                    entry[0] += 1
                if r < 0:
                    if not raw_truth:  # no report at all: the rule's "unreported" branch
                        entry[2][arr.facts[j] in state][2] += 1
                        if cond is not None:
                            entry[3][cond][arr.facts[j] in state][2] += 1
                    continue
                entry[1] += 1
                truth = bool(r) if raw_truth else (arr.facts[j] in state)
                entry[2][truth][0] += 1
                entry[2][truth][1] += r
                if cond is not None:
                    entry[3][cond][truth][0] += 1
                    entry[3][cond][truth][1] += r
    return samples


def _perception_intents(grounding, review, options, suspect) -> dict[str, tuple[str, ...]]:
    """What each active-perception operator is used to reveal.

    Candidates: patterns that mention one of the operator's arguments, whose readings after
    the operator are known (``known_fraction``), that are not fixed by its precondition,
    and whose predicate either gave the perceiver trouble somewhere (an unknown reading or a
    contradiction: ``suspect``) or is changed by no operator (a property the robot can only
    find out, not bring about). The intent is the candidate whose true value varies most
    across the demonstrations (highest entropy; a look whose outcome was predictable reveals
    nothing), provided it varies at all.
    """
    models = {m.name: m for m in review.operators}
    perception = {name for name, m in models.items() if m.kind == "perception"}
    if not perception:
        return {}
    preds = {parse_fact(f)[0] for t in review.trajectories for f in t.facts}
    changed = {lit.predicate for m in models.values() for mode in m.modes for lit in mode.effect}
    preds = {p for p in preds if p in suspect or p not in changed}
    samples = _observation_samples(grounding, review, preds)
    out = {}
    for op in sorted(perception):
        fixed = {(lit.predicate, tuple(lit.args)) for lit in models[op].precondition}
        best = None
        for (o, p, pattern), (n, k, by, _) in samples.items():
            if o != op or not any(a.startswith("?arg") for a in pattern) or (p, pattern) in fixed:
                continue
            if not n or k / n < options.known_fraction:
                continue
            n1, n0 = by[True][0], by[False][0]
            if not n1 or not n0:
                continue
            q = n1 / (n1 + n0)
            entropy = -(q * np.log2(q) + (1 - q) * np.log2(1 - q))
            key = (entropy, sum(a.startswith("?arg") for a in pattern), p)
            if best is None or key > best[0]:
                best = (key, (p, *pattern))
        if best is not None:
            out[op] = best[1]
    return out


# a segment's readings decide its value only with a likelihood ratio of at least 3 (log 3:
# "positive" evidence); below it they are no evidence, and the fact keeps its neighbours'
# value (a block in a closed drawer, reported absent whatever the truth, stays unknown)
EVIDENCE = math.log(3.0)


def segment_values(R, can_change, reveal, latest, rates=None, margin=None):
    """Forward-backward values of every fact of an episode at once.

    ``R`` int8 (T+1, F) readings (-1 unknown); ``can_change`` bool (T, F): step t may change
    fact f; ``reveal`` bool (T, F): step t is a look touching f; ``latest`` bool (F,): vote
    by the latest reading. ``rates`` float (2, F) or (2, T+1, F), when given, are each
    fact's (each reading's) misreading rates ([1]: P(read 0 | true), [0]: P(read 1 |
    false)): a segment without a look then takes the maximum-likelihood value of its
    readings, when its likelihood ratio is at least 3 (``EVIDENCE``; ``margin`` bool (F,),
    when given, says which facts need it: those whose rates are split by a condition, so
    that the uninformative readings are priced apart; the others need only a strict
    majority of likelihood); weaker evidence is none, so uninformative readings leave a
    fact unknown.
    Returns the initial values, which facts had any evidence, and the effects int8 (T, F)
    (-1 none, else the new value). :func:`segment_values_naive` is the per-fact twin the
    tests compare against.
    """
    S, F = R.shape
    cols = np.arange(F)
    seg = np.zeros((S, F), dtype=np.int64)
    seg[1:] = np.cumsum(can_change, axis=0)
    known = R >= 0
    rev = np.zeros((S, F), dtype=bool)
    rev[1:] = reveal & known[1:]
    cc = np.broadcast_to(cols, (S, F))
    tt = np.broadcast_to(np.arange(S)[:, None], (S, F))
    cnt = np.zeros((2, S, F), dtype=np.int64)
    ones = np.zeros((2, S, F), dtype=np.int64)
    last = np.full((2, S, F), -1, dtype=np.int64)
    for k, mask in ((0, known), (1, rev)):
        np.add.at(cnt[k], (seg, cc), mask)
        np.add.at(ones[k], (seg, cc), mask & (R == 1))
        # the latest reading of each segment: the largest time with a reading
        when = np.full((S, F), -1, dtype=np.int64)
        np.maximum.at(when, (seg, cc), np.where(mask, tt, -1))
        last[k] = np.where(when >= 0, R[np.maximum(when, 0), cc], -1)
    use = (cnt[1] > 0).astype(np.int64)
    c = np.take_along_axis(cnt, use[None], 0)[0]
    o = np.take_along_axis(ones, use[None], 0)[0]
    lst = np.take_along_axis(last, use[None], 0)[0]
    majority = np.where(2 * o > c, 1, np.where(2 * o < c, 0, -1))
    val = np.where(c == 0, -1, np.where(latest[None, :], lst, majority))
    if rates is not None:
        r = rates if rates.ndim == 3 else np.broadcast_to(rates[:, None, :], (2, S, F))
        one = R == 1
        l1 = np.where(known, np.where(one, np.log1p(-r[1]), np.log(r[1])), 0.0)
        l0 = np.where(known, np.where(one, np.log(r[0]), np.log1p(-r[0])), 0.0)
        flat = (seg * F + cc).ravel()
        ll1 = np.bincount(flat, weights=l1.ravel(), minlength=S * F).reshape(S, F)
        ll0 = np.bincount(flat, weights=l0.ravel(), minlength=S * F).reshape(S, F)
        need = np.where(margin, EVIDENCE, 1e-9)[None, :] if margin is not None else EVIDENCE
        ml = np.where(ll1 > ll0 + need, 1, np.where(ll0 > ll1 + need, 0, -1))
        val = np.where(use == 1, val, np.where(cnt[0] == 0, -1, ml))
    first_idx = np.argmax(val >= 0, axis=0)
    seen = (val >= 0).any(axis=0)
    first = val[first_idx, cols]
    for k in range(1, S):
        val[k] = np.where(val[k] < 0, val[k - 1], val[k])
    val = np.where(val < 0, first[None, :], val)
    initial = seen & (val[0] == 1)
    after = seg[1:]
    new = val[after, cols]
    old = val[after - 1, cols]
    eff = np.where(can_change & seen[None, :] & (new != old), new, -1).astype(np.int8)
    return initial, seen, eff


def segment_values_naive(R, can_change, reveal, latest, rates=None, margin=None):
    """Fact by fact, segment by segment: the reference for :func:`segment_values`."""
    S, F = R.shape
    T = S - 1
    initial = np.zeros(F, dtype=bool)
    seen = np.zeros(F, dtype=bool)
    eff = np.full((T, F), -1, dtype=np.int8)
    for j in range(F):
        col = R[:, j]
        cuts = np.nonzero(can_change[:, j])[0]
        bounds = [0, *(int(t) + 1 for t in cuts), T + 1]
        values: list[bool | None] = []
        for a, b in itertools.pairwise(bounds):
            revealed = [int(col[t]) for t in range(max(a, 1), b) if reveal[t - 1, j] and col[t] >= 0]
            pool = revealed or [int(v) for v in col[a:b] if v >= 0]
            if rates is not None and not revealed:
                r = rates if rates.ndim == 3 else np.broadcast_to(rates[:, None, :], (2, S, F))
                rows = [t for t in range(a, b) if col[t] >= 0]
                values.append(_ml_vote([int(col[t]) for t in rows],
                                       [float(r[0, t, j]) for t in rows],
                                       [float(r[1, t, j]) for t in rows],
                                       EVIDENCE if margin is None or margin[j] else 1e-9))
            else:
                values.append(_vote(pool, latest=bool(latest[j])))
        first = next((v for v in values if v is not None), None)
        if first is None:
            continue
        seen[j] = True
        prev = first
        filled = []
        for v in values:
            prev = prev if v is None else v
            filled.append(prev)
        initial[j] = filled[0]
        for i in range(1, len(filled)):
            if filled[i] != filled[i - 1]:
                eff[int(cuts[i - 1]), j] = int(filled[i])
    return initial, seen, eff


def _vote(pool: list[int], latest: bool) -> bool | None:
    """A segment's value from its readings.

    For a predicate the perceiver sometimes cannot see (some reading is unknown), the
    latest reading: such readings are wrong mostly early (a closed drawer reported empty)
    and right later (after opening or looking), so later evidence wins, as in the paper's
    backward pass. For a predicate always seen, the majority (a tie to the latest), so an
    isolated misreading does not flip the segment."""
    if not pool:
        return None
    if latest:
        return bool(pool[-1])
    ones = sum(pool)
    if 2 * ones == len(pool):
        return None  # no clear evidence: the segment keeps its neighbour's value (no change)
    return 2 * ones > len(pool)


def _ml_vote(pool: list[int], e0: list[float], e1: list[float], need: float = EVIDENCE) -> bool | None:
    """The value under which the readings are likelier (per reading: misreading rates
    ``e0`` of a false fact, ``e1`` of a true one); None for no readings or a tie."""
    if not pool:
        return None
    ll1 = ll0 = 0.0
    for v, a, b in zip(pool, e0, e1, strict=True):
        ll1 += math.log1p(-b) if v else math.log(b)
        ll0 += math.log(a) if v else math.log1p(-a)
    if ll1 <= ll0 + need and ll0 <= ll1 + need:
        return None
    return ll1 > ll0


def _pattern(fargs: tuple[str, ...], args: list[str]) -> tuple[str, ...]:
    out = []
    others: dict[str, str] = {}
    for a in fargs:
        if a in args:
            out.append(f"?arg{args.index(a)}")
        else:
            out.append(others.setdefault(a, f"?obs{len(others)}"))
    return tuple(out)


def _var_types(pattern, types, model) -> dict[str, str]:
    out = {}
    for v, t in zip(pattern, types, strict=True):
        if v.startswith("?arg") and model is not None:
            out[v] = model.param_types[int(v[4:])]
        else:
            out[v] = t
    return out


def _context(model: OperatorModel, pattern) -> list[LiftedLiteral]:
    """Successor-state literals the operator guarantees, connected to the pattern's
    parameters: what lets a ``:last-action`` rule pick out the objects the action used."""
    changed = {(lit.predicate, tuple(lit.args)) for m in model.modes for lit in m.effect}
    common = None
    for m in model.modes:
        lits = {(lit.predicate, tuple(lit.args), lit.value) for lit in m.effect}
        common = lits if common is None else common & lits
    pool = [
        lit for lit in model.precondition if (lit.predicate, tuple(lit.args)) not in changed
    ] + [LiftedLiteral(predicate=p, args=list(a), value=v) for p, a, v in sorted(common or ())]
    pool = [lit for lit in pool if lit.args and lit.value]
    vars_ = {v for v in pattern if v.startswith("?arg")}
    if not vars_:
        return []
    chosen: list[LiftedLiteral] = []
    grew = True
    while grew:
        grew = False
        for lit in pool:
            if lit in chosen:
                continue
            if vars_ & set(lit.args):
                chosen.append(lit)
                vars_ |= set(lit.args)
                grew = True
    return sorted(chosen, key=lambda lit: (lit.predicate, lit.args))


def _rounded_probabilities(counts: list[int]) -> list[float]:
    """Empirical frequencies with six decimals that sum to exactly 1."""
    total = sum(counts)
    if total == 0:
        return [round(1.0 / len(counts), 6)] * len(counts) if counts else []
    probs = [round(c / total, 6) for c in counts]
    drift = round(1.0 - sum(probs), 6)
    if drift:
        i = max(range(len(probs)), key=lambda k: probs[k])
        probs[i] = round(probs[i] + drift, 6)
    return probs


def _fmt(lits) -> str:
    return "{" + ", ".join(("" if v else "not ") + f"{p}({','.join(a)})" for p, a, v in sorted(lits)) + "}"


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
            eff = [(fact_key(_ground_literal(lit, s.args)), lit.value) for lit in mode.effect]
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


# ---------------------------------------------------------------------------------------
# stage 4's evidence: scene instances, mode clustering, posterior probabilities


def _with_scene(inst, concepts):
    """The instances with perceived states (text-only steps in a mixed run count for the
    reward only: their effects and pre-states are unknown, not empty)."""
    if concepts.has_scene_data and any(x[4] is not None for x in inst):
        return [x for x in inst if x[4] is not None]
    return inst


def _support(inst):
    """The pre-states a precondition rests on: the successful steps (all, if none)."""
    ok = [x for x in inst if not x[1].failed]
    return ok or inst


def _lifted_changes(s, eff) -> frozenset:
    return frozenset(
        (lit.predicate, tuple(lit.args), lit.value)
        for lit in (_lift_literal(parse_fact(g.fact), g.value, s.args) for g in eff)
    )


def _ground_key(lit, args) -> str:
    return fact_key((lit[0], tuple(args[int(a[4:])] if a.startswith("?arg") else a for a in lit[1])))


def _evidence_rates(grounding: Grounding, trajs, hidden, concepts) -> MisreadRates:
    """Misreading rates, split for each sometimes-unknown predicate by the condition atom
    that changes its readings most (chosen by the test of :func:`_condition_templates`)."""
    sample = _rate_sample(grounding, trajs)
    conditions, _tests = _condition_templates(
        [(ep, trajs[ep.name], _arrays(ep)) for ep in sample.episodes],
        hidden, lambda ep, t: t == 0 or ep.steps[t - 1].kind == "manipulation", concepts,
    )
    return _misread_rates(sample, trajs, conditions)


# rates and condition choices rest on at most this many episodes (the first ones, in dataset
# order): a few thousand readings settle them, and larger datasets then cost nothing more
RATE_SAMPLE = 300
EM_PASSES = 4


def _rate_sample(grounding: Grounding, trajs) -> Grounding:
    eps = [ep for ep in grounding.episodes if ep.name in trajs][:RATE_SAMPLE]
    return Grounding.model_construct(episodes=eps)


def _misread_rates(grounding: Grounding, trajs, conditions=None) -> MisreadRates:
    """Per predicate and truth value: known readings, and those that contradict the
    reconstructed state (the price of calling a reading a misreading). ``conditions``
    (predicate -> (q, positions)) adds rates split by the condition atom's reading at the
    same step (a block in a closed drawer is misread far more often than in an open one)."""
    rates = MisreadRates(conditions or {})
    wrong: Counter = Counter()
    total: Counter = Counter()
    # predicates the perceiver sometimes cannot read: their readings change with what is
    # visible (a drawer opened), so a differing reading between two agreeing ones is no
    # sign of a glitch there
    sometimes_unknown = set()
    for ep in grounding.episodes:
        if ep.name in trajs:
            arr = _arrays(ep)
            for j in np.nonzero((arr.readings < 0).any(axis=0))[0]:
                sometimes_unknown.add(arr.parsed[j][0])
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is None:
            continue
        arr = _arrays(ep)
        if not arr.facts:
            continue
        truth = _truth(arr, traj)
        R = arr.readings
        known = R >= 0
        if R.shape[0] >= 3:
            # an isolated reading that disagrees with its two agreeing neighbours is taken
            # as a misreading of their value, even where the reconstruction followed it
            # (otherwise a glitch the reconstruction accepted would price itself at zero)
            manip = np.array([st.kind == "manipulation" and not st.failed for st in ep.steps])
            cut = arr.covers & manip[:, None]  # (T, F): step t may change fact f
            mid = known[1:-1] & known[:-2] & known[2:] & (R[:-2] == R[2:]) & (R[1:-1] != R[:-2])
            # within one segment, or across two steps that would each have to change the
            # fact (there and straight back); not where only one of the two steps could
            # (a real change next to a reading that differs for another reason)
            mid &= cut[:-1] == cut[1:]
            mid &= np.array([p not in sometimes_unknown for p, _ in arr.parsed], dtype=bool)
            truth = truth.copy()
            truth[1:-1] = np.where(mid, R[:-2].astype(bool), truth[1:-1])
        bad = known & (R.astype(bool) != truth)
        for v in (True, False):
            side = known & (truth == v)
            n_side = side.sum(axis=0)
            n_bad = (bad & side).sum(axis=0)
            for j, (p, fargs) in enumerate(arr.parsed):
                if not n_side[j]:
                    continue
                total[p, v, None] += int(n_side[j])
                wrong[p, v, None] += int(n_bad[j])
                cond = rates.conditions.get(p)
                if cond is None:
                    continue
                q, idx = cond
                jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
                if jc is None:
                    continue
                c = arr.readings[:, jc]
                for cv in (0, 1):
                    m = side[:, j] & (c == cv)
                    if m.any():
                        total[p, v, bool(cv)] += int(m.sum())
                        wrong[p, v, bool(cv)] += int((bad[:, j] & m).sum())
    for (p, v, c), n in total.items():
        rates.add(p, v, wrong[p, v, c], n, c)
    return rates


def _cluster_modes(op: str, inst, keyed, rates: MisreadRates, fixed=None):
    """Each step's mode, from the evidence. Returns (mode key per step, revisions).

    1. **Consistency.** A step is an instance of a mode (same outcome label) when the mode,
       applied to the step's pre-state, gives its post-state: its changes are part of the
       mode and the mode's other literals already held (no-ops). The fewest modes that
       explain every step are chosen greedily (the mode explaining most steps first), so a
       step whose extra literal merely held already is not a mode of its own.
    2. **Likelihood-ratio test.** A remaining rarer mode is merged into a more frequent one
       of the same label unless keeping it apart is significant: twice the log-likelihood
       gain of the split over the merge (whose readings then contradict the state at the
       merged steps, each priced by the predicate's misreading rate) must exceed the
       chi-square(1) 95% quantile. A merged step's facts follow the common mode (the review
       replays them).
    """
    n = len(keyed)
    revisions: list[Revision] = []
    if not n:
        return [], revisions
    fixed = list(fixed) if fixed is not None else [False] * n
    counts = Counter(keyed)
    cands = sorted(counts, key=lambda k: (-counts[k], not k[0], sorted(k[1])))
    by_key: dict = defaultdict(list)
    for i, k in enumerate(keyed):
        by_key[k].append(i)
    # an effect literal is real when it changed the state in at least as many steps (same
    # label) as it merely held already: otherwise a glitch that "changed" a fact once
    # would become every step's effect
    changed: Counter = Counter()
    held: Counter = Counter()
    lits_by_label: dict = defaultdict(set)
    for k in counts:
        lits_by_label[k[0]] |= k[1]
    for i, k in enumerate(keyed):
        _ep, s, pre, *_ = inst[i]
        for lit in lits_by_label[k[0]]:
            if lit in k[1]:
                changed[k[0], lit] += 1
            elif (_ground_key(lit, s.args) in pre) == lit[2]:
                held[k[0], lit] += 1
    cons: dict = {}
    for c in cands:
        members = []
        for k, idx in by_key.items():
            if k[0] != c[0] or not k[1] <= c[1]:
                continue
            extra = c[1] - k[1]
            if any(changed[c[0], lit] < held[c[0], lit] for lit in extra):
                continue
            for i in idx:
                _ep, s, pre, *_ = inst[i]
                if fixed[i] and c != k:
                    continue  # a reviewed step stays in its own mode
                if all((_ground_key(lit, s.args) in pre) == lit[2] for lit in extra):
                    members.append(i)
        cons[c] = members
    assign: list = [None] * n
    left = n
    rank = {c: r for r, c in enumerate(cands)}
    while left:
        best = max(
            cands,
            key=lambda c: (sum(assign[i] is None for i in cons[c]), counts[c], -rank[c]),
        )
        for i in cons[best]:
            if assign[i] is None:
                assign[i] = best
                left -= 1
    for i, (k, c) in enumerate(zip(keyed, assign, strict=True)):
        if k != c:
            ep, s, *_ = inst[i]
            revisions.append(Revision(
                stage="operators", episode=ep.name, step=s.index, kind="mode reassigned",
                detail=f"{op}: effect {_fmt(k[1])} is mode {_fmt(c[1])}: "
                f"{_fmt(c[1] - k[1])} already held before the step"))
    # likelihood-ratio merges, rarest mode first
    cache: dict = {}
    while True:
        groups = Counter(assign)
        best = None
        for k in sorted(groups, key=lambda c: (groups[c], not c[0], sorted(c[1]))):
            for r in sorted(groups, key=lambda c: (-groups[c], sorted(c[1]))):
                if r == k or r[0] != k[0] or groups[r] < groups[k]:
                    continue
                if any(fixed[i] and assign[i] == k for i in range(n)):
                    continue
                cost = 0.0
                for i in range(n):
                    if assign[i] == k:
                        cost += _reading_cost(inst[i], keyed[i], r, rates, cache)
                if cost == -math.inf:
                    continue
                test = split_test(groups[k], groups[r], n, cost)
                if not test.split and (best is None or test.ll_merge > best[0].ll_merge):
                    best = (test, k, r)
            if best is not None:
                break
        if best is None:
            break
        test, k, r = best
        for i in range(n):
            if assign[i] == k:
                assign[i] = r
                ep, s, *_ = inst[i]
                revisions.append(Revision(
                    stage="operators", episode=ep.name, step=s.index, kind="effect revised",
                    detail=f"{op}: effect {_fmt(keyed[i][1])} merged into mode {_fmt(r[1])} "
                    f"({groups[k]} step(s) against {groups[r]}; {test.describe()})"))
    return assign, revisions


def _reading_cost(x, key, mode, rates: MisreadRates, cache) -> float:
    """Log-likelihood the readings lose if step ``x`` (changes ``key``) had ``mode``'s effect:
    every fact on which the two disagree takes the other value from the step until the next
    change of that fact, and its known readings there are re-priced."""
    ep, s, pre, _eff, traj, t = x
    changes = key[1]
    flips: dict[str, bool] = {}  # fact -> its value after the step under the mode
    for lit in mode[1] - changes:
        fact = _ground_key(lit, s.args)
        if (fact in pre) != lit[2]:
            flips[fact] = lit[2]
    for lit in changes - mode[1]:
        fact = _ground_key(lit, s.args)
        if fact not in flips:
            flips[fact] = fact in pre  # the fact keeps its earlier value
    if not flips:
        return 0.0
    arr = _arrays(ep)
    nxt = cache.get(id(traj))
    if nxt is None:
        nxt = defaultdict(list)
        for tt, eff in enumerate(traj.effects):
            for g in eff:
                nxt[g.fact].append(tt)
        cache[id(traj)] = nxt
    cost = 0.0
    T = len(traj.effects)
    for fact, new in flips.items():
        j = arr.index.get(fact)
        if j is None:
            continue
        pred, fargs = parse_fact(fact)
        jc = None
        if pred in rates.conditions:
            q, idx = rates.conditions[pred]
            jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
        end = next((tt for tt in nxt.get(fact, ()) if tt > t), T)
        for row in range(t + 1, end + 1):
            r = int(arr.readings[row, j])
            if r >= 0:
                c = None if jc is None or arr.readings[row, jc] < 0 else bool(arr.readings[row, jc])
                cost += rates.log_p(pred, new, r, c) - rates.log_p(pred, not new, r, c)
    return cost


def _posterior_probabilities(counts: list[int], success: list[bool], prior) -> list[float]:
    """Posterior-mean mode probabilities: the failure mass is the posterior mean of the
    failure probability under the fitted prior (:class:`popddl.learn.evidence.BetaPrior`;
    ``(failures + a) / (attempts + a + b)`` when it has one part); the
    success (failure) mass is shared by the success (failure) modes in proportion to their
    counts (an unseen failure mode takes all of its mass)."""
    n = sum(counts)
    f = sum(c for c, ok in zip(counts, success, strict=True) if not ok)
    n_succ_modes = sum(success)
    if not n_succ_modes or n_succ_modes == len(counts):
        return _rounded_probabilities(counts)
    if prior is not None:
        p_fail = prior.posterior_failure(n, f)
    else:
        p_fail = (f + JEFFREYS[0]) / (n + sum(JEFFREYS))
    mass = []
    for c, ok in zip(counts, success, strict=True):
        pool = (n - f) if ok else f
        group = n_succ_modes if ok else len(counts) - n_succ_modes
        share = c / pool if pool else 1.0 / group
        mass.append(share * ((1 - p_fail) if ok else p_fail))
    return _rounded_probabilities(mass)


# ---------------------------------------------------------------------------------------
# stage 7's evidence: which state condition splits a predicate's passive likelihoods

# chi-square quantiles at 95% by degrees of freedom
_CHI2_95 = {1: 3.841459, 2: 5.991465, 3: 7.814728, 4: 9.487729}


def _condition_templates(replayed, hidden, passive, concepts):
    """Per hidden predicate, the condition atom (another predicate over the fact's own
    arguments, e.g. ``open`` of the drawer for ``in(block, drawer)``) whose value changes
    the passive readings' distribution most, if the change is significant.

    Samples: every passive report (the initial scene and after manipulation steps) against
    the replayed state, as (truth, condition value) -> (reported true, reported false).
    For each candidate the likelihood-ratio statistic of the split binomials against the
    pooled ones is compared with the chi-square quantile at 95% (one degree of freedom per
    truth value with reports on both sides of the condition).
    Returns ``({predicate: (q, positions)}, {predicate: figures for the report})``."""
    arity = {p.name: len(p.param_types) for p in concepts.predicates}
    cands: dict[str, list[tuple[str, tuple[int, ...]]]] = {}
    for p in hidden:
        k = arity.get(p, 0)
        cands[p] = [
            (q, idx)
            for q, n in sorted(arity.items())
            if q != p and 1 <= n <= k
            for idx in itertools.permutations(range(k), n)
        ]
    counts: dict = defaultdict(lambda: np.zeros((2, 2, 3), dtype=np.int64))
    for ep, traj, arr in replayed:
        cols = [j for j, (p, _) in enumerate(arr.parsed) if p in hidden]
        if not cols:
            continue
        truth = _truth(arr, traj)
        R = arr.readings
        rows = np.array([passive(ep, t) for t in range(R.shape[0])], dtype=bool)
        for j in cols:
            p, fargs = arr.parsed[j]
            # only reports are compared: when a report is missing depends on when the
            # perceiver is asked (the initial overview, say), not on the state
            use = rows & (R[:, j] >= 0)
            if not use.any():
                continue
            tr = truth[use, j].astype(np.int64)
            col = (R[use, j] == 0).astype(np.int64)  # 0: reported true, 1: reported false
            base = tr * 6 + col
            for q, idx in cands[p]:
                jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
                code = base + 3 * truth[use, jc] if jc is not None else base
                counts[p, q, idx] += np.bincount(code, minlength=12).reshape(2, 2, 3)
    from popddl.learn.evidence import multinomial_ll

    chosen, tests = {}, {}
    for p in sorted(hidden):
        best = None
        for q, idx in cands[p]:
            m = counts.get((p, q, idx))
            if m is None:
                continue
            stat, df = 0.0, 0
            for truth in (0, 1):
                split = [list(map(int, m[truth, c, :2])) for c in (0, 1)]
                if sum(split[0]) and sum(split[1]):
                    df += 1
                    stat += 2.0 * (multinomial_ll(split[0]) + multinomial_ll(split[1])
                                   - multinomial_ll([a + b for a, b in zip(*split, strict=True)]))
            if not df:
                continue
            key = (stat - _CHI2_95[df], stat, q, idx)
            if best is None or key > best[0]:
                best = (key, q, idx, stat, df, m)
        if best is None:
            continue
        (margin, stat, _, _), q, idx, stat, df, m = best
        names = ",".join(f"?x{i}" for i in idx)
        tests[p] = {
            "condition": f"{q}({names})",
            "statistic": round(stat, 3),
            "df": df,
            "threshold": _CHI2_95[df],
            "chosen": margin > 0,
            "samples": int(m.sum()),
        }
        if margin > 0:
            chosen[p] = (q, idx)
    return chosen, tests


def _shrink_rules(rules, raw):
    """Rules that describe the same perception (same predicate, truth, condition value;
    active and passive apart) share a Dirichlet prior centred on their pooled counts, whose
    strength is fitted by empirical Bayes (Dirichlet-multinomial maximum marginal
    likelihood over a grid; 0 = no pooling). A rule with few samples moves towards the
    pooled perception; one with many keeps its own frequencies. Returns the new rules and
    the fitted strength per group."""
    from popddl.learn.evidence import fit_dirichlet_strength

    groups: dict = defaultdict(list)
    for r in rules:
        if r.name in raw:
            groups[raw[r.name][1]].append(r.name)
    new_p: dict[str, list[float]] = {}
    figures = {}
    for key, names in sorted(groups.items(), key=lambda kv: str(kv[0])):
        counts = [raw[n][0] for n in names]
        kappa, center = fit_dirichlet_strength(counts)
        label = f"{key[0]} {key[1]} {'true' if key[2] else 'false'}" + "".join(
            f" {'' if v else 'not '}{q}" for q, v in key[3])
        figures[label] = {"rules": len(names), "strength": kappa,
                          "pooled": [round(x, 6) for x in center]}
        for n, c in zip(names, counts, strict=True):
            mass = [x + kappa * m for x, m in zip(c, center, strict=True)]
            new_p[n] = _rounded_probabilities(mass)
    out = []
    for r in rules:
        if r.name in new_p:
            p_pos, _, p_none = new_p[r.name]
            r = r.model_copy(update={"p_positive": p_pos, "p_unreported": p_none})
        out.append(r)
    return out, figures


def _truth_dependence(by):
    """Does a passive report depend on the truth? The likelihood-ratio test of the
    (reported true, reported false, unreported) counts under the fact true against false
    (degrees of freedom: the categories used, less one; 95%). Returns (statistic, degrees of
    freedom, significant); no test (df 0) without samples on both sides. Where it is not
    significant the reading says nothing, as for a block in a closed drawer that is
    reported absent whatever the truth."""
    from popddl.learn.evidence import multinomial_ll

    t, f = by[True], by[False]
    a = [t[1], t[0] - t[1], t[2]]
    b = [f[1], f[0] - f[1], f[2]]
    pooled = [x + y for x, y in zip(a, b, strict=True)]
    used = sum(1 for x in pooled if x)
    if used < 2 or not sum(a) or not sum(b):
        return 0.0, 0, True
    stat = 2.0 * (multinomial_ll(a) + multinomial_ll(b) - multinomial_ll(pooled))
    return stat, used - 1, stat > _CHI2_95[used - 1]


def _replay_readings(rules, raw):
    """Every reading a rule was estimated from, replayed against the rule: a reading the
    rule gives likelihood 0 (a category its final probabilities drop) is repaired by
    Jeffreys smoothing of that rule (half a pseudo-count per category), and the repair is
    listed. Returns the rules and the replay figures."""
    checked = zero = 0
    repaired = []
    out = []
    for r in rules:
        counts = raw.get(r.name, ([], None))[0]
        if not counts:
            out.append(r)
            continue
        probs = [r.p_positive, round(1.0 - r.p_positive - r.p_unreported, 6), r.p_unreported]
        checked += sum(counts)
        bad = sum(c for c, q in zip(counts, probs, strict=True) if c and q <= 0.0)
        if bad:
            zero += bad
            p_pos, _, p_none = _rounded_probabilities([c + 0.5 for c in counts])
            if not counts[2]:
                p_pos, _ = _rounded_probabilities([counts[0] + 0.5, counts[1] + 0.5])
                p_none = 0.0
            r = r.model_copy(update={"p_positive": p_pos, "p_unreported": p_none})
            repaired.append(f"{r.name}: {bad} reading(s) had likelihood 0; Jeffreys-smoothed")
        out.append(r)
    return out, {"readings": checked, "zero_likelihood": zero, "repaired": repaired}
