"""Checker cases paired with the diagnostics they must produce (code, severity, line, column)."""

from __future__ import annotations

import pytest

from popddl.lang import ast, check, parse_text

BASE = """(define (domain d)
  (:types item box - object)
  (:constants lid - object)
  (:predicates (in ?i - item ?b - box) (open ?b - box) (flag))
  (:observables (seen ?i - item ?b - box) (beep))
  (:functions (total-reward))
{body})"""


_LAST: list[str] = [""]


def diags_of(body: str, problem: str | None = None, dialect: str = "auto"):
    text = BASE.format(body=body)
    if problem is not None:
        text += "\n" + problem
    _LAST[0] = text
    pf = parse_text(text, file="c.pddl", dialect=dialect)
    return check(pf.domains[0], pf.problems[0] if pf.problems else None)


def find(diags, code):
    return [d for d in diags if d.code == code]


def one(diags, code, severity="error"):
    found = find(diags, code)
    assert len(found) == 1, [d.format() for d in diags]
    assert found[0].severity == severity
    return found[0]


def at(d):
    return (d.line, d.column)


def points(d, snippet: str) -> bool:
    """Does the diagnostic's line:column point at ``snippet`` in the checked text?"""
    line = _LAST[0].splitlines()[d.line - 1]
    return line[d.column - 1 :].startswith(snippet)


def test_base_is_clean():
    assert diags_of("") == []


def test_undeclared_type_predicate_constant_variable():
    body = "  (:action a :parameters (?x - crate) :precondition (and (full ?x) (in ?y lid)) :effect (flag))"
    ds = diags_of(body)
    assert points(one(ds, "C001"), "?x - crate")
    assert points(one(ds, "C002"), "(full ?x)")
    assert points(one(ds, "C007"), "?y lid")
    c006 = one(ds, "C006")  # lid is an object, not a box
    assert points(c006, "lid))") and "lid" in c006.message
    assert one(ds, "C002").breadcrumb == ("domain 'd'", "action 'a'", "precondition")


def test_arity_mismatch_and_unused_parameter():
    body = "  (:action a :parameters (?b - box ?i - item) :precondition (open ?b ?b) :effect (flag))"
    ds = diags_of(body)
    assert "takes 1 argument(s), given 2" in one(ds, "C005").message
    unused = one(ds, "C008", "warning")
    assert "?i" in unused.message and points(unused, "?i - item")


def test_broader_variable_type_is_a_warning():
    body = "  (:action a :parameters (?x) :precondition (open ?x) :effect (flag))"
    d = one(diags_of(body), "C016", "warning")
    assert "broader" in d.message


def test_observable_in_condition_and_predicate_in_distribution():
    body = """  (:action a :parameters () :precondition (beep) :effect (flag))
  (:observation r :parameters () :condition (flag) :distribution (flag))"""
    ds = diags_of(body)
    assert points(one(ds, "C012"), "(beep)")
    assert points(one(ds, "C013"), "(flag))")


def test_undeclared_observable_and_last_action():
    body = "  (:observation r :last-action jump :parameters () :distribution (bop))"
    ds = diags_of(body)
    assert one(ds, "C003").found == "'bop'"
    assert one(ds, "C018").breadcrumb[-1] == "last-action"


def test_when_in_distribution_is_not_allowed():
    body = "  (:observation r :parameters () :distribution (when (flag) (beep)))"
    assert "distribution" in one(diags_of(body), "C014").message


def test_po_pddl_weights():
    body = """  (:action a :parameters () :effect (probabilistic 0.3 (flag) 0.2 (and)))
  (:action b :parameters () :effect (probabilistic -0.5 (flag) 1.5 (and)))
  (:action c :parameters () :effect (probabilistic 0 (flag)))
  (:action e :parameters () :effect (probabilistic 0.636364 (flag) 0.363636 (and)))"""
    ds = diags_of(body)
    sums = find(ds, "C022")
    assert [(d.severity, d.line) for d in sums] == [("warning", 7)]
    assert points(one(ds, "C024", "hint"), "(probabilistic 0.3")
    assert one(ds, "C020").line == 8
    assert one(ds, "C021", "warning").line == 8
    assert one(ds, "C023").line == 9


