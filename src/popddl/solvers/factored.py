"""DESPOT on the factored model: packed states, bounds without enumeration, engine choice.

``FactoredDespot(model, config, ...)`` has the interface of
:class:`popddl.solvers.despot.Despot` (``plan(belief, rng)``, ``stats``, ``warmup``) and
searches with :mod:`popddl.solvers.factored_kernels` on a
:class:`popddl.model.compiled.CompiledModel`'s arrays: scenario states are rows of
``uint64`` words, memory grows with scenarios and tree nodes only, and nothing enumerates
the state space.

Bounds (per scenario, discounted from the scenario's depth; see ``docs/planning.md``):

- lower: the default policy's return on the scenario's streams (a blind action or uniform
  over the applicable actions: both use only what the agent knows, so the value is that of
  an executable policy);
- upper ``"relaxed"``: per belief node, a delete relaxation from the union of the node's
  scenarios (literals "atom true" / "atom false" only become reachable), which gives the
  first step at which each reward source can fire; repeatable rewards are summed per step,
  one-shot rewards (parts consuming an atom nothing adds) once and only in the scenarios
  where the atom holds, terminal rewards once, and step costs on every step before the
  episode can end (``FactoredArrays.relaxed_tables``, ``factored_kernels.relaxed_node``).
  Admissible for every scenario, not only in expectation;
- upper ``"trivial"``: the largest one-step reward r_max on every remaining step (or
  ``r_max`` given); it also caps the relaxed bound.

``choose_engine(model)`` is ``--engine auto``: a breadth-first count of the reachable
states with a cap and a wall-clock limit decides between the tabular kernel and this one.
"""

from __future__ import annotations

import time

import numpy as np

from popddl.model.random import draw_seeds
from popddl.solvers import factored_kernels as FK
from popddl.solvers.budget import clock as budget_clock
from popddl.solvers.despot import DespotConfig, SearchStats
from popddl.solvers.policies import BlindPolicy, RandomPolicy, RelaxedPolicy


