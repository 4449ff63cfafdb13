"""Models that several solver test files share (each built once per test module)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiger():
    """The example Tiger problem, compiled."""
    from popddl.ground import load_model

    return load_model(str(ROOT / "examples/tiger/domain.pddl"),
                      str(ROOT / "examples/tiger/problem.pddl"))


@pytest.fixture(scope="module")
def rocksample(tmp_path_factory):
    """RockSample(4, 3) from ``examples/rocksample/generate.py``, compiled."""
    from popddl.ground import load_model

    out = tmp_path_factory.mktemp("rs")
    subprocess.run([sys.executable, str(ROOT / "examples/rocksample/generate.py"), "4", "3",
                    "--out", str(out)], check=True, capture_output=True)
    return load_model(str(out / "domain.pddl"), str(out / "problem.pddl"))
