"""The compiled POMDP: integer ids and ``uint64`` bit masks, batched numpy kernels.

Built by :func:`popddl.ground.compile_model`; satisfies ``POMDPModel`` and
``EnumerableModel`` of :mod:`popddl.model.protocol`. After construction nothing here looks at
strings or AST nodes except the printing helpers (``*_name``, ``describe_state``), which
use the symbol index.

Layout. A state is ``state_words`` words; bit ``i`` is fluent atom ``i``. A DNF is a block
of clauses ``(pos, neg)``; a clause holds when every ``pos`` bit is set and no ``neg`` bit
is. Per action ``a``: clauses ``pre_start[a]:pre_start[a+1]``, outcomes
``out_start[a]:out_start[a+1]`` (probability, add/delete masks, reward) and conditional
parts ``part_start[a]:part_start[a+1]`` (the outcome they belong to, a guard DNF evaluated
in the pre-state, add/delete masks, reward). Within one transition every delete is applied
before every add (PDDL's "add wins").

Observations. Each enabled observation rule samples one branch, a partial assignment of
ground observables written as two masks (``rep``: reported, ``val``: reported true); the
merge of several rules is the bitwise OR of both masks, so a value reported true by any
rule wins over a false one. ``obs-nothing`` is then dropped when another observable is
reported true. With at most 31 ground observables an id is ``rep | val << K``; otherwise
it is a 63-bit content hash of the two masks (0 is always the empty observation), so ids
agree between models compiled from the same files.

Likelihoods. When the enabled rules of a state report disjoint observables the
likelihood is a vectorized product over those rules; otherwise it is computed exactly
per distinct set of enabled rules (components of overlapping rules enumerated, cached),
with ``obs-nothing`` combined across rules exactly in both paths.

Randomness. ``step`` uses draw 0 of each state's seed for the outcome and draw ``1 + j``
for rule ``j`` of the action's context (``observe`` uses the same draws).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.model.protocol import INIT, StepBatch

_U1 = np.uint64(1)
_CHUNK = 1 << 21  # (states x clauses) evaluated in one pass by ``applicable``
# SplitMix64 constants, as in popddl.model.random (a test checks the draws agree)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_SCALE = 1.0 / float(1 << 53)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer on a uint64 array (array arithmetic wraps without warnings)."""
    z = z ^ (z >> np.uint64(30))
    z = z * _M1
    z = z ^ (z >> np.uint64(27))
    z = z * _M2
    return z ^ (z >> np.uint64(31))


def pair_uniforms(seeds: np.ndarray, draws: np.ndarray) -> np.ndarray:
    """Draw ``draws[i]`` of seed ``seeds[i]``: the value ``uniforms(seeds, ...)`` puts in
    that column, computed for scattered (seed, draw) pairs only (tests check they agree)."""
    # array arithmetic on uint64 wraps silently (only numpy scalars warn)
    counters = (np.asarray(draws, dtype=np.uint64) + _U1) * _GOLDEN
    bits = _mix(np.asarray(seeds, dtype=np.uint64) + counters)
    return (bits >> np.uint64(11)).astype(np.float64) * _SCALE


def ids_to_words(ids, words: int) -> np.ndarray:
    out = np.zeros(words, dtype=np.uint64)
    for i in ids:
        out[i >> 6] |= _U1 << np.uint64(i & 63)
    return out


def words_to_int(row: np.ndarray) -> int:
    return int.from_bytes(np.ascontiguousarray(row, dtype="<u8").tobytes(), "little")


def int_to_words(x: int, words: int) -> np.ndarray:
    return np.frombuffer(x.to_bytes(8 * words, "little"), dtype="<u8").astype(np.uint64)


