"""Stage 2, ground: relaxed reachability, instantiation and static folding.

The fast grounder computes the atoms that can ever be true (from the support of the initial
belief and ``:init``, then every action whose precondition's positive literals are all
possibly true adds its effects, until nothing changes) and instantiates only the actions
found on the way. Atoms certainly true initially and never deleted, and atoms that can
never become true, are then folded out of every condition and effect.

The naive grounder instantiates every type-compatible parameter tuple of every schema over
every type-compatible atom, with no pruning or folding; it exists as the tests' oracle.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from operator import itemgetter

from popddl.diagnostics import Diagnostic
from popddl.ground.config import GroundConfig
from popddl.ground.normalize import (
    TRUE,
    Lit,
    NormAction,
    NormTask,
    Part,
    Pattern,
    _Ctx,
    flatten_effect,
    located,
)
from popddl.ground.task import (
    BeliefFactor,
    FactoredBelief,
    GAction,
    GBranch,
    GOutcome,
    GPart,
    GroundTask,
    GRule,
)
from popddl.lang import ast

# ---------------------------------------------------------------------------------------
# Initial belief and :init over atom tuples


@dataclass(slots=True)
class _AtomBelief:
    certain: dict  # atom -> True/False
    factors: list  # (scope set, rows [(p, frozenset true)], kind, span)

    def possible(self) -> set:
        out = {a for a, v in self.certain.items() if v}
        for _, rows, _, _ in self.factors:
            for p, true in rows:
                if p > 0:
                    out.update(true)
        return out

    def certainly_true(self) -> set:
        return {a for a, v in self.certain.items() if v}


class _AtomChecker:
    def __init__(self, norm: NormTask, crumbs):
        self.norm = norm
        self.crumbs = crumbs
        self.types_of = {t: set(objs) for t, objs in norm.objects_of.items()}

    def atom(self, node: ast.Atom, table=None, what="predicate") -> tuple:
        table = self.norm.predicates if table is None else table
        sig = table.get(node.predicate)
        if sig is None:
            raise located("G013", f"undeclared {what} '{node.predicate}'", node.span, self.crumbs,
                          expected=f"a {what} declared in the domain", found=node.predicate)
        if len(sig) != len(node.args):
            raise located("G014", f"'{node.predicate}' takes {len(sig)} arguments", node.span,
                          self.crumbs, expected=f"{len(sig)} arguments", found=f"{len(node.args)}")
        args = []
        for t, a in zip(sig, node.args, strict=True):
            if isinstance(a, ast.Var):
                raise located("G012", f"variable ?{a.name} in a ground fact", a.span or node.span,
                              self.crumbs, expected="an object name", found="?" + a.name)
            if a.name not in self.norm.object_type:
                raise located("G012", f"unknown object '{a.name}'", a.span or node.span, self.crumbs,
                              expected="an object from :objects or a domain constant", found=a.name)
            if a.name not in self.types_of.get(t, ()):
                raise located("G014", f"object '{a.name}' is not of type '{t}'", a.span or node.span,
                              self.crumbs, expected=t, found=self.norm.object_type[a.name])
            args.append(a.name)
        return (node.predicate, *args)


def _add_certain(belief: _AtomBelief, atom, value: bool, span, crumbs) -> None:
    old = belief.certain.get(atom)
    if old is not None and old != value:
        raise located("G015", f"{'(' + ' '.join(atom) + ')'} is stated both true and false", span,
                      crumbs, expected="one value per atom", found="both")
    belief.certain[atom] = value


def _check_overlap(belief: _AtomBelief, scope: set, span, crumbs) -> None:
    for a in scope:
        if a in belief.certain:
            raise located("G015", f"{'(' + ' '.join(a) + ')'} is both certain and in a factor", span,
                          crumbs, expected="factors disjoint from certain facts",
                          found="an overlap")
        for other, _, _, _ in belief.factors:
            if a in other:
                raise located("G015", f"{'(' + ' '.join(a) + ')'} appears in two belief factors", span,
                              crumbs, expected="factors with disjoint scopes", found="an overlap")


def _normalized_rows(rows, span, crumbs):
    total = sum(p for p, _ in rows)
    if total <= 0:
        raise located("G016", "belief factor with no positive probability", span, crumbs,
                      expected="probabilities summing to 1", found=f"sum {total:g}")
    return [(p / total, t) for p, t in rows if p > 0]


def belief_from_entries(entries, norm: NormTask) -> _AtomBelief:
    crumbs = ("problem", ":init-belief")
    chk = _AtomChecker(norm, crumbs)
    belief = _AtomBelief({}, [])
    pending_joint: list = []

    def flush():
        if not pending_joint:
            return
        scope = set()
        rows = []
        for e in pending_joint:
            true = set()
            for lit in e.literals:
                node = lit.arg if isinstance(lit, ast.Not) else lit
                a = chk.atom(node)
                scope.add(a)
                if not isinstance(lit, ast.Not):
                    true.add(a)
            rows.append((float(e.probability), frozenset(true)))
        span = pending_joint[0].span
        _check_overlap(belief, scope, span, crumbs)
        belief.factors.append((scope, _normalized_rows(rows, span, crumbs), "joint", span))
        pending_joint.clear()

    def joint_scope(e):
        return frozenset(
            (lit.arg if isinstance(lit, ast.Not) else lit).predicate + " " + " ".join(
                x.name for x in (lit.arg if isinstance(lit, ast.Not) else lit).args)
            for lit in e.literals)

    for e in entries:
        if isinstance(e, ast.BeliefJoint):
            if pending_joint and joint_scope(pending_joint[0]) != joint_scope(e):
                flush()
            pending_joint.append(e)
            continue
        flush()
        if isinstance(e, ast.BeliefFact):
            lit = e.literal
            if isinstance(lit, ast.Not):
                _add_certain(belief, chk.atom(lit.arg), False, e.span, crumbs)
            else:
                _add_certain(belief, chk.atom(lit), True, e.span, crumbs)
        elif isinstance(e, ast.BeliefProb):
            a = chk.atom(e.atom)
            p = float(e.probability)
            if p < 0 or p > 1:
                raise located("G016", "probability outside [0, 1]", e.span, crumbs,
                              expected="0 <= p <= 1", found=f"{p:g}")
            if p in (0.0, 1.0):
                _add_certain(belief, a, p == 1.0, e.span, crumbs)
            else:
                _check_overlap(belief, {a}, e.span, crumbs)
                belief.factors.append(({a}, [(p, frozenset({a})), (1 - p, frozenset())], "prob", e.span))
        elif isinstance(e, ast.BeliefOneOf):
            scope = set()
            rows = []
            for alt in e.alternatives:
                true = set()
                for lit in alt:
                    node = lit.arg if isinstance(lit, ast.Not) else lit
                    a = chk.atom(node)
                    scope.add(a)
                    if not isinstance(lit, ast.Not):
                        true.add(a)
                rows.append((1.0, frozenset(true)))
            if not rows:
                raise located("G016", "empty oneof", e.span, crumbs, expected="at least one alternative")
            _check_overlap(belief, scope, e.span, crumbs)
            belief.factors.append((scope, _normalized_rows(rows, e.span, crumbs), "oneof", e.span))
    flush()
    return belief


def belief_from_init(items, norm: NormTask, config: GroundConfig) -> _AtomBelief:
    crumbs = ("problem", ":init")
    chk = _AtomChecker(norm, crumbs)
    belief = _AtomBelief({}, [])
    ctx = _Ctx(norm, config)
    ctx.crumbs = crumbs
    for item in items:
        if isinstance(item, ast.FunctionInit):
            continue
        if isinstance(item, ast.Atom):
            _add_certain(belief, chk.atom(item), True, item.span, crumbs)
        elif isinstance(item, ast.Not):
            _add_certain(belief, chk.atom(item.arg), False, item.span, crumbs)
        else:
            # PPDDL probabilistic (or grouped) initial facts: an independent factor
            _validate_effect_atoms(item, chk)
            outcomes = flatten_effect(item, {}, ctx, "ppddl")
            scope = set()
            rows = []
            for o in outcomes:
                if o.conditional:
                    raise located("G017", "conditional effect in :init", item.span, crumbs)
                true = frozenset((lit.pred, *lit.args) for lit in o.base.adds)
                scope |= true
                scope |= {(lit.pred, *lit.args) for lit in o.base.dels}
                rows.append((o.prob, true))
            if len(rows) == 1 and rows[0][0] >= 1.0:
                for a in rows[0][1]:
                    _add_certain(belief, a, True, item.span, crumbs)
                continue
            _check_overlap(belief, scope, item.span, crumbs)
            belief.factors.append((scope, _normalized_rows(rows, item.span, crumbs), "ppddl", item.span))
    # Atoms stated both true by a certain fact and inside a factor were caught above.
    return belief


def _validate_effect_atoms(eff, chk: _AtomChecker) -> None:
    if isinstance(eff, ast.Atom):
        chk.atom(eff)
    elif isinstance(eff, ast.Not):
        chk.atom(eff.arg)
    elif isinstance(eff, ast.AndEffect):
        for e in eff.effects:
            _validate_effect_atoms(e, chk)
    elif isinstance(eff, ast.Probabilistic):
        for b in eff.branches:
            _validate_effect_atoms(b.effect, chk)


# ---------------------------------------------------------------------------------------
# Schema validation (the checker reports these with finer locations; grounding must not
# silently accept them either)


def _lits_of_dnf(d):
    for clause in d:
        yield from clause


def _validate_schemas(norm: NormTask) -> None:
    def check(lit, table, what, span, crumbs):
        if isinstance(lit, Lit) and lit.pred == "=":
            return
        sig = table.get(lit.pred)
        if sig is None:
            raise located("G013", f"undeclared {what} '{lit.pred}'", span, crumbs,
                          expected=f"a {what} declared in the domain", found=lit.pred)
        if len(sig) != len(lit.args):
            raise located("G014", f"'{lit.pred}' takes {len(sig)} arguments", span, crumbs,
                          expected=f"{len(sig)} arguments", found=str(len(lit.args)))
        for a in lit.args:
            if not a.startswith("?") and a not in norm.object_type:
                raise located("G012", f"unknown object or constant '{a}'", span, crumbs,
                              expected="a declared constant or object", found=a)

    preds = norm.predicates
    for act in norm.actions:
        crumbs = (f"action '{act.name}'",)
        for lit in _lits_of_dnf(act.pre):
            check(lit, preds, "predicate", act.span, crumbs)
        for o in act.outcomes:
            for part in (o.base, *o.conditional):
                for lit in _lits_of_dnf(part.cond):
                    check(lit, preds, "predicate", act.span, crumbs)
                for lit in (*part.adds, *part.dels):
                    check(lit, preds, "predicate", act.span, crumbs)
    for rule in norm.rules:
        crumbs = (f"observation '{rule.name}'",)
        for lit in _lits_of_dnf(rule.cond):
            check(lit, preds, "predicate", rule.span, crumbs)
        for b in rule.branches:
            for lit in (*b.true, *b.false):
                check(lit, norm.observables, "observable", rule.span, crumbs)
    if norm.goal is not None:
        span = norm.problem.span if norm.problem is not None else None
        for lit in _lits_of_dnf(norm.goal):
            check(lit, preds, "predicate", span, ("problem", ":goal"))


# ---------------------------------------------------------------------------------------
# Joins


class _Facts:
    """The possibly-true atoms, by predicate, with lazily built lookup indexes."""

    def __init__(self, atoms):
        self.by_pred: dict[str, set] = {}
        for a in atoms:
            self.by_pred.setdefault(a[0], set()).add(a[1:])
        self._index: dict = {}

    def contains(self, atom) -> bool:
        s = self.by_pred.get(atom[0])
        return s is not None and atom[1:] in s

    def add_all(self, atoms) -> set[str]:
        changed = set()
        for a in atoms:
            s = self.by_pred.setdefault(a[0], set())
            if a[1:] not in s:
                s.add(a[1:])
                changed.add(a[0])
        for p in changed:
            for key in [k for k in self._index if k[0] == p]:
                del self._index[key]
        return changed

    def lookup(self, pred: str, positions: tuple[int, ...], key: tuple):
        idx = self._index.get((pred, positions))
        if idx is None:
            idx = {}
            for t in self.by_pred.get(pred, ()):
                idx.setdefault(tuple(t[i] for i in positions), []).append(t)
            self._index[(pred, positions)] = idx
        return idx.get(key, ())


def _plan(pos_lits: list[Lit]) -> list[Lit]:
    """Join order: most constrained literal first, given what earlier ones bind."""
    bound: set[str] = set()
    rest = list(pos_lits)
    order = []
    while rest:
        best = max(rest, key=lambda lit: (
            sum(1 for a in lit.args if not a.startswith("?") or a in bound), -len(lit.args)))
        rest.remove(best)
        order.append(best)
        bound.update(a for a in best.args if a.startswith("?"))
    return order


def bindings(params, clause, facts: _Facts, objects_of, type_sets):
    """Parameter tuples under which every positive literal of ``clause`` is possibly true
    (negative literals and patterns are relaxed away; equalities are checked)."""
    if not params and all(not a.startswith("?") for lit in clause if isinstance(lit, Lit)
                          for a in lit.args):
        # a ground schema (RockSample's 6,750 rules): one membership test per literal
        for lit in clause:
            if isinstance(lit, Lit) and lit.positive and lit.pred != "=" and \
                    not facts.contains((lit.pred, *lit.args)):
                return
        if all(_eq_holds(lit, {}) for lit in clause if isinstance(lit, Lit) and lit.pred == "="):
            yield ()
        return
    ptype = dict(params)
    pos = [lit for lit in clause if isinstance(lit, Lit) and lit.positive and lit.pred != "="]
    eqs = [lit for lit in clause if isinstance(lit, Lit) and lit.pred == "="]
    order = _plan(pos)
    partial = [{}]
    for lit in order:
        fixed_pos = []
        new_pos = []
        for i, a in enumerate(lit.args):
            if not a.startswith("?"):
                fixed_pos.append(i)
            elif a in ptype:
                new_pos.append(i)
        nxt = []
        for b in partial:
            kpos = tuple(i for i in range(len(lit.args)) if i in fixed_pos or lit.args[i] in b)
            key = tuple(b.get(lit.args[i], lit.args[i]) for i in kpos)
            free = [i for i in new_pos if lit.args[i] not in b]
            for t in facts.lookup(lit.pred, kpos, key):
                nb = dict(b)
                ok = True
                for i in free:
                    var = lit.args[i]
                    val = t[i]
                    prev = nb.get(var)
                    if prev is None:
                        if val not in type_sets[ptype[var]]:
                            ok = False
                            break
                        nb[var] = val
                    elif prev != val:
                        ok = False
                        break
                if ok:
                    nxt.append(nb)
        partial = nxt
        if not partial:
            return
    names = [v for v, _ in params]
    for b in partial:
        missing = [v for v in names if v not in b]
        domains = [objects_of[ptype[v]] for v in missing]
        for combo in itertools.product(*domains):
            full = dict(b)
            full.update(zip(missing, combo, strict=True))
            if all(_eq_holds(e, full) for e in eqs):
                yield tuple(full[v] for v in names)


def _eq_holds(lit: Lit, binding) -> bool:
    a, b = (binding.get(x, x) for x in lit.args)
    return (a == b) == lit.positive


def _subst_atom(lit, binding) -> tuple:
    return (lit.pred, *(binding.get(a, a) for a in lit.args))


# ---------------------------------------------------------------------------------------
# Instantiation with folding


def _maker(pred: str, args: tuple, names: tuple):
    """A function from a parameter tuple to the ground atom ``(pred, ...)``.

    Built once per (literal, parameter list): instantiation runs it for every ground
    action, and an ``itemgetter`` over the parameters is several times faster than
    substituting through a dict.
    """
    index = {n: i for i, n in enumerate(names)}
    if not args:
        atom = (pred,)
        return lambda a: atom
    consts = tuple(x for x in args if x not in index)
    if not consts:
        if len(args) == 1:
            i = index[args[0]]
            return lambda a: (pred, a[i])
        get = itemgetter(*(index[x] for x in args))
        return lambda a: (pred, *get(a))
    k = len(names)
    slots, c = [], 0
    for x in args:
        if x in index:
            slots.append(index[x])
        else:
            slots.append(k + c)
            c += 1
    if len(slots) == 1:
        atom = (pred, consts[0])
        return lambda a: atom
    get = itemgetter(*slots)
    return lambda a: (pred, *get(a + consts))


class _Folder:
    """Maps ground literals to fluent ids, folding static and impossible atoms away."""

    def __init__(self, facts: _Facts, static_true: set, atom_id: dict, type_sets):
        self.facts = facts
        self.static_true = static_true
        self.atom_id = atom_id
        self.type_sets = type_sets
        self._pattern_cache: dict = {}
        self._specs: dict = {}

    def specs(self, lits, names: tuple) -> list:
        """``(kind, make, lit)`` per literal: kind 0 positive, 1 negative, 2 equality,
        3 pattern; ``make(args)`` builds the substituted atom."""
        key = (id(lits), names)
        hit = self._specs.get(key)
        if hit is not None and hit[0] is lits:
            return hit[1]
        out = []
        for lit in lits:
            if isinstance(lit, Pattern):
                out.append((3, _maker(lit.pred, lit.args, names), lit))
            elif lit.pred == "=":
                out.append((2, _maker("=", lit.args, names), lit))
            else:
                out.append((0 if lit.positive else 1, _maker(lit.pred, lit.args, names), lit))
        self._specs[key] = (lits, out)
        return out

    def pattern_atoms(self, pat: Pattern, atom: tuple) -> tuple:
        """The possibly-true atoms matching ``atom`` (the pattern with parameters
        substituted; its quantified variables still in place)."""
        key = (atom, pat.qtypes)
        hit = self._pattern_cache.get(key)
        if hit is not None:
            return hit
        args = atom[1:]
        qt = dict(pat.qtypes)
        fixed = tuple(i for i, a in enumerate(args) if a not in qt)
        out = []
        for t in self.facts.lookup(pat.pred, fixed, tuple(args[i] for i in fixed)):
            seen = {}
            ok = True
            for i, a in enumerate(args):
                if a in qt and (t[i] not in self.type_sets[qt[a]] or seen.setdefault(a, t[i]) != t[i]):
                    ok = False
                    break
            if ok:
                out.append((pat.pred, *t))
        res = tuple(out)
        self._pattern_cache[key] = res
        return res

    def pattern_ids(self, pat: Pattern, atom: tuple) -> tuple[bool, tuple]:
        """(a matching atom is static true, the fluent ids of the matching atoms)."""
        key = ("ids", atom, pat.qtypes)
        hit = self._pattern_cache.get(key)
        if hit is None:
            atoms = self.pattern_atoms(pat, atom)
            blocked = any(x in self.static_true for x in atoms)
            hit = (blocked, tuple(i for i in map(self.atom_id.get, atoms) if i is not None))
            self._pattern_cache[key] = hit
        return hit

    def clause(self, clause, names: tuple, args: tuple):
        """(pos ids, neg ids) or None when the clause can never hold."""
        pos, neg = [], []
        static = self.static_true
        ids = self.atom_id
        for kind, make, lit in self.specs(clause, names):
            a = make(args)
            if kind == 0:
                if a in static:
                    continue
                i = ids.get(a)
                if i is None:
                    return None
                pos.append(i)
            elif kind == 1:
                if a in static:
                    return None
                i = ids.get(a)
                if i is not None:
                    neg.append(i)
            elif kind == 2:
                if (a[1] == a[2]) != lit.positive:
                    return None
            else:
                blocked, found = self.pattern_ids(lit, a)
                if blocked:
                    return None
                neg.extend(found)
        # sorted and without repeats (one-literal lists, the usual case, are both already)
        pos_t = tuple(pos) if len(pos) < 2 else tuple(sorted(set(pos)))
        neg_t = tuple(neg) if len(neg) < 2 else tuple(sorted(set(neg)))
        if pos_t and neg_t and not set(pos_t).isdisjoint(neg_t):
            return None
        return (pos_t, neg_t)

    def dnf(self, d, names: tuple, args: tuple):
        out = []
        seen = set()
        for c in d:
            g = self.clause(c, names, args)
            if g is not None and g not in seen:
                seen.add(g)
                out.append(g)
                if g == ((), ()):
                    return (((), ()),)
        return tuple(out)

    def effect_ids(self, lits, names: tuple, args: tuple):
        if not lits:
            return ()
        ids = self.atom_id
        specs = self.specs(lits, names)
        if len(specs) == 1 and specs[0][0] != 3:  # one literal: no set, no sort
            i = ids.get(specs[0][1](args))
            return () if i is None else (i,)
        out = set()
        for kind, make, lit in specs:
            a = make(args)
            if kind == 3:
                out.update(self.pattern_ids(lit, a)[1])
            else:
                i = ids.get(a)
                if i is not None:
                    out.add(i)
        return tuple(sorted(out))


_TRUE_G = (((), ()),)


def _ground_part(part: Part, names, args, folder: _Folder):
    cond = folder.dnf(part.cond, names, args) if part.cond != TRUE else _TRUE_G
    if not cond:
        return None
    return GPart(cond, folder.effect_ids(part.adds, names, args),
                 folder.effect_ids(part.dels, names, args), part.reward)


def _ground_action(act: NormAction, args, folder: _Folder, names: tuple | None = None) -> GAction | None:
    if names is None:
        names = tuple(v for v, _ in act.params)
    args = tuple(args)
    pre = folder.dnf(act.pre, names, args)
    outcomes = []
    effect_ids = folder.effect_ids
    for o in act.outcomes:
        base = o.base
        if base.cond == TRUE:  # the usual case: no GPart for the base, only its ids
            adds = effect_ids(base.adds, names, args)
            dels = effect_ids(base.dels, names, args)
        else:
            g = _ground_part(base, names, args, folder)
            adds, dels = g.adds, g.dels
        parts = ()
        if o.conditional:
            kept = []
            for p in o.conditional:
                g = _ground_part(p, names, args, folder)
                if g is not None and (g.adds or g.dels or g.reward):
                    kept.append(g)
            parts = tuple(kept)
        outcomes.append(GOutcome(o.prob, adds, dels, base.reward, parts, o.label))
    return GAction(act.name, args, pre, tuple(outcomes), act.span)


# ---------------------------------------------------------------------------------------
# The grounders


def _sort_key_factory(norm: NormTask):
    obj_index = {o: i for i, o in enumerate(norm.objects)}
    pred_index = {p: i for i, p in enumerate(norm.predicates)}
    obs_index = {p: i for i, p in enumerate(norm.observables)}

    def atom_key(a):
        return (pred_index.get(a[0], len(pred_index)), a[0], tuple(obj_index.get(x, -1) for x in a[1:]))

    def obs_key(a):
        return (obs_index.get(a[0], len(obs_index)), a[0], tuple(obj_index.get(x, -1) for x in a[1:]))

    lookup = obj_index.__getitem__

    def args_key(args):
        return tuple(map(lookup, args))

    return atom_key, obs_key, args_key


def _initial(norm: NormTask, config: GroundConfig):
    prob = norm.problem
    init = None
    if prob is not None and prob.init is not None:
        init = belief_from_init(prob.init, norm, config)
    if prob is not None and prob.init_belief is not None:
        belief = belief_from_entries(prob.init_belief, norm)
    elif init is not None:
        belief = init
    else:
        belief = _AtomBelief({}, [])
    return belief, init


def ground_task(norm: NormTask, config: GroundConfig, naive: bool = False) -> GroundTask:
    _validate_schemas(norm)
    belief, init = _initial(norm, config)
    type_sets = {t: frozenset(objs) for t, objs in norm.objects_of.items()}
    atom_key, obs_key, args_key = _sort_key_factory(norm)
    possible0 = belief.possible() | (init.possible() if init is not None else set())

    if naive:
        universe = set()
        for pred, sig in norm.predicates.items():
            for combo in itertools.product(*(norm.objects_of.get(t, ()) for t in sig)):
                universe.add((pred, *combo))
                if len(universe) > config.max_atoms:
                    raise located("G018", "too many ground atoms", None, ("grounding",),
                                  expected=f"at most {config.max_atoms}", found="more")
        facts = _Facts(universe)
        reached = []
        for ai, act in enumerate(norm.actions):
            for combo in itertools.product(*(norm.objects_of[t] for _, t in act.params)):
                reached.append((ai, combo))
        static_true: set = set()
        fluent = sorted(universe, key=atom_key)
    else:
        facts, reached = _reachability(norm, config, possible0, type_sets)
        deleted = set()
        probe = _Folder(facts, set(), {}, type_sets)
        for ai, args in reached:
            act = norm.actions[ai]
            names = tuple(v for v, _ in act.params)
            for o in act.outcomes:
                for part in (o.base, *o.conditional):
                    if not part.dels:
                        continue
                    for kind, make, lit in probe.specs(part.dels, names):
                        a = make(args)
                        if kind == 3:
                            deleted.update(probe.pattern_atoms(lit, a))
                        else:
                            deleted.add(a)
        certain = belief.certainly_true()
        if init is not None:
            certain &= init.certainly_true()
        static_true = certain - deleted
        all_reach = {(p, *t) for p, ts in facts.by_pred.items() for t in ts}
        fluent = sorted(all_reach - static_true, key=atom_key)
    atom_id = {a: i for i, a in enumerate(fluent)}
    folder = _Folder(facts, static_true, atom_id, type_sets)

    reached.sort(key=lambda x: (x[0], args_key(x[1])))
    actions = []
    param_names = [tuple(v for v, _ in a.params) for a in norm.actions]
    for ai, args in reached:
        g = _ground_action(norm.actions[ai], args, folder, param_names[ai])
        if g is None:
            continue
        if not naive and not g.pre:
            continue  # its precondition folded to false
        actions.append(g)
        if len(actions) > config.max_ground_actions:
            raise located("G018", "too many ground actions", None, ("grounding",),
                          expected=f"at most {config.max_ground_actions} (GroundConfig.max_ground_actions)",
                          found="more")

    rules = _ground_rules(norm, facts, folder, type_sets, naive, args_key)
    obs_atoms = set()
    for _, _, lrule, _, binding in rules:
        for b in lrule.branches:
            for lit in (*b.true, *b.false):
                obs_atoms.add(_subst_atom(lit, binding))
    observables = sorted(obs_atoms, key=obs_key)
    obs_id = {a: i for i, a in enumerate(observables)}
    grules = []
    for schema, args, lrule, cond, binding in rules:
        branches = []
        for b in lrule.branches:
            true = tuple(sorted({obs_id[_subst_atom(lit, binding)] for lit in b.true}))
            false = tuple(sorted({obs_id[_subst_atom(lit, binding)] for lit in b.false} - set(true)))
            branches.append(GBranch(b.prob, true, false))
        grules.append(GRule(schema, args, lrule.last_action, cond, tuple(branches), lrule.span))

    goal = folder.dnf(norm.goal, (), ()) if norm.goal is not None else None
    diagnostics = list(norm.diagnostics)
    if norm.goal is not None and goal == ():
        span = norm.problem.goal.span if norm.problem is not None and norm.problem.goal is not None else None
        diagnostics.append(Diagnostic("warning", "G019", "the goal can never hold in a reachable state",
                                      breadcrumb=("problem", ":goal"),
                                      **({"file": span.file, "line": span.line, "column": span.column} if span else {})))

    return GroundTask(
        name=norm.problem.name if norm.problem is not None else norm.domain.name,
        domain_name=norm.domain.name,
        dialect=norm.dialect,
        atoms=tuple(fluent),
        static_atoms=tuple(sorted(static_true, key=atom_key)),
        actions=tuple(actions),
        observables=tuple(observables),
        rules=tuple(grules),
        belief=_to_factored(belief, atom_id, static_true),
        init=_to_factored(init, atom_id, static_true) if init is not None else None,
        goal=goal,
        goal_reward=norm.goal_reward,
        action_schemas=tuple(a.name for a in norm.actions),
        diagnostics=diagnostics,
        norm=norm,
    )


def _to_factored(belief: _AtomBelief, atom_id: dict, static_true: set) -> FactoredBelief:
    certain = tuple(sorted(atom_id[a] for a, v in belief.certain.items() if v and a in atom_id))
    factors = []
    for scope, rows, kind, span in belief.factors:
        ids = tuple(sorted(atom_id[a] for a in scope if a in atom_id))
        grows = tuple((p, tuple(sorted(atom_id[a] for a in true if a in atom_id))) for p, true in rows)
        factors.append(BeliefFactor(ids, grows, kind, span))
    return FactoredBelief(certain, tuple(factors))


def _reachability(norm: NormTask, config: GroundConfig, possible0: set, type_sets):
    facts = _Facts(possible0)
    seen: set = set()
    reached: list = []
    pending: list = []  # (cond DNF lifted, binding, adds lifted)
    probe = _Folder(facts, set(), {}, type_sets)
    schemas = []
    for ai, act in enumerate(norm.actions):
        clauses = []
        for c in act.pre:
            preds = {lit.pred for lit in c if isinstance(lit, Lit) and lit.positive and lit.pred != "="}
            clauses.append((c, preds))
        schemas.append((ai, act, clauses))
    dirty: set | None = None  # None: first round, run everything
    while True:
        new_atoms: list = []
        for ai, act, clauses in schemas:
            for c, preds in clauses:
                if dirty is not None and not (preds & dirty):
                    continue
                for args in bindings(act.params, c, facts, norm.objects_of, type_sets):
                    key = (ai, args)
                    if key in seen:
                        continue
                    seen.add(key)
                    reached.append(key)
                    if len(reached) > config.max_ground_actions:
                        raise located("G018", "too many ground actions", act.span, (f"action '{act.name}'",),
                                      expected=f"at most {config.max_ground_actions}", found="more")
                    names = tuple(v for v, _ in act.params)
                    for o in act.outcomes:
                        if o.base.adds:
                            new_atoms.extend(make(args) for _, make, _ in probe.specs(o.base.adds, names))
                        for p in o.conditional:
                            if p.adds:
                                binding = dict(zip(names, args, strict=True))
                                pending.append((p.cond, binding, p.adds))
        still = []
        for cond, binding, adds in pending:
            if _relaxed(cond, binding, facts):
                new_atoms.extend(_subst_atom(lit, binding) for lit in adds)
            else:
                still.append((cond, binding, adds))
        pending = still
        changed = facts.add_all(new_atoms)
        if not changed:
            break
        dirty = changed
    return facts, reached


def _relaxed(cond, binding, facts: _Facts) -> bool:
    for c in cond:
        ok = True
        for lit in c:
            if isinstance(lit, Lit) and lit.positive and lit.pred != "=":
                if not facts.contains(_subst_atom(lit, binding)):
                    ok = False
                    break
            elif isinstance(lit, Lit) and lit.pred == "=" and not _eq_holds(lit, binding):
                ok = False
                break
        if ok:
            return True
    return False


def _used_vars(rule) -> set:
    used = set()
    for c in rule.cond:
        for lit in c:
            used.update(a for a in lit.args if a.startswith("?"))
    for b in rule.branches:
        for lit in (*b.true, *b.false):
            used.update(a for a in lit.args if a.startswith("?"))
    return used


def _ground_rules(norm: NormTask, facts: _Facts, folder: _Folder, type_sets, naive: bool, args_key):
    out = []
    for rule in norm.rules:
        names = [v for v, _ in rule.params]
        if naive:
            combos = list(itertools.product(*(norm.objects_of[t] for _, t in rule.params)))
        else:
            found = set()
            for c in rule.cond:
                found.update(bindings(rule.params, c, facts, norm.objects_of, type_sets))
            combos = sorted(found, key=args_key)
        # groundings that differ only in parameters the rule never mentions are one rule,
        # not several independent samplers of the same report
        used = _used_vars(rule)
        keep = [i for i, n in enumerate(names) if n in used]
        distinct = set()
        for args in combos:
            key = tuple(args[i] for i in keep)
            if key in distinct:
                continue
            distinct.add(key)
            binding = dict(zip(names, args, strict=True))
            cond = folder.dnf(rule.cond, tuple(names), tuple(args))
            if not cond and not naive:
                continue
            out.append((rule.name, tuple(args), rule, cond, binding))
    return out
