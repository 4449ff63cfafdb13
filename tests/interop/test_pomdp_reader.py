"""The Cassandra .pomdp reader: grammar forms, wildcards, start forms, located errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from popddl.cli import main
from popddl.diagnostics import PopddlError
from popddl.interop.factored import flatten
from popddl.interop.pomdp import parse_pomdp

DATA = Path(__file__).parent.parent / "data" / "pomdp-files"

PRE = """discount: 0.9
values: reward
states: a b c
actions: go stay
observations: x y
"""


def flat(text: str):
    return flatten(parse_pomdp(text, "m.pomdp"))


def test_wildcards_rows_matrices_and_overrides():
    m = flat(PRE + """
T: * identity
T: go : a
0 1 0
T: go : b : c 1.0
T: go : b : b 0.0
T: go : c uniform
O: * uniform
O: go : * : x 0.25
O: go : * : y 7.5e-1
R: * : * : * : * -1
R: go : a : b : * 10
R: stay : c
1 2
3 4
5 6
""")
    T = m.dense_transitions()
    assert np.allclose(T[1], np.eye(3))
    assert np.allclose(T[0], [[0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]])
    assert np.allclose(m.Z[1], 0.5) and np.allclose(m.Z[0], [[0.25, 0.75]] * 3)
    R = m.expected_rewards()
    assert R[0, 0] == 10 and R[0, 1] == -1 and R[1, 0] == -1
    # stay in c goes to c (identity); reward row of c, expected over the observation 0.5/0.5
    assert np.isclose(R[1, 2], 5.5)
    assert np.isclose(m.discount, 0.9)


def test_counts_and_numeric_names():
    m = flat("discount: 0.5\nstates: 2\nactions: 1\nobservations: 1\nstart: 1\n"
             "T: 0\n1 0\n0 1\nO: 0 : * : 0 1\n")
    assert m.num_states == 2 and m.state_names == ["0", "1"]
    assert np.allclose(m.b0, [0, 1])


@pytest.mark.parametrize("start,b0", [
    ("start: 0.2 0.3 0.5", [0.2, 0.3, 0.5]),
    ("start: uniform", [1 / 3] * 3),
    ("start: b", [0, 1, 0]),
    ("start include: a c", [0.5, 0, 0.5]),
    ("start exclude: a", [0, 0.5, 0.5]),
    ("", [1 / 3] * 3),
])
def test_start_forms(start, b0):
    m = flat(PRE + start + "\nT: * identity\nO: * uniform\n")
    assert np.allclose(m.b0, b0)


def test_cost_values_are_negated():
    m = flat(PRE.replace("reward", "cost") + "T: * identity\nO: * uniform\nR: go : * : * : * 2\n")
    assert np.allclose(m.expected_rewards()[0], -2)
    assert m.spec.values == "cost"


def test_renormalized_row_is_a_located_warning():
    spec = parse_pomdp(PRE + "T: * : *\n0.333333 0.333333 0.333333\nO: * uniform\n", "m.pomdp")
    assert spec.diagnostics and spec.diagnostics[0].code == "F050"
    assert spec.diagnostics[0].line == 7
    assert np.allclose(flatten(spec).dense_transitions().sum(axis=2), 1)


@pytest.mark.parametrize("text,code,line,col", [
    (PRE + "T: go : a : q 1\n", "F003", 6, 13),
    (PRE + "T: go : a : 7 1\n", "F004", 6, 13),
    (PRE + "T: go\n1 0 0\n0 1 0\n", "F005", 7, 1),
    (PRE + "T: go : a : b 1.5\n", "F006", 6, 15),
    (PRE + "T: * identity\nT: go : a\n0.5 0.2 0.2\nO: * uniform\n", "F007", 8, 1),
    (PRE + "T: * identity\n", "F007", 7, 1),
    ("states: 2\nactions: 1\nobservations: 1\nT: * identity\nO: * uniform\n", "F009", 6, 1),
    ("discount: 1.5\n", "F010", 1, 11),
    (PRE + "T: go @\n", "F001", 6, 7),
    (PRE + "Q: go\n", "F002", 6, 1),
    (PRE + "O: go identity\n", "F013", 6, 7),
    (PRE + "discount: 0.5\n", "F008", 6, 1),
])
def test_errors_are_located(text, code, line, col):
    with pytest.raises(PopddlError) as exc:
        flat(text)
    d = exc.value.diagnostics[0]
    assert (d.code, d.file, d.line, d.column) == (code, "m.pomdp", line, col), d.format()
    assert d.expected


def test_cli_reports_a_located_error(tmp_path, capsys):
    bad = tmp_path / "bad.pomdp"
    bad.write_text(PRE + "T: go : a : q 1\n")
    assert main(["solve", str(bad), "--exact"]) == 1
    err = capsys.readouterr().err
    assert f"{bad}:6:13: error[F003]" in err and "Traceback" not in err


def test_symbolic_and_numeric_tiger_agree():
    a = flatten(parse_pomdp((DATA / "tiger.symbolic.pomdp").read_text(), "s"))
    b = flatten(parse_pomdp((DATA / "tiger.numeric.pomdp").read_text(), "n"))
    assert np.allclose(a.dense_transitions(), b.dense_transitions())
    assert np.allclose(a.Z, b.Z) and np.allclose(a.expected_rewards(), b.expected_rewards())


# ---------------------------------------------------------------------------------------
# The infinite-horizon value of Tiger, computed here independently


def _tiger_value_independent(gamma=0.95, acc=0.85, iters=400) -> float:
    """Alpha-vector value iteration on the one-dimensional Tiger belief p = P(right), each
    set (rounded to 1e-7) pruned to the lines highest at some of 2001 points of [0, 1];
    written from the problem statement alone (nothing from popddl)."""
    # actions: listen, open-left, open-right; states: left, right
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    hear = np.array([[acc, 1 - acc], [1 - acc, acc]])  # [state, obs]

    grid = np.linspace(0.0, 1.0, 2001)

    def envelope(vecs):
        # line: value(p) = (1 - p) v0 + p v1; keep the lines that are highest somewhere
        vecs = np.unique(np.round(vecs, 7), axis=0)
        vals = np.outer(1 - grid, vecs[:, 0]) + np.outer(grid, vecs[:, 1])
        return vecs[np.unique(np.argmax(vals, axis=1))]

    gam = np.zeros((1, 2))
    for _ in range(iters):
        g0 = hear[:, 0][None, :] * gam  # Z(o | s) alpha(s), listening keeps the state
        g1 = hear[:, 1][None, :] * gam
        listen = R[0] + gamma * (g0[:, None, :] + g1[None, :, :]).reshape(-1, 2)
        # opening resets the tiger to 1/2 - 1/2 and the observation says nothing
        opens = [R[a] + gamma * gam.mean(axis=1, keepdims=True) for a in (1, 2)]
        gam = envelope(np.vstack([listen, *opens]))
    return float(np.max(gam @ np.array([0.5, 0.5])))


def test_tiger_infinite_horizon_value_matches_independent_iteration(capsys):
    expected = _tiger_value_independent()
    assert abs(expected - 19.37) < 0.01
    assert main(["solve", str(DATA / "tiger.symbolic.pomdp"), "--exact", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["value"] - expected) < 0.01
    assert out["lower"] <= expected + 1e-6 <= out["upper"] + 2e-6
    assert out["converged"] and out["upper"] - out["lower"] <= out["tolerance"]
