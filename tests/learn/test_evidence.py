"""Datasets built to trip each evidence rule of the learner, with the output each must give
(docs/learning.md, "Evidence behind each choice")."""

from __future__ import annotations

import math

import pytest

from popddl.learn import LearnOptions
from popddl.learn.evidence import (
    CHI2_1_95,
    MisreadRates,
    beta_interval,
    fit_dirichlet_strength,
    fit_failure_prior,
    split_test,
)
from popddl.learn.support import support_report

from .conftest import BASE, Scene, cup_then_drawer
from .test_stages import lits, op, run_stages

HIDDEN = "in(red_block,yellow_drawer)"


# ---------------------------------------------------------------------------------------
# the statistics themselves


def test_failure_prior_is_fitted_to_the_operators_and_shrinks_rare_ones():
    # ten operators that fail about 1 time in 20, each tried 20 times
    prior = fit_failure_prior([(20, 1)] * 10)
    assert 0.02 <= prior.mean <= 0.08
    # one attempt, one failure: the posterior mean stays near the others, not at 1
    assert (1 + prior.a) / (1 + prior.a + prior.b) < 0.5
    # no operator with attempts: Jeffreys
    assert (fit_failure_prior([]).a, fit_failure_prior([]).b) == (0.5, 0.5)


def test_beta_interval_and_split_test():
    lo, hi = beta_interval(8, 4)
    assert lo < 8 / 12 < hi and 0.4 < lo < 0.5 and 0.8 < hi < 0.9
    # 10 against 10 steps with free readings: keeping two modes is significant
    assert split_test(10, 10, 20, reading_cost=-math.inf).split
    # 1 against 9, the merge costing one cheap misreading: merged
    t = split_test(1, 9, 10, reading_cost=math.log(0.3))
    assert not t.split and t.statistic <= CHI2_1_95


def test_dirichlet_pooling_strength():
    # two rules with the same perception: pooled strongly
    kappa, center = fit_dirichlet_strength([[9, 1, 0], [18, 2, 0]])
    assert kappa > 8 and center[0] == pytest.approx(0.9)
    # two very different rules: kept apart
    kappa, _ = fit_dirichlet_strength([[20, 0, 0], [0, 20, 0]])
    assert kappa <= 1.0


def test_misread_rates_fall_back_to_the_overall_rate():
    r = MisreadRates()
    r.add("p", True, 1, 100)
    r.add("q", True, 0, 100)
    # a truth value never read borrows the perceiver's overall accuracy, not 1/2
    assert r.rate("q", False) < 0.05


# ---------------------------------------------------------------------------------------
# preconditions: the safe choice


def _coincidence(root, extra_success_without=False):
    """The box happens to be on the drawer top in every opening (it does not matter)."""
    base = {**BASE, "on_top_of(black_box,yellow_drawer)": 1}
    for i in range(3):
        sc = Scene(f"episode{i}", "open the yellow drawer", base)
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1})
        sc.write(root)
    if extra_success_without:
        sc = Scene("episode3", "open the yellow drawer", BASE)
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1})
        sc.write(root)


def test_a_literal_true_in_every_success_stays_until_a_success_without_it(tmp_path):
    _coincidence(tmp_path / "a")
    opener = op(run_stages(tmp_path / "a")["review"], "open_object_on_left")
    # the data cannot tell a coincidence from a requirement: the safe choice keeps it, and
    # the report says it rests on three steps
    assert ("on_top_of", ("black_box", "?arg0")) not in lits(opener)  # not a parameter
    _coincidence(tmp_path / "b", extra_success_without=True)
    out = run_stages(tmp_path / "b")
    opener = op(out["review"], "open_object_on_left")
    assert ("not open", ("?arg0",)) in lits(opener)
    assert ("on_left", ("?arg0",)) in lits(opener)


