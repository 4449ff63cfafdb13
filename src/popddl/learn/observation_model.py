"""Stage 7, the observation model: passive, initial and active observation rules with
likelihoods.
"""

from __future__ import annotations

import itertools
from collections import Counter, defaultdict

from popddl.learn.artifacts import (
    Concepts,
    Grounding,
    LiftedLiteral,
    Observability,
    ObservationModel,
    ObservationRuleSpec,
    OperatorModel,
    Review,
)
from popddl.learn.evidence import rounded_probabilities
from popddl.learn.misreading import CHI2_95, RATE_SAMPLE, condition_templates
from popddl.learn.observability import observation_samples
from popddl.learn.options import LearnOptions
from popddl.learn.readings import replayed_episodes, truth_array
from popddl.learn.verification import verified_mask


def learn_observation_model(
    grounding: Grounding,
    review: Review,
    observability: Observability,
    concepts: Concepts,
    options: LearnOptions,
) -> ObservationModel:
    """Stage 7 offline: for each operator (and the initial scene) and each partially
    observable predicate, the rules of the best-known pattern with their likelihoods."""
    hidden = set(observability.observables)
    if not hidden or options.deterministic:
        return ObservationModel(rules=[], skipped=[])
    models = {m.name: m for m in review.operators}
    pred_types = {p.name: p.param_types for p in concepts.predicates}
    raw_truth = observability.method == "open-pass"
    ctx_cache: dict = {}

    def contexts(op, pattern):
        key = (op, pattern)
        if key not in ctx_cache:
            ctx_cache[key] = _context(models[op], pattern) if op else []
        return ctx_cache[key]

    # a sample counts for a rule only where the rule applies: its context (what the
    # action guarantees) holds in the replayed state after the step (a failed opening
    # leaves the drawer closed, and the rule for a look into an open drawer says nothing
    # about a closed one)
    conditions, tests = ({}, {}) if raw_truth else condition_templates(
        itertools.islice(replayed_episodes(grounding, review), RATE_SAMPLE), hidden,
        lambda ep, t: t == 0 or models[ep.steps[t - 1].operator].kind == "manipulation",
        concepts,
    )
    # only readings whose truth other evidence establishes measure the perceiver (a miss
    # that nothing contradicts would be reconstructed from itself and count as correct)
    verified = None
    if not raw_truth and options.verified_readings:
        changed = {lit.predicate for m in models.values() for mode in m.modes
                   for lit in mode.effect}
        static = set(hidden) - changed
        pre = {name: m.precondition for name, m in models.items()}

        def verified(ep, arr):
            cols = [j for j, (p, _) in enumerate(arr.parsed) if p in hidden]
            return verified_mask(ep, arr, cols, static, pre)

    samples = observation_samples(
        grounding, review, hidden, raw_truth, None if raw_truth else contexts, conditions,
        verified,
    )
    every = {k: v[:4] for k, v in samples.items()}  # all readings, as before
    # verified readings only, every side (the pooled perception of the small-side prior)
    only_verified = ({k: v[4:6] for k, v in samples.items()}
                     if verified is not None else {k: v[2:4] for k, v in samples.items()})
    samples, verification = _verified_counts(samples, verified is not None)
    pooled = {True: Counter(), False: Counter()}  # passive evidence per predicate
    for (op, p, _), (_, _, by, _) in samples.items():
        if op is None or models[op].kind == "manipulation":
            for truth in (True, False):
                pooled[truth][(p, "n")] += by[truth][0]
                pooled[truth][(p, "pos")] += by[truth][1]
                pooled[truth][(p, "none")] += by[truth][2]
    noisy, persistent = _error_persistence(grounding, review, hidden, models)
    rules: list[ObservationRuleSpec] = []
    skipped: list[str] = []
    borrowed: list[str] = []  # active rules with a side taken from the passive readings
    raw: dict = {}
    uninformative: list[str] = []
    side_cv: dict = {}  # rule stem -> the condition value its samples have (None: any)
    # does a passive report depend on the truth at all? Tested once per predicate and
    # condition value over every passive reading (the perceiver's property, like the
    # pooling below): where it does not, both rules of a pattern get the pooled counts
    # (the test counts every reading, as before verified readings: with the verified ones
    # only, the few verified first glances at a cup are swamped by the unreported later
    # views, and on 10 episodes the glance was called uninformative; the borrowed sides
    # below take the verified counts)
    group: dict = defaultdict(lambda: {True: [0, 0, 0], False: [0, 0, 0]})
    group_all: dict = defaultdict(lambda: {True: [0, 0, 0], False: [0, 0, 0]})
    for target, source in ((group, samples), (group_all, every)):
        for (o, p, _pat), (_n, _k, by, by_cond) in source.items():
            if o is not None and models[o].kind != "manipulation":
                continue
            for cv, src in ((None, by), (True, by_cond[True]), (False, by_cond[False])):
                for truth in (True, False):
                    for i in range(3):
                        target[p, cv][truth][i] += src[truth][i]
    no_truth = set()
    dependence = {}
    for key, counts in group_all.items():
        stat, df, informative = _truth_dependence(counts)
        if df:
            dependence[f"{key[0]}" + ("" if key[1] is None else f" {key[1]}")] = {
                "statistic": round(stat, 3), "df": df, "informative": informative}
        if df and not informative:
            no_truth.add(key)
    ops = [None, *sorted(models)]
    for op in ops:
        for p in sorted(hidden):
            if op is not None and models[op].kind == "manipulation" and p in persistent:
                skipped.append(
                    f"{op}/{p}: a misreading persists after the step (the perceiver "
                    "repeats its judgement), so a passive report there is no new evidence"
                )
                continue
            cands = [(k, v) for k, v in samples.items() if k[0] == op and k[1] == p]
            if not cands:
                continue
            active = op is not None and models[op].kind == "perception"
            as_passive = active and options.no_active_obs
            cands.sort(key=lambda kv: (-sum(a.startswith("?arg") for a in kv[0][2]), -kv[1][0]))
            chosen = None
            intent = observability.intents.get(op) if active and not as_passive else None
            for key, (n, k, *_) in cands:
                if active and not as_passive and not any(a.startswith("?arg") for a in key[2]):
                    continue
                if intent is not None and (key[1], *key[2]) != tuple(intent):
                    continue
                if n and k / n >= options.known_fraction:
                    chosen = (key, samples[key])
                    break
            label = op or "init"
            if chosen is None:
                skipped.append(
                    f"{label}/{p}: no pattern has a known reading in "
                    f"{options.known_fraction:.0%} of its steps"
                )
                continue
            (_, _, pattern), (_, _, by, by_cond) = chosen
            kind = "init" if op is None else ("active" if active and not as_passive else "passive")
            var_types = _var_types(pattern, pred_types[p], models.get(op))
            context = _context(models[op], pattern) if op else []
            for lit in context:
                for a in lit.args:
                    if a not in var_types:
                        var_types[a] = models[op].param_types[int(a[4:])]
            # the rule is split by its predicate's chosen condition (passive and initial
            # rules): each value of the condition atom gets its own likelihoods, and a
            # value the data never shows gets no rule (no claim without samples)
            variants: list[tuple[list[LiftedLiteral], dict, str, bool | None]] = [
                ([], by, "", None)]
            if kind != "active" and not as_passive and p in conditions:
                q, idx = conditions[p]
                atom_args = [pattern[i] for i in idx]
                in_ctx = {(c.predicate, tuple(c.args)): c.value for c in context}
                variants = []
                for cv in (True, False):
                    fixed = in_ctx.get((q, tuple(atom_args)))
                    if fixed is not None and fixed != cv:
                        continue  # the action guarantees the other value
                    cond = [] if fixed is not None else [
                        LiftedLiteral(predicate=q, args=atom_args, value=cv)]
                    variants.append((cond, by_cond[cv], ("_" if cv else "_not_") + q, cv))
            for cond, vby, suffix, cv in variants:
                side_cv[f"{kind}_{label}_{p}{suffix}"] = cv
                borrowed_side = None
                if not as_passive and min(vby[True][0] + vby[True][2],
                                          vby[False][0] + vby[False][2]) == 0:
                    n_true = vby[True][0] + vby[True][2]
                    n_false = vby[False][0] + vby[False][2]
                    lent = (_borrowed_side(group, no_truth, conditions, p, pattern, context,
                                           not n_true)
                            if kind == "active" and (n_true or n_false) else None)
                    if lent is not None:
                        # a look never made where the fact was the other way: that side is
                        # the passive perception's, for the same predicate, truth and
                        # condition value (a look that only ever confirmed a block still
                        # tells its absence; without the rule it would tell nothing)
                        borrowed_side = not n_true
                        vby = {**vby, borrowed_side: lent}
                        borrowed.append(
                            f"{label}/{p}{suffix}/{'true' if borrowed_side else 'false'}: "
                            f"no own sample; {lent[0] + lent[2]} passive reading(s) of {p} "
                            f"{'true' if borrowed_side else 'false'}"
                            + ("" if p not in conditions else " in the same condition"))
                    elif not n_true and not n_false:
                        skipped.append(f"{label}/{p}{suffix}: no samples")
                        continue
                    else:
                        skipped.append(
                            f"{label}/{p}{suffix}: samples only where the fact is "
                            f"{'true' if n_true else 'false'}; a one-sided rule would "
                            "claim evidence the data cannot support"
                        )
                        continue
                if kind != "active" and not as_passive and (p, cv) in no_truth:
                    both = [vby[True][i] + vby[False][i] for i in range(3)]
                    vby = {True: list(both), False: list(both)}
                    uninformative.append(f"{label}/{p}{suffix}")
                _emit_rules(rules, skipped, kind, label, op, p, pattern, var_types,
                            context, cond, suffix, vby, as_passive, pooled,
                            kind != "active" and p not in noisy and not raw_truth,
                            raw, borrowed_side)
    pooling = {}
    if not raw_truth and not options.no_active_obs:
        rules, pooling = _shrink_rules(rules, raw)
    if uninformative or dependence:
        tests = {**tests, "truth_dependence": dependence,
                 "uninformative": {"rules": uninformative}}
    if borrowed:
        tests = {**tests, "borrowed": {"rules": borrowed}}
    if verification:
        tests = {**tests, "verified_readings": verification}
    # (Open-Pass takes every reading for the truth: nothing there is misread)
    # the pooled passive perception of each rule side's predicate, truth value and
    # condition value (every passive pattern's verified readings: an unverified reading
    # agrees with the reconstruction by construction, so a pool of them would show a
    # perfect perceiver): the prior of _no_conclusive_category
    per_pattern: dict = defaultdict(list)  # (p, condition value, truth) -> count vectors
    for (o, p, _pat), (by, by_cond) in only_verified.items():
        if o is not None and models[o].kind != "manipulation":
            continue
        for cv, src in ((None, by), (True, by_cond[True]), (False, by_cond[False])):
            for truth in (True, False):
                n, pos, none = src[truth]
                if n + none:
                    per_pattern[p, cv, truth].append([pos, n - pos, none])
    perception = {}
    for name, (_counts, key) in raw.items():
        cv = side_cv.get(name.rpartition("_")[0])
        if key[0] == "passive" and (key[1], cv, key[2]) in per_pattern:
            perception[name] = per_pattern[key[1], cv, key[2]]
    rules, certain, priors = _no_conclusive_category(
        rules, raw, set() if raw_truth else noisy, perception)
    if certain:
        tests = {**tests, "conclusive_categories": {
            "rules": certain, "strengths": list(PRIOR_STRENGTHS)}}
    for name, prior in priors.items():
        if prior["prior"] == "group pooling":
            key = raw[name][1]
            label = f"{key[0]} {key[1]} {'true' if key[2] else 'false'}" + "".join(
                f" {'' if v else 'not '}{q}" for q, v in key[3])
            prior["strength"] = pooling.get(label, {}).get("strength", 0.0)
    if priors:
        tests = {**tests, "rule_priors": priors}
    rules, replay = _replay_readings(rules, raw)
    return ObservationModel(
        rules=rules, skipped=skipped, conditions=tests, pooling=pooling, replay=replay
    )


