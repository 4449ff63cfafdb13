"""The oracle domain: it passes the checker, and its compiled model agrees with the world."""

import numpy as np
import pytest

from popddl.lang import check, parse_domain, parse_problem
from popddl.tabletop import reference_domain, reference_problem
from popddl.tabletop.perception import true_facts
from popddl.tabletop.skills import SKILLS, SkillParameters, WorldConfig, trained_skills
from popddl.tabletop.tasks import TASKS
from popddl.tabletop.world import World

SURE = WorldConfig(tuple((n, SkillParameters(1.0, p.duration_mean, p.duration_sd))
                         for n, p in WorldConfig().skills))


def errors_and_warnings(diags):
    return [d for d in diags if d.severity in ("error", "warning")]


@pytest.mark.parametrize("task_id", list(TASKS))
def test_domain_and_problems_pass_the_checker(task_id):
    task = TASKS[task_id]
    domain = parse_domain(reference_domain())
    state = task.sample_initial(np.random.default_rng(3))
    problem = parse_problem(reference_problem(task, state))
    assert errors_and_warnings(check(domain, problem)) == []


def test_operator_names_follow_the_lifting_rule():
    domain = parse_domain(reference_domain())
    names = {a.name for a in domain.actions}
    assert names <= set(SKILLS)
    assert "pick_up_object_in_front_of_object_on_left" in names
    assert "push_object_on_object_on_right_to_object_on_left" in names
    preds = {p.name for p in domain.predicates}
    assert preds == {"gripper_empty", "gripper_holding", "in", "in_front_of", "on_top_of", "open",
                     "has_dark_liquid", "on_left", "on_right"}
    assert {o.name for o in domain.observables} == {"obs_in", "obs_has_dark_liquid"}


def test_degraded_world_gives_a_degraded_oracle():
    text = reference_domain(WorldConfig().degraded("pick_up_object_in_object_on_right", 0.2))
    start = text.index("(:action pick_up_object_in_object_on_right")
    assert "0.2 (and" in text[start:start + 800]


def _model(task, state):
    from popddl.ground import compile_model, ground

    domain = parse_domain(reference_domain())
    problem = parse_problem(reference_problem(task, state))
    return compile_model(ground(domain, problem))


def _atoms(model, world_state):
    names = []
    for key, value in true_facts(world_state).items():
        if not value or key.startswith(("on_left", "on_right")):
            continue
        pred, _, rest = key.partition("(")
        args = rest.rstrip(")").replace(",", " ")
        atom = f"({pred} {args})".replace(" )", ")")
        try:
            model.atom_index(atom)
        except KeyError:
            continue  # static in this problem (folded away by the grounder)
        names.append(atom)
    return model.state_from_atoms(names), sorted(names)


def test_compiled_oracle_agrees_with_the_world_on_reachable_states():
    task = TASKS["box_cups_blocks"]
    rng = np.random.default_rng(0)
    start = task.sample_initial(rng)
    model = _model(task, start)
    world = World(start, np.random.default_rng(1), config=SURE)
    ground_skills = trained_skills(start)
    states = {start}
    for _ in range(150):  # a random walk over reachable scenes
        able = [(k, a) for k, a in ground_skills if SKILLS[k].precondition(world.state, a) is None]
        skill, args = able[int(rng.integers(len(able)))]
        world.execute(skill, args)
        states.add(world.state)
    assert len(states) > 15
    checked = 0
    for state in states:
        words, _ = _atoms(model, state)
        for a in range(model.num_actions):
            name = model.action_name(a)[1:-1].split()
            skill, args = name[0], tuple(name[1:])
            world_ok = SKILLS[skill].precondition(state, args) is None
            assert bool(model.applicable_action(words[None], a)[0]) == world_ok, (name, state.describe())
            if not world_ok:
                continue
            batch = model.step(np.repeat(words[None], 8, axis=0), a, np.arange(8, dtype=np.uint64))
            expected = SKILLS[skill].effect(state, args)
            _, want = _atoms(model, expected)
            for row, k in zip(batch.next_states, batch.outcomes, strict=True):
                got = sorted(model.atoms_of(row))
                if k == 0:  # the success branch
                    assert got == want, name
                    checked += 1
                elif not (skill.startswith(("pick_up_object_in_front", "place_object")) and
                          state.liquid):
                    assert got == sorted(model.atoms_of(words)), name  # failure: unchanged
    assert checked > 100