def test_failed_attempts_are_no_evidence_against_a_precondition(tmp_path):
    # the block is picked twice; a third, failed, attempt happens with the drawer closed
    for i in range(2):
        cup_then_drawer(f"episode{i}").write(tmp_path)
    sc = Scene("episode2", "take out the red block", {**BASE, HIDDEN: 1})
    sc.step("pick up the red block in the yellow drawer on the left", failed=True)
    sc.write(tmp_path)
    out = run_stages(tmp_path)
    pick = op(out["review"], "pick_up_object_in_object_on_left")
    assert ("open", ("?arg1",)) in lits(pick)
    assert out["review"].unresolved == []
    sup = support_report(out["review"].operators, out["operators"].prior, out["observation"])
    row = next(o for o in sup["operators"] if o["name"] == pick.name)
    assert (row["steps"], row["successes"], row["failures"], row["precondition_support"]) == (
        3, 2, 1, 2)
    assert any("precondition rests on 2" in u for u in row["uncertain"])


# ---------------------------------------------------------------------------------------
# effect modes


def test_a_missed_block_is_no_mode_of_its_own_and_keeps_the_precondition(tmp_path):
    """The issue's seed: the block at the back of an open drawer is missed on every reading
    in two of four episodes, so the pick seems to take it from nowhere."""
    for i in range(4):
        sc = cup_then_drawer(f"episode{i}")
        sc.records[2]["visual_state"][HIDDEN] = 0  # closed drawer: reported absent
        if i % 2:
            for rec in sc.records[3:]:
                rec["visual_state"][HIDDEN] = 0  # missed after opening, too
        sc.write(tmp_path)
    out = run_stages(tmp_path)
    pick = op(out["review"], "pick_up_object_in_object_on_left")
    assert [m.label for m in pick.modes if m.success] == ["success_0"]
    assert {(x.predicate, x.value) for x in pick.modes[0].effect} >= {("in", False)}
    assert ("in", ("?arg0", "?arg1")) in lits(pick)
    kinds = [(r.kind, r.episode) for r in out["operators"].revisions]
    assert ("mode reassigned", "episode1") in kinds and ("mode reassigned", "episode3") in kinds
    added = [r for r in out["review"].revisions
             if r.kind == "precondition revised" and "added in(?arg0,?arg1)" in r.detail]
    assert added and sorted(added[0].steps) == ["episode1:4", "episode3:4"]


def test_a_rare_failure_mode_is_kept_with_a_posterior_probability(tmp_path):
    for i, fails in enumerate((0, 0, 0, 0, 0, 0, 0, 1)):
        cup_then_drawer(f"episode{i}", pick_fails=fails).write(tmp_path)
    out = run_stages(tmp_path)
    pick = op(out["review"], "pick_up_object_in_object_on_left")
    fail = next(m for m in pick.modes if not m.success)
    assert fail.count == 1
    prior = out["operators"].prior
    # the posterior mean lies between the most likely prior point's (strongest pooling)
    # and the operator's own Jeffreys estimate (1.5 / 10), averaged over the prior's grid
    assert prior["grid_points_averaged"] > 1
    pooled_most = min((1 + prior["a"]) / (9 + prior["a"] + prior["b"]), 1.5 / 10)
    assert pooled_most - 2e-6 <= fail.probability <= 1.5 / 10 + 2e-6
    # an operator never seen failing still gets a failure mode (count 0), smaller
    opener = op(out["review"], "open_object_on_left")
    never = next(m for m in opener.modes if not m.success)
    assert never.count == 0 and 0 < never.probability < fail.probability
    freq = op(run_stages(tmp_path, LearnOptions(estimate="frequency"))["review"], "open_object_on_left")
    assert [m.success for m in freq.modes] == [True]


