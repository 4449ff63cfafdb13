"""Stage 1, concepts: types, predicate schemas, operator interfaces and their kinds.

Also the reading of an episode's steps, objects and visual states that stage 2
(:mod:`popddl.learn.grounding`) shares, and the type tree later stages reason over.
"""

from __future__ import annotations

import itertools
import re
from collections import defaultdict

from popddl.lang.writer import RESERVED
from popddl.learn.artifacts import Concepts, OperatorSpec, PredicateSpec, TypeSpec
from popddl.learn.backend import Episodes
from popddl.learn.data import fact_key, learn_error, parse_fact
from popddl.learn.emit import MARKER_TYPE
from popddl.learn.lifting import is_perception, lift_action
from popddl.learn.options import LearnOptions

MOVABLE = "movable_item"
FIXED = "fixed_item"
_PDDL_NAME = re.compile(r"[a-z][a-z0-9_\-]*\Z")
# condition and effect keywords, which cannot name a predicate (the writer's list)
_RESERVED = RESERVED
# type names the learned domain uses itself: a category may not take one of them
_RESERVED_TYPES = frozenset(["object", MOVABLE, FIXED, MARKER_TYPE])


class TypeTree:
    """The type hierarchy of a learned domain: ancestors, subtypes, common ancestors."""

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


def normalize_visual(
    visual: dict[str, int | None] | None, episode: str, step: int, objects: dict[str, str] | None
) -> dict[str, int | None] | None:
    """A step's visual state with its facts in canonical form (``fact_key``); an error
    names the episode and step of a fact that cannot be read or names an unlisted object."""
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


def action_steps(rec, path):
    """The episode's action steps (``step_index >= 1``), checked: increasing indices, at
    least one step, every step with an action text."""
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


def episode_objects(rec) -> dict[str, str] | None:
    """The episode's objects map, lower-cased (object name -> category), or None."""
    if rec.objects is None:
        return None
    return {k.lower(): v.lower() for k, v in rec.objects.items()}


def learn_concepts(episodes: Episodes, options: LearnOptions) -> Concepts:
    """Stage 1 offline: types (movable and fixed items when scene data shows both),
    predicate schemas from the visual states, operator interfaces lifted from the action
    texts, each with its kind (perception or manipulation)."""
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
        steps = action_steps(rec, path)
        objs = episode_objects(rec)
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
            visual = normalize_visual(s.visual_state, rec.episode_name, s.step_index, objs)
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
