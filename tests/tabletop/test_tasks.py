import numpy as np
import pytest

from popddl.diagnostics import PopddlError
from popddl.tabletop.skills import REPORT, SkillParameters, WorldConfig
from popddl.tabletop.state import WorldState
from popddl.tabletop.tasks import (
    TASKS,
    ExecutedStep,
    RewardScheme,
    get_task,
    initial_states,
    optimal_plan_length,
)
from popddl.tabletop.world import World

SURE = WorldConfig(tuple((n, SkillParameters(1.0, p.duration_mean, p.duration_sd))
                         for n, p in WorldConfig().skills))


def run_plan(state, plan, config=SURE, seed=0):
    world = World(state, np.random.default_rng(seed), config=config)
    steps = []
    for skill, args in plan:
        before = world.state
        outcome, _ = world.execute(skill, args)
        steps.append(ExecutedStep.of(outcome, before, world.state))
    return steps, world.state


def scene4(blue="in:yellow_drawer", red="in:green_drawer"):
    return WorldState.build({"pink_cup": "front:yellow_drawer", "green_cup": "front:green_drawer",
                             "blue_block": blue, "red_block": red,
                             "black_box": "top:yellow_drawer"})


PLAN4 = [
    ("pick_up_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer")),
    ("place_object_on_top_of_object_on_right", ("pink_cup", "green_drawer")),
    ("pick_up_object_in_front_of_object_on_right", ("green_cup", "green_drawer")),
    ("place_object_on_top_of_object_on_right", ("green_cup", "green_drawer")),
    ("open_object_on_left", ("yellow_drawer",)),
    ("open_object_on_right", ("green_drawer",)),
    ("pick_up_object_in_object_on_right", ("red_block", "green_drawer")),
    ("place_object_into_object_on_left", ("red_block", "yellow_drawer")),
    ("close_object_on_left", ("yellow_drawer",)),
    ("close_object_on_right", ("green_drawer",)),
    (REPORT, ()),
]


def test_task_table():
    assert list(TASKS) == ["push_box", "block_in_drawer", "cup_with_water", "cups_then_blocks",
                           "box_cups_blocks"]
    assert [t.step_limit for t in TASKS.values()] == [5, 10, 10, 15, 15]
    assert get_task("push_box").number == 1
    with pytest.raises(PopddlError) as err:
        get_task("nope")
    assert err.value.diagnostics[0].code == "B401"


def test_task4_scripted_episode_goal_and_full_progress():
    task = TASKS["cups_then_blocks"]
    start = scene4()
    assert not task.goal_holds(start)
    steps, end = run_plan(start, PLAN4)
    assert all(s.success for s in steps)
    assert task.goal_holds(end)
    assert task.progress(steps) == 1.0
    # the same episode without the report: 6 of 7 subtasks
    assert task.progress(steps[:-1]) == pytest.approx(6 / 7)
    # stopping after the first cup is placed: 2 of 7
    assert task.progress(steps[:2]) == pytest.approx(2 / 7)


def test_progress_is_ordered():
    task = TASKS["cups_then_blocks"]
    s = WorldState.build({"blue_block": "in:yellow_drawer", "red_block": "in:green_drawer",
                          "black_box": "top:yellow_drawer", "pink_cup": "top:green_drawer",
                          "green_cup": "top:green_drawer"})
    # opening and moving a block without first moving a cup: the first subtask is missing,
    # so nothing later counts
    steps, _ = run_plan(s, PLAN4[4:8])
    assert all(x.success for x in steps)
    assert task.progress(steps) == 0.0


def test_progress_credits_the_same_cup_only():
    task = TASKS["cups_then_blocks"]
    plan = [PLAN4[0], ("place_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer")),
            PLAN4[2], PLAN4[3]]
    steps, _ = run_plan(scene4(), plan)
    # picked pink (put back on the table), then green placed on a drawer: 2 subtasks
    assert task.progress(steps) == pytest.approx(2 / 7)


def test_failed_steps_do_not_count():
    task = TASKS["cups_then_blocks"]
    failing = SURE.with_params("pick_up_object_in_front_of_object_on_left", success=0.0)
    steps, _ = run_plan(scene4(), PLAN4[:2], config=failing)
    assert steps[0].status == "failure" and task.progress(steps) == 0.0


def test_task3_brace_group_in_any_order_and_goal():
    task = TASKS["cup_with_water"]
    start = WorldState.build({"pink_cup": "front:yellow_drawer", "green_cup": "front:green_drawer",
                              "blue_block": "in:green_drawer", "red_block": "in:green_drawer",
                              "black_box": "top:green_drawer"}, liquid=["green_cup"])
    look = ("look_into_object_in_front_of_object_on_right", ("green_cup", "green_drawer"))
    push = ("push_object_on_object_on_right_to_object_on_left",
            ("black_box", "green_drawer", "yellow_drawer"))
    rest = [("pick_up_object_in_front_of_object_on_right", ("green_cup", "green_drawer")),
            ("place_object_on_top_of_object_on_right", ("green_cup", "green_drawer")), (REPORT, ())]
    for order in ([look, push], [push, look]):
        steps, end = run_plan(start, order + rest)
        assert task.goal_holds(end) and task.progress(steps) == 1.0
    steps, _ = run_plan(start, [push, *rest])  # never looked: the brace group is incomplete
    assert task.progress(steps) == pytest.approx(1 / 5)
    # the wrong cup on the drawer breaks the goal; a report then is false
    wrong = [push, ("pick_up_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer")),
             ("place_object_on_top_of_object_on_right", ("pink_cup", "green_drawer")), (REPORT, ())]
    steps, end = run_plan(start, wrong)
    assert not task.goal_holds(end)
    assert task.progress(steps) == pytest.approx(1 / 5)  # the report does not count


