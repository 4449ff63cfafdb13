"""The pomdp_coder*-style baseline: the LLM writes the POMDP as Python, checked by coverage.

The model is given a small interface (below, ``INTERFACE``), the vocabulary of the
demonstrations and a representative subset of grounded demonstration records, and writes
four functions: an initial state sampler, a transition sampler, an observation sampler and
a reward. The program runs in a restricted namespace (no imports, no private attributes or frame
internals, a small set of builtins, a line budget per call): a guard against a model's
mistakes (an import, an endless loop), not a security boundary against hostile code. It is scored by coverage of
the records: a record is covered when the program reproduces its outcome within a fixed
Monte Carlo budget (rewards: within a tolerance). Uncovered records go back to the model
as mismatch feedback, for at most ``coverage_rounds`` rewrites; the program with the best
coverage (then the fewest mismatches) is kept.

At run time :class:`ProgramPlanner` keeps a particle belief propagated through the program's
transition, reweighted by its observation sampler, and picks actions by Monte Carlo
lookahead with random rollouts; it reports completion when the belief says the goal holds.

The records come from a learning run's artifacts (steps grounded to operators, the reviewed
state trajectories, the perceived readings, mean durations): the same structured data the
paper converts the scene-described demonstrations into.
"""

from __future__ import annotations

import ast
import json
import re
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from popddl.llm.errors import llm_error
from popddl.llm.messages import system_message, user_message
from popddl.llm.prompts import render

FUNCTIONS = ("sample_initial_state", "sample_next_state", "sample_observation", "reward")
FILENAME = "<pomdp-program>"

INTERFACE = '''\
# A state is a dict from every ground fact "predicate(obj1,obj2)" to True or False.
# An action is {"name": "<operator>", "args": ["obj1", ...]}.
# An observation is {"positive": [facts seen true], "negative": [facts seen false]};
#   a fact in neither list was not seen.
# rng has rng.random() -> float in [0, 1), rng.integers(low, high) -> int in [low, high)
#   and rng.choice(sequence) -> one item.

def sample_initial_state(rng) -> dict: ...
def sample_next_state(state: dict, action: dict, rng) -> dict: ...
def sample_observation(next_state: dict, action: dict, rng) -> dict: ...
def reward(state: dict, action: dict, next_state: dict) -> float: ...
'''

_SAFE_BUILTINS = {
    name: __builtins__[name] if isinstance(__builtins__, dict) else getattr(__builtins__, name)
    for name in ("abs", "all", "any", "bool", "dict", "enumerate", "filter", "float",
                 "frozenset", "int", "isinstance", "len", "list", "map", "max", "min", "range",
                 "reversed", "round", "set", "sorted", "str", "sum", "tuple", "zip",
                 "ValueError", "KeyError", "Exception")
}
# private attributes, and the frame/code/generator internals that lead back to our globals
_FORBIDDEN_PREFIXES = ("_", "f_", "gi_", "cr_", "ag_", "tb_", "co_")
_FORBIDDEN_NAMES = {"eval", "exec", "open", "compile", "globals", "locals", "vars", "getattr",
                    "setattr", "delattr", "input", "breakpoint", "help", "memoryview", "type",
                    "object", "super", "classmethod", "staticmethod", "property"}


class ProgramAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    code: str


class ProgramError(Exception):
    """The program broke a rule of the sandbox, ran out of budget, or raised."""


class SandboxRng:
    """The only randomness a program sees: a seeded Generator behind three methods."""

    def __init__(self, rng: np.random.Generator):
        self._rng = rng

    def random(self) -> float:
        return float(self._rng.random())

    def integers(self, low: int, high: int | None = None) -> int:
        return int(self._rng.integers(low, high))

    def choice(self, items):
        items = list(items)
        if not items:
            raise ValueError("choice from an empty sequence")
        return items[int(self._rng.integers(len(items)))]


