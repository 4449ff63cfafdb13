"""Shared paths for the language tests."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT.parent / "shared" / "reference"  # shared/ beside the checkout
EXAMPLES = ROOT / "examples"

REFERENCE_PDDL = sorted(REFERENCE.rglob("*.pddl"))
EXAMPLE_PDDL = sorted((EXAMPLES / "tiger").glob("*.pddl")) + sorted(
    (EXAMPLES / "hidden-item").glob("*.pddl")
)


def dialect_of(path: Path) -> str:
    """Reference PPDDL files are read in the PPDDL dialect, everything else automatically."""
    return "ppddl" if "ppddl" in path.parts else "auto"


def ref(rel: str) -> Path:
    path = REFERENCE / rel
    # the reference inputs are part of the test contract: a missing one is a failure,
    # never a skip that would hide an untested feature
    assert path.exists(), f"reference file {rel} is missing from {REFERENCE}"
    return path
