"""The public conformance suite (tests/data/pomdp-files) and the round trips of `convert`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from popddl.cli import main
from popddl.ground import load_model
from popddl.interop.factored import flatten
from popddl.interop.from_model import flat_model
from popddl.interop.pomdp import parse_pomdp, read_pomdp, write_pomdp_text
from popddl.interop.pomdpx import read_pomdpx
from popddl.lang import parse_file
from popddl.solvers.conformance import check_model

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "pomdp-files"
FILES = sorted(DATA.glob("*.pomdp"))
EXAMPLES = [
    ("examples/tiger/domain.pddl", "examples/tiger/problem.pddl"),
    ("examples/tiger/domain-last-action.pddl", "examples/tiger/problem-last-action.pddl"),
    ("examples/tiger-classic/domain.pddl", "examples/tiger-classic/problem.pddl"),
    ("examples/hidden-item/domain.pddl", "examples/hidden-item/problem.pddl"),
    ("examples/hidden-item/domain.pddl", "examples/hidden-item/problem-oneof.pddl"),
]


def test_the_suite_is_there_with_its_provenance():
    assert len(FILES) >= 9
    text = (DATA / "PROVENANCE.md").read_text()
    for f in FILES:
        assert f"| {f.name} |" in text, f"{f.name} has no provenance row"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_file_reads_and_its_distributions_check(path):
    spec = read_pomdp(path)
    assert all(not d.is_error for d in spec.diagnostics)
    flat = flatten(spec)
    T = flat.dense_transitions()
    assert np.allclose(T.sum(axis=2), 1.0, atol=1e-12)
    assert np.allclose(flat.Z.sum(axis=2), 1.0, atol=1e-12)
    assert np.all(T >= 0) and np.all(flat.Z >= 0)
    assert np.isclose(flat.b0.sum(), 1.0) and 0 < flat.discount <= 1
    # the protocol's own promises (step agrees with successors, observe with likelihoods)
    assert check_model(flat, np.random.default_rng(0)) == []


def _reachable(T: np.ndarray, b0: np.ndarray) -> np.ndarray:
    seen = b0 > 0
    while True:
        nxt = seen | (T[:, seen, :].sum(axis=(0, 1)) > 0)
        if (nxt == seen).all():
            return seen
        seen = nxt


def _constants(domain_path: Path, type_suffix: str) -> list[str]:
    d = parse_file(domain_path).domains[0]
    types = [t.name for t in d.types if t.name.endswith(type_suffix)]
    return [c.name for c in d.constants if c.type == types[0]]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_pomdp_to_popddl_to_pomdp_gives_equal_tables(path, tmp_path):
    f1 = flatten(read_pomdp(path))
    out = tmp_path / "pddl"
    assert main(["convert", str(path), "--to", "po-pddl", "--out", str(out)]) == 0
    assert main(["check", str(out / "domain.pddl"), str(out / "problem.pddl")]) == 0
    rt = tmp_path / "rt.pomdp"
    assert main(["convert", str(out / "domain.pddl"), str(out / "problem.pddl"), "--to",
                 "pomdp", "--out", str(rt), "--discount", repr(f1.discount)]) == 0
    f2 = flatten(read_pomdp(rt))
    assert f2.discount == f1.discount
    # names: state i of the file is the i-th constant of the state type, and so on
    sconst = _constants(out / "domain.pddl", "state-value")
    oconst = _constants(out / "domain.pddl", "obs-value")
    d = parse_file(out / "domain.pddl").domains[0]
    assert [a.name for a in d.actions] == [f2.action_name(a) for a in range(f2.num_actions)]
    T1 = f1.dense_transitions()
    live = np.flatnonzero(_reachable(T1, f1.b0))
    names2 = f2.state_names
    assert sorted(names2) == sorted(sconst[i] for i in live)
    perm = np.array([names2.index(sconst[i]) for i in live])
    T2 = f2.dense_transitions()
    assert np.allclose(T1[:, live][:, :, live], T2[:, perm][:, :, perm], atol=1e-12)
    assert np.allclose(f1.b0[live], f2.b0[perm], atol=1e-12)
    assert np.allclose(f1.expected_rewards()[:, live], f2.expected_rewards()[:, perm],
                       atol=1e-9)
    onames2 = [f2.observation_name(o) for o in range(f2.num_observations)]
    for k, c in enumerate(oconst):
        z1 = f1.Z[:, live, k]
        if c in onames2:
            assert np.allclose(z1, f2.Z[:, perm, onames2.index(c)], atol=1e-12)
        else:  # an observation that never occurs in a reachable state is not enumerated
            assert np.all(z1 == 0)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_pomdp_writer_reads_back_to_the_same_tables(path):
    f1 = flatten(read_pomdp(path))
    f2 = flatten(parse_pomdp(write_pomdp_text(f1), "rt.pomdp"))
    assert np.allclose(f1.dense_transitions(), f2.dense_transitions())
    assert np.allclose(f1.Z, f2.Z) and np.allclose(f1.b0, f2.b0)
    assert np.allclose(f1.expected_rewards(), f2.expected_rewards())
    assert f1.state_names == f2.state_names or f2.state_names[0] == "s0"


def _atom_sets_from_roundtrip(m2, spec, domain2: Path):
    """Map a state of the model read back from POMDPX to the original atoms' words."""
    d = parse_file(domain2).domains[0]
    preds = [p.name for p in d.predicates]
    consts_by_type: dict[str, list[str]] = {}
    for c in d.constants:
        consts_by_type.setdefault(c.type, []).append(c.name)
    types = [p.params[0].type for p in d.predicates]

    def words(state):
        out = set()
        for atom in m2.atoms_of(state):
            pred, const = atom.strip("()").split()
            i = preds.index(pred)
            value = spec.states[i].values[consts_by_type[types[i]].index(const)]
            if value in ("false", "none"):
                continue
            out.add(spec.states[i].name if value == "true" else value)
        return frozenset(out)

    return words


