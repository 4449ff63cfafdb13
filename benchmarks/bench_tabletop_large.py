"""A large tabletop: the world's true domain with many objects, a cups_then_blocks-style
task, N trials of `popddl run`'s factored engine at a per-move budget.

    nice -n 5 python benchmarks/bench_tabletop_large.py [--drawers 3 --cups 8 --blocks 12]
        [--goal-blocks 2] [--trials 50] [--budget time:0.4] [--seed 0] [--max-steps 60]
        [--discount 0.99] [--scenarios 500] [--depth 50] [--rollout auto] [--json FILE]
        [--write DIR] [--verbose]

The model (written to ``--write DIR`` if given) is the world's true domain
(``popddl.tabletop.domain.reference_domain``) plus the report action that problem
generation adds (``popddl.problems.generate``): ``report_completion`` ends the episode
with +500 if the task's goal holds and -100 (a false report) if not. The scene, drawn from
``--seed``: D drawers, alternately on the left and on the right; one cup in front of the
first drawer, the other cups on the drawers' tops; every block hidden in one of the drawers
(a uniform ``oneof`` per block in the initial belief); each cup's liquid 1/2. The task:
the first ``--goal-blocks`` blocks in one drawer (any), every drawer closed, then report
(the bench's ``cups_then_blocks``: move the cup blocking a drawer, open, find and move the
blocks, close, report). Every other object is there for the planner to cope with: the
default scene has 3^12 * 2^8 ≈ 1.4e8 initial states and far more reachable ones.

Each trial is one `popddl run` episode (``popddl.solvers.simulate.run_episodes``: the
engine, planner and belief filter that ``popddl run --engine factored`` builds), its true
start state drawn from the initial belief with the trial's seeded Generator. Printed:
success % (reported with the goal holding), false reports, irreversible failures (a cup
knocked over: the -300 penalty), step-limit runs, the mean return, median / p90 seconds
per move (planning alone and the whole step: plan, simulate, belief update), the start-up
(load, planner construction and kernel warm-up before the first move) and the peak RSS.
Nothing is asserted; figures depend on the machine's load (printed).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPORT_REWARD, FALSE_REPORT, KNOCK = 500.0, -100.0, -300.0


def scene(drawers: int, cups: int, blocks: int, seed: int):
    """Objects, certain facts, the hidden truth's support and the liquid (seeded)."""
    rng = np.random.default_rng(seed)
    ds = [f"d{i}" for i in range(drawers)]
    cs = [f"c{i}" for i in range(cups)]
    bs = [f"b{i}" for i in range(blocks)]
    certain = ["(gripper_empty)"]
    certain += [f"({'on_left' if i % 2 == 0 else 'on_right'} {d})" for i, d in enumerate(ds)]
    # one cup blocks the first drawer (cups then blocks); the others stand on the tops
    front = int(rng.integers(drawers))
    tops = rng.integers(drawers, size=max(0, cups - 1))
    if cups:
        certain.append(f"(in_front_of {cs[0]} {ds[front]})")
    certain += [f"(on_top_of {c} {ds[int(t)]})" for c, t in zip(cs[1:], tops, strict=True)]
    return ds, cs, bs, certain


def task_text(drawers: int, cups: int, blocks: int, goal_blocks: int, seed: int) -> tuple[str, str]:
    """(domain text, problem text) of the large task."""
    from popddl.tabletop.domain import reference_domain

    ds, cs, bs, certain = scene(drawers, cups, blocks, seed)
    goal_bs = bs[:goal_blocks]
    same = " ".join("(and " + " ".join(f"(in {b} {d})" for b in goal_bs) + ")" for d in ds)
    closed = " ".join(f"(not (open {d}))" for d in ds)
    goal = f"(and (or {same}) {closed})"
    domain = reference_domain()
    # the report action of problem generation; the goal's objects become constants
    domain = domain.replace("(define (domain tabletop_reference)",
                            "(define (domain tabletop_reference-task)", 1)
    domain = domain.replace("  (:functions (total-reward))",
                            f"  (:constants {' '.join(bs)} - block {' '.join(cs)} - cup "
                            f"{' '.join(ds)} - drawer)\n  (:functions (total-reward))", 1)
    domain = domain.replace("    (on_right ?d - drawer))", "    (on_right ?d - drawer)\n"
                            "    (completion_reported))", 1)
    report = (f"  (:action report_completion\n    :parameters ()\n"
              f"    :precondition (not (completion_reported))\n"
              f"    :effect (and (completion_reported)\n"
              f"      (when {goal} (increase (total-reward) {REPORT_REWARD:g}))\n"
              f"      (when (not {goal}) (decrease (total-reward) {-FALSE_REPORT:g}))))\n")
    cut = domain.rindex(")")
    domain = domain[:cut] + report + domain[cut:]
    belief = list(certain)
    belief += ["(oneof " + " ".join(f"(in {b} {d})" for d in ds) + ")" for b in bs]
    belief += [f"(prob (has_dark_liquid {c}) 0.5)" for c in cs]
    problem = "\n".join([
        f"(define (problem tabletop_large_{drawers}_{cups}_{blocks})",
        "  (:domain tabletop_reference-task)",
        "  (:init-belief " + " ".join(belief) + ")",
        "  (:goal (completion_reported))",
        "  (:metric maximize (total-reward)))",
    ]) + "\n"
    return domain, problem