def _emit_rules(rules, skipped, kind, label, op, p, pattern, var_types, context, cond,
                suffix, by, as_passive, pooled, smooth, raw, borrowed_side=None):
    """The two rules (fact true, fact false) of one pattern and condition value.

    ``smooth``: a predicate partially observable only because a look is used to reveal
    it, with no misreading in the data, gets add-one smoothing for its passive reports,
    so the model does not claim a glance that the demonstrator did not trust.
    ``borrowed_side``: the truth value whose counts are another perception's (0 samples of
    its own; kept out of ``raw``, so out of the pooling and of the replay of readings)."""
    for truth in (True, False):
        n, pos, none = by[truth]
        if as_passive:
            n, pos, none = (pooled[truth][(p, k)] for k in ("n", "pos", "none"))
        if n + none == 0:
            skipped.append(f"{label}/{p}{suffix}/{'true' if truth else 'false'}: no samples")
            continue
        if smooth:
            pos, n = pos + 1, n + 2
        # reported true / reported false / not reported (an unknown reading): the rule's
        # three branches, so an observation without the report keeps the likelihood the
        # data gave it
        p_pos, _p_neg, p_none = rounded_probabilities([pos, n - pos, none])
        own = truth is not borrowed_side
        if own:
            raw[f"{kind}_{label}_{p}{suffix}_{'true' if truth else 'false'}"] = (
                [pos, n - pos, none],
                ("active" if kind == "active" else "passive", p, truth,
                 tuple((c.predicate, c.value) for c in cond)),
            )
        rules.append(
            ObservationRuleSpec(
                name=f"{kind}_{label}_{p}{suffix}_{'true' if truth else 'false'}",
                kind=kind,
                operator=op,
                predicate=p,
                pattern=list(pattern),
                var_types=dict(sorted(var_types.items())),
                context=context,
                truth=truth,
                condition=cond,
                p_positive=p_pos,
                p_unreported=p_none,
                samples=n + none if own else 0,
            )
        )