def test_ppddl_weights():
    body = """  (:action a :parameters () :effect (probabilistic 0.3 (flag)))
  (:action b :parameters () :effect (probabilistic 0.7 (flag) 0.6 (and)))"""
    ds = diags_of(body, dialect="ppddl")
    d = one(ds, "C022")
    assert d.line == 8 and "> 1" in d.message
    assert not find(ds, "C024")
    # (total-reward) in a PPDDL model is read but flagged as the other dialect's fluent
    assert not find(ds, "C017")


def test_other_dialect_reward_fluent_and_unknown_fluent():
    body = """  (:action a :parameters () :effect (increase (reward) 1))
  (:action b :parameters () :effect (increase (cost) 1))"""
    ds = diags_of(body, dialect="po-pddl")
    assert one(ds, "C017", "warning").line == 7
    assert one(ds, "C015").line == 8


def test_outcome_sets_atom_both_ways():
    body = """  (:action a :parameters () :effect (and (flag) (not (flag))))
  (:action b :parameters () :effect (probabilistic 0.5 (flag) 0.5 (not (flag))))
  (:action c :parameters () :effect (and (when (flag) (not (flag))) (when (not (flag)) (flag))))
  (:action e :parameters () :effect (and (not (flag)) (probabilistic 0.5 (flag) 0.5 (and))))"""
    ds = find(diags_of(body), "C040")
    assert [(d.severity, d.line) for d in ds] == [("warning", 7), ("warning", 10)]


def test_duplicates_and_type_cycle():
    text = """(define (domain d)
  (:types a - b b - a)
  (:predicates (p) (p))
  (:action x :parameters () :effect (p))
  (:action x :parameters () :effect (p)))"""
    d = parse_text(text).domains[0]
    ds = check(d)
    assert find(ds, "C011")
    assert len(find(ds, "C010")) == 2


PROBLEM = """(define (problem p) (:domain d)
  (:objects k - item b1 b2 - box)
  {sections})"""


def problem_diags(sections: str):
    return diags_of("", PROBLEM.format(sections=sections))


def test_problem_domain_mismatch():
    ds = diags_of("", "(define (problem p) (:domain other) (:init (flag)))")
    assert one(ds, "C009").found == "(:domain other)"


def test_init_checks():
    ds = problem_diags("(:init (in k b1) (in k b1) (in b1 k) (in k b3) (seen k b1) (probabilistic 0.5 (flag)))")
    assert one(ds, "C025", "warning")
    assert len(find(ds, "C006")) == 2  # (in b1 k): both arguments have the wrong type
    assert one(ds, "C004").found == "'b3'"
    assert one(ds, "C012")
    assert one(ds, "C026", "warning")


def test_belief_factors():
    ds = problem_diags("""(:init-belief
    (open b1)
    (joint 0.5 (and (in k b1) (not (in k b2))))
    (joint 0.4 (and (not (in k b1)) (in k b2)))
    (prob (in k b1) 0.5)
    (prob (open b1) 0.5)
    (prob (flag) 1.5)
    (oneof (and (open b2) (not (open b2))))
    (joint 1 (and (open b2))))""")
    c030 = one(ds, "C030")
    assert points(c030, "(joint 0.5") and "0.9" in c030.found
    first, second = find(ds, "C031")
    assert points(first, "(prob (in k b1)")  # already in the joint factor
    assert points(one(ds, "C032"), "(prob (open b1)")  # (open b1) is certain
    assert points(one(ds, "C021"), "(prob (flag) 1.5)")
    assert points(one(ds, "C035"), "(not (open b2))")
    # the (joint 1 (open b2)) factor overlaps the oneof over (open b2)
    assert points(second, "(joint 1 (and (open b2))")


def test_belief_joint_factor_sums_within_tolerance_and_scope_changes():
    ds = problem_diags("""(:init-belief
    (joint 0.5 (and (in k b1) (not (in k b2))))
    (joint 0.5004 (and (not (in k b1)) (in k b2)))
    (joint 1/3 (open b1)) (joint 1/3 (open b1)) (joint 1/3 (not (open b1))))""")
    assert not find(ds, "C030")
    assert points(one(ds, "C036", "warning"), "(joint 1/3 (open b1)) (joint 1/3 (not")


def test_goal_and_metric():
    ds = problem_diags("(:init (flag)) (:goal-reward 5) (:metric maximize (reward))")
    assert one(ds, "C028", "warning")
    assert one(ds, "C017", "warning")
    ds = problem_diags("(:goal (open ?b))")
    assert one(ds, "C007")


