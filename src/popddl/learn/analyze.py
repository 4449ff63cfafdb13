"""Comparing a learned domain with a reference, operator by operator (paper, appendix
"Learned Model Analysis").

Works on any two parsed :class:`popddl.lang.ast.Domain` objects, in either observation
encoding: marker machinery (``last_action_N_param`` atoms, marker constants, their clearing
``forall`` effects) is recognized and set aside, so a ``:last-action`` domain compares with
a marker one. Literals are compared after renaming each operator's parameters by position
(``?arg0`` of one is ``?arg0`` of the other whatever they are called) and quantified
variables canonically.
"""

from __future__ import annotations

import re

from popddl.lang import ast

_MARKER = re.compile(r"last[_-]action(_\d+_param)?$")


def _is_marker_atom(a) -> bool:
    return isinstance(a, ast.Atom) and bool(_MARKER.match(a.predicate))


def _term(t, names: dict[str, str]) -> str:
    if isinstance(t, ast.Var):
        return names.get(t.name, "?" + t.name)
    return t.name


def _cond_strings(c, names: dict[str, str], out: list[str], depth=0) -> None:
    """Flatten a condition's top-level conjunction into canonical literal strings."""
    if c is None:
        return
    if isinstance(c, ast.And):
        for a in c.args:
            _cond_strings(a, names, out, depth)
        return
    s = _show(c, names)
    if s is not None:
        out.append(s)


def _show(c, names: dict[str, str], k: list[int] | None = None) -> str | None:
    k = k if k is not None else [0]
    if isinstance(c, ast.Atom):
        if _is_marker_atom(c):
            return None
        return "(" + " ".join([c.predicate, *(_term(t, names) for t in c.args)]) + ")"
    if isinstance(c, ast.Not):
        inner = _show(c.arg, names, k)
        return None if inner is None else f"(not {inner})"
    if isinstance(c, ast.Equals):
        return f"(= {_term(c.left, names)} {_term(c.right, names)})"
    if isinstance(c, (ast.Forall, ast.Exists)):
        inner_names = dict(names)
        params = []
        for p in c.params:
            v = f"?q{k[0]}"
            k[0] += 1
            inner_names[p.name] = v
            params.append(f"{v} - {p.type}")
        if any(p.type == "last_action_marker" for p in c.params):
            return None
        body = _show(c.body, inner_names, k)
        if body is None:
            return None
        word = "forall" if isinstance(c, ast.Forall) else "exists"
        return f"({word} ({' '.join(params)}) {body})"
    if isinstance(c, (ast.And, ast.Or)):
        parts = [p for p in (_show(a, names, k) for a in c.args) if p is not None]
        word = "and" if isinstance(c, ast.And) else "or"
        if not parts:
            return None
        return f"({word} {' '.join(sorted(parts))})"
    if isinstance(c, ast.Imply):
        a, b = _show(c.antecedent, names, k), _show(c.consequent, names, k)
        return None if a is None or b is None else f"(imply {a} {b})"
    return None


def _effect_literals(e, names, out: list[str]) -> None:
    if e is None:
        return
    if isinstance(e, ast.AndEffect):
        for x in e.effects:
            _effect_literals(x, names, out)
    elif isinstance(e, (ast.Atom, ast.Not)):
        s = _show(e, names)
        if s is not None:
            out.append(s)
    elif isinstance(e, ast.When):
        inner: list[str] = []
        _effect_literals(e.effect, names, inner)
        if inner:
            out.append(f"(when {_show(e.condition, names)} {' '.join(sorted(inner))})")
    elif isinstance(e, ast.ForallEffect):
        if any(p.type == "last_action_marker" for p in e.params):
            return
        inner = []
        _effect_literals(e.effect, names, inner)
        if inner:
            out.append(f"(forall {' '.join(sorted(inner))})")


