"""Fuzz: mutated reference and example files either parse or give located diagnostics.

The number of inputs tried is printed (``pytest -s``) and recorded as the
``fuzz_inputs`` property; ``benchmarks/fuzz_lang.py`` runs many more.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .conftest import EXAMPLE_PDDL, REFERENCE_PDDL, dialect_of
from .mutations import KINDS, mutate, outcome

SOURCES = [(p.read_bytes(), dialect_of(p)) for p in REFERENCE_PDDL + EXAMPLE_PDDL]
TRIED = {"inputs": 0, "ok": 0, "diagnostic": 0}

unit = st.floats(0, 1, exclude_max=True)
operations = st.lists(
    st.tuples(st.sampled_from(KINDS), unit, unit, st.integers(0, 50)), min_size=1, max_size=3
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(range(len(SOURCES))), operations)
def _mutated_file_gives_ok_or_located_diagnostics(index, ops):
    data, dialect = SOURCES[index]
    result = outcome(mutate(data, ops), dialect)  # raises on any other outcome
    TRIED["inputs"] += 1
    TRIED[result] += 1


def test_mutated_files_fail_only_with_located_diagnostics(record_property):
    # the Hypothesis property runs inside this test, so the count below is this run's own
    # (no reliance on test order)
    for key in TRIED:
        TRIED[key] = 0
    _mutated_file_gives_ok_or_located_diagnostics()
    record_property("fuzz_inputs", TRIED["inputs"])
    print(f"\nfuzz: {TRIED['inputs']} inputs, {TRIED['ok']} parsed, "
          f"{TRIED['diagnostic']} located diagnostics")
    assert TRIED["inputs"] == TRIED["ok"] + TRIED["diagnostic"] >= 200
    assert TRIED["diagnostic"] > 0 and TRIED["ok"] > 0


def test_unmutated_sources_are_ok():
    assert len(SOURCES) >= 20
    for data, dialect in SOURCES:
        assert outcome(data, dialect) == "ok"
