"""Plan and act with feedback from a robot (``popddl execute``), logged for replay.

Each step: the planner proposes an action; the operator or a script reports success and
the observed literals; the belief is updated and shown; one JSON line is logged with the
action, the feedback, the belief summary and the planning time. The log is rewritten
atomically after every step, so an interrupted run leaves a complete log of the steps done.

How feedback enters the belief (docs/cli.md and docs/execution.md): :func:`label_action`
labels each mode of the ground action on the belief's states. The most probable mode that
changes something defines the asked-about facts; a mode leaving them unchanged is a failure
mode (the learner's empty branch, a spill), the others success modes; an action no mode of
which changes anything is a sensing action and one whose successors all end the task is the
final report (neither is asked whether it succeeded). A reported success or failure keeps
only the modes of that kind (:func:`condition_on_modes`); a failure of an action without a
failure mode is a contradiction, reported, and the state is kept. Observed literals are a
partial observation (:func:`reported_likelihood`); a report of zero likelihood is named
(:func:`contradictions`) and recovered from by replaying the executed actions from the
initial belief without their observations. A model may give its own labels with
``success_outcomes(a)`` (the modes that count as success).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from popddl.execution.feedback import Answer, FeedbackExhausted, ask_until_valid
from popddl.problems.scene import fact_key, parse_fact
from popddl.util.io import atomic_write_text


def _canonical(name: str) -> str:
    try:
        return fact_key(*parse_fact(name))
    except ValueError:
        return name


def observable_names(model) -> set[str] | None:
    hook = getattr(model, "observable_names", None)
    if hook is None:
        return None
    names = hook() if callable(hook) else hook
    return {_canonical(n) for n in names}


@dataclass
class ExecuteLog:
    path: Path | None
    records: list[dict] = field(default_factory=list)

    def add(self, record: dict) -> None:
        self.records.append(record)
        if self.path is not None:
            atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in self.records))


def outcome_labels(model, action: int, states: np.ndarray) -> list[str] | None:
    """``"effect"`` / ``"no effect"`` per mode of ``action``, judged on ``states`` (the
    belief's, where the action applies): a mode has an effect if it changes one of them;
    a mode of probability 0 in all of them is ``"impossible"``. None when the model cannot enumerate its modes or the action applies in none of them."""
    successors = getattr(model, "successors", None)
    if successors is None or len(states) == 0:
        return None
    ok = model.applicable(states)[:, action]
    if not ok.any():
        return None
    s = states[ok]
    nxt, probs, _ = successors(s, action)
    changed = np.any(nxt != s[:, None, :], axis=2) & (probs > 0)
    possible = (probs > 0).any(axis=0)
    return [
        ("effect" if changed[:, k].any() else "no effect") if possible[k] else "impossible"
        for k in range(nxt.shape[1])
    ]


@dataclass(frozen=True)
class ActionLabels:
    """What the modes of one ground action mean, judged on the belief's states.

    ``kind``: ``"sensing"`` (no mode changes any believed state: a look), ``"final"`` (every
    successor ends the task: the completion report), ``"act"`` (a skill that may fail) or
    ``"unknown"`` (the model cannot enumerate modes, or the action applies in no believed
    state). ``success`` / ``failure``: the mode indices of each kind. A failure mode is one
    whose effects leave the *asked-about facts* (the atoms the action's most probable
    changing mode changes) as they were: the learner's empty ``(and)`` branch, a branch that
    only pays a cost, or one that changes something else. ``target``: those atoms.
    """

    kind: str
    success: tuple[int, ...] = ()
    failure: tuple[int, ...] = ()
    target: tuple[str, ...] = ()
    labels: tuple[str, ...] = ()


def label_action(model, action: int, states: np.ndarray) -> ActionLabels:
    hook = getattr(model, "success_outcomes", None)
    if hook is not None:
        modes = tuple(int(k) for k in hook(action))
        count = int(getattr(model, "num_outcomes", lambda a: 0)(action))
        others = tuple(k for k in range(count) if k not in modes)
        return ActionLabels("act", modes, others, (),
                            tuple("success" if k in modes else "failure" for k in range(count)))
    successors = getattr(model, "successors", None)
    if successors is None or len(states) == 0:
        return ActionLabels("unknown")
    ok = model.applicable(states)[:, action]
    if not ok.any():
        return ActionLabels("unknown")
    s = states[ok]
    nxt, probs, _ = successors(s, action)
    possible = (probs > 0).any(axis=0)
    diff = (nxt ^ s[:, None, :]) & np.where((probs > 0)[:, :, None], ~np.uint64(0), np.uint64(0))
    changes = diff.any(axis=(0, 2))  # per mode: changes some believed state
    if not (changes & possible).any():
        return ActionLabels("sensing", labels=tuple("no effect" if p else "impossible"
                                                    for p in possible))
    if bool(np.all(model.is_terminal(nxt[probs > 0]))):
        return ActionLabels("final", tuple(int(k) for k in np.flatnonzero(possible)), (),
                            labels=tuple("success" if p else "impossible" for p in possible))
    mean = probs.mean(axis=0)
    primary = max((k for k in range(len(mean)) if possible[k] and changes[k]),
                  key=lambda k: mean[k])
    target_mask = np.bitwise_or.reduce(diff[:, primary, :], axis=0)
    touched = (diff & target_mask[None, None, :]).any(axis=(0, 2))
    labels = tuple(("success" if touched[k] else "failure") if possible[k] else "impossible"
                   for k in range(len(mean)))
    names = getattr(model, "atom_names", None)
    target = ()
    if names is not None:
        target = tuple(n for i, n in enumerate(names)
                       if (int(target_mask[i >> 6]) >> (i & 63)) & 1)
    return ActionLabels("act", tuple(k for k, lab in enumerate(labels) if lab == "success"),
                        tuple(k for k, lab in enumerate(labels) if lab == "failure"),
                        target, labels)


def _distribution(belief):
    from popddl.belief.display import distribution

    return distribution(belief)


def _rebuild(belief, states, weights, rng):
    """A belief of ``belief``'s kind over ``states`` with ``weights`` (particles are
    resampled back to their number)."""
    from popddl.belief import ExactBelief, ParticleBelief

    w = weights / weights.sum()
    if isinstance(belief, ParticleBelief):
        return ParticleBelief(states, w).resample(rng, len(belief))
    if isinstance(belief, ExactBelief):
        return ExactBelief(states, w)
    return type(belief)(states, w)


def condition_on_modes(model, belief, action: int, modes, success: bool | None, rng):
    """``Σ_s T(s'|s,a) b(s)`` through the modes in ``modes`` only (``None``: all modes).

    A reported success also says the action applied; after a reported failure a state where
    it does not apply stays as it was. Returns None when no state is left (zero likelihood).
    """
    from popddl.belief.common import merge_duplicates

    states, w = _distribution(belief)
    nxt, probs, _ = model.successors(states, action)
    ok = model.applicable(states)[:, action]
    weight = probs * w[:, None]
    if modes is not None:
        keep = np.zeros_like(weight, dtype=bool)
        keep[:, list(modes)] = True
        keep &= ok[:, None]
        if not success:
            keep[~ok, 0] = True  # inapplicable: the state is unchanged (mode column 0)
        weight = np.where(keep, weight, 0.0)
    flat = nxt.reshape(-1, nxt.shape[-1])
    fw = weight.reshape(-1)
    pos = fw > 0
    if not pos.any():
        return None
    merged, mw = merge_duplicates(flat[pos], fw[pos])
    return _rebuild(belief, merged, mw, rng)


def contradictions(model, belief, literals) -> list[str]:
    """Observed literals the belief rules out: ``obs_p(x)`` seen true while ``(p x)`` has
    probability 0 (or seen false while it has probability 1)."""
    from popddl.belief.display import marginals

    probs = marginals(belief, model)
    out = []
    for positive, key in literals:
        try:
            pred, args = parse_fact(key)
        except ValueError:
            continue
        base = pred[4:] if pred.startswith("obs_") else pred
        atom = "(" + " ".join((base, *args)) + ")"
        if atom not in probs:
            continue
        p = probs[atom]
        if (positive and p <= 1e-12) or (not positive and p >= 1 - 1e-12):
            seen = key if positive else f"not {key}"
            out.append(f"{seen} was seen but the belief gives {atom} probability {p:.2f}")
    return out


def reported_likelihood(model, states, action: int, literals, wanted=None) -> np.ndarray | None:
    """``P(the operator sees these literals | s', a)``: the model's observation distribution
    summed over every observation that gives each reported literal its reported value. The
    operator types what they saw, usually not every observable the model would report; the
    ones left out are unknown, not false. None when the model cannot list its observations."""
    dist = getattr(model, "observation_distribution", None)
    assign = getattr(model, "observation_assignment", None)
    if dist is None or assign is None:
        return None
    from popddl.execution.agent import pddl_name

    wanted_lits = {}
    for positive, key in literals_of(literals):
        name = pddl_name(key)
        if wanted is None or name in wanted:
            wanted_lits[name] = positive
    out = np.zeros(len(states))
    cache: dict[int, bool] = {}
    for i, row in enumerate(states):
        ids, probs = dist(row, action)
        total = 0.0
        for o, p in zip(ids.tolist(), probs.tolist(), strict=True):
            hit = cache.get(o)
            if hit is None:
                got = assign(int(o))
                hit = cache[o] = all(got.get(n) == v for n, v in wanted_lits.items())
            if hit:
                total += p
        out[i] = total
    return out


def _likelihood(agent, model, states, action, observation, literals):
    lik = reported_likelihood(model, states, action, literals, getattr(agent, "_names", None))
    return model.observation_likelihood(states, action, observation) if lik is None else lik


def _observe(agent, model, action, literals, step, history, rng):
    """Reweight by the observation. On zero likelihood, name the contradiction and recover
    as :mod:`popddl.belief` does, from the initial belief: here pushed through every action
    executed so far with the operator's success reports (``history``, this step included)
    but none of the earlier observations, one of which the new one contradicts; then
    restricted to what was seen. If even that cannot explain it, the observation is ignored.
    Returns ``(consulted, observation id or None, warnings)``."""
    states = getattr(agent.belief, "states", None)
    hook = getattr(model, "action_observes", None)
    if hook is not None:
        ok, agent._names = bool(hook(action)), None
    else:
        ok, agent._names = agent.reportable(action, states)
    if not ok:
        return False, None, []
    agent.observation_calls += 1
    notes = []
    wanted = getattr(agent, "_names", None)
    if wanted is not None:
        from popddl.execution.agent import pddl_name

        dropped = [t for t, (_pos, key) in zip(literals, literals_of(literals), strict=True)
                   if pddl_name(key) not in wanted]
        if dropped:
            notes.append(f"{step}: the model cannot observe {', '.join(dropped)} after this "
                         "action in the believed states (e.g. inside a closed drawer): logged, "
                         "not used")
    observation = agent.encode(literals)
    states, w = _distribution(agent.belief)
    lik = _likelihood(agent, model, states, action, observation, literals)
    if (w * lik).sum() > 0:
        agent.belief = _rebuild(agent.belief, states, w * lik, rng)
        return True, observation, notes
    named = contradictions(model, agent.belief, literals_of(literals)) or [
        f"observation {model.observation_name(observation)} has zero likelihood under the belief"]
    why = "; ".join(named)
    recovered = _replay(model, agent.belief, history, rng)
    ps, pw = _distribution(recovered)
    plik = _likelihood(agent, model, ps, action, observation, literals)
    if (pw * plik).sum() > 0:
        agent.belief = _rebuild(agent.belief, ps, pw * plik, rng)
        return True, observation, [*notes,
            f"{step}: contradiction: {why}; restarted from the initial belief pushed through "
            f"the {len(history)} action(s) so far (without their observations) and "
            "restricted to what was seen"]
    return True, observation, [*notes,
        f"{step}: contradiction: {why}; no state reachable from the initial belief explains "
        "it either, so the observation is ignored (kept the predicted belief)"]


def literals_of(texts) -> list[tuple[bool, str]]:
    from popddl.execution.feedback import parse_literal

    return [parse_literal(t) for t in texts]


def _replay(model, belief, history, rng, reports: bool = True):
    """The initial belief pushed through ``history`` ((action, modes, success) per step),
    observations left out and, with ``reports=False``, the success reports too."""
    out = _initial_like(model, belief, rng)
    for a, modes, success in history:
        out = ((condition_on_modes(model, out, a, modes, success, rng) if reports else None)
               or condition_on_modes(model, out, a, None, None, rng))
    return out


def _initial_like(model, belief, rng):
    from popddl.belief import ExactBelief, ParticleBelief

    if isinstance(belief, ParticleBelief):
        return ParticleBelief.initial(model, len(belief), rng)
    return ExactBelief.initial(model)


def execute(
    model,
    belief,
    planner,
    source,
    rng: np.random.Generator,
    *,
    max_steps: int = 30,
    log_path: str | Path | None = None,
    say: Callable[[str], None] = print,
    latency_cost: float = 1.0,
    show_states: int = 0,
) -> ExecuteLog:
    """The operator's loop: same belief semantics as :func:`popddl.execution.run_episode`,
    plus the operator's answers as evidence (see the module docstring)."""
    from popddl.belief.display import changed, describe, marginals
    from popddl.execution.agent import Agent
    from popddl.execution.feedback import Questions

    agent = Agent(model, belief, planner, rng)
    observables = observable_names(model)
    log = ExecuteLog(Path(log_path) if log_path else None)
    history: list[tuple[int, tuple[int, ...] | None, bool | None]] = []
    say("  belief: " + describe(agent.belief, model, top=show_states))
    for t in range(1, max_steps + 1):
        action, elapsed = agent.plan()
        name = model.action_name(action)
        step = f"step {t}"
        say(f"step {t}: proposed action {name}  (planned in {elapsed:.3f} s)")
        states, _w = _distribution(agent.belief)
        labels = label_action(model, action, states)
        rules = getattr(model, "rules_for", None)
        asks_obs = bool(rules(action)) if rules is not None else True
        questions = Questions(success=labels.kind in ("act", "unknown"),
                              observations=asks_obs, observables=observables)
        try:
            answer: Answer = ask_until_valid(source, name, observables, say, questions)
        except FeedbackExhausted:
            say("no more feedback: stopping")
            break
        if not questions.observations and answer.observations:
            say("  the model has no observation rule for this action: the literals are "
                "logged, not used")
        literals = [k if pos else f"not {k}" for pos, k in answer.observations]
        before = marginals(agent.belief, model)
        notes: list[str] = []
        success = answer.success if questions.success else None
        modes = None
        label = None
        if success is not None and labels.kind == "act":
            modes = labels.success if success else labels.failure
            label = "success" if success else "failure"
        elif labels.kind in ("sensing", "final"):
            label = "no effect" if labels.kind == "sensing" else "final"
        new = None
        if modes is not None and not modes:
            what = "success" if success else "failure"
            if success:
                notes.append(f"{step}: the operator reported success but {name} has no mode "
                             "that changes what it is for in the believed states; the flag "
                             "is logged, not used")
            else:
                notes.append(f"{step}: contradiction: the operator reported failure but the "
                             f"model has no failure mode for {name} (it always changes "
                             f"{' '.join(labels.target) or 'the state'}); taken as no effect: "
                             "the believed state is kept as it was")
                new = agent.belief
            label = f"{what} (no such mode)"
        if labels.kind == "unknown" and success and hasattr(model, "successors"):
            for reports, without in ((True, "their observations"),
                                     (False, "their observations and success reports")):
                replayed = _replay(model, agent.belief, history, rng, reports)
                again = label_action(model, action, _distribution(replayed)[0])
                if again.kind == "act" and again.success:
                    modes, label = again.success, "success"
                    new = condition_on_modes(model, replayed, action, modes, True, rng)
                    notes.append(
                        f"{step}: contradiction: the operator reported success but {name} "
                        "applies in no believed state (a precondition fails); restarted from "
                        f"the initial belief pushed through the {len(history)} action(s) so "
                        f"far (without {without}), restricted to states where it applies "
                        "and succeeds")
                    break
            else:
                notes.append(
                    f"{step}: the operator reported success but {name} applies in no state "
                    "reachable from the initial belief: the report is logged, not used")
        if new is None:
            new = condition_on_modes(model, agent.belief, action,
                                     modes if modes else None, success, rng) \
                if hasattr(model, "successors") else None
        if new is None and modes:
            notes.append(f"{step}: the reported {label} has zero likelihood under the belief; "
                         "the flag is ignored")
            new = condition_on_modes(model, agent.belief, action, None, None, rng)
        predicted = None
        if modes is not None and hasattr(model, "successors"):
            predicted = condition_on_modes(model, agent.belief, action, None, None, rng)
        if new is not None:
            agent.belief = new
        else:  # a model without enumerable modes: the agent's own update
            from popddl.execution.environment import StepFeedback

            agent.update(action, StepFeedback(success=success), None, step)
        consulted, observation, warned = (False, None, [])
        if not (modes is not None and not modes and not success):  # a kept state: no step
            history.append((action, modes if modes else None, success if modes else None))
        if questions.observations and literals:  # nothing reported: no evidence
            consulted, observation, warned = _observe(
                agent, model, action, literals, step, history, rng)
            if literals and not consulted:
                say("  the model has no observation rule for this action here: the literals "
                    "are logged, not used")
        notes.extend(warned)
        for w in notes:
            say(f"  warning: {w}")
        after = marginals(agent.belief, model)
        moved = changed(before, after, eps=0.02)
        if moved:
            say("  changed: " + ", ".join(f"P{a} {p:.2f} -> {q:.2f}" for a, p, q in moved[:12])
                + (f" (+{len(moved) - 12} more)" if len(moved) > 12 else ""))
        if predicted is not None:
            told = changed(marginals(predicted, model), after, eps=0.02)
            if told:
                say("  without the answers the model would predict: "
                    + ", ".join(f"P{a}={p:.2f}" for a, p, _q in told[:6])
                    + (f" (+{len(told) - 6} more)" if len(told) > 6 else ""))
        say("  belief: " + describe(agent.belief, model, top=show_states))
        summary = agent.describe()
        log.add(
            {
                "step": t,
                "action": name,
                "action_id": action,
                "planning_time": elapsed,
                "latency_charge": -latency_cost * elapsed,
                "feedback": {
                    "success": answer.success,
                    "observations": literals,
                    "source": answer.source,
                },
                "asked": {"success": questions.success, "observations": questions.observations},
                "observation": None if observation is None else model.observation_name(observation),
                "action_kind": labels.kind,
                "outcome_modes": None if modes is None else list(modes),
                "outcome_label": label,
                "success_evidence": bool(modes),
                "warnings": notes,
                "belief": summary,
                "uncertain": {a: p for a, p in after.items() if 1e-9 < p < 1 - 1e-9},
            }
        )
        states = getattr(agent.belief, "states", None)
        if states is not None and bool(np.all(model.is_terminal(states))):
            say("the belief says the task is over (goal reached or completion reported)")
            break
    return log