@pytest.mark.parametrize("domain,problem", [*EXAMPLES, ("rocksample", None)],
                         ids=lambda x: str(x))
def test_popddl_to_pomdpx_to_popddl_gives_equal_tables(domain, problem, tmp_path):
    if domain == "rocksample":
        out = tmp_path / "rs"
        subprocess.run([sys.executable, str(ROOT / "examples/rocksample/generate.py"), "3", "2",
                        "--out", str(out)], check=True, capture_output=True)
        domain, problem = out / "domain.pddl", out / "problem.pddl"
    else:
        domain, problem = ROOT / domain, ROOT / problem
    m1 = load_model(domain, problem)
    f1 = flat_model(m1, 0.95)
    x = tmp_path / "m.pomdpx"
    assert main(["convert", str(domain), str(problem), "--to", "pomdpx", "--out", str(x)]) == 0
    spec = read_pomdpx(x)
    assert len(spec.states) >= 1
    back = tmp_path / "back"
    assert main(["convert", str(x), "--to", "po-pddl", "--out", str(back)]) == 0
    assert main(["check", str(back / "domain.pddl"), str(back / "problem.pddl")]) == 0
    m2 = load_model(back / "domain.pddl", back / "problem.pddl")
    f2 = flat_model(m2, 0.95)
    assert f2.num_states == f1.num_states
    states1 = [frozenset("-".join(a.strip("()").split()) for a in m1.atoms_of(np.array([s])))
               for s in _flat_states(m1, f1)]
    words2 = _atom_sets_from_roundtrip(m2, spec, back / "domain.pddl")
    states2 = [words2(np.array([s])) for s in _flat_states(m2, f2)]
    assert sorted(map(sorted, states1)) == sorted(map(sorted, states2))
    perm = np.array([states2.index(s) for s in states1])
    acts1 = [f1.action_name(a) for a in range(f1.num_actions)]
    acts2 = [f2.action_name(a) for a in range(f2.num_actions)]
    aperm = np.array([acts2.index(a) for a in acts1])
    T1, T2 = f1.dense_transitions(), f2.dense_transitions()[aperm]
    assert np.allclose(T1, T2[:, perm][:, :, perm], atol=1e-12)
    assert np.allclose(f1.b0, f2.b0[perm], atol=1e-12)
    assert np.allclose(f1.expected_rewards(), f2.expected_rewards()[aperm][:, perm], atol=1e-9)
    # observations: f1's names are the POMDPX values; f2 reports the constants for them
    obs_type = next(p.params[0].type for p in parse_file(back / "domain.pddl").domains[0]
                    .observables)
    consts = [c.name for c in parse_file(back / "domain.pddl").domains[0].constants
              if c.type == obs_type]
    names1 = [f1.observation_name(o) for o in range(f1.num_observations)]
    assert f2.num_observations == f1.num_observations
    for o2 in range(f2.num_observations):
        const = f2.observation_name(o2)  # the constant of the observed value
        o1 = names1.index(spec.observations[0].values[consts.index(const)])
        assert np.allclose(f1.Z[:, :, o1], f2.Z[aperm][:, perm, o2], atol=1e-12)


def _flat_states(model, flat):
    """The packed states of ``model`` in the order of ``flat``'s flat indices."""
    from popddl.solvers.bounds import StateIndex

    return StateIndex.reachable(model, 100_000).states[:, 0] if model.state_words == 1 else (
        pytest.fail("wide states"))


def test_despot_pomdpx_files():
    src = Path(os.environ.get("POPDDL_DESPOT_SRC", "/work/ext/despot-src"))
    data = src / "examples" / "pomdpx_models" / "data"
    if not (data / "Tiger.pomdpx").exists():
        pytest.skip(f"no DESPOT checkout at {src} (its POMDPX files are not redistributable)")
    from popddl.solvers.exact import HSVISolver
    from tests.interop.test_pomdp_reader import _tiger_value_independent

    tiger = flatten(read_pomdpx(data / "Tiger.pomdpx"))
    sol = HSVISolver(tiger, tiger.discount, 1e-3).solve()
    assert abs(sol.value - _tiger_value_independent()) < 0.01
    tag = flatten(read_pomdpx(data / "tag.pomdpx"))
    assert tag.num_states == 870 and tag.num_actions == 5
    assert np.allclose(tag.Z.sum(axis=2), 1.0)
