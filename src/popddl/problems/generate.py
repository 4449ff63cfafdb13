"""PO-PDDL problem generation (paper, section 5.1).

From a domain, an initial scene observation, a goal condition and the learner's empirical
prior, build the problem whose initial belief the planner starts from:

* **Fully observable facts** (seen 1 in the scene) become certain ``:init-belief`` facts;
  facts seen 0, and facts the scene does not mention, are false (closed world).
* **Hidden facts** (seen ``null``) are grouped by structural constraints. A group's feasible
  assignments are enumerated and its belief is
  ``b0 = lambda * b_emp + (1 - lambda) * b_uni`` (lambda = 0.5 by default), written as
  consecutive ``(joint p (and ...))`` rows (one factor) or, for a lone fact, ``(prob atom p)``.
  Groups come from the scene's explicit ``constraints`` when given; otherwise unknown facts
  that share a predicate and every argument but the last (``in(blue_block, ?drawer)``) form
  a location group: exactly one of them is true, plus "none of them" if some demonstration
  started with none true. Every other hidden fact is an independent factor.
* **The goal** is not the problem's ``:goal``. The robot tasks end when the agent reports
  completion, so generation adds an ordinary action ``report_completion`` whose effect is
  ``(completion_reported)`` plus ``(when G (increase (total-reward) 500))`` and
  ``(when (not G) (decrease (total-reward) 100))``, and the problem's goal is
  ``(completion_reported)``. Planner, belief and language need no special case: the report
  is one more action whose reward depends on the state, and the episode ends after it.
  Objects the goal names become constants of the task domain (``<domain>-task``) so the
  action can mention them; the task domain and the problem are written to one file.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.lang import ast
from popddl.problems.goal import atoms_of, names_of, parse_goal
from popddl.problems.prior import EmpiricalPrior
from popddl.problems.scene import Scene, fact_key

Fact = tuple[str, tuple[str, ...]]

REPORT_ACTION = "report_completion"
REPORTED = "completion_reported"
DEFAULT_LAMBDA = 0.5
SUCCESS_REWARD = 500.0
FALSE_REPORT_REWARD = -100.0


@dataclass(frozen=True)
class HiddenFactor:
    """One factor of b0: a group of hidden facts and its distribution over assignments."""

    facts: tuple[Fact, ...]
    kind: str  # "exactly_one", "at_most_one" or "independent"
    assignments: np.ndarray  # bool (m, len(facts)): the feasible assignments
    empirical: np.ndarray  # float (m,)
    uniform: np.ndarray  # float (m,)
    belief: np.ndarray  # float (m,): lambda * empirical + (1 - lambda) * uniform
    evidence: str  # "initial_states", "marginals" or "none"


@dataclass(frozen=True)
class GeneratedProblem:
    domain: ast.Domain  # the task domain: input domain + report action (+ goal constants)
    problem: ast.Problem
    goal: ast.Condition  # the task's goal condition G
    factors: tuple[HiddenFactor, ...]
    certain: tuple[Fact, ...]
    warnings: tuple[Diagnostic, ...] = field(default=())

    def text(self) -> str:
        """The task domain and the problem as one PO-PDDL file (through ``popddl.lang``)."""
        from popddl.lang.writer import write  # the shared writer; parse(write(x)) == x

        return write(ast.PddlFile((self.domain, self.problem)))


def _err(
    message: str, source: str, breadcrumb=(), expected=None, found=None, code="R013"
) -> PopddlError:
    return PopddlError(
        Diagnostic(
            "error",
            code,
            message,
            file=source,
            breadcrumb=breadcrumb,
            expected=expected,
            found=found,
        )
    )


def _type_ancestors(domain: ast.Domain) -> dict[str, set[str]]:
    parent = {t.name: t.parent for t in domain.types}
    out: dict[str, set[str]] = {}
    for name in [*parent, "object"]:
        seen = {name, "object"}
        cur = name
        while cur in parent and parent[cur] not in seen:
            cur = parent[cur]
            seen.add(cur)
        out[name] = seen
    return out


def _validate_fact(fact: Fact, domain: ast.Domain, types: dict[str, str], ancestors, source, where):
    """Return None if the fact fits the domain's predicate signature, else a message."""
    sig = {p.name: p for p in domain.predicates}
    pred, args = fact
    decl = sig.get(pred)
    if decl is None:
        return f"predicate '{pred}' is not declared by the domain"
    if len(decl.params) != len(args):
        return f"'{pred}' takes {len(decl.params)} argument(s), the fact gives {len(args)}"
    for arg, param in zip(args, decl.params, strict=False):
        typ = types.get(arg)
        if typ is None:
            return f"unknown object '{arg}'"
        if param.type not in ancestors.get(typ, {typ, "object"}):
            return f"object '{arg}' is a {typ}, '{pred}' expects a {param.type} there"
    return None


