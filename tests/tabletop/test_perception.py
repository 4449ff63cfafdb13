import numpy as np
import pytest

from popddl.tabletop.perception import (
    PREDICATES,
    Perception,
    PerceptionConfig,
    ground_facts,
    true_facts,
)
from popddl.tabletop.skills import SkillParameters, WorldConfig, execute
from popddl.tabletop.state import WorldState
from popddl.tabletop.world import World

SURE = WorldConfig(tuple((n, SkillParameters(1.0, p.duration_mean, p.duration_sd))
                         for n, p in WorldConfig().skills))


def test_vocabulary_is_fixed_and_complete(scene):
    keys = [k for k, _, _ in ground_facts(scene)]
    names = {p for p, _ in PREDICATES}
    assert {k.split("(")[0] for k in keys} == names
    assert "gripper_empty()" in keys and "in(blue_block,green_drawer)" in keys
    assert "on_left(yellow_drawer)" in keys and "on_right(green_drawer)" in keys
    assert len(keys) == len(set(keys)) == 31
    truth = true_facts(scene)
    assert truth["on_left(yellow_drawer)"] == 1 and truth["on_left(green_drawer)"] == 0
    assert truth["in(blue_block,green_drawer)"] == 1 and truth["has_dark_liquid(pink_cup)"] == 1


def test_closed_drawer_contents_are_not_seen(scene):
    rng = np.random.default_rng(0)
    values = []
    for _ in range(2000):
        visual = Perception().initial(scene, rng).visual_state
        for key in ("in(blue_block,green_drawer)", "in(blue_block,yellow_drawer)"):
            values.append(visual[key])
    assert set(values) == {0, None}  # never the truth 1: the drawer is closed
    assert abs(values.count(0) / len(values) - PerceptionConfig().hidden_reported_absent) < 0.03


def test_open_drawer_shows_content_and_looking_reveals_it(scene):
    s = WorldState.build({"blue_block": "in:green_drawer", "red_block": "in:yellow_drawer",
                          "black_box": "top:yellow_drawer"}, open_drawers=["green_drawer"])
    rng = np.random.default_rng(1)
    p = Perception(PerceptionConfig(open_drawer_miss=0.3))
    seen = [p.initial(s, rng).visual_state["in(blue_block,green_drawer)"] for _ in range(2000)]
    assert set(seen) == {0, 1} and abs(seen.count(0) / 2000 - 0.3) < 0.04
    # a block not in the open drawer is reliably absent from it
    assert all(p.initial(s, rng).visual_state["in(red_block,green_drawer)"] == 0 for _ in range(50))
    for _ in range(200):
        _, out = execute(s, "look_into_object_on_right", ("green_drawer",), SURE, rng)
        assert p.observe(s, out, rng).visual_state["in(blue_block,green_drawer)"] == 1


def test_passive_liquid_judgement(scene):
    rng = np.random.default_rng(2)
    full = []
    for _ in range(3000):
        p = Perception()
        visual = p.initial(scene, rng).visual_state
        assert visual["has_dark_liquid(green_cup)"] == 0  # never judged full when empty
        full.append(visual["has_dark_liquid(pink_cup)"])
    assert abs(np.mean(full) - PerceptionConfig().passive_liquid_detect) < 0.02


@pytest.mark.parametrize("mode", ["initial", "persistent", "independent"])
def test_when_the_passive_cup_judgement_is_made(scene, mode):
    rng = np.random.default_rng(3)
    config = PerceptionConfig(passive_liquid_detect=0.5, liquid_judgement=mode)
    later = []
    for _ in range(300):
        world = World(scene, rng, config=SURE, perception=config)
        first = world.observe_initial().visual_state["has_dark_liquid(pink_cup)"]
        assert first in (0, 1)
        _, obs = world.execute("look_into_object_in_front_of_object_on_right",
                               ("green_cup", "green_drawer"))
        assert obs.visual_state["has_dark_liquid(green_cup)"] == 0  # looked at: the truth
        later.append((first, obs.visual_state["has_dark_liquid(pink_cup)"]))
    if mode == "initial":
        assert {b for _, b in later} == {None}
    elif mode == "persistent":
        assert all(a == b for a, b in later)
    else:
        assert any(a != b for a, b in later) and {b for _, b in later} == {0, 1}


def test_looking_into_a_cup_reveals_its_content(scene):
    config = PerceptionConfig(passive_liquid_detect=0.0, liquid_judgement="persistent")
    world = World(scene, np.random.default_rng(3), config=SURE, perception=config)
    assert world.observe_initial().visual_state["has_dark_liquid(pink_cup)"] == 0
    _, obs = world.execute("look_into_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))
    assert obs.visual_state["has_dark_liquid(pink_cup)"] == 1
    assert "holds dark liquid" in obs.description
    assert obs.outcome == "success"
    _, obs = world.execute("look_into_object_in_front_of_object_on_right", ("green_cup", "green_drawer"))
    assert obs.visual_state["has_dark_liquid(pink_cup)"] == 0  # the passive mistake again


def test_a_failed_look_gives_an_unknown_reading(scene):
    failing = WorldConfig().with_params("look_into_object_in_front_of_object_on_left", success=0.0)
    world = World(scene, np.random.default_rng(4), config=failing)
    world.observe_initial()
    out, obs = world.execute("look_into_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))
    assert out.status == "failure" and obs.outcome == "failure"
    assert obs.visual_state["has_dark_liquid(pink_cup)"] is None


@pytest.mark.parametrize("rate", [0.0, 0.2])
def test_visible_error_rate(scene, rate):
    rng = np.random.default_rng(5)
    p = Perception(PerceptionConfig(visible_error=rate))
    truth = true_facts(scene)
    wrong = total = 0
    for _ in range(500):
        visual = p.initial(scene, rng).visual_state
        for key in ("open(yellow_drawer)", "in_front_of(pink_cup,yellow_drawer)", "gripper_empty()"):
            total += 1
            wrong += visual[key] != truth[key]
    assert abs(wrong / total - rate) < 0.03


def test_initial_scene_observation_for_problem_generation(scene):
    s = WorldState.build(dict(scene.places), liquid=scene.liquid, distractors={"banana": "centre"})
    obs = Perception().initial(s, np.random.default_rng(0))
    assert obs.objects["banana"] == "distractor" and obs.objects["yellow_drawer"] == "drawer"
    assert obs.objects["black_box"] == "box" and obs.objects["pink_cup"] == "cup"
    assert "banana" in obs.description and "not visible" in obs.description
    assert "The pink cup stands in front of the yellow drawer" in obs.description
    assert not any("banana" in k for k in obs.visual_state)