class FactoredArrays:
    """The compiled model's arrays in the layout the factored kernels read."""

    def __init__(self, model):
        self.model = model
        W = model.state_words
        A = model.num_actions
        self.W, self.A = W, A
        pre = model._pre
        self.pre_pos = np.ascontiguousarray(pre.pos, dtype=np.uint64)
        self.pre_neg = np.ascontiguousarray(pre.neg, dtype=np.uint64)
        pre_start = np.append(np.asarray(model._pre_start, dtype=np.int64), pre.pos.shape[0])
        if not np.array_equal(pre_start[1:-1], np.asarray(model._pre_end[:-1], dtype=np.int64)):
            raise ValueError("precondition clauses are not contiguous per action")
        pc = model._part_cond
        part_cstart = np.append(np.asarray(pc.starts, dtype=np.int64), pc.pos.shape[0])
        out_start = np.asarray(model.out_start, dtype=np.int64)
        part_start = np.asarray(model.part_start, dtype=np.int64)
        self.freq = _atom_frequencies(model)
        part_key = _key_atoms(pc.pos, part_cstart, self.freq)
        part_owner = np.repeat(np.arange(A, dtype=np.int64), np.diff(part_start))
        pk = _key_index(part_key, part_owner, A, W)
        self.tr_i = (pre_start, out_start, part_start,
                     np.asarray(model.part_outcome, dtype=np.int64), part_cstart,
                     part_key, *pk[:5])
        self.tr_f = (np.asarray(model._out_cum, dtype=np.float64),
                     np.asarray(model.out_reward, dtype=np.float64),
                     np.asarray(model.part_reward, dtype=np.float64),
                     np.array([model.goal_reward, model.inapplicable_reward], dtype=np.float64))
        u = np.uint64

        def rows(x):
            x = np.ascontiguousarray(x, dtype=u)
            return x.reshape(-1, W) if x.size else np.zeros((0, W), dtype=u)

        self.tr_u = (rows(model.out_add), rows(model.out_del), rows(model.part_add),
                     rows(model.part_del), rows(pc.pos), rows(pc.neg), pk[5])
        if model._goal is not None:
            self.goal_pos, self.goal_neg = rows(model._goal.pos), rows(model._goal.neg)
        else:
            self.goal_pos = self.goal_neg = np.zeros((0, W), dtype=u)
        self._observation_arrays(model)

    def _observation_arrays(self, model) -> None:
        Wo = model.obs_words
        ctxs = model._contexts[:-1]  # the last context is the initial observation's
        B = max([c.cum.shape[1] for c in ctxs if len(c.rules)] + [1])
        ctx_start = [0]
        cstart = [0]
        pos, neg, cum, rep, val = [], [], [], [], []
        for c in ctxs:
            m = len(c.rules)
            if m:
                block = c.cond
                ends = np.append(block.starts[1:], block.pos.shape[0])
                for j in range(m):
                    cstart.append(cstart[-1] + int(ends[j] - block.starts[j]))
                pos.append(block.pos)
                neg.append(block.neg)
                cc = np.full((m, B), 2.0)
                cc[:, :c.cum.shape[1]] = c.cum
                cum.append(cc)
                rr = np.zeros((m, B, Wo), dtype=np.uint64)
                vv = np.zeros((m, B, Wo), dtype=np.uint64)
                rr[:, :c.rep.shape[1]] = c.rep
                vv[:, :c.val.shape[1]] = c.val
                rep.append(rr)
                val.append(vv)
            ctx_start.append(ctx_start[-1] + m)
        W = self.W

        def cat(parts, shape, dtype):
            return (np.ascontiguousarray(np.concatenate(parts), dtype=dtype) if parts
                    else np.zeros(shape, dtype=dtype))

        ctx_start = np.asarray(ctx_start, dtype=np.int64)
        cstart = np.asarray(cstart, dtype=np.int64)
        rule_key = _key_atoms(cat(pos, (0, W), np.uint64), cstart, self.freq)
        rule_owner = np.repeat(np.arange(len(ctxs), dtype=np.int64), np.diff(ctx_start))
        rk = _key_index(rule_key, rule_owner, len(ctxs), W)
        self.ob_i = (np.asarray(model.action_schema, dtype=np.int64), ctx_start, cstart,
                     np.array([model._nothing], dtype=np.int64), rule_key, *rk[:5])
        self.ob_f = cat(cum, (0, B), np.float64)
        rep_all = cat(rep, (0, B, Wo), np.uint64)
        # per rule, every observable atom one of its branches can report
        cover = np.ascontiguousarray(np.bitwise_or.reduce(rep_all, axis=1) if len(rep_all)
                                     else np.zeros((0, Wo), dtype=np.uint64), dtype=np.uint64)
        self.ob_u = (cat(pos, (0, W), np.uint64), cat(neg, (0, W), np.uint64),
                     rep_all, cat(val, (0, B, Wo), np.uint64), rk[5], cover)
        self.obs_words = Wo

    def relevant_observables(self, n: int = 256) -> np.ndarray:
        """The observable atoms (a ``uint64`` mask of ``obs_words``) whose readings can tell
        something that matters: an observation rule reports them whose condition mentions
        an atom that is uncertain in b0 (true in some of ``n`` draws, false in others, seeded
        ``default_rng(0)``) and appears in the condition of a positive reward (the guard
        of a positive conditional part, the precondition of an action with a positive
        outcome, the goal when it pays). The nothing-observation atom is always kept;
        every atom is kept when none qualifies."""
        W, Wo = self.W, self.obs_words
        u = np.uint64
        full = np.full(Wo, np.iinfo(np.uint64).max, dtype=u)
        try:
            s = np.ascontiguousarray(self.model.initial_belief().sample(
                n, np.random.default_rng(0)), dtype=u).reshape(-1, W)
        except Exception:  # a belief that cannot be sampled: keep every reading
            return full
        uncertain = np.bitwise_or.reduce(s, axis=0) & ~np.bitwise_and.reduce(s, axis=0)
        pre_start, out_start, _, _, part_cstart = self.tr_i[:5]
        _, out_reward, part_reward, scal = self.tr_f
        ppos, pneg = self.tr_u[4], self.tr_u[5]
        need = np.zeros(W, dtype=u)
        for p in np.flatnonzero(part_reward > 0):
            rows = slice(part_cstart[p], part_cstart[p + 1])
            need |= np.bitwise_or.reduce(ppos[rows] | pneg[rows], axis=0, initial=u(0))
        owners = np.repeat(np.arange(self.A), np.diff(out_start))
        for a in np.unique(owners[out_reward > 0]):
            rows = slice(pre_start[a], pre_start[a + 1])
            need |= np.bitwise_or.reduce(self.pre_pos[rows] | self.pre_neg[rows], axis=0,
                                         initial=u(0))
        if scal[0] > 0 and len(self.goal_pos):
            need |= np.bitwise_or.reduce(self.goal_pos | self.goal_neg, axis=0)
        hot = need & uncertain
        rpos, rneg, cover = self.ob_u[0], self.ob_u[1], self.ob_u[5]
        cstart = self.ob_i[2]
        keep = np.zeros(Wo, dtype=u)
        for r in range(len(cover)):
            rows = slice(cstart[r], cstart[r + 1])
            cond = np.bitwise_or.reduce(rpos[rows] | rneg[rows], axis=0, initial=u(0))
            if (cond & hot).any():
                keep |= cover[r]
        if not keep.any():
            return full
        nothing = int(self.ob_i[3][0])
        if nothing >= 0:
            keep[nothing >> 6] |= u(1) << u(nothing & 63)
        return keep

    def projected(self, keep: np.ndarray) -> FactoredArrays:
        """A copy whose observation rules report only the atoms of ``keep`` (the search's
        observation function; the model and the belief updates keep every reading)."""
        import copy

        out = copy.copy(self)
        pos, neg, rep, val, kmask, cover = self.ob_u
        keep = np.asarray(keep, dtype=np.uint64)
        out.ob_u = (pos, neg, np.ascontiguousarray(rep & keep), np.ascontiguousarray(val & keep),
                    kmask, np.ascontiguousarray(cover & keep))
        return out

    def kernel_args(self):
        return (self.tr_i, self.tr_f, self.tr_u, self.ob_i, self.ob_f, self.ob_u, self.pre_pos,
                self.pre_neg, self.goal_pos, self.goal_neg)

    def step(self, states, actions, seeds, compiled: bool = True):
        """Batch step through the kernel: (next states, rewards, observation keys, terminal)."""
        mod = FK if compiled and FK.COMPILED else FK.twin()
        s = np.ascontiguousarray(states, dtype=np.uint64).reshape(-1, self.W)
        n = s.shape[0]
        out = np.zeros_like(s)
        rew = np.zeros(n)
        keys = np.zeros(n, dtype=np.int64)
        term = np.zeros(n, dtype=np.bool_)
        with np.errstate(over="ignore"):
            mod.step_batch(s, np.asarray(actions, dtype=np.int64).reshape(-1),
                           np.asarray(seeds, dtype=np.uint64).reshape(-1), out, rew, keys, term,
                           np.zeros(self.W, dtype=np.uint64), np.zeros(self.obs_words, np.uint64),
                           np.zeros(self.obs_words, np.uint64), *self.kernel_args())
        return out, rew, keys, term

    # ------------------------------------------------------------------ bounds
    def relaxed_tables(self):
        """The tables of the per-node relaxed bound (``factored_kernels.relaxed_node``):
        (hx_i, hx_f) as the kernel reads them, computed once. Reward sources by class:

        - an outcome whose effects make a goal clause true whatever the state is
          *terminal*: its own reward, once, on the last step; each positive part of it,
          and a positive part whose effects (with its outcome's) make a goal clause
          true, is a terminal part: its outcome's reward and every positive part of that
          outcome, once, from the layer its guard can hold;
        - a positive part that *consumes* an atom x (its guard, or its action's
          precondition, needs x in every clause; the part or its outcome deletes x; and
          no outcome or part of the model adds x) is *one-shot*: after it x stays false,
          so all parts consuming x earn at most once, and only in a scenario where x
          holds (group value: the best sum of one outcome's parts of the group);
        - every other reward is *repeatable*: a step earns at most the best enabled
          outcome's reward (negative too: step costs count) plus its enabled repeatable
          parts, or the inapplicable reward.
        Negative parts are dropped (an upper bound: a guarded penalty may not fire)."""
        cached = getattr(self, "_relaxed_tables", None)
        if cached is not None:
            return cached
        W, A = self.W, self.A
        nat = len(self.model.atom_names)
        pre_start, out_start, part_start, part_outcome, part_cstart = self.tr_i[:5]
        _, out_reward, part_reward, scal = self.tr_f
        out_add, out_del, part_add, part_del, ppos, pneg = self.tr_u[:6]

        def bits(rows):
            rows = np.ascontiguousarray(rows, dtype=np.uint64).reshape(-1, W)
            b = np.unpackbits(rows.view(np.uint8), axis=1, bitorder="little")
            return b[:, :nat].astype(bool)

        n_pre, n_pc, n_goal = len(self.pre_pos), len(ppos), len(self.goal_pos)
        cpos = np.concatenate([bits(self.pre_pos), bits(ppos), bits(self.goal_pos)])
        cneg = np.concatenate([bits(self.pre_neg), bits(pneg), bits(self.goal_neg)])
        n_cl = len(cpos)
        n_part = len(part_outcome)
        part_owner = np.repeat(np.arange(A, dtype=np.int64), np.diff(part_start))
        cl_kind = np.concatenate([np.zeros(n_pre), np.ones(n_pc), np.full(n_goal, 2)]
                                 ).astype(np.int64)
        cl_owner = np.concatenate([
            np.repeat(np.arange(A), np.diff(pre_start)),
            np.repeat(np.arange(n_part), np.diff(part_cstart)),
            np.zeros(n_goal)]).astype(np.int64)
        need = (cpos.sum(axis=1) + cneg.sum(axis=1)).astype(np.int64)
        need[(cpos & cneg).any(axis=1)] = FK.INF_T  # a contradictory clause never holds
        # occurrences: literal 2x (x true) and 2x + 1 (x false) -> clauses
        ci, ai = np.nonzero(cpos)
        cj, aj = np.nonzero(cneg)
        lits = np.concatenate([2 * ai, 2 * aj + 1])
        cls = np.concatenate([ci, cj])
        order = np.lexsort((cls, lits))
        occ_clause = cls[order].astype(np.int64)
        occ_start = np.searchsorted(lits[order], np.arange(2 * nat + 1)).astype(np.int64)
        empty_cl = np.flatnonzero(need == 0).astype(np.int64)
        # clauses -> their literals (the relaxed plans walk back through them)
        order_c = np.lexsort((lits, cls))
        cl_lit = lits[order_c].astype(np.int64)
        cl_lit_start = np.searchsorted(cls[order_c], np.arange(n_cl + 1)).astype(np.int64)

        n_out = len(out_reward)
        oadd, odel = bits(out_add), bits(out_del)
        padd, pdel = bits(part_add), bits(part_del)

        def csr(add, dele):
            rows, lits_ = [], []
            for i in range(len(add)):
                li = np.concatenate([2 * np.flatnonzero(add[i]),
                                     2 * np.flatnonzero(dele[i] & ~add[i]) + 1])
                rows.append(len(li))
                lits_.append(li)
            start = np.concatenate([[0], np.cumsum(rows)]).astype(np.int64)
            return start, (np.concatenate(lits_) if lits_ else np.zeros(0)).astype(np.int64)

        eff_o_start, eff_o_lit = csr(oadd, odel)
        eff_p_start, eff_p_lit = csr(padd, pdel)
        part_glob = (out_start[part_owner] + part_outcome).astype(np.int64)
        gpos, gneg = bits(self.goal_pos), bits(self.goal_neg)
        ok_goal = ~(gpos & gneg).any(axis=1)
        # everything a part of each outcome may add
        out_any_padd = np.zeros((n_out, nat), dtype=bool)
        for p in range(n_part):
            out_any_padd[part_glob[p]] |= padd[p]
        pos_reward = np.maximum(part_reward, 0.0)
        out_pos_parts = np.zeros(n_out)
        np.add.at(out_pos_parts, part_glob, pos_reward)

        def makes_goal(add, dele, o):
            if not len(gpos):
                return False
            hit = ((gpos & ~add).sum(axis=1) == 0) & ((gneg & ~dele).sum(axis=1) == 0)
            hit &= ~(gneg & (oadd[o] | out_any_padd[o])).any(axis=1)
            return bool((hit & ok_goal).any())

        always = np.array([makes_goal(oadd[o], odel[o], o) for o in range(n_out)], dtype=bool)
        # step costs count: an ordinary outcome's own reward, negative or not; an outcome
        # that always ends the episode is never an ordinary step, and as a terminal step
        # earns its own reward (its positive parts are terminal parts, below)
        rep_out = np.where(always, -np.inf, out_reward)
        term_out = np.where(always, out_reward, -np.inf)
        added_anywhere = oadd.any(axis=0) | padd.any(axis=0)
        pre_common = np.ones((A, nat), dtype=bool)
        for a in range(A):
            if pre_start[a + 1] > pre_start[a]:
                pre_common[a] = cpos[pre_start[a]:pre_start[a + 1]].all(axis=0)
            else:
                pre_common[a] = False
        groups_amo = self.at_most_one_groups()
        anchors = None
        if groups_amo:
            # per part: for each at-most-one group, the group's atoms its guard needs (one
            # per clause); two parts needing different atoms of one group never co-fire
            anchors = []
            for p in range(n_part):
                c0, c1 = n_pre + part_cstart[p], n_pre + part_cstart[p + 1]
                anchors.append([_clause_anchor(cpos[c0:c1], g) for g in groups_amo])
        part_kind = np.zeros(n_part, dtype=np.int64)
        part_group = np.full(n_part, -1, dtype=np.int64)
        part_val = np.zeros(n_part)
        part_tight = np.zeros(n_part)  # the same, where the at-most-one groups hold
        groups: dict[int, int] = {}
        grp_sum: dict[tuple[int, int], float] = {}
        for p in range(n_part):
            if part_reward[p] <= 0:
                continue
            o = part_glob[p]
            a = part_owner[p]
            if always[o] or makes_goal(oadd[o] | padd[p], odel[o] | pdel[p], o):
                # terminal: the step that fires it ends the episode and earns at most its
                # outcome's reward and every positive part of that outcome
                part_kind[p] = 3
                part_val[p] = out_reward[o] + out_pos_parts[o]
                part_tight[p] = part_val[p]
                if anchors is not None:  # less what cannot fire beside p
                    same = np.flatnonzero(part_glob == o)
                    apart = [q for q in same if q != p and any(
                        _exclusive(x, y) for x, y in zip(anchors[p], anchors[q], strict=True))]
                    part_tight[p] -= pos_reward[apart].sum()
                continue
            c0, c1 = n_pre + part_cstart[p], n_pre + part_cstart[p + 1]
            common = cpos[c0:c1].all(axis=0) if c1 > c0 else np.zeros(nat, dtype=bool)
            common |= pre_common[a]
            used = common & (pdel[p] | odel[o]) & ~(padd[p] | oadd[o]) & ~added_anywhere
            if used.any():
                x = int(np.flatnonzero(used)[0])
                g = groups.setdefault(x, len(groups))
                part_kind[p] = 2
                part_group[p] = g
                grp_sum[(g, o)] = grp_sum.get((g, o), 0.0) + float(part_reward[p])
            else:
                part_kind[p] = 1
                part_val[p] = part_tight[p] = part_reward[p]
        grp_atom = np.array(sorted(groups, key=groups.get), dtype=np.int64)
        grp_r = np.zeros(len(groups))
        for (g, _), v in grp_sum.items():
            grp_r[g] = max(grp_r[g], v)
        i64 = np.int64
        hx_i = tuple(np.ascontiguousarray(x, dtype=i64) for x in (
            need, cl_kind, cl_owner, occ_start, occ_clause, eff_o_start, eff_o_lit, eff_p_start,
            eff_p_lit, part_kind, part_group, grp_atom, empty_cl, out_start, part_glob,
            part_start, part_owner, cl_lit_start, cl_lit,
            # how many terminal sources (terminal parts and outcomes): the goal-directed
            # default policy runs only where there is one
            np.array([int((part_kind == 3).sum() + always.sum())])))
        hx_f, hx_f_tight = (tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (
            rep_out, term_out, pv, grp_r, np.array([scal[0], scal[1]])))
            for pv in (part_val, part_tight))
        atom_mask = np.zeros(W, dtype=np.uint64)
        for w in range(W):
            b = min(64, max(0, nat - 64 * w))
            atom_mask[w] = np.uint64((1 << b) - 1) if b < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
        self._relaxed_tables = (hx_i, hx_f, atom_mask, (2 * nat, n_cl, A, n_part, len(groups),
                                                        n_out), hx_f_tight)
        return self._relaxed_tables

    def at_most_one_groups(self) -> list[np.ndarray]:
        """Atom sets (boolean masks) of which no transition makes two true when at most one
        was (checked on the compiled masks: every add of a group atom comes with a guard or
        precondition that needs one group atom in every clause and deletes it, or deletes
        every other group atom; two adds in one outcome need different anchor atoms or add
        the same atom). Candidates: the atoms of one predicate. Whether the states hold at
        most one is checked where they are known (``FactoredDespot`` checks its root
        scenarios), so the groups are used only when that holds too."""
        cached = getattr(self, "_amo", None)
        if cached is not None:
            return cached
        W, A = self.W, self.A
        nat = len(self.model.atom_names)
        pre_start, out_start, part_start, part_outcome, part_cstart = self.tr_i[:5]
        out_add, out_del, part_add, part_del, ppos, _ = self.tr_u[:6]

        def bits(rows):
            rows = np.ascontiguousarray(rows, dtype=np.uint64).reshape(-1, W)
            return np.unpackbits(rows.view(np.uint8), axis=1,
                                 bitorder="little")[:, :nat].astype(bool)

        by_pred: dict[str, list[int]] = {}
        for i, name in enumerate(self.model.atom_names):
            by_pred.setdefault(name.strip("()").split(" ")[0], []).append(i)
        oadd, odel, padd, pdel = bits(out_add), bits(out_del), bits(part_add), bits(part_del)
        prepos, cpos = bits(self.pre_pos), bits(ppos)
        part_owner = np.repeat(np.arange(A), np.diff(part_start))
        part_glob = out_start[part_owner] + part_outcome
        out_owner = np.repeat(np.arange(A), np.diff(out_start))
        out = []
        for atoms in by_pred.values():
            if len(atoms) < 2:
                continue
            g = np.zeros(nat, dtype=bool)
            g[atoms] = True
            ok = True
            adders: dict[int, list[tuple[frozenset, int]]] = {}
            for o in range(len(oadd)):
                x = np.flatnonzero(oadd[o] & g)
                if len(x) == 0:
                    continue
                a = out_owner[o]
                anc = _clause_anchor(prepos[pre_start[a]:pre_start[a + 1]], g)
                if len(x) > 1 or not _consumes(anc, odel[o], g, x[0]):
                    ok = False
                    break
                adders.setdefault(o, []).append((anc, int(x[0])))
            for p in range(len(padd)) if ok else ():
                x = np.flatnonzero(padd[p] & g)
                if len(x) == 0:
                    continue
                o = part_glob[p]
                a = part_owner[p]
                anc = _clause_anchor(cpos[part_cstart[p]:part_cstart[p + 1]], g)
                if anc is None:
                    anc = _clause_anchor(prepos[pre_start[a]:pre_start[a + 1]], g)
                if len(x) > 1 or not _consumes(anc, odel[o] | pdel[p], g, x[0]):
                    ok = False
                    break
                adders.setdefault(o, []).append((anc, int(x[0])))
            if ok:
                for lst in adders.values():
                    for i in range(len(lst)):
                        for j in range(i):
                            if lst[i][1] != lst[j][1] and not _exclusive(lst[i][0], lst[j][0]):
                                ok = False
            if ok:
                out.append(g)
        try:  # keep the groups that b0's states hold (a filter; the proof is per search)
            s = self.model.initial_belief().sample(256, np.random.default_rng(0))
            b = bits(s)
            out = [g for g in out if int((b & g).sum(axis=1).max(initial=0)) <= 1]
        except Exception:  # a belief that cannot be sampled: no group
            out = []
        self._amo = out
        return out

    def at_most_one_holds(self, states: np.ndarray) -> bool:
        """Every row of ``states`` has at most one true atom of each group."""
        groups = self.at_most_one_groups()
        if not groups or len(states) == 0:
            return True
        masks = getattr(self, "_amo_masks", None)
        if masks is None:
            W = self.W
            masks = np.zeros((len(groups), W), dtype=np.uint64)
            for i, g in enumerate(groups):
                for x in np.flatnonzero(g):
                    masks[i, x >> 6] |= np.uint64(1) << np.uint64(x & 63)
            self._amo_masks = masks
        s = np.ascontiguousarray(states, dtype=np.uint64).reshape(len(states), -1)
        for g in masks:
            v = s & g
            if ((v != 0).sum(axis=1) > 1).any() or ((v & (v - np.uint64(1))) != 0).any():
                return False
        return True

    def relaxed_work(self):
        """Scratch buffers of ``relaxed_node`` (hw_i, hw_f, hbuf)."""
        _, _, atom_mask, (nl, n_cl, A, n_part, G, n_out), _ = self.relaxed_tables()
        hw_i = tuple(np.zeros(max(n, 1), dtype=np.int64)
                     for n in (nl, n_cl, A, n_part, G, nl, nl))
        hw_i = (*hw_i[:4], np.zeros(G, dtype=np.int64), *hw_i[5:])
        # the relaxed plans: first achievers of literals, enabling clauses of actions and
        # parts, first part of each group, a stamp-marked set and stack of literals, and
        # the plan (actions, layers)
        hw_i = (*hw_i, np.full(max(nl, 1), -1, dtype=np.int64),
                np.full(max(A, 1), -1, dtype=np.int64),
                np.full(max(n_part, 1), -1, dtype=np.int64),
                np.full(max(G, 1), -1, dtype=np.int64),
                np.zeros(max(nl, 1) + 1, dtype=np.int64), np.zeros(max(nl, 1), dtype=np.int64),
                np.zeros(PLAN_MAX, dtype=np.int64), np.zeros(PLAN_MAX, dtype=np.int64),
                # the goal-directed plan, and the best terminal source (kind, id, layer)
                np.zeros(PLAN_MAX, dtype=np.int64), np.zeros(3, dtype=np.int64))
        hw_f = (np.zeros(max(n_out, 1)), np.zeros(G), np.full(1, -np.inf))
        # rows: the node's union (P, N), the atom mask, and the goal plan's state, next
        # state and N
        hbuf = np.zeros((6, self.W), dtype=np.uint64)
        hbuf[2] = atom_mask
        return hw_i, hw_f, hbuf

    def node_bound(self, states: np.ndarray, L: int, gamma: float, cap: float = np.inf,
                   compiled: bool = True) -> float:
        """The relaxed bound summed over ``states`` (one node's scenarios), L steps left."""
        mod = FK if compiled and FK.COMPILED else FK.twin()
        hx_i, hx_f, _, _, tight = self.relaxed_tables()
        if self.at_most_one_holds(states):
            hx_f = tight
        hw_i, hw_f, hbuf = self.relaxed_work()
        s = np.ascontiguousarray(states, dtype=np.uint64).reshape(-1, self.W)
        with np.errstate(over="ignore"):
            none = (np.zeros((1, 2 * self.W), dtype=np.uint64), np.zeros(0, dtype=np.int64),
                    np.zeros(0), np.zeros((1, 1)))  # no cache
            mod.node_union(s, np.int64(0), np.int64(len(s)), hbuf)
            return float(mod.node_upper(s, np.int64(0), np.int64(len(s)), np.int64(L),
                                        float(gamma), float(cap), hx_i, hx_f, hw_i, hw_f, hbuf,
                                        none))

    def _outcome_rewards(self, P: np.ndarray | None, N: np.ndarray | None) -> np.ndarray:
        """Per outcome: its reward plus every positive conditional part whose guard can hold
        in the relaxed sets (all parts when ``P`` is None); parts with disjoint guards are
        still summed (no invariant says they exclude each other), so this is loose when an
        outcome has many rewarding parts."""
        part_start, part_outcome = self.tr_i[2], self.tr_i[3]
        out_start = self.tr_i[1]
        _, out_reward, part_reward, _ = self.tr_f
        r = out_reward.copy()
        held = self._relaxed_parts(P, N) & (part_reward > 0)
        if held.any():
            owner = np.repeat(np.arange(self.A), np.diff(part_start))
            glob = out_start[owner] + part_outcome
            np.add.at(r, glob[held], part_reward[held])
        return r

    def _relaxed_parts(self, P, N):
        part_cstart = self.tr_i[4]
        npart = len(part_cstart) - 1
        if P is None:
            return np.ones(npart, dtype=bool)
        ppos, pneg = self.tr_u[4], self.tr_u[5]
        ok = _relaxed_clauses(ppos, pneg, P, N)
        return _any_in_ranges(ok, part_cstart)

    def r_max(self) -> float:
        """The largest one-step reward of any transition (no enumeration)."""
        gr, inapp = self.tr_f[3]
        r = self._outcome_rewards(None, None)
        return float(max(np.max(r, initial=-np.inf) + max(gr, 0.0), inapp))


