"""Parser behaviour: syntax accepted, AST shape, and error cases with their diagnostics."""

from __future__ import annotations

import pytest

from popddl.diagnostics import PopddlError
from popddl.lang import ast, parse_domain, parse_problem, parse_text
from popddl.lang.parser import detect_dialect, grammar, parse_bytes, parse_number


def only_error(text: str) -> object:
    with pytest.raises(PopddlError) as info:
        parse_text(text, file="t.pddl")
    [d] = info.value.diagnostics
    assert d.severity == "error" and d.file == "t.pddl"
    return d


def test_grammar_is_built_once():
    assert grammar() is grammar()


def test_keywords_and_names_are_case_insensitive():
    d = parse_domain(
        "(DEFINE (Domain Foo) (:PREDICATES (On ?X - Block)) (:Types BLOCK)"
        " (:ACTION Go :Parameters (?B - block) :Precondition (AND (on ?b)) :EFFECT (NOT (ON ?B))))"
    )
    assert d.name == "foo" and d.types == (ast.TypeDecl("block"),)
    assert d.predicates[0] == ast.PredicateDecl("on", (ast.TypedVar("x", "block"),))
    go = d.actions[0]
    assert go.precondition == ast.And((ast.Atom("on", (ast.Var("b"),)),))
    assert go.effect == ast.Not(ast.Atom("on", (ast.Var("b"),)))


def test_sections_in_any_order_and_empty_precondition():
    d = parse_domain(
        "(define (domain x) (:action a :effect (and) :precondition () :parameters ())"
        " (:predicates (p)) (:requirements :strips))"
    )
    assert d.actions[0] == ast.Action("a", (), None, ast.AndEffect(()))
    assert d.requirements == (":strips",)


def test_numbers():
    assert parse_number("3/4") == 0.75
    assert parse_number(".8") == 0.8
    assert parse_number("1e-3") == 0.001
    assert parse_number("-2") == -2.0
    assert parse_number("+1.5E2") == 150.0
    with pytest.raises(ValueError):
        parse_number("1/0")
    with pytest.raises(ValueError):
        parse_number("1e999")


def test_observation_rule_and_belief_forms():
    text = """
    (define (domain d)
      (:predicates (p ?x) (q))
      (:observables (o ?x))
      (:action a :parameters (?x) :effect (probabilistic 0.5 (p ?x) 0.5 (and)))
      (:observation r :last-action init :parameters (?x) :condition (p ?x)
        :distribution (probabilistic 0.9 (o ?x) 0.1 (not (o ?x)))))
    (define (problem pr) (:domain d) (:objects a b)
      (:init (p a) (= (total-reward) 0))
      (:init-belief (p a) (not (q)) (prob (p b) 1/4)
        (joint 0.5 (and (p a) (not (p b)))) (joint 0.5 (p b))
        (oneof (and (q)) (not (q))))
      (:goal (and)) (:goal-reward 10) (:metric minimize (total-reward)))
    """
    pf = parse_text(text)
    d, p = pf.definitions
    r = d.observations[0]
    assert r.last_action == "init" and r.parameters == (ast.TypedVar("x"),)
    assert p.init[1] == ast.FunctionInit("total-reward", 0.0)
    b = p.init_belief
    assert b[0] == ast.BeliefFact(ast.Atom("p", (ast.Name("a"),)))
    assert b[1] == ast.BeliefFact(ast.Not(ast.Atom("q")))
    assert b[2] == ast.BeliefProb(ast.Atom("p", (ast.Name("b"),)), 0.25)
    assert b[4] == ast.BeliefJoint(0.5, (ast.Atom("p", (ast.Name("b"),)),))
    assert b[5] == ast.BeliefOneOf(((ast.Atom("q"),), (ast.Not(ast.Atom("q")),)))
    assert p.goal == ast.And(()) and p.goal_reward == 10.0
    assert p.metric == ast.Metric("minimize", "total-reward")
    assert d.dialect == "po-pddl" and p.dialect == "po-pddl"


def test_spans_are_one_based_and_cover_the_node():
    text = "(define (domain x)\n  (:predicates (p))\n  (:action a :effect (p)))"
    d = parse_domain(text, file="f.pddl")
    eff = d.actions[0].effect
    assert (eff.span.file, eff.span.line, eff.span.column) == ("f.pddl", 3, 22)
    assert (eff.span.end_line, eff.span.end_column) == (3, 24)


