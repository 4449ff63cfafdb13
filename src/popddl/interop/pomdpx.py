"""POMDPX (APPL/SARSOP, the C++ DESPOT's ``despot_pomdpx``): reader and writer.

Reader: ``<Discount>``, ``<Variable>`` (``StateVar`` with ``vnamePrev``/``vnameCurr``/
``fullyObs``, ``ObsVar``, ``ActionVar``, ``RewardVar``; values by ``ValueEnum`` or
``NumValues``, the latter named ``s0 s1 ...``), ``InitialStateBelief``,
``StateTransitionFunction``, ``ObsFunction`` and ``RewardFunction`` with ``TBL``
parameters: ``Entry`` / ``Instance`` (value names, ``*`` for every value, ``-`` for "the
table lists every value here, row-major") and ``ProbTable`` / ``ValueTable`` (numbers in
any float notation, ``uniform``, ``identity``). Entries apply in order, a later one
overriding. Decision-diagram parameters (``type="DD"``) are reported, not read.

The XML is read with expat (no DTD, no entities: a file that declares one is refused) so
every diagnostic carries the line and column of its element. Codes ``F1xx``: F100 not
well-formed XML, F101 a missing or unexpected element, F102 an unknown variable, F103 an
unknown value, F104 a wrong count of numbers, F105 a probability outside [0, 1], F106 a
row that is not a distribution, F107 an unsupported construct, F108 a bad number,
F109 a bad discount, F110 a variable declared twice. Warning F150: a row that sums to 1
within 1e-4 is renormalized.

Writer: one ``CondProb`` per state and observation variable and one ``Func`` per reward
table; per action, the parents on which a row does not depend are written ``*``, the
child ``-``.
"""

from __future__ import annotations

import itertools
import re
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.interop.factored import FactoredPOMDP, Table, Variable

TOL_SILENT = 1e-9
TOL_RENORMALIZE = 1e-4
MAX_TABLE = 50_000_000


@dataclass
class _El:
    tag: str
    attrs: dict
    line: int
    column: int
    children: list = field(default_factory=list)
    text: str = ""
    text_line: int = 0
    text_column: int = 0

    def find(self, tag: str) -> _El | None:
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag: str) -> list[_El]:
        return [c for c in self.children if c.tag == tag]


def _parse_xml(data: bytes, path: str) -> _El:
    p = xml.parsers.expat.ParserCreate()
    stack: list[_El] = []
    root: list[_El] = []

    def refuse(*_a):
        raise PopddlError(Diagnostic(
            "error", "F107", "DTDs and entities are not accepted in a POMDPX file", file=path,
            line=p.CurrentLineNumber, column=p.CurrentColumnNumber + 1,
            expected="plain XML", found="a DOCTYPE or ENTITY declaration"))

    def start(tag, attrs):
        el = _El(tag, dict(attrs), p.CurrentLineNumber, p.CurrentColumnNumber + 1)
        if stack:
            stack[-1].children.append(el)
        else:
            root.append(el)
        stack.append(el)

    def end(tag):
        stack.pop()

    def chars(text):
        el = stack[-1]
        if not el.text.strip() and text.strip():
            el.text_line, el.text_column = p.CurrentLineNumber, p.CurrentColumnNumber + 1
        el.text += text

    p.StartElementHandler = start
    p.EndElementHandler = end
    p.CharacterDataHandler = chars
    p.StartDoctypeDeclHandler = refuse
    p.EntityDeclHandler = refuse
    try:
        p.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise PopddlError(Diagnostic(
            "error", "F100", f"not well-formed XML ({xml.parsers.expat.ErrorString(exc.code)})",
            file=path, line=exc.lineno, column=exc.offset + 1,
            expected="well-formed XML")) from None
    return root[0]


