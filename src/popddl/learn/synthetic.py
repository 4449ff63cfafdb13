"""A small scripted demonstration writer for the learner's tests and scaling benchmark.

This is not the simulated tabletop world (the world package, which the learner never
imports): it is a compact fixture with the same perception vocabulary, so the learner can be
tested and timed on datasets of any size before, and independently of, the real generator.
What it models, deliberately: a cup in front of a drawer blocks opening it, a box on a drawer
top blocks placing a cup there, picking a block from the left drawer fails about a third of
the time (state unchanged), a closed drawer's contents are unseen and mostly
reported absent whatever the truth, an open drawer hides a block at the back 1 time in 10,
a passive judgement of a cup misses dark liquid 1 time in 7 (and is repeated all episode),
looking is reliable, and every other reading is wrong with a small glitch probability.

Every random draw comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from popddl.util.io import atomic_write_text

DRAWERS = {"yellow_drawer": "left", "green_drawer": "right"}
CUPS = ("pink_cup", "green_cup")
BLOCKS = ("red_block", "blue_block")
BOX = "black_box"
OBJECTS = {
    **{d: "drawer" for d in DRAWERS},
    **{c: "cup" for c in CUPS},
    **{b: "block" for b in BLOCKS},
    BOX: "box",
}
MOVABLE = (*CUPS, *BLOCKS, BOX)


def _w(name: str) -> str:
    return name.replace("_", " ")


class _World:
    def __init__(self, rng: np.random.Generator, glitch: float):
        self.rng = rng
        self.glitch = glitch
        self.s: set[str] = set()
        self.looked: set[str] = set()
        self.judged: dict[str, bool] = {}

    def universe(self) -> list[str]:
        u = ["gripper_empty()"]
        u += [f"gripper_holding({m})" for m in MOVABLE]
        u += [f"in({b},{d})" for b in BLOCKS for d in DRAWERS]
        u += [f"in_front_of({c},{d})" for c in CUPS for d in DRAWERS]
        u += [f"on_top_of({m},{d})" for m in MOVABLE for d in DRAWERS]
        u += [f"open({d})" for d in DRAWERS]
        u += [f"has_dark_liquid({c})" for c in CUPS]
        u += [f"on_left({d})" for d in DRAWERS] + [f"on_right({d})" for d in DRAWERS]
        return u

    def perceive(self) -> dict[str, int | None]:
        out: dict[str, int | None] = {}
        r = self.rng
        for f in self.universe():
            truth = int(f in self.s)
            pred = f.split("(")[0]
            arg = f[f.index("(") + 1 : -1].split(",")
            if pred == "in" and f"open({arg[1]})" not in self.s:
                # closed drawer: not seen; mostly reported absent, whatever the truth
                out[f] = 0 if r.random() < 0.7 else None
            elif pred == "in" and arg[1] not in self.looked:
                out[f] = 0 if truth and r.random() < 0.1 else truth  # a block at the back
            elif pred == "has_dark_liquid" and arg[0] not in self.looked:
                # a passive judgement, made once per cup per episode and then repeated
                judged = self.judged.setdefault(arg[0], bool(truth and r.random() < 6 / 7))
                out[f] = int(judged)
            else:
                out[f] = 1 - truth if r.random() < self.glitch else truth
        self.looked.clear()
        return out


def _episode(rng: np.random.Generator, group: int, k: int, glitch: float):
    w = _World(rng, glitch)
    s = w.s
    s.update({"gripper_empty()", "on_left(yellow_drawer)", "on_right(green_drawer)"})
    steps: list[tuple[str, str, bool]] = []  # text, step_name, failed
    visuals = [None]
    fail_rate = 0.03

    def act(text, name, pre, add, dele, p_fail=fail_rate, look=None):
        assert pre(), text
        failed = bool(rng.random() < p_fail)
        if not failed:
            s.difference_update(dele)
            s.update(add)
        if look:
            w.looked.add(look)
        steps.append((text, name, failed))
        visuals.append(w.perceive())
        return not failed

    def side(d):
        return DRAWERS[d]

    def open_(d):
        while not act(
            f"open the {_w(d)} on the {side(d)}",
            "manipulation",
            lambda: "gripper_empty()" in s and f"open({d})" not in s
            and not any(f"in_front_of({c},{d})" in s for c in CUPS),
            {f"open({d})"},
            set(),
        ):
            pass

    def close(d):
        while not act(f"close the {_w(d)} on the {side(d)}", "manipulation",
                      lambda: f"open({d})" in s and "gripper_empty()" in s, set(), {f"open({d})"}):
            pass

    def pick_cup(c, d):
        while not act(f"pick up the {_w(c)} in front of the {_w(d)} on the {side(d)}", "manipulation",
                      lambda: "gripper_empty()" in s and f"in_front_of({c},{d})" in s,
                      {f"gripper_holding({c})"}, {"gripper_empty()", f"in_front_of({c},{d})"}):
            pass

    def place_cup_top(c, d):
        while not act(f"place the {_w(c)} on the top of the {_w(d)} on the {side(d)}", "manipulation",
                      lambda: f"gripper_holding({c})" in s and f"open({d})" not in s
                      and not any(f"on_top_of({m},{d})" in s for m in MOVABLE),
                      {f"on_top_of({c},{d})", "gripper_empty()"}, {f"gripper_holding({c})"}):
            pass

    def look_cup(c, d):
        act(f"look into the {_w(c)} in front of the {_w(d)} on the {side(d)}", "observe",
            lambda: "gripper_empty()" in s and f"in_front_of({c},{d})" in s, set(), set(), 0.0, look=c)

    def look_drawer(d):
        act(f"look into the {_w(d)} on the {side(d)}", "observe", lambda: f"open({d})" in s,
            set(), set(), 0.0, look=d)

    def pick_block(b, d):
        p = 4 / 11 if side(d) == "left" else fail_rate
        while not act(f"pick up the {_w(b)} in the {_w(d)} on the {side(d)}", "manipulation",
                      lambda: "gripper_empty()" in s and f"in({b},{d})" in s and f"open({d})" in s,
                      {f"gripper_holding({b})"}, {"gripper_empty()", f"in({b},{d})"}, p):
            pass

    def place_block_in(b, d):
        while not act(f"place the {_w(b)} into the {_w(d)} on the {side(d)}", "manipulation",
                      lambda: f"gripper_holding({b})" in s and f"open({d})" in s,
                      {f"in({b},{d})", "gripper_empty()"}, {f"gripper_holding({b})"}):
            pass

    def place_block_top(b, d):
        while not act(f"place the {_w(b)} on the top of the {_w(d)} on the {side(d)}", "manipulation",
                      lambda: f"gripper_holding({b})" in s,
                      {f"on_top_of({b},{d})", "gripper_empty()"}, {f"gripper_holding({b})"}):
            pass

    def push_box(d1, d2):
        while not act(f"push the {_w(BOX)} on the {_w(d1)} on the {side(d1)} to the {_w(d2)} on the {side(d2)}",
                      "manipulation",
                      lambda: "gripper_empty()" in s and f"on_top_of({BOX},{d1})" in s
                      and f"open({d1})" not in s and f"open({d2})" not in s,
                      {f"on_top_of({BOX},{d2})"}, {f"on_top_of({BOX},{d1})"}):
            pass

    drawers = list(DRAWERS)
    cups = list(CUPS)
    rng.shuffle(cups)
    cup_front = {cups[0]: "yellow_drawer", cups[1]: "green_drawer"}
    for b in BLOCKS:
        s.add(f"in({b},{drawers[int(rng.integers(2))]})")
    for c in CUPS:
        if rng.random() < 0.5:
            s.add(f"has_dark_liquid({c})")
    if group == 0:  # push the box, then place a cup
        s.add(f"on_top_of({BOX},green_drawer)")
        s.update(f"in_front_of({c},{d})" for c, d in cup_front.items())
        c = CUPS[k % 2]
        instruction = f"push the black box to the yellow drawer on the left, and place the {_w(c)} on the top of the green drawer on the right"
        visuals[0] = w.perceive()
        push_box("green_drawer", "yellow_drawer")
        pick_cup(c, cup_front[c])
        place_cup_top(c, "green_drawer")
    elif group == 1:  # the cup with / without dark liquid onto the green drawer
        s.add(f"on_top_of({BOX},yellow_drawer)")
        s.update(f"in_front_of({c},{d})" for c, d in cup_front.items())
        want = k % 2 == 0
        target = next((c for c in cups if (f"has_dark_liquid({c})" in s) == want), None)
        if target is None:
            (s.add if want else s.discard)(f"has_dark_liquid({cups[1]})")
            target = cups[1]
        instruction = f"place the cup {'with' if want else 'without'} dark liquid on the top of the green drawer on the right"
        visuals[0] = w.perceive()
        for c in cups:
            look_cup(c, cup_front[c])
            if c == target:
                break
        pick_cup(target, cup_front[target])
        place_cup_top(target, "green_drawer")
    elif group == 2:  # place a cup, then open the drawer it blocked
        s.add(f"on_top_of({BOX},yellow_drawer)")
        c = CUPS[k % 2]
        d = drawers[(k // 2) % 2]
        s.add(f"in_front_of({c},{d})")
        other = CUPS[1 - k % 2]
        s.add(f"in_front_of({other},{drawers[1 - (k // 2) % 2]})")
        instruction = f"place the {_w(c)} on the top of the green drawer on the right, and open the {_w(d)} on the {side(d)}"
        visuals[0] = w.perceive()
        pick_cup(c, d)
        # the other cup blocks the other drawer; only the freed one is opened
        place_cup_top(c, "green_drawer")
        open_(d)
    elif group == 3:  # move a block between drawers or onto a drawer top
        s.add(f"on_top_of({BOX},green_drawer)")
        b = BLOCKS[k % 2]
        src = next(d for d in drawers if f"in({b},{d})" in s)
        dst = drawers[1 - drawers.index(src)]
        onto = k % 3 == 0
        instruction = (
            f"pick up the {_w(b)} and place the {_w(b)} on the top of the yellow drawer on the left"
            if onto
            else f"pick the {_w(b)} from the {_w(src)} and place it into the {_w(dst)} on the {side(dst)}"
        )
        visuals[0] = w.perceive()
        open_(src)
        if not onto:
            open_(dst)
        if k % 4 == 1:
            look_drawer(src)
        pick_block(b, src)
        if onto:
            place_block_top(b, "yellow_drawer")
        else:
            place_block_in(b, dst)
    else:  # close a drawer
        d = drawers[k % 2]
        s.add(f"open({d})")
        s.add(f"on_top_of({BOX},yellow_drawer)")
        instruction = f"close the {_w(d)} on the {side(d)}"
        visuals[0] = w.perceive()
        close(d)
    return instruction, steps, visuals


GROUPS = (4, 8, 4, 11, 2)  # episodes per task group, as in the paper's 29


def generate(out: str | Path, episodes: int = 29, seed: int = 0, glitch: float = 0.002) -> Path:
    """Write ``episodes`` demonstrations (the paper's group mix, repeated) under ``out``."""
    rng = np.random.default_rng(seed)
    out = Path(out)
    schedule = [g for g, n in enumerate(GROUPS) for _ in range(n)]
    for i in range(episodes):
        group = schedule[i % len(schedule)]
        k = i // len(schedule) * 7 + sum(1 for g in schedule[: i % len(schedule)] if g == group)
        instruction, steps, visuals = _episode(rng, group, k, glitch)
        t = 0.0
        records = [{"step_index": 0, "visual_state": visuals[0]}]
        for idx, (text, name, failed) in enumerate(steps, start=1):
            dur = round(float(rng.normal(15.0 if name == "observe" else 22.5, 1.5)), 1)
            records.append(
                {
                    "step_index": idx,
                    "step_name": name,
                    "start_time_sec": round(t, 1),
                    "end_time_sec": round(t + dur, 1),
                    "action_text": text,
                    "extra_info": "failure" if failed else None,
                    "visual_state": visuals[idx],
                }
            )
            t += dur
        data = {
            "episode_name": f"episode{i}",
            "task_group": f"group{group}",
            "fps": 10,
            "total_duration_sec": round(t, 1),
            "instruction": instruction,
            "objects": OBJECTS,
            "steps": records,
        }
        atomic_write_text(out / f"episode{i}" / "annotations.json", json.dumps(data))
    return out
