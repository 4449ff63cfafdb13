"""Cassandra's ``.pomdp`` format (pomdp-solve, SARSOP, POMDPFiles.jl): reader and writer.

The reader covers the whole grammar of Cassandra's specification: the preamble
(``discount:``, ``values: reward|cost``, ``states:`` / ``actions:`` / ``observations:`` as a
count or a list of names, ``start:`` as a vector, ``uniform`` or one state,
``start include:`` / ``start exclude:``), and ``T:``, ``O:``, ``R:`` entries in every form
(single entry, row, matrix) with ``*`` wildcards, ``uniform``, ``identity`` (and ``reset``
for a transition row, read as the start distribution), numbers in any float notation.
Entries apply in file order, a later one overriding an earlier one. ``values: cost``
negates every reward on reading (the model maximizes reward; the writer negates back).

Errors are located (file:line:column) with codes ``F0xx``:
F001 unreadable character, F002 unexpected token, F003 unknown name, F004 index out of
range, F005 wrong count of numbers, F006 a probability outside [0, 1], F007 a row that is
not a distribution, F008 a section given twice, F009 a missing section, F010 a bad
discount, F011 a bad ``values:``, F012 a bad ``start``, F013 ``identity`` on a non-square
table, F014 too large to tabulate. Warning F050: a row summing to 1 within 1e-4 but not
1e-9 (rounded entries such as 0.333333) is renormalized.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.interop.factored import FactoredPOMDP, Table, Variable

TOL_SILENT = 1e-9
TOL_RENORMALIZE = 1e-4
MAX_DENSE = 60_000_000  # entries of the largest dense table the reader builds

_TOKEN = re.compile(
    r"""(?P<ws>[ \t\r]+)|(?P<nl>\n)|(?P<comment>\#[^\n]*)|(?P<colon>:)|(?P<star>\*)
    |(?P<number>[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![A-Za-z_\-.\d]))
    |(?P<name>[A-Za-z_\d][A-Za-z0-9_\-.]*)""",
    re.VERBOSE,
)
_SECTIONS = {"discount", "values", "states", "actions", "observations", "start", "T", "O", "R"}


@dataclass(frozen=True, slots=True)
class Tok:
    kind: str  # colon | star | number | name | eof
    text: str
    line: int
    column: int


def _tokenize(text: str, path: str) -> list[Tok]:
    out: list[Tok] = []
    pos, line, col = 0, 1, 1
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise PopddlError(Diagnostic(
                "error", "F001", "unreadable character", file=path, line=line, column=col,
                expected="a name, a number, ':' or '*'", found=repr(text[pos])))
        kind = m.lastgroup
        s = m.group()
        if kind == "nl":
            line, col = line + 1, 1
        else:
            if kind not in ("ws", "comment"):
                out.append(Tok(kind, s, line, col))
            col += len(s)
        pos = m.end()
    out.append(Tok("eof", "end of file", line, col))
    return out


class _Reader:
    def __init__(self, text: str, path: str):
        self.path = path
        self.toks = _tokenize(text, path)
        self.i = 0
        self.warnings: list[Diagnostic] = []
        self.seen: dict[str, Tok] = {}
        self.discount: float | None = None
        self.values = "reward"
        self.names: dict[str, list[str] | None] = {"states": None, "actions": None,
                                                    "observations": None}
        self.start: np.ndarray | None = None
        self.T = self.Z = self.R = None

    # ---------------------------------------------------------------------------------
    def err(self, code, msg, tok: Tok, expected=None, found=None) -> PopddlError:
        return PopddlError(Diagnostic("error", code, msg, file=self.path, line=tok.line,
                                      column=tok.column, expected=expected,
                                      found=found if found is not None else _show(tok)))

    def peek(self, k: int = 0) -> Tok:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def next(self) -> Tok:
        t = self.peek()
        self.i += 1
        return t

    def expect_colon(self, after: str) -> None:
        t = self.next()
        if t.kind != "colon":
            raise self.err("F002", f"expected ':' after {after}", t, expected="':'")

    def at_section(self) -> bool:
        t = self.peek()
        if t.kind == "eof":
            return True
        if t.kind != "name" or t.text not in _SECTIONS:
            return False
        nxt = self.peek(1)
        if t.text == "start" and nxt.kind == "name" and nxt.text in ("include", "exclude"):
            return True
        return nxt.kind == "colon"

    # ---------------------------------------------------------------------------------
    def parse(self) -> None:
        while self.peek().kind != "eof":
            t = self.next()
            if t.kind != "name" or t.text not in _SECTIONS:
                raise self.err("F002", "expected a section", t,
                               expected="discount:, values:, states:, actions:, "
                                        "observations:, start:, T:, O: or R:")
            if t.text in ("T", "O", "R"):
                self.need_preamble(t)
                self.expect_colon(t.text)
                {"T": self.transition, "O": self.observation, "R": self.reward}[t.text](t)
                continue
            if t.text == "start" and self.peek().kind == "name" and self.peek().text in (
                    "include", "exclude"):
                mode = self.next().text
                self.expect_colon(f"start {mode}")
                self.start_set(t, mode)
                continue
            self.expect_colon(t.text)
            if t.text in self.seen and t.text != "start":
                raise self.err("F008", f"'{t.text}:' given twice", t,
                               expected="one", found=f"another at line {self.seen[t.text].line}")
            self.seen[t.text] = t
            if t.text == "discount":
                v = self.next()
                if v.kind != "number" or not 0.0 <= float(v.text) <= 1.0:
                    raise self.err("F010", "bad discount", v, expected="a number in [0, 1]")
                self.discount = float(v.text)
            elif t.text == "values":
                v = self.next()
                if v.kind != "name" or v.text not in ("reward", "cost"):
                    raise self.err("F011", "bad values:", v, expected="reward or cost")
                self.values = v.text
            elif t.text == "start":
                self.start_vector(t)
            else:
                self.name_list(t)

    def name_list(self, head: Tok) -> None:
        first = self.peek()
        if first.kind == "number" and self.peek(1).kind != "number" and self._is_int(first):
            self.next()
            n = int(first.text)
            if n <= 0:
                raise self.err("F002", f"'{head.text}:' needs a positive count", first,
                               expected="a count >= 1")
            names = [str(i) for i in range(n)]
        else:
            names = []
            while not self.at_section():
                t = self.next()
                if t.kind == "name" and self.peek().kind == "colon":
                    raise self.err("F002", f"unknown section '{t.text}:'", t,
                                   expected="discount:, values:, states:, actions:, "
                                            "observations:, start:, T:, O: or R:")
                if t.kind not in ("name", "number"):
                    raise self.err("F002", f"expected a name in '{head.text}:'", t,
                                   expected="a name")
                if t.text in names:
                    raise self.err("F002", f"'{t.text}' listed twice in '{head.text}:'", t,
                                   expected="distinct names")
                names.append(t.text)
            if not names:
                raise self.err("F002", f"'{head.text}:' lists nothing", self.peek(),
                               expected="a count or names")
        self.names[head.text] = names

    @staticmethod
    def _is_int(t: Tok) -> bool:
        return re.fullmatch(r"\+?\d+", t.text) is not None

    def need_preamble(self, t: Tok) -> None:
        for key in ("states", "actions", "observations"):
            if self.names[key] is None:
                raise self.err("F009", f"'{t.text}:' before '{key}:'", t,
                               expected=f"'{key}:' in the preamble")
        if self.T is None:
            S, A, nO = (len(self.names[k]) for k in ("states", "actions", "observations"))
            if A * S * S * max(nO, 1) > MAX_DENSE and A * S * S > MAX_DENSE:
                raise self.err("F014", "model too large for the dense .pomdp reader", t,
                               expected=f"|A||S|^2 <= {MAX_DENSE}", found=f"{A * S * S}")
            self.T = np.zeros((A, S, S))
            self.Tw = np.zeros((A, S, 2), dtype=np.int64)  # line, column of the last write
            self.Z = np.zeros((A, S, nO))
            self.Zw = np.zeros((A, S, 2), dtype=np.int64)
            # rewards are kept as (A, S, S', O) only when some entry needs it
            self.R = np.zeros((A, S, 1, 1))

    # ---------------------------------------------------------------------------------
    def ids(self, kind: str, allow_star: bool = True):
        """A name, an index or ``*`` -> a list of indices (with the token)."""
        t = self.next()
        names = self.names[kind]
        if t.kind == "star" and allow_star:
            return list(range(len(names))), t
        if t.kind == "name" and t.text in names:
            return [names.index(t.text)], t
        if t.kind == "number" and self._is_int(t):
            k = int(t.text)
            if t.text in names:
                return [names.index(t.text)], t
            if 0 <= k < len(names):
                return [k], t
            raise self.err("F004", f"{kind[:-1]} index out of range", t,
                           expected=f"0 .. {len(names) - 1}")
        if t.kind in ("name", "number"):
            raise self.err("F003", f"unknown {kind[:-1]} '{t.text}'", t,
                           expected=f"one of {_list(names)}")
        raise self.err("F002", f"expected a {kind[:-1]}", t, expected="a name, an index or '*'")

    def numbers(self, count: int | None, head: Tok, what: str):
        """Numbers up to the next section; ``uniform`` / ``identity`` / ``reset`` keywords."""
        vals, toks = [], []
        if count == 1 and self.peek().kind == "colon":
            self.next()  # ``T: a : s : s' : p`` (an extra colon, as POMDPFiles.jl writes)
        t = self.peek()
        if t.kind == "name" and t.text in ("uniform", "identity", "reset"):
            self.next()
            return t.text, t
        while not self.at_section() and self.peek().kind == "number":
            toks.append(self.next())
            vals.append(float(toks[-1].text))
        if not self.at_section():
            bad = self.peek()
            raise self.err("F002", f"expected a number in {what}", bad, expected="a number")
        if count is not None and len(vals) != count:
            where = toks[min(len(toks), count)] if len(toks) > count else (
                toks[0] if toks else self.peek())
            raise PopddlError(Diagnostic(
                "error", "F005", f"wrong number of values in {what}", file=self.path,
                line=head.line if not toks else where.line,
                column=head.column if not toks else where.column,
                expected=f"{count} numbers", found=f"{len(vals)}"))
        return np.array(vals), (toks[0] if toks else head)

    def check_probs(self, vals: np.ndarray, tok: Tok, what: str) -> None:
        if np.any(vals < 0) or np.any(vals > 1 + TOL_SILENT):
            bad = vals[(vals < 0) | (vals > 1 + TOL_SILENT)][0]
            raise self.err("F006", f"probability outside [0, 1] in {what}", tok,
                           expected="0 <= p <= 1", found=f"{bad:g}")

    # ---------------------------------------------------------------------------------
    def transition(self, head: Tok) -> None:
        acts, _ = self.ids("actions")
        S = len(self.names["states"])
        if self.peek().kind != "colon":
            vals, tok = self.numbers(S * S, head, "a T: matrix")
            if isinstance(vals, str):
                if vals == "uniform":
                    mat = np.full((S, S), 1.0 / S)
                elif vals == "identity":
                    mat = np.eye(S)
                else:
                    raise self.err("F002", "'reset' is only allowed for a row", tok,
                                   expected="uniform, identity or a matrix")
            else:
                self.check_probs(vals, tok, "T:")
                mat = vals.reshape(S, S)
            for a in acts:
                self.T[a] = mat
                self.Tw[a] = (tok.line, tok.column)
            return
        self.next()
        starts, _ = self.ids("states")
        if self.peek().kind != "colon":
            vals, tok = self.numbers(S, head, "a T: row")
            if isinstance(vals, str):
                if vals == "uniform":
                    row = np.full(S, 1.0 / S)
                elif vals == "reset":
                    row = self._start_or_uniform()
                else:
                    raise self.err("F013", "'identity' needs a whole matrix", tok,
                                   expected="T: action followed by identity")
            else:
                self.check_probs(vals, tok, "T:")
                row = vals
            for a in acts:
                for s in starts:
                    self.T[a, s] = row
                    self.Tw[a, s] = (tok.line, tok.column)
            return
        self.next()
        ends, _ = self.ids("states")
        vals, tok = self.numbers(1, head, "a T: entry")
        if isinstance(vals, str):
            raise self.err("F002", f"'{vals}' in a single T: entry", tok, expected="a number")
        self.check_probs(vals, tok, "T:")
        for a in acts:
            for s in starts:
                self.T[a, s, ends] = vals[0]
                self.Tw[a, s] = (tok.line, tok.column)

    def observation(self, head: Tok) -> None:
        acts, _ = self.ids("actions")
        S, nO = len(self.names["states"]), len(self.names["observations"])
        if self.peek().kind != "colon":
            vals, tok = self.numbers(S * nO, head, "an O: matrix")
            if isinstance(vals, str):
                if vals == "uniform":
                    mat = np.full((S, nO), 1.0 / nO)
                elif vals == "identity" and nO == S:
                    mat = np.eye(S)
                elif vals == "identity":
                    raise self.err("F013", "'identity' needs as many observations as states",
                                   tok, expected=f"{S} observations", found=str(nO))
                else:
                    raise self.err("F002", "'reset' is not an observation table", tok,
                                   expected="uniform, identity or a matrix")
            else:
                self.check_probs(vals, tok, "O:")
                mat = vals.reshape(S, nO)
            for a in acts:
                self.Z[a] = mat
                self.Zw[a] = (tok.line, tok.column)
            return
        self.next()
        ends, _ = self.ids("states")
        if self.peek().kind != "colon":
            vals, tok = self.numbers(nO, head, "an O: row")
            if isinstance(vals, str):
                if vals != "uniform":
                    raise self.err("F002", f"'{vals}' in an O: row", tok,
                                   expected="uniform or numbers")
                row = np.full(nO, 1.0 / nO)
            else:
                self.check_probs(vals, tok, "O:")
                row = vals
            for a in acts:
                for s in ends:
                    self.Z[a, s] = row
                    self.Zw[a, s] = (tok.line, tok.column)
            return
        self.next()
        obs, _ = self.ids("observations")
        vals, tok = self.numbers(1, head, "an O: entry")
        if isinstance(vals, str):
            raise self.err("F002", f"'{vals}' in a single O: entry", tok, expected="a number")
        self.check_probs(vals, tok, "O:")
        for a in acts:
            for s in ends:
                self.Z[a, s, obs] = vals[0]
                self.Zw[a, s] = (tok.line, tok.column)

    def _widen_rewards(self, need_end: bool, need_obs: bool) -> None:
        A, S = self.T.shape[:2]
        nO = self.Z.shape[2]
        ends = S if need_end or self.R.shape[2] > 1 else 1
        obs = nO if need_obs or self.R.shape[3] > 1 else 1
        if (ends, obs) != self.R.shape[2:]:
            self.R = np.ascontiguousarray(np.broadcast_to(self.R, (A, S, ends, obs)))

    def reward(self, head: Tok) -> None:
        S, nO = len(self.names["states"]), len(self.names["observations"])
        acts, _ = self.ids("actions")
        self.expect_colon("the action of R:")
        starts, _ = self.ids("states")
        if self.peek().kind != "colon":
            vals, tok = self.numbers(S * nO, head, "an R: matrix")
            if isinstance(vals, str):
                raise self.err("F002", f"'{vals}' in an R: matrix", tok, expected="numbers")
            self._widen_rewards(True, True)
            for a in acts:
                for s in starts:
                    self.R[a, s] = vals.reshape(S, nO)
            return
        self.next()
        ends, ends_tok = self.ids("states")
        if self.peek().kind != "colon":
            vals, tok = self.numbers(nO, head, "an R: row")
            if isinstance(vals, str):
                raise self.err("F002", f"'{vals}' in an R: row", tok, expected="numbers")
            self._widen_rewards(ends_tok.kind != "star", True)
            e = ends if self.R.shape[2] > 1 else [0]
            self.R[np.ix_(acts, starts, e)] = vals
            return
        self.next()
        obs, obs_tok = self.ids("observations")
        vals, tok = self.numbers(1, head, "an R: entry")
        if isinstance(vals, str):
            raise self.err("F002", f"'{vals}' in an R: entry", tok, expected="a number")
        self._widen_rewards(ends_tok.kind != "star", obs_tok.kind != "star")
        e = ends if self.R.shape[2] > 1 else [0]
        o = obs if self.R.shape[3] > 1 else [0]
        self.R[np.ix_(acts, starts, e, o)] = vals[0]

    # ---------------------------------------------------------------------------------
    def start_vector(self, head: Tok) -> None:
        if self.names["states"] is None:
            raise self.err("F009", "'start:' before 'states:'", head, expected="'states:' first")
        S = len(self.names["states"])
        t = self.peek()
        if t.kind == "name" and t.text == "uniform":
            self.next()
            self.start = np.full(S, 1.0 / S)
            return
        if t.kind == "name" or (t.kind == "number" and self._is_int(t) and S > 1
                                and self.peek(1).kind != "number"):
            idx, _ = self.ids("states", allow_star=False)
            self.start = np.zeros(S)
            self.start[idx] = 1.0
            return
        vals, tok = self.numbers(S, head, "start:")
        if isinstance(vals, str):
            raise self.err("F012", f"'{vals}' in start:", tok, expected="uniform or numbers")
        self.check_probs(vals, tok, "start:")
        self.start = self._normalized(vals, tok, "start:")
        self.start_tok = tok

    def start_set(self, head: Tok, mode: str) -> None:
        if self.names["states"] is None:
            raise self.err("F009", f"'start {mode}:' before 'states:'", head,
                           expected="'states:' first")
        S = len(self.names["states"])
        chosen = np.zeros(S, dtype=bool)
        while not self.at_section():
            idx, _ = self.ids("states", allow_star=False)
            chosen[idx] = True
        if not chosen.any():
            raise self.err("F012", f"'start {mode}:' lists no state", self.peek(),
                           expected="state names or indices")
        if mode == "exclude":
            chosen = ~chosen
        if not chosen.any():
            raise self.err("F012", "'start exclude:' excludes every state", head,
                           expected="at least one state left")
        self.start = chosen / chosen.sum()

    def _start_or_uniform(self) -> np.ndarray:
        S = len(self.names["states"])
        return self.start.copy() if self.start is not None else np.full(S, 1.0 / S)

    def _normalized(self, row: np.ndarray, tok, what: str) -> np.ndarray:
        total = row.sum()
        if abs(total - 1.0) <= TOL_SILENT:
            return row
        if abs(total - 1.0) <= TOL_RENORMALIZE:
            self.warnings.append(Diagnostic(
                "warning", "F050", f"{what} sums to {total:.9g}; renormalized",
                file=self.path, line=tok.line, column=tok.column, expected="a sum of 1"))
            return row / total
        raise PopddlError(Diagnostic(
            "error", "F007", f"{what} is not a distribution", file=self.path, line=tok.line,
            column=tok.column, expected="probabilities summing to 1", found=f"sum {total:.9g}"))

    def finish(self) -> FactoredPOMDP:
        end = self.peek()
        for key in ("discount", "states", "actions", "observations"):
            if key not in self.seen:
                raise self.err("F009", f"missing '{key}:'", end, expected=f"'{key}:'",
                               found="none")
        if self.T is None:
            self.need_preamble(end)
        states, actions, obs = (self.names[k] for k in ("states", "actions", "observations"))
        A, S = len(actions), len(states)
        # every row a distribution (located at the entry that last wrote it)
        for table, where, what in ((self.T, self.Tw, "T"), (self.Z, self.Zw, "O")):
            sums = table.sum(axis=2)
            off = np.abs(sums - 1.0)
            for a, s in zip(*np.nonzero(off > TOL_SILENT), strict=True):
                line, col = (int(x) for x in where[a, s])
                tok = Tok("number", "", line or end.line, col or end.column)
                label = f"{what}: {actions[a]} : {states[s]}"
                if not line:
                    raise PopddlError(Diagnostic(
                        "error", "F007", f"{label} is never given", file=self.path,
                        line=end.line, column=end.column,
                        expected="a distribution for every action and state",
                        found="all zeros"))
                table[a, s] = self._normalized(table[a, s], tok, label)
        b0 = self._start_or_uniform()
        sign = -1.0 if self.values == "cost" else 1.0
        R = self.R * sign
        model = FactoredPOMDP(
            name=_stem(self.path),
            discount=float(self.discount),
            states=[Variable("state", list(states))],
            actions=list(actions),
            observations=[Variable("obs", list(obs))],
            transitions=[Table([("a", 0), ("s", 0)], self.T, ("s'", 0))],
            observation_tables=[Table([("a", 0), ("s'", 0)], self.Z, ("o", 0))],
            rewards=[_reward_table(R)],
            initial=[([0], b0)],
            values=self.values,
            source=self.path,
            fmt="pomdp",
            diagnostics=list(self.warnings),
        )
        del A, S
        return model


def _reward_table(R: np.ndarray) -> Table:
    """``R (A, S, S' or 1, O or 1)`` -> a table over the parents it really has."""
    parents = [("a", 0), ("s", 0)]
    index: list = [slice(None), slice(None)]
    if R.shape[2] > 1:
        parents.append(("s'", 0))
        index.append(slice(None))
    else:
        index.append(0)
    if R.shape[3] > 1:
        parents.append(("o", 0))
        index.append(slice(None))
    else:
        index.append(0)
    return Table(parents, np.ascontiguousarray(R[tuple(index)]))


def _show(t: Tok) -> str:
    return "end of file" if t.kind == "eof" else repr(t.text)


def _list(names: list[str]) -> str:
    return ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")


def _stem(path: str) -> str:
    return Path(path).name.split(".")[0] or "pomdp"


def parse_pomdp(text: str, path: str = "<string>") -> FactoredPOMDP:
    r = _Reader(text, path)
    r.parse()
    return r.finish()


def read_pomdp(path) -> FactoredPOMDP:
    p = str(path)
    try:
        text = Path(p).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise PopddlError(Diagnostic("error", "F001", "not a UTF-8 text file", file=p,
                                     found=str(exc))) from None
    return parse_pomdp(text, p)


# ---------------------------------------------------------------------------------------
# Writer


def _num(x: float) -> str:
    x = float(x)
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


_NAME_OK = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*\Z")


def _names(names: list[str], prefix: str) -> list[str]:
    """Names the reader will read back as themselves (else ``prefix + index``)."""
    if all(_NAME_OK.match(n) and n not in _SECTIONS and n not in (
            "uniform", "identity", "reset", "include", "exclude", "reward", "cost")
           for n in names) and len(set(names)) == len(names):
        return list(names)
    return [f"{prefix}{i}" for i in range(len(names))]


def write_pomdp_text(flat, *, discount: float | None = None, values: str | None = None,
                     comment: str | None = None) -> str:
    """``.pomdp`` text of a :class:`popddl.interop.factored.FlatModel` (or anything with
    its dense views): one state per flat state, one observation per joint observation.

    Rewards are written per (action, state, successor) from the successor tables
    (``R: a : s : s' : * r``) and per state when they do not depend on the successor.
    """
    spec = flat.spec
    gamma = flat.discount if discount is None else discount
    vals = values or getattr(spec, "values", "reward") or "reward"
    sign = -1.0 if vals == "cost" else 1.0
    S, A, nO = flat.num_states, flat.num_actions, flat.num_observations
    states = _names(flat.state_names, "s")
    actions = _names([flat.action_name(a) for a in range(A)], "a")
    observations = _names([flat.observation_name(o) for o in range(nO)], "o")
    out = []
    if comment:
        out += [f"# {line}" for line in comment.splitlines()]
    out += [f"discount: {_num(gamma)}", f"values: {vals}",
            "states: " + " ".join(states), "actions: " + " ".join(actions),
            "observations: " + " ".join(observations)]
    b0 = flat.b0
    out.append("start: " + " ".join(_num(p) for p in b0))
    out.append("")
    sparse = S > 100
    for a in range(A):
        if sparse:
            for s in range(S):
                for j in np.flatnonzero(flat.prob[a, s] > 0):
                    out.append(f"T: {actions[a]} : {states[s]} : "
                               f"{states[int(flat.nxt[a, s, j])]} {_num(flat.prob[a, s, j])}")
            continue
        T = np.zeros((S, S))
        np.add.at(T, (np.repeat(np.arange(S), flat.nxt.shape[2]), flat.nxt[a].reshape(-1)),
                  flat.prob[a].reshape(-1))
        out.append(f"T: {actions[a]}")
        for s in range(S):
            out.append(" ".join(_num(p) for p in T[s]))
        out.append("")
    for a in range(A):
        if sparse:
            for s, o in zip(*np.nonzero(flat.Z[a] > 0), strict=True):
                out.append(f"O: {actions[a]} : {states[s]} : {observations[o]} "
                           f"{_num(flat.Z[a, s, o])}")
            continue
        out.append(f"O: {actions[a]}")
        for s in range(S):
            out.append(" ".join(_num(p) for p in flat.Z[a, s]))
        out.append("")
    # rewards
    for a in range(A):
        for s in range(S):
            nxt, prob, rew = flat.nxt[a, s], flat.prob[a, s], flat.rew[a, s]
            live = prob > 0
            r = rew[live]
            if len(r) == 0:
                continue
            if np.allclose(r, r[0], rtol=0, atol=0):
                if r[0] != 0:
                    out.append(f"R: {actions[a]} : {states[s]} : * : * {_num(sign * r[0])}")
                continue
            # per successor: the probability-weighted mean when a successor repeats
            per: dict[int, list[float]] = {}
            for j in np.flatnonzero(live):
                per.setdefault(int(nxt[j]), [0.0, 0.0])
                per[int(nxt[j])][0] += prob[j] * rew[j]
                per[int(nxt[j])][1] += prob[j]
            for e, (wr, w) in per.items():
                val = wr / w
                if val != 0:
                    out.append(f"R: {actions[a]} : {states[s]} : {states[e]} : * "
                               f"{_num(sign * val)}")
    return "\n".join(out) + "\n"


def write_pomdp(path, flat, **kw) -> None:
    from popddl.util.io import atomic_write_text

    atomic_write_text(path, write_pomdp_text(flat, **kw))