def test_no_initial_state_warning():
    assert one(problem_diags(""), "C029", "warning")


def test_checker_works_without_spans():
    d = ast.Domain("d", predicates=(ast.PredicateDecl("p"),),
                   actions=(ast.Action("a", effect=ast.Atom("q")),))
    [diag] = check(d)
    assert diag.code == "C002" and diag.line is None


# -- contradictory observation rules

OBS = """  (:action look :parameters (?b - box) :effect (open ?b))
  (:action wait :parameters () :effect (and))
{rules}"""


def obs_diags(rules: str):
    return find(diags_of(OBS.format(rules=rules)), "C050")


def test_complementary_conditions_are_exclusive():
    rules = """  (:observation yes :parameters (?i - item ?b - box) :condition (in ?i ?b)
    :distribution (probabilistic 0.9 (seen ?i ?b) 0.1 (not (seen ?i ?b))))
  (:observation no :parameters (?i - item ?b - box) :condition (not (in ?i ?b))
    :distribution (not (seen ?i ?b)))"""
    assert obs_diags(rules) == []


def test_overlapping_conditions_are_reported():
    rules = """  (:observation yes :parameters (?i - item ?b - box) :condition (open ?b)
    :distribution (seen ?i ?b))
  (:observation no :parameters (?i - item ?b - box) :condition (flag)
    :distribution (not (seen ?i ?b)))"""
    [d] = obs_diags(rules)
    assert d.severity == "warning" and "'yes' (reports (seen ?i ?b))" in d.message
    assert "'no' (reports (not (seen ?i ?b)))" in d.message and points(d, "(seen ?i ?b)))")


def test_last_action_contexts_separate_rules():
    rules = """  (:observation a :last-action look :parameters (?i - item ?b - box)
    :distribution (seen ?i ?b))
  (:observation b :last-action wait :parameters (?i - item ?b - box)
    :distribution (not (seen ?i ?b)))"""
    assert obs_diags(rules) == []
    # a rule without :last-action meets every context
    anyway = rules + """
  (:observation c :parameters (?i - item ?b - box) :distribution (seen ?i ?b))"""
    [d] = obs_diags(anyway)
    assert "'b' (reports (not (seen ?i ?b)))" in d.message and "'c'" in d.message


@pytest.mark.parametrize(("weights", "conflict"), [("0 1", False), ("0.01 0.99", True)])
def test_zero_weight_literals_are_never_emitted(weights, conflict):
    w_yes, w_no = weights.split()
    rules = f"""  (:observation b :parameters (?i - item ?b - box) :distribution (not (seen ?i ?b)))
  (:observation c :parameters (?i - item ?b - box)
    :distribution (probabilistic {w_yes} (seen ?i ?b) {w_no} (not (seen ?i ?b))))"""
    assert bool(obs_diags(rules)) == conflict


def test_two_groundings_of_one_rule():
    # ?j does not appear in the observable: groundings differing in ?j report the same atom
    rules = """  (:observation r :parameters (?i - item ?b - box ?j - item) :condition (in ?j ?b)
    :distribution (probabilistic 0.5 (seen ?i ?b) 0.5 (not (seen ?i ?b))))"""
    [d] = obs_diags(rules)
    assert "one grounding or two" in d.message


def test_forall_marker_pattern_is_exclusive():
    # the authors' encoding: "no marker set" (forall not) against "marker m set"
    text = """(define (domain d)
  (:types marker thing)
  (:constants m1 - marker)
  (:predicates (mark ?m - marker ?x - thing) (hot ?x - thing))
  (:observables (o ?x - thing))
  (:observation first :parameters (?x - thing)
    :condition (and (hot ?x) (forall (?m - marker ?y - thing) (not (mark ?m ?y))))
    :distribution (probabilistic 0.8 (o ?x) 0.2 (not (o ?x))))
  (:observation after :parameters (?x - thing)
    :condition (and (mark m1 ?x) (not (hot ?x)))
    :distribution (not (o ?x))))"""
    assert find(check(parse_text(text).domains[0]), "C050") == []


def test_constants_that_differ_cannot_unify():
    text = """(define (domain d)
  (:constants a b)
  (:observables (o ?x))
  (:observation ra :parameters () :distribution (o a))
  (:observation rb :parameters () :distribution (not (o b))))"""
    assert find(check(parse_text(text).domains[0]), "C050") == []