def check_source(code: str) -> list[str]:
    """Problems that keep ``code`` out of the sandbox, in words for the model."""
    try:
        tree = ast.parse(code, filename=FILENAME)
    except SyntaxError as exc:
        return [f"syntax error at line {exc.lineno} column {exc.offset}: {exc.msg}"]
    problems = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", "?")
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            problems.append(f"line {line}: imports are not available (everything needed is "
                            "in the interface)")
        elif isinstance(node, ast.Attribute) and node.attr.startswith(_FORBIDDEN_PREFIXES):
            problems.append(f"line {line}: attribute {node.attr!r} is not allowed")
        elif isinstance(node, ast.Name) and (node.id.startswith("__") or node.id in _FORBIDDEN_NAMES):
            problems.append(f"line {line}: name {node.id!r} is not allowed")
        elif isinstance(node, (ast.Global, ast.Nonlocal, ast.ClassDef, ast.AsyncFunctionDef)):
            problems.append(f"line {line}: {type(node).__name__} is not allowed")
    defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    problems += [f"function {f} is missing" for f in FUNCTIONS if f not in defined]
    return problems


class Program:
    """A checked program, its four functions callable under a line budget."""

    def __init__(self, code: str, *, line_budget: int = 20_000):
        problems = check_source(code)
        if problems:
            raise ProgramError("; ".join(problems))
        self.code = code
        self.line_budget = line_budget
        namespace: dict[str, Any] = {"__builtins__": dict(_SAFE_BUILTINS)}
        self._call(lambda: exec(compile(code, FILENAME, "exec"), namespace))
        self.functions = {f: namespace[f] for f in FUNCTIONS}

    def _call(self, fn):
        budget = [self.line_budget]

        def local(frame, event, arg):
            if event == "line":
                budget[0] -= 1
                if budget[0] < 0:
                    raise ProgramError(f"more than {self.line_budget} lines run in one call "
                                       "(an endless loop?)")
            return local

        def tracer(frame, event, arg):
            return local if frame.f_code.co_filename == FILENAME else None

        old = sys.gettrace()
        sys.settrace(tracer)
        try:
            return fn()
        except ProgramError:
            raise
        except Exception as exc:  # the model's code failing is a finding, not a crash
            raise ProgramError(f"{type(exc).__name__}: {exc}") from None
        finally:
            sys.settrace(old)

    def initial(self, rng) -> dict:
        return self._state(self._call(lambda: self.functions["sample_initial_state"](rng)),
                           "sample_initial_state")

    def next_state(self, state, action, rng) -> dict:
        return self._state(self._call(
            lambda: self.functions["sample_next_state"](dict(state), dict(action), rng)),
            "sample_next_state")

    def observation(self, next_state, action, rng) -> dict:
        out = self._call(lambda: self.functions["sample_observation"](
            dict(next_state), dict(action), rng))
        if not isinstance(out, dict) or not all(
                isinstance(out.get(k, []), (list, tuple, set)) for k in ("positive", "negative")):
            raise ProgramError("sample_observation must return {'positive': [...], "
                               "'negative': [...]}")
        return {"positive": [str(x) for x in out.get("positive", [])],
                "negative": [str(x) for x in out.get("negative", [])]}

    def reward(self, state, action, next_state) -> float:
        value = self._call(lambda: self.functions["reward"](dict(state), dict(action),
                                                            dict(next_state)))
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ProgramError(f"reward must return a number, not {value!r}") from None

    @staticmethod
    def _state(value, where: str) -> dict:
        if not isinstance(value, dict):
            raise ProgramError(f"{where} must return a dict of facts, not {type(value).__name__}")
        return {str(k): bool(v) for k, v in value.items()}


# ---------------------------------------------------------------------------------------
# demonstration records


@dataclass
class Records:
    objects: dict[str, str]
    operators: list[dict]  # {"name", "params": [types], "kind"}
    facts: list[str]
    rewards: dict[str, float]  # operator -> reward (minus its mean duration)
    initial: list[dict] = field(default_factory=list)  # {"episode", "state"}
    transitions: list[dict] = field(default_factory=list)
    observations: list[dict] = field(default_factory=list)

    @property
    def total(self) -> int:
        return len(self.initial) + 2 * len(self.transitions) + len(self.observations)


