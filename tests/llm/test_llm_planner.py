from __future__ import annotations

import pytest

from popddl.diagnostics import PopddlError
from popddl.llm.images import Image
from popddl.llm.planner import VLMPlanner
from popddl.llm.testing import Reply

from .test_llm_client import PNG_1PX

SKILLS = ["open the yellow drawer", "pick up the red block from the yellow drawer",
          "close the yellow drawer"]


def test_next_action_history_and_done(server, make_client):
    server.on("(nothing yet)", Reply.json({"action": "open the yellow drawer", "reason": "closed"}))
    server.on("1. open the yellow drawer: succeeded",
              Reply.json({"action": "pick up the red block", "reason": "almost a skill"}),
              Reply.json({"action": "done", "reason": "the block is held"}))
    planner = VLMPlanner(make_client(vision_model="vlm"), SKILLS, "take the red block",
                         demonstrations="Episode 1: ...")
    assert planner.next_action(images=[Image(PNG_1PX, "image/png")]) == SKILLS[0]
    assert server.requests[0].body["model"] == "vlm"
    planner.record(SKILLS[0], "succeeded")
    assert planner.next_action(scene="the drawer is open") is None  # repaired, then done
    repair = server.requests[2].body["messages"][-1]["content"]
    assert "'pick up the red block' is not one of the skills" in repair
    prompt = server.requests[1].user_text
    assert "Task: \"take the red block\"" in prompt and "Episode 1: ..." in prompt
    assert "Current scene: the drawer is open" in prompt


def test_never_a_skill_is_m030(server, make_client):
    server.on("Task:", Reply.json({"action": "fly away"}))
    planner = VLMPlanner(make_client(repair_attempts=1), SKILLS, "x")
    with pytest.raises(PopddlError) as exc:
        planner.next_action(scene="s")
    assert exc.value.diagnostics[0].code == "M030"
    assert "'fly away' is not one of the skills" in exc.value.diagnostics[0].found