def _modes(effect, names) -> tuple[list[tuple[float, frozenset[str]]], float]:
    """Outcome modes (probability, literal set) and the reward of an action's effect."""
    reward = 0.0
    base: list[str] = []
    branches: list[tuple[float, frozenset[str]]] | None = None

    def walk(e):
        nonlocal reward, branches
        if isinstance(e, ast.AndEffect):
            for x in e.effects:
                walk(x)
        elif isinstance(e, ast.RewardEffect):
            sign = -1.0 if e.op == "decrease" else 1.0
            reward += sign * e.amount if e.op != "assign" else e.amount
        elif isinstance(e, ast.Probabilistic):
            total = sum(b.weight for b in e.branches) or 1.0
            branches = []
            for b in e.branches:
                lits: list[str] = []
                _effect_literals(b.effect, names, lits)
                branches.append((b.weight / total, frozenset(lits)))
        else:
            _effect_literals(e, names, base)

    if effect is not None:
        walk(effect)
    if branches is None:
        return [(1.0, frozenset(base))], reward
    return [(p, frozenset(base) | lits) for p, lits in branches], reward


def _marker_op(constant: str, actions: set[str]) -> str | None:
    best = None
    for a in actions:
        if constant.startswith(a + "_") and (best is None or len(a) > len(best)):
            best = a
    return best


def _fluents(domain: ast.Domain) -> set[str]:
    """Predicates some action changes (marker predicates aside)."""
    out: set[str] = set()

    def walk(e):
        if isinstance(e, ast.Atom):
            if not _is_marker_atom(e):
                out.add(e.predicate)
        elif isinstance(e, ast.Not):
            walk(e.arg)
        elif isinstance(e, ast.AndEffect):
            for x in e.effects:
                walk(x)
        elif isinstance(e, ast.Probabilistic):
            for b in e.branches:
                walk(b.effect)
        elif isinstance(e, (ast.When, ast.ForallEffect)):
            walk(e.effect)

    for a in domain.actions:
        walk(a.effect)
    return out


def _rule_key(rule: ast.ObservationRule, actions: set[str], fluents: set[str] = frozenset()):
    """(operator or 'init' or '*', observable predicate, truth of its predicate, state
    condition) of a rule. The state condition is the set of condition literals on changing
    predicates over the observed fact's own arguments (``(open $1)``: the fact's second
    argument is open), so rules split by such a condition are compared side by side."""
    op = rule.last_action
    conj: list = []

    def flat(c):
        if isinstance(c, ast.And):
            for a in c.args:
                flat(a)
        else:
            conj.append(c)

    if rule.condition is not None:
        flat(rule.condition)
    markers_absent = False
    for c in conj:
        atoms = c.args if isinstance(c, ast.Or) else (c,)
        for a in atoms:
            if _is_marker_atom(a) and a.args and isinstance(a.args[0], ast.Name):
                op = _marker_op(a.args[0].name, actions) or op
        if isinstance(c, ast.Forall) and any(p.type == "last_action_marker" for p in c.params):
            markers_absent = True
    if op is None:
        op = "init" if markers_absent else "*"
    obs_atoms = []

    def obs(d):
        if isinstance(d, ast.Probabilistic):
            for b in d.branches:
                obs(b.effect)
        elif isinstance(d, ast.AndEffect):
            for x in d.effects:
                obs(x)
        elif isinstance(d, ast.Not):
            obs(d.arg)
        elif isinstance(d, ast.Atom):
            obs_atoms.append(d)

    obs(rule.distribution)
    if not obs_atoms:
        return None
    target = obs_atoms[0]
    p_pos = _p_positive(rule.distribution, target)
    # the truth literal: the condition literal over the observable's own arguments
    truth = None
    for c in conj:
        neg = isinstance(c, ast.Not)
        a = c.arg if neg else c
        if (
            isinstance(a, ast.Atom)
            and not _is_marker_atom(a)
            and a.args == target.args
            and target.predicate in (f"obs_{a.predicate}", f"obs-{a.predicate}")
        ):
            truth = not neg
    pos = {}
    for i, t in enumerate(target.args):
        if isinstance(t, ast.Var):
            pos.setdefault(t.name, f"${i}")
    extra = []
    for c in conj:
        neg = isinstance(c, ast.Not)
        a = c.arg if neg else c
        if (
            isinstance(a, ast.Atom)
            and not _is_marker_atom(a)
            and a.predicate in fluents
            and target.predicate not in (f"obs_{a.predicate}", f"obs-{a.predicate}")
            and a.args
            and all(isinstance(x, ast.Var) and x.name in pos for x in a.args)
        ):
            text = "(" + " ".join([a.predicate, *(pos[x.name] for x in a.args)]) + ")"
            extra.append(f"(not {text})" if neg else text)
    return (op, target.predicate, truth, " ".join(sorted(extra))), p_pos