def test_a_rare_effect_that_the_readings_support_stays_a_mode(tmp_path):
    # picking the cup pulls the drawer open in 3 of 8 picks, seen every time afterwards and
    # never contradicted: a real second mode, not a misreading
    for i in range(8):
        sc = Scene(f"episode{i}", "place the cup on top", BASE)
        change = {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1,
                  "in_front_of(pink_cup,yellow_drawer)": 0}
        if i % 3 == 0:
            change["open(yellow_drawer)"] = 1
        sc.step("pick up the pink cup in front of the yellow drawer on the left", change)
        sc.step("place the pink cup on the top of the yellow drawer on the left",
                {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0,
                 "on_top_of(pink_cup,yellow_drawer)": 1})
        sc.write(tmp_path)
    pick = op(run_stages(tmp_path)["review"], "pick_up_object_in_front_of_object_on_left")
    assert [m.count for m in pick.modes if m.success] == [5, 3]
    # one glitch instead (the drawer seen open once, then closed again): merged
    root = tmp_path / "glitch"
    for i in range(8):
        sc = Scene(f"episode{i}", "place the cup on top", BASE)
        sc.step("pick up the pink cup in front of the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1,
                 "in_front_of(pink_cup,yellow_drawer)": 0},
                seen={"open(yellow_drawer)": 1} if i == 0 else None)
        sc.step("place the pink cup on the top of the yellow drawer on the left",
                {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0,
                 "on_top_of(pink_cup,yellow_drawer)": 1})
        sc.write(root)
    out = run_stages(root)
    pick = op(out["review"], "pick_up_object_in_front_of_object_on_left")
    assert [m.count for m in pick.modes if m.success] == [8]
    assert any(r.kind == "effect revised" and "likelihood-ratio" in r.detail
               for r in out["operators"].revisions)


# ---------------------------------------------------------------------------------------
# observation rules


def test_a_drawer_looked_into_once_gets_a_rule_flagged_uncertain(tmp_path):
    for i in range(3):
        sc = Scene(f"episode{i}", "take out the red block", BASE)
        sc.step("pick up the pink cup in front of the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1,
                 "in_front_of(pink_cup,yellow_drawer)": 0}, seen={HIDDEN: 0})
        sc.step("place the pink cup on the top of the yellow drawer on the left",
                {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0,
                 "on_top_of(pink_cup,yellow_drawer)": 1}, seen={HIDDEN: 0})
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1, HIDDEN: 1},
                seen={HIDDEN: 0} if i == 0 else None)
        if i == 0:  # the only look into the drawer finds the block missed at the back
            sc.step("look into the yellow drawer on the left", observe=True, duration=15)
        sc.step("pick up the red block in the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(red_block)": 1, HIDDEN: 0})
        sc.write(tmp_path)
    out = run_stages(tmp_path)
    look = [r for r in out["observation"].rules if r.operator == "look_into_object_on_left"]
    sup = support_report(out["review"].operators, out["operators"].prior, out["observation"])
    flagged = {r["name"]: r["uncertain"] for r in sup["observation_rules"]}
    looks = next(o for o in sup["operators"] if o["name"] == "look_into_object_on_left")
    assert looks["steps"] == 1 and any("only 1 step" in u for u in looks["uncertain"])
    for r in look:
        assert r.samples <= 1
        assert any("sample" in u for u in flagged[r.name])
    assert sup["uncertain_count"] > 0


