"""Observation likelihoods from readings whose truth is established independently of them,
and mode splits that must rest on a reliable reading (docs/learning.md, "Evidence behind
each choice"). Each dataset is built so that the old rule gives the wrong answer."""

from __future__ import annotations

import json

import numpy as np

from popddl.learn import LearnOptions
from popddl.learn.readings import replayed_episodes
from popddl.learn.verification import verified_mask

from .conftest import BASE, Scene
from .test_stages import op, run_stages

LIQUID = "has_dark_liquid(pink_cup)"
IN = "in(red_block,yellow_drawer)"
LOOK_CUP = "look into the pink cup in front of the yellow drawer on the left"
PICK_CUP = "pick up the pink cup in front of the yellow drawer on the left"


def _cups(root):
    """The first glance at the scene judges the cup's liquid, and nothing later does but a
    look. Sixteen episodes look into the cup (8 dark, the glance missing 3 of them); sixteen
    do not (11 dark, the glance missing 3, which the reconstruction can only take for dry
    cups)."""
    looked = [(True, 1)] * 5 + [(True, 0)] * 3 + [(False, 0)] * 8
    unlooked = [(True, 1)] * 8 + [(True, 0)] * 3 + [(False, 0)] * 5
    for i, (dark, glance) in enumerate(looked + unlooked):
        sc = Scene(f"episode{i}", "place the pink cup on the top of the yellow drawer",
                   {**BASE, LIQUID: glance})
        sc.state[LIQUID] = None  # judged on the first glance only
        if i < len(looked):
            sc.step(LOOK_CUP, observe=True, seen={LIQUID: int(dark)}, duration=15)
        sc.step(PICK_CUP, {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1,
                           "in_front_of(pink_cup,yellow_drawer)": 0})
        sc.step("place the pink cup on the top of the yellow drawer on the left",
                {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0,
                 "on_top_of(pink_cup,yellow_drawer)": 1})
        sc.write(root)


def _init_rule(obs, truth):
    return next(r for r in obs.rules if r.kind == "init" and r.predicate == "has_dark_liquid"
                and r.truth is truth)


def test_a_miss_nobody_contradicts_does_not_count_as_a_correct_reading(tmp_path):
    _cups(tmp_path)
    new = run_stages(tmp_path)["observation"]
    old = run_stages(tmp_path, LearnOptions(verified_readings=False))["observation"]
    # the old estimate: every reading against the reconstruction, so the two unlooked misses
    # are "correct" readings of dry cups: 13 detections in 16 dark cups
    assert _init_rule(old, True).p_positive == 0.8125
    # verified readings only: the eight looked-into dark cups, three of them missed
    rule = _init_rule(new, True)
    assert rule.p_positive == 0.625 and rule.samples == 8
    # no false glance in the eight looked-into dry cups, but the glance is known to err
    # (it missed three dark cups), so a false report is not called impossible: Jeffreys'
    # posterior mean, half a pseudo-count on each report (0.5 of 9)
    assert _init_rule(new, False).p_positive == round(0.5 / 9, 6)
    assert any(x.startswith("init_init_has_dark_liquid_false: [0, 8, 0]")
               for x in new.conditions["conclusive_categories"]["rules"])
    fig = new.conditions["verified_readings"]
    assert fig["min_verified"] == 5 and fig["sides_verified"] >= 2
    assert fig["readings_dropped"] >= 16


def test_which_readings_are_verified_does_not_depend_on_their_value(tmp_path):
    _cups(tmp_path)
    out = run_stages(tmp_path)
    models = {m.name: m.precondition for m in out["review"].operators}
    for ep, _traj, arr in replayed_episodes(out["grounding"], out["review"]):
        j = arr.index[LIQUID]
        mask = verified_mask(ep, arr, [j], {"has_dark_liquid"}, models)
        saved = arr.readings.copy()
        try:
            known = arr.readings[:, j] >= 0
            arr.readings[known, j] = 1 - arr.readings[known, j]  # every reading flipped
            flipped = verified_mask(ep, arr, [j], {"has_dark_liquid"}, models)
        finally:
            arr.readings[:] = saved
        assert np.array_equal(mask, flipped)
        looked = any(s.kind == "perception" for s in ep.steps)
        # the first glance is verified exactly where a look follows it; the look itself has
        # no other look to confirm it
        assert bool(mask[0, j]) is looked
        if looked:
            assert not mask[1, j]


def test_a_precondition_of_a_later_success_verifies_a_reading(tmp_path):
    # the opening shows the block 3 times in 6 where the pick proves it was inside; in 6
    # further episodes nothing is taken out and the opening shows it every time
    for i in range(12):
        taken = i < 6
        seen = 1 if (not taken or i % 2 == 0) else 0
        sc = Scene(f"episode{i}", "open the yellow drawer", {**BASE, IN: 0})
        sc.state[IN] = None
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1, IN: 1},
                seen={IN: seen}, duration=25.0)
        if taken:
            sc.step("pick up the red block in the yellow drawer on the left",
                    {"gripper_empty()": 0, "gripper_holding(red_block)": 1, IN: 0})
        sc.write(tmp_path)
    out = run_stages(tmp_path)
    models = {m.name: m.precondition for m in out["review"].operators}
    pick = op(out["review"], "pick_up_object_in_object_on_left")
    assert any(lit.predicate == "in" and lit.value for lit in pick.precondition)
    for ep, _traj, arr in replayed_episodes(out["grounding"], out["review"]):
        j = arr.index[IN]
        mask = verified_mask(ep, arr, [j], set(), models)
        taken = len(ep.steps) == 2
        # after the opening: verified by the pick's precondition where there was a pick
        assert bool(mask[1, j]) is taken
        # after the pick the fact has changed: a new segment, nothing verifies it
        if taken:
            assert not mask[2, j]