def _clause_anchor(clauses: np.ndarray, g: np.ndarray) -> frozenset | None:
    """The group atoms a DNF needs true, one per clause (None when a clause needs none or
    there is no clause): in a state with at most one group atom, the DNF holds only when
    that atom is one of these."""
    if len(clauses) == 0:
        return None
    out = set()
    for c in clauses:
        need = np.flatnonzero(c & g)
        if len(need) == 0:
            return None
        out.add(int(need[0]) if len(need) == 1 else tuple(int(v) for v in need))
    return frozenset(out)


def _consumes(anchor, deleted: np.ndarray, g: np.ndarray, x: int) -> bool:
    """Adding group atom ``x`` keeps at most one group atom true: every other group atom is
    deleted, or every anchor atom (the one that must be true) is deleted or is ``x``."""
    others = g.copy()
    others[x] = False
    if not (others & ~deleted).any():
        return True
    if anchor is None:
        return False
    for y in anchor:
        ys = y if isinstance(y, tuple) else (y,)
        if not all(deleted[v] or v == x for v in ys[:1]):
            return False
    return True


def _exclusive(a, b) -> bool:
    """Two DNFs anchored on single group atoms that share none never hold together."""
    if a is None or b is None:
        return False
    if any(isinstance(v, tuple) for v in a) or any(isinstance(v, tuple) for v in b):
        return False
    return not (a & b)


