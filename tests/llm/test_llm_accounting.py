from __future__ import annotations

import json

import pytest

from popddl.llm.accounting import Accounting, cost_equivalent


def test_cost_equivalent_is_the_papers_formula():
    assert cost_equivalent(600, 100) == pytest.approx(200.0)
    assert cost_equivalent(0, 0) == 0


def test_summary_per_stage_and_total(tmp_path):
    acc = Accounting()
    acc.record("concepts", started=0.5, ended=2.0, calls=1, input_tokens=600, output_tokens=50,
               sent_input_tokens=600, sent_output_tokens=50, http_requests=2, retries=1)
    acc.record("concepts", started=1.0, ended=2.5, calls=1, cache_hits=1, input_tokens=60,
               output_tokens=5)
    acc.record("goal", started=4.0, ended=5.0, failures=1, http_requests=3)
    summary = acc.summary()
    concepts = summary["stages"]["concepts"]
    assert concepts["calls"] == 2 and concepts["cache_hits"] == 1
    assert concepts["input_tokens"] == 660 and concepts["sent_input_tokens"] == 600
    assert concepts["cost_equivalent_tokens"] == pytest.approx(55 + 660 / 6, abs=1e-3)
    assert concepts["sent_cost_equivalent_tokens"] == pytest.approx(50 + 100)
    assert concepts["call_seconds"] == pytest.approx(3.0)  # overlapping calls both count
    assert concepts["wall_seconds"] == pytest.approx(2.0)  # 0.5 .. 2.5
    total = summary["total"]
    assert total["http_requests"] == 5 and total["failures"] == 1
    assert total["wall_seconds"] == pytest.approx(4.5)
    path = acc.write(tmp_path / "llm_usage.json")
    assert json.loads(path.read_text()) == summary
    with pytest.raises(TypeError):
        acc.record("goal", started=0.0, ended=1.0, bogus=1)
