"""Lifting a subtask instruction into an operator interface (deterministic part of stage 1).

Object mentions become typed parameters ``?arg0, ?arg1, ...`` in order of appearance; the
rest of the phrase, articles dropped, names the operator. Side words stay in the name, so
"open the yellow drawer on the left" lifts to ``open_object_on_left(?arg0)`` and the
right-hand skill is a separate operator, as in the paper and the authors' learned domain.

With scene data an object is mentioned by its name read as words (``pink_cup`` ->
"pink cup"). Without it (the authors' text-only annotations) a mention is an optional
adjective followed by a category noun from :data:`DEFAULT_CATEGORY_NOUNS`, and the object
is named ``adjective_noun`` with the noun as its category.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from popddl.learn.artifacts import LiftedLiteral
from popddl.learn.data import Fact, learn_error

ARTICLES = frozenset({"the", "a", "an"})
# Words that cannot be an adjective in front of a category noun.
_FUNCTION_WORDS = ARTICLES | frozenset(
    {"of", "in", "on", "to", "into", "onto", "from", "at", "and", "with", "up", "top", "front"}
)
DEFAULT_CATEGORY_NOUNS = (
    "cup",
    "drawer",
    "block",
    "box",
    "bowl",
    "plate",
    "bottle",
    "basket",
    "mug",
    "can",
    "cube",
    "shelf",
    "tray",
)
# First word of an operator name that makes it an active-perception operator.
PERCEPTION_VERBS = frozenset({"look", "inspect", "check", "observe", "examine", "peek", "scan"})


@dataclass(frozen=True)
class LiftedAction:
    operator: str
    args: tuple[str, ...]
    template: str  # the phrase with mentions replaced by {0}, {1}, ...


def tokens(text: str) -> list[str]:
    return re.findall(r"[a-z0-9]+", text.lower())


def _mentions_with_objects(words: list[str], objects: dict[str, str]):
    phrases = sorted(
        ((tuple(tokens(name.replace("_", " "))), name) for name in objects),
        key=lambda p: -len(p[0]),
    )
    found = []  # (start, end, object)
    taken = [False] * len(words)
    for phrase, name in phrases:
        n = len(phrase)
        if n == 0:
            continue
        for i in range(len(words) - n + 1):
            if tuple(words[i : i + n]) == phrase and not any(taken[i : i + n]):
                found.append((i, i + n, name))
                for j in range(i, i + n):
                    taken[j] = True
    return sorted(found)


def _mentions_text_only(words: list[str], nouns: frozenset[str]):
    found = []
    for i, w in enumerate(words):
        if w in nouns:
            if i > 0 and words[i - 1] not in _FUNCTION_WORDS and not (
                found and found[-1][1] > i - 1
            ):
                found.append((i - 1, i + 1, f"{words[i - 1]}_{w}", w))
            else:
                found.append((i, i + 1, w, w))
    return found


def lift_action(
    text: str,
    objects: dict[str, str] | None,
    *,
    episode: str,
    step: int,
    nouns: tuple[str, ...] = DEFAULT_CATEGORY_NOUNS,
) -> tuple[LiftedAction, dict[str, str]]:
    """Lift one action text. Returns the lifted action and the categories of its mentions.

    Raises L103 for a phrase that cannot be lifted: it mentions an object the episode does
    not have, or nothing is left to name the operator.
    """
    key = tuple(sorted(objects.items())) if objects else None
    result = _lift(text, key, tuple(nouns))
    if isinstance(result[0], str):  # an error: (code, message, expected, found)
        code, message, expected, found = result
        raise learn_error(code, message, episode=episode, step=step, expected=expected, found=found)
    lifted, cats = result
    return lifted, dict(cats)


@lru_cache(maxsize=1 << 14)
def _lift(text: str, objects_key, nouns: tuple[str, ...]):
    # the same phrases recur across thousands of episodes: lift each once
    objects = dict(objects_key) if objects_key else None
    words = tokens(text)
    noun_set = frozenset(nouns) | frozenset((objects or {}).values())
    if objects:
        spans = [(s, e, name, objects[name]) for s, e, name in _mentions_with_objects(words, objects)]
    else:
        spans = _mentions_text_only(words, frozenset(nouns))
    covered = set()
    for s, e, _, _ in spans:
        covered.update(range(s, e))
    if objects:
        stray = [w for i, w in enumerate(words) if i not in covered and w in noun_set]
        if stray:
            return (
                "L103",
                "unknown action phrase: it mentions an object the episode does not have",
                "one of the episode's objects: " + ", ".join(sorted(objects)),
                f"'{stray[0]}' in {text!r}",
            )
    name_words: list[str] = []
    template_words: list[str] = []
    args: list[str] = []
    categories: dict[str, str] = {}
    starts = {s: (e, name, cat) for s, e, name, cat in spans}
    i = 0
    while i < len(words):
        if i in starts:
            e, name, cat = starts[i]
            if name_words and name_words[-1] in ARTICLES:
                name_words.pop()
                template_words.pop()
            name_words.append("object")
            template_words.append(f"{{{len(args)}}}")
            args.append(name)
            categories[name] = cat
            i = e
            continue
        name_words.append(words[i])
        template_words.append(words[i])
        i += 1
    name_words = [w for w in name_words if w not in ARTICLES]
    if not [w for w in name_words if w != "object"]:
        return (
            "L103",
            "unknown action phrase: nothing is left to name the operator",
            "a verb phrase such as 'open the yellow drawer on the left'",
            repr(text),
        )
    operator = "_".join(name_words)
    if operator[0].isdigit():
        operator = "do_" + operator
    return LiftedAction(operator, tuple(args), " ".join(template_words)), tuple(categories.items())


def is_perception(operator: str, step_name: str | None) -> bool:
    if step_name == "observe":
        return True
    return operator.split("_", 1)[0] in PERCEPTION_VERBS


# ---------------------------------------------------------------------------------------
# Literals over an action's arguments


def lift_literal(fact: Fact, value: bool, args: list[str]) -> LiftedLiteral:
    """The fact as a literal over the action's parameters (``?argK`` for its K-th object)."""
    pos = {}
    for k, a in enumerate(args):
        pos.setdefault(a, f"?arg{k}")
    return LiftedLiteral(predicate=fact[0], args=[pos[a] for a in fact[1]], value=value)


def ground_literal(lit: LiftedLiteral, args: list[str]) -> Fact:
    """The fact a lifted literal names for the action arguments ``args``."""
    return lit.predicate, tuple(args[int(a[4:])] if a.startswith("?arg") else a for a in lit.args)


def fact_pattern(fargs: tuple[str, ...], args: list[str]) -> tuple[str, ...]:
    """The fact's arguments as a pattern over the action's: ``?argK`` for the action's K-th
    argument, ``?obsN`` for the other objects in order of appearance."""
    out = []
    others: dict[str, str] = {}
    for a in fargs:
        if a in args:
            out.append(f"?arg{args.index(a)}")
        else:
            out.append(others.setdefault(a, f"?obs{len(others)}"))
    return tuple(out)
