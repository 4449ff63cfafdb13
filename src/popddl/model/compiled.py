"""The compiled POMDP: integer ids and ``uint64`` bit masks, batched numpy kernels.

Built by :func:`popddl.ground.compile_model`; satisfies ``POMDPModel`` and
``EnumerableModel`` of :mod:`popddl.model.protocol`. After construction nothing here looks at
strings or AST nodes except the printing helpers (``*_name``, ``describe_state``), which
use the symbol index.

This module is the entry point of the compiled model: :class:`CompiledModel` (its arrays,
names and printing), :func:`check_model`, and the public names of the rooms below, all
importable from here. The kernels live in the rooms, one concern each:

- :mod:`popddl.model.bits`: packed ``uint64`` rows and the seeded SplitMix64 draws.
- :mod:`popddl.model.clauses`: clauses and DNF blocks, evaluated in batches.
- :mod:`popddl.model.initial_belief`: the exact factored initial belief.
- :mod:`popddl.model.transitions`: preconditions, outcomes, conditional effects, ``step``.
- :mod:`popddl.model.observations`: observation contexts, ids and sampling.
- :mod:`popddl.model.likelihood`: observation likelihoods and distributions.

Layout. A state is ``state_words`` words; bit ``i`` is fluent atom ``i``. A DNF is a block
of clauses ``(pos, neg)``; a clause holds when every ``pos`` bit is set and no ``neg`` bit
is. Per action ``a``: clauses ``pre_start[a]:pre_start[a+1]``, outcomes
``out_start[a]:out_start[a+1]`` (probability, add/delete masks, reward) and conditional
parts ``part_start[a]:part_start[a+1]`` (the outcome they belong to, a guard DNF evaluated
in the pre-state, add/delete masks, reward). Within one transition every delete is applied
before every add (PDDL's "add wins").

Observations. Each enabled observation rule samples one branch, a partial assignment of
ground observables (two masks, ``rep`` and ``val``); several rules merge by OR. Ids and
sampling: :mod:`popddl.model.observations`; likelihoods: :mod:`popddl.model.likelihood`.

Randomness. ``step`` uses draw 0 of each state's seed for the outcome and draw ``1 + j``
for rule ``j`` of the action's context (``observe`` uses the same draws).
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.model.bits import ids_to_words, int_to_words, pair_uniforms, words_to_int
from popddl.model.clauses import ClauseSet, DNFBlock, clause_sat
from popddl.model.initial_belief import CompiledBelief
from popddl.model.likelihood import LikelihoodKernels
from popddl.model.masks import MaskRows, as_mask_rows
from popddl.model.observations import ObservationKernels, _LazyContexts
from popddl.model.protocol import INIT
from popddl.model.transitions import TransitionKernels

__all__ = [
    "ClauseSet",
    "CompiledBelief",
    "CompiledModel",
    "DNFBlock",
    "check_model",
    "clause_sat",
    "ids_to_words",
    "int_to_words",
    "pair_uniforms",
    "words_to_int",
]


class CompiledModel(TransitionKernels, ObservationKernels, LikelihoodKernels):
    """A ground PO-PDDL problem as arrays (see the module docstring for the layout)."""

    def __init__(self, *, state_words, atom_names, action_names, action_schema, action_args,
                 schema_names, observable_names, pre, out_start, out_prob, out_add, out_del,
                 out_reward, out_label, part_start, part_outcome, part_cond, part_add, part_del,
                 part_reward, rule_names, rule_cond, rule_branches, rule_context, goal,
                 goal_reward, inapplicable_reward, belief, init, nothing, spans,
                 mutex_groups=(), static_atoms=(), max_observation_support=1 << 16, name=""):
        self.name = name
        self.state_words = int(state_words)
        self.atom_names = tuple(atom_names)
        self.action_names = tuple(action_names)
        self.num_actions = len(self.action_names)
        self.action_schema = np.asarray(action_schema, dtype=np.int64)
        self.action_args = tuple(action_args)
        self.schema_names = tuple(schema_names)
        self.observable_names = tuple(observable_names)
        self.num_observables = len(self.observable_names)
        self.obs_words = max(1, (self.num_observables + 63) // 64)
        self.rule_names = tuple(rule_names)
        self.inapplicable_reward = float(inapplicable_reward)
        self.goal_reward = float(goal_reward)
        # a tuple, or a function that gives it when first read (the grounder's synthesis)
        self._mutex_groups = mutex_groups if callable(mutex_groups) else tuple(mutex_groups)
        self.static_atoms = tuple(static_atoms)
        self.max_observation_support = max_observation_support
        self._pre: DNFBlock = pre
        self._pre_start = pre.starts  # first clause of each action
        self._pre_end = np.append(pre.starts[1:], pre.n_clauses).astype(np.int64)
        self.out_start = out_start
        self.out_prob = out_prob
        self._out_cum = _cumulative(out_prob, out_start)
        # add/delete masks: sparse rows, densified on first read of the public attribute
        # (small tables at once: their dense rows are what the kernels index)
        self._masks = {k: _small_dense(as_mask_rows(v)) for k, v in (
            ("out_add", out_add), ("out_del", out_del), ("part_add", part_add),
            ("part_del", part_del))}
        self.out_reward = out_reward
        self.out_label = tuple(out_label)
        self.part_start = part_start
        self.part_outcome = part_outcome
        self._part_cond: DNFBlock = part_cond
        self.part_reward = part_reward
        self._part_clause_end = np.append(part_cond.starts[1:], part_cond.n_clauses).astype(np.int64)
        self._rule_cond: DNFBlock = rule_cond
        self._rule_branches = rule_branches  # per rule: [(p, true ids, false ids)]
        self._rule_context = rule_context  # per rule: None / "init" / schema index
        self._goal: DNFBlock | None = goal
        self._belief = belief
        self._init = init
        self._nothing = nothing  # observable id of obs-nothing, or -1
        self.spans = spans
        self._packed = self.num_observables <= 31
        self._intern: dict = {0: (0, 0)}  # content id -> (rep, val), for decoding
        self._salts = None
        self._contexts = _LazyContexts(len(self.schema_names) + 1, self._build_context)
        self._dist_cache: dict = {}
        self._pre_sets: dict = {}
        self._part_sets: dict = {}
        self._atom_index = {n: i for i, n in enumerate(self.atom_names)}
        self._action_index = {n: i for i, n in enumerate(self.action_names)}

    # ------------------------------------------------------------------ mask tables

    @property
    def mutex_groups(self) -> tuple[tuple[int, ...], ...]:
        """Groups of atom ids of which at most one is true in every reachable state."""
        if callable(self._mutex_groups):
            self._mutex_groups = tuple(self._mutex_groups())
        return self._mutex_groups

    @property
    def out_add(self) -> np.ndarray:
        """``uint64 (outcomes, state_words)``: the add mask of every outcome."""
        return self._masks["out_add"].dense()

    @property
    def out_del(self) -> np.ndarray:
        """``uint64 (outcomes, state_words)``: the delete mask of every outcome."""
        return self._masks["out_del"].dense()

    @property
    def part_add(self) -> np.ndarray:
        """``uint64 (parts, state_words)``: the add mask of every conditional part."""
        return self._masks["part_add"].dense()

    @property
    def part_del(self) -> np.ndarray:
        """``uint64 (parts, state_words)``: the delete mask of every conditional part."""
        return self._masks["part_del"].dense()

    def mask_rows(self, name: str) -> MaskRows:
        """The sparse form of ``out_add``, ``out_del``, ``part_add`` or ``part_del``."""
        return self._masks[name]

    # ------------------------------------------------------------------ read-only views

    @property
    def precondition(self) -> DNFBlock:
        """Every action's precondition DNF: clauses ``precondition_range(a)`` of one block
        (the solvers' ``_pre``; ``pos``/``neg`` are densified on first read)."""
        return self._pre

    @property
    def goal(self) -> DNFBlock | None:
        """The folded goal as a one-DNF block, or ``None`` without a goal."""
        return self._goal

    def precondition_range(self, action: int) -> tuple[int, int]:
        """The clauses ``[first, end)`` of ``action``'s precondition in ``precondition``."""
        return int(self._pre_start[action]), int(self._pre_end[action])

    def precondition_rows(self, action: int) -> tuple[np.ndarray, np.ndarray]:
        """``(pos, neg)``, ``uint64 (clauses, state_words)``: the clauses of one action's
        precondition (copies; the block is not densified)."""
        c0, c1 = self.precondition_range(action)
        q = np.arange(c0, c1)
        return self._pre.sp_pos.take_dense(q), self._pre.sp_neg.take_dense(q)

    def outcome_rows(self, action: int) -> tuple[np.ndarray, np.ndarray]:
        """``(add, delete)``, ``uint64 (outcomes, state_words)``: one action's outcome masks
        (copies; the tables are not densified)."""
        k = np.arange(self.out_start[action], self.out_start[action + 1])
        return self._masks["out_add"].take_dense(k), self._masks["out_del"].take_dense(k)

    # ------------------------------------------------------------------ protocol: names

    def action_name(self, action: int) -> str:
        return "(init)" if action == INIT else self.action_names[action]

    def action_index(self, name: str) -> int:
        key = name.strip()
        if not key.startswith("("):
            key = f"({key})"
        key = "(" + " ".join(key[1:-1].lower().split()) + ")"
        if key not in self._action_index:
            raise KeyError(f"no ground action {name!r}")
        return self._action_index[key]

    def atom_index(self, name: str) -> int:
        """Id of a fluent atom written ``"in a b"`` or ``"(in a b)"``."""
        key = name.strip()
        if key.startswith("(") and key.endswith(")"):
            key = key[1:-1]
        key = "(" + " ".join(key.lower().split()) + ")"
        if key not in self._atom_index:
            raise KeyError(f"no fluent atom {name!r} (static or unreachable atoms are folded away)")
        return self._atom_index[key]

    def action_schema_name(self, action: int) -> str:
        return self.schema_names[int(self.action_schema[action])]

    @property
    def has_goal(self) -> bool:
        return self._goal is not None

    def describe_goal(self) -> str:
        """The folded goal in DNF over fluent atoms (static facts already decided)."""
        if self._goal is None:
            return "(no goal)"
        g = self._goal
        clauses = []
        for q in range(g.pos.shape[0]):
            if (g.pos[q] & g.neg[q]).any():
                continue  # the packed "false" clause
            lits = [n for n in self.atoms_of(g.pos[q])] + [f"(not {n})" for n in self.atoms_of(g.neg[q])]
            clauses.append("(and " + " ".join(lits) + ")" if lits else "true")
        return " | ".join(clauses) if clauses else "false"

    def describe_state(self, state: np.ndarray) -> str:
        return " ".join(self.atoms_of(state)) or "(no fluent atom true)"

    def atoms_of(self, state: np.ndarray) -> list[str]:
        row = np.asarray(state, dtype=np.uint64).reshape(-1)
        return [n for i, n in enumerate(self.atom_names) if (int(row[i >> 6]) >> (i & 63)) & 1]

    def state_from_atoms(self, names) -> np.ndarray:
        return ids_to_words([self.atom_index(n) for n in names], self.state_words)

    # ------------------------------------------------------------------ protocol: initial state

    def initial_belief(self) -> CompiledBelief:
        return self._belief

    def true_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """The simulator's true s0 (``(state_words,)``): from ``:init`` if present, else b0."""
        src = self._init if self._init is not None else self._belief
        return src.sample(1, rng)[0]

    def _states(self, states) -> np.ndarray:
        s = np.asarray(states, dtype=np.uint64)
        if s.ndim == 1:
            s = s.reshape(1, -1)
        if s.shape[1] != self.state_words:
            raise ValueError(f"states must have {self.state_words} words, got {s.shape[1]}")
        return s


_SMALL_DENSE = 1 << 21  # words (16 MB) up to which a mask table is kept dense from the start


def _small_dense(rows: MaskRows) -> MaskRows:
    if rows.rows * rows.words <= _SMALL_DENSE:
        rows.dense()
    return rows


def _cumulative(prob: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Per action, the running sum of its outcome probabilities, its last entry set to
    exactly 1 (so a draw in [sum, 1) left by rounding still picks the last outcome)."""
    prob = np.asarray(prob, dtype=np.float64)
    start = np.asarray(start, dtype=np.int64)
    cum = np.zeros_like(prob)
    if len(prob) == 0:
        return cum
    counts = np.diff(start)
    # the j-th partial sums of all actions at once: exactly np.cumsum's sequential sums,
    # in as many passes as the largest outcome table (not one numpy call per action)
    live = counts > 0
    idx, cnt = start[:-1][live], counts[live]
    acc = prob[idx].copy()
    cum[idx] = acc
    for j in range(1, int(counts.max(initial=0))):
        more = cnt > j
        acc, idx, cnt = acc[more], idx[more], cnt[more]
        acc = acc + prob[idx + j]
        cum[idx + j] = acc
    cum[start[1:][live] - 1] = 1.0
    return cum


def _where(span) -> dict:
    if span is None:
        return {}
    return {"file": span.file, "line": span.line, "column": span.column}


def check_model(model: CompiledModel, *, raise_errors: bool = False, tol: float = 1e-9) -> list[Diagnostic]:
    """Every distribution of ``model`` sums to 1 with non-negative entries: outcome tables,
    observation rules and initial-belief factors. Returns the findings (errors, located at
    the source action, rule or belief entry) and raises them if ``raise_errors``."""
    found: list[Diagnostic] = []

    def bad(what, span, crumbs, total, negative):
        found.append(Diagnostic(
            "error", "G040", f"{what} is not a probability distribution",
            breadcrumb=crumbs, expected="non-negative entries summing to 1",
            found=f"sum {total:.12g}" + (", a negative entry" if negative else ""), **_where(span)))

    for a in range(model.num_actions):
        p = model.out_prob[model.out_start[a]:model.out_start[a + 1]]
        if len(p) == 0 or abs(p.sum() - 1.0) > tol or (p < 0).any():
            bad(f"outcome table of {model.action_names[a]}", model.spans["actions"][a],
                (f"action {model.action_names[a]}",), float(p.sum()), bool((p < 0).any()))
    for r, br in enumerate(model._rule_branches):
        p = np.array([b[0] for b in br])
        if len(p) == 0 or abs(p.sum() - 1.0) > tol or (p < 0).any():
            bad(f"distribution of observation {model.rule_names[r]}", model.spans["rules"][r],
                (f"observation {model.rule_names[r]}",), float(p.sum()), bool((p < 0).any()))
    for label, belief in (("initial belief", model._belief), (":init", model._init)):
        if belief is None:
            continue
        for i, (_, probs, kind) in enumerate(belief.factors):
            if abs(probs.sum() - 1.0) > tol or (probs < 0).any():
                bad(f"{label} factor {i} ({kind})", belief.spans[i], (label,), float(probs.sum()),
                    bool((probs < 0).any()))
    if raise_errors and found:
        raise PopddlError(found)
    return found
