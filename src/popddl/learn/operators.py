"""Stage 4, operators: preconditions, quantified constraints, effect modes with
probabilities, rewards.

Modes come from clustering each operator's steps by their changes and a likelihood-ratio
test against the misreading rates (:func:`_cluster_modes`); preconditions and constraints
from the pre-states of its successful steps (:func:`derive_precondition`,
:func:`derive_constraints`, which stage 5 re-derives from the replayed states).
"""

from __future__ import annotations

import itertools
import math
from collections import Counter, defaultdict

import numpy as np

from popddl.learn.artifacts import (
    Concepts,
    Grounding,
    LiftedLiteral,
    Mode,
    OperatorModel,
    Operators,
    QuantifiedConstraint,
    Reconstruction,
    Revision,
    StepMode,
)
from popddl.learn.concepts import TypeTree
from popddl.learn.data import fact_key, parse_fact
from popddl.learn.evidence import (
    JEFFREYS,
    MisreadRates,
    SplitTest,
    fit_failure_prior,
    multinomial_ll,
    rounded_probabilities,
    split_test,
)
from popddl.learn.lifting import lift_literal
from popddl.learn.misreading import misread_rates, rate_sample
from popddl.learn.options import LearnOptions
from popddl.learn.readings import episode_arrays


def learn_operators(
    grounding: Grounding,
    reconstruction: Reconstruction,
    concepts: Concepts,
    options: LearnOptions,
) -> Operators:
    """Stage 4 offline: each operator's modes, probabilities, precondition, constraints
    and reward from its steps in the reconstructed trajectories."""
    tree = TypeTree(concepts.types)
    trajs = {t.name: t for t in reconstruction.episodes} if reconstruction else {}
    instances: dict[str, list[tuple]] = defaultdict(list)
    for ep in grounding.episodes:
        traj = trajs.get(ep.name)
        for t, s in enumerate(ep.steps):
            pre = set(traj.states[t]) if traj else set()
            eff = traj.effects[t] if traj else []
            instances[s.operator].append((ep, s, pre, eff, traj, t))
    conditions = {
        p: (q, tuple(idx)) for p, (q, idx) in (reconstruction.conditions if reconstruction else {}).items()
    }
    rates = misread_rates(rate_sample(grounding, trajs), trajs, conditions)
    # one Beta prior on failure probability for every operator (empirical Bayes over
    # their attempts and failures): a rarely tried operator borrows strength
    scene = {
        name: _with_scene(inst, concepts) for name, inst in instances.items()
    }
    prior = fit_failure_prior(
        [(len(v), sum(x[1].failed for x in v)) for v in scene.values()]
    )
    # steps whose effect a reviewer (the LLM backend's VLM) revised keep that effect: the
    # evidence rules below never move them to another mode
    judged = {
        (r.episode, r.step)
        for r in (reconstruction.revisions if reconstruction else [])
        if r.kind == "vlm review revised"
    }
    models = []
    step_modes = []
    revisions: list[Revision] = []
    for spec in concepts.operators:
        inst = instances.get(spec.name, [])
        model, smodes, revs = _operator(
            spec, inst, concepts, tree, options, rates, prior, judged
        )
        models.append(model)
        step_modes += smodes
        revisions += revs
    return Operators(
        operators=models, step_modes=step_modes, revisions=revisions, prior=prior.to_json()
    )


