"""The VLM-Planner baseline's decision step: the next skill from the scene and the history.

The paper's VLM-Planner plans online by asking a VLM, at every step, for the next action. It
is given the current observation (images, or a scene description), the history of this
episode, and the demonstrations used for domain learning. :class:`VLMPlanner` is that one
decision. The answer must be one of the listed skills, exactly, or ``done`` to declare the
task complete; anything else is repaired, then an M030 error. The episode loop (which skill
runs, what the world reports, the reward) belongs to the bench, not to this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from pydantic import BaseModel, ConfigDict

from popddl.llm.client import LLMClient
from popddl.llm.images import Image
from popddl.llm.messages import system_message, user_message
from popddl.llm.prompts import render

DONE = "done"


class NextAction(BaseModel):
    model_config = ConfigDict(extra="forbid")
    action: str
    reason: str = ""


@dataclass
class VLMPlanner:
    """``next_action`` returns a skill from ``skills`` or ``None`` for "done"."""

    client: LLMClient
    skills: Sequence[str]
    instruction: str
    demonstrations: str = ""
    history: list[str] = field(default_factory=list)
    stage: str = "vlm_planner"

    def record(self, action: str, outcome: str) -> None:
        """Add a step to the history the next decision sees."""
        self.history.append(f"{len(self.history) + 1}. {action}: {outcome}")

    def next_action(self, scene: str = "", images: Sequence[Image] = ()) -> str | None:
        allowed = list(self.skills)

        def check(answer: NextAction) -> list[str]:
            if answer.action.strip() in (*allowed, DONE):
                return []
            return [f"{answer.action!r} is not one of the skills; copy one exactly, or "
                    f"answer {DONE!r}"]

        text = render(
            "vlm_planner",
            skills="\n".join(allowed),
            demonstrations=self.demonstrations or "(none)",
            instruction=self.instruction,
            history="\n".join(self.history) or "(nothing yet)",
            scene=scene or ("see the images" if images else "(no description)"),
        )
        answer = self.client.ask(
            self.stage,
            [system_message(render("system")),
             user_message(text, images, detail=self.client.config.image_detail)],
            NextAction,
            role="vision" if images else "text",
            check=check,
        )
        action = answer.action.strip()
        return None if action == DONE else action
