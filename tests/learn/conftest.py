"""Fixtures for the learner: hand-written episodes in the dataset format, and generated sets.

``Scene`` writes small episodes the way the dataset documents them (``objects``, per-step
``visual_state`` with step 0 the initial scene), so each test states exactly what was
perceived.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

OBJECTS = {"yellow_drawer": "drawer", "pink_cup": "cup", "red_block": "block", "black_box": "box"}


def facts(**kw) -> dict:
    """visual state from keyword shorthand: open_yellow_drawer=1 -> open(yellow_drawer)."""
    return dict(kw)


class Scene:
    """Builds one episode: ``step(text, changes)`` applies changes to the perceived state."""

    def __init__(self, name: str, instruction: str, initial: dict, objects=None):
        self.name = name
        self.instruction = instruction
        self.objects = dict(objects or OBJECTS)
        self.state = dict(initial)
        self.records = [{"step_index": 0, "visual_state": dict(initial)}]
        self.t = 0.0

    def step(self, text, changes=None, *, failed=False, observe=False, duration=20.0, seen=None):
        """``changes`` update the true-and-seen state; ``seen`` overrides readings this step
        only (misreadings, unknowns)."""
        self.state.update(changes or {})
        visual = dict(self.state)
        visual.update(seen or {})
        self.records.append(
            {
                "step_index": len(self.records),
                "step_name": "observe" if observe else "manipulation",
                "start_time_sec": round(self.t, 1),
                "end_time_sec": round(self.t + duration, 1),
                "action_text": text,
                "extra_info": "failure" if failed else None,
                "visual_state": visual,
            }
        )
        self.t += duration
        return self

    def write(self, root: Path) -> Path:
        data = {
            "episode_name": self.name,
            "fps": 10,
            "total_duration_sec": round(self.t, 1),
            "instruction": self.instruction,
            "objects": self.objects,
            "steps": self.records,
        }
        folder = Path(root) / self.name
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "annotations.json").write_text(json.dumps(data), encoding="utf-8")
        return folder


BASE = {
    "gripper_empty()": 1,
    "gripper_holding(pink_cup)": 0,
    "gripper_holding(red_block)": 0,
    "in_front_of(pink_cup,yellow_drawer)": 1,
    "on_top_of(pink_cup,yellow_drawer)": 0,
    "on_top_of(black_box,yellow_drawer)": 0,
    "open(yellow_drawer)": 0,
    "in(red_block,yellow_drawer)": None,
    "on_left(yellow_drawer)": 1,
}


def cup_then_drawer(name: str, *, pick_fails: int = 0, block_inside: bool = True) -> Scene:
    """Pick the cup in front of the drawer, place it on top, open the drawer, take the block."""
    sc = Scene(name, "place the pink cup on the top of the yellow drawer, and take out the red block", BASE)
    sc.step(
        "pick up the pink cup in front of the yellow drawer on the left",
        {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1, "in_front_of(pink_cup,yellow_drawer)": 0},
    )
    sc.step(
        "place the pink cup on the top of the yellow drawer on the left",
        {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0, "on_top_of(pink_cup,yellow_drawer)": 1},
    )
    sc.step(
        "open the yellow drawer on the left",
        {"open(yellow_drawer)": 1, "in(red_block,yellow_drawer)": int(block_inside)},
        duration=25.0,
    )
    if block_inside:
        for _ in range(pick_fails):
            sc.step("pick up the red block in the yellow drawer on the left", failed=True, duration=22.0)
        sc.step(
            "pick up the red block in the yellow drawer on the left",
            {"gripper_empty()": 0, "gripper_holding(red_block)": 1, "in(red_block,yellow_drawer)": 0},
            duration=24.0,
        )
    return sc


@pytest.fixture
def small_dataset(tmp_path) -> Path:
    """Four episodes; the closed drawer is reported empty once (after placing the cup)
    while the block is inside: the contradiction that makes ``in`` partially observable."""
    root = tmp_path / "demos"
    for i, fails in enumerate((0, 1, 2, 0)):
        sc = cup_then_drawer(f"episode{i}", pick_fails=fails)
        sc.records[2]["visual_state"]["in(red_block,yellow_drawer)"] = 0
        sc.write(root)
    return root


@pytest.fixture(scope="session")
def tabletop_29(tmp_path_factory) -> Path:
    """The simulated world's 29 demonstrations, written by ``popddl demos generate``."""
    from popddl.cli import main

    out = tmp_path_factory.mktemp("tabletop") / "demos"
    assert main(["demos", "generate", "--out", str(out), "--seed", "0"]) == 0
    return out


@pytest.fixture(scope="session")
def learned_29(tabletop_29, tmp_path_factory):
    from popddl.learn import learn

    return learn(tabletop_29, tmp_path_factory.mktemp("run") / "run")


_OFFICIAL = Path(__file__).resolve().parents[3] / "shared" / "reference" / "po_pddl_official"
AUTHORS = _OFFICIAL / "example_data"
AUTHORS_DOMAIN = _OFFICIAL / "example_problem" / "domain.pddl"
