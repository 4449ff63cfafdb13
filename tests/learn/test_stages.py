"""Each stage of the offline backend on small hand-written episodes."""

from __future__ import annotations

import json

import pytest

from popddl.diagnostics import PopddlError
from popddl.learn import LearnOptions
from popddl.learn.data import load_episodes
from popddl.learn.offline import OfflineBackend

from .conftest import BASE, Scene, cup_then_drawer

OPT = LearnOptions()


def run_stages(root, options=OPT, until="observation"):
    b = OfflineBackend()
    eps = load_episodes(root)
    out = {"concepts": b.concepts(eps, options)}
    out["grounding"] = b.grounding(eps, out["concepts"], options)
    if until == "grounding":
        return out
    out["reconstruction"] = b.reconstruction(out["grounding"], out["concepts"], options)
    out["operators"] = b.operators(out["grounding"], out["reconstruction"], out["concepts"], options)
    out["review"] = b.review(out["grounding"], out["reconstruction"], out["operators"], out["concepts"], options)
    out["observability"] = b.observability(out["grounding"], out["review"], out["concepts"], options)
    out["observation"] = b.observation(
        out["grounding"], out["review"], out["observability"], out["concepts"], options
    )
    return out


def op(stage, name):
    return next(o for o in stage.operators if o.name == name)


def lits(model):
    return {(("" if x.value else "not ") + x.predicate, tuple(x.args)) for x in model.precondition}


# ---------------------------------------------------------------------------------------
# stage 1


def test_concepts_types_hierarchy_predicates_and_operator_kinds(small_dataset):
    c = run_stages(small_dataset, until="grounding")["concepts"]
    parents = {t.name: t.parent for t in c.types}
    # cup and block move (first argument of a changing relation); the drawer does not
    assert parents["cup"] == parents["block"] == "movable_item"
    assert parents["drawer"] == "fixed_item"
    preds = {p.name: p.param_types for p in c.predicates}
    assert preds["in_front_of"] == ["cup", "drawer"]
    assert preds["gripper_holding"] == ["movable_item"]  # cup and block: their common type
    assert preds["gripper_empty"] == []
    ops = {o.name: o for o in c.operators}
    assert ops["pick_up_object_in_front_of_object_on_left"].param_types == ["cup", "drawer"]
    assert ops["open_object_on_left"].kind == "manipulation"


def test_perception_operator_from_step_name(tmp_path):
    sc = Scene("episode0", "check the cup", BASE)
    sc.step("look into the pink cup in front of the yellow drawer on the left", observe=True, duration=15)
    sc.write(tmp_path)
    c = run_stages(tmp_path, until="grounding")["concepts"]
    assert c.operators[0].kind == "perception"


def test_episode_with_no_steps_is_an_error(tmp_path):
    Scene("episode4", "do nothing", BASE).write(tmp_path)
    with pytest.raises(PopddlError) as exc:
        run_stages(tmp_path, until="grounding")
    d = exc.value.diagnostics[0]
    assert d.code == "L101"
    assert d.breadcrumb == ("episode episode4",)
    assert d.file.endswith("annotations.json")


def test_unknown_action_phrase_names_episode_and_step(tmp_path):
    sc = Scene("episode2", "x", BASE)
    sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1})
    sc.step("pick up the blue block in the yellow drawer on the left")
    sc.write(tmp_path)
    with pytest.raises(PopddlError) as exc:
        run_stages(tmp_path, until="grounding")
    d = exc.value.diagnostics[0]
    assert (d.code, d.breadcrumb) == ("L103", ("episode episode2", "step 2"))
    assert "block" in d.found


def test_malformed_fact_and_unknown_object_in_visual_state(tmp_path):
    sc = Scene("episode0", "x", {**BASE, "open(yellow_drawer": 1})
    sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1})
    sc.write(tmp_path)
    with pytest.raises(PopddlError) as exc:
        run_stages(tmp_path, until="grounding")
    d = exc.value.diagnostics[0]
    assert d.code == "D010" and d.found == "'open(yellow_drawer'" and d.breadcrumb == ("episode0", "step 0")