def _atom_frequencies(model, n: int = 256, steps: int = 8) -> np.ndarray:
    """How often each atom is true in states near b0: ``n`` draws from b0 and ``steps``
    uniformly random actions after them (a fixed seed, so the index below, and with it the
    order in which the kernels visit conditional parts, is the same on every run)."""
    nat = len(model.atom_names)
    W = model.state_words
    rng = np.random.default_rng(0)
    try:
        s = np.ascontiguousarray(model.initial_belief().sample(n, rng), dtype=np.uint64)
    except Exception:  # a belief that cannot be sampled: every atom equally likely
        return np.full(nat, 0.5)
    seen = [s]
    for _ in range(steps):
        a = int(rng.integers(model.num_actions))
        b = model.step(s, a, draw_seeds(rng, len(s)))
        s = np.where(b.terminal[:, None], s, b.next_states).astype(np.uint64)
        seen.append(s)
    x = np.concatenate(seen)
    bits = np.unpackbits(x.reshape(-1, W).view(np.uint8), axis=1, bitorder="little")
    return bits[:, :nat].mean(axis=0) if nat else np.zeros(0)


def _key_atoms(pos: np.ndarray, cstart: np.ndarray, freq: np.ndarray | None = None
               ) -> np.ndarray:
    """Per DNF (clauses ``cstart[i]:cstart[i+1]``): an atom every clause requires true, or
    -1. Of several such atoms the one least often true in ``freq`` (then the lowest id), so
    that few of the keys are set in a typical state: the kernels visit only the DNFs whose
    key is set (:func:`_key_index`), then test the whole DNF."""
    n = len(cstart) - 1
    out = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        c0, c1 = cstart[i], cstart[i + 1]
        if c1 <= c0:
            continue
        common = np.bitwise_and.reduce(pos[c0:c1], axis=0)
        atoms = [64 * w + b for w in np.flatnonzero(common) for b in range(64)
                 if (int(common[w]) >> b) & 1]
        if atoms:
            if freq is not None and len(freq):
                atoms.sort(key=lambda x: (freq[x] if x < len(freq) else 1.0, x))
            out[i] = atoms[0]
    return out


