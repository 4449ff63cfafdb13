"""Support and uncertainty of a learned model, for ``report.json`` and ``popddl learn``.

Per operator: the steps it rests on (attempts, successes, failures), the number of successful
pre-states behind its precondition, each mode's count, posterior probability and 90%
credible interval, and the parts the data leave uncertain. Per observation rule: its
samples, Z(obs+) with a 90% interval, and whether it is uncertain. The thresholds below say
what "uncertain" means; they only label the report, they change nothing in the model.
"""

from __future__ import annotations

from popddl.learn.evidence import JEFFREYS, beta_interval

FEW_STEPS = 5  # an operator or rule with fewer steps or samples is flagged
FEW_PRE_STATES = 3  # a precondition resting on fewer successful steps is flagged
WIDE = 0.3  # a 90% credible interval wider than this is flagged


def _fmt(lit) -> str:
    return ("" if lit.value else "not ") + f"{lit.predicate}({','.join(lit.args)})"


def operator_support(op, prior: dict | None) -> dict:
    a, b = (prior["a"], prior["b"]) if prior else JEFFREYS
    n = sum(m.count for m in op.modes)
    fails = sum(m.count for m in op.modes if not m.success)
    succ = n - fails
    n_fail_modes = sum(not m.success for m in op.modes) or 1
    n_succ_modes = sum(m.success for m in op.modes) or 1
    modes = []
    uncertain = []
    strength = prior.get("expected_strength") if prior else None
    for m in op.modes:
        if strength is not None and 0.0 < m.probability < 1.0:
            # the prior is averaged over its grid: the interval is that of the Beta with the
            # mode's posterior mean and n + the expected prior strength observations (a
            # moment-style summary of the averaged posterior, which has no closed form)
            k = n + strength
            lo, hi = beta_interval(m.probability * k, (1.0 - m.probability) * k)
            lo, hi = min(lo, m.probability), max(hi, m.probability)
        else:
            # each mode as a Beta posterior: its count against the others, with the prior's
            # pseudo-counts shared evenly by the modes of its kind (success or failure)
            pa = (b / n_succ_modes) if m.success else (a / n_fail_modes)
            lo, hi = beta_interval(m.count + pa, n - m.count + (a + b - pa))
        modes.append({"label": m.label, "count": m.count, "probability": m.probability,
                      "interval90": [lo, hi]})
        if hi - lo > WIDE:
            uncertain.append(f"{m.label}: 90% interval [{lo:.2f}, {hi:.2f}] from {m.count} of "
                             f"{n} steps")
    if n < FEW_STEPS:
        uncertain.append(f"only {n} step(s) with scene data")
    support = succ if succ else n
    if op.precondition and support < FEW_PRE_STATES:
        uncertain.append(f"precondition rests on {support} pre-state(s)")
    for c in op.constraints:
        if c.support < FEW_PRE_STATES:
            uncertain.append(
                f"constraint forall ?v - {c.var_type}: not {c.predicate}(?v,{c.param}) rests on "
                f"{c.support} ordering example(s), never on a counterexample")
    return {
        "name": op.name,
        "kind": op.kind,
        "steps": n,
        "successes": succ,
        "failures": fails,
        "precondition": [_fmt(x) for x in op.precondition],
        "precondition_support": support,
        "constraints": [
            {"constraint": f"forall ?v - {c.var_type}: not {c.predicate}(?v,{c.param})",
             "support": c.support} for c in op.constraints],
        "modes": modes,
        "uncertain": uncertain,
    }


def rule_support(rule) -> dict:
    n = rule.samples
    pos = round(rule.p_positive * n)
    lo, hi = beta_interval(pos + 0.5, n - pos + 0.5)
    uncertain = []
    if n == 0:
        # a look's side that the demonstrations never showed, borrowed from the passive
        # readings (report.json observation_conditions.borrowed); the interval is that of
        # no evidence of its own
        uncertain.append("no sample of its own: likelihoods borrowed from the passive "
                         "readings of the same fact")
    elif n < FEW_STEPS:
        uncertain.append(f"only {n} sample(s)")
    if hi - lo > WIDE:
        uncertain.append(f"Z(obs+) 90% interval [{lo:.2f}, {hi:.2f}]")
    cond = [_fmt(x) for x in rule.condition]
    return {
        "name": rule.name,
        "kind": rule.kind,
        "operator": rule.operator or "init",
        "predicate": rule.predicate,
        "truth": rule.truth,
        "condition": cond,
        "samples": n,
        "p_positive": rule.p_positive,
        "p_unreported": rule.p_unreported,
        "interval90": [lo, hi],
        "uncertain": uncertain,
    }


def support_report(operators, prior: dict | None, observation) -> dict:
    ops = [operator_support(o, prior) for o in operators]
    rules = [rule_support(r) for r in observation.rules] if observation is not None else []
    missing = list(observation.skipped) if observation is not None else []
    return {
        "thresholds": {"few_steps": FEW_STEPS, "few_pre_states": FEW_PRE_STATES,
                       "wide_interval": WIDE},
        "prior": prior or {},
        "operators": ops,
        "observation_rules": rules,
        "rules_not_learned": missing,
        "uncertain_count": sum(len(o["uncertain"]) for o in ops)
        + sum(len(r["uncertain"]) for r in rules),
    }