class _Reader:
    def __init__(self, root: _El, path: str):
        self.path = path
        self.root = root
        self.warnings: list[Diagnostic] = []

    def err(self, code, msg, el: _El, expected=None, found=None, text=False) -> PopddlError:
        line = el.text_line if text and el.text_line else el.line
        col = el.text_column if text and el.text_line else el.column
        return PopddlError(Diagnostic("error", code, msg, file=self.path, line=line, column=col,
                                      expected=expected, found=found))

    def need(self, parent: _El, tag: str) -> _El:
        el = parent.find(tag)
        if el is None:
            raise self.err("F101", f"<{parent.tag}> has no <{tag}>", parent,
                           expected=f"a <{tag}> element", found="none")
        return el

    # ---------------------------------------------------------------------------------
    def read(self) -> FactoredPOMDP:
        root = self.root
        if root.tag != "pomdpx":
            raise self.err("F101", "not a POMDPX file", root, expected="<pomdpx>",
                           found=f"<{root.tag}>")
        disc = self.need(root, "Discount")
        try:
            gamma = float(disc.text.strip())
        except ValueError:
            raise self.err("F109", "bad discount", disc, expected="a number in [0, 1]",
                           found=repr(disc.text.strip()), text=True) from None
        if not 0.0 <= gamma <= 1.0:
            raise self.err("F109", "bad discount", disc, expected="a number in [0, 1]",
                           found=f"{gamma:g}", text=True)
        self.variables(self.need(root, "Variable"))
        transitions = self.cond_probs(self.need(root, "StateTransitionFunction"), "transition")
        init = self.cond_probs(self.need(root, "InitialStateBelief"), "initial")
        obs_el = root.find("ObsFunction")
        observations = self.cond_probs(obs_el, "observation") if obs_el is not None else []
        rew_el = root.find("RewardFunction")
        rewards = self.funcs(rew_el) if rew_el is not None else []
        by_child = {}
        for t, el in transitions:
            if t.child in by_child:
                raise self.err("F110", "a state variable has two transition tables", el,
                               expected="one <CondProb> per variable")
            by_child[t.child] = t
        trans_list = []
        for i, v in enumerate(self.states):
            if ("s'", i) not in by_child:
                raise self.err("F101", f"no transition table for '{v.curr_name}'",
                               self.need(root, "StateTransitionFunction"),
                               expected=f"a <CondProb> with <Var>{v.curr_name}</Var>")
            trans_list.append(by_child[("s'", i)])
        obs_by = {t.child: t for t, _ in observations}
        obs_list = []
        for j, v in enumerate(self.obs):
            if ("o", j) not in obs_by:
                raise self.err("F101", f"no observation table for '{v.name}'",
                               obs_el if obs_el is not None else root,
                               expected=f"a <CondProb> with <Var>{v.name}</Var>")
            obs_list.append(obs_by[("o", j)])
        initial = []
        covered: set[int] = set()
        for t, _el in init:
            vars_ = [i for _, i in t.child_list]
            covered.update(vars_)
            initial.append((vars_, t.values))
        for i in range(len(self.states)):
            if i not in covered:
                raise self.err("F101", f"no initial belief for '{self.states[i].name}'",
                               self.need(root, "InitialStateBelief"),
                               expected=f"a <CondProb> with <Var>{self.states[i].name}</Var>")
        name = (root.attrs.get("id") or Path(self.path).stem or "pomdpx")
        return FactoredPOMDP(
            name=name, discount=gamma, states=self.states, actions=self.actions,
            observations=self.obs, transitions=trans_list, observation_tables=obs_list,
            rewards=[t for t, _ in rewards], initial=initial, source=self.path, fmt="pomdpx",
            diagnostics=self.warnings)

    def values_of(self, el: _El) -> list[str]:
        enum = el.find("ValueEnum")
        if enum is not None:
            vals = enum.text.split()
            if not vals or len(set(vals)) != len(vals):
                raise self.err("F101", "a <ValueEnum> needs distinct values", enum,
                               expected="distinct value names", found=repr(enum.text.strip()),
                               text=True)
            return vals
        num = el.find("NumValues")
        if num is not None:
            try:
                n = int(num.text.strip())
            except ValueError:
                n = 0
            if n < 1:
                raise self.err("F108", "bad <NumValues>", num, expected="a positive integer",
                               found=repr(num.text.strip()), text=True)
            return [f"s{i}" for i in range(n)]
        raise self.err("F101", f"<{el.tag}> has no values", el,
                       expected="<ValueEnum> or <NumValues>", found="neither")

    def variables(self, el: _El) -> None:
        self.states: list[Variable] = []
        self.obs: list[Variable] = []
        self.actions: list[str] = []
        self.action_name: str | None = None
        self.reward_names: set[str] = set()
        self.refs: dict[str, tuple[str, int]] = {}
        for c in el.children:
            if c.tag == "StateVar":
                prev, curr = c.attrs.get("vnamePrev"), c.attrs.get("vnameCurr")
                if not prev or not curr:
                    raise self.err("F101", "a <StateVar> needs vnamePrev and vnameCurr", c,
                                   expected="both attributes")
                full = c.attrs.get("fullyObs", "false").strip().lower() == "true"
                self._declare(prev, ("s", len(self.states)), c)
                self._declare(curr, ("s'", len(self.states)), c)
                self.states.append(Variable(prev, self.values_of(c), curr, full))
            elif c.tag == "ObsVar":
                name = c.attrs.get("vname")
                if not name:
                    raise self.err("F101", "an <ObsVar> needs vname", c, expected="vname")
                self._declare(name, ("o", len(self.obs)), c)
                self.obs.append(Variable(name, self.values_of(c)))
            elif c.tag == "ActionVar":
                name = c.attrs.get("vname")
                if self.action_name is not None:
                    raise self.err("F107", "more than one <ActionVar>", c,
                                   expected="one action variable")
                if not name:
                    raise self.err("F101", "an <ActionVar> needs vname", c, expected="vname")
                self._declare(name, ("a", 0), c)
                self.action_name = name
                self.actions = self.values_of(c)
            elif c.tag == "RewardVar":
                name = c.attrs.get("vname")
                if not name:
                    raise self.err("F101", "a <RewardVar> needs vname", c, expected="vname")
                self._declare(name, ("r", len(self.reward_names)), c)
                self.reward_names.add(name)
            else:
                raise self.err("F101", f"unexpected <{c.tag}> in <Variable>", c,
                               expected="StateVar, ObsVar, ActionVar or RewardVar")
        if not self.states:
            raise self.err("F101", "no <StateVar>", el, expected="at least one state variable")
        if self.action_name is None:
            self.actions = ["noop"]  # a model without choices: one implicit action

    def _declare(self, name: str, ref, el: _El) -> None:
        if name in self.refs:
            raise self.err("F110", f"variable '{name}' declared twice", el,
                           expected="distinct variable names")
        self.refs[name] = ref

    def size(self, ref) -> int:
        kind, i = ref
        if kind == "a":
            return len(self.actions)
        if kind in ("s", "s'"):
            return self.states[i].size
        return self.obs[i].size

    def value_names(self, ref) -> list[str]:
        kind, i = ref
        if kind == "a":
            return self.actions
        if kind in ("s", "s'"):
            return self.states[i].values
        return self.obs[i].values

    # ---------------------------------------------------------------------------------
    def _names(self, el: _El, allowed: set[str], what: str) -> list:
        out = []
        text = el.text.split()
        if text == ["null"]:
            return []
        for name in text:
            ref = self.refs.get(name)
            if ref is None:
                raise self.err("F102", f"unknown variable '{name}' in <{el.tag}>", el,
                               expected=f"a declared variable name ({what})", found=name,
                               text=True)
            if ref[0] not in allowed:
                raise self.err("F107", f"'{name}' cannot be a {what} here", el,
                               expected=what, found=f"{name} ({_kind(ref[0])})", text=True)
            out.append(ref)
        return out

    def cond_probs(self, section: _El, role: str):
        out = []
        for cp in section.children:
            if cp.tag != "CondProb":
                raise self.err("F101", f"unexpected <{cp.tag}> in <{section.tag}>", cp,
                               expected="<CondProb>")
            var_el = self.need(cp, "Var")
            par_el = self.need(cp, "Parent")
            child_kinds = {"transition": {"s'"}, "initial": {"s"}, "observation": {"o"}}[role]
            parent_kinds = {"transition": {"a", "s"}, "initial": set(),
                            "observation": {"a", "s'"}}[role]
            children = self._names(var_el, child_kinds, f"{role} variable")
            if not children:
                raise self.err("F101", "<Var> names no variable", var_el,
                               expected="a variable name")
            if len(children) > 1 and role != "initial":
                raise self.err("F107", "a joint table over several variables", var_el,
                               expected="one variable per <CondProb> (outside the initial "
                                        "belief)", found=var_el.text.strip(), text=True)
            parents = self._names(par_el, parent_kinds, "parent") if parent_kinds else (
                self._names(par_el, set(), "parent"))
            values = self.parameter(cp, [*parents, *children], len(children), prob=True)
            self.check_rows(values, len(parents), cp, role)
            t = Table(list(parents), values, children[0] if len(children) == 1 else None,
                      (self.path, cp.line, cp.column))
            t.child_list = children  # type: ignore[attr-defined]
            out.append((t, cp))
        return out

    def funcs(self, section: _El):
        out = []
        for fn in section.children:
            if fn.tag != "Func":
                raise self.err("F101", f"unexpected <{fn.tag}> in <RewardFunction>", fn,
                               expected="<Func>")
            var_el = self.need(fn, "Var")
            names = var_el.text.split()
            if len(names) != 1 or names[0] not in self.reward_names:
                raise self.err("F102", "<Var> of a reward <Func> must be a RewardVar", var_el,
                               expected="a declared RewardVar", found=var_el.text.strip(),
                               text=True)
            par_el = self.need(fn, "Parent")
            parents = self._names(par_el, {"a", "s", "s'", "o"}, "parent")
            values = self.parameter(fn, parents, 0, prob=False)
            out.append((Table(list(parents), values, None, (self.path, fn.line, fn.column)),
                        fn))
        return out

    def parameter(self, owner: _El, axes: list, n_children: int, prob: bool) -> np.ndarray:
        param = self.need(owner, "Parameter")
        ptype = param.attrs.get("type", "TBL").strip()
        if ptype != "TBL":
            raise self.err("F107", f"parameter type '{ptype}' is not supported", param,
                           expected='type="TBL"', found=f'type="{ptype}"')
        shape = tuple(self.size(r) for r in axes)
        if int(np.prod(shape, dtype=np.int64)) > MAX_TABLE:
            raise self.err("F107", "table too large", param, expected=f"<= {MAX_TABLE} entries",
                           found=str(int(np.prod(shape, dtype=np.int64))))
        table = np.zeros(shape)
        tag = "ProbTable" if prob else "ValueTable"
        for entry in param.children:
            if entry.tag != "Entry":
                raise self.err("F101", f"unexpected <{entry.tag}> in <Parameter>", entry,
                               expected="<Entry>")
            inst = self.need(entry, "Instance")
            tab = self.need(entry, tag)
            keys = inst.text.split()
            if len(keys) != len(axes):
                raise self.err("F104", "wrong number of values in <Instance>", inst,
                               expected=f"{len(axes)} (parents then variable)",
                               found=str(len(keys)), text=True)
            index, dash_axes = [], []
            for ax, (key, ref) in enumerate(zip(keys, axes, strict=True)):
                if key == "*":
                    index.append(np.arange(shape[ax]))
                elif key == "-":
                    index.append(np.arange(shape[ax]))
                    dash_axes.append(ax)
                else:
                    names = self.value_names(ref)
                    if key in names:
                        index.append(np.array([names.index(key)]))
                    elif re.fullmatch(r"s\d+", key) and int(key[1:]) < shape[ax]:
                        index.append(np.array([int(key[1:])]))
                    else:
                        raise self.err("F103", f"unknown value '{key}' in <Instance>", inst,
                                       expected=f"one of {' '.join(names[:8])}"
                                                + (" ..." if len(names) > 8 else "")
                                                + ", * or -", found=key, text=True)
            words = tab.text.split()
            dash_shape = [shape[ax] for ax in dash_axes]
            block = self.block(words, dash_shape, tab, prob, dash_axes, axes)
            # broadcast the block: '-' axes take its values, '*' and named axes repeat it
            sub = np.ix_(*index)
            target_shape = tuple(len(ix) for ix in index)
            expand = np.ones(target_shape)
            view_shape = [1] * len(axes)
            for k, ax in enumerate(dash_axes):
                view_shape[ax] = dash_shape[k]
            table[sub] = expand * block.reshape(view_shape)
        return table

    def block(self, words, dash_shape, tab: _El, prob: bool, dash_axes, axes) -> np.ndarray:
        n = int(np.prod(dash_shape, dtype=np.int64)) if dash_shape else 1
        if words == ["uniform"]:
            if not prob or not dash_axes or dash_axes[-1] != len(axes) - 1:
                raise self.err("F107", "'uniform' needs '-' on the variable", tab,
                               expected="a '-' in the last position", text=True)
            return np.full(dash_shape, 1.0 / dash_shape[-1])
        if words == ["identity"]:
            if (not prob or len(dash_axes) < 2 or dash_axes[-1] != len(axes) - 1
                    or dash_shape[-1] != dash_shape[-2]):
                raise self.err("F107", "'identity' needs '-' on a parent and the variable, "
                               "of the same size", tab,
                               expected="'- -' in the last two positions", text=True)
            eye = np.eye(dash_shape[-1])
            return np.broadcast_to(eye, dash_shape).copy()
        try:
            vals = np.array([float(w) for w in words])
        except ValueError:
            bad = next(w for w in words if not _is_float(w))
            raise self.err("F108", f"bad number in <{tab.tag}>", tab, expected="a number",
                           found=repr(bad), text=True) from None
        if len(vals) != n:
            raise self.err("F104", f"wrong number of values in <{tab.tag}>", tab,
                           expected=f"{n} numbers (one per combination of the '-' values)",
                           found=str(len(vals)), text=True)
        if prob and (np.any(vals < 0) or np.any(vals > 1 + TOL_SILENT)):
            bad = vals[(vals < 0) | (vals > 1 + TOL_SILENT)][0]
            raise self.err("F105", "probability outside [0, 1]", tab, expected="0 <= p <= 1",
                           found=f"{bad:g}", text=True)
        return vals.reshape(dash_shape) if dash_shape else vals.reshape(())

    def check_rows(self, values: np.ndarray, n_parents: int, cp: _El, role: str) -> None:
        axes = tuple(range(n_parents, values.ndim))
        sums = values.sum(axis=axes)
        off = np.abs(sums - 1.0)
        if np.all(off <= TOL_SILENT):
            return
        if np.all(off <= TOL_RENORMALIZE):
            self.warnings.append(Diagnostic(
                "warning", "F150", f"a {role} row sums to 1 only within {TOL_RENORMALIZE:g}; "
                "renormalized", file=self.path, line=cp.line, column=cp.column))
            values /= np.expand_dims(sums, axes)
            return
        bad = np.argwhere(off > TOL_RENORMALIZE)[0]
        raise self.err("F106", f"a {role} table row is not a distribution", cp,
                       expected="probabilities summing to 1 for every parent assignment",
                       found=f"sum {sums[tuple(bad)]:.9g} at parent values {tuple(int(x) for x in bad)}")