def _infer_groups(
    scene: Scene, hidden: list[Fact], prior: EmpiricalPrior, seen_nowhere: set[str] = frozenset()
):
    groups: list[tuple[str, tuple[Fact, ...]]] = []
    taken: set[Fact] = set()
    for c in scene.constraints:
        for f in c.facts:
            if f not in hidden:
                raise _err(
                    "a constraint member is not a hidden fact of the scene",
                    scene.source,
                    ("constraints", fact_key(*f)),
                    expected="a fact whose visual_state value is null",
                    found=repr(scene.facts.get(f, "absent")),
                )
            if f in taken:
                raise _err(
                    "a fact is in two constraints", scene.source, ("constraints", fact_key(*f))
                )
            taken.add(f)
        groups.append((c.kind, c.facts))
    slots: dict[tuple[str, tuple[str, ...]], list[Fact]] = {}
    for f in hidden:
        if f in taken:
            continue
        if len(f[1]) >= 2:
            slots.setdefault((f[0], f[1][:-1]), []).append(f)
        else:
            slots.setdefault((f[0], f[1] + ("#",)), []).append(f)
    for (pred, prefix), members in slots.items():
        slot_known_true = any(
            v == 1 and g[0] == pred and g[1][:-1] == prefix for g, v in scene.facts.items()
        )
        if len(members) >= 2 and not slot_known_true:
            # A location group: the object is in exactly one of the places, unless some
            # demonstration began with it in none of them.
            # An object the scene shows nowhere else is hidden in exactly one of the places.
            none_seen = prefix[0] not in seen_nowhere and any(
                all(s.get(m) == 0 for m in members) for s in prior.initial_states
            )
            groups.append(("at_most_one" if none_seen else "exactly_one", tuple(members)))
        else:
            groups.extend(("independent", (m,)) for m in members)
    return groups


def _assignments(kind: str, n: int) -> np.ndarray:
    if kind == "independent":
        return np.array(list(itertools.product([True, False], repeat=n)), dtype=bool)
    rows = np.eye(n, dtype=bool)
    if kind == "at_most_one":
        rows = np.vstack([rows, np.zeros((1, n), dtype=bool)])
    return rows


def _empirical(facts: tuple[Fact, ...], assignments: np.ndarray, prior: EmpiricalPrior):
    counts = np.zeros(len(assignments))
    for state in prior.initial_states:
        values = [state.get(f) for f in facts]
        if any(v is None for v in values):
            continue  # this demonstration does not know the whole group
        row = np.array(values, dtype=bool)
        match = np.flatnonzero((assignments == row).all(axis=1))
        if match.size:  # infeasible assignments carry no evidence about feasible ones
            counts[match[0]] += 1
    if counts.sum() > 0:
        return counts / counts.sum(), "initial_states"
    if all(f in prior.marginals for f in facts):
        p = np.array([prior.marginals[f] for f in facts])
        if assignments.shape[0] == 2 and len(facts) == 1:
            weights = np.array([p[0], 1 - p[0]])
        elif len(facts) > 1:
            weights = np.array(
                [p[row].sum() if row.any() else max(0.0, 1 - p.sum()) for row in assignments]
            )
        else:
            weights = np.prod(np.where(assignments, p, 1 - p), axis=1)
        if weights.sum() > 0:
            return weights / weights.sum(), "marginals"
    m = len(assignments)
    return np.full(m, 1.0 / m), "none"


