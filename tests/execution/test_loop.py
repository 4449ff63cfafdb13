import json

import numpy as np
import pytest

from popddl.belief import ParticleBelief
from popddl.execution import Agent, DirichletAdaptation, ModelEnvironment, run_episode
from popddl.execution.execute import execute
from popddl.execution.feedback import ConsoleFeedback, ScriptFeedback, parse_literal
from popddl.solvers.toys import Tiger


def make_policy():
    calls = [0]

    def policy(belief, rng):
        calls[0] += 1
        if calls[0] <= 2:
            return Tiger.LISTEN
        states, w = belief.distribution()
        right = float((w * (states[:, 0] & np.uint64(1))).sum())
        return Tiger.OPEN_LEFT if right > 0.5 else Tiger.OPEN_RIGHT

    return policy


def _episode(seed):
    model = Tiger()
    rng = np.random.default_rng(seed)
    world = ModelEnvironment(model, model.true_initial_state(rng), np.random.default_rng(seed + 1))
    agent = Agent(model, ParticleBelief.initial(model, 300, rng), make_policy(), rng)
    return run_episode(agent, world, max_steps=6), world


def test_closed_loop_consults_observations_only_for_informative_actions():
    trace, world = _episode(3)
    assert trace.ended_by == "terminal"
    assert [s.action for s in trace.steps[:2]] == ["listen", "listen"]
    assert [s.consulted for s in trace.steps] == [True, True, False]
    assert trace.observation_calls == 2 == world.observation_calls
    # latency is charged: each step pays a little more than the model's reward
    assert all(s.reward < s.feedback.reward for s in trace.steps)
    assert trace.total_reward == pytest.approx(sum(s.reward for s in trace.steps))


def test_same_seed_same_trace():
    a, _ = _episode(11)
    b, _ = _episode(11)
    assert [s.action for s in a.steps] == [s.action for s in b.steps]
    assert [s.observation for s in a.steps] == [s.observation for s in b.steps]


def test_belief_conditions_on_observations_exactly():
    from popddl.belief import ExactBelief

    model = Tiger()
    rng = np.random.default_rng(2)
    world = ModelEnvironment(model, model.true_initial_state(rng), np.random.default_rng(3))
    agent = Agent(model, ExactBelief.initial(model), make_policy(), rng)
    trace = run_episode(agent, world, max_steps=2)
    heard = [s.observation for s in trace.steps]
    right = 0.85 ** heard.count("hear-right") * 0.15 ** heard.count("hear-left")
    left = 0.15 ** heard.count("hear-right") * 0.85 ** heard.count("hear-left")
    states, probs = (
        agent.belief.distribution()
        if hasattr(agent.belief, "distribution")
        else (agent.belief.states, agent.belief.probs)
    )
    p_right = float(sum(p for s, p in zip(states[:, 0], probs, strict=True) if int(s) & 1))
    assert p_right == pytest.approx(right / (right + left), abs=1e-9)


def test_dirichlet_posterior_moves_with_observed_modes():
    ad = DirichletAdaptation(pseudo_count=10.0)  # explicit: the test checks the arithmetic
    ad.register("pick(right)", [1.0, 0.0])
    assert ad.mean("pick(right)")[0] == pytest.approx(0.99 / 1.0, rel=1e-2)
    for _ in range(3):
        ad.observe("pick(right)", 1)
    mean = ad.mean("pick(right)")
    # alpha = 10 * (0.990, 0.0099) + (0, 3)
    assert mean[0] == pytest.approx(10 * 0.99 / 1.0 / 13, rel=1e-2)
    assert ad.counts("pick(right)").tolist() == pytest.approx([0.0, 3.0])
    steps, values = ad.trace("pick(right)", 0)
    assert steps == [0, 1, 2, 3] and values == sorted(values, reverse=True)
    with pytest.raises(KeyError):
        ad.observe("unknown", 0)
    with pytest.raises(ValueError):
        ad.observe("pick(right)", 5)


class LiteralTiger(Tiger):
    """Tiger with literal observables, as a compiled model names them."""

    def observable_names(self):
        return ["hear_left()", "hear_right()"]

    def encode_observation(self, literals):
        pos = [lit for lit in literals if not lit.startswith("not ")]
        return {"hear_left()": 0, "hear_right()": 1}.get(pos[0], 2) if pos else 2


def test_execute_with_a_feedback_script_including_bad_feedback(tmp_path):
    script = tmp_path / "feedback.json"
    script.write_text(
        json.dumps(
            [
                {"success": True, "observations": ["hear_right()"]},
                {
                    "success": True,
                    "observations": ["hear_middle()"],
                },  # unknown literal: asked again
                {"succes": True},  # a misspelt key: asked again
                {"success": "yes", "observations": []},  # malformed: asked again
                {"success": True, "observations": ["(hear_right)"]},
                {"success": True, "observations": []},
            ]
        )
    )
    model = LiteralTiger()
    rng = np.random.default_rng(0)
    messages = []
    log = execute(
        model,
        ParticleBelief.initial(model, 200, rng),
        make_policy(),
        ScriptFeedback(script),
        rng,
        log_path=tmp_path / "log" / "steps.jsonl",
        say=messages.append,
    )
    text = "\n".join(messages)
    assert "unknown observable literal 'hear_middle()'" in text
    # listening cannot fail, so "success" may be left out, but not misspelt
    assert "unexpected keys in feedback entry" in text
    assert "'success' must be true or false" in text
    assert text.count("the step is asked again") == 3
    lines = [json.loads(x) for x in (tmp_path / "log" / "steps.jsonl").read_text().splitlines()]
    assert [r["action"] for r in lines] == ["listen", "listen", "open-left"]
    assert lines[1]["feedback"]["source"].endswith("entry 5")
    assert lines[1]["observation"] == "hear-right"
    assert all("planning_time" in r and "belief" in r for r in lines)
    assert lines == log.records


def test_execute_stops_cleanly_when_the_script_runs_out(tmp_path):
    script = tmp_path / "f.json"
    script.write_text("[]")
    model = LiteralTiger()
    rng = np.random.default_rng(0)
    out = []
    log = execute(
        model,
        ParticleBelief.initial(model, 50, rng),
        make_policy(),
        ScriptFeedback(script),
        rng,
        say=out.append,
    )
    assert log.records == [] and "no more feedback" in out[-1]


def test_console_feedback_reads_literals():
    answers = iter(["y", "hear_left(), not obs_in(a,b)"])
    data, _where = ConsoleFeedback(ask=lambda _: next(answers)).next("listen")
    assert data == {"success": True, "observations": ["hear_left()", "not obs_in(a,b)"]}
    assert parse_literal("(not (obs_in a b))") == (False, "obs_in(a,b)")
    assert parse_literal("!obs_in(a, b)") == (False, "obs_in(a,b)")