def _placements(root, *, look_after_miss: bool):
    """Eight take-outs (closed drawer reported empty or not at all, opening shows the block,
    three looks, pick) make
    ``in`` partially observable and its open-drawer readings nearly always right; then five
    placements into the open drawer, each the last step, the glance after two of five
    missing the block. With ``look_after_miss`` a look confirms that the block is not there
    (it bounced out): then the second mode is real."""
    for i in range(8):
        # the closed drawer is reported empty (or not at all) whatever it holds
        sc = Scene(f"out{i}", "take out the red block", {**BASE, IN: 0 if i % 2 else None})
        sc.state[IN] = 1
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1},
                duration=25.0)
        if i < 3:
            sc.step("look into the yellow drawer on the left", observe=True, duration=15)
        sc.step("pick up the red block in the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(red_block)": 1, IN: 0})
        sc.write(root)
    for i in range(5):
        missed = i % 2 == 1
        holding = {**BASE, "gripper_empty()": 0, "gripper_holding(red_block)": 1,
                   "open(yellow_drawer)": 1, IN: 0}
        sc = Scene(f"into{i}", "place the red block into the yellow drawer", holding)
        if missed and look_after_miss:
            sc.step("place the red block into the yellow drawer on the left",
                    {"gripper_empty()": 1, "gripper_holding(red_block)": 0})
            sc.step("look into the yellow drawer on the left", observe=True, duration=15)
        else:
            sc.step("place the red block into the yellow drawer on the left",
                    {"gripper_empty()": 1, "gripper_holding(red_block)": 0, IN: 1},
                    seen={IN: 0} if missed else None)
        sc.write(root)


def _place_modes(out):
    place = op(out["operators"], "place_object_into_object_on_left")
    return [m for m in place.modes if m.label.startswith("success")]


def test_a_mode_that_only_misread_glances_support_is_not_split_off(tmp_path):
    _placements(tmp_path, look_after_miss=False)
    old = run_stages(tmp_path, LearnOptions(verified_readings=False), until="observation")
    # the old rule: the likelihood-ratio test alone keeps "placed, but not in" apart
    assert len(_place_modes(old)) == 2
    out = run_stages(tmp_path)
    modes = _place_modes(out)
    assert len(modes) == 1
    assert any(lit.predicate == "in" and lit.value for lit in modes[0].effect)
    revs = [r for r in out["operators"].revisions if r.kind == "effect revised"
            and "place_object_into_object_on_left" in r.detail]
    assert {r.episode for r in revs} == {"into1", "into3"}
    assert all("no reliable reading shows the merged steps' difference" in r.detail
               for r in revs)


def test_a_mode_a_look_confirms_stays_a_mode(tmp_path):
    _placements(tmp_path, look_after_miss=True)
    out = run_stages(tmp_path)
    modes = _place_modes(out)
    assert len(modes) == 2
    assert sorted(any(lit.predicate == "in" for lit in m.effect) for m in modes) == [False, True]


def _rule(name, kind, truth, p_pos, p_none=0.0, predicate="in"):
    from popddl.learn.artifacts import ObservationRuleSpec
    return ObservationRuleSpec(name=name, kind=kind, operator="op", predicate=predicate,
                               pattern=["?arg0"], var_types={"?arg0": "t"}, context=[],
                               truth=truth, p_positive=p_pos, p_unreported=p_none, samples=9)


def test_a_perfect_record_of_a_fallible_perceiver_is_not_a_perfect_detector():
    from popddl.learn.observation_model import _no_conclusive_category

    raw = {"passive_x_true": ([9, 0, 0], None), "passive_x_false": ([0, 9, 0], None),
           "passive_u_true": ([0, 2, 0], None), "passive_u_false": ([0, 2, 0], None),
           "active_x_true": ([3, 0, 0], None), "active_x_false": ([0, 3, 0], None)}
    rules = [_rule("passive_x_true", "passive", True, 1.0),
             _rule("passive_x_false", "passive", False, 0.0),
             _rule("passive_u_true", "passive", True, 0.0),  # same report either way
             _rule("passive_u_false", "passive", False, 0.0),
             _rule("active_x_true", "active", True, 1.0),
             _rule("active_x_false", "active", False, 0.0)]
    out, revised, _ = _no_conclusive_category(rules, raw, noisy={"in"})
    got = {r.name: r.p_positive for r in out}
    # nine hits in nine: a miss gets half a pseudo-count, never probability 0
    assert got["passive_x_true"] == 0.95 and got["passive_x_false"] == 0.05
    # an uninformative pair (both sides say "false") and the active look keep their counts
    assert got["passive_u_true"] == 0.0 and got["active_x_true"] == 1.0
    assert [x.split(":")[0] for x in revised] == ["passive_x_true", "passive_x_false"]
    # a predicate the data never show misread keeps its perfect record
    out, revised, _ = _no_conclusive_category(rules, raw, noisy=set())
    assert revised == [] and {r.name: r.p_positive for r in out} == {
        r.name: r.p_positive for r in rules}


