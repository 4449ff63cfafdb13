"""The PO-PDDL abstract syntax tree.

Nodes are frozen, slotted dataclasses that hold tuples, so two trees compare by value
(the writer round-trip test relies on it). Source positions ride along in ``span`` but are
excluded from equality and hashing: ``parse(write(tree)) == tree`` although every position
differs. The tree knows nothing about grounding or validity; the checker is a separate pass
so that a learner can build partial models.

Names (predicates, types, objects, variables) are stored lower-case, because PDDL is
case-insensitive; variables are stored without their leading ``?``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Union

# ---------------------------------------------------------------------------------------
# Positions


@dataclass(frozen=True, slots=True)
class Span:
    """Where a node was read: 1-based line and column of its first and last character."""

    file: str
    line: int
    column: int
    end_line: int
    end_column: int


# ---------------------------------------------------------------------------------------
# Terms and typed parameters


@dataclass(frozen=True, slots=True)
class Var:
    """A variable such as ``?x`` (stored as ``x``)."""

    name: str
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Name:
    """An object or constant name used as a term."""

    name: str
    span: Span | None = field(default=None, compare=False, repr=False)


Term = Union[Var, Name]


@dataclass(frozen=True, slots=True)
class TypedVar:
    """A parameter ``?name - type``; an untyped parameter has type ``object``."""

    name: str
    type: str = "object"
    span: Span | None = field(default=None, compare=False, repr=False)


# ---------------------------------------------------------------------------------------
# Conditions (preconditions, observation conditions, goals, ``when`` guards)


@dataclass(frozen=True, slots=True)
class Atom:
    """``(predicate t1 ... tn)``. Also used for observables in observation distributions."""

    predicate: str
    args: tuple[Term, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Equals:
    left: Term
    right: Term
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Not:
    """Negation. In effects and distributions its argument must be an ``Atom``."""

    arg: Condition
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class And:
    """Conjunction; ``(and)`` is true."""

    args: tuple[Condition, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Or:
    """Disjunction; ``(or)`` is false."""

    args: tuple[Condition, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Imply:
    antecedent: Condition
    consequent: Condition
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Forall:
    """``(forall (params) body)`` in a condition; ``all`` is read as an alias."""

    params: tuple[TypedVar, ...]
    body: Condition
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Exists:
    params: tuple[TypedVar, ...]
    body: Condition
    span: Span | None = field(default=None, compare=False, repr=False)


Condition = Union[Atom, Equals, Not, And, Or, Imply, Forall, Exists]

# ---------------------------------------------------------------------------------------
# Effects and observation distributions
#
# An effect is a literal (``Atom`` or ``Not(Atom)``), ``AndEffect``, ``When``, ``ForallEffect``,
# ``Probabilistic`` or ``RewardEffect``. An observation distribution uses the same classes
# over observables (literals, ``AndEffect``, ``Probabilistic``).


@dataclass(frozen=True, slots=True)
class AndEffect:
    """Simultaneous effects; ``(and)`` is the explicit no-op."""

    effects: tuple[Effect, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class When:
    """Conditional effect; the guard is evaluated in the pre-state."""

    condition: Condition
    effect: Effect
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class ForallEffect:
    params: tuple[TypedVar, ...]
    effect: Effect
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Branch:
    """One weighted branch of a ``probabilistic`` effect or distribution."""

    weight: float
    effect: Effect
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Probabilistic:
    """``(probabilistic w1 e1 w2 e2 ...)``.

    PO-PDDL normalizes the weights (no residual branch); PPDDL gives the residual
    probability ``1 - sum(w)`` to "no change". The AST keeps the weights as written.
    """

    branches: tuple[Branch, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


RewardOp = Literal["increase", "decrease", "assign"]


@dataclass(frozen=True, slots=True)
class RewardEffect:
    """``(increase (total-reward) 10)``: the immediate reward of the transition.

    ``fluent`` is ``total-reward`` (PO-PDDL) or ``reward`` (PPDDL).
    """

    op: RewardOp
    fluent: str
    amount: float
    span: Span | None = field(default=None, compare=False, repr=False)


Literal_ = Union[Atom, Not]
Effect = Union[Atom, Not, AndEffect, When, ForallEffect, Probabilistic, RewardEffect]

# ---------------------------------------------------------------------------------------
# Domain


@dataclass(frozen=True, slots=True)
class TypeDecl:
    """``name - parent``; a type declared without a parent has parent ``object``."""

    name: str
    parent: str = "object"
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class ObjectDecl:
    """An object (problem) or constant (domain) with its type."""

    name: str
    type: str = "object"
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class PredicateDecl:
    """A predicate, observable or function schema."""

    name: str
    params: tuple[TypedVar, ...] = ()
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Action:
    """A stochastic operator. ``precondition`` is None when omitted or written ``()``."""

    name: str
    parameters: tuple[TypedVar, ...] = ()
    precondition: Condition | None = None
    effect: Effect | None = None
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class ObservationRule:
    """``(:observation NAME [:last-action A|init] :parameters ... :condition ... :distribution ...)``.

    ``last_action`` is None (any action), ``"init"`` (only the initial observation) or an
    action name. ``condition`` is evaluated in the successor state.
    """

    name: str
    last_action: str | None = None
    parameters: tuple[TypedVar, ...] = ()
    condition: Condition | None = None
    distribution: Effect | None = None
    span: Span | None = field(default=None, compare=False, repr=False)


Dialect = Literal["po-pddl", "ppddl"]


@dataclass(frozen=True, slots=True)
class Domain:
    name: str
    requirements: tuple[str, ...] = ()
    types: tuple[TypeDecl, ...] = ()
    constants: tuple[ObjectDecl, ...] = ()
    predicates: tuple[PredicateDecl, ...] = ()
    observables: tuple[PredicateDecl, ...] = ()
    functions: tuple[PredicateDecl, ...] = ()
    actions: tuple[Action, ...] = ()
    observations: tuple[ObservationRule, ...] = ()
    dialect: Dialect = "po-pddl"
    span: Span | None = field(default=None, compare=False, repr=False)


# ---------------------------------------------------------------------------------------
# Problem


@dataclass(frozen=True, slots=True)
class FunctionInit:
    """``(= (total-reward) 0)`` in ``:init``."""

    fluent: str
    value: float
    span: Span | None = field(default=None, compare=False, repr=False)


# ``:init`` holds the true simulator state: atoms, plus (PPDDL) probabilistic entries.
InitItem = Union[Atom, Not, Probabilistic, AndEffect, FunctionInit]


@dataclass(frozen=True, slots=True)
class BeliefFact:
    """A certain fact in ``:init-belief``: an atom or a negated atom."""

    literal: Literal_
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class BeliefProb:
    """``(prob ATOM p)``: an independent Bernoulli factor."""

    atom: Atom
    probability: float
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class BeliefJoint:
    """``(joint p (and l1 ... ln))``: one row of a mutually exclusive factor.

    Consecutive ``joint`` entries over the same set of atoms form one factor.
    """

    probability: float
    literals: tuple[Literal_, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class BeliefOneOf:
    """``(oneof (and ...) (and ...) ...)``: a uniform factor over the alternatives."""

    alternatives: tuple[tuple[Literal_, ...], ...]
    span: Span | None = field(default=None, compare=False, repr=False)


BeliefEntry = Union[BeliefFact, BeliefProb, BeliefJoint, BeliefOneOf]


@dataclass(frozen=True, slots=True)
class Metric:
    direction: Literal["maximize", "minimize"]
    fluent: str = "total-reward"
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class Problem:
    """A problem. ``init``/``init_belief`` are None when the section is absent."""

    name: str
    domain_name: str
    requirements: tuple[str, ...] = ()
    objects: tuple[ObjectDecl, ...] = ()
    init: tuple[InitItem, ...] | None = None
    init_belief: tuple[BeliefEntry, ...] | None = None
    goal: Condition | None = None
    goal_reward: float | None = None
    metric: Metric | None = None
    dialect: Dialect = "po-pddl"
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class PddlFile:
    """Everything one file defines, in order (a file may hold a domain and a problem)."""

    definitions: tuple[Union[Domain, Problem], ...]
    path: str = field(default="<string>", compare=False)
    # Warnings the parser raised while reading (e.g. a bare atom written without
    # parentheses); ``popddl.diagnostics.Diagnostic`` objects. Not part of equality.
    diagnostics: tuple = field(default=(), compare=False, repr=False)

    @property
    def domains(self) -> tuple[Domain, ...]:
        return tuple(d for d in self.definitions if isinstance(d, Domain))

    @property
    def problems(self) -> tuple[Problem, ...]:
        return tuple(d for d in self.definitions if isinstance(d, Problem))


__all__ = [
    "Action",
    "And",
    "AndEffect",
    "Atom",
    "BeliefEntry",
    "BeliefFact",
    "BeliefJoint",
    "BeliefOneOf",
    "BeliefProb",
    "Branch",
    "Condition",
    "Dialect",
    "Domain",
    "Effect",
    "Equals",
    "Exists",
    "Forall",
    "ForallEffect",
    "FunctionInit",
    "Imply",
    "InitItem",
    "Literal_",
    "Metric",
    "Name",
    "Not",
    "ObjectDecl",
    "ObservationRule",
    "Or",
    "PddlFile",
    "PredicateDecl",
    "Probabilistic",
    "Problem",
    "RewardEffect",
    "Span",
    "Term",
    "TypeDecl",
    "TypedVar",
    "Var",
    "When",
]
