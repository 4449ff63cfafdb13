"""Domain declarations: requirements, types, constants, predicates, observables, functions.

Fills the tables the other rooms look names up in. Codes: C001 (a parent type not
declared), C010 (duplicate declaration), C011 (cyclic type hierarchy), C015 (a function
other than the reward), C019 (duplicate requirement), C060 (hint: marker predicates that
``:last-action`` can replace).
"""

from __future__ import annotations

from popddl.lang.check.base import CheckerBase


class DeclarationChecks(CheckerBase):
    """Domain declarations (C001, C010, C011, C015, C019, C060)."""

    # -- domain declarations

    def declarations(self) -> None:
        d, crumbs = self.domain, (self.dcrumb,)
        seen_req = set()
        for r in d.requirements:
            if r in seen_req:
                self.hint(
                    "C019", f"requirement {r} is listed twice", d.span, (*crumbs, "requirements")
                )
            seen_req.add(r)
        for t in d.types:
            c = (*crumbs, "types")
            if t.name == "object":
                if t.parent != "object":
                    self.err("C011", "type 'object' is the root and has no parent", t.span, c)
                continue
            if t.name in self.parents and self.parents[t.name] != t.parent:
                self.err(
                    "C010",
                    f"type '{t.name}' is declared twice with different parents",
                    t.span,
                    c,
                    expected=f"parent '{self.parents[t.name]}'",
                    found=f"parent '{t.parent}'",
                )
                continue
            self.parents[t.name] = t.parent
        declared = set(self.parents)
        for t in d.types:
            if t.parent not in declared and t.name != "object":
                self.need_type(t.parent, t.span, (*crumbs, "types"))
        for t in d.types:  # cycles: follow parents until object or a repeat
            seen, a = [], t.name
            while a in self.parents and a != "object" and a not in seen:
                seen.append(a)
                a = self.parents[a]
            if a in seen and a == t.name:
                self.err(
                    "C011",
                    f"type '{t.name}' is its own ancestor ({' -> '.join([*seen, a])})",
                    t.span,
                    (*crumbs, "types"),
                )
                self.parents[t.name] = "object"  # avoid looping in later checks
        for c in d.constants:
            if c.name in self.consts:
                self.err(
                    "C010", f"constant '{c.name}' is declared twice", c.span, (*crumbs, "constants")
                )
            self.need_type(c.type, c.span, (*crumbs, "constants"))
            self.consts[c.name] = c.type
        for section, table in (("predicates", self.preds), ("observables", self.observables)):
            for p in getattr(d, section):
                c = (*crumbs, section, f"'{p.name}'")
                if p.name in self.preds or p.name in self.observables:
                    self.err(
                        "C010",
                        f"'{p.name}' is declared twice (predicates and observables "
                        "share one name space)",
                        p.span,
                        c,
                    )
                self.params(p.params, p.span, c)
                table[p.name] = p
        for f in d.functions:
            if f.name not in ("total-reward", "reward"):
                self.hint(
                    "C015",
                    f"function '{f.name}' has no meaning here; only "
                    "(total-reward) (PPDDL: (reward)) is used",
                    f.span,
                    (*crumbs, "functions"),
                )
        markers = [p for p in d.predicates if p.name.replace("_", "-").startswith("last-action")]
        if markers and not any(r.last_action for r in d.observations) and d.observations:
            self.hint(
                "C060",
                f"predicate '{markers[0].name}' encodes the last action; the current "
                "syntax can say ':last-action NAME' in an observation rule",
                markers[0].span,
                (*crumbs, "predicates"),
            )

