"""The initial belief: ``:init-belief`` factors, rows, and their agreement with ``:init``.

Certain facts, ``(prob atom p)``, runs of ``joint`` rows over one atom set (one factor) and
``oneof`` alternatives; factors must have disjoint scopes. Codes: C025 (a fact stated
twice), C030 (factor not summing to 1), C031 (factors overlap), C032 (factor overlaps a
certain fact), C033 (contradictory certain facts), C035 (row sets an atom both ways), C036
(repeated row), C037 (empty oneof), C038 (``:init`` outside the belief's support, warning),
C039 (hint: the belief omits facts ``:init`` makes true).
"""

from __future__ import annotations

from popddl.lang import ast
from popddl.lang.check.base import (
    TOLERANCE,
    CheckerBase,
    _key,
    _lit_key,
    _show_key,
    _show_scope,
    _what,
)


class BeliefChecks(CheckerBase):
    """``:init-belief`` and its agreement with ``:init`` (C025, C030-C039)."""

    def belief(self, entries, crumbs, pspan) -> None:
        certain: dict[tuple, tuple[bool, object]] = {}
        factors: list[tuple[set, object, str]] = []  # (scope, span, description)
        i = 0
        n = len(entries)
        while i < n:
            e = entries[i]
            span = e.span or pspan
            if isinstance(e, ast.BeliefFact):
                lit = e.literal
                atom = lit.arg if isinstance(lit, ast.Not) else lit
                if not isinstance(atom, ast.Atom):
                    self.err("C014", "a certain fact must be an atom or (not atom)", span, crumbs)
                    i += 1
                    continue
                self.ground_atom(atom, span, crumbs)
                key, value = _key(atom), not isinstance(lit, ast.Not)
                if key in certain:
                    if certain[key][0] != value:
                        self.err(
                            "C033", f"{_show_key(key)} is stated both true and false", span, crumbs
                        )
                    else:
                        self.warn("C025", f"{_show_key(key)} is stated twice", span, crumbs)
                certain[key] = (value, span)
                i += 1
            elif isinstance(e, ast.BeliefProb):
                self.ground_atom(e.atom, span, crumbs)
                self.probability(e.probability, span, crumbs)
                factors.append(({_key(e.atom)}, span, f"(prob {_show_key(_key(e.atom))} ...)"))
                i += 1
            elif isinstance(e, ast.BeliefJoint):
                # Consecutive rows over the same atom set form one factor.
                scope = self.row(e.literals, span, crumbs)
                j, total, rows = i, 0.0, set()
                while j < n and isinstance(entries[j], ast.BeliefJoint):
                    r = entries[j]
                    rs = r.span or pspan
                    if j > i and self.row_scope(r.literals) != scope:
                        break
                    if j > i:
                        self.row(r.literals, rs, crumbs)
                    self.probability(r.probability, rs, crumbs)
                    assignment = frozenset(_lit_key(x) for x in r.literals)
                    if assignment in rows:
                        self.warn(
                            "C036",
                            "this joint row repeats an earlier row of its factor",
                            rs,
                            crumbs,
                        )
                    rows.add(assignment)
                    total += r.probability
                    j += 1
                if abs(total - 1) > TOLERANCE:
                    self.err(
                        "C030",
                        f"the joint factor over {_show_scope(scope)} sums to {total:.6g}",
                        span,
                        crumbs,
                        expected="a sum of 1 (within 1e-3)",
                        found=f"{total:.6g} over {j - i} row(s)",
                    )
                factors.append((scope, span, f"the joint factor over {_show_scope(scope)}"))
                i = j
            elif isinstance(e, ast.BeliefOneOf):
                if not e.alternatives:
                    self.err("C037", "(oneof) needs at least one alternative", span, crumbs)
                scope: set = set()
                alts = set()
                for alt in e.alternatives:
                    scope |= self.row(alt, span, crumbs)
                    assignment = frozenset(_lit_key(x) for x in alt)
                    if assignment in alts:
                        self.warn(
                            "C036", "an alternative of this oneof repeats another", span, crumbs
                        )
                    alts.add(assignment)
                factors.append((scope, span, f"the oneof over {_show_scope(scope)}"))
                i += 1
            else:
                self.err("C014", f"{_what(e)} is not an :init-belief entry", span, crumbs)
                i += 1
        owner: dict[tuple, str] = {}
        for scope, span, desc in factors:
            for key in sorted(scope):
                if key in certain:
                    self.err(
                        "C032",
                        f"{_show_key(key)} is a certain fact and also in {desc}",
                        span,
                        crumbs,
                    )
                elif key in owner:
                    self.err(
                        "C031",
                        f"{_show_key(key)} is in {owner[key]} and in {desc}; "
                        "factors must have disjoint scopes",
                        span,
                        crumbs,
                    )
                else:
                    owner[key] = desc

    def init_in_belief(self, p: ast.Problem, pc: str) -> None:
        """C038: the true state of ``:init`` has probability 0 under ``:init-belief`` (the
        planner's belief never contains the world it acts in); C039: the reason is often
        that the belief leaves out facts ``:init`` makes true (unmentioned atoms are false)."""
        init_true: dict[tuple, object] = {}

        def collect(item) -> bool:
            if isinstance(item, ast.Atom):
                init_true.setdefault(_key(item), getattr(item, "span", None))
            elif isinstance(item, ast.AndEffect):
                return all(collect(x) for x in item.effects)
            elif isinstance(item, ast.Probabilistic):
                return False  # not one true state: nothing to compare
            return True

        if not all(collect(item) for item in p.init):
            return
        crumbs = (pc, "init-belief")
        reasons: list[tuple[str, object]] = []
        mentioned: set[tuple] = set()

        def assignment_ok(literals, scope) -> bool:
            signs = {_key(x.arg if isinstance(x, ast.Not) else x): not isinstance(x, ast.Not)
                     for x in literals
                     if isinstance(x.arg if isinstance(x, ast.Not) else x, ast.Atom)}
            return all(signs.get(k, False) == (k in init_true) for k in scope)

        entries = p.init_belief or ()
        i = 0
        while i < len(entries):
            e = entries[i]
            span = e.span or p.span
            if isinstance(e, ast.BeliefFact):
                lit = e.literal
                atom = lit.arg if isinstance(lit, ast.Not) else lit
                if isinstance(atom, ast.Atom):
                    key, value = _key(atom), not isinstance(lit, ast.Not)
                    mentioned.add(key)
                    if value != (key in init_true):
                        reasons.append((f"it states {'' if value else 'not '}{_show_key(key)} "
                                        f"for certain, :init makes it {str(not value).lower()}",
                                        span))
                i += 1
            elif isinstance(e, ast.BeliefProb):
                key = _key(e.atom)
                mentioned.add(key)
                p_init = e.probability if key in init_true else 1 - e.probability
                if p_init <= 0:
                    reasons.append((f"(prob {_show_key(key)} {e.probability:g}) gives the "
                                    f":init value probability 0", span))
                i += 1
            elif isinstance(e, ast.BeliefJoint):
                scope = self.row_scope(e.literals)
                j, hit = i, False
                while j < len(entries) and isinstance(entries[j], ast.BeliefJoint) and (
                        j == i or self.row_scope(entries[j].literals) == scope):
                    r = entries[j]
                    hit |= r.probability > 0 and assignment_ok(r.literals, scope)
                    j += 1
                mentioned |= scope
                if not hit:
                    none = "" if scope & set(init_true) else " (:init makes all of them false)"
                    reasons.append((f"no row of the joint factor over {_show_scope(scope)} "
                                    f"with positive probability matches :init{none}", span))
                i = j
            elif isinstance(e, ast.BeliefOneOf):
                scope = set()
                for alt in e.alternatives:
                    scope |= self.row_scope(alt)
                mentioned |= scope
                if not any(assignment_ok(alt, scope) for alt in e.alternatives):
                    reasons.append((f"no alternative of the oneof over {_show_scope(scope)} "
                                    "matches :init", span))
                i += 1
            else:
                i += 1
        omitted = [k for k in init_true if k not in mentioned]
        if omitted:
            shown = ", ".join(_show_key(k) for k in omitted[:4])
            more = f" and {len(omitted) - 4} more" if len(omitted) > 4 else ""
            reasons.append((f"it leaves out {shown}{more}, which :init makes true "
                            "(an atom the belief does not mention is false)", None))
        if not reasons:
            return
        text, span = reasons[0]
        others = f" (and {len(reasons) - 1} more reason(s))" if len(reasons) > 1 else ""
        self.warn(
            "C038",
            f"the true state in :init is outside the support of :init-belief: {text}{others}; "
            "the planner will never believe the world it acts in",
            span or p.span,
            crumbs,
            expected=":init to be one of the states :init-belief allows",
            found=text,
        )
        if omitted:
            self.hint(
                "C039",
                f":init-belief omits {len(omitted)} fact(s) that :init makes true, e.g. "
                f"{_show_key(omitted[0])}: list the facts you are sure of as certain facts "
                "of :init-belief",
                init_true[omitted[0]] or p.span,
                (pc, "init"),
            )

    def row_scope(self, literals) -> set:
        return {_key(x.arg if isinstance(x, ast.Not) else x) for x in literals}

    def row(self, literals, span, crumbs) -> set:
        signs: dict[tuple, bool] = {}
        for lit in literals:
            atom = lit.arg if isinstance(lit, ast.Not) else lit
            if not isinstance(atom, ast.Atom):
                self.err("C014", "a belief row holds atoms and (not atom)", span, crumbs)
                continue
            self.ground_atom(atom, span, crumbs)
            key, value = _key(atom), not isinstance(lit, ast.Not)
            if key in signs and signs[key] != value:
                self.err(
                    "C035",
                    f"a belief row sets {_show_key(key)} both true and false",
                    lit.span or span,
                    crumbs,
                )
            signs[key] = value
        return set(signs)