def _operator(spec, inst, concepts, tree, options, rates=None, prior=None, judged=()):
    revisions = []
    every = inst
    inst = _with_scene(inst, concepts)
    n = len(inst)
    keyed = [(not s.failed, _lifted_changes(s, eff)) for _ep, s, _, eff, *_ in inst]
    fixed = [(ep.name, s.index) in judged for ep, s, *_ in inst]
    target, revs = _cluster_modes(spec.name, inst, keyed, rates or MisreadRates(), fixed,
                                  options.verified_readings)
    revisions += revs
    merged = Counter(target)
    if options.deterministic and merged:
        top = max(merged, key=lambda k: (merged[k], k[0]))
        target = [top] * n
        merged = Counter({top: n})
    mode_keys = sorted(merged, key=lambda k: (not k[0], -merged[k], sorted(k[1])))
    if (
        n
        and not options.deterministic
        and options.estimate == "posterior"
        and not any(not k[0] for k in mode_keys)
    ):
        # never seen failing is not "cannot fail": the posterior keeps a failure mode
        mode_keys.append((False, frozenset()))
    labels = {}
    succ = fail = 0
    for k in mode_keys:
        if k[0]:
            labels[k] = f"success_{succ}"
            succ += 1
        else:
            labels[k] = f"fail_{fail}"
            fail += 1
    counts = [merged.get(k, 0) for k in mode_keys]
    if options.estimate == "posterior" and not options.deterministic:
        probs = _posterior_probabilities(counts, [k[0] for k in mode_keys], prior)
    else:
        probs = rounded_probabilities(counts)
    modes = [
        Mode(
            label=labels[k],
            success=k[0],
            effect=[
                LiftedLiteral(predicate=p, args=list(a), value=v) for p, a, v in sorted(k[1])
            ],
            count=merged.get(k, 0),
            probability=p,
        )
        for k, p in zip(mode_keys, probs, strict=True)
    ]
    step_modes = []
    for (ep, s, *_), t in zip(inst, target, strict=True):
        step_modes.append(
            StepMode(episode=ep.name, step=s.index, operator=spec.name, mode=labels[t])
        )
    changed_atoms = {(p, a) for k in mode_keys for p, a, _ in k[1]}
    precondition, constraints = [], []
    if concepts.has_scene_data and inst:
        precondition = derive_precondition(spec, inst, concepts, tree, changed_atoms)
        constraints = derive_constraints(spec, inst, concepts, tree)
    durations = [s.duration for _, s, *_ in every if s.duration is not None]
    mean = round(float(np.mean(durations)), 6) if durations else None
    model = OperatorModel(
        name=spec.name,
        param_types=spec.param_types,
        kind=spec.kind,
        precondition=precondition,
        constraints=constraints,
        modes=modes,
        reward=None if mean is None else -mean,
        instances=len(every),
        mean_duration=mean,
    )
    return model, step_modes, revisions


def _candidate_atoms(spec, concepts, tree):
    params = [f"?arg{k}" for k in range(len(spec.param_types))]
    for pred in concepts.predicates:
        for combo in itertools.permutations(range(len(params)), len(pred.param_types)):
            if all(
                tree.is_sub(spec.param_types[k], t)
                for k, t in zip(combo, pred.param_types, strict=True)
            ):
                yield pred.name, tuple(params[k] for k in combo)


def derive_precondition(spec, inst, concepts, tree, changed_atoms):
    """Literals over the parameters that hold in the pre-state of every successful step.

    A failed attempt is no evidence against a literal (the attempt may have failed
    because the literal did not hold), so only successes count, unless the operator
    never succeeded. A literal true in every success stays, however few they are; only a
    success without it removes it. Kept: positive literals, and negative ones on atoms
    the operator changes (its effects' own preconditions, e.g. ``(not (open ?arg0))``
    for opening).
    """
    inst = support_steps(inst)
    out = []
    for pred, vargs in _candidate_atoms(spec, concepts, tree):
        values = set()
        for _, s, pre, *_ in inst:
            fact = fact_key((pred, tuple(s.args[int(v[4:])] for v in vargs)))
            values.add(fact in pre)
            if len(values) > 1:
                break
        if len(values) != 1:
            continue
        value = values.pop()
        if value or (pred, vargs) in changed_atoms:
            out.append(LiftedLiteral(predicate=pred, args=list(vargs), value=value))
    # a negative literal implied by a positive one (never both true in any demonstrated
    # state, e.g. holding ?arg0 excludes gripper_empty) is redundant
    index = _state_index(inst)
    positives = [lit for lit in out if lit.value]
    return [
        lit
        for lit in out
        if lit.value or not any(_never_together(a, lit, index) for a in positives)
    ]


