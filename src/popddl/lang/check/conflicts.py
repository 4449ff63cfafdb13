"""Contradictions: one outcome that sets an atom both ways (C040), and observation rules
that can report one ground observable both true and false in the same step (C050).

Both are warnings: the result would depend on the planner. C040 looks inside one action
effect or distribution; C050 compares rules (and groundings of one rule) at schema level by
unification, as the comment above :class:`_Union` explains.
"""

from __future__ import annotations

from collections import defaultdict
from typing import TYPE_CHECKING

from popddl.lang import ast
from popddl.lang.check.base import CheckerBase, _guard_literals, _key, _show_key

if TYPE_CHECKING:
    from popddl.lang.check import _Checker


class ConflictChecks(CheckerBase):
    """Opposite literals in one outcome (C040)."""

    # -- outcomes that set an atom both ways

    def outcome_conflicts(self, e, span, crumbs, what: str) -> None:
        """Opposite literals on the same (syntactically identical) atom in one outcome.

        Two literals meet in an outcome unless they sit in different branches of one
        probabilistic (or a zero-weight branch), or under `when` guards with complementary
        top-level literals (PPDDL's `(when p ..) (when (not p) ..)` idiom).
        """
        lits: dict[tuple, list] = defaultdict(list)
        counter = [0]

        def walk(x, path, guards):
            if isinstance(x, ast.Atom):
                lits[_key(x)].append((True, path, guards, x.span))
            elif isinstance(x, ast.Not) and isinstance(x.arg, ast.Atom):
                lits[_key(x.arg)].append((False, path, guards, x.span or x.arg.span))
            elif isinstance(x, ast.AndEffect):
                for y in x.effects:
                    walk(y, path, guards)
            elif isinstance(x, ast.When):
                walk(x.effect, path, guards | _guard_literals(x.condition))
            elif isinstance(x, ast.ForallEffect):
                walk(x.effect, path, guards)
            elif isinstance(x, ast.Probabilistic):
                counter[0] += 1
                pid = counter[0]
                for i, b in enumerate(x.branches):
                    if b.weight > 0:  # a zero-weight branch never happens
                        walk(b.effect, {**path, pid: i}, guards)

        walk(e, {}, frozenset())
        for key, entries in lits.items():
            pos = [x for x in entries if x[0]]
            neg = [x for x in entries if not x[0]]
            done = False
            for _, p1, g1, s1 in pos:
                for _, p2, g2, s2 in neg:
                    if done or any(p1[k] != p2[k] for k in p1.keys() & p2.keys()):
                        continue
                    if any((not sign, k) in g2 for sign, k in g1):
                        continue  # complementary guards never hold together
                    shown = _show_key(key)
                    cond = " when its conditions hold" if (g1 or g2) else ""
                    self.warn(
                        "C040",
                        f"one outcome of {what} sets {shown} both true and false"
                        f"{cond}; the result depends on the planner (non-portable)",
                        s2 or s1 or span,
                        crumbs,
                    )
                    done = True


# Contradictory observation rules
#
# Two enabled groundings (of two rules, or two groundings of one rule) contradict when one
# can report a ground observable true and the other false in the same step. At schema level
# we decide it soundly, erring towards a warning: rename the second rule's variables apart,
# unify the two observable atoms (respecting types and constants), and call the pair safe
# only if (a) the unifier is impossible, (b) it makes the two groundings one and the same
# (branches of one grounding are exclusive), (c) the :last-action contexts differ, (d) a
# zero weight means the literal is never emitted, or (e) the two conditions are provably
# disjoint: complementary literals under the unifier (top-level conjuncts), a
# `(forall (..) (not L))` in one against an instance of L in the other, or an (in)equality
# that the unifier violates. Anything subtler (invariants such as "an item is in one place")
# is not proven, so it is reported as a warning and the model author decides.


