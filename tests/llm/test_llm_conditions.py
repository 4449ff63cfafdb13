"""The LLM backend's reconstruction keeps the readings' condition atoms
(``Reconstruction.conditions``): the later stages split the misreading rates by them."""

from __future__ import annotations

import pytest

from popddl.learn import pipeline
from popddl.learn.options import LearnOptions
from popddl.llm.recorded import record_correct_answers
from popddl.llm.stages import LLMBackend

OPTIONS = LearnOptions(domain_name="tabletop")


@pytest.fixture(scope="module")
def world_demos(tmp_path_factory):
    """The simulated world's 29 demonstrations: a block in a closed drawer is reported
    absent or not at all, in an open one it is seen, so ``in`` is split by ``open``."""
    from popddl.cli import main

    root = tmp_path_factory.mktemp("conditions")
    assert main(["demos", "generate", "--out", str(root / "data"), "--seed", "0"]) == 0
    offline = pipeline.learn(root / "data", root / "offline", OPTIONS)
    assert offline.artifacts["reconstruction"].conditions == {"in": ["open", [1]]}
    return root, offline


def test_the_model_reconstruction_keeps_the_reading_conditions(
        server, make_client, world_demos, tmp_path):
    root, offline = world_demos
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    # the model gives every effect and initial state: the conditions are chosen by the same
    # test against its trajectories
    backend = LLMBackend(make_client(), stages=("grounding", "goal", "effects",
                                                "initial_state"))
    ours = pipeline.learn(root / "data", tmp_path / "run", OPTIONS, backend=backend)
    assert ours.artifacts["reconstruction"].conditions == {"in": ["open", [1]]}
    # so the operators' mode tests price the readings as offline, and give its domain
    assert ours.domain_text == offline.domain_text


def test_a_vlm_review_revision_rederives_the_operators_with_the_conditions(
        server, make_client, world_demos, tmp_path, pick_up_changed_nothing):
    root, offline = world_demos
    pick_up_changed_nothing(server, offline)
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    backend = LLMBackend(make_client(), stages=("grounding", "goal", "review"))
    seen = []
    derive = backend.base.operators

    def operators(grounding, reconstruction, concepts, options):
        seen.append(dict(reconstruction.conditions))
        return derive(grounding, reconstruction, concepts, options)

    backend.base.operators = operators
    ours = pipeline.learn(root / "data", tmp_path / "run", OPTIONS, backend=backend)
    assert [r for r in ours.artifacts["review"].revisions if r.kind == "vlm review revised"]
    # the stage-4 run and the re-derivation after the revision both split the rates by open
    assert len(seen) >= 2
    assert all(c == {"in": ["open", [1]]} for c in seen)