def _key_index(keys: np.ndarray, owner: np.ndarray, groups: int, W: int):
    """The DNFs of each group (action or observation context) indexed by key atom:
    (keyed_start, keyed_atom, keyed_item, free_start, free_item, key_mask). Group g's keyed
    items are ``keyed_item[keyed_start[g]:keyed_start[g + 1]]``, sorted by atom (then by
    item); its items without a key are ``free_item[free_start[g]:free_start[g + 1]]``;
    ``key_mask[g]`` has the bits of its keys."""
    items = np.arange(len(keys), dtype=np.int64)
    keyed = keys >= 0
    order = np.lexsort((items[keyed], keys[keyed], owner[keyed]))
    k_item = items[keyed][order]
    k_atom = keys[keyed][order].astype(np.int64)
    k_start = np.searchsorted(owner[keyed][order], np.arange(groups + 1)).astype(np.int64)
    f_item = items[~keyed]
    f_start = np.searchsorted(owner[~keyed], np.arange(groups + 1)).astype(np.int64)
    mask = np.zeros((max(groups, 1), W), dtype=np.uint64)
    for g, a in zip(owner[keyed], keys[keyed], strict=True):
        mask[g, a >> 6] |= np.uint64(1) << np.uint64(a & 63)
    return k_start, k_atom, k_item, f_start, f_item.astype(np.int64), mask


def _relaxed_clauses(pos, neg, P, N) -> np.ndarray:
    """Clause q can hold in the relaxation: its positive atoms can be true, its negative
    atoms can be false (a clause needing one atom both true and false never holds)."""
    if len(pos) == 0:
        return np.zeros(0, dtype=bool)
    return (((pos & P) == pos) & ((neg & N) == neg)).all(axis=1) & ~(pos & neg).any(axis=1)


def _any_in_ranges(ok: np.ndarray, starts: np.ndarray) -> np.ndarray:
    n = len(starts) - 1
    out = np.zeros(n, dtype=bool)
    if len(ok) == 0:
        return out
    c = np.concatenate([[0], np.cumsum(ok)])
    return c[starts[1:]] - c[starts[:-1]] > 0


def prefix_bound(m: np.ndarray, gamma: float, D: int, g: np.ndarray | None = None) -> np.ndarray:
    """``ub[d]`` for d = 0..D+1: the best return of L = D - d steps when step t earns at
    most m[d + t] while the episode goes on and at most g[d + t] on its last step:
    max over T <= L of Σ_{t<T} γ^t m[d+t] (+ γ^T g[d+T] when T < L); 0 for T = 0."""
    g = m if g is None else g
    idx = np.minimum(np.arange(D + 1), len(m) - 1)
    mm, gg = np.asarray(m)[idx], np.asarray(g)[idx]
    ub = np.zeros(D + 2)
    for d in range(D + 1):
        L = D - d
        if L <= 0:
            continue
        disc = gamma ** np.arange(L)
        run = np.concatenate([[0.0], np.cumsum(disc * mm[d:d + L])])  # S_T, T = 0..L
        last = run[:L] + disc * np.maximum(gg[d:d + L], mm[d:d + L])  # end at step T
        ub[d] = max(0.0, run.max(), last.max())
    return ub


def trivial_bound(r_max: float, gamma: float, D: int) -> np.ndarray:
    return prefix_bound(np.full(D + 1, float(r_max)), gamma, D)


PLAN_MAX = 256  # the relaxed default policy's longest plan (longer plans are cut)
PLAN_SLOTS = 1 << 12  # its cache of plans by (P, N, steps)
PLAN_CACHED = 64  # plans longer than this are made again each time
MEMO_SLOTS = 1 << 16  # the rollout memo's size (open addressing, 8 probes, then overwrite)
UCACHE_SLOTS = 1 << 12  # the relaxed bound's cache of node relaxations, likewise


