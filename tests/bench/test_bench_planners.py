"""The bench's DESPOT default policy acts on what the agent could know, not on hidden facts."""

import tempfile
from pathlib import Path

import numpy as np
import pytest

from popddl.belief import ParticleBelief
from popddl.bench.planners import BeliefQMDPRollout, hidden_atom_mask, make_despot
from popddl.execution import Agent
from popddl.execution.adaptation import AdaptedModel
from popddl.ground import load_model
from popddl.lang import parse_text
from popddl.problems import Scene, generate_problem
from popddl.problems.prior import EmpiricalPrior
from popddl.solvers.bounds import MDPUpperBound
from popddl.solvers.toys import Tiger
from popddl.tabletop.domain import reference_domain
from popddl.tabletop.perception import true_facts
from popddl.tabletop.state import DRAWERS, WorldState, category, place_in, place_top
from popddl.tabletop.tasks import get_task

LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2


def _tiger_policy(model=None):
    model = model or Tiger()
    return model, BeliefQMDPRollout(model, MDPUpperBound(model, 0.95, 10), 0.95)


def _live_tiger_states(policy):
    states = policy.index.states
    return states[~policy.term[policy.index.lookup(states)]]


def test_one_belief_node_takes_one_action_whatever_the_hidden_state():
    model, policy = _tiger_policy()
    states = _live_tiger_states(policy)  # tiger left, tiger right
    assert len(states) == 2
    seeds = np.arange(10, dtype=np.uint64).reshape(2, 5)
    # Both scenarios in one node: the group's belief is 50/50, so it listens (-1) in
    # both; a policy reading the state would open the safe door (+10) in each.
    same_node = policy.rollout(model, states, seeds, np.zeros(2, np.int64), 0, 1, 0.95)
    assert same_node.tolist() == [-1.0, -1.0]
    # Each scenario alone in its node: its belief is certain and it opens the safe door.
    own_node = policy.rollout(model, states, seeds, np.arange(2), 0, 1, 0.95)
    assert own_node.tolist() == [10.0, 10.0]


def test_rollout_is_seeded_and_uses_the_adapted_no_effect_probability():
    model = AdaptedModel(Tiger())
    _, policy = _tiger_policy(model)
    states = _live_tiger_states(policy)
    seeds = np.arange(10, dtype=np.uint64).reshape(2, 5)
    owner = np.arange(2)
    first = policy.rollout(model, states, seeds, owner, 0, 3, 0.95)
    assert np.array_equal(first, policy.rollout(model, states, seeds, owner, 0, 3, 0.95))
    # Opening the safe door ends the episode; if it never takes effect, the certain
    # group keeps paying the door's reward every step instead of stopping at +10.
    model.noop = {OPEN_LEFT: 1.0, OPEN_RIGHT: 1.0}
    stuck = policy.rollout(model, states, seeds, owner, 0, 3, 0.95)
    assert stuck.tolist() == pytest.approx([10 + 9.5 + 9.025] * 2)


def test_unknown_rollout_name_is_refused():
    with pytest.raises(ValueError, match="belief, mdp-exploit, random"):
        make_despot(Tiger(), rollout="omniscient")