# a borrowed side needs at least this many passive readings behind it
MIN_BORROWED = 5

# a rule side is estimated from its verified readings when it has at least this many
MIN_VERIFIED = 5


def _verified_counts(samples, used):
    """Each pattern's counts, per truth value (and condition value), taken from the
    verified readings alone where there are at least :data:`MIN_VERIFIED` of them, else from
    all readings (as before; listed). The choice depends on how many readings are verified,
    never on what they read. Returns the 4-item samples and the figures for the report."""
    out = {}
    figures = {"min_verified": MIN_VERIFIED, "sides_verified": 0, "sides_all_readings": 0,
               "readings_dropped": 0, "unverified_sides": []}

    def pick(all_c, ver_c, label):
        if ver_c[0] + ver_c[2] >= MIN_VERIFIED:
            figures["sides_verified"] += 1
            figures["readings_dropped"] += all_c[0] + all_c[2] - ver_c[0] - ver_c[2]
            return list(ver_c)
        if all_c[0] + all_c[2]:
            figures["sides_all_readings"] += 1
            figures["unverified_sides"].append(
                f"{label}: {ver_c[0] + ver_c[2]} of {all_c[0] + all_c[2]} verified")
        return list(all_c)

    for key, (n, k, by, by_cond, vby, vcond) in samples.items():
        if not used:
            out[key] = [n, k, by, by_cond]
            continue
        op, p, pattern = key
        name = f"{op or 'init'}/{p}({','.join(pattern)})"
        nby = {t: pick(by[t], vby[t], f"{name} {'true' if t else 'false'}")
               for t in (True, False)}
        ncond = {c: {t: pick(by_cond[c][t], vcond[c][t],
                             f"{name} {'true' if t else 'false'} cond {c}")
                     for t in (True, False)} for c in (True, False)}
        out[key] = [n, k, nby, ncond]
    if not used:
        return out, None
    figures["unverified_sides"] = sorted(figures["unverified_sides"])
    return out, figures


