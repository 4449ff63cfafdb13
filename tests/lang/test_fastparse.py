"""The fast reader (``lang/fastparse.py``) against the lark path it stands in for.

Every reference, example and generated file, and thousands of mutated inputs, are parsed
with the fast reader on and off; the results must agree exactly: the AST (by value and
span by span), the warnings, or the error diagnostics (code, message, file:line:column,
breadcrumb, expected, found).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from popddl.diagnostics import PopddlError
from popddl.lang import fastparse
from popddl.lang import parser as P

from .conftest import EXAMPLES, REFERENCE, ROOT, dialect_of
from .mutations import KINDS, mutate
from .test_spans import spans

sys.path.insert(0, str(ROOT / "examples" / "rocksample"))
import generate as rocksample

CORPUS = sorted(REFERENCE.rglob("*.pddl")) + sorted(EXAMPLES.rglob("*.pddl")) + sorted(
    (ROOT / "tests").rglob("*.pddl"))


def outcome(text: str, file: str, dialect: str, fast: bool, monkeypatch):
    monkeypatch.setattr(P, "FAST_READER", fast)
    try:
        pf = P.parse_text(text, file=file, dialect=dialect)
    except PopddlError as exc:
        return ("error", list(exc.diagnostics))
    except ValueError as exc:
        return ("value-error", str(exc))
    return ("ok", pf.definitions, spans(pf.definitions, []), list(pf.diagnostics))


def agree(text: str, file: str, dialect: str, monkeypatch) -> str:
    slow = outcome(text, file, dialect, False, monkeypatch)
    fast = outcome(text, file, dialect, True, monkeypatch)
    assert fast == slow
    return slow[0]


def rocksample_text(n: int, k: int) -> tuple[str, str]:
    rocks, start = rocksample.rocksample_layout(n, k, 0)
    good = np.zeros(k, dtype=bool)
    return (rocksample.domain_text(n, k, rocks, "rs"),
            rocksample.problem_text(n, k, start, good, "rs-p", "rs"))


def test_corpus_is_there():
    assert len(CORPUS) > 20


@pytest.mark.parametrize("path", CORPUS, ids=lambda p: str(p.relative_to(p.parents[1])))
def test_every_file_reads_the_same(path: Path, monkeypatch):
    text = P._decode(path.read_bytes(), str(path))
    for dialect in {dialect_of(path), "auto"}:
        agree(text, str(path), dialect, monkeypatch)


def test_plain_files_take_the_fast_path():
    """The comparison above is not vacuous: the examples and RockSample are plain input."""
    texts = [p.read_text() for p in sorted(EXAMPLES.rglob("*.pddl"))]
    texts += list(rocksample_text(5, 3))
    for text in texts:
        assert fastparse.read(P._Builder("f", text), text) is not None


def test_rocksample_reads_the_same(monkeypatch):
    for text in rocksample_text(7, 8):
        assert agree(text, "rs.pddl", "auto", monkeypatch) == "ok"


# Hand-written inputs at the edges of the fast reader: each must give the lark answer,
# whether that is an AST, a warning or an error.
EDGES = [
    "(define (domain d) (:predicates (p ?x) (q)) (:action a :parameters (?x) :effect (p ?x)))",
    "(define (domain d) (:predicates (and)))",  # keyword as a predicate: P024
    "(define (domain d) (:predicates (p ?x -t)))",  # P102 warning
    "(define (domain d) (:predicates (p ?x - t)) (:types t))",
    "(define (domain d) (:action a :effect (when (p) q)))",  # bare atom: P101
    "(define (domain d) (:action a :effect (and (p and))))",  # keyword as a term
    "(define (domain d) (:action a :effect (probabilistic 1/0 (p))))",  # P023
    "(define (domain d) (:action a :effect (probabilistic 1/2e3 (p))))",
    "(define (domain d) (:action a :effect (decrease (total-reward) -5)))",
    "(define (domain d) (:action a :effect (decrease (total-reward) +.5e-1)))",
    "(define (domain d) (:action a :precondition () :effect ()))",
    "(define (domain d) (:action a :effect (and)) (:action a :effect (and)))",
    "(define (domain d) (:action a :effect (and) :effect (and)))",  # P020
    "(define (domain d) (:requirements :strips :types) (:types a b - c))",
    "(define (domain d) (:functions (total-reward) - number (f ?x)))",
    "(define (domain d) (:functions (total-reward) -number))",
    "(DEFINE (DOMAIN D) (:PREDICATES (P ?X)) (:ACTION A :EFFECT (AND (NOT (P ?X)))))",
    "(define (domain d) (:action a :effect (forall (?x - t) (when (imply (p) (q)) (r ?x)))))",
    "(define (domain d) (:action a :precondition (all (?x) (exists (?y) (= ?x ?y)))))",
    "(define (domain d) (:observation o :last-action a :parameters (?x) :condition (p ?x)"
    " :distribution (probabilistic 0.5 (obs ?x) 0.5 (not (obs ?x)))))",
    "(define (domain d) (:action a :effect (p)))\t\x0b",  # white space lark does not skip
    "(define (domain d) (:action a :effect (p\u00e9)))",
    "(define (domain d) ; comment (\n (:action a ;; (\n :effect (p)))",
    "(define (domain d)\r\n (:action a\r\n :effect (p)))\r\n",
    "(define (domain d) (:action a :effect (p))",  # P012
    "(define (domain d) (:action a :effect (p))))",  # P010
    "(define (domain d) (:action a :effect (p)) #)",  # P011
    "(define (problem p) (:domain d) (:objects a b - t c) (:init (p a) (= (f) 3)"
    " (probabilistic 0.5 (q))) (:init-belief (p a) (not (q b)) (prob (r a) 0.3)"
    " (joint 0.5 (and (p a) (not (q a)))) (oneof (and (p b)) (q c) (and)))"
    " (:goal (and (p a))) (:goal-reward 10) (:metric maximize (total-reward)))",
    "(define (problem p) (:domain d) (:init (when (p) (q))))",  # P022
    "(define (problem p) (:objects a))",  # P025
    "(define (problem p) (:domain d) (:goal ()) (:goal (p)))",  # P020
    "(define (problem p) (:domain d) (:requirements :strips) (:goal-reward 1e999))",
    "(define (problem p) (:domain d) (:init-belief (and (p))))",
    "(define (domain d)) (define (problem p) (:domain d))",
    "",
    "   ; nothing\n",
]


@pytest.mark.parametrize("text", EDGES)
def test_edge_cases_read_the_same(text, monkeypatch):
    agree(text, "edge.pddl", "auto", monkeypatch)


def test_mutants_read_the_same(monkeypatch):
    """Seeded mutations of the examples and a small RockSample: both paths agree on each."""
    seeds = [p.read_bytes() for p in sorted(EXAMPLES.rglob("*.pddl"))]
    seeds += [t.encode() for t in rocksample_text(3, 2)]
    rng = np.random.default_rng(20261218)
    results = {"ok": 0, "error": 0}
    for _ in range(600):
        data = seeds[int(rng.integers(len(seeds)))]
        ops = [(KINDS[int(rng.integers(len(KINDS)))], float(rng.random()), float(rng.random()),
                int(rng.integers(100))) for _ in range(int(rng.integers(1, 4)))]
        data = mutate(data, ops)
        try:
            text = P._decode(data, "m.pddl")
        except PopddlError:
            continue
        kind = agree(text, "m.pddl", "auto", monkeypatch)
        results[kind] = results.get(kind, 0) + 1
    # both kinds of answer were exercised
    assert results["ok"] > 50 and results["error"] > 50, results
