"""Stage 3, mutex groups: sets of fluent atoms of which at most one is ever true.

Invariant synthesis in a simple, sound form. Candidates are built per predicate argument
("everything ``(in x ?)`` for a fixed ``x``", then greedily merged with the other
predicates mentioning ``x``, which finds "an object's location"), and per whole predicate
(``(gripper_empty)`` with ``(gripper_holding ?)``). A candidate ``G`` is accepted when

* every state of the initial belief's support (and of ``:init``) has at most one atom of
  ``G`` true (checked factor by factor, an over-approximation), and
* every outcome of every ground action that adds an atom ``g`` of ``G`` adds no other, no
  ``when`` part adds any, and for every precondition clause either the clause requires an
  atom of ``G`` that the outcome deletes (or ``g`` itself), or the clause requires all of
  ``G`` except ``g`` false, or the outcome deletes all of ``G`` except ``g``.

That is an inductive argument, so accepted groups hold in every reachable state. Groups
read off ``joint``/``oneof`` factors (rows with at most one true atom) are reported as
well, marked ``belief`` and flagged invariant only if they pass the same test.
"""

from __future__ import annotations

from popddl.ground.task import GroundTask, MutexGroup


def _bits(ids) -> frozenset:
    """The atom set of ``ids``. Sets, not bit-packed ints: on a large task (50,000 atoms)
    every int mask would be 6 KB wide however few atoms it holds, and building them for
    every ground action took longer than grounding itself."""
    return frozenset(ids)


def _within(group: frozenset, a: frozenset, b: frozenset) -> bool:
    """``group`` is a subset of ``a | b``."""
    return len(group) <= len(a) + len(b) and group <= (a | b)


class _Checker:
    def __init__(self, task: GroundTask):
        self.task = task
        self.adders: dict[int, list] = {}  # atom -> [(adds, dels, pre clauses)]
        self.cond_adders: set[int] = set()
        for a in task.actions:
            clauses = [(_bits(p), _bits(n)) for p, n in a.pre]
            for o in a.outcomes:
                entry = (_bits(o.adds), _bits(o.dels), clauses)
                for i in o.adds:
                    self.adders.setdefault(i, []).append(entry)
                for part in o.conditional:
                    self.cond_adders.update(part.adds)
        self.inits = [task.belief] + ([task.init] if task.init is not None else [])
        self.init_data = []
        for b in self.inits:
            rows = [[_bits(ids) for _, ids in f.rows] for f in b.factors]
            touched: dict[int, list[int]] = {}  # atom -> factors whose scope has it
            for k, f in enumerate(b.factors):
                for i in f.scope:
                    touched.setdefault(i, []).append(k)
            self.init_data.append((_bits(b.certain), rows, touched))

    def holds(self, group: frozenset, members: list[int]) -> bool:
        for certain, rows, touched in self.init_data:
            count = len(certain & group)
            factors = {k for i in members for k in touched.get(i, ())}
            for k in factors:
                count += max((len(r & group) for r in rows[k]), default=0)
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
                if len(added) > 1:
                    return False
                # the rest of the group (all but the added atom) is deleted
                if _within(group, added, dels):
                    continue
                for pos, neg in clauses:
                    req = pos & group
                    if not (req.isdisjoint(dels) and req.isdisjoint(added)):
                        continue
                    if _within(group, added, neg):
                        continue  # the clause requires the rest of the group false
                    if len(req) > 1:
                        continue  # the clause contradicts the invariant: never applicable
                    return False
        return True


def find_mutex_groups(task: GroundTask) -> tuple[MutexGroup, ...]:
    chk = _Checker(task)
    atoms = task.atoms
    by_pred: dict[str, list[int]] = {}
    for i, a in enumerate(atoms):
        by_pred.setdefault(a[0], []).append(i)
    found: list[tuple[int, ...]] = []

    def accept(members):
        members = tuple(sorted(set(members)))
        if len(members) >= 2 and chk.holds(_bits(members), list(members)):
            found.append(members)
            return True
        return False

    # per object: atoms mentioning it at a given position, merged across predicates
    pieces: dict[str, list[list[int]]] = {}
    for ids in by_pred.values():
        arity = len(atoms[ids[0]]) - 1
        for pos in range(arity):
            groups: dict[str, list[int]] = {}
            for i in ids:
                groups.setdefault(atoms[i][1 + pos], []).append(i)
            for obj, members in groups.items():
                pieces.setdefault(obj, []).append(members)
    for obj in sorted(pieces):
        # smallest pieces first and repeated passes: a location group often only closes
        # once "held" joins "in"/"on" (picking deletes one, adds the other)
        cands = sorted(pieces[obj], key=lambda m: (len(m), m))
        group: list[int] = []
        grew = True
        while grew:
            grew = False
            for members in cands:
                if set(members) <= set(group):
                    continue
                trial = group + [i for i in members if i not in group]
                if len(trial) == 1 or chk.holds(_bits(trial), trial):
                    group = trial
                    grew = True
        if len(set(group)) >= 2:
            found.append(tuple(sorted(set(group))))
    # whole predicates, merged greedily
    preds = sorted(by_pred, key=lambda p: (-len(by_pred[p]), p))
    for start in preds:
        group = list(by_pred[start])
        if not chk.holds(_bits(group), group):
            continue
        for other in preds:
            if other == start:
                continue
            trial = group + by_pred[other]
            if chk.holds(_bits(trial), trial):
                group = trial
        if len(group) >= 2:
            found.append(tuple(sorted(group)))
    # keep maximal groups only
    unique = sorted(set(found), key=lambda g: (-len(g), g))
    kept: list[tuple[int, ...]] = []
    for g in unique:
        if not any(set(g) <= set(k) for k in kept):
            kept.append(g)
    out = [MutexGroup(g, "invariant", True) for g in kept]
    for fb in chk.inits[:1]:
        for f in fb.factors:
            if f.kind in ("joint", "oneof") and len(f.scope) >= 2 and all(len(ids) <= 1 for _, ids in f.rows):
                inv = chk.holds(_bits(f.scope), list(f.scope))
                if not any(set(f.scope) <= set(k) for k in kept):
                    out.append(MutexGroup(tuple(f.scope), "belief", inv))
    return tuple(out)