def default_policy(model, config: DespotConfig, seed: int = 0) -> RelaxedPolicy:
    """The factored DESPOT's default policy when none is given, the same as ``popddl run
    --rollout auto``: the relaxed (goal-directed) policy over the best blind action from
    256 draws of b0 (both drawn from ``numpy.random.default_rng(seed)``, as the CLI does
    with its ``--seed``)."""
    b0 = model.initial_belief().sample(256, np.random.default_rng(seed))
    blind = BlindPolicy.best(model, b0, config.gamma, config.rollout_depth,
                             np.random.default_rng(seed))
    return RelaxedPolicy(blind.action)


class FactoredDespot:
    """DESPOT on packed states (:mod:`popddl.solvers.factored_kernels`).

    ``upper``: ``"relaxed"`` (default) or ``"trivial"`` (with ``r_max``, computed from the
    model's reward tables when omitted); ``policy``: :class:`RelaxedPolicy`,
    :class:`BlindPolicy` or :class:`RandomPolicy`; None (the default) is
    :func:`default_policy`, the CLI's ``--rollout auto``. ``compiled=False`` forces the
    interpreted twin."""

    def __init__(self, model, config: DespotConfig, policy=None, upper: str = "relaxed",
                 r_max: float | None = None, compiled: bool | None = None,
                 arrays: FactoredArrays | None = None, memo: bool = True,
                 merge_noise: bool = True, observe: str = "relevant"):
        self.model = model
        self.config = config
        self.arrays = arrays if arrays is not None else FactoredArrays(model)
        if observe not in ("relevant", "all"):
            raise ValueError("observe must be 'relevant' or 'all'")
        self.observe = observe
        if observe == "relevant":
            keep = self.arrays.relevant_observables()
            if not (keep == np.iinfo(np.uint64).max).all():
                self.arrays = self.arrays.projected(keep)
        if policy is None:
            policy = default_policy(model, config)
        if isinstance(policy, RelaxedPolicy):
            self.policy_code = -2 - policy.blind  # the kernels' code of the relaxed policy
        elif isinstance(policy, BlindPolicy):
            self.policy_code = policy.action
        elif isinstance(policy, RandomPolicy):
            self.policy_code = -1
        else:
            raise TypeError("FactoredDespot supports BlindPolicy, RandomPolicy and "
                            "RelaxedPolicy rollouts")
        if upper not in ("relaxed", "trivial"):
            raise ValueError("upper must be 'relaxed' or 'trivial'")
        self.upper = upper
        self.r_max = self.arrays.r_max() if r_max is None else float(r_max)
        compiled = FK.COMPILED if compiled is None else compiled
        if compiled and not FK.COMPILED:
            raise RuntimeError("compiled=True needs numba (the 'fast' extra)")
        self.compiled = compiled
        self._mod = FK if compiled else FK.twin()
        self._work = None
        # deterministic rollouts by (row, steps), kept across moves: same gamma and policy
        cap = MEMO_SLOTS if memo else 0
        G = len(self.arrays.relaxed_tables()[0][11])
        # then the relaxed policy's plans by (P, N, steps) (factored_kernels.relaxed_lower)
        pcap = PLAN_SLOTS if self.policy_code <= -2 else 0
        W = self.arrays.W
        self._memo = (np.zeros((max(cap, 1), W), dtype=np.uint64),
                      np.full(cap, -1, dtype=np.int64), np.zeros(cap),
                      np.zeros((max(pcap, 1), 2 * W), dtype=np.uint64),
                      np.full(pcap, -1, dtype=np.int64), np.full(max(pcap, 1), -1, np.int64),
                      np.zeros((max(pcap, 1), PLAN_CACHED), dtype=np.int64),
                      np.zeros(max(pcap, 1), dtype=np.int64),
                      np.zeros((max(pcap, 1), max(G, 1))))
        self.merge_noise = bool(merge_noise)
        self._memo = self._memo + self._merge_buffers(config.K)
        ucap = UCACHE_SLOTS if upper == "relaxed" else 0
        self._ucache = (np.zeros((max(ucap, 1), 2 * self.arrays.W), dtype=np.uint64),
                        np.full(ucap, -1, dtype=np.int64), np.zeros(ucap),
                        np.zeros((max(ucap, 1), max(G, 1))))
        self._ucache_tables = None
        self._trivial = trivial_bound(self.r_max, config.gamma, config.D)
        self._tree = None
        self._scratch = None
        self.kernel_seconds = 0.0
        self.stats = SearchStats()

    def _merge_buffers(self, K: int) -> tuple:
        """memo[9:]: the children's observation masks and reading sources per scenario,
        the mask of the readings left out, and the flag (``merge_noise``)."""
        k1, Wo = max(int(K), 1), self.arrays.obs_words
        return (np.zeros((k1, Wo), dtype=np.uint64), np.zeros((k1, Wo), dtype=np.uint64),
                np.full((k1, 64 * Wo), -1, dtype=np.int64), np.zeros(Wo, dtype=np.uint64),
                np.array([1 if self.merge_noise else 0], dtype=np.int64))

    def _bound(self, root_x: np.ndarray) -> np.ndarray:
        """The per-depth cap of every scenario's bound: the trivial bound."""
        return self._trivial

    def _bound_args(self, root_x: np.ndarray) -> tuple:
        """(bound_kind, hx_i, hx_f, hw_i, hw_f, hbuf) for the kernels: kind 1 computes the
        relaxed bound per node (capped by the trivial one), kind 0 uses the trivial array.
        The tighter terminal values (at-most-one groups) only when every root scenario
        satisfies the groups; the kernels' transitions keep them."""
        arr = self.arrays
        hx_i, hx_f, _, _, tight = arr.relaxed_tables()
        if self._work is None:
            self._work = arr.relaxed_work()
        if self.upper == "relaxed" and arr.at_most_one_holds(root_x):
            hx_f = tight
        if hx_f is not self._ucache_tables:  # the cached relaxations are of other tables
            self._ucache[1][:] = -1
            self._memo[4][:] = -1  # and the relaxed policy's plans
            self._ucache_tables = hx_f
        return (1 if self.upper == "relaxed" else 0, hx_i, hx_f, *self._work, self._ucache,
                self._memo)

    def _call(self, name, *args):
        t0 = time.perf_counter()
        with np.errstate(over="ignore"):
            out = getattr(self._mod, name)(*args)
        self.kernel_seconds += time.perf_counter() - t0
        return out

    def plan(self, belief, rng: np.random.Generator) -> int:
        cfg, arr = self.config, self.arrays
        tick = budget_clock(getattr(cfg, "clock", "wall"))  # --budget time:S or cpu:S
        t0 = tick()
        self.kernel_seconds = 0.0  # time inside the kernels; the rest is the fixed cost
        W, A = arr.W, arr.A
        states = np.ascontiguousarray(belief.sample(cfg.K, rng), dtype=np.uint64)
        seeds = fast_seeds(rng, (cfg.K, cfg.D + 1))
        live = ~self.model.is_terminal(states)
        root_ids = np.flatnonzero(live).astype(np.int64)
        root_x = np.ascontiguousarray(states[live])
        ub = self._bound(root_x)
        K = cfg.K
        if self._memo[9].shape[0] < K:  # a larger K than the planner was built for
            self._memo = self._memo[:9] + self._merge_buffers(K)
        # the tree and the scratch buffers of the last search are reused: the kernels write
        # every node, pool row and scratch cell before they read it, so only the counters
        # start from zero (allocating them anew was most of a plan()'s fixed cost)
        if self._tree is None:
            cap_v, cap_pool = max(1 << 12, 16 * A), max(1 << 14, 16 * K)
            self._tree = (np.zeros((cap_v, 5), dtype=np.int64), np.zeros((cap_v, 3)),
                          np.zeros((cap_v, 3), dtype=np.int64), np.zeros((cap_v, 3)),
                          np.zeros(cap_pool, dtype=np.int64),
                          np.zeros((cap_pool, W), dtype=np.uint64))
        vi, vf, qi, qf, pool_id, pool_x = self._tree
        cnt = np.zeros(6, dtype=np.int64)
        key = (K, cfg.D, cfg.gamma)
        if self._scratch is None or self._scratch[0] != key:
            k1 = max(K, 1)
            self._scratch = (key, (
                np.zeros((k1, W), dtype=np.uint64), np.zeros(k1), np.zeros(k1, dtype=np.int64),
                np.zeros(k1, dtype=np.int64), np.zeros(k1, dtype=np.int64),
                np.zeros(k1, dtype=np.int64), np.zeros(A, dtype=np.int64),
                np.zeros(cfg.D + 2, dtype=np.int64), np.zeros((5, W), dtype=np.uint64),
                np.zeros(arr.obs_words, dtype=np.uint64),
                np.zeros(arr.obs_words, dtype=np.uint64),
                cfg.gamma ** np.arange(cfg.D + 2, dtype=np.float64)))
        (scr_x, scr_r, scr_o, scr_t, order, sort_buf, allow_buf, path, buf, rep, val,
         discounts) = self._scratch[1]
        margs = arr.kernel_args()
        bargs = self._bound_args(root_x)
        self._call("init_root", vi, vf, pool_id, pool_x, cnt, seeds, root_ids, root_x, buf, rep,
                   val, *margs, ub, *bargs, self.policy_code, K, cfg.D, cfg.rollout_depth,
                   cfg.gamma, cfg.lambda_)
        deadline = None if cfg.time_per_move is None else t0 + cfg.time_per_move
        chunk = 1
        exp_cap = 1  # expansions per kernel call under a time budget (grown from the rate)
        while True:
            todo = chunk
            if cfg.trials is not None:
                todo = min(todo, cfg.trials - int(cnt[FK.C_TRIALS]))
            c0, n0, e0 = tick(), int(cnt[FK.C_TRIALS]), int(cnt[FK.C_EXPANSIONS])
            status = self._call("run_trials", todo, vi, vf, qi, qf, pool_id, pool_x, cnt, seeds,
                                scr_x, scr_r, scr_o, scr_t, order, sort_buf, allow_buf, path,
                                buf, rep, val, *margs, ub, *bargs,
                                self.policy_code, K, cfg.D, cfg.rollout_depth, cfg.gamma,
                                cfg.lambda_, cfg.xi, cfg.epsilon, discounts, cfg.debug,
                                exp_cap if deadline is not None else 0)
            if status == 3:
                raise AssertionError("DESPOT bound violation (is the upper bound sound per "
                                     "scenario?)")
            if status == 2:
                if deadline is not None and tick() >= deadline \
                        and vi[0, FK.V_FIRST_Q] >= 0:
                    break
                if cnt[FK.C_NV] + A * K >= len(vi) or cnt[FK.C_NQ] + A >= len(qi):
                    vi, vf, qi, qf = _grow(vi), _grow(vf), _grow(qi), _grow(qf)
                if cnt[FK.C_NPOOL] + A * K >= len(pool_id):
                    pool_id, pool_x = _grow(pool_id), _grow(pool_x)
                continue
            if status == 1:
                break
            if cfg.trials is not None and cnt[FK.C_TRIALS] >= cfg.trials:
                break
            if deadline is None and cfg.trials is None:
                break
            if deadline is not None:
                now = tick()
                if now >= deadline:
                    break
                dt = max(now - c0, 1e-6)
                rate = max(int(cnt[FK.C_TRIALS]) - n0, 1) / dt
                chunk = int(min(max(1, 0.5 * (deadline - now) * rate), 2 * chunk, 1 << 16))
                erate = max(int(cnt[FK.C_EXPANSIONS]) - e0, 1) / dt
                exp_cap = int(min(max(1, 0.5 * (deadline - now) * erate), 2 * exp_cap,
                                  1 << 20))
        self._tree = (vi, vf, qi, qf, pool_id, pool_x)  # the next search starts at this size
        self.vi, self.vf, self.qi, self.qf, self.cnt = vi, vf, qi, qf, cnt
        self.pool_x, self.pool_id = pool_x, pool_id
        self.ub = ub
        self.stats = SearchStats(
            trials=int(cnt[FK.C_TRIALS]), expansions=int(cnt[FK.C_EXPANSIONS]),
            vnodes=int(cnt[FK.C_NV]), qnodes=int(cnt[FK.C_NQ]),
            seconds=tick() - t0, root_lower=float(vf[0, FK.V_LOWER]),
            root_upper=float(vf[0, FK.V_UPPER]))
        return self.best_action()

    def best_action(self) -> int:
        first, nq = int(self.vi[0, FK.V_FIRST_Q]), int(self.vi[0, FK.V_NQ])
        if first < 0 or nq == 0:
            code = self.policy_code
            return code if code >= 0 else (-2 - code if code <= -2 else 0)
        q = first + int(np.argmax(self.qf[first:first + nq, FK.Q_LOWER]))
        return int(self.qi[q, FK.Q_ACTION])

    def warmup(self, belief=None) -> None:
        """Compile the kernels now (a one-trial search from b0 samples), so no move pays."""
        from dataclasses import replace

        from popddl.belief.particle import ParticleBelief

        if belief is None:
            belief = ParticleBelief.initial(self.model, 64, np.random.default_rng(0))
        saved, saved_stats = self.config, self.stats
        self.config = replace(saved, trials=1, time_per_move=None)
        try:
            self.plan(belief, np.random.default_rng(0))
        finally:
            self.config, self.stats = saved, saved_stats