def _kind(k: str) -> str:
    return {"a": "the action", "s": "a previous state variable",
            "s'": "a current state variable", "o": "an observation variable",
            "r": "a reward variable"}[k]


def _is_float(w: str) -> bool:
    try:
        float(w)
    except ValueError:
        return False
    return True


def parse_pomdpx(data: bytes | str, path: str = "<string>") -> FactoredPOMDP:
    if isinstance(data, str):
        data = data.encode("utf-8")
    return _Reader(_parse_xml(data, path), path).read()


def read_pomdpx(path) -> FactoredPOMDP:
    p = str(path)
    return parse_pomdpx(Path(p).read_bytes(), p)


# ---------------------------------------------------------------------------------------
# Writer

_XML_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-.]*\Z")


def _num(x: float) -> str:
    x = float(x)
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _safe(names: list[str], prefix: str) -> list[str]:
    ok = all(_XML_NAME.match(n) and n not in ("*", "-", "null") for n in names) and len(
        set(names)) == len(names)
    return list(names) if ok else [f"{prefix}{i}" for i in range(len(names))]


def _entries(lines: list[str], t: Table, names_of, tag: str, n_children: int) -> None:
    """Entries of a table: per action value (when the action is a parent), the parents the
    rows do not depend on as ``*``, the child (if any) as ``-``."""
    vals = t.values
    parents = t.parents
    npar = len(parents)
    a_axis = next((k for k, p in enumerate(parents) if p[0] == "a"), None)
    groups = [None] if a_axis is None else range(vals.shape[a_axis])
    for g in groups:
        sub = vals if g is None else np.take(vals, [g], axis=a_axis)
        relevant = []
        for ax in range(npar):
            if ax == a_axis:
                continue
            first = np.take(sub, [0], axis=ax)
            if not np.allclose(sub, first, rtol=0, atol=0):
                relevant.append(ax)
        ranges = [range(sub.shape[ax]) if ax in relevant else [None] for ax in range(npar)]
        for combo in itertools.product(*ranges):
            keys, index = [], []
            for ax, c in enumerate(combo):
                if ax == a_axis:
                    keys.append(names_of(parents[ax])[g])
                    index.append(0)
                elif c is None:
                    keys.append("*")
                    index.append(0)
                else:
                    keys.append(names_of(parents[ax])[c])
                    index.append(c)
            row = sub[tuple(index)]
            if n_children:
                keys += ["-"] * n_children
                text = " ".join(_num(x) for x in np.ravel(row))
            else:
                if float(row) == 0.0 and tag == "ValueTable":
                    continue
                text = _num(float(row))
            lines.append(f"<Entry><Instance>{' '.join(keys)}</Instance>"
                         f"<{tag}>{text}</{tag}></Entry>")