def test_oracle_success_probabilities_match_the_world():
    task = TASKS["block_in_drawer"]
    start = task.sample_initial(np.random.default_rng(0)).with_open("yellow_drawer", True)
    start = start.moved("blue_block", "in:yellow_drawer")
    model = _model(task, start)
    block = "blue_block"
    words, _ = _atoms(model, start)
    a = model.action_index(f"pick_up_object_in_object_on_left {block} yellow_drawer")
    n = 4000
    batch = model.step(np.repeat(words[None], n, axis=0), a, np.arange(n, dtype=np.uint64) * 7919)
    assert abs(np.mean(batch.outcomes == 0) - 7 / 11) < 0.03
    assert np.allclose(batch.rewards, -23.5)


def _empirical(samples):
    counts = {}
    for visual in samples:
        key = tuple(sorted(
            (f"(obs_{k.split('(')[0]} {k.split('(')[1].rstrip(')').replace(',', ' ')})", v == 1)
            for k, v in visual.items() if k.split("(")[0] in ("in", "has_dark_liquid") and v is not None))
        counts[key] = counts.get(key, 0) + 1
    n = len(samples)
    return {k: c / n for k, c in counts.items()}


def _exact(model, words, action):
    ids, probs = model.observation_distribution(words, action)
    out = {}
    for i, p in zip(ids, probs, strict=True):
        assignment = model.observation_assignment(int(i))
        key = tuple(sorted((name, bool(v)) for name, v in assignment.items()))
        out[key] = out.get(key, 0.0) + float(p)
    return out


@pytest.mark.parametrize("mode", ["initial", "independent"])
@pytest.mark.parametrize("skill,args", [
    (None, ()),
    ("look_into_object_on_right", ("green_drawer",)),
    ("look_into_object_in_front_of_object_on_left", ("pink_cup", "yellow_drawer")),
    ("push_object_on_object_on_right_to_object_on_left", ("black_box", "green_drawer", "yellow_drawer")),
])
def test_oracle_observation_model_matches_the_vlm(skill, args, mode):
    """The oracle's exact observation distribution equals the simulated VLM's frequencies."""
    from popddl.ground import compile_model, ground
    from popddl.model.protocol import INIT
    from popddl.tabletop.perception import PerceptionConfig
    from popddl.tabletop.state import WorldState

    perception = PerceptionConfig(liquid_judgement=mode)
    task = TASKS["cup_with_water"]
    state = WorldState.build({"pink_cup": "front:yellow_drawer", "green_cup": "front:green_drawer",
                              "blue_block": "in:green_drawer", "red_block": "in:yellow_drawer",
                              "black_box": "top:green_drawer"},
                             open_drawers=["green_drawer"], liquid=["pink_cup"])
    domain = parse_domain(reference_domain(perception=perception))
    model = compile_model(ground(domain, parse_problem(reference_problem(task, state))))
    rng = np.random.default_rng(9)
    samples = []
    after = state
    for _ in range(2000):
        world = World(state, rng, perception=perception)
        if skill is None:
            samples.append(world.observe_initial().visual_state)
            continue
        world.observe_initial()
        outcome, obs = world.execute(skill, args)
        if outcome.success or skill.startswith("look"):
            after = world.state
            samples.append(obs.visual_state)
    words, _ = _atoms(model, after)
    action = INIT if skill is None else model.action_index(f"{skill} {' '.join(args)}")
    exact = _exact(model, words, action)
    empirical = _empirical(samples)
    assert set(empirical) <= set(exact)
    for key, p in exact.items():
        assert abs(empirical.get(key, 0.0) - p) < 0.035, (key, p, empirical.get(key))


def test_oracle_knock_over_branch_matches_the_world():
    task = TASKS["cup_with_water"]
    from popddl.tabletop.state import WorldState

    state = WorldState.build({"pink_cup": "front:yellow_drawer", "green_cup": "front:green_drawer",
                              "blue_block": "in:green_drawer", "red_block": "in:yellow_drawer",
                              "black_box": "top:green_drawer"}, liquid=["pink_cup"])
    model = _model(task, state)
    words, _ = _atoms(model, state)
    n = 40000
    for cup, drawer, side, wet in (("pink_cup", "yellow_drawer", "left", True),
                                   ("green_cup", "green_drawer", "right", False)):
        a = model.action_index(f"pick_up_object_in_front_of_object_on_{side} {cup} {drawer}")
        batch = model.step(np.repeat(words[None], n, axis=0), a, np.arange(n, dtype=np.uint64) * 31 + 5)
        spilled = np.mean(batch.rewards < -300)
        params = WorldConfig().params(f"pick_up_object_in_front_of_object_on_{side}")
        assert abs(spilled - (params.knock_over if wet else 0.0)) < 0.003
        assert abs(np.mean(batch.outcomes == 0) - params.success) < 0.006