def _tabletop_model(blocks_prior: list[tuple[str, str, int]]):
    """cups_then_blocks with both cups already on the green top, drawers closed, and a
    prior over where the two blocks are (empirical only, lambda = 1)."""
    task = get_task("cups_then_blocks")
    state = WorldState.build(
        {
            "blue_block": place_in("green_drawer"),
            "red_block": place_in("yellow_drawer"),
            "pink_cup": place_top("green_drawer"),
            "green_cup": place_top("green_drawer"),
            "black_box": place_top("yellow_drawer"),
        }
    )
    visual = dict(true_facts(state))
    for block in ("blue_block", "red_block"):
        for d in DRAWERS:
            visual[f"in({block},{d})"] = 0  # closed drawers: reported absent
    objects = {o: category(o) for o in state.objects}
    objects.update({d: "drawer" for d in DRAWERS})
    scene = Scene.from_dict({"objects": objects, "visual_state": visual}, "test scene")

    def where(blue, red):
        return {
            ("in", (b, d)): int(d == at)
            for b, at in (("blue_block", blue), ("red_block", red))
            for d in DRAWERS
        }

    states = [where(b, r) for b, r, n in blocks_prior for _ in range(n)]
    domain = parse_text(reference_domain()).domains[0]
    gen = generate_problem(
        domain, scene, task.goal_pddl(state), EmpiricalPrior(tuple(states)), lam=1.0
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "problem.pddl"
        path.write_text(gen.text(), encoding="utf-8")
        return load_model(str(path), str(path))


def test_hidden_atoms_are_those_with_an_observable():
    model = _tabletop_model([("green_drawer", "green_drawer", 1)])
    mask = hidden_atom_mask(model)
    for i, name in enumerate(model.atom_names):
        hidden = bool(int(mask[i // 64]) >> (i % 64) & 1)
        assert hidden == name.startswith(("(in ", "(has_dark_liquid ")), name


def test_an_83_percent_belief_is_checked_not_reported_or_dithered_over():
    # Both blocks in the green drawer with probability 0.83 (the belief after a passive
    # glance into the yellow drawer that missed nothing): reporting now risks -100 in
    # 17% of cases, so the agent should open a drawer to check. The earlier rollout policy
    # read each scenario's hidden state, valued every move as if the blocks' places were
    # known afterwards, and picked a cup up from the green top instead (the oracle's
    # step-limit failures).
    prior = [
        ("green_drawer", "green_drawer", 83),
        ("yellow_drawer", "green_drawer", 8),
        ("green_drawer", "yellow_drawer", 8),
        ("yellow_drawer", "yellow_drawer", 1),
    ]
    model = _tabletop_model(prior)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        planner = make_despot(model, K=200, time_per_move=None, trials=30, gamma=0.99)
        agent = Agent(model, ParticleBelief.initial(model, 1000, rng), planner, rng)
        action, _ = agent.plan()
        assert model.action_name(action).startswith("(open_object_on_"), (
            seed,
            model.action_name(action),
        )


class _FixedRoot:
    """A stand-in search whose root values are given, to test the root rules alone."""

    def __init__(self, choice, values):
        self.choice, self.values = choice, values

    def plan(self, belief, rng):
        return self.choice

    def root_action_values(self):
        return self.values


def _tiger_decision(values, step_limit=None, steps_before=0):
    from popddl.bench.planners import UsefulActionPlanner

    model = Tiger()
    rng = np.random.default_rng(0)
    planner = UsefulActionPlanner(_FixedRoot(OPEN_LEFT, values), model, step_limit=step_limit)
    planner.steps = steps_before
    return planner.plan(ParticleBelief.initial(model, 100, rng), rng), planner


def test_an_episode_ending_action_waits_until_no_rival_could_beat_it():
    # Opening a door ends Tiger's episode; its value (3) is exact, listening's is not yet
    # known (lower -5, upper 9): the agent listens rather than commit.
    action, planner = _tiger_decision({LISTEN: (-5.0, 9.0), OPEN_LEFT: (3.0, 3.0)})
    assert action == LISTEN and planner.deferred == 1
    # Once the search has brought listening's upper bound below the door's value, it opens.
    action, planner = _tiger_decision({LISTEN: (-5.0, 2.0), OPEN_LEFT: (3.0, 3.0)})
    assert action == OPEN_LEFT and planner.deferred == 0


def test_the_last_step_may_end_the_episode_whatever_the_bounds():
    values = {LISTEN: (-5.0, 9.0), OPEN_LEFT: (3.0, 3.0)}
    action, _ = _tiger_decision(values, step_limit=5, steps_before=4)
    assert action == OPEN_LEFT
    action, _ = _tiger_decision(values, step_limit=5, steps_before=3)
    assert action == LISTEN


def test_a_certain_goal_is_reported_at_once():
    prior = [("green_drawer", "green_drawer", 1)]  # both blocks known to be together
    model = _tabletop_model(prior)
    rng = np.random.default_rng(0)
    planner = make_despot(model, K=100, time_per_move=None, trials=10, gamma=0.99, step_limit=15)
    agent = Agent(model, ParticleBelief.initial(model, 300, rng), planner, rng)
    action, _ = agent.plan()
    assert model.action_name(action) == "(report_completion)"
