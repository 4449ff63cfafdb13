"""Shared helpers for the grounding and model tests: file discovery, the corrected official
problem, seeded random small domains, and reachable-state exploration."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from popddl.lang import parse_text
from popddl.model.random import draw_seeds

ROOT = Path(__file__).resolve().parents[2]
REF = Path(__file__).resolve().parents[3] / "shared" / "reference"  # shared/ beside the checkout
OFFICIAL = REF / "po_pddl_official" / "example_problem"

# (domain, problem or None) pairs of the reference files that ground
REFERENCE_PAIRS = [
    ("ppddl/mdpsim/tiger.pddl", None),
    ("ppddl/mdpsim/test2.pddl", None),
    ("ppddl/mdpsim/bomb-toilet-domain.pddl", "ppddl/mdpsim/bomb-toilet-problem.pddl"),
    ("ppddl/mdpsim/coffee-domain.pddl", "ppddl/mdpsim/coffee-problem.pddl"),
    ("ppddl/ippc08/blocksworld/domain.pddl", "ppddl/ippc08/blocksworld/p01-c0-C0-g1-n5.pddl"),
    ("ppddl/ippc08/ex-blocksworld/domain.pddl", "ppddl/ippc08/ex-blocksworld/p01-n2-N5-s1.pddl"),
    ("ppddl/ippc08/search-and-rescue/domain.pddl", "ppddl/ippc08/search-and-rescue/p01-z4.pddl"),
    ("ppddl/ippc08/sysAdmin-SLP/domain.pddl", "ppddl/ippc08/sysAdmin-SLP/p01-n4-l1-s1.pddl"),
    ("ppddl/ippc08/triangle-tireworld/domain.pddl", "ppddl/ippc08/triangle-tireworld/p01.pddl"),
    ("ppddl/ippc08/triangle-tireworld/domain.pddl", "ppddl/ippc08/triangle-tireworld/p02.pddl"),
    ("ppddl/ippc08/triangle-tireworld/domain.pddl", "ppddl/ippc08/triangle-tireworld/p03.pddl"),
    (
        "ppddl/ippc08/rectangle-tireworld/domain.pddl",
        "ppddl/ippc08/rectangle-tireworld/p01-x5-y5-h2-v2-u0-s1.pddl",
    ),
]


def reference_pairs():
    return [(str(REF / d), str(REF / p) if p else None) for d, p in REFERENCE_PAIRS]


def example_pairs():
    """Every example problem with the domain it names (files under ``examples/``)."""
    domains, problems = {}, []
    for f in sorted((ROOT / "examples").glob("**/*.pddl")):
        text = f.read_text(errors="replace")
        d = re.search(r"\(\s*define\s*\(\s*domain\s+([^\s)]+)", text, re.I)
        if d:
            domains[(f.parent, d.group(1).lower())] = str(f)
        p = re.search(r"\(\s*:domain\s+([^\s)]+)", text, re.I)
        if p and re.search(r"\(\s*define\s*\(\s*problem", text, re.I):
            problems.append((f, p.group(1).lower()))
    out = []
    for f, name in problems:
        dom = domains.get((f.parent, name))
        if dom is not None:
            out.append((dom, None if dom == str(f) else str(f)))
    return out


def corrected_official_problem(tmp_dir: Path) -> Path:
    """The authors' online problem without its undeclared ``on_left`` facts."""
    text = (OFFICIAL / "problem_online.pddl").read_text()
    kept = [line for line in text.splitlines() if "on_left" not in line]
    path = Path(tmp_dir) / "problem_online_fixed.pddl"
    path.write_text("\n".join(kept) + "\n")
    return path


def parse_pair(domain_text: str, problem_text: str | None = None, dialect="auto"):
    pf = parse_text(domain_text, file="domain.pddl", dialect=dialect)
    domain = pf.domains[0]
    problem = pf.problems[0] if pf.problems else None
    if problem_text is not None:
        problem = parse_text(problem_text, file="problem.pddl", dialect=dialect).problems[0]
    return domain, problem


def reachable_states(model, rng: np.random.Generator, limit: int = 60, walk: int = 12, walks: int = 8):
    """Distinct states reachable from b0 by random walks over applicable actions."""
    start, _ = model.initial_belief().enumerate(limit=10_000)
    seen = {}
    for s in start[:limit]:
        seen[s.tobytes()] = s
    for _ in range(walks):
        s = start[rng.integers(len(start))][None, :]
        for _ in range(walk):
            app = np.flatnonzero(model.applicable(s)[0])
            if len(app) == 0 or model.is_terminal(s)[0]:
                break
            a = int(rng.choice(app))
            s = model.step(s, a, draw_seeds(rng, 1)).next_states
            seen.setdefault(s[0].tobytes(), s[0].copy())
            if len(seen) >= limit:
                return np.array(list(seen.values()))
    return np.array(list(seen.values()))


# ---------------------------------------------------------------------------------------
# Seeded random small domains (PO-PDDL text)


