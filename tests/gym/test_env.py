"""The Gymnasium environment: check_env, registration, a seeded random-agent loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="the optional extra popddl[gym]")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from popddl.gym import ENV_ID, PopddlEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TIGER = (ROOT / "examples/tiger/domain.pddl", ROOT / "examples/tiger/problem.pddl")
CLASSIC = ROOT / "tests/data/pomdp-files/tiger.symbolic.pomdp"


@pytest.mark.parametrize("args", [TIGER, (CLASSIC,)], ids=["po-pddl", "pomdp"])
def test_check_env_passes(args):
    check_env(PopddlEnv(*args), skip_render_check=False)


@pytest.mark.parametrize("env_id", [ENV_ID, f"popddl.gym:{ENV_ID}"])
def test_make_through_the_registry(env_id):
    env = gym.make(env_id, domain=str(TIGER[0]), problem=str(TIGER[1]), max_steps=5)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and info["action_mask"].tolist() == [1, 1, 1]
    assert env.unwrapped.action_names == ["(listen)", "(open d_left)", "(open d_right)"]


def _episode(env, seed):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    trace, total = [obs], 0.0
    while True:
        obs, r, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        trace.append(obs)
        total += r
        if term or trunc:
            return trace, total, term


def test_random_agent_loop_on_the_papers_tiger():
    env = PopddlEnv(*TIGER, max_steps=50)
    returns, ends = [], []
    for seed in range(20):
        trace, total, term = _episode(env, seed)
        assert all(env.observation_space.contains(o) for o in trace)
        returns.append(total)
        ends.append(term)
        assert _episode(env, seed)[0] == trace  # the same seed, the same episode
    assert all(ends)  # opening a door reaches the goal long before 50 steps
    # each return is some listens (-1 each) then one opening (+10 or -100)
    for r in returns:
        assert r in {10.0 - k for k in range(50)} | {-100.0 - k for k in range(50)}
    assert 0 < sum(r < -50 for r in returns) < 20  # both doors got opened in 20 episodes


def test_truncation_and_listening_accuracy_on_the_classic_tiger():
    env = PopddlEnv(CLASSIC, max_steps=400)
    env.reset(seed=1)
    listen = env.unwrapped.action_names.index("listen")
    names = env.unwrapped.observation_names
    right = 0
    for step in range(400):
        tiger = env.unwrapped.model.describe_state(env.unwrapped._state)
        obs, r, term, trunc, _ = env.step(listen)
        assert r == -1.0 and not term
        right += names[obs] == tiger
        assert trunc == (step == 399)
    assert abs(right / 400 - 0.85) < 0.06


def test_bad_actions_are_reported():
    env = PopddlEnv(CLASSIC)
    env.reset(seed=0)
    from popddl.diagnostics import PopddlError

    with pytest.raises(PopddlError):
        env.step(7)
