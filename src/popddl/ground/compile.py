"""Stage 4, compile: the ground task as integer arrays and ``uint64`` masks."""

from __future__ import annotations

import functools

import numpy as np

from popddl.ground.task import FactoredBelief, GroundTask, atom_text
from popddl.model.compiled import CompiledBelief, CompiledModel, DNFBlock, ids_to_words
from popddl.model.masks import MaskRows

_NOTHING = ("obs-nothing", "obs_nothing")


def _masks(id_lists, words: int) -> np.ndarray:
    """One dense ``uint64`` mask row per id list."""
    return MaskRows.from_id_lists(id_lists, words).dense()


def _rows(id_lists, words: int) -> MaskRows:
    """One sparse mask row per id list (the model densifies a table only when read)."""
    return MaskRows.from_id_lists(id_lists, words)


def _block(dnfs, words: int) -> DNFBlock:
    """Pack DNFs; an empty DNF (false) gets one clause that can never hold."""
    pos, neg, starts = [], [], []
    for d in dnfs:
        starts.append(len(pos))
        if not d:
            pos.append((0,))
            neg.append((0,))  # bit 0 required both set and clear
            continue
        for p, n in d:
            pos.append(p)
            neg.append(n)
    single = all(len(d) <= 1 for d in dnfs)
    return DNFBlock(_rows(pos, words), _rows(neg, words), np.asarray(starts, dtype=np.int64), single)


def _belief(fb: FactoredBelief, words: int) -> CompiledBelief:
    factors = []
    spans = []
    for f in fb.factors:
        rows = _masks([ids for _, ids in f.rows], words)
        probs = np.array([p for p, _ in f.rows], dtype=np.float64)
        factors.append((rows, probs, f.kind))
        spans.append(f.span)
    return CompiledBelief(words, ids_to_words(fb.certain, words), factors, spans)


def _invariant_groups(task: GroundTask) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(g.atoms) for g in task.mutex_groups if g.invariant)


def compile_task(task: GroundTask, config) -> CompiledModel:
    words = max(1, (len(task.atoms) + 63) // 64)
    acts = task.actions
    pre = _block([a.pre for a in acts], words)
    out_start = [0]
    probs, adds, dels, rewards, labels = [], [], [], [], []
    part_start = [0]
    part_outcome, part_conds, part_adds, part_dels, part_rewards = [], [], [], [], []
    for a in acts:
        for k, o in enumerate(a.outcomes):
            probs.append(o.prob)
            adds.append(o.adds)
            dels.append(o.dels)
            rewards.append(o.reward)
            labels.append(o.label)
            for p in o.conditional:
                part_outcome.append(k)
                part_conds.append(p.cond)
                part_adds.append(p.adds)
                part_dels.append(p.dels)
                part_rewards.append(p.reward)
        out_start.append(len(probs))
        part_start.append(len(part_outcome))
    schema_index = {s: i for i, s in enumerate(task.action_schemas)}
    contexts = []
    for r in task.rules:
        if r.last_action is None or r.last_action == "init":
            contexts.append(r.last_action)
        else:
            contexts.append(schema_index[r.last_action])
    nothing = -1
    for i, o in enumerate(task.observables):
        if len(o) == 1 and o[0] in _NOTHING:
            nothing = i
    goal = _block([task.goal], words) if task.goal is not None else None
    spans = {"actions": [a.span for a in acts], "rules": [r.span for r in task.rules]}
    return CompiledModel(
        name=task.name,
        state_words=words,
        atom_names=[atom_text(a) for a in task.atoms],
        action_names=[a.name for a in acts],
        action_schema=[schema_index[a.schema] for a in acts],
        action_args=[a.args for a in acts],
        schema_names=task.action_schemas,
        observable_names=[atom_text(o) for o in task.observables],
        pre=pre,
        out_start=np.asarray(out_start, dtype=np.int64),
        out_prob=np.asarray(probs, dtype=np.float64),
        out_add=_rows(adds, words),
        out_del=_rows(dels, words),
        out_reward=np.asarray(rewards, dtype=np.float64),
        out_label=labels,
        part_start=np.asarray(part_start, dtype=np.int64),
        part_outcome=np.asarray(part_outcome, dtype=np.int64),
        part_cond=_block(part_conds, words),
        part_add=_rows(part_adds, words),
        part_del=_rows(part_dels, words),
        part_reward=np.asarray(part_rewards, dtype=np.float64),
        rule_names=[r.name for r in task.rules],
        rule_cond=_block([r.cond for r in task.rules], words),
        rule_branches=[[(b.prob, b.true, b.false) for b in r.branches] for r in task.rules],
        rule_context=contexts,
        goal=goal,
        goal_reward=task.goal_reward,
        inapplicable_reward=config.inapplicable_reward,
        belief=_belief(task.belief, words),
        init=_belief(task.init, words) if task.init is not None else None,
        nothing=nothing,
        spans=spans,
        mutex_groups=functools.partial(_invariant_groups, task),  # on first read
        static_atoms=tuple(atom_text(a) for a in task.static_atoms),
        max_observation_support=config.max_observation_support,
    )
