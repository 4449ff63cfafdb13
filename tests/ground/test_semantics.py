"""The whole chain (normalize, ground, fold, compile) against a direct interpreter of the
AST: preconditions, goals and effect distributions evaluated on the syntax tree itself.

The naive grounder shares the normalization stage with the fast one; this oracle shares
nothing but the parser, so it also checks quantifier expansion, patterns, DNF and the
flattening of nested effects."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from ground.helpers import (
    RandomDomain,
    example_pairs,
    parse_pair,
    reachable_states,
    reference_pairs,
)
from popddl.ground import compile_model, ground
from popddl.lang import ast, load


class Interp:
    def __init__(self, task):
        self.objects_of = task.norm.objects_of
        self.ppddl = task.dialect == "ppddl"

    def term(self, t, env):
        return env.get(t.name, t.name) if isinstance(t, ast.Var) else t.name

    def holds(self, c, s, env) -> bool:
        if c is None:
            return True
        if isinstance(c, ast.Atom):
            return (c.predicate, *(self.term(a, env) for a in c.args)) in s
        if isinstance(c, ast.Equals):
            return self.term(c.left, env) == self.term(c.right, env)
        if isinstance(c, ast.Not):
            return not self.holds(c.arg, s, env)
        if isinstance(c, ast.And):
            return all(self.holds(a, s, env) for a in c.args)
        if isinstance(c, ast.Or):
            return any(self.holds(a, s, env) for a in c.args)
        if isinstance(c, ast.Imply):
            return not self.holds(c.antecedent, s, env) or self.holds(c.consequent, s, env)
        if isinstance(c, ast.Forall | ast.Exists):
            test = all if isinstance(c, ast.Forall) else any
            return test(self.holds(c.body, s, {**env, **b}) for b in self.bindings(c.params))
        raise TypeError(c)

    def bindings(self, params):
        out = [{}]
        for p in params:
            out = [{**b, p.name: o} for b in out for o in self.objects_of[p.type]]
        return out

    def outcomes(self, e, s, env):
        """[(p, adds, dels, reward)] of effect ``e`` in pre-state ``s``."""
        if e is None:
            return [(1.0, frozenset(), frozenset(), 0.0)]
        if isinstance(e, ast.Atom):
            return [(1.0, frozenset({(e.predicate, *(self.term(a, env) for a in e.args))}), frozenset(), 0.0)]
        if isinstance(e, ast.Not):
            a = e.arg
            return [(1.0, frozenset(), frozenset({(a.predicate, *(self.term(x, env) for x in a.args))}), 0.0)]
        if isinstance(e, ast.RewardEffect):
            return [(1.0, frozenset(), frozenset(), -e.amount if e.op == "decrease" else e.amount)]
        if isinstance(e, ast.AndEffect | ast.ForallEffect):
            parts = ([self.outcomes(x, s, env) for x in e.effects] if isinstance(e, ast.AndEffect)
                     else [self.outcomes(e.effect, s, {**env, **b}) for b in self.bindings(e.params)])
            out = [(1.0, frozenset(), frozenset(), 0.0)]
            for part in parts:
                out = [(p * q, a | a2, d | d2, r + r2) for p, a, d, r in out for q, a2, d2, r2 in part]
            return out
        if isinstance(e, ast.When):
            if self.holds(e.condition, s, env):
                return self.outcomes(e.effect, s, env)
            return [(1.0, frozenset(), frozenset(), 0.0)]
        if isinstance(e, ast.Probabilistic):
            total = sum(b.weight for b in e.branches)
            scale = 1.0 if self.ppddl else 1.0 / total
            out = []
            for b in e.branches:
                out += [(p * b.weight * scale, a, d, r) for p, a, d, r in self.outcomes(b.effect, s, env)]
            if self.ppddl and total < 1 - 1e-9:
                out.append((1 - total, frozenset(), frozenset(), 0.0))
            return out
        raise TypeError(e)


def _names(atoms) -> frozenset:
    return frozenset("(" + " ".join(a) + ")" for a in atoms)


def _atoms(model, task, state) -> set:
    static = set(task.static_atoms)
    fluent = {tuple(n[1:-1].split()) for n in model.atoms_of(state)}
    return fluent | static


def compare_with_interpreter(domain, problem, seed=0):
    task = ground(domain, problem)
    model = compile_model(task)
    interp = Interp(task)
    schemas = {a.name: a for a in domain.actions}
    rng = np.random.default_rng(seed)
    checked = 0
    for s in reachable_states(model, rng, limit=30):
        atoms = _atoms(model, task, s)
        if problem is not None and problem.goal is not None:
            assert model.is_terminal(s[None, :])[0] == interp.holds(problem.goal, atoms, {})
        app = model.applicable(s[None, :])[0]
        for a in range(model.num_actions):
            schema = schemas[model.schema_names[model.action_schema[a]]]
            env = {p.name: o for p, o in zip(schema.parameters, model.action_args[a], strict=True)}
            ok = interp.holds(schema.precondition, atoms, env)
            assert app[a] == ok, model.action_names[a]
            if not ok:
                continue
            expect = defaultdict(float)
            for p, adds, dels, r in interp.outcomes(schema.effect, atoms, env):
                nxt = (atoms - dels) | adds
                if problem is not None and problem.goal is not None and interp.holds(problem.goal, nxt, {}):
                    r += task.goal_reward
                expect[(_names(nxt), round(r, 9))] += p
            nxt, probs, rew = model.successors(s[None, :], a)
            got = defaultdict(float)
            for k in range(nxt.shape[1]):
                if probs[0, k] > 0:
                    got[(_names(_atoms(model, task, nxt[0, k])), round(float(rew[0, k]), 9))] += probs[0, k]
            keys = set(expect) | set(got)
            assert all(abs(expect.get(k, 0) - got.get(k, 0)) < 1e-9 for k in keys), model.action_names[a]
            checked += 1
    return checked


@pytest.mark.parametrize("seed", range(40))
def test_random_domains_match_interpreter(seed):
    rd = RandomDomain(seed)
    domain, problem = parse_pair(rd.domain_text(), rd.problem_text())
    compare_with_interpreter(domain, problem, seed)


_FILES = [p for p in reference_pairs() + example_pairs() if "rectangle" not in p[0]]


@pytest.mark.parametrize("pair", _FILES, ids=lambda p: (p[1] or p[0]).split("/")[-1])
def test_files_match_interpreter(pair):
    domain, problem, _ = load(*pair)
    assert compare_with_interpreter(domain, problem) > 0


def _collect_vars(node, used: set) -> None:
    if isinstance(node, ast.Var):
        used.add(node.name)
    elif isinstance(node, tuple):
        for x in node:
            _collect_vars(x, used)
    elif hasattr(node, "__slots__"):
        for f in node.__slots__:
            if f != "span":
                _collect_vars(getattr(node, f), used)


def _interpret_observations(interp, domain, atoms, schema_name):
    """The language's generative semantics, read literally off the AST: every grounding
    of every rule whose context matches and whose condition holds samples one branch;
    the branches merge (a true report wins); obs-nothing is dropped next to a positive
    observable. Returns {frozenset(assignment items): p}."""
    dist = {frozenset(): 1.0}
    for rule in domain.observations:
        if rule.last_action is not None and rule.last_action != schema_name:
            continue
        used: set = set()
        _collect_vars(rule.condition, used)
        _collect_vars(rule.distribution, used)
        seen = set()
        for env in interp.bindings(rule.parameters):
            key = tuple(env[p.name] for p in rule.parameters if p.name in used)
            if key in seen:
                continue
            seen.add(key)
            if not interp.holds(rule.condition, atoms, env):
                continue
            branches = interp.outcomes(rule.distribution, atoms, env)
            nxt = {}
            for assign, p in dist.items():
                for q, true, false, _ in branches:
                    cur = dict(assign)
                    for a in false:
                        cur.setdefault(a, False)
                    for a in true:
                        cur[a] = True  # a true report wins
                    k = frozenset(cur.items())
                    nxt[k] = nxt.get(k, 0.0) + p * q
            dist = nxt
    out = {}
    for assign, p in dist.items():
        d = dict(assign)
        nothing = [a for a in d if a[0] in ("obs-nothing", "obs_nothing") and len(a) == 1]
        if any(d[a] for a in nothing) and any(v for a, v in d.items() if a not in nothing):
            for a in nothing:
                del d[a]
        k = frozenset(("(" + " ".join(a) + ")", v) for a, v in d.items())
        out[k] = out.get(k, 0.0) + p
    return out


def compare_observations(domain, problem, seed=0):
    from popddl.model.protocol import INIT

    task = ground(domain, problem)
    model = compile_model(task)
    interp = Interp(task)
    rng = np.random.default_rng(seed)
    checked = 0
    for s in reachable_states(model, rng, limit=25):
        atoms = _atoms(model, task, s)
        for a in [INIT, *range(model.num_actions)]:
            schema = "init" if a == INIT else model.schema_names[model.action_schema[a]]
            expect = _interpret_observations(interp, domain, atoms, schema)
            if a == INIT:
                expect = _interpret_observations(interp, domain, atoms, "init")
            ids, probs = model.observation_distribution(s, a)
            got = {}
            for i, p in zip(ids.tolist(), probs.tolist(), strict=True):
                k = frozenset(model.observation_assignment(i).items())
                got[k] = got.get(k, 0.0) + p
            keys = set(expect) | set(got)
            assert all(abs(expect.get(k, 0) - got.get(k, 0)) < 1e-9 for k in keys), (model.action_name(a), expect, got)
            checked += 1
    return checked


@pytest.mark.parametrize("seed", range(40))
def test_random_domains_observations_match_interpreter(seed):
    rd = RandomDomain(seed)
    domain, problem = parse_pair(rd.domain_text(), rd.problem_text())
    assert compare_observations(domain, problem, seed) > 0


@pytest.mark.parametrize("pair", [p for p in _FILES if "examples" in p[0]], ids=lambda p: (p[1] or p[0]).split("/")[-1])
def test_example_observations_match_interpreter(pair):
    domain, problem, _ = load(*pair)
    assert compare_observations(domain, problem) > 0
