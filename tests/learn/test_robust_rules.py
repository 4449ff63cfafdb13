"""Two rules found by tracing the demonstration seeds where the learned model failed
(docs/learning.md, "Evidence behind each choice"): the failure prior is averaged over its
hyperparameters instead of resting on the single most likely point, and a look that the
demonstrations only ever made where the block was inside still tells the block's absence."""

from __future__ import annotations

from popddl.learn.evidence import fit_failure_prior
from popddl.learn.support import support_report

from .conftest import BASE, Scene
from .test_stages import run_stages

HIDDEN = "in(red_block,yellow_drawer)"

# (attempts, failures) of the 17 operators in demonstration seed 5's 29 episodes: every skill
# fails 1-3% of the time in the world except the left-drawer block grasp (7 in 11 succeed)
SEED5 = [(1, 0), (1, 0), (8, 0), (6, 0), (3, 0), (1, 0), (12, 1), (10, 0), (8, 0), (8, 0),
         (9, 2), (4, 0), (2, 0), (3, 0), (6, 0), (17, 1), (4, 0)]


def test_the_failure_prior_does_not_rest_on_one_point_of_its_grid():
    prior = fit_failure_prior(SEED5)
    # the single most likely point is the strongest prior on the grid: alone, it would give
    # the grasp that failed 2 times in 9 a failure probability of 0.046
    assert prior.a + prior.b == 256.0 and prior.w == 1.0
    single = (2 + prior.a) / (9 + prior.a + prior.b)
    assert single < 0.05
    # averaged over every point the data leave plausible, the outlier keeps more of its own
    # rate (2 in 9), while an operator tried once without failing stays near the others
    outlier = prior.posterior_failure(9, 2)
    assert 0.10 <= outlier <= 2 / 9
    assert prior.posterior_failure(1, 0) < 0.06
    assert prior.posterior_failure(17, 1) < outlier
    report = prior.to_json()
    assert report["grid_points_averaged"] > 1
    assert report["expected_strength"] < 256.0
    # the same data give the same prior (the learned domain is deterministic)
    assert fit_failure_prior(SEED5).posterior_failure(9, 2) == outlier


def test_one_operator_with_data_alone_gets_jeffreys():
    prior = fit_failure_prior([(5, 1)])
    assert (prior.a, prior.b) == (0.5, 0.5) and not prior.components
    assert prior.posterior_failure(5, 1) == (1 + 0.5) / (5 + 1)


def _looks_only_at_blocks(root, episodes=12):
    """The drawer holds the block in every other episode; the demonstrator looks into it
    only when the opening showed the block (as in demonstration seeds 7 and 17)."""
    for i in range(episodes):
        inside = i % 2 == 0
        sc = Scene(f"episode{i}", "take out the red block", BASE)
        # the closed drawer is reported empty whatever it holds: "in" is partly observable
        sc.step("pick up the pink cup in front of the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1,
                 "in_front_of(pink_cup,yellow_drawer)": 0}, seen={HIDDEN: 0})
        sc.step("place the pink cup on the top of the yellow drawer on the left",
                {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0,
                 "on_top_of(pink_cup,yellow_drawer)": 1}, seen={HIDDEN: 0})
        sc.step("open the yellow drawer on the left",
                {"open(yellow_drawer)": 1, HIDDEN: int(inside)}, duration=25.0)
        if inside:
            sc.step("look into the yellow drawer on the left", observe=True, duration=15)
            sc.step("pick up the red block in the yellow drawer on the left",
                    {"gripper_empty()": 0, "gripper_holding(red_block)": 1, HIDDEN: 0})
        sc.write(root)


def test_a_look_made_only_where_the_block_was_still_tells_its_absence(tmp_path):
    _looks_only_at_blocks(tmp_path)
    out = run_stages(tmp_path)
    obs = out["observation"]
    look = {r.truth: r for r in obs.rules if r.operator == "look_into_object_on_left"
            and r.predicate == "in"}
    # both sides exist: without the false side the model would say a look tells nothing,
    # and the planner would never look before reporting
    assert set(look) == {True, False}
    assert look[True].p_positive > 0.8 and look[True].samples == 6
    # the false side is the passive perception's (open drawer, block absent: never reported)
    assert look[False].p_positive < 0.2 and look[False].samples == 0
    borrowed = obs.conditions["borrowed"]["rules"]
    assert any(b.startswith("look_into_object_on_left/in/false") for b in borrowed)
    assert not any("look_into_object_on_left/in" in s for s in obs.skipped)
    # the report flags it: no sample of its own
    sup = support_report(out["review"].operators, out["operators"].prior, obs)
    flagged = {r["name"]: r["uncertain"] for r in sup["observation_rules"]}
    assert any("borrowed" in u for u in flagged[look[False].name])


def test_a_look_is_not_given_a_side_without_passive_evidence_for_it(tmp_path):
    # the block is always inside: no reading anywhere of an absent block in an open drawer,
    # so there is nothing to borrow and the one-sided rule stays unlearned (and is said so)
    for i in range(4):
        sc = Scene(f"episode{i}", "take out the red block", BASE)
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1, HIDDEN: 1},
                duration=25.0)
        sc.step("look into the yellow drawer on the left", observe=True, duration=15)
        sc.step("pick up the red block in the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(red_block)": 1, HIDDEN: 0})
        sc.write(tmp_path)
    obs = run_stages(tmp_path)["observation"]
    assert not [r for r in obs.rules if r.operator == "look_into_object_on_left"
                and r.predicate == "in" and not r.truth]
    assert "borrowed" not in obs.conditions