# ---------------------------------------------------------------------------------------
# stage 2


def test_grounding_and_offline_goal_rule(small_dataset):
    g = run_stages(small_dataset, until="grounding")["grounding"]
    ep = g.episodes[0]
    assert [s.operator for s in ep.steps] == [
        "pick_up_object_in_front_of_object_on_left",
        "place_object_on_top_of_object_on_left",
        "open_object_on_left",
        "pick_up_object_in_object_on_left",
    ]
    assert ep.steps[0].args == ["pink_cup", "yellow_drawer"]
    goal = {(x.fact, x.value) for x in ep.goal}
    # changed since the initial scene and involving a mentioned object (pink cup, yellow
    # drawer, red block); the gripper (no argument) is never a goal
    assert ("on_top_of(pink_cup,yellow_drawer)", True) in goal
    assert ("gripper_holding(red_block)", True) in goal
    assert ("in_front_of(pink_cup,yellow_drawer)", False) in goal
    assert not any(f.startswith("gripper_empty") for f, _ in goal)
    assert not any(f.startswith("on_left") for f, _ in goal)  # unchanged


# ---------------------------------------------------------------------------------------
# stage 3


def test_backward_pass_completes_the_hidden_initial_fact(small_dataset):
    r = run_stages(small_dataset)["reconstruction"]
    traj = r.episodes[0]
    assert "in(red_block,yellow_drawer)" in traj.initial
    assert traj.initial_source["in(red_block,yellow_drawer)"] == "backward"
    assert traj.initial_source["open(yellow_drawer)"] == "observed"
    # effects only where a fact was seen on both sides and changed; opening reveals the
    # block but does not put it there
    open_effect = {(x.fact, x.value) for x in traj.effects[2]}
    assert open_effect == {("open(yellow_drawer)", True)}


def test_failed_step_keeps_the_state(small_dataset):
    r = run_stages(small_dataset)["reconstruction"]
    traj = next(t for t in r.episodes if t.name == "episode1")
    assert traj.effects[3] == []  # the failed pick
    assert traj.states[3] == traj.states[4]


def test_a_step_whose_effect_contradicts_the_goal_is_an_error(small_dataset):
    b = OfflineBackend()
    out = run_stages(small_dataset, until="grounding")
    ep = out["grounding"].episodes[0]
    # the goal says the drawer stays closed, but step 3 is seen opening it
    bad = ep.model_copy(update={"goal": [*ep.goal, type(ep.goal[0])(fact="open(yellow_drawer)", value=False)]})
    grounding = out["grounding"].model_copy(update={"episodes": [bad]})
    with pytest.raises(PopddlError) as exc:
        b.reconstruction(grounding, out["concepts"], OPT)
    d = exc.value.diagnostics[0]
    assert d.code == "L301"
    assert d.breadcrumb == ("episode episode0", "step 3")
    assert "open(yellow_drawer) = 0" in d.expected


def test_goal_literal_from_a_misread_final_scene_is_revised(tmp_path):
    sc = cup_then_drawer("episode0")
    sc.records[-1]["visual_state"]["on_top_of(black_box,yellow_drawer)"] = 1  # misread
    sc.write(tmp_path)
    r = run_stages(tmp_path)["reconstruction"]
    assert any(x.kind == "goal revised" and "black_box" in x.detail for x in r.revisions)
    assert "on_top_of(black_box,yellow_drawer)" not in {g.fact for g in r.episodes[0].goal}


# ---------------------------------------------------------------------------------------
# stage 4