def records_from_run(artifacts: dict) -> Records:
    """Grounded records from a learning run: each step's pre-state, action, outcome,
    post-state and readings, and each episode's initial state (the reviewed trajectory)."""
    grounding = artifacts["grounding"]
    review = artifacts["review"]
    concepts = artifacts["concepts"]
    models = {m.name: m for m in review.operators}
    trajs = {t.name: t for t in review.trajectories}
    objects: dict[str, str] = {}
    facts: dict[str, None] = {}
    records = Records(objects, [], [], {
        m.name: float(m.reward) for m in review.operators if m.reward is not None})
    records.operators = [{"name": o.name, "params": list(o.param_types), "kind": o.kind}
                         for o in concepts.operators]
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        if traj is None:
            continue
        objects.update(ep.objects)
        facts.update(dict.fromkeys(traj.facts))

        def state(t, traj=traj):
            true = set(traj.states[t])
            return {f: f in true for f in traj.facts}

        records.initial.append({"episode": ep.name, "state": state(0)})
        for t, s in enumerate(ep.steps, start=1):
            action = {"name": s.operator, "args": list(s.args)}
            records.transitions.append({
                "episode": ep.name, "step": s.index, "state": state(t - 1), "action": action,
                "outcome": "failure" if s.failed else "success", "next_state": state(t),
                "reward": records.rewards.get(s.operator, 0.0),
            })
            seen = {k: v for k, v in (s.visual or {}).items() if v is not None}
            if seen and models.get(s.operator) is not None:
                records.observations.append({
                    "episode": ep.name, "step": s.index, "next_state": state(t),
                    "action": action,
                    "observation": {"positive": sorted(k for k, v in seen.items() if v == 1),
                                    "negative": sorted(k for k, v in seen.items() if v == 0)},
                })
    records.facts = list(facts)
    return records


# ---------------------------------------------------------------------------------------
# coverage


@dataclass
class Coverage:
    covered: int
    total: int
    by_component: dict[str, tuple[int, int]]
    mismatches: list[dict]  # uncovered records with what the program produced

    @property
    def fraction(self) -> float:
        return self.covered / self.total if self.total else 1.0


def _diff(expected: dict, got: dict) -> dict:
    return {f: got.get(f) for f, v in expected.items() if got.get(f) != v}


def _best_of(draws: int, want: dict, produce) -> tuple[bool, object]:
    """Does one of ``draws`` calls of ``produce()`` match ``want``? Else the closest miss
    (fewest differing fields), or the program's error."""
    produced = None
    for _ in range(draws):
        try:
            got = produce()
        except ProgramError as exc:
            return False, f"error: {exc}"
        diff = _diff(want, got)
        if not diff:
            return True, None
        if produced is None or len(diff) < len(produced):
            produced = diff
    return False, produced


def _literals(obs: dict) -> dict:
    return {**{f: True for f in obs["positive"]}, **{f: False for f in obs["negative"]}}


def coverage(program: Program, records: Records, rng: np.random.Generator,
             samples: int = 20) -> Coverage:
    """How many records the program reproduces within ``samples`` draws each."""
    sandbox = SandboxRng(rng)
    by: dict[str, list[int]] = {k: [0, 0] for k in
                                ("initial", "transition", "observation", "reward")}
    mismatches: list[dict] = []

    def tally(kind, ok, record, produced):
        by[kind][1] += 1
        by[kind][0] += ok
        if not ok:
            mismatches.append({"component": kind, "record": record, "produced": produced})

    for rec in records.initial:
        # an initial state has the most to get right: twice the draws
        best, produced = _best_of(samples * 2, rec["state"], lambda: program.initial(sandbox))
        tally("initial", best, {"episode": rec["episode"], "expected": rec["state"]}, produced)
    for rec in records.transitions:
        best, produced = _best_of(
            samples, rec["next_state"],
            lambda rec=rec: program.next_state(rec["state"], rec["action"], sandbox))
        tally("transition", best, rec, produced)
        try:
            value = program.reward(rec["state"], rec["action"], rec["next_state"])
            ok = abs(value - rec["reward"]) <= 1e-3 * max(1.0, abs(rec["reward"]))
        except ProgramError as exc:
            value, ok = f"error: {exc}", False
        tally("reward", ok, {"episode": rec["episode"], "step": rec["step"],
                             "action": rec["action"], "expected": rec["reward"]}, value)
    for rec in records.observations:
        best, produced = _best_of(
            samples, _literals(rec["observation"]),
            lambda rec=rec: _literals(program.observation(rec["next_state"], rec["action"],
                                                          sandbox)))
        tally("observation", best, rec, produced)
    covered = sum(v[0] for v in by.values())
    total = sum(v[1] for v in by.values())
    return Coverage(covered, total, {k: (v[0], v[1]) for k, v in by.items()}, mismatches)