class _Union:
    def __init__(self, types: dict[str, str], checker: _Checker):
        self.parent: dict[str, str] = {}
        self.types = dict(types)  # var -> most specific type of its class
        self.const: dict[str, str] = {}  # class root -> bound constant
        self.c = checker

    def find(self, v: str) -> str:
        while self.parent.get(v, v) != v:
            v = self.parent[v]
        return v

    def bind(self, a: ast.Term, b: ast.Term) -> bool:
        if isinstance(a, ast.Name) and isinstance(b, ast.Name):
            return a.name == b.name
        if isinstance(a, ast.Name):
            a, b = b, a
        ra = self.find(a.name)
        if isinstance(b, ast.Name):
            return self._bind_const(ra, b.name)
        rb = self.find(b.name)
        if ra == rb:
            return True
        ta, tb = self.types.get(ra, "object"), self.types.get(rb, "object")
        if not self.c.compatible(ta, tb):
            return False
        self.parent[rb] = ra
        self.types[ra] = ta if self.c.subtype(ta, tb) else tb
        if rb in self.const:
            return self._bind_const(ra, self.const.pop(rb))
        return True

    def _bind_const(self, root: str, name: str) -> bool:
        if root in self.const:
            return self.const[root] == name
        ctype = self.c.consts.get(name, "object")
        if not self.c.subtype(ctype, self.types.get(root, "object")):
            return False
        self.const[root] = name
        return True

    def value(self, t: ast.Term):
        if isinstance(t, ast.Name):
            return ("c", t.name)
        r = self.find(t.name)
        return ("c", self.const[r]) if r in self.const else ("v", r)


def _rename(t: ast.Term, suffix: str) -> ast.Term:
    return ast.Var(t.name + suffix) if isinstance(t, ast.Var) else t


def _conjuncts(c, suffix: str, out: list, bound: frozenset = frozenset()) -> None:
    """Top-level literals of a condition: ('lit', sign, pred, args) / ('all', ...) / ('eq', ...)."""
    if c is None:
        return
    if isinstance(c, ast.And):
        for x in c.args:
            _conjuncts(x, suffix, out, bound)
    elif isinstance(c, ast.Atom):
        out.append(("lit", True, c.predicate, tuple(_rename(t, suffix) for t in c.args)))
    elif isinstance(c, ast.Not) and isinstance(c.arg, ast.Atom):
        out.append(("lit", False, c.arg.predicate, tuple(_rename(t, suffix) for t in c.arg.args)))
    elif isinstance(c, ast.Equals):
        out.append(("eq", True, _rename(c.left, suffix), _rename(c.right, suffix)))
    elif isinstance(c, ast.Not) and isinstance(c.arg, ast.Equals):
        out.append(("eq", False, _rename(c.arg.left, suffix), _rename(c.arg.right, suffix)))
    elif isinstance(c, ast.Forall):
        body = c.body.args if isinstance(c.body, ast.And) else (c.body,)
        qvars = {p.name + suffix: p.type for p in c.params}
        for lit in body:
            sign = not isinstance(lit, ast.Not)
            atom = lit if sign else lit.arg
            if isinstance(atom, ast.Atom):
                out.append(
                    (
                        "all",
                        sign,
                        atom.predicate,
                        tuple(_rename(t, suffix) for t in atom.args),
                        qvars,
                    )
                )