def _one_reading_side(perception):
    from popddl.learn.observation_model import _no_conclusive_category

    # a block not in the drawer, looked at once after this operator and reported absent;
    # its sibling (block in the drawer) was missed once in ten
    raw = {"passive_x_true": ([9, 1, 0], None), "passive_x_false": ([0, 1, 0], None)}
    rules = [_rule("passive_x_true", "passive", True, 0.9),
             _rule("passive_x_false", "passive", False, 0.0)]
    out, revised, priors = _no_conclusive_category(
        rules, raw, noisy={"in"}, perception={"passive_x_false": perception})
    return {r.name: r.p_positive for r in out}["passive_x_false"], revised, priors


def test_a_side_of_one_reading_takes_the_pooled_perception_of_its_predicate():
    # the other patterns of the predicate saw 200 absent blocks and never one falsely: the
    # one-reading side takes that pooled rate (Jeffreys' centre 0.5 / 202), not the 0.25
    # of Jeffreys' prior on its own reading (the previous rule), and never 0
    others = [[0, 40, 5]] * 5
    p, revised, priors = _one_reading_side([*others, [0, 1, 0]])
    assert p == round(0.5 / 202, 6)
    prior = priors["passive_x_false"]
    assert prior["prior"] == "pooled perception" and prior["pooled_readings"] == [0, 201, 25]
    assert prior["strength"] > 0 and prior["posterior_mean"][0] == p
    assert revised[0].startswith("passive_x_false: [0, 1, 0] -> pooled perception")
    # the unrevised sibling keeps its own frequencies, and says so
    assert priors["passive_x_true"] == {"readings": [9, 1, 0], "prior": "group pooling"}


def test_the_prior_strength_is_how_well_the_patterns_agree():
    # six patterns agree on one false sighting in ten: empirical Bayes picks the strongest
    # prior, and the one-reading side takes the shared rate
    p, _, priors = _one_reading_side([*[[3, 27, 0]] * 6, [0, 1, 0]])
    assert priors["passive_x_false"]["strength"] == 1024.0 and abs(p - 0.1) < 0.005
    # patterns that disagree (never, or two times in three): the weakest prior, so the
    # side's one reading would count as much as the pooled mean (40 of 121): 0.166; but a
    # category the side never shows keeps at least the smaller of the pooled rate and the
    # side's own Jeffreys rate (0.5 of 2), so it is 0.25
    p, _, priors = _one_reading_side([[0, 30, 0], [20, 10, 0], [0, 30, 0], [20, 10, 0],
                                      [0, 1, 0]])
    assert priors["passive_x_false"]["strength"] == 1.0
    assert p == 0.25
    # with no other pattern there is no pooled perception: Jeffreys' prior on the side
    p, _, priors = _one_reading_side([[0, 1, 0]])
    assert p == 0.25 and priors["passive_x_false"]["prior"] == "Jeffreys"
    assert "no other pattern" in priors["passive_x_false"]["why"]


def test_the_world_side_of_one_reading_lands_near_the_pooled_rate(tmp_path):
    """116 of the world's demonstrations (seed 0): after a block is placed into the right
    drawer, another block not in that open drawer is read once (absent). The previous rule
    gave it Jeffreys' 0.25 of a false sighting (the world's is 0); the pooled perception of
    an absent block in an open drawer (its verified readings over every pattern) has no
    false sighting, and the side takes its Jeffreys rate."""
    from popddl.learn import learn
    from popddl.tabletop.demos import generate_dataset

    generate_dataset(tmp_path / "demos", seed=0, scale=4, workers=1)
    res = learn(tmp_path / "demos", tmp_path / "run")
    report = json.loads((tmp_path / "run" / "report.json").read_text(encoding="utf-8"))
    priors = report["observation_conditions"]["rule_priors"]
    small = {k: v for k, v in priors.items() if v["prior"] == "pooled perception"
             and sum(v["readings"]) <= 3 and k.endswith("_false")}
    assert "passive_place_object_into_object_on_right_in_open_false" in small
    for name, prior in small.items():
        pooled = prior["pooled_readings"]
        assert sum(pooled) >= 5 and pooled[0] == 0  # no verified false sighting
        assert prior["posterior_mean"][0] == prior["centre"][0] == round(
            0.5 / (sum(pooled) + 1), 6), name
        assert 0.0 < prior["posterior_mean"][0] < 0.1
    # and the domain says so
    text = res.domain_path.read_text(encoding="utf-8")
    assert "passive_place_object_into_object_on_right_in_open_false" in text
