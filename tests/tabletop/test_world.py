import numpy as np
import pytest

from popddl.tabletop.skills import (
    SKILLS,
    SkillParameters,
    WorldConfig,
    execute,
    right_drawer_grasps_unreliable,
    trained_skills,
)
from popddl.tabletop.state import WorldState
from popddl.tabletop.world import World

SURE = WorldConfig(tuple((name, SkillParameters(1.0, p.duration_mean, p.duration_sd))
                         for name, p in WorldConfig().skills))


def run(state, skill, args, config=SURE, seed=0):
    return execute(state, skill, tuple(args), config, np.random.default_rng(seed))


def test_cup_in_front_blocks_opening(scene):
    after, out = run(scene, "open_object_on_left", ["yellow_drawer"])
    assert out.status == "precondition"
    assert "pink cup" in out.reason and "blocks" in out.reason
    assert after == scene


def test_opening_after_moving_the_cup(scene):
    s, out = run(scene, "pick_up_object_in_front_of_object_on_left", ["pink_cup", "yellow_drawer"])
    assert out.success and s.held() == "pink_cup"
    # holding the cup, the gripper cannot open the drawer
    _, out = run(s, "open_object_on_left", ["yellow_drawer"])
    assert out.status == "precondition" and "holding" in out.reason
    s, out = run(s, "place_object_in_front_of_object_on_right", ["pink_cup", "green_drawer"])
    assert out.status == "precondition" and "green cup" in out.reason  # the spot is taken


def test_box_blocks_placing_a_cup_on_the_top(scene):
    s, _ = run(scene, "pick_up_object_in_front_of_object_on_left", ["pink_cup", "yellow_drawer"])
    after, out = run(s, "place_object_on_top_of_object_on_right", ["pink_cup", "green_drawer"])
    assert out.status == "precondition" and "black box" in out.reason
    assert after == s
    # push the box away first (gripper must be empty), then the placement works
    s2, out = run(scene, "push_object_on_object_on_right_to_object_on_left",
                  ["black_box", "green_drawer", "yellow_drawer"])
    assert out.success and s2.place("black_box") == "top:yellow_drawer"
    s2, _ = run(s2, "pick_up_object_in_front_of_object_on_left", ["pink_cup", "yellow_drawer"])
    s2, out = run(s2, "place_object_on_top_of_object_on_right", ["pink_cup", "green_drawer"])
    assert out.success and s2.place("pink_cup") == "top:green_drawer"


def test_drawer_must_be_open_to_pick_or_place_inside(scene):
    s = WorldState.build({"blue_block": "in:green_drawer", "red_block": "top:yellow_drawer",
                          "black_box": "top:yellow_drawer"})
    after, out = run(s, "pick_up_object_in_object_on_right", ["blue_block", "green_drawer"])
    assert out.status == "precondition" and "closed" in out.reason and after == s
    s, out = run(s, "open_object_on_right", ["green_drawer"])
    assert out.success and s.is_open("green_drawer")
    s, out = run(s, "pick_up_object_in_object_on_right", ["blue_block", "green_drawer"])
    assert out.success and s.held() == "blue_block"
    _, out = run(s, "place_object_into_object_on_left", ["blue_block", "yellow_drawer"])
    assert out.status == "precondition" and "closed" in out.reason
    s, out = run(s, "place_object_into_object_on_right", ["blue_block", "green_drawer"])
    assert out.success and s.place("blue_block") == "in:green_drawer" and s.held() is None


def test_one_object_in_the_gripper(scene):
    s, _ = run(scene, "pick_up_object_in_front_of_object_on_left", ["pink_cup", "yellow_drawer"])
    after, out = run(s, "pick_up_object_in_front_of_object_on_right", ["green_cup", "green_drawer"])
    assert out.status == "precondition" and "holding the pink cup" in out.reason
    assert after == s
    with pytest.raises(ValueError, match="more than one"):
        WorldState.build({"pink_cup": "gripper", "green_cup": "gripper"})


def test_an_object_is_in_one_place_and_places_are_typed():
    with pytest.raises(ValueError, match="two cups"):
        WorldState.build({"pink_cup": "front:green_drawer", "green_cup": "front:green_drawer"})
    with pytest.raises(ValueError, match="cannot be at"):
        WorldState.build({"black_box": "in:green_drawer"})
    with pytest.raises(ValueError, match="cannot be at"):
        WorldState.build({"pink_cup": "in:green_drawer"})
    s = WorldState.build({"pink_cup": "front:green_drawer"})
    moved = s.moved("pink_cup", "gripper")
    assert moved.objects.count("pink_cup") == 1 and moved.place("pink_cup") == "gripper"


def test_state_is_a_comparable_value(scene):
    copy = WorldState.build(dict(scene.places), liquid=scene.liquid)
    assert copy == scene and hash(copy) == hash(scene)
    assert scene.with_open("green_drawer", True) != scene
    assert len({scene, copy, scene.with_open("green_drawer", True)}) == 2


def test_failure_leaves_state_unchanged_and_rates_follow_the_table(scene):
    s = WorldState.build({"red_block": "in:yellow_drawer", "black_box": "top:green_drawer"},
                         open_drawers=["yellow_drawer"])
    rng = np.random.default_rng(7)
    config = WorldConfig()
    wins = 0
    n = 3000
    for _ in range(n):
        after, out = execute(s, "pick_up_object_in_object_on_left", ("red_block", "yellow_drawer"),
                             config, rng)
        assert out.status in ("success", "failure")
        if out.success:
            wins += 1
        else:
            assert after == s
    assert abs(wins / n - 7 / 11) < 0.03


