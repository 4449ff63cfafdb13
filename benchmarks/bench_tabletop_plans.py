"""Mean optimal plan length of the tabletop tasks under perfect execution, against the paper.

Two measures, both over every initial scene of a task's randomization (block drawers x cup
swap), neither counting the final report action (add 1 to count it):

* full observability: breadth-first search over world states, the true scene known;
* hidden blocks: the blocks' drawers are unknown until a drawer is opened, and the agent must
  know the goal holds before it stops -- the expected length of the optimal contingent plan
  (value iteration over belief states), which is what an agent with perfect skills and
  perfect perception can achieve.

The paper reports 7.6 (task 4) and 8.7 (task 5) actions "under perfect execution" over its
10 real trials. Run: python benchmarks/bench_tabletop_plans.py
"""

from __future__ import annotations

import time

import numpy as np

from popddl.tabletop.tasks import (
    TASKS,
    expected_plan_length_hidden,
    initial_states,
    optimal_plan_length,
)

PAPER = {"cups_then_blocks": 7.6, "box_cups_blocks": 8.7}


def main() -> None:
    print(f"{'task':<18} {'scenes':>6} {'full obs':>9} {'hidden':>7} {'+report':>8} {'paper':>6} "
          f"{'seconds':>8}")
    for task in TASKS.values():
        started = time.perf_counter()
        scenes = initial_states(task)
        full = float(np.mean([optimal_plan_length(task, s) for s in scenes]))
        hidden = expected_plan_length_hidden(task)
        elapsed = time.perf_counter() - started
        paper = PAPER.get(task.id)
        print(f"{task.id:<18} {len(scenes):>6} {full:>9.2f} {hidden:>7.2f} {hidden + 1:>8.2f} "
              f"{paper if paper is not None else '-':>6} {elapsed:>8.2f}")
    print("full obs / hidden: skills without the report; +report: hidden plus the report action.")
    print("(figures from a shared, loaded machine; times are indicative only)")


if __name__ == "__main__":
    main()