def test_condition_forms_and_all_alias():
    d = parse_domain(
        "(define (domain x) (:action a :parameters (?x ?y)"
        " :precondition (or (imply (= ?x ?y) (exists (?z) (p ?z))) (all (?w) (not (p ?w))))))"
    )
    pre = d.actions[0].precondition
    assert isinstance(pre, ast.Or)
    imply, forall = pre.args
    assert imply.antecedent == ast.Equals(ast.Var("x"), ast.Var("y"))
    assert isinstance(imply.consequent, ast.Exists) and isinstance(forall, ast.Forall)


def test_effect_forms():
    d = parse_domain(
        "(define (domain x) (:action a :parameters (?x) :effect (and"
        " (forall (?y) (when (p ?y) (not (p ?y))))"
        " (probabilistic 0.5 (probabilistic 0.5 (p ?x)) 0.5 (assign (reward) -1))"
        " (increase (total-reward) 2.5) (decrease (total-reward) 1e-3))))"
    )
    forall, prob, inc, dec = d.actions[0].effect.effects
    assert isinstance(forall, ast.ForallEffect) and isinstance(forall.effect, ast.When)
    assert isinstance(prob.branches[0].effect, ast.Probabilistic)
    assert prob.branches[1].effect == ast.RewardEffect("assign", "reward", -1.0)
    assert inc == ast.RewardEffect("increase", "total-reward", 2.5)
    assert dec.amount == 0.001


def test_parse_problem_and_domain_require_exactly_one():
    with pytest.raises(PopddlError) as info:
        parse_problem("(define (domain x))")
    assert info.value.diagnostics[0].code == "P013"
    p = parse_problem("(define (problem p) (:domain x))")
    assert p.domain_name == "x" and p.init is None and p.init_belief is None


def test_bom_and_comments_are_ignored():
    d = parse_domain("\ufeff; comment (\n(define (domain x) ; (:bogus\n)")
    assert d.name == "x"


# -- error cases: (text, code, line, column, words expected, breadcrumb tail)

ERRORS = [
    ("(define (domain x)\n  (:predicates (p ?x - ))\n)", "P010", 2, 24, "a name",
     ("domain 'x'", "predicates")),
    ("(define (domain x) (:foo))", "P010", 1, 21, "':action'", ("domain 'x'",)),
    ("(define (domain x)\n (:action a\n  :effect (and (p) # )))", "P011", 3, 20, "parentheses",
     ("domain 'x'", "action 'a'", "effect")),
    ("(define (domain x) (:action a :effect (and (p)))", "P012", 1, 49, "')'", ("domain 'x'",)),
    ("(define (domain x) (:action a :parameters (- t)))", "P021", 1, 44, "variables",
     ("domain 'x'", "action 'a'", "parameters")),
    ("(define (domain x) (:action a :effect (and) :effect (and)))", "P020", 1, 45, "at most one",
     ("domain 'x'", "action 'a'", "effect")),
    ("(define (domain d) (:action a :effect (probabilistic 1/0 (p))))", "P023", 1, 54,
     "finite number", ("domain 'd'", "action 'a'", "effect")),
    ("(define (problem p) (:domain d) (:init (when (a) (b))))", "P022", 1, 40, "atoms",
     ("problem 'p'", "init")),
    ("(define (problem p) (:init (a)))", "P025", 1, 1, "(:domain NAME)", ()),
    ("(define (domain d) (:objects a))", "P010", 1, 21, "':constants'", ("domain 'd'",)),
    ("(define (domain d) (:predicates (p)) (:predicates (q)))", "P020", 1, 38, "one ':predicates'",
     ("domain 'd'",)),
    ("(define (domain d) (:action a :precondition (and (p) (q)) :effect (p))",
     "P012", 1, 71, "')'", ("domain 'd'",)),
    ("(define (domain d)\n (:action a :precondition (p ?x - t)))", "P010", 2, 33, "a variable",
     ("domain 'd'", "action 'a'", "precondition")),
    ("(define (problem p) (:domain d) (:init-belief (prob (a) x)))", "P010", 1, 57, "a number",
     ("problem 'p'", "init-belief")),
    ("(define (domain d) (:action a :effect (increase (total-reward) ?x)))", "P010", 1, 64,
     "a number", ("domain 'd'", "action 'a'", "effect")),
    ("(define (domain d) (:observation r :last-action 3))", "P010", 1, 49, "a name",
     ("domain 'd'", "observation 'r'", "last-action")),
]


@pytest.mark.parametrize(("text", "code", "line", "column", "expected", "crumbs"), ERRORS)
def test_error_cases(text, code, line, column, expected, crumbs):
    d = only_error(text)
    assert (d.code, d.line, d.column) == (code, line, column), d.format()
    assert expected in (d.expected or ""), d.format()
    assert d.found
    assert d.breadcrumb[-len(crumbs):] == crumbs if crumbs else True
    # never lark's internal terminal names
    assert "__ANON" not in (d.expected or "") and "_LP" not in (d.expected or "")


