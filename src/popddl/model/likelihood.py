"""Observation likelihoods ``Z(o | s', a)`` and exact observation distributions.

When the enabled rules of a state report disjoint observables the likelihood is a
vectorized product over those rules; otherwise it is computed exactly per distinct set of
enabled rules (components of overlapping rules enumerated, cached), with ``obs-nothing``
combined across rules exactly in both paths. ``method="patterns"`` forces the exact path
(the twin the tests compare the vectorized one against).

:class:`LikelihoodKernels` is a mixin of :class:`popddl.model.compiled.CompiledModel`; it
uses the contexts and ids of :mod:`popddl.model.observations`.
"""

from __future__ import annotations

import numpy as np

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.model.bits import int_to_words
from popddl.model.observations import _ObsContext


class LikelihoodKernels:
    """Likelihoods and observation distributions (mixin of ``CompiledModel``)."""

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