def classify(rewards: list[float], names: list[str]) -> str:
    for r, n in zip(rewards, names, strict=True):
        if r <= KNOCK + 1e-9:
            return "irreversible"
        if n == "(report_completion)":
            return "success" if r > 0 else "false_report"
    return "step_limit"


def root_bounds(model, planner) -> str:
    """The last search's root bounds, trials and expansions, and (factored DESPOT) its root
    actions with the highest lower bounds: what the move was chosen from."""
    st = getattr(planner, "stats", None)
    if st is None:
        return "no search statistics"
    text = (f"root [{st.root_lower:.1f}, {st.root_upper:.1f}] after {st.trials} trials, "
            f"{st.expansions} expansions")
    try:  # the factored DESPOT's tree (solvers/factored.py, FactoredDespot.best_action)
        from popddl.solvers import factored_kernels as FK

        first, nq = int(planner.vi[0, FK.V_FIRST_Q]), int(planner.vi[0, FK.V_NQ])
        kids = sorted(((float(planner.qf[q, FK.Q_LOWER]), float(planner.qf[q, FK.Q_UPPER]),
                        model.action_name(int(planner.qi[q, FK.Q_ACTION])))
                       for q in range(first, first + nq)), reverse=True)[:4]
        text += "; best root actions [lower, upper]: " + "; ".join(
            f"{n} [{lo:.1f}, {up:.1f}]" for lo, up, n in kids)
    except (AttributeError, ImportError, IndexError):
        pass
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drawers", type=int, default=3)
    ap.add_argument("--cups", type=int, default=8)
    ap.add_argument("--blocks", type=int, default=12)
    ap.add_argument("--goal-blocks", type=int, default=2,
                    help="blocks the goal puts in one drawer (the first K)")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--budget", default="time:0.4", help="per-move budget, as popddl run's")
    ap.add_argument("--seed", type=int, default=0, help="scene and episode seed")
    ap.add_argument("--max-steps", type=int, default=60)
    ap.add_argument("--discount", type=float, default=0.99)
    ap.add_argument("--scenarios", type=int, default=500)
    ap.add_argument("--depth", type=int, default=50)
    ap.add_argument("--rollout-depth", type=int, default=20)
    ap.add_argument("--rollout", default="auto", choices=["auto", "blind", "random", "relaxed"],
                    help="popddl run's default policy (auto: relaxed on the factored DESPOT)")
    ap.add_argument("--upper", default="auto", choices=["auto", "relaxed", "trivial"])
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--engine", default="factored", choices=["factored", "tabular", "numpy", "auto"],
                    help="popddl run's engine (factored is the one this bench is about; the "
                         "others for small reproductions)")
    ap.add_argument("--write", default=None, help="also write domain.pddl and problem.pddl here")
    ap.add_argument("--json", default=None, help="write every trial's figures to this file")
    ap.add_argument("--verbose", action="store_true", help="print every step")
    ap.add_argument("--root-bounds", action="store_true",
                    help="after each first move, print the search's root bounds and (factored "
                         "engine) the best root actions by lower bound")
    args = ap.parse_args(argv)
    if not 1 <= args.goal_blocks <= args.blocks or args.drawers < 1:
        ap.error("need 1 <= --goal-blocks <= --blocks and at least one drawer")

    t_start = time.perf_counter()
    from popddl.cli.execute import _budget
    from popddl.cli.run import make_planner, resolve_engine
    from popddl.ground import load_model
    from popddl.solvers.simulate import run_episodes

    domain, problem = task_text(args.drawers, args.cups, args.blocks, args.goal_blocks, args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.write) if args.write else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        (out / "domain.pddl").write_text(domain)
        (out / "problem.pddl").write_text(problem)
        t0 = time.perf_counter()
        model = load_model(out / "domain.pddl", out / "problem.pddl")
        load_s = time.perf_counter() - t0
    engine = resolve_engine(model, args.engine)
    belief_support = model.initial_belief().support_size()
    print(f"large tabletop: {args.drawers} drawers, {args.cups} cups, {args.blocks} blocks; goal: "
          f"b0..b{args.goal_blocks - 1} in one drawer, drawers closed, then report")
    print(f"  {len(model.atom_names)} fluent atoms, {model.num_actions} ground actions, "
          f"{len(model.rule_names)} observation rules, initial belief support {belief_support:,}")
    print(f"  engine {engine}, budget {args.budget}, K={args.scenarios}, D={args.depth}, rollout "
          f"{args.rollout}, gamma {args.discount}, max steps {args.max_steps}, "
          f"{args.trials} trials, seed {args.seed}, load average {os.getloadavg()[0]:.1f}")
    fields = _budget(args.budget, None).solver_fields()
    factory = make_planner(model, "despot", gamma=args.discount, time_per_move=fields["time_per_move"],
                           trials=fields["trials"], clock=fields["clock"], depth=args.depth,
                           scenarios=args.scenarios, rollout_depth=args.rollout_depth, lambda_=0.0,
                           xi=0.95, upper=args.upper, rollout=args.rollout, r_max=None, c=10.0,
                           horizon=90, seed=args.seed, engine=engine)
    planners = []

    def make():
        planners.append(factory())
        return planners[-1]

    per_episode: dict[int, dict] = {}
    last = [None]
    first_step_at = [None]

    def on_step(tr):
        now = time.perf_counter()
        rec = per_episode.setdefault(tr.episode, {"rewards": [], "actions": [], "plan": [],
                                                  "step": []})
        if first_step_at[0] is None:
            first_step_at[0] = now - tr.planning_time
        if last[0] is not None and tr.step > 0:
            rec["step"].append(now - last[0])
        elif last[0] is not None:
            rec["step"].append(tr.planning_time)  # first move of an episode: its plan only
        last[0] = now
        if args.root_bounds and tr.step == 1 and planners:
            print(f"  trial {tr.episode}: first move {tr.action_name}; " + root_bounds(model, planners[-1]))
        rec["rewards"].append(tr.reward)
        rec["actions"].append(tr.action_name)
        rec["plan"].append(tr.planning_time)
        if args.verbose:
            print(f"  trial {tr.episode} step {tr.step}: {tr.action_name} -> "
                  f"{tr.observation_name[:80]}, reward {tr.reward:g}, plan {tr.planning_time:.3f} s",
                  flush=True)

    belief = "particle" if engine == "factored" and belief_support > 2_000_000 else "auto"
    summary, results = run_episodes(model, make, episodes=args.trials, seed=args.seed,
                                    gamma=args.discount, max_steps=args.max_steps, belief=belief,
                                    particles=args.particles, on_step=on_step,
                                    true_state="belief")
    wall = time.perf_counter() - t_start
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    startup = (first_step_at[0] - t_start) if first_step_at[0] is not None else float("nan")
    kinds = []
    for i in range(args.trials):
        rec = per_episode.get(i, {"rewards": [], "actions": []})
        kinds.append(classify(rec["rewards"], rec["actions"]))
    count = {k: kinds.count(k) for k in ("success", "false_report", "irreversible", "step_limit")}
    plan = np.array([t for r in per_episode.values() for t in r["plan"]])
    step = np.array([t for r in per_episode.values() for t in r["step"]])
    steps = np.array([r.steps for r in results])
    print(f"success {100 * count['success'] / args.trials:.0f}% ({count['success']}/{args.trials}); "
          f"false reports {count['false_report']}; irreversible failures {count['irreversible']}; "
          f"step limit {count['step_limit']}")
    print(f"mean return {summary.mean_return:.1f} +- {summary.se_return:.1f} (s.e.), mean steps "
          f"{steps.mean():.1f} (min {steps.min()}, max {steps.max()})")
    print(f"seconds per move: plan median {np.median(plan):.3f}, p90 {np.percentile(plan, 90):.3f}, "
          f"max {plan.max():.3f}; whole step median {np.median(step):.3f}, "
          f"p90 {np.percentile(step, 90):.3f}")
    print(f"start-up {startup:.1f} s (load {load_s:.2f} s), total {wall:.0f} s, peak RSS {rss:.0f} MB, "
          f"load average {os.getloadavg()[0]:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "args": vars(args), "atoms": len(model.atom_names), "actions": model.num_actions,
            "counts": count, "kinds": kinds, "mean_return": summary.mean_return,
            "plan_median": float(np.median(plan)), "plan_p90": float(np.percentile(plan, 90)),
            "step_median": float(np.median(step)), "startup": startup, "load": load_s,
            "peak_rss_mb": rss, "episodes": {str(k): v for k, v in per_episode.items()}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