def derive_constraints(spec, inst, concepts, tree):
    """``forall ?v - T: not p(?v, ?argK)`` ("no cup in front of the drawer").

    Proposed when the demonstrations show the ordering: in some episode an object stood
    in relation p to the operator's argument earlier and was moved away before the
    operator ran (a cup picked from in front of the drawer, then the drawer opened; the
    box pushed off the drawer top, then a cup placed there), unless something else
    explains the move: the blocker is one of the operator's own arguments, or a later
    step of the episode puts something into the same relation with the target. T is the
    common type of those blockers; the constraint must hold in every pre-state of the
    operator.
    """
    out = []
    for pred in concepts.predicates:
        if len(pred.param_types) != 2:
            continue
        param_decl = pred.param_types[1]
        for k, ptype in enumerate(spec.param_types):
            if not tree.is_sub(ptype, param_decl):
                continue
            blockers: set[str] = set()
            support = 0
            for ep, s, pre, _, traj, t in inst:
                if traj is None:
                    continue
                target = s.args[k]
                # the ordering is explained otherwise when a later step puts something
                # into the same relation with the target (the slot was cleared for it:
                # the box pushed off the drawer top so that a cup can be placed there
                # later says nothing about picking a cup in front of that drawer)
                later = any(
                    g.value and parse_fact(g.fact)[0] == pred.name
                    and parse_fact(g.fact)[1][1] == target
                    for eff in traj.effects[t + 1:] for g in eff
                )
                if later:
                    continue
                found = False
                for st in traj.states[:t]:
                    for fact in st:
                        p, args = parse_fact(fact)
                        # a blocker that is one of the operator's own arguments was
                        # moved to be used (a block picked from the drawer, then placed
                        # on its top), not to make way
                        if (p == pred.name and args[1] == target and fact not in pre
                                and args[0] not in s.args):
                            blockers.add(ep.objects.get(args[0], "object"))
                            found = True
                support += found
            if not blockers:
                continue
            common = tree.lca(blockers)
            for vtype in [common] if _constraint_holds(pred.name, common, k, inst, tree) else sorted(blockers):
                if _constraint_holds(pred.name, vtype, k, inst, tree):
                    out.append(
                        QuantifiedConstraint(
                            var_type=vtype,
                            predicate=pred.name,
                            var_position=0,
                            param=f"?arg{k}",
                            support=support,
                        )
                    )
    return out


def _constraint_holds(pred, vtype, k, inst, tree):
    for ep, s, pre, *_ in inst:
        target = s.args[k]
        for fact in pre:
            p, args = parse_fact(fact)
            if p == pred and args[1] == target and tree.is_sub(ep.objects.get(args[0], "object"), vtype):
                return False
    return True


def _state_index(inst) -> list[dict[str, list[tuple[str, ...]]]]:
    """Every distinct state of the trajectories behind ``inst``, by predicate."""
    seen = {}
    for *_, traj, _t in inst:
        if traj is None or id(traj) in seen:
            continue
        seen[id(traj)] = traj
    states = {frozenset(st) for traj in seen.values() for st in traj.states}
    out = []
    for st in states:
        by: dict[str, list[tuple[str, ...]]] = defaultdict(list)
        for f in st:
            p, args = parse_fact(f)
            by[p].append(args)
        out.append(by)
    return out


def _never_together(a: LiftedLiteral, b: LiftedLiteral, index) -> bool:
    """No demonstrated state has ``a`` and ``b`` (as atoms) true under one binding."""
    for by in index:
        for fa in by.get(a.predicate, ()):
            bind = dict(zip(a.args, fa, strict=True))
            for fb in by.get(b.predicate, ()):
                full = dict(bind)
                ok = True
                for v, o in zip(b.args, fb, strict=True):
                    if full.setdefault(v, o) != o:
                        ok = False
                # distinct parameters stand for distinct objects
                if ok and len(set(full.values())) == len(full):
                    return False
    return True


