"""Mutated reference and example files that still parse either ground and compile into a
model whose distributions sum to 1 and whose kernels run, or fail with a PopddlError:
never another exception. (The checker is skipped on purpose, so grounding sees input the
checker would reject.)"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ground.helpers import OFFICIAL, example_pairs, reference_pairs
from popddl.diagnostics import PopddlError
from popddl.ground import check_model, compile_model, ground
from popddl.lang import parse_text

PAIRS = [*reference_pairs(), *example_pairs(), (str(OFFICIAL / "domain.pddl"), str(OFFICIAL / "problem_online.pddl"))]


def _mutate(text: str, rng: np.random.Generator) -> str:
    toks = re.findall(r"\(|\)|[^\s()]+", text)
    i, j = int(rng.integers(len(toks))), int(rng.integers(len(toks)))
    kind = int(rng.integers(4))
    if kind == 0:
        del toks[i]
    elif kind == 1:
        toks.insert(i, toks[j])
    elif kind == 2:
        toks[i], toks[j] = toks[j], toks[i]
    else:
        toks[i] = toks[j]
    return " ".join(toks)


def test_mutated_inputs_ground_or_fail_located():
    rng = np.random.default_rng(20261213)
    parsed = grounded = located = 0
    for _ in range(250):
        d, p = PAIRS[int(rng.integers(len(PAIRS)))]
        texts = [Path(d).read_text(), Path(p).read_text() if p else None]
        which = int(rng.integers(2)) if p else 0
        texts[which] = _mutate(texts[which], rng)
        try:
            pf = parse_text(texts[0], file="d.pddl")
            problem = pf.problems[0] if pf.problems else None
            if texts[1] is not None:
                pp = parse_text(texts[1], file="p.pddl")
                problem = pp.problems[0] if pp.problems else None
        except PopddlError:
            continue
        if not pf.domains:
            continue
        parsed += 1
        try:
            m = compile_model(ground(pf.domains[0], problem))
        except PopddlError as exc:
            assert exc.diagnostics and exc.diagnostics[0].code.startswith("G")
            located += 1
            continue
        grounded += 1
        assert check_model(m) == []
        s = m.initial_belief().sample(4, np.random.default_rng(1))
        m.applicable(s)
        seeds = np.arange(4, dtype=np.uint64)
        for a in range(min(m.num_actions, 4)):
            m.step(s, a, seeds)
        m.observe(s, -1, seeds)
    assert parsed > 40 and grounded > 10 and located > 0
