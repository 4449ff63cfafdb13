"""Hypothesis strategies for PO-PDDL ASTs that the writer must round-trip exactly.

Shared by the round-trip test and ``benchmarks/fuzz_lang.py``. Trees carry no spans (the
parser adds them; they do not take part in equality).
"""

from __future__ import annotations

from hypothesis import strategies as st

from popddl.lang import ast
from popddl.lang.writer import RESERVED

KEYWORDS = RESERVED | {"define", "domain", "problem", "maximize", "minimize", "init"}

names = st.from_regex(r"[a-z][a-z0-9_\-]{0,6}", fullmatch=True).filter(
    lambda s: s not in KEYWORDS
)
numbers = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(-1000, 1000).map(float),
    st.sampled_from([0.5, 0.25, 1 / 3, 0.636364, 1e-3, 0.0, 1.0]),
)
terms = st.one_of(names.map(ast.Var), names.map(ast.Name))
typed_vars = st.lists(
    st.builds(ast.TypedVar, names, st.one_of(st.just("object"), names)), max_size=3
).map(tuple)
atoms = st.builds(ast.Atom, names, st.lists(terms, max_size=3).map(tuple))
literals = st.one_of(atoms, atoms.map(ast.Not))


def _conditions(children):
    small = st.lists(children, max_size=3).map(tuple)
    return st.one_of(
        small.map(ast.And),
        small.map(ast.Or),
        children.map(ast.Not),
        st.builds(ast.Imply, children, children),
        st.builds(ast.Forall, typed_vars, children),
        st.builds(ast.Exists, typed_vars, children),
    )


conditions = st.recursive(
    st.one_of(atoms, st.builds(ast.Equals, terms, terms)), _conditions, max_leaves=8
)
rewards = st.builds(
    ast.RewardEffect,
    st.sampled_from(["increase", "decrease", "assign"]),
    st.sampled_from(["total-reward", "reward"]),
    numbers,
)


def _branches(children):
    return st.lists(st.builds(ast.Branch, numbers, children), max_size=3).map(tuple)


def _effects(children):
    return st.one_of(
        st.lists(children, max_size=3).map(tuple).map(ast.AndEffect),
        st.builds(ast.When, conditions, children),
        st.builds(ast.ForallEffect, typed_vars, children),
        _branches(children).map(ast.Probabilistic),
    )


effects = st.recursive(st.one_of(literals, rewards), _effects, max_leaves=8)
distributions = st.recursive(
    literals,
    lambda c: st.one_of(
        st.lists(c, max_size=3).map(tuple).map(ast.AndEffect),
        _branches(c).map(ast.Probabilistic),
    ),
    max_leaves=6,
)
decls = st.builds(ast.PredicateDecl, names, typed_vars)
actions = st.builds(
    ast.Action, names, typed_vars, st.none() | conditions, st.none() | effects
)
rules = st.builds(
    ast.ObservationRule,
    names,
    st.none() | st.just("init") | names,
    typed_vars,
    st.none() | conditions,
    st.none() | distributions,
)
small = lambda s, n=3: st.lists(s, max_size=n).map(tuple)  # noqa: E731

domains = st.builds(
    ast.Domain,
    names,
    requirements=small(names.map(lambda n: ":" + n)),
    types=small(st.builds(ast.TypeDecl, names, st.one_of(st.just("object"), names))),
    constants=small(st.builds(ast.ObjectDecl, names, st.one_of(st.just("object"), names))),
    predicates=small(decls),
    observables=small(decls),
    functions=small(st.builds(ast.PredicateDecl, names)),
    actions=small(actions),
    observations=small(rules),
    dialect=st.sampled_from(["po-pddl", "ppddl"]),
)

ground_atoms = st.builds(ast.Atom, names, st.lists(names.map(ast.Name), max_size=3).map(tuple))
ground_literals = st.one_of(ground_atoms, ground_atoms.map(ast.Not))
# `(= (f) v)` stands only at the top level of :init (the grammar's rule).
init_items = st.one_of(
    st.builds(ast.FunctionInit, names, numbers),
    st.recursive(
        ground_literals,
        lambda c: st.one_of(
            st.lists(c, max_size=3).map(tuple).map(ast.AndEffect),
            _branches(c).map(ast.Probabilistic),
        ),
        max_leaves=6,
    ),
)
belief_entries = st.one_of(
    st.builds(ast.BeliefFact, ground_literals),
    st.builds(ast.BeliefProb, ground_atoms, numbers),
    st.builds(ast.BeliefJoint, numbers, small(ground_literals)),
    st.builds(ast.BeliefOneOf, small(small(ground_literals))),
)
problems = st.builds(
    ast.Problem,
    names,
    names,
    requirements=small(names.map(lambda n: ":" + n)),
    objects=small(st.builds(ast.ObjectDecl, names, st.one_of(st.just("object"), names))),
    init=st.none() | small(init_items, 4),
    init_belief=st.none() | small(belief_entries, 4),
    goal=st.none() | conditions,
    goal_reward=st.none() | numbers,
    metric=st.none() | st.builds(ast.Metric, st.sampled_from(["maximize", "minimize"]), names),
    dialect=st.sampled_from(["po-pddl", "ppddl"]),
)
