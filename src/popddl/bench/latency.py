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

# From ``python benchmarks/calibrate_budget.py --trials 4`` (seed 0, 4 episodes per method
# and task, budgets cpu:0.15, trials:1 and trials:3, CPU seconds; load average 9 at the
# start on the shared 2-core AMD EPYC machine: see docs/bench.md). Keyed by method, then task.
# fmt: off
AUTO_TRIALS: dict[str, dict[str, int]] = {
    "po-pddl": {"push_box": 35, "block_in_drawer": 3, "cup_with_water": 6, "cups_then_blocks": 4, "box_cups_blocks": 3},
    "oracle": {"push_box": 14, "block_in_drawer": 7, "cup_with_water": 18, "cups_then_blocks": 6, "box_cups_blocks": 7},
    "det-pddl": {"push_box": 820, "block_in_drawer": 990, "cup_with_water": 880, "cups_then_blocks": 800, "box_cups_blocks": 790},
    "open-pass": {"push_box": 35, "block_in_drawer": 38, "cup_with_water": 38, "cups_then_blocks": 6, "box_cups_blocks": 3},
    "no-active-obs": {"push_box": 37, "block_in_drawer": 8, "cup_with_water": 3, "cups_then_blocks": 5, "box_cups_blocks": 4},
}
DECISION_SECONDS: dict[str, dict[str, float]] = {
    "po-pddl": {"push_box": 0.0, "block_in_drawer": 0.0, "cup_with_water": 0.0, "cups_then_blocks": 0.0, "box_cups_blocks": 0.0},
    "oracle": {"push_box": 0.0, "block_in_drawer": 0.01, "cup_with_water": 0.0218, "cups_then_blocks": 0.0138, "box_cups_blocks": 0.0218},
    "det-pddl": {"push_box": 0.0391, "block_in_drawer": 0.0444, "cup_with_water": 0.0449, "cups_then_blocks": 0.0414, "box_cups_blocks": 0.0424},
    "open-pass": {"push_box": 0.0, "block_in_drawer": 0.0048, "cup_with_water": 0.006, "cups_then_blocks": 0.0, "box_cups_blocks": 0.0},
    "no-active-obs": {"push_box": 0.0, "block_in_drawer": 0.0, "cup_with_water": 0.0, "cups_then_blocks": 0.0, "box_cups_blocks": 0.0053},
}
TRIAL_SECONDS: dict[str, dict[str, float]] = {
    "po-pddl": {"push_box": 0.00429, "block_in_drawer": 0.0814, "cup_with_water": 0.0336, "cups_then_blocks": 0.0872, "box_cups_blocks": 0.0603},
    "oracle": {"push_box": 0.0104, "block_in_drawer": 0.0178, "cup_with_water": 0.00621, "cups_then_blocks": 0.0226, "box_cups_blocks": 0.0189},
    "det-pddl": {"push_box": 0.000176, "block_in_drawer": 0.000142, "cup_with_water": 0.000195, "cups_then_blocks": 0.000196, "box_cups_blocks": 0.000189},
    "open-pass": {"push_box": 0.00419, "block_in_drawer": 0.00376, "cup_with_water": 0.00369, "cups_then_blocks": 0.0342, "box_cups_blocks": 0.0673},
    "no-active-obs": {"push_box": 0.00405, "block_in_drawer": 0.0141, "cup_with_water": 0.0496, "cups_then_blocks": 0.0306, "box_cups_blocks": 0.034},
}
# fmt: on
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