def fast_seeds(rng: np.random.Generator, shape) -> np.ndarray:
    """``draw_seeds(rng, shape)``, the same values and the same advance of ``rng`` (a full
    64-bit range makes ``Generator.integers`` return the raw outputs), without its bounded
    sampling path: a third of a plan()'s fixed cost at K 500, D 90."""
    n = int(np.prod(shape))
    return rng.bit_generator.random_raw(n).astype(np.uint64, copy=False).reshape(shape)


def _grow(arr: np.ndarray) -> np.ndarray:
    out = np.zeros((2 * arr.shape[0], *arr.shape[1:]), dtype=arr.dtype)
    out[:arr.shape[0]] = arr
    return out


# ---------------------------------------------------------------------------------------
# --engine auto


def bounded_reachable_count(model, cap: int = 100_000, seconds: float = 1.0) -> int | None:
    """The number of states reachable from b0, or None when it exceeds ``cap`` or the count
    takes longer than ``seconds`` (checked after every batched successor call, so it stops
    within about one call of the limit). Never enumerates a b0 larger than ``cap``."""
    from popddl.solvers.bounds import StateIndex, _unique_rows

    t0 = time.perf_counter()
    b0 = model.initial_belief()
    size = getattr(b0, "support_size", None)
    if size is not None and size() > cap:
        return None
    try:
        frontier, _ = b0.enumerate(cap)
    except Exception:  # any refusal to enumerate means "too large"
        return None
    seen = _unique_rows(frontier)
    frontier = seen
    while len(frontier):
        live = frontier[~model.is_terminal(frontier)]
        succ = []
        for a in range(model.num_actions):
            if len(live) == 0:
                break
            nxt, probs, _ = model.successors(live, a)
            succ.append(nxt.reshape(-1, nxt.shape[-1])[probs.reshape(-1) > 0])
            if time.perf_counter() - t0 > seconds:
                return None
        if not succ:
            break
        cand = _unique_rows(np.concatenate(succ))
        new = cand[StateIndex(seen).lookup(cand) < 0]
        if len(seen) + len(new) > cap:
            return None
        seen = np.concatenate([seen, new])
        frontier = new
        if time.perf_counter() - t0 > seconds:
            return None
    return len(seen)