class _ObservationConflicts:
    def __init__(self, checker: _Checker):
        self.c = checker

    def emits(self, rule: ast.ObservationRule):
        """(sign, atom, path) of every literal the rule can emit; ``path`` maps each
        enclosing probabilistic to the branch taken (zero-weight branches never happen)."""
        out = []
        counter = [0]

        def walk(x, path):
            if isinstance(x, ast.Atom):
                out.append((True, x, path))
            elif isinstance(x, ast.Not) and isinstance(x.arg, ast.Atom):
                out.append((False, x.arg, path))
            elif isinstance(x, ast.AndEffect):
                for y in x.effects:
                    walk(y, path)
            elif isinstance(x, ast.Probabilistic):
                counter[0] += 1
                pid = counter[0]
                for k, b in enumerate(x.branches):
                    if b.weight > 0:
                        walk(b.effect, {**path, pid: k})

        if rule.distribution is not None:
            walk(rule.distribution, {})
        return out

    def run(self) -> None:
        rules = list(self.c.domain.observations)
        self.markers = _exclusive_markers(self.c.domain)
        emitted = [self.emits(r) for r in rules]
        conds = []
        for r in rules:
            a: list = []
            b: list = []
            _conjuncts(r.condition, "", a)
            _conjuncts(r.condition, "'", b)
            conds.append((a, b))
        # Only rules that emit one predicate with opposite signs under contexts that meet
        # can contradict: index them by (predicate, sign, :last-action), so a large model
        # (RockSample(15,15): 6,750 rules over 15 actions, every emitted literal positive)
        # never visits its n^2 pairs.
        bucket: dict[tuple, list[int]] = {}
        for j, em in enumerate(emitted):
            for sign, predicate in {(s, a.predicate) for s, a, _ in em}:
                bucket.setdefault((predicate, sign, rules[j].last_action), []).append(j)
        contexts: dict[tuple, set] = {}
        for predicate, sign, context in bucket:
            contexts.setdefault((predicate, sign), set()).add(context)
        reported = set()
        for i, r1 in enumerate(rules):
            partners: set[int] = set()
            for sign, predicate in {(s, a.predicate) for s, a, _ in emitted[i]}:
                other = (predicate, not sign)
                if other not in contexts:
                    continue
                meet = contexts[other] if r1.last_action is None else \
                    contexts[other] & {r1.last_action, None}
                for context in meet:
                    partners.update(bucket[(predicate, not sign, context)])
            for j in sorted(k for k in partners if k >= i):
                r2 = rules[j]
                if not _contexts_meet(r1.last_action, r2.last_action):
                    continue
                for s1, a1, p1 in emitted[i]:
                    for s2, a2, p2 in emitted[j]:
                        if s1 == s2 or a1.predicate != a2.predicate:
                            continue
                        key = (i, j, a1.predicate)
                        if key in reported:
                            continue
                        exclusive = any(p1[k] != p2[k] for k in p1.keys() & p2.keys())
                        c1, c2 = conds[i][0], conds[j][1]
                        if self.conflict(r1, r2, a1, a2, c1, c2, i == j, exclusive):
                            reported.add(key)
                            self.report(r1, r2, a1, s1, a2)

    def conflict(self, r1, r2, a1, a2, c1, c2, same, exclusive) -> bool:
        if len(a1.args) != len(a2.args):
            return False
        types = {p.name: p.type for p in r1.parameters}
        types.update({p.name + "'": p.type for p in r2.parameters})
        u = _Union(types, self.c)
        for t1, t2 in zip(a1.args, a2.args, strict=False):
            if not u.bind(t1, _rename(t2, "'")):
                return False  # (a) the two atoms never coincide
        if same and all(u.find(p.name) == u.find(p.name + "'") for p in r1.parameters):
            # (b) one grounding: different branches of one probabilistic are exclusive,
            # but two literals of one outcome (`(and (o ?x) (not (o ?y)))`, x = y) meet
            return not exclusive
        if self.markers and self.marker_exclusive(u, r1, r2):
            return False
        return not self.disjoint(u, c1, c2)

    def marker_alternatives(self, condition, suffix: str) -> list[list[tuple]]:
        """Per top-level conjunct that needs a marker atom (or one of several, ``or``), the
        (predicate, args) it accepts."""
        parts = condition.args if isinstance(condition, ast.And) else (condition,)
        out = []
        for c in parts:
            options = c.args if isinstance(c, ast.Or) else (c,)
            if options and all(isinstance(x, ast.Atom) and x.predicate in self.markers
                               for x in options):
                out.append([(x.predicate, tuple(_rename(t, suffix) for t in x.args))
                            for x in options])
        return out

    def marker_exclusive(self, u: _Union, r1, r2) -> bool:
        """The marker encoding keeps exactly one last-action tuple true, so two rules
        whose conditions need different marker atoms never hold in the same step."""
        if r1.condition is None or r2.condition is None:
            return False

        def differ(x, y) -> bool:
            if x[0] != y[0]:
                return True
            return any(va[0] == vb[0] == "c" and va != vb
                       for va, vb in ((u.value(a), u.value(b)) for a, b in zip(x[1], y[1], strict=False)))

        for xs in self.marker_alternatives(r1.condition, ""):
            for ys in self.marker_alternatives(r2.condition, "'"):
                if all(differ(x, y) for x in xs for y in ys):
                    return True
        return False

    def disjoint(self, u: _Union, c1, c2) -> bool:
        for lits in (c1, c2):
            for item in lits:
                if item[0] == "eq":
                    _, sign, x, y = item
                    vx, vy = u.value(x), u.value(y)
                    if sign and vx[0] == vy[0] == "c" and vx != vy:
                        return True
                    if not sign and vx == vy:
                        return True
        for la, lb in ((c1, c2), (c2, c1)):
            for x in la:
                if x[0] != "lit":
                    continue
                for y in lb:
                    if y[1] == x[1] or y[2] != x[2]:
                        continue
                    if y[0] == "lit" and all(
                        u.value(s) == u.value(t) for s, t in zip(x[3], y[3], strict=False)
                    ):
                        return True
                    if y[0] == "all" and self.instance(u, y[3], y[4], x[3]):
                        return True
        return False

    def instance(self, u: _Union, pattern, qvars: dict, args) -> bool:
        """Is ``args`` an instance of ``pattern`` whose variables in ``qvars`` are free?"""
        if len(pattern) != len(args):
            return False
        binding: dict[str, tuple] = {}
        for p, a in zip(pattern, args, strict=False):
            va = u.value(a)
            if isinstance(p, ast.Var) and p.name in qvars:
                # The quantified variable covers a only if a's type fits under it.
                atype = (
                    self.c.consts.get(va[1], "object")
                    if va[0] == "c"
                    else u.types.get(va[1], "object")
                )
                if not self.c.subtype(atype, qvars[p.name]):
                    return False
                if binding.setdefault(p.name, va) != va:
                    return False
            elif u.value(p) != va:
                return False
        return True

    def report(self, r1, r2, a1, s1, a2) -> None:
        def lit(a, sign):
            text = _show_key(_key(a))
            return text if sign else f"(not {text})"

        first, second = lit(a1, s1), lit(a2, not s1)
        if r1 is r2:
            msg = (
                f"observation rule '{r1.name}' can report {first} and {second} for the "
                "same ground observable in one step (from one grounding or two)"
            )
        else:
            msg = (
                f"observation rules '{r1.name}' (reports {first}) and '{r2.name}' (reports "
                f"{second}) can contradict each other in the same step"
            )
        self.c.warn(
            "C050",
            msg + "; their conditions are not provably exclusive",
            a2.span or r2.span or r1.span,
            (self.c.dcrumb, f"observation '{r2.name}'", "distribution"),
        )