def _borrowed_side(group, no_truth, conditions, p, pattern, context, truth):
    """The passive readings ``[n, reported true, unreported]`` of ``p`` with the given truth
    value, in the condition value the rule's context fixes (all of them if the predicate has
    no chosen condition or the context leaves it open); None where there are fewer than
    :data:`MIN_BORROWED` such readings or where passive reports do not depend on the truth."""
    cv = None
    if p in conditions:
        q, idx = conditions[p]
        atom = (q, tuple(pattern[i] for i in idx))
        cv = next((c.value for c in context if (c.predicate, tuple(c.args)) == atom), None)
    if (p, cv) in no_truth or (p, cv) not in group:
        return None
    counts = list(group[p, cv][truth])
    return counts if counts[0] + counts[2] >= MIN_BORROWED else None


def _error_persistence(grounding, review, hidden, models):
    """Which hidden predicates are ever misread passively (``noisy``), and which repeat a
    misreading after a manipulation step that did not change the fact (``persistent``: in
    at least 90% of the cases seen)."""
    wrong = Counter()
    again = Counter()
    noisy = set()
    for ep, traj, arr in replayed_episodes(grounding, review):
        truth = truth_array(arr, traj)
        R = arr.readings
        for j, (p, _) in enumerate(arr.parsed):
            if p not in hidden:
                continue
            for t in range(R.shape[0]):
                passive = t == 0 or models[ep.steps[t - 1].operator].kind == "manipulation"
                bad = R[t, j] >= 0 and bool(R[t, j]) != truth[t, j]
                if bad and passive:
                    noisy.add(p)
                if t == 0 or not passive or truth[t, j] != truth[t - 1, j]:
                    continue
                if R[t - 1, j] >= 0 and bool(R[t - 1, j]) != truth[t - 1, j] and R[t, j] >= 0:
                    wrong[p] += 1
                    again[p] += bad
    persistent = {p for p in wrong if again[p] >= 0.9 * wrong[p]}
    return noisy, persistent