def test_nesting_limit_is_a_located_error():
    text = "(define (domain x) (:action a :effect " + "(and " * 300 + ")" * 300 + "))"
    d = only_error(text)
    assert d.code == "P014" and d.line == 1 and d.column > 0


def test_non_utf8_bytes():
    with pytest.raises(PopddlError) as info:
        parse_bytes(b"(define (domain x)\n ; caf\xe9\n)", file="b.pddl")
    [d] = info.value.diagnostics
    assert (d.code, d.line, d.column) == ("P001", 2, 7)


def test_missing_file_is_a_diagnostic(tmp_path):
    from popddl.lang import parse_file

    with pytest.raises(PopddlError) as info:
        parse_file(tmp_path / "nope.pddl")
    assert info.value.diagnostics[0].code == "P002"


def test_bad_dialect_argument():
    with pytest.raises(ValueError):
        parse_text("", dialect="strips")


# -- dialect

def test_auto_dialect_signs():
    ppddl = parse_domain("(define (domain d) (:requirements :rewards))")
    assert ppddl.dialect == "ppddl" and "requirement :rewards" in detect_dialect(ppddl)[1]
    reward = parse_domain("(define (domain d) (:action a :effect (increase (reward) 1)))")
    assert reward.dialect == "ppddl"
    po = parse_domain("(define (domain d) (:observables (o)))")
    assert po.dialect == "po-pddl"
    plain = parse_domain("(define (domain d) (:predicates (p)))")
    assert plain.dialect == "po-pddl" and detect_dialect(plain)[0] is None


def test_conflicting_signs_warn_and_default_to_po_pddl():
    pf = parse_text("(define (domain d) (:requirements :rewards) (:observables (o)))")
    assert pf.domains[0].dialect == "po-pddl"
    [w] = pf.diagnostics
    assert w.code == "P103" and "pass the dialect explicitly" in w.message


def test_problem_follows_its_domain_in_the_same_file():
    pf = parse_text(
        "(define (domain d) (:requirements :rewards))"
        "(define (problem p) (:domain d) (:init-belief (p)))"
    )
    assert [x.dialect for x in pf.definitions] == ["ppddl", "ppddl"]
    assert pf.diagnostics[0].code == "P103"


def test_problem_before_its_domain_still_follows_it():
    pf = parse_text(
        "(define (problem p) (:domain d)) (define (domain d) (:requirements :rewards))"
    )
    assert [type(x).__name__ for x in pf.definitions] == ["Problem", "Domain"]
    assert [x.dialect for x in pf.definitions] == ["ppddl", "ppddl"]


def test_explicit_dialect_wins():
    pf = parse_text("(define (domain d) (:requirements :rewards))", dialect="po-pddl")
    assert pf.domains[0].dialect == "po-pddl" and not pf.diagnostics


def test_keywords_are_names_where_no_keyword_can_stand():
    text = """(define (domain d) (:types thing)
      (:constants and all init prob - thing)
      (:predicates (p ?x - thing) (domain ?x - thing))
      (:action define :parameters () :precondition (p and)
        :effect (and (p all) (not (p init)) (domain prob))))"""
    d = parse_domain(text)
    assert d.actions[0].name == "define"
    assert d.actions[0].effect.effects[2] == ast.Atom("domain", (ast.Name("prob"),))
    from popddl.lang import write

    assert parse_domain(write(d)) == d


def test_parse_domain_accepts_a_path(tmp_path):
    f = tmp_path / "d.pddl"
    f.write_text("(define (domain from-file))")
    assert parse_domain(str(f)).name == "from-file"
    assert parse_domain(f).name == "from-file"
    with pytest.raises(PopddlError):
        parse_domain("")


@pytest.mark.parametrize(
    ("text", "word"),
    [
        ("(define (domain d) (:predicates (oneof ?x)))", "oneof"),
        ("(define (domain d) (:observables (when)))", "when"),
        ("(define (domain d) (:action a :precondition (and (p) (probabilistic))))", "probabilistic"),
        # a lost parenthesis turns the next word into a bare atom
        ("(define (problem p) (:domain d) (:init (on b1) and (on b2)))", "and"),
    ],
)
def test_keywords_cannot_name_predicates(text, word):
    # the writer could not write such a tree back, so the parser refuses it, located at
    # the word (1-based column)
    d = only_error(text)
    column = text.index(f" {word}") + 2 if f"({word}" not in text else text.index(f"({word}") + 2
    assert (d.code, d.line, d.column) == ("P024", 1, column)
    assert d.found == f"'{word}'"
