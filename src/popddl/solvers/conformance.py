"""A model conformance check: does a model keep the promises of ``popddl.model.protocol``?

Used by the tests on the hand-written models and usable on any compiled model:
``problems = check_model(model, rng)`` returns human-readable findings (empty when the
model conforms). It samples states reachable from b0 and checks shapes and dtypes, that
distributions sum to 1, that ``step`` is a deterministic function of (state, action, seed),
that ``observe`` and ``step`` agree with ``observation_likelihood`` (chi-square-free: a
frequency tolerance of ``tol``), and that ``step`` agrees with ``successors``.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds


def _rows_key(states: np.ndarray) -> list[bytes]:
    return [r.tobytes() for r in states]


def check_model(model, rng: np.random.Generator, *, states: int = 32, samples: int = 4000,
                tol: float = 0.03, walk: int = 3) -> list[str]:
    problems: list[str] = []
    W = model.state_words
    s = np.ascontiguousarray(model.initial_belief().sample(states, rng), dtype=np.uint64)
    if s.shape != (states, W) or s.dtype != np.uint64:
        problems.append(f"initial_belief().sample gave {s.shape} {s.dtype}, expected ({states}, {W}) uint64")
        return problems
    # walk a few random steps so later checks see more than b0
    for _ in range(walk):
        live = ~model.is_terminal(s)
        if not live.any():
            break
        a = int(rng.integers(model.num_actions))
        b = model.step(s, a, draw_seeds(rng, len(s)))
        s = np.where((live & ~b.terminal)[:, None], b.next_states, s)
    s = s[~model.is_terminal(s)]
    if len(s) == 0:
        return problems
    enumerable = hasattr(model, "successors")
    ok = model.applicable(s)
    if ok.shape != (len(s), model.num_actions) or ok.dtype != bool:
        problems.append(f"applicable gave {ok.shape} {ok.dtype}")
    for a in range(model.num_actions):
        seeds = draw_seeds(rng, len(s))
        b1 = model.step(s, a, seeds)
        b2 = model.step(s, a, seeds)
        name = model.action_name(a)
        if b1.next_states.shape != s.shape or b1.next_states.dtype != np.uint64:
            problems.append(f"{name}: step next_states {b1.next_states.shape} {b1.next_states.dtype}")
            continue
        if not (np.array_equal(b1.next_states, b2.next_states) and np.array_equal(b1.rewards, b2.rewards)
                and np.array_equal(b1.observations, b2.observations)):
            problems.append(f"{name}: step is not a function of (state, action, seed)")
        # likelihood of the sampled observation must be positive
        z = model.observation_likelihood(b1.next_states[:1], a, int(b1.observations[0]))
        if not z[0] > 0:
            problems.append(f"{name}: step sampled an observation of likelihood {z[0]}")
        state = s[:1]
        rep = np.repeat(state, samples, axis=0)
        batch = model.step(rep, a, draw_seeds(rng, samples))
        if enumerable:
            nxt, probs, rewards = model.successors(state, a)
            if abs(probs.sum() - 1.0) > 1e-9:
                problems.append(f"{name}: successors probabilities sum to {probs.sum()}")
            expected: dict[bytes, float] = {}
            for k in range(probs.shape[1]):
                if probs[0, k] > 0:
                    key = nxt[0, k].tobytes()
                    expected[key] = expected.get(key, 0.0) + probs[0, k]
            seen = {k: c / samples for k, c in Counter(_rows_key(batch.next_states)).items()}
            for key in set(expected) | set(seen):
                if abs(expected.get(key, 0.0) - seen.get(key, 0.0)) > tol:
                    problems.append(f"{name}: step and successors disagree on a successor "
                                    f"({seen.get(key, 0.0):.3f} sampled, {expected.get(key, 0.0):.3f} expected)")
                    break
            mean_r = float(np.sum(probs * rewards))
            spread = max(1.0, float(np.abs(rewards).max()))
            if abs(batch.rewards.mean() - mean_r) > tol * spread * 2:
                problems.append(f"{name}: mean sampled reward {batch.rewards.mean():.3f}, "
                                f"successors say {mean_r:.3f}")
        # observe agrees with observation_likelihood
        sp = batch.next_states[:1]
        for act in (a, INIT):
            obs = model.observe(np.repeat(sp, samples, axis=0), act, draw_seeds(rng, samples))
            ids, counts = np.unique(obs, return_counts=True)
            total = 0.0
            for o, c in zip(ids, counts, strict=True):
                z = float(model.observation_likelihood(sp, act, int(o))[0])
                total += z
                if abs(z - c / samples) > tol:
                    problems.append(f"{name if act == a else 'init'}: observation {o} sampled "
                                    f"{c / samples:.3f}, likelihood {z:.3f}")
            if enumerable:
                oid, op = model.observation_distribution(sp[0], act)
                if abs(op.sum() - 1.0) > 1e-9:
                    problems.append(f"observation_distribution sums to {op.sum()}")
                for o, p in zip(oid, op, strict=True):
                    z = float(model.observation_likelihood(sp, act, int(o))[0])
                    if abs(z - p) > 1e-9:
                        problems.append(f"observation_distribution {p} != likelihood {z}")
    return problems