def _var_types(pattern, types, model) -> dict[str, str]:
    out = {}
    for v, t in zip(pattern, types, strict=True):
        if v.startswith("?arg") and model is not None:
            out[v] = model.param_types[int(v[4:])]
        else:
            out[v] = t
    return out


def _context(model: OperatorModel, pattern) -> list[LiftedLiteral]:
    """Successor-state literals the operator guarantees, connected to the pattern's
    parameters: what lets a ``:last-action`` rule pick out the objects the action used."""
    changed = {(lit.predicate, tuple(lit.args)) for m in model.modes for lit in m.effect}
    common = None
    for m in model.modes:
        lits = {(lit.predicate, tuple(lit.args), lit.value) for lit in m.effect}
        common = lits if common is None else common & lits
    pool = [
        lit for lit in model.precondition if (lit.predicate, tuple(lit.args)) not in changed
    ] + [LiftedLiteral(predicate=p, args=list(a), value=v) for p, a, v in sorted(common or ())]
    pool = [lit for lit in pool if lit.args and lit.value]
    vars_ = {v for v in pattern if v.startswith("?arg")}
    if not vars_:
        return []
    chosen: list[LiftedLiteral] = []
    grew = True
    while grew:
        grew = False
        for lit in pool:
            if lit in chosen:
                continue
            if vars_ & set(lit.args):
                chosen.append(lit)
                vars_ |= set(lit.args)
                grew = True
    return sorted(chosen, key=lambda lit: (lit.predicate, lit.args))