def _with_scene(inst, concepts):
    """The instances with perceived states (text-only steps in a mixed run count for the
    reward only: their effects and pre-states are unknown, not empty)."""
    if concepts.has_scene_data and any(x[4] is not None for x in inst):
        return [x for x in inst if x[4] is not None]
    return inst


def support_steps(inst):
    """The pre-states a precondition rests on: the successful steps (all, if none)."""
    ok = [x for x in inst if not x[1].failed]
    return ok or inst


def _lifted_changes(s, eff) -> frozenset:
    return frozenset(
        (lit.predicate, tuple(lit.args), lit.value)
        for lit in (lift_literal(parse_fact(g.fact), g.value, s.args) for g in eff)
    )


def _ground_key(lit, args) -> str:
    return fact_key((lit[0], tuple(args[int(a[4:])] if a.startswith("?arg") else a for a in lit[1])))


def _fmt(lits) -> str:
    return "{" + ", ".join(("" if v else "not ") + f"{p}({','.join(a)})" for p, a, v in sorted(lits)) + "}"


def _cluster_modes(op: str, inst, keyed, rates: MisreadRates, fixed=None, verify=True):
    """Each step's mode, from the evidence. Returns (mode key per step, revisions).

    1. **Consistency.** A step is an instance of a mode (same outcome label) when the mode,
       applied to the step's pre-state, gives its post-state: its changes are part of the
       mode and the mode's other literals already held (no-ops). The fewest modes that
       explain every step are chosen greedily (the mode explaining most steps first), so a
       step whose extra literal merely held already is not a mode of its own.
    2. **Likelihood-ratio test.** A remaining rarer mode is merged into a more frequent one
       of the same label unless keeping it apart is significant: twice the log-likelihood
       gain of the split over the merge (whose readings then contradict the state at the
       merged steps, each priced by the predicate's misreading rate) must exceed the
       chi-square(1) 95% quantile. A merged step's facts follow the common mode (the review
       replays them).
    3. **Reliable support.** A significant split is still merged when no step of the rarer
       mode shows a distinguishing fact by a reliable reading (:func:`_reliably_shown`):
       such a mode's only support is readings the observation noise explains (``verify``).
    """
    n = len(keyed)
    revisions: list[Revision] = []
    if not n:
        return [], revisions
    fixed = list(fixed) if fixed is not None else [False] * n
    counts = Counter(keyed)
    cands = sorted(counts, key=lambda k: (-counts[k], not k[0], sorted(k[1])))
    by_key: dict = defaultdict(list)
    for i, k in enumerate(keyed):
        by_key[k].append(i)
    # an effect literal is real when it changed the state in at least as many steps (same
    # label) as it merely held already: otherwise a glitch that "changed" a fact once
    # would become every step's effect
    changed: Counter = Counter()
    held: Counter = Counter()
    lits_by_label: dict = defaultdict(set)
    for k in counts:
        lits_by_label[k[0]] |= k[1]
    for i, k in enumerate(keyed):
        _ep, s, pre, *_ = inst[i]
        for lit in lits_by_label[k[0]]:
            if lit in k[1]:
                changed[k[0], lit] += 1
            elif (_ground_key(lit, s.args) in pre) == lit[2]:
                held[k[0], lit] += 1
    cons: dict = {}
    for c in cands:
        members = []
        for k, idx in by_key.items():
            if k[0] != c[0] or not k[1] <= c[1]:
                continue
            extra = c[1] - k[1]
            if any(changed[c[0], lit] < held[c[0], lit] for lit in extra):
                continue
            for i in idx:
                _ep, s, pre, *_ = inst[i]
                if fixed[i] and c != k:
                    continue  # a reviewed step stays in its own mode
                if all((_ground_key(lit, s.args) in pre) == lit[2] for lit in extra):
                    members.append(i)
        cons[c] = members
    assign: list = [None] * n
    left = n
    rank = {c: r for r, c in enumerate(cands)}
    while left:
        best = max(
            cands,
            key=lambda c: (sum(assign[i] is None for i in cons[c]), counts[c], -rank[c]),
        )
        for i in cons[best]:
            if assign[i] is None:
                assign[i] = best
                left -= 1
    for i, (k, c) in enumerate(zip(keyed, assign, strict=True)):
        if k != c:
            ep, s, *_ = inst[i]
            revisions.append(Revision(
                stage="operators", episode=ep.name, step=s.index, kind="mode reassigned",
                detail=f"{op}: effect {_fmt(k[1])} is mode {_fmt(c[1])}: "
                f"{_fmt(c[1] - k[1])} already held before the step"))
    # likelihood-ratio merges, rarest mode first
    cache: dict = {}
    while True:
        groups = Counter(assign)
        best = None
        for k in sorted(groups, key=lambda c: (groups[c], not c[0], sorted(c[1]))):
            for r in sorted(groups, key=lambda c: (-groups[c], sorted(c[1]))):
                if r == k or r[0] != k[0] or groups[r] < groups[k]:
                    continue
                if any(fixed[i] and assign[i] == k for i in range(n)):
                    continue
                cost = 0.0
                reliable = 0  # steps of k whose distinguishing facts a reliable reading shows
                for i in range(n):
                    if assign[i] == k:
                        cost += _reading_cost(inst[i], keyed[i], r, rates, cache)
                        reliable += _reliably_shown(inst[i], keyed[i], r, rates, cache)
                if cost == -math.inf:
                    continue
                test = split_test(groups[k], groups[r], n, cost)
                src, dst = k, r
                if test.split and not reliable and verify:
                    # every step of the rarer mode differs from the common one only in facts
                    # of a sometimes-misread predicate that no look confirmed after the step
                    # (a block missed on the only glance after it was placed): the split
                    # rests on readings the noise explains, so the two are one mode
                    test = SplitTest(test.ll_split, test.ll_merge, test.statistic, False,
                                     unsupported=True)
                    # ... and which one is the mode the readings say: if no step of the
                    # common mode is reliably shown either, the direction whose re-priced
                    # readings are likelier (two glances that missed a block placed into
                    # an open drawer are cheaper than one that saw a block not there)
                    if not any(fixed[i] and assign[i] == r for i in range(n)):
                        back = 0.0
                        shown = 0
                        for i in range(n):
                            if assign[i] == r:
                                back += _reading_cost(inst[i], keyed[i], k, rates, cache)
                                shown += _reliably_shown(inst[i], keyed[i], k, rates, cache)
                        if not shown and back > cost:
                            rest = n - groups[k] - groups[r]
                            ll = multinomial_ll([groups[k] + groups[r], rest]) + back
                            test = SplitTest(test.ll_split, ll, 2.0 * (test.ll_split - ll),
                                             False, unsupported=True)
                            src, dst = r, k
                if not test.split and (best is None or test.ll_merge > best[0].ll_merge):
                    best = (test, src, dst)
            if best is not None:
                break
        if best is None:
            break
        test, k, r = best
        for i in range(n):
            if assign[i] == k:
                assign[i] = r
                ep, s, *_ = inst[i]
                revisions.append(Revision(
                    stage="operators", episode=ep.name, step=s.index, kind="effect revised",
                    detail=f"{op}: effect {_fmt(keyed[i][1])} merged into mode {_fmt(r[1])} "
                    f"({groups[k]} step(s) against {groups[r]}; {test.describe()})"))
    return assign, revisions