# ---------------------------------------------------------------------------------------
# learning the program


def _compact(value) -> str:
    """A record for the prompt: states as their true facts only (the rest are false)."""
    def slim(v):
        if isinstance(v, dict) and v and all(isinstance(x, bool) for x in v.values()):
            return {"true": sorted(k for k, x in v.items() if x)}
        if isinstance(v, dict):
            return {k: slim(x) for k, x in v.items()}
        return v
    return json.dumps(slim(value), sort_keys=True)


def _subset(items: list, n: int) -> list:
    """``n`` items spread evenly over the list (a representative subset, in order)."""
    if len(items) <= n:
        return list(items)
    return [items[round(i * (len(items) - 1) / (n - 1))] for i in range(n)] if n > 1 else items[:1]


@dataclass
class LearnedProgram:
    program: Program
    coverage: Coverage
    rounds: int
    history: list[float]  # coverage after each proposal


def learn_program(client, records: Records, rng: np.random.Generator, *,
                  coverage_rounds: int = 3, examples: int = 12, feedback: int = 8,
                  samples: int = 20, stage: str = "pomdp_coder") -> LearnedProgram:
    """Propose a program, then rewrite it from its uncovered records, at most
    ``coverage_rounds`` times; the best program by coverage (then mismatches) wins."""
    operators = "\n".join(f"- {o['name']}({', '.join(o['params'])}) [{o['kind']}], reward "
                          f"{records.rewards.get(o['name'], 0.0):g}" for o in records.operators)
    context = render(
        "pomdp_coder", interface=INTERFACE,
        objects="\n".join(f"- {o} - {t}" for o, t in sorted(records.objects.items())),
        facts="\n".join(records.facts), operators=operators,
        initial="\n".join(_compact(r["state"]) for r in _subset(records.initial, examples)),
        transitions="\n".join(_compact({k: r[k] for k in ("state", "action", "outcome",
                                                          "next_state")})
                              for r in _subset(records.transitions, examples)),
        observations="\n".join(_compact({k: r[k] for k in ("next_state", "action",
                                                           "observation")})
                               for r in _subset(records.observations, examples)),
    )

    def check(answer: ProgramAnswer) -> list[str]:
        problems = check_source(answer.code)
        if problems:
            return problems
        try:  # one call of each function, on the first records, must run
            program = Program(answer.code)
            sandbox = SandboxRng(np.random.default_rng(0))
            program.initial(sandbox)
            if records.transitions:
                rec = records.transitions[0]
                program.next_state(rec["state"], rec["action"], sandbox)
                program.reward(rec["state"], rec["action"], rec["next_state"])
                program.observation(rec["next_state"], rec["action"], sandbox)
        except ProgramError as exc:
            return [f"running the program failed: {exc}"]
        return []

    messages = [system_message(render("system")), user_message(context)]
    best: tuple | None = None
    history = []
    for round_ in range(coverage_rounds + 1):
        answer = client.ask(stage, messages, ProgramAnswer, check=check)
        program = Program(answer.code)
        cov = coverage(program, records, rng, samples)
        history.append(round(cov.fraction, 6))
        if best is None or (cov.covered, -len(cov.mismatches)) > (best[1].covered,
                                                                   -len(best[1].mismatches)):
            best = (program, cov, round_)
        if cov.covered == cov.total or round_ == coverage_rounds:
            break
        shown = "\n".join(
            f"- {m['component']}: record {_compact(m['record'])}; the program produced "
            f"{_compact(m['produced'])}" for m in _subset(cov.mismatches, feedback))
        messages = [*messages, {"role": "assistant", "content": json.dumps({"code": answer.code})},
                    user_message(render(
                        "pomdp_coder_repair", covered=cov.covered, total=cov.total,
                        components=", ".join(f"{k} {a}/{b}" for k, (a, b) in
                                             cov.by_component.items()),
                        uncovered=len(cov.mismatches), mismatches=shown))]
    program, cov, round_ = best
    return LearnedProgram(program, cov, round_, history)