def test_operator_preconditions_constraints_modes_and_reward(small_dataset):
    o = run_stages(small_dataset)["operators"]
    opener = op(o, "open_object_on_left")
    assert {("gripper_empty", ()), ("on_left", ("?arg0",)), ("not open", ("?arg0",))} <= lits(opener)
    # the cup was moved away from the drawer front before every opening
    c = {(x.var_type, x.predicate, x.param) for x in opener.constraints}
    assert ("cup", "in_front_of", "?arg0") in c
    assert opener.reward == -25.0
    pick = op(o, "pick_up_object_in_object_on_left")
    # 4 successes, 3 failed attempts (none, one, two, none): two modes; the paper's
    # empirical frequencies on request, posterior means under the fitted prior by default
    freq = op(run_stages(small_dataset, LearnOptions(estimate="frequency"))["operators"],
              "pick_up_object_in_object_on_left")
    assert {m.label: (m.probability, m.count) for m in freq.modes} == {
        "success_0": (0.571429, 4), "fail_0": (0.428571, 3)}
    from popddl.learn.evidence import fit_failure_prior  # the prior, refitted to the counts

    counts = [(sum(m.count for m in x.modes), sum(m.count for m in x.modes if not m.success))
              for x in o.operators]
    expected = round(fit_failure_prior(counts).posterior_failure(7, 3), 6)
    modes = {m.label: (m.probability, m.count) for m in pick.modes}
    assert modes["fail_0"] == (pytest.approx(expected, abs=2e-6), 3)
    assert sum(m.probability for m in pick.modes) == pytest.approx(1.0, abs=1e-9)
    success = next(m for m in pick.modes if m.success)
    assert {(x.predicate, tuple(x.args), x.value) for x in success.effect} == {
        ("gripper_empty", (), False),
        ("gripper_holding", ("?arg0",), True),
        ("in", ("?arg0", "?arg1"), False),
    }
    assert next(m for m in pick.modes if not m.success).effect == []
    assert pick.reward == pytest.approx(-(4 * 24.0 + 3 * 22.0) / 7, abs=1e-6)
    # redundant negatives (holding the block excludes gripper_empty) are not kept
    assert ("not gripper_holding", ("?arg0",)) not in lits(pick)
    assert ("in", ("?arg0", "?arg1")) in lits(pick)


def test_a_rare_misreading_is_merged_into_the_frequent_mode(tmp_path):
    for i in range(4):
        sc = cup_then_drawer(f"episode{i}")
        if i == 0:  # the drawer looks closed for one frame after opening, then open again
            sc.records[3]["visual_state"]["gripper_empty()"] = 0
        sc.write(tmp_path)
    o = run_stages(tmp_path)["operators"]
    place = op(o, "place_object_on_top_of_object_on_left")
    # one success mode (the glitch is no mode of its own), and the posterior's failure mode
    # for a placement never seen failing
    assert [m.label for m in place.modes] == ["success_0", "fail_0"]
    assert [m.count for m in place.modes] == [4, 0] and 0 < place.modes[1].probability < 0.1
    assert any(x.kind == "effect revised" for x in o.revisions)


# ---------------------------------------------------------------------------------------
# stage 5


def test_review_revises_the_initial_state_and_rederives_preconditions(tmp_path):
    for i in range(3):
        sc = cup_then_drawer(f"episode{i}")
        if i == 0:  # the block at the back is missed after opening: never seen inside
            for rec in sc.records[3:5]:
                rec["visual_state"]["in(red_block,yellow_drawer)"] = 0
        sc.write(tmp_path)
    out = run_stages(tmp_path)
    kinds = [x.kind for x in out["review"].revisions]
    assert "initial state revised" in kinds
    traj = next(t for t in out["review"].trajectories if t.name == "episode0")
    assert "in(red_block,yellow_drawer)" in traj.initial
    pick = op(out["review"], "pick_up_object_in_object_on_left")
    assert ("in", ("?arg0", "?arg1")) in lits(pick)
    assert out["review"].unresolved == []
    assert out["review"].checked_steps == sum(len(e.steps) for e in out["grounding"].episodes)


# ---------------------------------------------------------------------------------------
# stage 6 and 7


def _hidden_world(root, *, glitch=False, mixed=False):
    """The block's drawer contents are unknown, then reported absent, while it is closed."""
    for i in range(4):
        sc = cup_then_drawer(f"episode{i}", block_inside=not mixed or i % 2 == 0)
        for rec in sc.records[1:3]:
            rec["visual_state"]["in(red_block,yellow_drawer)"] = 0
        if glitch and i == 0:
            sc.records[1]["visual_state"]["on_left(yellow_drawer)"] = 0
        sc.write(root)