def test_closed_drawer_reports_are_no_evidence_and_open_ones_are(tmp_path):
    for i in range(16):
        inside = i % 2 == 0
        sc = cup_then_drawer(f"episode{i}", block_inside=inside)
        for rec in sc.records[1 + i % 2:3]:
            rec["visual_state"][HIDDEN] = 0  # closed: absent (or unknown), whatever the truth
        sc.write(tmp_path)
    out = run_stages(tmp_path)
    assert out["reconstruction"].conditions == {"in": ["open", [1]]}
    rules = {r.name: r for r in out["observation"].rules}
    opened_true = rules["passive_open_object_on_left_in_open_true"]
    opened_false = rules["passive_open_object_on_left_in_open_false"]
    assert opened_true.p_positive > 0.8 and opened_false.p_positive < 0.2
    closed = [r for r in rules.values() if r.condition and not r.condition[0].value]
    # where the drawer is closed a true and a false fact get the same likelihoods
    by_op = {}
    for r in closed:
        by_op.setdefault(r.operator, {})[r.truth] = r.p_positive, r.p_unreported
    assert by_op and all(len(v) < 2 or v[True] == v[False] for v in by_op.values())
    # the initial belief is not told that blocks are absent: a never-seen block is
    # unknown (default), not "observed absent"
    traj = next(t for t in out["review"].trajectories if t.name == "episode1")
    assert traj.initial_source[HIDDEN] in ("default", "backward")


def test_learn_prints_and_reports_the_support_of_every_operator_and_rule(small_dataset, tmp_path, capsys):
    import json

    from popddl.cli import main

    assert main(["learn", str(small_dataset), "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert "support (steps; P(success) with 90% interval; uncertain parts):" in out
    assert "pick_up_object_in_object_on_left" in out and " 7 steps " in out
    assert "uncertain parts:" in out
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    sup = report["support"]
    names = {o["name"] for o in sup["operators"]}
    assert names == {o["name"] for o in report["operators"]}
    pick = next(o for o in sup["operators"] if o["name"] == "pick_up_object_in_object_on_left")
    assert (pick["steps"], pick["successes"], pick["failures"]) == (7, 4, 3)
    assert all(lo <= m["probability"] <= hi for m in pick["modes"] for lo, hi in [m["interval90"]])
    assert sup["prior"]["how"].startswith("hierarchical Bayes")
    stage = json.loads((tmp_path / "run" / "stages" / "07_observation.json").read_text())
    assert {r["name"] for r in sup["observation_rules"]} == {r["name"] for r in stage["data"]["rules"]}
    assert sup["rules_not_learned"] == stage["data"]["skipped"]
    assert "in" in report["observation_conditions"]["truth_dependence"]


def test_an_ordering_explained_by_a_later_step_or_by_the_operators_own_argument_is_no_constraint(
        tabletop_29, tmp_path):
    from popddl.learn import learn

    ops = {o.name: o for o in learn(tabletop_29, tmp_path / "run").artifacts["review"].operators}

    def cons(name):
        return {(c.var_type, c.predicate, c.param) for c in ops[name].constraints}

    # the box is pushed off the green top before a cup in front of the green drawer is
    # picked, but the cup is then placed on that top: the placement explains the push
    assert ("box", "on_top_of", "?arg1") not in cons("pick_up_object_in_front_of_object_on_right")
    assert ("box", "on_top_of", "?arg1") in cons("place_object_on_top_of_object_on_right")
    # nothing later stands in front of a drawer that was opened: the cup moved to make way
    assert ("cup", "in_front_of", "?arg0") in cons("open_object_on_left")
    # a block picked from the yellow drawer and placed on its top is no blocker of itself
    assert not any(c[1] == "in" for c in cons("place_object_on_top_of_object_on_left"))


def test_a_reading_a_rule_gives_likelihood_zero_is_repaired_and_listed(small_dataset):
    from popddl.learn.observation_model import _replay_readings

    out = run_stages(small_dataset)
    replay = out["observation"].replay
    assert replay["readings"] > 0 and replay["zero_likelihood"] == 0 and replay["repaired"] == []
    # a rule that says "never reported true" about a fact that was reported true twice
    rule = out["observation"].rules[0].model_copy(update={"p_positive": 0.0, "p_unreported": 0.0})
    fixed, figures = _replay_readings([rule], {rule.name: ([2, 3, 0], None)})
    assert figures["zero_likelihood"] == 2 and len(figures["repaired"]) == 1
    assert fixed[0].p_positive == pytest.approx(2.5 / 6, abs=1e-6)