# ---------------------------------------------------------------------------------------
# planning with the program


def goal_function(condition: str):
    """A PDDL condition (``and``/``or``/``not``/``imply`` over atoms) as a test on states."""
    tokens = re.findall(r"\(|\)|[^\s()]+", condition)
    pos = 0

    def parse():
        nonlocal pos
        if tokens[pos] != "(":
            raise llm_error("M072", "cannot read the goal condition", expected="(and ...), (or ...), (not ...), (imply ...) or an atom", found=condition[:80])
        pos += 1
        head = tokens[pos].lower()
        pos += 1
        if head in ("and", "or", "not", "imply"):
            parts = []
            while tokens[pos] != ")":
                parts.append(parse())
            pos += 1
            return (head, parts)
        args = []
        while tokens[pos] != ")":
            args.append(tokens[pos].lower())
            pos += 1
        pos += 1
        return ("atom", f"{head}({','.join(args)})")

    try:
        tree = parse()
    except IndexError:
        tree = None
    if tree is None or pos != len(tokens):
        raise llm_error("M072", "cannot read the goal condition",
                        expected="one balanced condition", found=condition[:80])

    def holds(node, state) -> bool:
        kind, body = node
        if kind == "atom":
            return bool(state.get(body, False))
        if kind == "and":
            return all(holds(n, state) for n in body)
        if kind == "or":
            return any(holds(n, state) for n in body)
        if kind == "not":
            return not holds(body[0], state)
        return (not holds(body[0], state)) or holds(body[1], state)

    return lambda state: holds(tree, state)


class ProgramPlanner:
    """A particle belief over the program's states and a Monte Carlo lookahead."""

    def __init__(self, program: Program, actions: list[dict], goal, rng: np.random.Generator,
                 *, particles: int = 64, lookahead: int = 12, depth: int = 3,
                 discount: float = 0.95, goal_bonus: float = 100.0, report_at: float = 0.9):
        self.program = program
        self.actions = actions
        self.goal = goal
        self.rng = rng
        self.sandbox = SandboxRng(rng)
        self.lookahead = lookahead
        self.depth = depth
        self.discount = discount
        self.goal_bonus = goal_bonus
        self.report_at = report_at
        self.particles = [program.initial(self.sandbox) for _ in range(particles)]

    def update(self, action: dict | None, readings: dict) -> None:
        """Propagate (when ``action`` ran) and reweight by the readings seen (fact -> 0/1),
        each disagreement with a sampled observation halving a particle's weight."""
        moved = []
        weights = []
        for state in self.particles:
            nxt = state if action is None else self.program.next_state(state, action, self.sandbox)
            obs = self.program.observation(nxt, action or {"name": "", "args": []}, self.sandbox)
            seen = {**{f: 1 for f in obs["positive"]}, **{f: 0 for f in obs["negative"]}}
            bad = sum(1 for f, v in readings.items() if v is not None and seen.get(f, v) != v)
            moved.append(nxt)
            weights.append(0.5 ** bad)
        w = np.asarray(weights, dtype=float)
        w /= w.sum()
        picks = self.rng.choice(len(moved), size=len(moved), p=w)
        self.particles = [moved[i] for i in picks]

    def goal_probability(self) -> float:
        return sum(self.goal(s) for s in self.particles) / len(self.particles)

    def choose(self) -> dict | None:
        """The next action, or ``None`` to report completion."""
        if self.goal_probability() >= self.report_at:
            return None
        picks = self.rng.choice(len(self.particles), size=min(self.lookahead, len(self.particles)),
                                replace=False)
        best, best_value = None, -np.inf
        for action in self.actions:
            total = 0.0
            for i in picks:
                total += self._value(self.particles[i], action)
            if total / len(picks) > best_value:
                best, best_value = action, total / len(picks)
        return best

    def _value(self, state, action) -> float:
        value, gamma = 0.0, 1.0
        for d in range(self.depth + 1):
            nxt = self.program.next_state(state, action, self.sandbox)
            value += gamma * self.program.reward(state, action, nxt)
            gamma *= self.discount
            if self.goal(nxt):
                return value + gamma * self.goal_bonus
            state = nxt
            if d < self.depth:
                action = self.actions[int(self.rng.integers(len(self.actions)))]
        return value
