"""The loader's speed-ups keep their output: mask packing by sort + reduceat against a
per-row reference, mutex synthesis on atom sets against the bit-int formulation it
replaced, and the collector pause restoring the collector's state."""

from __future__ import annotations

import gc
import sys

import numpy as np
import pytest

from popddl.ground import ground, mutex
from popddl.ground.compile import _masks
from popddl.lang import parse_text
from popddl.util.gcpause import gc_paused

from .helpers import ROOT, reference_pairs

sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "examples" / "rocksample"))
import bench_ground
import generate as rocksample


def _reference_masks(id_lists, words):
    out = np.zeros((len(id_lists), words), dtype=np.uint64)
    for r, ids in enumerate(id_lists):
        for i in ids:
            out[r, i >> 6] |= np.uint64(1) << np.uint64(i & 63)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_masks_match_a_per_row_reference(seed):
    rng = np.random.default_rng(seed)
    words = int(rng.integers(1, 5))
    lists = [tuple(int(x) for x in rng.integers(0, 64 * words, size=int(rng.integers(0, 9))))
             for _ in range(int(rng.integers(1, 60)))]
    lists.append(lists[0] + lists[0])  # repeated ids in one row
    lists.append(())
    got = _masks(lists, words)
    assert got.dtype == np.uint64 and got.shape == (len(lists), words)
    assert np.array_equal(got, _reference_masks(lists, words))
    assert np.array_equal(_masks([(), ()], words), np.zeros((2, words), dtype=np.uint64))


class _IntChecker:
    """The formulation the set-based checker replaced: atom sets as Python ints."""

    def __init__(self, task):
        bits = self.bits
        self.adders, self.cond_adders = {}, set()
        for a in task.actions:
            clauses = [(bits(p), bits(n)) for p, n in a.pre]
            for o in a.outcomes:
                entry = (bits(o.adds), bits(o.dels), clauses)
                for i in o.adds:
                    self.adders.setdefault(i, []).append(entry)
                for part in o.conditional:
                    self.cond_adders.update(part.adds)
        self.inits = [task.belief] + ([task.init] if task.init is not None else [])
        self.init_data = []
        for b in self.inits:
            rows = [[bits(ids) for _, ids in f.rows] for f in b.factors]
            touched = {}
            for k, f in enumerate(b.factors):
                for i in f.scope:
                    touched.setdefault(i, []).append(k)
            self.init_data.append((bits(b.certain), rows, touched))

    @staticmethod
    def bits(ids) -> int:
        x = 0
        for i in ids:
            x |= 1 << i
        return x

    def holds(self, group, members) -> bool:
        group = self.bits(group)
        for certain, rows, touched in self.init_data:
            count = (certain & group).bit_count()
            for k in {k for i in members for k in touched.get(i, ())}:
                count += max(((r & group).bit_count() for r in rows[k]), default=0)
            if count > 1:
                return False
        seen = set()
        for g in members:
            if g in self.cond_adders:
                return False
            for entry in self.adders.get(g, ()):
                if id(entry) in seen:
                    continue
                seen.add(id(entry))
                adds, dels, clauses = entry
                added = adds & group
                if added.bit_count() > 1:
                    return False
                others = group & ~added
                if others & ~dels == 0:
                    continue
                for pos, neg in clauses:
                    req = pos & group
                    if req & (dels | added) or others & ~neg == 0 or req.bit_count() > 1:
                        continue
                    return False
        return True


def _tasks():
    out = [ground(*_parse(d, p)) for d, p in reference_pairs()]
    for path in ("examples/tiger", "examples/hidden-item"):
        out.append(ground(*_parse(str(ROOT / path / "domain.pddl"),
                                  str(ROOT / path / "problem.pddl"))))
    rocks, start = rocksample.rocksample_layout(4, 3, 0)
    out.append(ground(parse_text(rocksample.domain_text(4, 3, rocks, "rs")).definitions[0],
                      parse_text(rocksample.problem_text(4, 3, start, np.ones(3, bool), "p",
                                                         "rs")).definitions[0]))
    out.append(ground(parse_text(bench_ground.tabletop_domain()).definitions[0],
                      parse_text(bench_ground.tabletop_problem(6, 4)).definitions[0]))
    out.append(ground(parse_text(bench_ground.logistics_domain()).definitions[0],
                      parse_text(bench_ground.logistics_problem(2, 5, 3)).definitions[0]))
    return out


def _parse(d, p):
    from popddl.lang.parser import parse_file

    pd = parse_file(d).definitions
    dom = next(x for x in pd if x.__class__.__name__ == "Domain")
    if p is None:
        prob = next((x for x in pd if x.__class__.__name__ == "Problem"), None)
    else:
        prob = parse_file(p).definitions[0]
    return dom, prob


def test_mutex_groups_equal_the_bit_int_formulation(monkeypatch):
    tasks = _tasks()
    assert sum(len(t.mutex_groups) for t in tasks) > 10  # the comparison has groups to compare
    for task in tasks:
        ours = mutex.find_mutex_groups(task)
        with monkeypatch.context() as m:
            m.setattr(mutex, "_Checker", _IntChecker)
            m.setattr(mutex, "_bits", tuple)  # the int checker packs the members itself
            theirs = mutex.find_mutex_groups(task)
        assert ours == theirs


def test_gc_paused_restores_the_collector():
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    gc.disable()
    try:
        with gc_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()  # it was off before: it stays off
    finally:
        gc.enable()
    with pytest.raises(ValueError), gc_paused():
        raise ValueError("an error inside still restores it")
    assert gc.isenabled()
