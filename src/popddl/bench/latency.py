"""The bench's default work budget and the planning latency it charges for work done.

**Default budget** (``--budget trials:auto``): a fixed number of search trials per decision
(DESPOT trials; UCT simulations for UniDomain*), per method and task, sized so that on an
idle 2-core machine a decision takes about the 0.15 s the bench used to give its search.
The numbers were measured with ``python benchmarks/calibrate_budget.py`` (the median trials a
0.15 s wall budget allowed, rounded); they are constants, so a seed gives the same episodes
on any machine, under any load, with any number of workers.

**Charged latency.** The reward charges 1 per second of planning, as the paper does, but
seconds that follow from the work, not from the clock: per decision,
``DECISION_SECONDS[method][task] + trials * TRIAL_SECONDS[method][task]`` (calibrated on the same idle
machine), plus ``VLM_CALL_SECONDS`` per consultation of the observation module. The
measured wall time is reported beside it (``planning_time_per_step``), never mixed in.
"""

from __future__ import annotations

# Filled from benchmarks/calibrate_budget.py (see the module doc); keyed by method, then task.
AUTO_TRIALS: dict[str, dict[str, int]] = {}
DECISION_SECONDS: dict[str, dict[str, float]] = {}
TRIAL_SECONDS: dict[str, dict[str, float]] = {}
FALLBACK_TRIALS = 2  # a method or task the calibration did not see
FALLBACK_TRIAL_SECONDS = 0.05
# The simulated VLM answers in microseconds and the looking skills' durations already pay
# for the robot's time spent looking, so a consultation costs nothing extra by default.
VLM_CALL_SECONDS = 0.0


def auto_trials(method: str, task_id: str, profile: str = "default") -> int:
    """The calibrated trials per decision: measured for the default profile's 0.15 s; for
    the paper's 2.0 s, the trials the cost model says fit in 2.0 s."""
    if profile == "paper":
        per_trial = TRIAL_SECONDS.get(method, {}).get(task_id, FALLBACK_TRIAL_SECONDS)
        fixed = DECISION_SECONDS.get(method, {}).get(task_id, 0.0)
        n = (PAPER_SECONDS - fixed) / max(per_trial, 1e-6)
        return max(1, int(float(f"{n:.2g}")))
    return AUTO_TRIALS.get(method, {}).get(task_id, FALLBACK_TRIALS)


PAPER_SECONDS = 2.0


def work_latency(method: str, task_id: str, trials: int, consulted: bool, settings: dict) -> float:
    """Seconds charged for one decision of ``method`` on ``task_id`` that ran ``trials``
    trials (and, when ``consulted``, one observation call). ``settings`` may override the
    constants (``trial_seconds``, ``decision_seconds``, ``vlm_call_seconds``)."""
    per_trial = settings.get(
        "trial_seconds", TRIAL_SECONDS.get(method, {}).get(task_id, FALLBACK_TRIAL_SECONDS)
    )
    fixed = settings.get("decision_seconds", DECISION_SECONDS.get(method, {}).get(task_id, 0.0))
    vlm = settings.get("vlm_call_seconds", VLM_CALL_SECONDS)
    return float(fixed + trials * per_trial + (vlm if consulted else 0.0))


def cost_model() -> dict:
    """The constants, for results.json."""
    return {
        "auto_trials": AUTO_TRIALS,
        "decision_seconds": DECISION_SECONDS,
        "trial_seconds": TRIAL_SECONDS,
        "vlm_call_seconds": VLM_CALL_SECONDS,
    }