def test_degraded_right_drawer_grasps():
    s = WorldState.build({"blue_block": "in:green_drawer"}, open_drawers=["green_drawer"])
    config = right_drawer_grasps_unreliable(success=0.2)
    assert config.params("pick_up_object_in_object_on_right").success == 0.2
    assert config.params("pick_up_object_in_object_on_left").success == pytest.approx(7 / 11)
    rng = np.random.default_rng(3)
    wins = sum(execute(s, "pick_up_object_in_object_on_right", ("blue_block", "green_drawer"),
                       config, rng)[1].success for _ in range(2000))
    assert abs(wins / 2000 - 0.2) < 0.03


def test_knocking_over_a_cup_with_liquid_is_irreversible(scene):
    config = WorldConfig().with_params("pick_up_object_in_front_of_object_on_left",
                                       success=0.5, knock_over=0.5)
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(200):
        after, out = execute(scene, "pick_up_object_in_front_of_object_on_left",
                             ("pink_cup", "yellow_drawer"), config, rng)
        seen.add(out.status)
        if out.irreversible:
            assert "pink_cup" in after.knocked_over and "pink_cup" not in after.liquid
            assert after.place("pink_cup") == "front:yellow_drawer"
            # a knocked-over cup cannot be handled any more
            _, again = execute(after, "pick_up_object_in_front_of_object_on_left",
                               ("pink_cup", "yellow_drawer"), SURE, rng)
            assert again.status == "precondition" and "knocked over" in again.reason
    assert seen == {"success", "irreversible"}
    # an empty cup is never knocked over irreversibly
    dry = WorldState.build(dict(scene.places))
    for _ in range(200):
        _, out = execute(dry, "pick_up_object_in_front_of_object_on_left",
                         ("pink_cup", "yellow_drawer"), config, rng)
        assert out.status in ("success", "failure")


def test_durations_are_in_the_authors_range(scene):
    rng = np.random.default_rng(0)
    config = WorldConfig()
    for skill, args in trained_skills(scene):
        params = config.params(skill)
        for _ in range(5):
            _, out = execute(scene, skill, args, config, rng)
            assert 0.6 * params.duration_mean <= out.duration <= 1.4 * params.duration_mean
            if SKILLS[skill].kind == "observe":
                assert out.duration == 15.0
    means = [p.duration_mean for _, p in config.skills]
    assert min(means) == 15.0 and max(means) == pytest.approx(25.6)


def test_the_paper_skill_list_is_trained():
    full = WorldState.build({"pink_cup": "front:yellow_drawer", "green_cup": "front:green_drawer",
                             "blue_block": "in:green_drawer", "red_block": "in:yellow_drawer",
                             "yellow_block": "in:green_drawer", "green_block": "in:yellow_drawer",
                             "black_box": "top:green_drawer"})
    ground = trained_skills(full)
    manipulation = [g for g in ground if SKILLS[g[0]].kind == "manipulation"]
    looks = {g[0] for g in ground if SKILLS[g[0]].kind == "observe"}
    assert len(manipulation) == 41
    assert looks == {"look_into_object_in_front_of_object_on_left",
                     "look_into_object_in_front_of_object_on_right",
                     "look_into_object_on_left", "look_into_object_on_right"}


def test_untrained_instruction_fails_with_reason(scene):
    s, _ = run(scene, "pick_up_object_in_front_of_object_on_left", ["pink_cup", "yellow_drawer"])
    after, out = run(s, "place_object_on_top_of_object_on_left", ["pink_cup", "yellow_drawer"])
    assert out.status == "untrained" and "no skill" in out.reason and after == s


def test_same_seed_same_trace(scene):
    def trace(seed):
        world = World(scene, np.random.default_rng(seed))
        out = [world.observe_initial().visual_state]
        for skill, args in trained_skills(scene) * 2:
            o, obs = world.execute(skill, args)
            out.append((o, obs.visual_state, obs.description))
        return out

    assert trace(5) == trace(5)
    assert trace(5) != trace(6)


def test_world_copy_is_independent(scene):
    world = World(scene, np.random.default_rng(0), config=SURE)
    twin = world.copy()
    a = world.execute("pick_up_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))
    b = twin.execute("pick_up_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))
    assert a == b and world.state == twin.state
    world.execute("place_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"))
    assert world.state == scene and twin.state != scene


def test_world_requires_an_explicit_generator(scene):
    with pytest.raises(TypeError):
        World(scene, 42)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), knock=st.sampled_from([0.0, 0.02]))
def test_random_walks_keep_the_scene_physical(seed, knock):
    """Whatever skills run (applicable or not), the scene stays valid: every object in one
    place, at most one held, no cup both spilled and full, only drawers open."""
    rng = np.random.default_rng(seed)
    config = WorldConfig()
    for name in ("pick_up_object_in_front_of_object_on_left", "place_object_on_top_of_object_on_right"):
        config = config.with_params(name, success=0.9, knock_over=knock)
    from popddl.tabletop.tasks import TASKS

    start = TASKS["box_cups_blocks"].sample_initial(rng, distractors=1)
    world = World(start, rng, config=config)
    ground = trained_skills(start)
    for _ in range(40):
        skill, args = ground[int(rng.integers(len(ground)))]
        before = world.state
        outcome, obs = world.execute(skill, args)
        after = world.state
        after.validate()
        assert sorted(after.objects) == sorted(start.objects)
        assert not (after.liquid & after.knocked_over)
        if outcome.status in ("failure", "precondition", "untrained"):
            assert after == before
        assert set(obs.visual_state) == set(world.observe_initial().visual_state)
        assert obs.outcome == outcome.label