def _shrink_rules(rules, raw):
    """Rules that describe the same perception (same predicate, truth, condition value;
    active and passive apart) share a Dirichlet prior centred on their pooled counts, whose
    strength is fitted by empirical Bayes (Dirichlet-multinomial maximum marginal
    likelihood over a grid; 0 = no pooling). A rule with few samples moves towards the
    pooled perception; one with many keeps its own frequencies. Returns the new rules and
    the fitted strength per group."""
    from popddl.learn.evidence import fit_dirichlet_strength

    groups: dict = defaultdict(list)
    for r in rules:
        if r.name in raw:
            groups[raw[r.name][1]].append(r.name)
    new_p: dict[str, list[float]] = {}
    figures = {}
    for key, names in sorted(groups.items(), key=lambda kv: str(kv[0])):
        counts = [raw[n][0] for n in names]
        kappa, center = fit_dirichlet_strength(counts)
        label = f"{key[0]} {key[1]} {'true' if key[2] else 'false'}" + "".join(
            f" {'' if v else 'not '}{q}" for q, v in key[3])
        figures[label] = {"rules": len(names), "strength": kappa,
                          "pooled": [round(x, 6) for x in center]}
        for n, c in zip(names, counts, strict=True):
            mass = [x + kappa * m for x, m in zip(c, center, strict=True)]
            new_p[n] = rounded_probabilities(mass)
    out = []
    for r in rules:
        if r.name in new_p:
            p_pos, _, p_none = new_p[r.name]
            r = r.model_copy(update={"p_positive": p_pos, "p_unreported": p_none})
        out.append(r)
    return out, figures


def _truth_dependence(by):
    """Does a passive report depend on the truth? The likelihood-ratio test of the
    (reported true, reported false, unreported) counts under the fact true against false
    (degrees of freedom: the categories used, less one; 95%). Returns (statistic, degrees of
    freedom, significant); no test (df 0) without samples on both sides. Where it is not
    significant the reading says nothing, as for a block in a closed drawer that is
    reported absent whatever the truth."""
    from popddl.learn.evidence import multinomial_ll

    t, f = by[True], by[False]
    a = [t[1], t[0] - t[1], t[2]]
    b = [f[1], f[0] - f[1], f[2]]
    pooled = [x + y for x, y in zip(a, b, strict=True)]
    used = sum(1 for x in pooled if x)
    if used < 2 or not sum(a) or not sum(b):
        return 0.0, 0, True
    stat = 2.0 * (multinomial_ll(a) + multinomial_ll(b) - multinomial_ll(pooled))
    return stat, used - 1, stat > CHI2_95[used - 1]


def _probabilities(r) -> list[float]:
    return [r.p_positive, round(1.0 - r.p_positive - r.p_unreported, 6), r.p_unreported]


# the strengths (in readings) empirical Bayes chooses among for the small-side prior; 0 is
# "the patterns do not share a rate" (each pattern under its own Jeffreys prior)
PRIOR_STRENGTHS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 1024.0)


def _shared_rate_strength(vectors, category, centre):
    """Empirical Bayes for one report category: do the patterns of a pooled perception share
    its rate? Each pattern's count of ``category`` against the rest is Beta-binomial with
    mean ``centre`` (never 0 or 1) and strength kappa; kappa 0 stands for "each pattern has
    its own rate", each under Jeffreys' Beta(1/2, 1/2). Returns the kappa of
    :data:`PRIOR_STRENGTHS` with the largest marginal likelihood (ties to the weaker)."""
    from math import lgamma

    def log_beta(a, b):
        return lgamma(a) + lgamma(b) - lgamma(a + b)

    best = None
    for kappa in PRIOR_STRENGTHS:
        a, b = (0.5, 0.5) if kappa == 0.0 else (kappa * centre, kappa * (1.0 - centre))
        ll = sum(log_beta(v[category] + a, sum(v) - v[category] + b) - log_beta(a, b)
                 for v in vectors)
        key = (round(ll, 9), -kappa)
        if best is None or key > best[0]:
            best = (key, kappa)
    return best[1]


