"""C038/C039: the true state of :init must lie in the support of :init-belief."""

from popddl.lang import check, parse_text

DOMAIN = """(define (domain box)
  (:requirements :strips)
  (:predicates (at-a) (at-b) (pushed))
  (:action push :parameters () :precondition (at-a) :effect (and (not (at-a)) (at-b))))
"""


def _codes(problem: str):
    pf = parse_text(DOMAIN + problem, "box.pddl")
    return {d.code: d for d in check(pf.domains[0], pf.problems[0])}


def test_a_belief_that_leaves_out_a_fact_of_init_is_warned_and_hinted():
    diags = _codes("""(define (problem p) (:domain box)
      (:init (at-a) (pushed))
      (:init-belief (prob (pushed) 0.5))
      (:goal (at-b)))""")
    warning, hint = diags["C038"], diags["C039"]
    assert warning.severity == "warning" and "(at-a)" in warning.message
    assert warning.file == "box.pddl" and warning.line == 5
    assert hint.severity == "hint" and hint.line == 6 and "(at-a)" in hint.message


def test_a_certain_fact_or_a_zero_row_against_init_is_warned():
    certain = _codes("""(define (problem p) (:domain box)
      (:init (at-a))
      (:init-belief (at-a) (pushed))
      (:goal (at-b)))""")
    assert "(pushed)" in certain["C038"].message and "C039" not in certain
    joint = _codes("""(define (problem p) (:domain box)
      (:init (at-a))
      (:init-belief (joint 1.0 (and (at-a) (pushed))) (joint 0.0 (and (at-a) (not (pushed)))))
      (:goal (at-b)))""")
    assert "joint factor" in joint["C038"].message


def test_a_belief_holding_the_true_state_is_quiet():
    diags = _codes("""(define (problem p) (:domain box)
      (:init (at-a))
      (:init-belief (at-a) (prob (pushed) 0.5))
      (:goal (at-b)))""")
    assert "C038" not in diags and "C039" not in diags