def _reliably_shown(x, key, mode, rates: MisreadRates, cache) -> bool:
    """Does step ``x`` (changes ``key``) rest on more than noisy glances where its effect and
    ``mode``'s differ? False only when every such fact is read in the episode, belongs to a
    predicate that is sometimes misread in the data, and has no known reading right after a
    successful perception step touching it (a look) before the fact next changes: then the
    step's difference is only passive readings the observation noise explains. A fact never
    read (a text-only dataset) or of a predicate never misread is not judged here (True)."""
    ep, s, pre, _eff, traj, t = x
    flips = _flips(key, mode, s, pre)
    if not flips:
        return True
    arr = episode_arrays(ep)
    nxt = _next_changes(traj, cache)
    T = len(traj.effects)
    for fact in flips:
        j = arr.index.get(fact)
        if j is None:
            return True
        pred = parse_fact(fact)[0]
        if not any(rates.wrong.get((pred, v, None), 0) for v in (True, False)):
            return True
        end = next((tt for tt in nxt.get(fact, ()) if tt > t), T)
        for row in range(t + 1, end + 1):
            st = ep.steps[row - 1]
            if (st.kind == "perception" and not st.failed and arr.touches[row - 1, j]
                    and arr.readings[row, j] >= 0):
                return True
    return False