def test_contradictions_make_a_predicate_partially_observable(tmp_path):
    _hidden_world(tmp_path, glitch=True)
    out = run_stages(tmp_path)
    obs = out["observability"]
    assert obs.observables == ["in"]
    stats = {p.predicate: p for p in obs.predicates}
    assert stats["in"].contradictions == 8  # two closed-drawer reports per episode
    assert stats["in"].unknown == 4
    # one misreading of a visible fact stays below the threshold
    assert stats["on_left"].contradictions == 1 and not stats["on_left"].observable


def test_passive_and_initial_observation_rules(tmp_path):
    _hidden_world(tmp_path, mixed=True)
    rules = {r.name: r for r in run_stages(tmp_path)["observation"].rules}
    # after opening the drawer its content was seen right both times (the rules are split
    # by the condition the data single out: whether the drawer is open); two sightings do
    # not prove a perfect detector of a predicate the data show misread. No other pattern
    # has a verified reading of a block in an open drawer (no pooled perception), so each
    # side is Jeffreys' posterior mean: 2.5 of 3 seen, 0.5 of 3 falsely seen
    true = rules["passive_open_object_on_left_in_open_true"]
    assert true.p_positive == 0.833333 and true.pattern == ["?obs0", "?arg0"]
    assert true.samples == 2
    assert rules["passive_open_object_on_left_in_open_false"].p_positive == 0.166667
    cond = {(x.predicate, tuple(x.args), x.value) for x in [*true.context, *true.condition]}
    assert ("open", ("?arg0",), True) in cond
    # before any action the closed drawer's content is unknown: no initial rule
    obs = run_stages(tmp_path)["observation"]
    assert "init_init_in_true" not in rules
    assert any(s.startswith("init/in") for s in obs.skipped)
    # after placing the cup, the closed drawer is reported empty whatever the truth: the
    # reading says nothing, Z(obs+ | in) = Z(obs+ | not in) = 0
    place = rules["passive_place_object_on_top_of_object_on_left_in_not_open_true"]
    assert place.p_positive == 0.0
    assert rules["passive_place_object_on_top_of_object_on_left_in_not_open_false"].p_positive == 0.0
    # no rule claims what a placement shows of an open drawer: no such sample
    assert "place_object_on_top_of_object_on_left/in_open: no samples" in obs.skipped


def test_active_rule_for_the_perception_intent(tmp_path):
    hidden = "in(red_block,yellow_drawer)"
    for i in range(4):
        inside = i % 2 == 0
        sc = Scene(f"episode{i}", "take out the red block", BASE)
        sc.step(
            "pick up the pink cup in front of the yellow drawer on the left",
            {"gripper_empty()": 0, "gripper_holding(pink_cup)": 1, "in_front_of(pink_cup,yellow_drawer)": 0},
            seen={hidden: 0},
        )
        sc.step(
            "place the pink cup on the top of the yellow drawer on the left",
            {"gripper_empty()": 1, "gripper_holding(pink_cup)": 0, "on_top_of(pink_cup,yellow_drawer)": 1},
            seen={hidden: 0},
        )
        # a block at the back is missed until the drawer is looked into
        sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1, hidden: int(inside)}, seen={hidden: 0})
        sc.step("look into the yellow drawer on the left", observe=True, duration=15)
        if inside:
            sc.step(
                "pick up the red block in the yellow drawer on the left",
                {"gripper_empty()": 0, "gripper_holding(red_block)": 1, hidden: 0},
            )
        sc.write(tmp_path)
    out = run_stages(tmp_path)
    assert out["observability"].intents["look_into_object_on_left"] == ["in", "?obs0", "?arg0"]
    rules = {r.name: r for r in out["observation"].rules}
    assert rules["active_look_into_object_on_left_in_true"].p_positive == 1.0
    assert rules["active_look_into_object_on_left_in_false"].p_positive == 0.0
    # No-ActiveObs: the look gets the pooled passive likelihood instead
    no_active = run_stages(tmp_path, LearnOptions(no_active_obs=True))["observation"]
    names = {r.name: r for r in no_active.rules}
    assert not any(r.kind == "active" for r in no_active.rules)
    passive_look = names["passive_look_into_object_on_left_in_true"]
    assert passive_look.p_positive < 1.0


