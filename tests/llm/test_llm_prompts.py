from __future__ import annotations

import pytest

from popddl.diagnostics import PopddlError
from popddl.llm.prompts import load_prompt, prompt_names, render, render_template, variables

STAGE_PROMPTS = {"concepts", "grounding", "goal", "effects", "initial_state", "review",
                 "visual_state", "visual_states", "contradiction_check", "observables",
                 "active_observation", "problem", "vlm_planner", "system", "repair",
                 "structured_suffix"}


def test_every_stage_has_one_prompt_file():
    assert set(prompt_names()) >= STAGE_PROMPTS


@pytest.mark.parametrize("name", prompt_names())
def test_prompts_render_with_exactly_their_variables(name):
    names = variables(load_prompt(name))
    text = render(name, **{v: f"<{v}>" for v in names})
    for v in names:
        assert f"<{v}>" in text
    assert "{{" not in text and "<!--" not in text


def test_missing_and_unused_variables_are_m061():
    with pytest.raises(PopddlError) as exc:
        render_template("<!-- a note -->\nline one\nfacts: {{ facts }} and {{scene}}", {"facts": "x"}, source="t.md")
    d = exc.value.diagnostics[0]
    assert (d.code, d.file, d.line, d.column) == ("M061", "t.md", 3, 24)
    assert "'scene'" in d.message
    with pytest.raises(PopddlError, match="'scnee'"):
        render_template("{{scene}}", {"scene": "a", "scnee": "b"})


def test_values_are_inserted_verbatim():
    # braces in values (JSON) are not template syntax
    assert render_template("a {{x}} b", {"x": '{"k": "{{y}}"}'}) == 'a {"k": "{{y}}"} b\n'


def test_unknown_prompt_is_m060():
    with pytest.raises(PopddlError) as exc:
        load_prompt("no_such_prompt")
    assert exc.value.diagnostics[0].code == "M060"
    assert "concepts" in exc.value.diagnostics[0].expected