def write_pomdpx_text(m: FactoredPOMDP, description: str | None = None) -> str:
    """POMDPX text of a :class:`FactoredPOMDP` (lossless for what the reader produces)."""
    from xml.sax.saxutils import escape

    S = len(m.states)
    prev = _safe([v.name for v in m.states], "x")
    curr = [(v.curr_name or f"{p}_next") for v, p in zip(m.states, prev, strict=True)]
    if not all(_XML_NAME.match(c) for c in curr) or len(set(prev + curr)) != 2 * S:
        prev = [f"x{i}_0" for i in range(S)]
        curr = [f"x{i}_1" for i in range(S)]
    svals = [_safe(v.values, "s") for v in m.states]
    onames = _safe([v.name for v in m.observations], "obs")
    if set(onames) & set(prev + curr):
        onames = [f"obs{j}" for j in range(len(m.observations))]
    ovals = [_safe(v.values, "o") for v in m.observations]
    acts = _safe(m.actions, "a")

    def names_of(ref):
        kind, i = ref
        if kind == "a":
            return acts
        if kind in ("s", "s'"):
            return svals[i]
        return ovals[i]

    def var(ref):
        kind, i = ref
        return {"a": "action", "s": prev[i] if kind == "s" else None,
                "s'": curr[i] if kind == "s'" else None,
                "o": onames[i] if kind == "o" else None}[kind]

    out = ["<?xml version='1.0' encoding='ISO-8859-1'?>",
           "<pomdpx version='0.1' id='" + escape(re.sub(r"[^A-Za-z0-9_\-]", "_", m.name)) +
           "' xmlns:xsi='http://www.w3.org/2001/XMLSchema-instance' "
           "xsi:noNamespaceSchemaLocation='pomdpx.xsd'>",
           f"<Description>{escape(description or 'written by popddl')}</Description>",
           f"<Discount>{_num(m.discount)}</Discount>", "<Variable>"]
    for i, v in enumerate(m.states):
        obs = "true" if v.observed else "false"
        out.append(f'<StateVar vnamePrev="{prev[i]}" vnameCurr="{curr[i]}" fullyObs="{obs}">'
                   f"<ValueEnum>{' '.join(svals[i])}</ValueEnum></StateVar>")
    for j in range(len(m.observations)):
        out.append(f'<ObsVar vname="{onames[j]}"><ValueEnum>{" ".join(ovals[j])}</ValueEnum>'
                   "</ObsVar>")
    out.append(f'<ActionVar vname="action"><ValueEnum>{" ".join(acts)}</ValueEnum></ActionVar>')
    if m.rewards:
        out.append('<RewardVar vname="reward"/>')
    out.append("</Variable>")

    def cond(t: Table, child_names: list[str]):
        parents = " ".join(var(p) for p in t.parents) or "null"
        out.append(f"<CondProb><Var>{' '.join(child_names)}</Var><Parent>{parents}</Parent>"
                   '<Parameter type="TBL">')
        _entries(out, t, names_of, "ProbTable", len(child_names))
        out.append("</Parameter></CondProb>")

    out.append("<InitialStateBelief>")
    for vars_, table in m.initial:
        text = " ".join(_num(x) for x in np.ravel(np.asarray(table)))
        out.append(f"<CondProb><Var>{' '.join(prev[i] for i in vars_)}</Var>"
                   "<Parent>null</Parent><Parameter type=\"TBL\">"
                   f"<Entry><Instance>{' '.join('-' for _ in vars_)}</Instance>"
                   f"<ProbTable>{text}</ProbTable></Entry></Parameter></CondProb>")
    out.append("</InitialStateBelief>")
    out.append("<StateTransitionFunction>")
    for i, t in enumerate(m.transitions):
        cond(_with_action(t, len(m.actions)), [curr[i]])
    out.append("</StateTransitionFunction>")
    if m.observation_tables:
        out.append("<ObsFunction>")
        for j, t in enumerate(m.observation_tables):
            cond(_with_action(t, len(m.actions)), [onames[j]])
        out.append("</ObsFunction>")
    if m.rewards:
        out.append("<RewardFunction>")
        for t in m.rewards:
            t = _with_action(t, len(m.actions))
            parents = " ".join(var(p) for p in t.parents) or "null"
            out.append(f"<Func><Var>reward</Var><Parent>{parents}</Parent>"
                       '<Parameter type="TBL">')
            _entries(out, t, names_of, "ValueTable", 0)
            out.append("</Parameter></Func>")
        out.append("</RewardFunction>")
    out.append("</pomdpx>")
    return "\n".join(out) + "\n"


def _with_action(t: Table, n_actions: int) -> Table:
    """The table with the action as its first parent (DESPOT reads tables that way)."""
    if any(p[0] == "a" for p in t.parents):
        return t
    vals = np.broadcast_to(t.values, (n_actions, *t.values.shape))
    return Table([("a", 0), *t.parents], np.ascontiguousarray(vals), t.child, t.where)


def write_pomdpx(path, m: FactoredPOMDP, **kw) -> None:
    from popddl.util.io import atomic_write_text

    atomic_write_text(path, write_pomdpx_text(m, **kw))