def _jeffreys_centre(counts, support):
    """The posterior mean of ``counts`` under Jeffreys' prior (half a pseudo-count on each
    category of ``support``; 0 elsewhere)."""
    mass = [c + 0.5 if u else 0.0 for c, u in zip(counts, support, strict=True)]
    total = sum(mass)
    return [m / total for m in mass]


def _no_conclusive_category(rules, raw, noisy, perception=None):
    """A report category (reported true, reported false, unreported) that one truth value's
    rule gives probability 0 while its sibling rule (same perception, the other truth value)
    gives it some mass makes a single reading conclusive: an infinite likelihood ratio.
    From a finite sample that is not warranted (seven hits in seven sightings happen in half
    of the samples of a perceiver that misses one time in ten, and a miss the model calls
    impossible makes one empty glance prove the block absent).

    Such a rule gets the posterior mean of its own readings under a Dirichlet prior centred
    on the **pooled perception** of its predicate: ``perception[name]`` lists the count
    vectors ``[reported true, reported false, unreported]`` of the *verified* readings of
    every passive pattern of the predicate with the same truth value and condition value;
    the centre is their sum under Jeffreys' prior (on the categories either sibling shows),
    so it is never at the 0/1 boundary. The prior's strength is chosen by empirical Bayes
    (:func:`_shared_rate_strength`, for each conclusive category; the smallest): a strong
    prior where the patterns agree on a rate (six patterns with one false sighting in ten:
    1024 readings), the weakest (1 reading) where they disagree or all show 0, which cannot
    tell strengths apart (a block not in an open drawer, reported absent once, then lands
    near the false-report rate 0.5 / (N + 1) of the N readings pooled, not at 0.25), and 0
    where even that fits worse than a rate per pattern. With strength 0, or where no other
    pattern has readings in the side's categories, the rule gets Jeffreys' prior on its own
    readings (half a pseudo-count per category). A category the side never shows keeps at
    least the smaller of the pooled centre and the side's own Jeffreys rate: with all-zero
    patterns the weakest prior would put the side far below the pool (nine hits in nine,
    pooled with 38 more, would give a miss 0.001 and one empty glance would prove a block
    absent). Either way no category is conclusive, and a large side keeps close to its own
    frequencies.
    Categories neither sibling shows stay at 0 (no evidence that they happen), and a reading
    that is uninformative because both siblings give the same distribution is left alone.
    Only passive and initial rules of a predicate that the data show misread somewhere
    (``noisy``) are revised: there the perceiver is known to err, so a perfect record in one
    context is a small sample's luck; an active look, or a passive reading of a never-misread
    fact, keeps its frequencies (with two to four looks per context, smoothing would call a
    reliable look unreliable). Returns the rules, the revised names and, per rule with
    readings of its own, the prior it got."""
    perception = perception or {}
    by_name = {r.name: r for r in rules}
    out, revised, priors = [], [], {}
    for r in rules:
        counts = raw.get(r.name, ([], None))[0]
        stem, _, side = r.name.rpartition("_")
        sibling = by_name.get(f"{stem}_{'false' if side == 'true' else 'true'}")
        if counts:
            priors[r.name] = {"readings": list(counts), "prior": "group pooling"}
        if (not counts or sibling is None or side not in ("true", "false")
                or r.kind == "active" or r.predicate not in noisy):
            out.append(r)
            continue
        own, other = _probabilities(r), _probabilities(sibling)
        support = [a > 0 or b > 0 for a, b in zip(own, other, strict=True)]
        conclusive = [i for i, (a, b) in enumerate(zip(own, other, strict=True)) if a <= 0.0 < b]
        if not conclusive:
            out.append(r)
            continue
        # the pooled perception: every pattern's readings (the side's own among them); it
        # says more than the side only where some other pattern has readings
        vectors = list(perception.get(r.name) or [])
        others = list(vectors)
        if list(counts) in others:
            others.remove(list(counts))
        pooled = [sum(col) for col in zip(*vectors, strict=True)] if vectors else [0, 0, 0]
        kappa = 0.0
        informative = any(sum(c for c, u in zip(v, support, strict=True) if u) for v in others)
        if informative:
            centre = _jeffreys_centre(pooled, support)
            kappa = min(_shared_rate_strength(vectors, i, centre[i]) for i in conclusive)
        if kappa > 0:
            mass = [c + kappa * m for c, m in zip(counts, centre, strict=True)]
            # a side is never surer of a category it never shows than both the pool it
            # is part of and its own readings: the category keeps at least the smaller of
            # the pooled rate and the side's Jeffreys rate (a perfect record in 9 verified
            # sightings, pooled with 38 more, must not call a miss one in a thousand)
            total = sum(mass)
            own_j = _jeffreys_centre(counts, support)
            floor = {i: min(centre[i], own_j[i]) for i in conclusive}
            floor = {i: f for i, f in floor.items() if mass[i] / total < f}
            if floor:
                rest = sum(m for i, m in enumerate(mass) if i not in floor)
                left = 1.0 - sum(floor.values())
                mass = [floor[i] if i in floor else m * left / rest
                        for i, m in enumerate(mass)]
            prior = {"prior": "pooled perception", "pooled_readings": pooled,
                     "patterns": len(vectors), "centre": [round(m, 6) for m in centre],
                     "strength": kappa}
        else:
            mass = [c + 0.5 if u else 0.0 for c, u in zip(counts, support, strict=True)]
            prior = {"prior": "Jeffreys", "pooled_readings": pooled, "patterns": len(vectors),
                     "why": "the patterns do not share the rate" if informative else
                     "no other pattern of the predicate has readings in these categories"}
        p_pos, _, p_none = rounded_probabilities(mass)
        result = [p_pos, round(1.0 - p_pos - p_none, 6), p_none]
        priors[r.name] = {"readings": list(counts), **prior, "posterior_mean": result}
        revised.append(f"{r.name}: {counts} -> {prior['prior']} posterior mean {result}"
                       + (f" (strength {kappa:g})" if kappa else ""))
        out.append(r.model_copy(update={"p_positive": p_pos, "p_unreported": p_none}))
    return out, revised, priors