def test_goals_of_tasks_1_2_5():
    t1, t2, t5 = TASKS["push_box"], TASKS["block_in_drawer"], TASKS["box_cups_blocks"]
    s = WorldState.build({"black_box": "top:yellow_drawer", "blue_block": "top:green_drawer",
                          "red_block": "in:green_drawer", "pink_cup": "top:green_drawer",
                          "green_cup": "top:green_drawer"})
    assert t1.goal_holds(s) and t2.goal_holds(s) and not t5.goal_holds(s)
    assert not t2.goal_holds(s.with_open("yellow_drawer", True))
    s5 = s.moved("blue_block", "in:green_drawer")
    assert t5.goal_holds(s5) and not t5.goal_holds(s5.moved("pink_cup", "front:yellow_drawer"))


def test_goal_pddl_mentions_only_the_vocabulary():
    import re
    vocabulary = {"in", "in_front_of", "on_top_of", "open", "has_dark_liquid", "and", "or", "not",
                  "imply"}
    for task in TASKS.values():
        s = task.sample_initial(np.random.default_rng(0))
        text = task.goal_pddl(s)
        assert text.count("(") == text.count(")")
        heads = set(re.findall(r"\((\w+)", text))
        assert heads <= vocabulary, (task.id, heads - vocabulary)


def test_initial_state_randomization_is_seeded_and_covers_the_cases():
    task = TASKS["box_cups_blocks"]
    a = [task.sample_initial(np.random.default_rng(s), distractors=2) for s in range(60)]
    b = [task.sample_initial(np.random.default_rng(s), distractors=2) for s in range(60)]
    assert a == b
    assert len({s.key() for s in a}) > 8
    assert {s.place("pink_cup") for s in a} == {"front:yellow_drawer", "front:green_drawer"}
    assert {s.place("blue_block") for s in a} == {"in:yellow_drawer", "in:green_drawer"}
    assert len({s.distractors for s in a}) > 10
    assert all(not s.open and s.place("black_box") == "top:green_drawer" for s in a)
    assert {frozenset(s.liquid) for s in a} >= {frozenset(), frozenset({"pink_cup"})}


def test_rewards():
    r = RewardScheme()
    s = scene4()
    report = ExecutedStep(REPORT, (), "success", s, s, 0.0)
    assert r.step_reward(report, goal_holds=True, planning_seconds=2.0) == 498.0
    assert r.step_reward(report, goal_holds=False) == -100.0
    spill = ExecutedStep("pick_up_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer"),
                         "irreversible", s, s, 22.0)
    assert r.step_reward(spill, goal_holds=False, planning_seconds=1.0) == -323.0


def test_optimal_plan_lengths_under_full_observability():
    t4, t5 = TASKS["cups_then_blocks"], TASKS["box_cups_blocks"]
    assert optimal_plan_length(t4, scene4()) == 10  # PLAN4 without the report is optimal
    assert optimal_plan_length(t4, scene4(red="in:yellow_drawer")) == 0
    lengths4 = [optimal_plan_length(t4, s) for s in initial_states(t4)]
    lengths5 = [optimal_plan_length(t5, s) for s in initial_states(t5)]
    # task 4: a scene whose blocks already share a drawer needs nothing, any other PLAN4's
    # 10 skills (the cups stand in front of both drawers whichever way they are swapped)
    together = [s.place("blue_block") == s.place("red_block") for s in initial_states(t4)]
    assert lengths4 == [0 if t else 10 for t in together] and 0 < sum(together) < len(together)
    assert np.mean(lengths4) == 5.0 and np.mean(lengths5) == 8.0
    assert optimal_plan_length(TASKS["push_box"], initial_states(TASKS["push_box"])[0]) == 1


def test_plan_lengths_when_hidden_things_must_be_perceived():
    from popddl.tabletop.tasks import expected_plan_length_hidden

    def dry(task):  # cup contents do not matter to these tasks; leave them out (speed)
        return [s for s in initial_states(task) if not s.liquid]

    # block_in_drawer: open the yellow drawer; 3 in 4 times a block is there (pick, place on
    # a top, close: 4 skills), otherwise open the green one too (6): 0.75*4 + 0.25*6
    assert expected_plan_length_hidden(TASKS["block_in_drawer"], dry(TASKS["block_in_drawer"])) == pytest.approx(4.5)
    # task 4: unblock and open one drawer (3); half the time its content settles it (close:
    # 4), otherwise unblock and open the other, move a block, close both (10)
    assert expected_plan_length_hidden(TASKS["cups_then_blocks"], dry(TASKS["cups_then_blocks"])) == pytest.approx(7.0)
    assert expected_plan_length_hidden(TASKS["box_cups_blocks"], dry(TASKS["box_cups_blocks"])) == pytest.approx(9.0)
    assert expected_plan_length_hidden(TASKS["push_box"], dry(TASKS["push_box"])) == pytest.approx(1.0)