def choose_engine(model, cap: int = 100_000, seconds: float = 1.0) -> str:
    """``tabular`` when the reachable states count within ``cap`` and ``seconds``, else
    ``factored`` (a compiled model) or ``numpy`` (any other model)."""
    if hasattr(model, "successors") and bounded_reachable_count(model, cap, seconds) is not None:
        return "tabular"
    return "factored" if hasattr(model, "_pre") and hasattr(model, "part_start") else "numpy"


class FactoredPomcp:
    """POMCP on packed states (:mod:`popddl.solvers.factored_kernels`), the interface of
    :class:`popddl.solvers.pomcp.Pomcp`; the simulation streams are those of
    :class:`popddl.solvers.tabular.TabularPomcp` (one base seed per decision)."""

    def __init__(self, model, config, policy=None, compiled: bool | None = None,
                 arrays: FactoredArrays | None = None):
        from popddl.solvers.pomcp import PomcpStats

        self.model = model
        self.config = config
        self.arrays = arrays if arrays is not None else FactoredArrays(model)
        policy = policy if policy is not None else RandomPolicy()
        if isinstance(policy, BlindPolicy):
            self.policy_code = policy.action
        elif isinstance(policy, RandomPolicy):
            self.policy_code = -1
        else:
            raise TypeError("FactoredPomcp supports BlindPolicy and RandomPolicy rollouts")
        compiled = FK.COMPILED if compiled is None else compiled
        if compiled and not FK.COMPILED:
            raise RuntimeError("compiled=True needs numba (the 'fast' extra)")
        self.compiled = compiled
        self._mod = FK if compiled else FK.twin()
        self.stats = PomcpStats()

    def plan(self, belief, rng: np.random.Generator) -> int:
        from popddl.solvers.pomcp import PomcpStats

        cfg, arr = self.config, self.arrays
        tick = budget_clock(getattr(cfg, "clock", "wall"))  # --budget time:S or cpu:S
        t0 = tick()
        A, W = arr.A, arr.W
        particles = np.ascontiguousarray(belief.sample(cfg.particles, rng), dtype=np.uint64)
        self._root_allowed = self.model.applicable(particles).any(axis=0)
        base = draw_seeds(rng, 1)[0]
        cap = 1 << 12
        vN = np.zeros(cap, dtype=np.int64)
        vfirst = np.full(cap, -1, dtype=np.int64)
        qN = np.zeros(cap * A, dtype=np.int64)
        qV = np.zeros(cap * A)
        hq = np.full(2 * cap, -1, dtype=np.int64)
        ho = np.zeros(2 * cap, dtype=np.int64)
        hv = np.zeros(2 * cap, dtype=np.int64)
        cnt = np.zeros(4, dtype=np.int64)
        cnt[FK.P_NV] = 1
        vN[0] = cfg.n_init
        vfirst[0] = 0
        qN[:A] = cfg.n_init
        qV[:A] = cfg.v_init
        cnt[FK.P_NQ] = A
        buf = np.zeros((4, W), dtype=np.uint64)
        path_q = np.zeros(cfg.depth + 1, dtype=np.int64)
        path_v = np.zeros(cfg.depth + 1, dtype=np.int64)
        path_r = np.zeros(cfg.depth + 1)
        rep = np.zeros(arr.obs_words, dtype=np.uint64)
        val = np.zeros(arr.obs_words, dtype=np.uint64)
        margs = arr.kernel_args()
        deadline = None if cfg.time_per_move is None else t0 + cfg.time_per_move
        chunk = 16
        with np.errstate(over="ignore"):
            while True:
                todo = chunk
                if cfg.trials is not None:
                    todo = min(todo, cfg.trials - int(cnt[FK.P_SIMS]))
                if todo <= 0:
                    break
                need = int(cnt[FK.P_NV]) + todo + 1
                if need > len(vN) or 2 * need > len(hq):
                    new = 1 << int(np.ceil(np.log2(2 * need)))
                    vN, vfirst = _resize(vN, new, 0), _resize(vfirst, new, -1)
                    qN, qV = _resize(qN, new * A, 0), _resize(qV, new * A, 0.0)
                    hq2 = np.full(2 * new, -1, dtype=np.int64)
                    ho2 = np.zeros(2 * new, dtype=np.int64)
                    hv2 = np.zeros(2 * new, dtype=np.int64)
                    self._mod.pomcp_rehash(hq, ho, hv, hq2, ho2, hv2)
                    hq, ho, hv = hq2, ho2, hv2
                self._mod.pomcp_simulations(todo, base, particles, vN, vfirst, qN, qV, hq, ho,
                                            hv, cnt, path_q, path_v, path_r, buf, rep, val, *margs, self.policy_code,
                                            int(cfg.depth), float(cfg.gamma), float(cfg.c),
                                            int(cfg.n_init), float(cfg.v_init))
                if cfg.trials is not None and cnt[FK.P_SIMS] >= cfg.trials:
                    break
                if deadline is None:
                    if cfg.trials is None:
                        break
                    continue
                now = tick()
                if now >= deadline:
                    break
                done = max(int(cnt[FK.P_SIMS]), 1)
                chunk = int(min(max(16, 0.5 * (deadline - now) * done / (now - t0)),
                                2 * chunk, 1 << 20))
        self.vN, self.vfirst, self.qN, self.qV = vN, vfirst, qN, qV
        self.stats = PomcpStats(int(cnt[FK.P_SIMS]), int(cnt[FK.P_NV]), tick() - t0)
        return self.best_action()

    def best_action(self) -> int:
        A = self.arrays.A
        n = self.qN[:A]
        allowed = self._root_allowed if self._root_allowed.any() else np.ones(A, dtype=bool)
        tried = (n > self.config.n_init) & allowed
        if not tried.any():
            return int(np.flatnonzero(allowed)[0])
        return int(np.argmax(np.where(tried, self.qV[:A], -np.inf)))

    def warmup(self, belief=None) -> None:
        from dataclasses import replace

        from popddl.belief.particle import ParticleBelief

        if belief is None:
            belief = ParticleBelief.initial(self.model, 64, np.random.default_rng(0))
        saved, saved_stats = self.config, self.stats
        self.config = replace(saved, trials=1, time_per_move=None)
        try:
            self.plan(belief, np.random.default_rng(0))
        finally:
            self.config, self.stats = saved, saved_stats


def _resize(arr: np.ndarray, n: int, fill) -> np.ndarray:
    out = np.full(n, fill, dtype=arr.dtype)
    out[:len(arr)] = arr
    return out
