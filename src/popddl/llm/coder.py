"""The pomdp_coder*-style baseline: the LLM writes the POMDP as Python, checked by coverage.

The model is given a small interface (below, ``INTERFACE``), the vocabulary of the
demonstrations and a representative subset of grounded demonstration records, and writes
four functions: an initial state sampler, a transition sampler, an observation sampler and
a reward. An AST filter (:func:`check_source`: no imports, no private attributes or frame
internals, no attribute reads in match patterns or format strings) catches a model's
mistakes; the program then runs in the sandbox (:mod:`popddl.sandbox`: its own jailed child
interpreter, a small set of builtins, CPU, memory and wall-clock limits, an audit hook),
which is what holds against hostile code. It is scored by coverage of the records: a record is covered when the program reproduces its outcome within a fixed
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
import string
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict

from popddl.llm.errors import llm_error
from popddl.llm.messages import system_message, user_message
from popddl.llm.prompts import render
from popddl.sandbox import Limits, SandboxedProgram, SandboxStartError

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

BUILTINS = ("abs", "all", "any", "bool", "dict", "enumerate", "filter", "float", "frozenset",
            "int", "isinstance", "len", "list", "map", "max", "min", "range", "reversed",
            "round", "set", "sorted", "str", "sum", "tuple", "zip", "ValueError", "KeyError",
            "Exception")
# private attributes, and the frame/code/generator internals that lead back to our globals
_FORBIDDEN_PREFIXES = ("_", "f_", "gi_", "cr_", "ag_", "tb_", "co_")
_FORBIDDEN_NAMES = {"eval", "exec", "open", "compile", "globals", "locals", "vars", "getattr",
                    "setattr", "delattr", "input", "breakpoint", "help", "memoryview", "type",
                    "object", "super", "classmethod", "staticmethod", "property", "id",
                    "format_map"}
_DUNDER = re.compile(r"__\w+__")


class ProgramAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    code: str


class ProgramError(Exception):
    """The program raised, or the sandbox stopped it: ``limit`` names what stopped it
    (``ast``, ``refused``, ``cpu``, ``call``, ``wall``, ``memory``, ``recursion``,
    ``processes``, ``crash``, ``protocol``, ``start``), ``None`` for the program's own
    exception."""

    def __init__(self, message: str, limit: str | None = None):
        super().__init__(message)
        self.limit = limit

    @property
    def code(self) -> str:
        """M073 when the sandbox stopped the program, M071 when the program failed."""
        return "M073" if self.limit else "M071"


def _format_fields(text: str, depth: int = 0):
    """The replacement fields of ``text`` read as a ``str.format`` template (nested specs
    too); nothing when it is not one."""
    try:
        parsed = list(string.Formatter().parse(text))
    except ValueError:
        return
    for _, field_name, spec, _ in parsed:
        if field_name is not None:
            yield field_name
        if spec and depth < 3:
            yield from _format_fields(spec, depth + 1)


def check_source(code: str) -> list[str]:
    """Problems that keep ``code`` from running, in words for the model. A first filter
    against a model's mistakes and the obvious escapes; the sandbox
    (:mod:`popddl.sandbox`) is what holds against the rest."""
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
        elif isinstance(node, ast.MatchClass):
            # a class pattern reads attributes by name: case C(__class__=x) is x = y.__class__
            problems += [f"line {line}: match pattern attribute {a!r} is not allowed"
                         for a in node.kwd_attrs if a.startswith(_FORBIDDEN_PREFIXES)]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if _DUNDER.search(node.value):
                problems.append(f"line {line}: a string naming a special attribute "
                                f"({_DUNDER.search(node.value)[0]!r}) is not allowed")
            elif any("." in f for f in _format_fields(node.value)):
                problems.append(f"line {line}: format fields that read attributes "
                                "('{0.name}') are not allowed")
        elif isinstance(node, (ast.Global, ast.Nonlocal, ast.ClassDef, ast.AsyncFunctionDef)):
            problems.append(f"line {line}: {type(node).__name__} is not allowed")
    defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    problems += [f"function {f} is missing" for f in FUNCTIONS if f not in defined]
    return problems


def _rng(rng) -> np.random.Generator | None:
    return getattr(rng, "_rng", rng)


class Program:
    """A program in its own sandboxed child interpreter (:mod:`popddl.sandbox`).

    The four functions are called in batches (:meth:`batch`); the single-call methods are
    batches of one. ``rng`` is the caller's seeded Generator: the program's own ``rng``
    draws uniforms from it. ``check=False`` skips the AST filter (the hostile-program
    tests use it to show that the sandbox holds on its own)."""

    def __init__(self, code: str, *, limits: Limits | None = None, check: bool = True):
        if check:
            problems = check_source(code)
            if problems:
                raise ProgramError("refused by the AST filter: " + "; ".join(problems), "ast")
        self.code = code
        try:
            self._box = SandboxedProgram(code, list(BUILTINS), limits)
        except SandboxStartError as exc:
            raise llm_error("M074", "the sandbox for model-written programs cannot start",
                            expected="a child interpreter (see docs/llm.md, Sandbox)",
                            found=str(exc)) from None
        if self._box.dead is not None:
            _, message, limit = self._box.dead
            raise ProgramError(message, limit)

    @property
    def layers(self) -> dict:
        return self._box.layers

    def close(self) -> None:
        self._box.close()

    def batch(self, fn: str, items: list[tuple[list, int]], rng=None) -> list:
        """One value per run of ``fn`` (each ``(args, n)`` item ``n`` times), or the
        :class:`ProgramError` that run ended with."""
        return [r[1] if r[0] == 0 else ProgramError(r[1], r[2])
                for r in self._box.call(fn, items, _rng(rng))]

    def best_of(self, fn: str, jobs: list[tuple[list, dict, int]], rng=None, *,
                literals: bool = False) -> list:
        """Per ``(args, want, n)`` job: ``("match", value)``, ``("miss", closest value)``
        or the :class:`ProgramError` its run ended with (see
        :meth:`popddl.sandbox.SandboxedProgram.best_of`)."""
        return [r[1] if r[0] == 0 else ProgramError(r[1], r[2])
                for r in self._box.best_of(fn, jobs, _rng(rng), literals=literals)]

    def batch_or_raise(self, fn: str, items: list[tuple[list, int]], rng=None) -> list:
        out = self.batch(fn, items, rng)
        for value in out:
            if isinstance(value, ProgramError):
                raise value
        return out

    def initial(self, rng) -> dict:
        return self.batch_or_raise("sample_initial_state", [([], 1)], rng)[0]

    def next_state(self, state, action, rng) -> dict:
        return self.batch_or_raise("sample_next_state", [([state, action], 1)], rng)[0]

    def observation(self, next_state, action, rng) -> dict:
        return self.batch_or_raise("sample_observation", [([next_state, action], 1)], rng)[0]

    def reward(self, state, action, next_state) -> float:
        return self.batch_or_raise("reward", [([state, action, next_state], 1)])[0]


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


def _best_of(program: Program, fn: str, jobs: list[tuple[list, dict]], draws: int, rng,
             literals: bool = False) -> list[tuple[bool, object]]:
    """For each ``(args, want)`` job: does one of ``draws`` runs of ``fn(*args)`` match
    ``want``? Else the closest miss (fewest differing fields), or the program's error.
    One batch for all jobs; the child stops drawing for a job at its first match."""
    out = []
    for (_, want), got in zip(jobs, program.best_of(fn, [(a, w, draws) for a, w in jobs], rng,
                                                    literals=literals), strict=True):
        if isinstance(got, ProgramError):
            out.append((False, f"error: {got}"))
        elif got[0] == "match":
            out.append((True, None))
        else:
            out.append((False, _diff(want, _literals(got[1]) if literals else got[1])))
    return out


def _literals(obs: dict) -> dict:
    return {**{f: True for f in obs["positive"]}, **{f: False for f in obs["negative"]}}


def coverage(program: Program, records: Records, rng: np.random.Generator,
             samples: int = 20) -> Coverage:
    """How many records the program reproduces within ``samples`` draws each (the calls
    go to the sandbox in batches)."""
    by: dict[str, list[int]] = {k: [0, 0] for k in
                                ("initial", "transition", "observation", "reward")}
    mismatches: list[dict] = []

    def tally(kind, ok, record, produced):
        by[kind][1] += 1
        by[kind][0] += ok
        if not ok:
            mismatches.append({"component": kind, "record": record, "produced": produced})

    # an initial state has the most to get right: twice the draws
    initial = _best_of(program, "sample_initial_state",
                       [([], rec["state"]) for rec in records.initial], samples * 2, rng)
    for rec, (ok, produced) in zip(records.initial, initial, strict=True):
        tally("initial", ok, {"episode": rec["episode"], "expected": rec["state"]}, produced)
    moves = _best_of(program, "sample_next_state",
                     [([rec["state"], rec["action"]], rec["next_state"])
                      for rec in records.transitions], samples, rng)
    rewards = program.batch("reward", [([rec["state"], rec["action"], rec["next_state"]], 1)
                                       for rec in records.transitions])
    for rec, (ok, produced), value in zip(records.transitions, moves, rewards, strict=True):
        tally("transition", ok, rec, produced)
        if isinstance(value, ProgramError):
            value, ok = f"error: {value}", False
        else:
            ok = abs(value - rec["reward"]) <= 1e-3 * max(1.0, abs(rec["reward"]))
        tally("reward", ok, {"episode": rec["episode"], "step": rec["step"],
                             "action": rec["action"], "expected": rec["reward"]}, value)
    seen = _best_of(program, "sample_observation",
                    [([rec["next_state"], rec["action"]], _literals(rec["observation"]))
                     for rec in records.observations], samples, rng, literals=True)
    for rec, (ok, produced) in zip(records.observations, seen, strict=True):
        tally("observation", ok, rec, produced)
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

    checked: dict[str, Program] = {}  # the program that passed the check, reused

    def check(answer: ProgramAnswer) -> list[str]:
        problems = check_source(answer.code)
        if problems:
            return problems
        program = None
        try:  # one call of each function, on the first records, must run
            program = Program(answer.code)
            probe = np.random.default_rng(0)
            program.initial(probe)
            if records.transitions:
                rec = records.transitions[0]
                program.next_state(rec["state"], rec["action"], probe)
                program.reward(rec["state"], rec["action"], rec["next_state"])
                program.observation(rec["next_state"], rec["action"], probe)
        except ProgramError as exc:
            if program is not None:
                program.close()
            return [f"running the program failed: {exc}"]
        for old in checked.values():
            old.close()
        checked.clear()
        checked[answer.code] = program
        return []

    messages = [system_message(render("system")), user_message(context)]
    best: tuple | None = None
    history = []
    for round_ in range(coverage_rounds + 1):
        answer = client.ask(stage, messages, ProgramAnswer, check=check)
        try:
            program = checked.pop(answer.code, None) or Program(answer.code)
        except ProgramError as exc:  # (the check started it once; a second start failed)
            raise llm_error(exc.code, f"the program the model wrote cannot run: {exc}",
                            found=str(exc)) from None
        cov = coverage(program, records, rng, samples)
        history.append(round(cov.fraction, 6))
        if best is None or (cov.covered, -len(cov.mismatches)) > (best[1].covered,
                                                                   -len(best[1].mismatches)):
            if best is not None:
                best[0].close()
            best = (program, cov, round_)
        else:
            program.close()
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
    for unused in checked.values():
        unused.close()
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
    """A particle belief over the program's states and a Monte Carlo lookahead. The
    program's calls go to its sandbox in batches: all particles at once, and the lookahead
    level by level."""

    def __init__(self, program: Program, actions: list[dict], goal, rng: np.random.Generator,
                 *, particles: int = 64, lookahead: int = 12, depth: int = 3,
                 discount: float = 0.95, goal_bonus: float = 100.0, report_at: float = 0.9):
        self.program = program
        self.actions = actions
        self.goal = goal
        self.rng = rng
        self.lookahead = lookahead
        self.depth = depth
        self.discount = discount
        self.goal_bonus = goal_bonus
        self.report_at = report_at
        self.particles = program.batch_or_raise("sample_initial_state", [([], particles)], rng)

    def update(self, action: dict | None, readings: dict) -> None:
        """Propagate (when ``action`` ran) and reweight by the readings seen (fact -> 0/1),
        each disagreement with a sampled observation halving a particle's weight."""
        moved = self.particles if action is None else self.program.batch_or_raise(
            "sample_next_state", [([s, action], 1) for s in self.particles], self.rng)
        shown = action or {"name": "", "args": []}
        observed = self.program.batch_or_raise(
            "sample_observation", [([s, shown], 1) for s in moved], self.rng)
        weights = []
        for obs in observed:
            seen = {**{f: 1 for f in obs["positive"]}, **{f: 0 for f in obs["negative"]}}
            bad = sum(1 for f, v in readings.items() if v is not None and seen.get(f, v) != v)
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
        values = self._values([(a, self.particles[i]) for a, _ in enumerate(self.actions)
                               for i in picks])
        best, best_value = None, -np.inf
        for a, action in enumerate(self.actions):
            mean = sum(values[a * len(picks):(a + 1) * len(picks)]) / len(picks)
            if mean > best_value:
                best, best_value = action, mean
        return best

    def _values(self, starts: list[tuple[int, dict]]) -> list[float]:
        """The discounted return of a random rollout after each (first action, state),
        all rollouts one level at a time."""
        chains = [{"state": s, "action": self.actions[a], "value": 0.0, "gamma": 1.0}
                  for a, s in starts]
        alive = list(range(len(chains)))
        for d in range(self.depth + 1):
            if not alive:
                break
            steps = self.program.batch_or_raise(  # next state and reward in one call
                "step", [([chains[c]["state"], chains[c]["action"]], 1) for c in alive],
                self.rng)
            still = []
            for c, (nxt, r) in zip(alive, steps, strict=True):
                chain = chains[c]
                chain["value"] += chain["gamma"] * r
                chain["gamma"] *= self.discount
                if self.goal(nxt):
                    chain["value"] += chain["gamma"] * self.goal_bonus
                    continue
                chain["state"] = nxt
                if d < self.depth:
                    chain["action"] = self.actions[int(self.rng.integers(len(self.actions)))]
                    still.append(c)
            alive = still
        return [c["value"] for c in chains]
