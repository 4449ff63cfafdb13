"""The POMDPX reader: TBL entries with * and -, uniform/identity, fullyObs, located errors."""

from __future__ import annotations

import numpy as np
import pytest

from popddl.diagnostics import PopddlError
from popddl.interop.factored import flatten
from popddl.interop.pomdpx import parse_pomdpx, write_pomdpx_text

# Two state variables (a fully observed position with NumValues, a hidden switch), one
# observation variable, two reward functions, a joint initial belief.
DOC = """<?xml version="1.0"?>
<pomdpx version="0.1" id="toy">
<Discount>9.0e-1</Discount>
<Variable>
  <StateVar vnamePrev="pos_0" vnameCurr="pos_1" fullyObs="true"><NumValues>3</NumValues></StateVar>
  <StateVar vnamePrev="sw_0" vnameCurr="sw_1"><ValueEnum>off on</ValueEnum></StateVar>
  <ObsVar vname="lamp"><ValueEnum>dark lit</ValueEnum></ObsVar>
  <ActionVar vname="act"><ValueEnum>right stay</ValueEnum></ActionVar>
  <RewardVar vname="r_move"/>
  <RewardVar vname="r_goal"/>
</Variable>
<InitialStateBelief>
  <CondProb><Var>pos_0 sw_0</Var><Parent>null</Parent>
    <Parameter type="TBL"><Entry><Instance>- -</Instance>
      <ProbTable>0.25 0.25 0.5 0 0 0</ProbTable></Entry></Parameter></CondProb>
</InitialStateBelief>
<StateTransitionFunction>
  <CondProb><Var>pos_1</Var><Parent>act pos_0</Parent><Parameter type="TBL">
    <Entry><Instance>stay - -</Instance><ProbTable>identity</ProbTable></Entry>
    <Entry><Instance>right - -</Instance><ProbTable>0 1 0  0 0 1  0 0 1</ProbTable></Entry>
  </Parameter></CondProb>
  <CondProb><Var>sw_1</Var><Parent>act sw_0</Parent><Parameter type="TBL">
    <Entry><Instance>* * -</Instance><ProbTable>uniform</ProbTable></Entry>
    <Entry><Instance>stay on on</Instance><ProbTable>1</ProbTable></Entry>
    <Entry><Instance>stay on off</Instance><ProbTable>0</ProbTable></Entry>
  </Parameter></CondProb>
</StateTransitionFunction>
<ObsFunction>
  <CondProb><Var>lamp</Var><Parent>sw_1</Parent><Parameter type="TBL">
    <Entry><Instance>off -</Instance><ProbTable>0.9 0.1</ProbTable></Entry>
    <Entry><Instance>on -</Instance><ProbTable>2e-1 8E-1</ProbTable></Entry>
  </Parameter></CondProb>
</ObsFunction>
<RewardFunction>
  <Func><Var>r_move</Var><Parent>act</Parent><Parameter type="TBL">
    <Entry><Instance>right</Instance><ValueTable>-1</ValueTable></Entry></Parameter></Func>
  <Func><Var>r_goal</Var><Parent>pos_0 sw_0</Parent><Parameter type="TBL">
    <Entry><Instance>s2 *</Instance><ValueTable>5</ValueTable></Entry>
    <Entry><Instance>s2 on</Instance><ValueTable>10</ValueTable></Entry></Parameter></Func>
</RewardFunction>
</pomdpx>
"""


def test_features_read_into_tables():
    spec = parse_pomdpx(DOC, "toy.pomdpx")
    assert spec.discount == 0.9 and spec.actions == ["right", "stay"]
    assert spec.states[0].values == ["s0", "s1", "s2"] and spec.states[0].observed
    m = flatten(spec)
    assert m.num_states == 6  # pos (3) x switch (2), pos most significant
    assert np.allclose(m.b0, [0.25, 0.25, 0.5, 0, 0, 0])
    T = m.dense_transitions()
    right, stay = 0, 1
    # stay: position identity; the switch stays on, else uniform
    assert np.allclose(T[stay, 1], [0, 1, 0, 0, 0, 0])  # (s0, on) -> (s0, on)
    assert np.allclose(T[stay, 0], [0.5, 0.5, 0, 0, 0, 0])
    assert np.allclose(T[right, 0], [0, 0, 0.5, 0.5, 0, 0])
    assert np.allclose(T[right, 4], [0, 0, 0, 0, 0.5, 0.5])
    R = m.expected_rewards()
    assert np.allclose(R[right], [-1, -1, -1, -1, 4, 9]) and np.allclose(R[stay, 4:], [5, 10])
    # observation = (lamp, position): the position is fully observed
    assert m.num_observations == 6
    z = m.Z[stay, 3]  # successor (s1, on)
    names = [m.observation_name(o) for o in np.flatnonzero(z > 0)]
    assert names == ["lamp=dark pos_0=s1", "lamp=lit pos_0=s1"]
    assert np.allclose(z[z > 0], [0.2, 0.8])


def test_writer_reads_back_the_same_model():
    spec = parse_pomdpx(DOC, "toy.pomdpx")
    back = parse_pomdpx(write_pomdpx_text(spec), "rt.pomdpx")
    a, b = flatten(spec), flatten(back)
    assert np.allclose(a.dense_transitions(), b.dense_transitions())
    assert np.allclose(a.Z, b.Z) and np.allclose(a.b0, b.b0)
    assert np.allclose(a.expected_rewards(), b.expected_rewards())
    assert back.states[0].observed and back.discount == 0.9


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize("old,new,code,needle", [
    ("<Instance>off -</Instance>", "<Instance>of -</Instance>", "F103", "<Instance>of -"),
    ("0.9 0.1", "0.9 0.1 0.3", "F104", "0.9 0.1 0.3"),
    ("0.9 0.1", "0.9 0.2", "F106", "<Var>lamp</Var>"),
    ("0.9 0.1", "0.9 x", "F108", "0.9 x"),
    ("0.9 0.1", "1.9 -0.9", "F105", "1.9 -0.9"),
    ("<Parent>sw_1</Parent>", "<Parent>sw_2</Parent>", "F102", "<Parent>sw_2"),
    ('type="TBL"><Entry><Instance>- -', 'type="DD"><Entry><Instance>- -', "F107", 'type="DD"'),
    ("<Discount>9.0e-1</Discount>", "<Discount>2</Discount>", "F109", "<Discount>"),
    ("</ObsFunction>", "</ObsFunctio>", "F100", "</ObsFunctio>"),
])
def test_errors_are_located(old, new, code, needle):
    text = DOC.replace(old, new, 1)
    assert text != DOC
    with pytest.raises(PopddlError) as exc:
        parse_pomdpx(text, "toy.pomdpx")
    d = exc.value.diagnostics[0]
    assert d.code == code, d.format()
    assert d.file == "toy.pomdpx" and d.line == _line_of(text, needle) and d.column >= 1
    assert d.expected


def test_entities_are_refused():
    text = DOC.replace('<?xml version="1.0"?>',
                       '<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY a "aaaa">]>')
    with pytest.raises(PopddlError) as exc:
        parse_pomdpx(text, "toy.pomdpx")
    assert exc.value.diagnostics[0].code == "F107"