def _exclusive_markers(domain: ast.Domain) -> frozenset[str]:
    """The paper's last-action marker predicates, when every outcome of every action
    clears each of them (a ``forall`` deleting every tuple, or every tuple but the one it
    sets) and sets exactly one marker atom; then one marker tuple holds after any action.
    Empty when the domain does not keep that invariant (or has no markers)."""
    markers = frozenset(
        p.name for p in domain.predicates if p.name.replace("_", "-").startswith("last-action")
    )
    if not markers or not domain.actions:
        return frozenset()
    ppddl = domain.dialect == "ppddl"

    def except_guard(c) -> bool:  # (not (= ..)) or (not (and (= ..) ...)): all but one tuple
        if not isinstance(c, ast.Not):
            return False
        inner = c.arg.args if isinstance(c.arg, ast.And) else (c.arg,)
        return all(isinstance(x, ast.Equals) for x in inner)

    def outcomes(e):
        """Each outcome as (marker atoms set, marker predicates cleared); None: unknown."""
        if e is None or isinstance(e, ast.RewardEffect):
            return [(0, frozenset())]
        if isinstance(e, ast.Atom):
            return [(int(e.predicate in markers), frozenset())]
        if isinstance(e, ast.Not):
            return [(0, frozenset())]
        if isinstance(e, ast.AndEffect):
            acc = [(0, frozenset())]
            for x in e.effects:
                sub = outcomes(x)
                if sub is None or len(acc) * len(sub) > 256:
                    return None
                acc = [(n + m, c | d) for n, c in acc for m, d in sub]
            return acc
        if isinstance(e, ast.Probabilistic):
            out = [(0, frozenset())] if ppddl and sum(b.weight for b in e.branches) < 1 - 1e-9 else []
            for b in e.branches:
                if b.weight > 0:
                    sub = outcomes(b.effect)
                    if sub is None:
                        return None
                    out += sub
            return out
        if isinstance(e, ast.ForallEffect):
            body = e.effect
            if isinstance(body, ast.When) and except_guard(body.condition):
                body = body.effect
            names = tuple(ast.Var(p.name) for p in e.params)
            if (isinstance(body, ast.Not) and isinstance(body.arg, ast.Atom)
                    and body.arg.predicate in markers and tuple(body.arg.args) == names):
                return [(0, frozenset({body.arg.predicate}))]
        if isinstance(e, ast.When | ast.ForallEffect):
            sub = outcomes(e.effect)
            return None if sub is None or any(n for n, _ in sub) else [(0, frozenset())]
        return None

    for a in domain.actions:
        outs = outcomes(a.effect)
        if not outs or any(n != 1 or cleared != markers for n, cleared in outs):
            return frozenset()
    return markers


def _contexts_meet(x: str | None, y: str | None) -> bool:
    return x is None or y is None or x == y