def _p_positive(d, target) -> float | None:
    if isinstance(d, ast.Probabilistic):
        total = sum(b.weight for b in d.branches) or 1.0
        return sum(b.weight for b in d.branches if b.effect == target) / total
    if d == target:
        return 1.0
    if isinstance(d, ast.Not):
        return 0.0
    return None


def _contradict(a: str, b: str) -> bool:
    """Two state conditions (space-separated literals) with a literal and its negation."""
    la, lb = set(_split_literals(a)), set(_split_literals(b))
    return any(f"(not {x})" in lb for x in la) or any(f"(not {x})" in la for x in lb)


def _split_literals(text: str) -> list[str]:
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "(":
            depth += 1
        if depth:
            cur += ch
        if ch == ")":
            depth -= 1
            if depth == 0:
                out.append(cur)
                cur = ""
    return out


def compare(learned: ast.Domain, reference: ast.Domain) -> dict:
    """The comparison as JSON-friendly data."""
    la = {a.name: a for a in learned.actions}
    ra = {a.name: a for a in reference.actions}
    rows = []
    totals = {"found": 0, "missing": 0, "spurious": 0}
    for name in sorted(set(la) | set(ra)):
        a, r = la.get(name), ra.get(name)
        row: dict = {"operator": name, "in_learned": a is not None, "in_reference": r is not None}
        if a is not None and r is not None:
            an = {p.name: f"?arg{k}" for k, p in enumerate(a.parameters)}
            rn = {p.name: f"?arg{k}" for k, p in enumerate(r.parameters)}
            ap: list[str] = []
            rp: list[str] = []
            _cond_strings(a.precondition, an, ap)
            _cond_strings(r.precondition, rn, rp)
            found = sorted(set(ap) & set(rp))
            missing = sorted(set(rp) - set(ap))
            spurious = sorted(set(ap) - set(rp))
            totals["found"] += len(found)
            totals["missing"] += len(missing)
            totals["spurious"] += len(spurious)
            am, areward = _modes(a.effect, an)
            rm, rreward = _modes(r.effect, rn)
            rmap: dict[frozenset, float] = {}
            amap: dict[frozenset, float] = {}
            for p, lits in rm:  # outcomes with the same literals are one mode
                rmap[lits] = rmap.get(lits, 0.0) + p
            for p, lits in am:
                amap[lits] = amap.get(lits, 0.0) + p
            matched = [lits for lits in amap if lits in rmap]
            errors = [abs(amap[m] - rmap[m]) for m in matched]
            row.update(
                {
                    "signature_match": [p.type for p in a.parameters] == [p.type for p in r.parameters],
                    "preconditions": {"found": found, "missing": missing, "spurious": spurious},
                    "modes": {
                        "learned": len(amap),
                        "reference": len(rmap),
                        "matched": len(matched),
                        "missing": [sorted(m) for m in rmap if m not in amap],
                        "spurious": [sorted(m) for m in amap if m not in rmap],
                    },
                    "probability_error": round(max(errors), 6) if errors else None,
                    "reward": {"learned": round(areward, 6), "reference": round(rreward, 6)},
                }
            )
        rows.append(row)
    lo = {o.name for o in learned.observables} - {"obs-nothing"}
    ro = {o.name for o in reference.observables} - {"obs-nothing"}
    lf, rf = _fluents(learned), _fluents(reference)

    def collect(domain, actions, fluents):
        out: dict = {}
        for rule in domain.observations:
            k = _rule_key(rule, actions, fluents)
            if k:
                entries = out.setdefault(k[0][:3], {})
                entries.setdefault(k[0][3], k[1])
        return out

    lrules = collect(learned, set(la), lf)
    rrules = collect(reference, set(ra), rf)
    obs_rows = []

    def cond_text(truth, extra):
        base = None if truth is None else ("p" if truth else "not p")
        if not extra:
            return base
        return ("" if base is None else base + " ") + extra

    for key in sorted(set(lrules) | set(rrules), key=str):
        le, re_ = lrules.get(key, {}), rrules.get(key, {})
        if len(le) == 1 and len(re_) == 1 and not _contradict(next(iter(le)), next(iter(re_))):
            # one rule on each side: the same rule, whatever literals the encodings add
            pairs = [(next(iter(le)), next(iter(re_)))]
        else:
            pairs = [(x, x if x in re_ else None) for x in sorted(le)]
            pairs += [(None, x) for x in sorted(re_) if x not in le]
        for lx, rx in pairs:
            lp = le.get(lx) if lx is not None else None
            rp_ = re_.get(rx) if rx is not None else None
            err = abs(lp - rp_) if lp is not None and rp_ is not None else None
            obs_rows.append(
                {
                    "operator": key[0],
                    "observable": key[1],
                    "condition": cond_text(key[2], lx if lx is not None else rx),
                    "learned": None if lp is None else round(lp, 6),
                    "reference": None if rp_ is None else round(rp_, 6),
                    "error": None if err is None else round(err, 6),
                }
            )
    errs = [r["error"] for r in obs_rows if r["error"] is not None]
    perrs = [r["probability_error"] for r in rows if r.get("probability_error") is not None]
    return {
        "learned": learned.name,
        "reference": reference.name,
        "operators": rows,
        "operators_missing": sorted(set(ra) - set(la)),
        "operators_spurious": sorted(set(la) - set(ra)),
        "preconditions": totals,
        "max_probability_error": round(max(perrs), 6) if perrs else None,
        "observables": {
            "found": sorted(lo & ro),
            "missing": sorted(ro - lo),
            "spurious": sorted(lo - ro),
        },
        "observation_rules": obs_rows,
        "max_observation_error": round(max(errs), 6) if errs else None,
    }