@pytest.mark.parametrize("eq", ["(= ?x a)", "(not (= ?x b))"])
def test_equality_constraints(eq):
    text = f"""(define (domain d)
  (:constants a b)
  (:observables (o ?x))
  (:observation ra :parameters (?x) :condition {eq} :distribution (o ?x))
  (:observation rb :parameters () :condition (not (= b b)) :distribution (not (o b))))"""
    assert find(check(parse_text(text).domains[0]), "C050") == []


def test_marker_hint_only_when_rules_exist():
    text = """(define (domain d) (:predicates (last-action ?x)) (:observables (o))
  (:observation r :parameters () :distribution (o)))"""
    assert find(check(parse_text(text).domains[0]), "C060")


# -- robustness: the learner builds arbitrary partial models; check must never crash

from hypothesis import HealthCheck, given, settings  # noqa: E402

from . import strategies as S  # noqa: E402


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(S.domains, S.problems)
def test_check_never_crashes_on_generated_models(domain, problem):
    for diags in (check(domain), check(domain, problem)):
        for d in diags:
            assert d.code.startswith("C") and d.severity in ("error", "warning", "hint")
            assert d.breadcrumb  # always says where in the model


def test_low_distribution_sum_warns_without_the_ppddl_hint():
    body = "  (:observation r :parameters () :distribution (probabilistic 0.5 (beep)))"
    ds = diags_of(body)
    assert one(ds, "C022", "warning") and not find(ds, "C024")


def test_one_grounding_reporting_both_values_in_one_outcome():
    # at ?x = a the single grounding emits (o a a) and (not (o a a)); C040 compares
    # atoms syntactically and does not see it, the unification does
    text = """(define (domain d)
  (:constants a)
  (:observables (o ?x ?y))
  (:observation r :parameters (?x) :distribution (and (o ?x a) (not (o ?x ?x)))))"""
    ds = check(parse_text(text).domains[0])
    assert not find(ds, "C040")
    [d] = find(ds, "C050")
    assert "'r'" in d.message


MARKERS = """(define (domain m)
  (:types marker box - object)
  (:constants did-open did-shake - marker)
  (:predicates (open ?b - box) (full ?b - box) (last-action-1 ?m - marker ?x - object))
  (:observables (seen-full ?b - box))
  (:action open :parameters (?b - box)
    :effect (and (open ?b)
                 (forall (?m - marker ?x - object) (not (last-action-1 ?m ?x)))
                 (last-action-1 did-open ?b)))
  (:action shake :parameters (?b - box)
    :effect (probabilistic
      0.5 (and (forall (?m - marker ?x - object)
                 (when (not (and (= ?m did-shake) (= ?x ?b))) (not (last-action-1 ?m ?x))))
               (last-action-1 did-shake ?b))
      0.5 (and (forall (?m - marker ?x - object) (not (last-action-1 ?m ?x)))
               (last-action-1 did-shake ?b){extra})))
  (:observation after-open :parameters (?b - box)
    :condition (and (last-action-1 did-open ?b) (full ?b)) :distribution (seen-full ?b))
  (:observation after-shake :parameters (?b - box)
    :condition (or (last-action-1 did-shake ?b)) :distribution (not (seen-full ?b)))
)"""


def test_marker_encoding_rules_for_different_actions_are_exclusive():
    # every outcome clears the markers and sets one, so after-open and after-shake never
    # hold in the same step although their conditions alone do not say so
    domain = parse_text(MARKERS.format(extra="")).domains[0]
    assert find(check(domain), "C050") == []


def test_marker_exclusivity_needs_the_invariant_in_every_outcome():
    # one outcome sets a second marker: two marker tuples can hold, the rules can meet
    broken = parse_text(MARKERS.format(extra=" (last-action-1 did-open ?b)")).domains[0]
    [d] = find(check(broken), "C050")
    assert "after-open" in d.message and "after-shake" in d.message
    # an action that leaves the markers alone breaks it too
    text = MARKERS.format(extra="").replace(
        "  (:observation after-open", "  (:action wait :parameters () :effect (and))\n  (:observation after-open")
    assert len(find(check(parse_text(text).domains[0]), "C050")) == 1