def generate_problem(
    domain: ast.Domain,
    scene: Scene,
    goal: ast.Condition | str,
    prior: EmpiricalPrior | None = None,
    *,
    lam: float = DEFAULT_LAMBDA,
    name: str = "task",
    success_reward: float = SUCCESS_REWARD,
    false_report_reward: float = FALSE_REPORT_REWARD,
    partially_observable: Iterable[str] | None = None,
) -> GeneratedProblem:
    """Build the task domain and problem; raises :class:`PopddlError` on bad input.

    ``partially_observable`` names the predicates whose scene values are not trusted
    (default: every predicate ``p`` for which the domain declares an observable ``obs_p``,
    the learner's naming). Their facts are hidden whatever the scene says, except location
    facts about an object the scene shows somewhere for certain.
    """
    if not 0.0 <= lam <= 1.0:
        raise _err(
            "lambda must lie in [0, 1]", "<options>", expected="0 <= lambda <= 1", found=str(lam)
        )
    prior = prior or EmpiricalPrior.empty()
    if isinstance(goal, str):
        goal = parse_goal(goal)
    source = scene.source
    declared_types = {t.name for t in domain.types} | {"object"}
    constants = {c.name: c.type for c in domain.constants}
    types = dict(constants)
    for obj, cat in scene.objects.items():
        if cat not in declared_types:
            raise _err(
                f"object '{obj}' has category '{cat}', which the domain does not declare",
                source,
                ("objects", obj),
                expected="one of " + ", ".join(sorted(declared_types)),
                found=cat,
            )
        if obj in constants and constants[obj] != cat:
            raise _err(
                f"object '{obj}' is a domain constant of type {constants[obj]}",
                source,
                ("objects", obj),
                found=cat,
            )
        types[obj] = cat
    ancestors = _type_ancestors(domain)
    if partially_observable is None and prior.hidden_predicates is not None:
        partially_observable = prior.hidden_predicates
    if partially_observable is None:
        observed = {o.name for o in domain.observables}
        partially_observable = {p.name for p in domain.predicates if f"obs_{p.name}" in observed}
    partial = set(partially_observable)
    # Objects the scene shows somewhere for certain (held, on a drawer, in front of one)
    # are not hidden inside anything.
    placed = {
        f[1][0]
        for f, v in scene.facts.items()
        if v == 1
        and f[0] not in partial
        and f[1]
        and f[1][0] in scene.objects
        and f[0] in {p.name for p in domain.predicates}
    }
    warnings: list[Diagnostic] = []
    certain: list[Fact] = []
    hidden: list[Fact] = []
    for fact, value in scene.facts.items():
        problem = _validate_fact(fact, domain, types, ancestors, source, fact)
        if problem is not None:
            # The scene may report facts the (learned) domain has no predicate for; they
            # cannot be planned with, so they are dropped, loudly.
            warnings.append(
                Diagnostic(
                    "warning",
                    "R014",
                    f"scene fact ignored: {problem}",
                    file=source,
                    breadcrumb=("visual_state", fact_key(*fact)),
                )
            )
            continue
        if fact[0] in partial:
            # A passive glance at a partially observable fact is evidence for the
            # initial observation, not a certainty.
            if len(fact[1]) >= 2 and fact[1][0] in placed:
                continue  # e.g. a block seen on a drawer top is in no drawer
            hidden.append(fact)
        elif value == 1:
            certain.append(fact)
        elif value is None:
            hidden.append(fact)

    # The goal must speak the domain's vocabulary about the scene's objects.
    sig = {p.name: len(p.params) for p in domain.predicates}
    for atom in atoms_of(goal):
        if atom.predicate not in sig:
            raise _err(
                f"the goal uses predicate '{atom.predicate}', which the domain does not declare",
                "<goal>",
                ("goal",),
                expected="one of " + ", ".join(sorted(sig)),
                found=atom.predicate,
            )
        if sig[atom.predicate] != len(atom.args):
            raise _err(
                f"'{atom.predicate}' takes {sig[atom.predicate]} argument(s)",
                "<goal>",
                ("goal",),
                found=str(len(atom.args)),
            )
    for obj in names_of(goal):
        if obj not in types:
            raise _err(
                f"the goal names unknown object '{obj}'",
                "<goal>",
                ("goal",),
                expected="one of " + ", ".join(sorted(types)),
                found=obj,
            )
    for clash in (REPORT_ACTION, REPORTED):
        if clash in sig or any(a.name == clash for a in domain.actions):
            raise _err(
                f"the domain already defines '{clash}', which problem generation adds",
                "<domain>",
                found=clash,
            )

    factors = []
    # Objects whose fully observable whereabouts the scene reports, all false: seen nowhere.
    about = {}
    for f, v in scene.facts.items():
        if f[0] not in partial and f[1] and f[1][0] in scene.objects and v is not None:
            about[f[1][0]] = about.get(f[1][0], False) or v == 1
    seen_nowhere = {o for o, anywhere in about.items() if not anywhere}
    for kind, facts in _infer_groups(scene, hidden, prior, seen_nowhere):
        rows = _assignments(kind, len(facts))
        emp, evidence = _empirical(facts, rows, prior)
        uni = np.full(len(rows), 1.0 / len(rows))
        factors.append(
            HiddenFactor(facts, kind, rows, emp, uni, lam * emp + (1 - lam) * uni, evidence)
        )

    def atom(f: Fact) -> ast.Atom:
        return ast.Atom(f[0], tuple(ast.Name(a) for a in f[1]))

    entries: list[ast.BeliefEntry] = [ast.BeliefFact(atom(f)) for f in sorted(certain)]
    for factor in factors:
        if len(factor.facts) == 1 and factor.kind == "independent":
            entries.append(ast.BeliefProb(atom(factor.facts[0]), round(float(factor.belief[0]), 6)))
            continue
        for row, p in zip(factor.assignments, factor.belief, strict=False):
            if p <= 0:
                continue
            lits = tuple(
                atom(f) if v else ast.Not(atom(f)) for f, v in zip(factor.facts, row, strict=False)
            )
            entries.append(ast.BeliefJoint(round(float(p), 6), lits))

    goal_constants = sorted(n for n in names_of(goal) if n not in constants)
    reported = ast.Atom(REPORTED)
    report = ast.Action(
        REPORT_ACTION,
        (),
        ast.Not(reported),
        ast.AndEffect(
            (
                reported,
                ast.When(goal, ast.RewardEffect("increase", "total-reward", float(success_reward))),
                ast.When(
                    ast.Not(goal),
                    ast.RewardEffect("decrease", "total-reward", float(-false_report_reward)),
                ),
            )
        ),
    )
    reqs = tuple(domain.requirements) + tuple(
        r
        for r in (":conditional-effects", ":negative-preconditions")
        if r not in domain.requirements
    )
    functions = domain.functions
    if not any(f.name == "total-reward" for f in functions):
        functions = (*functions, ast.PredicateDecl("total-reward"))
    task_domain = replace(
        domain,
        name=f"{domain.name}-task",
        requirements=reqs,
        constants=(*domain.constants, *(ast.ObjectDecl(n, types[n]) for n in goal_constants)),
        predicates=(*domain.predicates, ast.PredicateDecl(REPORTED)),
        functions=functions,
        actions=(*domain.actions, report),
        span=None,
    )
    objects = tuple(
        ast.ObjectDecl(o, t)
        for o, t in sorted(scene.objects.items())
        if o not in constants and o not in goal_constants
    )
    problem = ast.Problem(
        name=name,
        domain_name=task_domain.name,
        objects=objects,
        init=None,
        init_belief=tuple(entries),
        goal=reported,
        metric=ast.Metric("maximize", "total-reward"),
    )
    return GeneratedProblem(
        task_domain, problem, goal, tuple(factors), tuple(sorted(certain)), tuple(warnings)
    )