class RandomDomain:
    """A small random PO-PDDL domain and problem exercising every construct the grounder
    handles: typed parameters, constants, and/or/not/imply/forall/exists/=, when, nested
    probabilistic, forall effects, rewards, observation rules with :last-action."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        r = self.rng
        self.objects = {"ta": [f"a{i}" for i in range(int(r.integers(1, 4)))],
                        "tb": [f"b{i}" for i in range(int(r.integers(1, 3)))],
                        "tc": []}  # a declared type with no objects: empty quantifiers
        self.preds = {"p0": [], "pa": ["ta"], "pb": ["tb"], "pab": ["ta", "tb"], "paa": ["ta", "ta"],
                      "pac": ["ta", "tc"]}
        self.var_counter = 0

    def _pick(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    def _atom(self, scope):
        """An atom over variables in scope (name -> type) or constants/objects."""
        pred = self._pick(list(self.preds))
        while any(not self.objects[t] and t not in scope.values() for t in self.preds[pred]):
            pred = self._pick(list(self.preds))
        args = []
        for t in self.preds[pred]:
            vars_ = [v for v, vt in scope.items() if vt == t]
            if vars_ and (self.rng.random() < 0.75 or not self.objects[t]):
                args.append("?" + self._pick(vars_))
            else:
                args.append(self._pick(self.objects[t]))
        return f"({' '.join([pred, *args])})"

    def _cond(self, scope, depth):
        r = self.rng.random()
        if depth <= 0 or r < 0.35:
            a = self._atom(scope)
            return a if self.rng.random() < 0.6 else f"(not {a})"
        if r < 0.55:
            return "(and " + " ".join(self._cond(scope, depth - 1) for _ in range(int(self.rng.integers(1, 3)))) + ")"
        if r < 0.68:
            return "(or " + " ".join(self._cond(scope, depth - 1) for _ in range(2)) + ")"
        if r < 0.74:
            return f"(imply {self._cond(scope, depth - 1)} {self._cond(scope, depth - 1)})"
        if r < 0.80:
            vs = [v for v, t in scope.items() if t == "ta"]
            if len(vs) >= 1:
                return f"(not (= ?{vs[0]} {self._pick(self.objects['ta'])}))"
            return self._atom(scope)
        self.var_counter += 1
        v = f"q{self.var_counter}"
        t = self._pick(["ta", "tb", "tc"])
        inner = {**scope, v: t}
        q = "forall" if r < 0.9 else "exists"
        return f"({q} (?{v} - {t}) {self._cond(inner, depth - 1)})"

    def _literal_effect(self, scope):
        a = self._atom(scope)
        return a if self.rng.random() < 0.5 else f"(not {a})"

    def _effect(self, scope, depth):
        r = self.rng.random()
        if depth <= 0 or r < 0.3:
            return self._literal_effect(scope)
        if r < 0.5:
            return "(and " + " ".join(self._effect(scope, depth - 1) for _ in range(int(self.rng.integers(1, 3)))) + ")"
        if r < 0.65:
            return f"(when {self._cond(scope, 1)} {self._effect(scope, depth - 1)})"
        if r < 0.85:
            w = self.rng.integers(1, 5, size=2)
            return f"(probabilistic {w[0]} {self._effect(scope, depth - 1)} {w[1]} {self._effect(scope, depth - 1)})"
        if r < 0.92:
            amount = int(self.rng.integers(1, 10))
            return f"({self._pick(['increase', 'decrease'])} (total-reward) {amount})"
        self.var_counter += 1
        v = f"e{self.var_counter}"
        t = self._pick(["ta", "tb", "tc"])
        inner = {**scope, v: t}
        if self.rng.random() < 0.5:
            body = f"(not {self._atom(inner)})"
        else:
            body = self._effect(inner, depth - 1)
        return f"(forall (?{v} - {t}) {body})"

    def domain_text(self) -> str:
        acts = []
        for i in range(int(self.rng.integers(2, 4))):
            n = int(self.rng.integers(0, 3))
            params = {f"x{j}": self._pick(["ta", "tb"]) for j in range(n)}
            ptxt = " ".join(f"?{v} - {t}" for v, t in params.items())
            acts.append(
                f"  (:action act{i}\n    :parameters ({ptxt})\n    :precondition {self._cond(params, 2)}\n"
                f"    :effect (and {self._effect(params, 3)} {self._effect(params, 2)}))\n")
        rules = []
        for i in range(int(self.rng.integers(1, 4))):
            la = self._pick(["", ":last-action init", ":last-action act0", ":last-action act1"])
            params = {"y": "ta"}
            dist = self._pick([
                "(probabilistic 0.7 (oa ?y) 0.3 (not (oa ?y)))",
                "(probabilistic 0.6 (obs-nothing) 0.4 (ob))",
                "(probabilistic 2 (and (oa ?y) (ob)) 1 (obs-nothing))",
                "(oa ?y)",
            ])
            rules.append(
                f"  (:observation r{i} {la}\n    :parameters (?y - ta)\n    :condition {self._cond(params, 1)}\n"
                f"    :distribution {dist})\n")
        preds = " ".join(
            f"({p} {' '.join(f'?v{k} - {t}' for k, t in enumerate(ts))})" if ts else f"({p})"
            for p, ts in self.preds.items())
        return (
            "(define (domain rnd)\n  (:requirements :typing :probabilistic-effects)\n"
            "  (:types ta tb tc - object)\n"
            f"  (:predicates {preds})\n"
            "  (:observables (oa ?y - ta) (ob) (obs-nothing))\n"
            "  (:functions (total-reward))\n" + "".join(acts) + "".join(rules) + ")\n")

    def problem_text(self) -> str:
        objs = " ".join(self.objects["ta"]) + " - ta " + " ".join(self.objects["tb"]) + " - tb"
        atoms = set()
        for _ in range(6):
            atoms.add(self._atom({}))
        atoms = sorted(atoms)
        entries = []
        used = set()
        for a in atoms[:2]:
            entries.append(a)
            used.add(a)
        rest = [a for a in atoms if a not in used]
        if rest:
            entries.append(f"(prob {rest[0]} 0.3)")
        if len(rest) >= 3:
            entries.append(f"(oneof (and {rest[1]}) (and {rest[2]}))")
        goal = self._cond({}, 2)
        return (
            f"(define (problem rp) (:domain rnd) (:objects {objs})\n"
            f"  (:init-belief {' '.join(entries)})\n  (:goal {goal})\n  (:goal-reward 5))\n")