def render(result: dict, console) -> None:
    """Rich tables: operators, then observables and observation likelihoods."""
    from rich.table import Table

    t = Table(title=f"{result['learned']} vs {result['reference']}: operators")
    for col in ("operator", "pre found", "missing", "spurious", "modes L/R/match", "max |dp|", "reward L / R"):
        t.add_column(col, no_wrap=col == "operator")  # names differ only at the end: never cut
    for r in result["operators"]:
        if not (r["in_learned"] and r["in_reference"]):
            t.add_row(r["operator"], "-", "-", "-", "only in " + ("learned" if r["in_learned"] else "reference"), "-", "-")
            continue
        pre = r["preconditions"]
        m = r["modes"]
        t.add_row(
            r["operator"],
            str(len(pre["found"])),
            "\n".join(pre["missing"]) or "0",
            "\n".join(pre["spurious"]) or "0",
            f"{m['learned']}/{m['reference']}/{m['matched']}",
            "-" if r["probability_error"] is None else f"{r['probability_error']:.3f}",
            f"{r['reward']['learned']:g} / {r['reward']['reference']:g}",
        )
    console.print(t)
    o = result["observables"]
    console.print(
        f"observables: found {', '.join(o['found']) or '-'}; missing {', '.join(o['missing']) or '-'}; "
        f"spurious {', '.join(o['spurious']) or '-'}"
    )
    if result["observation_rules"]:
        t2 = Table(title="observation likelihoods Z(obs+ | condition, operator)")
        for col in ("operator", "observable", "condition", "learned", "reference", "|error|"):
            t2.add_column(col, no_wrap=col == "operator")
        for r in result["observation_rules"]:
            t2.add_row(
                r["operator"],
                r["observable"],
                str(r["condition"]),
                "-" if r["learned"] is None else f"{r['learned']:.3f}",
                "-" if r["reference"] is None else f"{r['reference']:.3f}",
                "-" if r["error"] is None else f"{r['error']:.3f}",
            )
        console.print(t2)
    p = result["preconditions"]
    console.print(
        f"preconditions: {p['found']} found, {p['missing']} missing, {p['spurious']} spurious; "
        f"max effect-probability error {result['max_probability_error']}; "
        f"max observation-likelihood error {result['max_observation_error']}"
    )