def _replay_readings(rules, raw):
    """Every reading a rule was estimated from, replayed against the rule: a reading the
    rule gives likelihood 0 (a category its final probabilities drop) is repaired by
    Jeffreys smoothing of that rule (half a pseudo-count per category), and the repair is
    listed. Returns the rules and the replay figures."""
    checked = zero = 0
    repaired = []
    out = []
    for r in rules:
        counts = raw.get(r.name, ([], None))[0]
        if not counts:
            out.append(r)
            continue
        probs = [r.p_positive, round(1.0 - r.p_positive - r.p_unreported, 6), r.p_unreported]
        checked += sum(counts)
        bad = sum(c for c, q in zip(counts, probs, strict=True) if c and q <= 0.0)
        if bad:
            zero += bad
            p_pos, _, p_none = rounded_probabilities([c + 0.5 for c in counts])
            if not counts[2]:
                p_pos, _ = rounded_probabilities([counts[0] + 0.5, counts[1] + 0.5])
                p_none = 0.0
            r = r.model_copy(update={"p_positive": p_pos, "p_unreported": p_none})
            repaired.append(f"{r.name}: {bad} reading(s) had likelihood 0; Jeffreys-smoothed")
        out.append(r)
    return out, {"readings": checked, "zero_likelihood": zero, "repaired": repaired}