def _flips(key, mode, s, pre) -> dict[str, bool]:
    """fact -> its value after the step if the step had ``mode``'s effect instead of its
    own changes ``key``, for every fact on which the two disagree."""
    changes = key[1]
    flips: dict[str, bool] = {}
    for lit in mode[1] - changes:
        fact = _ground_key(lit, s.args)
        if (fact in pre) != lit[2]:
            flips[fact] = lit[2]
    for lit in changes - mode[1]:
        fact = _ground_key(lit, s.args)
        if fact not in flips:
            flips[fact] = fact in pre  # the fact keeps its earlier value
    return flips


def _next_changes(traj, cache):
    nxt = cache.get(id(traj))
    if nxt is None:
        nxt = defaultdict(list)
        for tt, eff in enumerate(traj.effects):
            for g in eff:
                nxt[g.fact].append(tt)
        cache[id(traj)] = nxt
    return nxt


def _reading_cost(x, key, mode, rates: MisreadRates, cache) -> float:
    """Log-likelihood the readings lose if step ``x`` (changes ``key``) had ``mode``'s effect:
    every fact on which the two disagree takes the other value from the step until the next
    change of that fact, and its known readings there are re-priced."""
    ep, s, pre, _eff, traj, t = x
    flips = _flips(key, mode, s, pre)  # fact -> its value after the step under the mode
    if not flips:
        return 0.0
    arr = episode_arrays(ep)
    nxt = _next_changes(traj, cache)
    cost = 0.0
    T = len(traj.effects)
    for fact, new in flips.items():
        j = arr.index.get(fact)
        if j is None:
            continue
        pred, fargs = parse_fact(fact)
        jc = None
        if pred in rates.conditions:
            q, idx = rates.conditions[pred]
            jc = arr.index.get(fact_key((q, tuple(fargs[i] for i in idx))))
        end = next((tt for tt in nxt.get(fact, ()) if tt > t), T)
        for row in range(t + 1, end + 1):
            r = int(arr.readings[row, j])
            if r >= 0:
                c = None if jc is None or arr.readings[row, jc] < 0 else bool(arr.readings[row, jc])
                cost += rates.log_p(pred, new, r, c) - rates.log_p(pred, not new, r, c)
    return cost


def _posterior_probabilities(counts: list[int], success: list[bool], prior) -> list[float]:
    """Posterior-mean mode probabilities: the failure mass is the posterior mean of the
    failure probability under the fitted prior (:class:`popddl.learn.evidence.BetaPrior`;
    ``(failures + a) / (attempts + a + b)`` when it has one part); the
    success (failure) mass is shared by the success (failure) modes in proportion to their
    counts (an unseen failure mode takes all of its mass)."""
    n = sum(counts)
    f = sum(c for c, ok in zip(counts, success, strict=True) if not ok)
    n_succ_modes = sum(success)
    if not n_succ_modes or n_succ_modes == len(counts):
        return rounded_probabilities(counts)
    if prior is not None:
        p_fail = prior.posterior_failure(n, f)
    else:
        p_fail = (f + JEFFREYS[0]) / (n + sum(JEFFREYS))
    mass = []
    for c, ok in zip(counts, success, strict=True):
        pool = (n - f) if ok else f
        group = n_succ_modes if ok else len(counts) - n_succ_modes
        share = c / pool if pool else 1.0 / group
        mass.append(share * ((1 - p_fail) if ok else p_fail))
    return rounded_probabilities(mass)
