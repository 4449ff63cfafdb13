"""The demonstration dataset: one folder per episode holding ``annotations.json``.

The layout is the authors' (RoboticSJTU/PO_PDDL ``example_data``): episode-level
``episode_name``, ``task_group``, ``fps``, ``total_frames``, ``total_duration_sec``,
``instruction`` and ``steps``; per step ``step_index``, ``step_name`` (``manipulation`` or
``observe``; step 0 is the initial observation with no action), ``task_index``,
``start_time_sec``, ``end_time_sec``, ``action_text`` and ``extra_info`` (``"failure"`` for a
failed attempt). popddl adds optional fields that the authors' loader ignores:

* episode ``objects``: object name -> category, as perception reports them;
* step ``visual_state``: the perceived state after the step (step 0: the initial scene),
  a map from a ground fact written ``pred(arg1,arg2)`` (``gripper_empty()`` for no
  arguments) to ``1``, ``0`` or ``null`` (unknown);
* step ``scene_description``: a short natural-language description of the same scene.

This module only declares the schema; loading with located errors lives in
:mod:`popddl.dataset.load`.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

# Both models reject NaN and infinities (``allow_inf_nan=False``): JSON readers accept
# ``NaN``, and a NaN time compares false with everything, so it would pass every order check.
FactValue = Optional[Literal[0, 1]]


class StepRecord(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    step_index: int = Field(ge=0)
    step_name: Optional[Literal["manipulation", "observe"]] = None
    task_index: Optional[int] = None
    start_time_sec: Optional[float] = None
    end_time_sec: Optional[float] = None
    action_text: Optional[str] = None
    extra_info: Optional[str] = None
    # popddl extensions
    visual_state: Optional[dict[str, FactValue]] = None
    scene_description: Optional[str] = None

    @property
    def failed(self) -> bool:
        return self.extra_info == "failure"

    @property
    def duration_sec(self) -> float | None:
        if self.start_time_sec is None or self.end_time_sec is None:
            return None
        return self.end_time_sec - self.start_time_sec


class EpisodeRecord(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    episode_name: str
    task_group: Optional[str] = None
    fps: float = Field(gt=0)
    total_frames: Optional[int] = None
    total_duration_sec: float = Field(ge=0)
    instruction: str
    steps: list[StepRecord]
    # popddl extension
    objects: Optional[dict[str, str]] = None

    @property
    def has_scene_data(self) -> bool:
        return any(s.visual_state is not None for s in self.steps)
