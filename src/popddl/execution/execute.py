"""Plan and act with feedback from a robot (``popddl execute``), logged for replay.

Each step: the planner proposes an action; the operator or a script reports success and
the observed literals; the belief is updated and shown; one JSON line is logged with the
action, the feedback, the belief summary and the planning time. The log is rewritten
atomically after every step, so an interrupted run leaves a complete log of the steps done.

How feedback enters the belief (documented in docs/execution.md): the observed literals
become the model's observation (``encode_observation``) when the model has observation
rules for the action. ``success`` is read as *the skill changed the world* and selects the
realized effect mode through :func:`outcome_labels`: each mode of the ground action is
labelled ``"effect"`` if it changes some state the belief holds (where the action
applies) and ``"no effect"`` otherwise. A reported failure selects a no-effect mode (they
all leave every believed state unchanged, so which one does not matter); a reported
success selects the effect mode when there is exactly one. Otherwise (several effect
modes, such as a grasp that may succeed or spill, or no mode of the reported kind) the flag
is logged with ``"success_evidence": false`` and the belief is not conditioned on it. A
model may override the labels with ``success_outcomes(a)`` (the modes that count as
success).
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


def _outcome_for(model, action: int, success: bool, belief, rng) -> tuple[int | None, str | None]:
    """The realized mode a success flag implies, and its label (None: no evidence)."""
    hook = getattr(model, "success_outcomes", None)
    if hook is not None:
        modes = list(hook(action))
        if success:
            return (modes[0], "success") if len(modes) == 1 else (None, None)
        count = getattr(model, "num_outcomes", lambda a: 0)(action)
        others = [k for k in range(count) if k not in modes]
        return (others[0], "failure") if others else (None, None)
    states = belief.sample(256, rng) if hasattr(belief, "sample") else belief.states
    labels = outcome_labels(model, action, np.asarray(states))
    if labels is None:
        return None, None
    if "effect" not in labels:
        return None, "no effect"  # a sensing action: nothing for the flag to select
    wanted = "effect" if success else "no effect"
    modes = [k for k, label in enumerate(labels) if label == wanted]
    if success and len(modes) == 1:
        return modes[0], wanted
    if not success and modes:
        return modes[0], wanted
    return None, None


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
) -> ExecuteLog:
    """The operator's loop: same belief semantics as :func:`popddl.execution.run_episode`."""
    from popddl.execution.agent import Agent
    from popddl.execution.environment import StepFeedback

    agent = Agent(model, belief, planner, rng)
    observables = observable_names(model)
    log = ExecuteLog(Path(log_path) if log_path else None)
    for t in range(1, max_steps + 1):
        action, elapsed = agent.plan()
        name = model.action_name(action)
        say(f"step {t}: proposed action {name}  (planned in {elapsed:.3f} s)")
        try:
            answer: Answer = ask_until_valid(source, name, observables, say)
        except FeedbackExhausted:
            say("no more feedback: stopping")
            break
        literals = [k if pos else f"not {k}" for pos, k in answer.observations]
        outcome, label = _outcome_for(model, action, answer.success, agent.belief, rng)
        warned = len(agent.warnings)
        consulted, observation = agent.act_update(
            action,
            StepFeedback(success=answer.success, outcome=outcome),
            lambda lits=literals: lits,
            f"step {t}",
        )
        if outcome is None and label is None:
            say(
                f"  the model has no single {'effect' if answer.success else 'no-effect'} mode "
                "for this action here: the success flag is logged, not used"
            )
        if literals and not consulted:
            say(
                "  the model has no observation rule for this action: the literals are logged, not used"
            )
        for w in agent.warnings[warned:]:
            say(f"  warning: {w}")
        summary = agent.describe()
        say(f"  belief: {summary}")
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
                "observation": None if observation is None else model.observation_name(observation),
                "outcome": outcome,
                "outcome_label": label,
                "success_evidence": outcome is not None,
                "belief": summary,
            }
        )
        states = getattr(agent.belief, "states", None)
        if states is not None and bool(np.all(model.is_terminal(states))):
            say("the belief says the task is over (goal reached or completion reported)")
            break
    return log