def test_open_pass_marks_every_predicate_ever_unknown(small_dataset):
    out = run_stages(small_dataset, LearnOptions(open_pass=True))
    assert out["observability"].method == "open-pass"
    assert out["observability"].observables == ["in"]  # unknown while the drawer is closed
    # without reconstruction the readings are their own truth: deterministic likelihoods
    assert {r.p_positive for r in out["observation"].rules} <= {0.0, 1.0}


def test_deterministic_variant_keeps_the_most_frequent_mode_only(small_dataset):
    out = run_stages(small_dataset, LearnOptions(deterministic=True))
    pick = op(out["review"], "pick_up_object_in_object_on_left")
    assert [(m.label, m.probability) for m in pick.modes] == [("success_0", 1.0)]
    assert out["observability"].observables == []
    assert out["observation"].rules == []


def test_stage_outputs_are_json(small_dataset):
    out = run_stages(small_dataset)
    for name, art in out.items():
        data = json.loads(art.model_dump_json())
        assert type(art).model_validate(data) == art, name


def test_names_that_cannot_be_pddl_are_located_errors(tmp_path):
    sc = Scene("episode0", "x", {**BASE, "and(yellow_drawer)": 0})
    sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1})
    sc.write(tmp_path)
    with pytest.raises(PopddlError) as exc:
        run_stages(tmp_path, until="grounding")
    assert exc.value.diagnostics[0].code == "L104"
    assert "and" in exc.value.diagnostics[0].found


def test_an_unknown_reading_is_the_rules_unreported_branch(tmp_path):
    for i in range(4):
        sc = cup_then_drawer(f"episode{i}", block_inside=i % 2 == 0)
        for rec in sc.records[1:3]:
            rec["visual_state"]["in(red_block,yellow_drawer)"] = 0
        if i == 0:  # once, after placing the cup, the closed drawer gets no report at all
            sc.records[2]["visual_state"]["in(red_block,yellow_drawer)"] = None
        sc.write(tmp_path)
    out = run_stages(tmp_path, LearnOptions(known_fraction=0.7))
    rules = {r.name: r for r in out["observation"].rules}
    true = rules["passive_place_object_on_top_of_object_on_left_in_not_open_true"]
    false = rules["passive_place_object_on_top_of_object_on_left_in_not_open_false"]
    # the closed drawer is reported absent (or not at all) whatever the truth: the test of
    # truth dependence finds no difference, so both rules get the pooled counts (one
    # unreported sample in four) and the reading is no evidence either way
    assert (true.p_positive, true.samples) == (0.0, 4)
    assert (false.p_positive, false.p_unreported, false.samples) == (0.0, true.p_unreported, 4)
    assert 0 < true.p_unreported <= 0.25
    assert any("place_object_on_top_of_object_on_left/in_not_open" in r
               for r in out["observation"].conditions["uninformative"]["rules"])
    from popddl.lang import check, write
    from popddl.learn.emit import build_domain

    domain = build_domain(
        "t", out["concepts"], out["review"].operators, out["observability"].observables, out["observation"]
    )
    assert not [d for d in check(domain) if d.is_error]
    assert f"{true.p_unreported:g} (and)" in write(domain)


@pytest.mark.parametrize("category", ["object", "movable_item", "last_action_marker"])
def test_a_category_that_is_one_of_our_own_type_names_is_refused(tmp_path, category):
    # it would clash with the root or the learner's own types: the domain would fail check
    objects = {"yellow_drawer": "drawer", "pink_cup": category, "red_block": "block",
               "black_box": "box"}
    sc = Scene("episode0", "x", BASE, objects=objects)
    sc.step("open the yellow drawer on the left", {"open(yellow_drawer)": 1})
    sc.write(tmp_path)
    with pytest.raises(PopddlError) as exc:
        run_stages(tmp_path, until="concepts")
    d = exc.value.diagnostics[0]
    assert d.code == "L104" and d.found == f"pink_cup - {category}"
    assert d.breadcrumb == ("episode episode0",)