class ClauseSet:
    """Conjunctive clauses ``(pos, neg)`` prepared for batched evaluation.

    A clause holds when ``s & (pos | neg) == pos`` on every word. With few state words the
    test runs word by word and, per word, only over the clauses that mention it. With many
    words (large problems) clauses are instead evaluated by gathering their literal bits
    from the unpacked states, in buckets of similar length, so a clause of three literals
    costs three lookups whatever the state width.
    """

    __slots__ = ("buckets", "dense_mask", "dense_pos", "never", "plan", "q", "words")

    WORDWISE_MAX_WORDS = 4
    _GATHER_BUDGET = 1 << 23  # elements of one (states, clauses, literals) temporary
    _DENSE_MAX = 1 << 12  # (states x clauses x words) up to which one dense test is cheaper

    def __init__(self, pos: np.ndarray, neg: np.ndarray):
        self.q = pos.shape[0]
        self.words = pos.shape[1]
        # a clause requiring a bit both set and clear (the packed form of "false")
        never = (pos & neg).any(axis=1) if self.q else np.zeros(0, dtype=bool)
        self.never = never if never.any() else None
        self.buckets = None
        self.plan = []
        self.dense_mask = self.dense_pos = None
        if self.words <= self.WORDWISE_MAX_WORDS or self.q == 0:
            self.plan = self._word_plan(pos, neg)
            # small batches (one state in POMCP) are cheaper as a single dense test
            self.dense_mask, self.dense_pos = pos | neg, pos.copy()
            return
        lit_p, lit_n = self._literals(pos), self._literals(neg)

        def cap(count):
            return np.maximum(2, 1 << np.ceil(np.log2(np.maximum(count, 1))).astype(np.int64))

        cnt_p = np.bincount(lit_p[0], minlength=self.q)
        cnt_n = np.bincount(lit_n[0], minlength=self.q)
        cap_p, cap_n = cap(cnt_p), cap(cnt_n)
        width = self.words * 64
        self.buckets = []
        key = cap_p * (1 << 32) + cap_n
        for k in np.unique(key):
            rows = np.flatnonzero(key == k)
            # padding points at two extra columns: always true (pos) and always false (neg)
            pids = self._padded(lit_p, rows, int(cap_p[rows[0]]), width)
            nids = self._padded(lit_n, rows, int(cap_n[rows[0]]), width + 1)
            self.buckets.append((rows, pids, nids))

    @staticmethod
    def _literals(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(clause, atom id) of every set bit, sorted by clause; only nonzero words are
        unpacked."""
        r, w = np.nonzero(masks)
        if len(r) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        bits = np.unpackbits(np.ascontiguousarray(masks[r, w]).view(np.uint8).reshape(-1, 8), axis=1, bitorder="little")
        pair, bit = np.nonzero(bits)
        return r[pair].astype(np.int64), (w[pair] * 64 + bit).astype(np.int64)

    @staticmethod
    def _padded(lits, rows: np.ndarray, width: int, pad: int) -> np.ndarray:
        """Row ``i``: the literal atoms of clause ``rows[i]``, padded with ``pad``."""
        out = np.full((len(rows), width), pad, dtype=np.int64)
        clause, atom = lits
        where = np.full(int(rows.max()) + 1 if len(rows) else 0, -1, dtype=np.int64)
        where[rows] = np.arange(len(rows))
        keep = clause <= (len(where) - 1)
        clause, atom = clause[keep], atom[keep]
        slot = where[clause]
        keep = slot >= 0
        clause, atom, slot = clause[keep], atom[keep], slot[keep]
        if len(clause):
            first = np.searchsorted(clause, clause)  # sorted by clause: each clause's first entry
            out[slot, np.arange(len(clause)) - first] = atom
        return out

    @staticmethod
    def _word_plan(pos, neg):
        q = pos.shape[0]
        mask = pos | neg
        plan = []
        for k in range(pos.shape[1]):
            col = mask[:, k]
            nz = np.flatnonzero(col)
            if len(nz) == 0:
                continue
            if len(nz) == q:
                plan.append((k, None, col.copy(), pos[:, k].copy()))
            else:
                plan.append((k, nz, col[nz], pos[nz, k]))
        return plan

    def sat(self, states: np.ndarray) -> np.ndarray:
        """``bool (n, q)``: clause ``j`` holds in state ``i``."""
        n = states.shape[0]
        if self.dense_mask is not None and n * self.q * self.words <= self._DENSE_MAX:
            if self.words == 1:
                ok = (states[:, :1] & self.dense_mask[:, 0]) == self.dense_pos[:, 0]
            else:
                ok = ((states[:, None, :] & self.dense_mask) == self.dense_pos).all(axis=2)
        elif self.buckets is None:
            bad = np.zeros((n, self.q), dtype=np.uint64)
            for k, idx, m, p in self.plan:
                sw = states[:, k:k + 1]
                if idx is None:
                    bad |= (sw & m) ^ p
                else:
                    bad[:, idx] |= (sw & m) ^ p
            ok = bad == 0
        else:
            bits = np.unpackbits(np.ascontiguousarray(states).view(np.uint8), axis=1, bitorder="little")
            bits = np.concatenate([bits, np.ones((n, 1), np.uint8), np.zeros((n, 1), np.uint8)], axis=1)
            bits = bits.view(bool)
            ok = np.empty((n, self.q), dtype=bool)
            for rows, pids, nids in self.buckets:
                step = max(1, self._GATHER_BUDGET // max(1, pids.size))
                for i in range(0, n, step):
                    b = bits[i:i + step]
                    ok[i:i + step, rows] = b[:, pids].all(axis=2) & ~b[:, nids].any(axis=2)
        if self.never is not None:
            ok &= ~self.never
        return ok


def clause_sat(states: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> np.ndarray:
    """``bool (n, q)``: clause ``j`` holds in state ``i`` (unprepared, for one-off use)."""
    return ClauseSet(pos, neg).sat(states)


@dataclass(slots=True)
class _DNFBlock:
    """Several DNFs packed together: clause arrays and the first clause of each DNF
    (every DNF has at least one clause)."""

    pos: np.ndarray
    neg: np.ndarray
    starts: np.ndarray
    single: bool
    clauses: ClauseSet | None = None

    def eval(self, states: np.ndarray) -> np.ndarray:
        """``bool (n, groups)``: some clause of each DNF holds."""
        if self.clauses is None:
            self.clauses = ClauseSet(self.pos, self.neg)
        sat = self.clauses.sat(states)
        if self.single:
            return sat
        return np.logical_or.reduceat(sat, self.starts, axis=1)


@dataclass(slots=True)
class _ObsContext:
    """The rules that may fire after one action schema (or INIT), ready for the kernels."""

    rules: np.ndarray  # ground rule ids
    cond: _DNFBlock
    cum: np.ndarray  # (m, B) cumulative branch probabilities, padded with 2.0
    rep: np.ndarray  # (m, B, Wo)
    val: np.ndarray  # (m, B, Wo)
    branches: list  # per rule: [(p, rep int, val int)]
    prob: np.ndarray | None = None  # (m, B) branch probabilities, 0 for padding
    scope: np.ndarray | None = None  # (m, Wo) observables a rule may report, obs-nothing aside
    nstate: np.ndarray | None = None  # (m, B) obs-nothing in the branch: 0 no, 1 false, 2 true
    pairs: tuple | None = None  # rule pairs whose scopes overlap; None: too many, use patterns
    sparse: tuple | None = None  # nonzero words of each branch, built on first use


class CompiledBelief:
    """An exact factored distribution: certain bits, then independent factors of rows."""

    def __init__(self, state_words: int, certain: np.ndarray, factors: list, spans: list | None = None):
        self.state_words = state_words
        self.certain = certain  # (W,)
        # each factor: (rows (r, W) uint64, probs (r,), kind)
        self.factors = factors
        self.spans = spans or [None] * len(factors)

    def support_size(self) -> int:
        size = 1
        for rows, _, _ in self.factors:
            size *= rows.shape[0]
        return size

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        out = np.tile(self.certain, (n, 1))
        for rows, probs, _ in self.factors:
            cum = np.cumsum(probs)
            cum[-1] = 1.0
            idx = np.minimum(np.searchsorted(cum, rng.random(n), side="right"), len(probs) - 1)
            out |= rows[idx]
        return out

    def enumerate(self, limit: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
        size = self.support_size()
        if size > limit:
            raise PopddlError(Diagnostic(
                "error", "G030", "initial belief support too large to enumerate",
                expected=f"at most {limit} states", found=f"{size} states"))
        states = self.certain[None, :].copy()
        probs = np.ones(1)
        for rows, p, _ in self.factors:
            states = (states[:, None, :] | rows[None, :, :]).reshape(-1, self.state_words)
            probs = (probs[:, None] * p[None, :]).reshape(-1)
        return states, probs

    def probability(self, states: np.ndarray) -> np.ndarray:
        """b0(s) for each state (0 outside the support)."""
        states = np.asarray(states, dtype=np.uint64).reshape(-1, self.state_words)
        scope_all = np.zeros(self.state_words, dtype=np.uint64)
        p = np.ones(states.shape[0])
        for rows, probs, _ in self.factors:
            scope = np.bitwise_or.reduce(rows, axis=0) if rows.shape[0] else np.zeros_like(scope_all)
            scope_all |= scope
            part = states & scope
            match = (part[:, None, :] == rows[None, :, :]).all(axis=2)
            p *= match @ probs
        rest = states & ~scope_all
        p *= (rest == self.certain & ~scope_all).all(axis=1)
        return p


class CompiledModel:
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
        self.mutex_groups = tuple(mutex_groups)
        self.static_atoms = tuple(static_atoms)
        self.max_observation_support = max_observation_support
        self._pre: _DNFBlock = pre
        self._pre_start = pre.starts  # first clause of each action
        self._pre_end = np.append(pre.starts[1:], pre.pos.shape[0]).astype(np.int64)
        self.out_start = out_start
        self.out_prob = out_prob
        cum = np.zeros_like(out_prob)
        for a in range(self.num_actions):
            s, e = out_start[a], out_start[a + 1]
            if e > s:
                c = np.cumsum(out_prob[s:e])
                c[-1] = 1.0  # guard against rounding leaving u in [sum, 1)
                cum[s:e] = c
        self._out_cum = cum
        self.out_add = out_add
        self.out_del = out_del
        self.out_reward = out_reward
        self.out_label = tuple(out_label)
        self.part_start = part_start
        self.part_outcome = part_outcome
        self._part_cond: _DNFBlock = part_cond
        self.part_add = part_add
        self.part_del = part_del
        self.part_reward = part_reward
        self._part_clause_end = np.append(part_cond.starts[1:], part_cond.pos.shape[0]).astype(np.int64)
        self._rule_cond: _DNFBlock = rule_cond
        self._rule_branches = rule_branches  # per rule: [(p, true ids, false ids)]
        self._rule_context = rule_context  # per rule: None / "init" / schema index
        self._goal: _DNFBlock | None = goal
        self._belief = belief
        self._init = init
        self._nothing = nothing  # observable id of obs-nothing, or -1
        self.spans = spans
        self._packed = self.num_observables <= 31
        self._intern: dict = {0: (0, 0)}  # content id -> (rep, val), for decoding
        self._salts = None
        self._contexts = [self._build_context(c) for c in range(len(self.schema_names) + 1)]
        self._dist_cache: dict = {}
        self._pre_sets: dict = {}
        self._part_sets: dict = {}
        self._atom_index = {n: i for i, n in enumerate(self.atom_names)}
        self._action_index = {n: i for i, n in enumerate(self.action_names)}

    # ------------------------------------------------------------------ construction

    def _build_context(self, c: int) -> _ObsContext:
        init_ctx = c == len(self.schema_names)
        ids = [r for r, ctx in enumerate(self._rule_context)
               if ctx is None or (ctx == "init" and init_ctx) or (ctx == c and not init_ctx)]
        ids = np.asarray(ids, dtype=np.int64)
        rc = self._rule_cond
        ends = np.append(rc.starts[1:], rc.pos.shape[0]).astype(np.int64)
        cl = [np.arange(rc.starts[r], ends[r]) for r in ids]
        cl_idx = np.concatenate(cl) if cl else np.zeros(0, dtype=np.int64)
        lens = np.array([len(x) for x in cl], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64) if len(cl) else np.zeros(0, np.int64)
        block = _DNFBlock(rc.pos[cl_idx], rc.neg[cl_idx], starts, bool(np.all(lens == 1)))
        m = len(ids)
        B = max([len(self._rule_branches[r]) for r in ids], default=1)
        cum = np.full((m, B), 2.0)
        rep = np.zeros((m, B, self.obs_words), dtype=np.uint64)
        val = np.zeros((m, B, self.obs_words), dtype=np.uint64)
        branches = []
        for j, r in enumerate(ids):
            acc = 0.0
            br = []
            live = [(p, t, f) for p, t, f in self._rule_branches[r]]
            for b, (p, t, f) in enumerate(live):
                acc += p
                cum[j, b] = acc
                rep[j, b] = ids_to_words(tuple(t) + tuple(f), self.obs_words)
                val[j, b] = ids_to_words(t, self.obs_words)
                br.append((p, words_to_int(rep[j, b]), words_to_int(val[j, b])))
            if live:
                cum[j, len(live) - 1] = 1.0
            branches.append(br)
        ctx = _ObsContext(ids, block, cum, rep, val, branches)
        self._prepare_likelihood(ctx)
        return ctx

    def _prepare_likelihood(self, ctx: _ObsContext) -> None:
        """Arrays for the vectorized likelihood: per-rule scopes, branch probabilities,
        the obs-nothing state of each branch, and which rules can overlap."""
        m, B = ctx.cum.shape
        nb = np.zeros(self.obs_words, dtype=np.uint64)
        if self._nothing >= 0:
            nb[self._nothing >> 6] = _U1 << np.uint64(self._nothing & 63)
        prob = np.zeros((m, B))
        for j, br in enumerate(ctx.branches):
            for b, (p, _, _) in enumerate(br):
                prob[j, b] = p
        ctx.prob = prob
        ctx.scope = np.bitwise_or.reduce(ctx.rep, axis=1) & ~nb if m else np.zeros((0, self.obs_words), np.uint64)
        has_n = (ctx.rep & nb).any(axis=2)
        true_n = (ctx.val & nb).any(axis=2)
        ctx.nstate = np.where(has_n, np.where(true_n, 2, 1), 0)
        # rules reporting a common observable (their conditions may still exclude each other)
        by_obs: dict[int, list[int]] = {}
        for j in range(m):
            x = words_to_int(ctx.scope[j])
            while x:
                low = x & -x
                by_obs.setdefault(low.bit_length() - 1, []).append(j)
                x ^= low
        pairs = set()
        limit = 8 * m + 10_000
        for rules in by_obs.values():
            if len(rules) * (len(rules) - 1) // 2 + len(pairs) > limit:
                ctx.pairs = None
                return
            for i, j in enumerate(rules):
                for k in rules[i + 1:]:
                    pairs.add((j, k))
        srt = sorted(pairs)
        ctx.pairs = (np.array([p[0] for p in srt], dtype=np.int64), np.array([p[1] for p in srt], dtype=np.int64))

    def _context(self, action: int) -> _ObsContext:
        if action == INIT:
            return self._contexts[-1]
        if not 0 <= action < self.num_actions:
            raise IndexError(f"action {action} out of range 0..{self.num_actions - 1}")
        return self._contexts[int(self.action_schema[action])]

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

    def observation_name(self, observation: int) -> str:
        rep, val = self._decode(observation)
        parts = []
        for i, n in enumerate(self.observable_names):
            if (rep >> i) & 1:
                parts.append(n if (val >> i) & 1 else f"(not {n})")
        return " ".join(parts) if parts else "(nothing)"

    def observation_assignment(self, observation: int) -> dict[str, bool]:
        rep, val = self._decode(observation)
        return {n: bool((val >> i) & 1) for i, n in enumerate(self.observable_names) if (rep >> i) & 1}

    def observation_id(self, assignment: dict[str, bool]) -> int:
        """The id of a partial assignment ``{"(obs-hear d_left)": True, ...}``."""
        index = {n: i for i, n in enumerate(self.observable_names)}
        rep = val = 0
        for name, v in assignment.items():
            key = name.strip()
            if key.startswith("(") and key.endswith(")"):
                key = key[1:-1]
            key = "(" + " ".join(key.lower().split()) + ")"
            if key not in index:
                raise KeyError(f"no ground observable {name!r} in this model")
            i = index[key]
            rep |= 1 << i
            if v:
                val |= 1 << i
        return self._encode_int(rep, val)

    # ------------------------------------------------------------------ observation ids

    def _hash_rows(self, both: np.ndarray) -> np.ndarray:
        """Content ids for (rep | val) word rows: the SplitMix64 finalizer of the sum of
        the mixed nonzero words (each salted by its position), top bit cleared; 0 is kept
        for the empty observation. Zero words contribute nothing, so only the columns set
        somewhere in the batch are visited, and the same observation gets the same id in
        every batch and in every model compiled from the same files."""
        n, width = both.shape
        if self._salts is None or len(self._salts) != width:
            self._salts = np.array([((k + 1) * 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
                                    for k in range(width)], dtype=np.uint64)
        acc = np.zeros(n, dtype=np.uint64)
        zero = np.uint64(0)
        for k in np.flatnonzero(both.any(axis=0)):
            w = both[:, k]
            acc += np.where(w != zero, _mix(w ^ self._salts[k]), zero)
        ids = (_mix(acc) >> _U1).astype(np.int64)
        empty = ~both.any(axis=1)
        ids[empty] = 0
        ids[(ids == 0) & ~empty] = 1
        return ids

    def _register(self, oid: int, rep: int, val: int) -> None:
        old = self._intern.get(oid)
        if old is None:
            self._intern[oid] = (rep, val)
        elif old != (rep, val):  # a 63-bit collision: never silently merge two observations
            raise PopddlError(Diagnostic(
                "error", "G032", "observation id collision between two distinct observations",
                expected="distinct ids", found=f"id {oid}"))

    def _encode_int(self, rep: int, val: int) -> int:
        if self._packed:
            return rep | (val << self.num_observables)
        row = np.concatenate([int_to_words(rep, self.obs_words), int_to_words(val, self.obs_words)])
        oid = int(self._hash_rows(row[None, :])[0])
        self._register(oid, rep, val)
        return oid

    def _decode(self, observation: int) -> tuple[int, int]:
        o = int(observation)
        if o < 0:
            raise ValueError(f"invalid observation id {o}")
        if self._packed:
            k = self.num_observables
            rep, val = o & ((1 << k) - 1), o >> k
            if val & ~rep:
                raise ValueError(f"invalid observation id {o}")
            return rep, val
        key = self._intern.get(o)
        if key is None:
            raise ValueError(
                f"observation id {o} was never produced by this model object; translate it "
                "with observation_assignment/observation_id")
        return key

    def _encode_rows(self, rep: np.ndarray, val: np.ndarray) -> np.ndarray:
        if self._packed:
            k = np.uint64(self.num_observables)
            return (rep[:, 0] | (val[:, 0] << k)).astype(np.int64)
        both = np.ascontiguousarray(np.concatenate([rep, val], axis=1))
        ids = self._hash_rows(both)
        uniq, first = np.unique(ids, return_index=True)
        w = self.obs_words
        for oid, i in zip(uniq.tolist(), first.tolist(), strict=True):
            if oid not in self._intern:
                self._register(oid, words_to_int(both[i, :w]), words_to_int(both[i, w:]))
        return ids

    # ------------------------------------------------------------------ protocol: kernels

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

    def applicable(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        n = s.shape[0]
        step = max(1, _CHUNK // max(1, self._pre.pos.shape[0]))
        if n <= step:
            return self._pre.eval(s)
        return np.concatenate([self._pre.eval(s[i:i + step]) for i in range(0, n, step)], axis=0)

    def _pre_set(self, action: int) -> ClauseSet:
        cs = self._pre_sets.get(action)
        if cs is None:
            a0, a1 = self._pre_start[action], self._pre_end[action]
            cs = self._pre_sets[action] = ClauseSet(self._pre.pos[a0:a1], self._pre.neg[a0:a1])
        return cs

    def applicable_action(self, states: np.ndarray, action: int) -> np.ndarray:
        """``bool (n,)``: the precondition of one action."""
        sat = self._pre_set(action).sat(self._states(states))
        return sat[:, 0] if sat.shape[1] == 1 else sat.any(axis=1)

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        s = self._states(states)
        if self._goal is None:
            return np.zeros(s.shape[0], dtype=bool)
        return self._goal.eval(s)[:, 0]

    def _effects(self, s: np.ndarray, action: int, k: np.ndarray):
        """Add/delete masks and rewards of local outcome ``k[i]`` in state ``s[i]``."""
        o0 = self.out_start[action]
        add = self.out_add[o0 + k]
        dele = self.out_del[o0 + k]
        rew = self.out_reward[o0 + k].copy()
        p0, p1 = self.part_start[action], self.part_start[action + 1]
        if p1 > p0:
            hit = self._part_sets.get(action)
            if hit is None:
                c0 = self._part_cond.starts[p0]
                c1 = self._part_clause_end[p1 - 1]
                hit = self._part_sets[action] = (
                    ClauseSet(self._part_cond.pos[c0:c1], self._part_cond.neg[c0:c1]),
                    self._part_cond.starts[p0:p1] - c0)
            cs, starts = hit
            held = np.logical_or.reduceat(cs.sat(s), starts, axis=1)
            active = held & (k[:, None] == self.part_outcome[p0:p1][None, :])
            m = active[:, :, None]
            add = add | np.bitwise_or.reduce(np.where(m, self.part_add[p0:p1][None], np.uint64(0)), axis=1)
            dele = dele | np.bitwise_or.reduce(np.where(m, self.part_del[p0:p1][None], np.uint64(0)), axis=1)
            rew += active @ self.part_reward[p0:p1]
        return add, dele, rew

    def step(self, states: np.ndarray, action: int, seeds: np.ndarray) -> StepBatch:
        s = self._states(states)
        ctx = self._context(action)
        seeds = np.asarray(seeds, dtype=np.uint64).reshape(-1)
        u0 = pair_uniforms(seeds, np.zeros(len(seeds), dtype=np.uint64))  # draw 0: the outcome
        ok = self.applicable_action(s, action)
        o0, o1 = self.out_start[action], self.out_start[action + 1]
        k = np.minimum(np.searchsorted(self._out_cum[o0:o1], u0, side="right"), o1 - o0 - 1)
        add, dele, rew = self._effects(s, action, k)
        nxt = (s & ~dele) | add
        if not ok.all():
            bad = ~ok
            nxt[bad] = s[bad]
            rew[bad] = self.inapplicable_reward
            k = np.where(ok, k, -1)
        term = self.is_terminal(nxt)
        if self.goal_reward:
            rew = rew + np.where(term & ok, self.goal_reward, 0.0)
        obs = self._sample_obs(nxt, ctx, seeds, 1)
        return StepBatch(nxt, rew.astype(np.float64), obs, term, k.astype(np.int32))

    def observe(self, states: np.ndarray, action: int, seeds: np.ndarray) -> np.ndarray:
        s = self._states(states)
        ctx = self._context(action)
        # draw 0 of each seed picks the outcome in step; observations use draws 1.., so
        # step(...).observations == observe(step(...).next_states, action, same seeds)
        return self._sample_obs(s, ctx, seeds, 1)

    SPARSE_OBS_WORDS = 4  # wider observation masks: scatter the few set words instead

    def _scatter_branches(self, ctx: _ObsContext, rows, cols, choice, rep, val) -> None:
        """OR the chosen branches into ``rep``/``val`` through their nonzero words only: a
        branch reports a handful of observables, so with wide masks this touches a few
        words per (state, rule) pair instead of all of them."""
        if ctx.sparse is None:
            m, B, W = ctx.rep.shape
            flat = ctx.rep.reshape(m * B, W)
            r, w = np.nonzero(flat)  # sorted by branch
            count = np.bincount(r, minlength=m * B)
            start = np.concatenate([[0], np.cumsum(count)[:-1]])
            ctx.sparse = (start, count, w, flat[r, w], ctx.val.reshape(m * B, W)[r, w])
        start, count, word, rbits, vbits = ctx.sparse
        B = ctx.rep.shape[1]
        branch = cols * B + choice
        c = count[branch]
        total = int(c.sum())
        if total == 0:
            return
        begin = np.repeat(start[branch], c)
        offs = np.arange(total) - np.repeat(np.cumsum(c) - c, c)
        e = begin + offs
        target = np.repeat(rows, c)
        np.bitwise_or.at(rep, (target, word[e]), rbits[e])
        np.bitwise_or.at(val, (target, word[e]), vbits[e])

    def _sample_obs(self, s: np.ndarray, ctx: _ObsContext, seeds: np.ndarray, offset: int) -> np.ndarray:
        """Each enabled rule ``j`` picks its branch with draw ``offset + j`` of the state's
        seed; only enabled (state, rule) pairs are touched, so a context with thousands of
        ground rules costs what its enabled rules cost."""
        n = s.shape[0]
        if len(ctx.rules) == 0:
            return np.zeros(n, dtype=np.int64)  # the empty observation is id 0 either way
        rows, cols = np.nonzero(ctx.cond.eval(s))
        if len(rows) == 0:
            return np.zeros(n, dtype=np.int64)
        u = pair_uniforms(np.asarray(seeds, dtype=np.uint64)[rows], cols + offset)
        choice = (u[:, None] >= ctx.cum[cols]).sum(axis=1)
        first = np.empty(len(rows), dtype=bool)
        first[0] = True
        np.not_equal(rows[1:], rows[:-1], out=first[1:])
        starts = np.flatnonzero(first)
        hit = rows[starts]
        rep = np.zeros((n, self.obs_words), dtype=np.uint64)
        val = np.zeros((n, self.obs_words), dtype=np.uint64)
        if self.obs_words > self.SPARSE_OBS_WORDS:
            self._scatter_branches(ctx, rows, cols, choice, rep, val)
        else:
            rep[hit] = np.bitwise_or.reduceat(ctx.rep[cols, choice], starts, axis=0)
            val[hit] = np.bitwise_or.reduceat(ctx.val[cols, choice], starts, axis=0)
        if self._nothing >= 0:
            w, b = self._nothing >> 6, np.uint64(self._nothing & 63)
            nbit = _U1 << b
            others = val.copy()
            others[:, w] &= ~nbit
            drop = ((val[:, w] & nbit) != 0) & (others != 0).any(axis=1)
            rep[drop, w] &= ~nbit
            val[drop, w] &= ~nbit
        return self._encode_rows(rep, val)

    def _pattern_dist(self, ctx_id: int, ctx: _ObsContext, pattern: tuple, drop_nothing=True) -> dict:
        """Exact distribution {(rep, val): p} when the rules ``pattern`` (indices into the
        context) fire and no other."""
        key = (ctx_id, pattern, drop_nothing)
        hit = self._dist_cache.get(key)
        if hit is not None:
            return hit
        dist = {(0, 0): 1.0}
        for j in pattern:
            nxt: dict = {}
            for (r0, v0), p0 in dist.items():
                for p, r, v in ctx.branches[j]:
                    if p <= 0:
                        continue
                    kk = (r0 | r, v0 | v)
                    nxt[kk] = nxt.get(kk, 0.0) + p0 * p
            dist = nxt
            if len(dist) > self.max_observation_support:
                raise PopddlError(Diagnostic(
                    "error", "G031", "observation distribution too large to enumerate",
                    breadcrumb=(f"after {self.action_name(-1) if ctx_id == len(self._contexts) - 1 else self.schema_names[ctx_id]}",),
                    expected=f"at most {self.max_observation_support} observations",
                    found=f"more than {len(dist)}"))
        if self._nothing >= 0 and drop_nothing:
            nb = 1 << self._nothing
            final: dict = {}
            for (r, v), p in dist.items():
                if v & nb and v & ~nb:
                    r, v = r & ~nb, v & ~nb
                final[(r, v)] = final.get((r, v), 0.0) + p
            dist = final
        if len(self._dist_cache) > 65536:
            self._dist_cache.clear()
        self._dist_cache[key] = dist
        return dist

    def _patterns(self, s: np.ndarray, ctx: _ObsContext):
        """The distinct sets of enabled rules over the batch, and each state's set."""
        en = ctx.cond.eval(s)
        packed = np.packbits(en, axis=1)
        keys = np.ascontiguousarray(packed).view(np.dtype((np.void, packed.shape[1]))).reshape(-1)
        _, first, inv = np.unique(keys, return_index=True, return_inverse=True)
        pats = [tuple(np.flatnonzero(en[i]).tolist()) for i in first]
        return pats, inv.reshape(-1)

    def _ctx_id(self, action: int) -> int:
        return len(self._contexts) - 1 if action == INIT else int(self.action_schema[action])

    def _components(self, ctx_id: int, ctx: _ObsContext, pattern: tuple) -> list:
        """Enabled rules grouped by overlapping scope (obs-nothing aside): groups are
        independent, so the likelihood factorizes over them."""
        key = ("components", ctx_id, pattern)
        hit = self._dist_cache.get(key)
        if hit is not None:
            return hit
        nb = (1 << self._nothing) if self._nothing >= 0 else 0
        groups: list[tuple[int, list[int]]] = []
        for j in pattern:
            scope = 0
            for _, r, _ in ctx.branches[j]:
                scope |= r
            scope &= ~nb
            merged = [j]
            rest = []
            for g_scope, g_rules in groups:
                if g_scope & scope:
                    scope |= g_scope
                    merged.extend(g_rules)
                else:
                    rest.append((g_scope, g_rules))
            groups = [*rest, (scope, sorted(merged))]
        out = []
        for scope, rules in groups:
            sub = tuple(sorted(rules))
            out.append((scope, self._pattern_dist(ctx_id, ctx, sub, drop_nothing=False)))
        self._dist_cache[key] = out
        return out

    def _likelihood(self, ctx_id: int, ctx: _ObsContext, pattern: tuple, rep: int, val: int) -> float:
        nb = (1 << self._nothing) if self._nothing >= 0 else 0
        comps = self._components(ctx_id, ctx, pattern)
        covered = 0
        for scope, _ in comps:
            covered |= scope
        if rep & ~nb & ~covered:
            return 0.0
        p_u = p_uf = p_all = 1.0
        for scope, dist in comps:
            rt, vt = rep & scope, val & scope
            a = [0.0, 0.0, 0.0]  # obs-nothing unreported, false, true
            for (r, v), p in dist.items():
                if (r & ~nb) == rt and (v & ~nb) == vt:
                    a[0 if not r & nb else (2 if v & nb else 1)] += p
            p_u *= a[0]
            p_uf *= a[0] + a[1]
            p_all *= a[0] + a[1] + a[2]
        if not nb:
            return p_all
        p_f, p_t = max(0.0, p_uf - p_u), max(0.0, p_all - p_uf)  # differences of products: clamp rounding
        o_n = 0 if not rep & nb else (2 if val & nb else 1)
        if val & ~nb:  # a positive observable: a true obs-nothing was dropped
            return (p_u + p_t, p_f, 0.0)[o_n]
        return (p_u, p_f, p_t)[o_n]

    def observation_likelihood(self, states: np.ndarray, action: int, observation: int,
                               *, method: str = "auto") -> np.ndarray:
        """``Z(o | s', a)`` per state. ``method="patterns"`` forces the exact per-pattern
        computation (the twin the tests compare the vectorized path against)."""
        s = self._states(states)
        ctx = self._context(action)
        rep, val = self._decode(observation)
        if len(ctx.rules) == 0:
            return np.full(s.shape[0], 1.0 if (rep, val) == (0, 0) else 0.0)
        if method == "auto" and ctx.pairs is not None:
            return self._likelihood_vectorized(s, ctx, self._ctx_id(action), rep, val)
        return self._likelihood_patterns(s, ctx, self._ctx_id(action), rep, val)

    def _likelihood_patterns(self, s, ctx: _ObsContext, cid: int, rep: int, val: int) -> np.ndarray:
        pats, inv = self._patterns(s, ctx)
        probs = np.array([self._likelihood(cid, ctx, p, rep, val) for p in pats])
        return probs[inv]

    def _likelihood_vectorized(self, s, ctx: _ObsContext, cid: int, rep: int, val: int) -> np.ndarray:
        """States whose enabled rules report disjoint observables: the likelihood is a
        product over enabled rules of the chance that the rule's branch agrees with the
        observation on its scope (obs-nothing combined as in :meth:`_likelihood`); the
        other states go through the exact per-pattern computation."""
        n, W = s.shape[0], self.obs_words
        nbit = (1 << self._nothing) if self._nothing >= 0 else 0
        R = int_to_words(rep & ~nbit, W)
        V = int_to_words(val & ~nbit, W)
        nbw = int_to_words(nbit, W)
        rj, vj = R[None, :] & ctx.scope, V[None, :] & ctx.scope  # (m, W)
        match = (((ctx.rep & ~nbw) == rj[:, None, :]) & ((ctx.val & ~nbw) == vj[:, None, :])).all(axis=2)
        pm = ctx.prob * match
        a = np.stack([(pm * (ctx.nstate == v)).sum(axis=1) for v in range(3)], axis=1)  # (m, 3)
        en = ctx.cond.eval(s)
        rows, cols = np.nonzero(en)
        p_u, p_uf, p_all = np.ones(n), np.ones(n), np.ones(n)
        union = np.zeros((n, W), dtype=np.uint64)
        if len(rows):
            first = np.empty(len(rows), dtype=bool)
            first[0] = True
            np.not_equal(rows[1:], rows[:-1], out=first[1:])
            starts = np.flatnonzero(first)
            hit = rows[starts]
            ac = a[cols]
            p_u[hit] = np.multiply.reduceat(ac[:, 0], starts)
            p_uf[hit] = np.multiply.reduceat(ac[:, 0] + ac[:, 1], starts)
            p_all[hit] = np.multiply.reduceat(ac.sum(axis=1), starts)
            union[hit] = np.bitwise_or.reduceat(ctx.scope[cols], starts, axis=0)
        if nbit:
            p_f, p_t = np.maximum(0.0, p_uf - p_u), np.maximum(0.0, p_all - p_uf)
            o_n = 0 if not rep & nbit else (2 if val & nbit else 1)
            if val & ~nbit:
                out = (p_u + p_t, p_f, np.zeros(n))[o_n]
            else:
                out = (p_u, p_f, p_t)[o_n]
        else:
            out = p_all
        out = np.where((R[None, :] & ~union).any(axis=1), 0.0, out)
        pj, pk = ctx.pairs
        if len(pj):
            over = (en[:, pj] & en[:, pk]).any(axis=1)
            if over.any():
                out = out.copy()
                out[over] = self._likelihood_patterns(s[over], ctx, cid, rep, val)
        return out

    def observation_distribution(self, state: np.ndarray, action: int) -> tuple[np.ndarray, np.ndarray]:
        s = self._states(state)[:1]
        ctx = self._context(action)
        if len(ctx.rules) == 0:
            return np.zeros(1, dtype=np.int64), np.ones(1)
        pats, _ = self._patterns(s, ctx)
        dist = self._pattern_dist(self._ctx_id(action), ctx, pats[0])
        items = sorted(dist.items())
        ids = np.array([self._encode_int(r, v) for (r, v), _ in items], dtype=np.int64)
        probs = np.array([p for _, p in items])
        order = np.argsort(ids, kind="stable")
        return ids[order], probs[order]

    def successors(self, states: np.ndarray, action: int):
        s = self._states(states)
        n = s.shape[0]
        o0, o1 = self.out_start[action], self.out_start[action + 1]
        K = max(1, o1 - o0)
        ok = self.applicable_action(s, action)
        nxt = np.empty((n, K, self.state_words), dtype=np.uint64)
        rew = np.zeros((n, K))
        for j in range(o1 - o0):
            add, dele, r = self._effects(s, action, np.full(n, j, dtype=np.int64))
            nxt[:, j] = (s & ~dele) | add
            rew[:, j] = r
        probs = np.tile(self.out_prob[o0:o1], (n, 1))
        if self.goal_reward:
            term = self.is_terminal(nxt.reshape(-1, self.state_words)).reshape(n, K)
            rew += np.where(term, self.goal_reward, 0.0)
        if not ok.all():
            bad = ~ok
            nxt[bad] = s[bad][:, None, :]
            probs[bad] = 0.0
            probs[bad, 0] = 1.0
            rew[bad] = 0.0
            rew[bad, 0] = self.inapplicable_reward
        return nxt, probs, rew

    # ------------------------------------------------------------------ convenience

    def outcome_count(self, action: int) -> int:
        return int(self.out_start[action + 1] - self.out_start[action])

    num_outcomes = outcome_count

    def action_key(self, action: int) -> str:
        """The key online adaptation counts outcomes under: the ground action's name."""
        return self.action_names[action]

    def outcome_probabilities(self, action: int) -> np.ndarray:
        return self.out_prob[self.out_start[action]:self.out_start[action + 1]].copy()

    def set_outcome_probabilities(self, action: int, probs) -> None:
        """Replace one action's outcome distribution (online adaptation of effect
        probabilities); ``probs`` must be a distribution over its outcomes."""
        o0, o1 = self.out_start[action], self.out_start[action + 1]
        p = np.asarray(probs, dtype=np.float64).reshape(-1)
        if p.shape != (o1 - o0,) or (p < 0).any() or abs(p.sum() - 1.0) > 1e-6:
            raise ValueError(
                f"{self.action_names[action]} has {o1 - o0} outcomes; expected a distribution "
                f"over them, got {p.tolist()}")
        p = p / p.sum()
        self.out_prob[o0:o1] = p
        c = np.cumsum(p)
        c[-1] = 1.0
        self._out_cum[o0:o1] = c

    def rules_for(self, action: int) -> list[str]:
        return [self.rule_names[r] for r in self._context(action).rules]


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
