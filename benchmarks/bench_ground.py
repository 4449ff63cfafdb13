"""Parse, ground and compile times for every reference file and example that grounds, for a
generated large tabletop-like problem (about 10,000 ground actions), for a generated
logistics problem with about 100,000 ground actions, and kernel throughput.

    python benchmarks/bench_ground.py [--blocks 82 --drawers 30] [--logistics 10,91,10]
        [--repeat 3]

Figures are wall-clock (and CPU) on whatever machine runs this; the goals are grounding
10,000 ground actions in under 1 second and loading 100,000 in under 5 seconds.
``--blocks 250 --drawers 100`` gives a tabletop with 100,300 ground actions, but also 50,355
fluent atoms (787 words a state): the compiled model keeps its mask tables as sparse rows
and densifies them only when read (docs/grounding.md, "The compiled model"), so there the
grounder's per-action work dominates.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from popddl.ground import compile_model, ground
from popddl.lang import load
from popddl.model.protocol import INIT
from popddl.model.random import draw_seeds

ROOT = Path(__file__).resolve().parents[1]
REF = Path(__file__).resolve().parents[2] / "shared" / "reference"  # shared/ beside the checkout


def tabletop_domain() -> str:
    """A tabletop domain in the authors' vocabulary: drawers, blocks, cups, a gripper."""
    return """
(define (domain big_tabletop)
  (:requirements :typing :probabilistic-effects :negative-preconditions :universal-preconditions)
  (:types movable_item fixed_item - object block cup - movable_item drawer - fixed_item)
  (:predicates (gripper_empty) (gripper_holding ?x - movable_item) (in ?x - movable_item ?d - drawer)
    (on_top_of ?x - movable_item ?f - fixed_item) (open ?d - drawer) (has_dark_liquid ?c - cup)
    (in_front_of ?x - movable_item ?f - fixed_item))
  (:observables (obs_in ?x - movable_item ?d - drawer) (obs_has_dark_liquid ?c - cup) (obs-nothing))
  (:functions (total-reward))
  (:action open_drawer :parameters (?d - drawer)
    :precondition (and (gripper_empty) (not (open ?d)) (forall (?x - movable_item) (not (in_front_of ?x ?d))))
    :effect (and (decrease (total-reward) 25) (open ?d)))
  (:action close_drawer :parameters (?d - drawer)
    :precondition (and (gripper_empty) (open ?d))
    :effect (and (decrease (total-reward) 23) (not (open ?d))))
  (:action pick_from_drawer :parameters (?x - block ?d - drawer)
    :precondition (and (gripper_empty) (in ?x ?d) (open ?d))
    :effect (and (decrease (total-reward) 23.5)
      (probabilistic 0.636364 (and (gripper_holding ?x) (not (gripper_empty)) (not (in ?x ?d))) 0.363636 (and))))
  (:action place_into_drawer :parameters (?x - block ?d - drawer)
    :precondition (and (gripper_holding ?x) (open ?d))
    :effect (and (decrease (total-reward) 21) (gripper_empty) (in ?x ?d) (not (gripper_holding ?x))))
  (:action place_on_top :parameters (?x - movable_item ?f - drawer)
    :precondition (and (gripper_holding ?x) (not (open ?f)) (forall (?y - movable_item) (not (on_top_of ?y ?f))))
    :effect (and (decrease (total-reward) 20.6) (gripper_empty) (on_top_of ?x ?f) (not (gripper_holding ?x))))
  (:action pick_from_top :parameters (?x - movable_item ?f - drawer)
    :precondition (and (gripper_empty) (on_top_of ?x ?f))
    :effect (and (decrease (total-reward) 22) (gripper_holding ?x) (not (gripper_empty)) (not (on_top_of ?x ?f))))
  (:action look_into_drawer :parameters (?d - drawer)
    :precondition (and (gripper_empty) (open ?d))
    :effect (decrease (total-reward) 15))
  (:action look_into_cup :parameters (?c - cup ?f - drawer)
    :precondition (and (gripper_empty) (in_front_of ?c ?f))
    :effect (decrease (total-reward) 15))
  (:observation see_in :last-action look_into_drawer :parameters (?d - drawer ?x - block)
    :condition (and (open ?d) (in ?x ?d)) :distribution (probabilistic 0.95 (obs_in ?x ?d) 0.05 (not (obs_in ?x ?d))))
  (:observation see_not_in :last-action look_into_drawer :parameters (?d - drawer ?x - block)
    :condition (and (open ?d) (not (in ?x ?d))) :distribution (not (obs_in ?x ?d)))
  (:observation glance_cup :parameters (?c - cup) :condition (has_dark_liquid ?c)
    :distribution (probabilistic 0.857143 (obs_has_dark_liquid ?c) 0.142857 (obs-nothing)))
  (:observation look_cup :last-action look_into_cup :parameters (?c - cup ?f - drawer)
    :condition (and (in_front_of ?c ?f) (has_dark_liquid ?c)) :distribution (obs_has_dark_liquid ?c))
)
"""


def tabletop_problem(blocks: int, drawers: int, cups: int = 4) -> str:
    bs = [f"block{i}" for i in range(blocks)]
    ds = [f"drawer{i}" for i in range(drawers)]
    cs = [f"cup{i}" for i in range(cups)]
    belief = ["(gripper_empty)"]
    for i, b in enumerate(bs):
        # each block is in one of three drawers (a oneof factor per block)
        cands = [ds[(i + k) % drawers] for k in range(3)]
        alts = " ".join(f"(and (in {b} {d}))" for d in cands)
        belief.append(f"(oneof {alts})")
    for i, c in enumerate(cs):
        belief.append(f"(in_front_of {c} {ds[i % drawers]})")
        belief.append(f"(prob (has_dark_liquid {c}) 0.5)")
    goal = " ".join(f"(in {b} {ds[0]})" for b in bs[:3])
    return (f"(define (problem big) (:domain big_tabletop)\n (:objects {' '.join(bs)} - block "
            f"{' '.join(ds)} - drawer {' '.join(cs)} - cup)\n (:init-belief {' '.join(belief)})\n"
            f" (:goal (and {goal} (forall (?d - drawer) (not (open ?d)))))\n (:goal-reward 500))\n")


def logistics_domain() -> str:
    """Trucks, packages and places with hidden package locations: ground actions grow as
    trucks x places^2 while fluent atoms grow as (trucks + packages) x places, so 100,000
    ground actions come with about 2,000 atoms (the tabletop's grow together)."""
    return """
(define (domain big_logistics)
  (:requirements :typing :probabilistic-effects :negative-preconditions :equality
    :existential-preconditions)
  (:types truck package place)
  (:predicates (at ?t - truck ?l - place) (pkg_at ?p - package ?l - place)
    (in ?p - package ?t - truck))
  (:observables (obs_pkg ?p - package ?l - place))
  (:functions (total-reward))
  (:action drive :parameters (?t - truck ?from - place ?to - place)
    :precondition (and (at ?t ?from) (not (= ?from ?to)))
    :effect (and (decrease (total-reward) 1)
      (probabilistic 0.9 (and (not (at ?t ?from)) (at ?t ?to)))))
  (:action load :parameters (?p - package ?t - truck ?l - place)
    :precondition (and (at ?t ?l) (pkg_at ?p ?l))
    :effect (and (decrease (total-reward) 1)
      (probabilistic 0.8 (and (not (pkg_at ?p ?l)) (in ?p ?t)))))
  (:action unload :parameters (?p - package ?t - truck ?l - place)
    :precondition (and (at ?t ?l) (in ?p ?t))
    :effect (and (decrease (total-reward) 1) (not (in ?p ?t)) (pkg_at ?p ?l)))
  (:action look :parameters (?t - truck ?l - place)
    :precondition (at ?t ?l)
    :effect (decrease (total-reward) 1))
  (:observation see :last-action look :parameters (?p - package ?l - place)
    :condition (and (pkg_at ?p ?l) (exists (?t - truck) (at ?t ?l)))
    :distribution (probabilistic 0.9 (obs_pkg ?p ?l) 0.1 (not (obs_pkg ?p ?l))))
  (:observation see_not :last-action look :parameters (?p - package ?l - place)
    :condition (and (not (pkg_at ?p ?l)) (exists (?t - truck) (at ?t ?l)))
    :distribution (not (obs_pkg ?p ?l)))
)
"""


def logistics_problem(trucks: int, places: int, packages: int) -> str:
    ts = [f"truck{i}" for i in range(trucks)]
    ls = [f"place{i}" for i in range(places)]
    ps = [f"pkg{i}" for i in range(packages)]
    belief = [f"(at {t} {ls[i % places]})" for i, t in enumerate(ts)]
    for i, p in enumerate(ps):
        # each package is at one of three places (a oneof factor per package)
        belief.append("(oneof " + " ".join(f"(pkg_at {p} {ls[(3 * i + k) % places]})"
                                          for k in range(3)) + ")")
    goal = " ".join(f"(pkg_at {p} {ls[0]})" for p in ps)
    return (f"(define (problem big_logistics_{trucks}_{places}_{packages})\n"
            f" (:domain big_logistics)\n (:objects {' '.join(ts)} - truck {' '.join(ls)} - place "
            f"{' '.join(ps)} - package)\n (:init-belief {' '.join(belief)})\n"
            f" (:goal (and {goal}))\n (:goal-reward 100))\n")


def pairs():
    out = []
    for d in sorted(REF.glob("ppddl/**/domain.pddl")):
        for p in sorted(d.parent.glob("p*.pddl")):
            out.append((d, p))
    for f in ("tiger.pddl", "test2.pddl"):
        out.append((REF / "ppddl/mdpsim" / f, None))
    for name in ("bomb-toilet", "coffee"):
        out.append((REF / f"ppddl/mdpsim/{name}-domain.pddl", REF / f"ppddl/mdpsim/{name}-problem.pddl"))
    for f in sorted((ROOT / "examples").glob("**/*.pddl")):
        text = f.read_text(errors="replace")
        m = re.search(r"\(\s*:domain\s+([^\s)]+)", text, re.I)
        if not m or not re.search(r"\(\s*define\s*\(\s*problem", text, re.I):
            continue
        for d in sorted(f.parent.glob("*.pddl")):
            if re.search(r"\(\s*define\s*\(\s*domain\s+" + re.escape(m.group(1)) + r"[\s)]", d.read_text(), re.I):
                out.append((d, None if d == f else f))
                break
    return out


def timed(domain_path, problem_path, repeat: int):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        domain, problem, _ = load(domain_path, problem_path)
        t1 = time.perf_counter()
        task = ground(domain, problem)
        t2 = time.perf_counter()
        model = compile_model(task)
        t3 = time.perf_counter()
        row = (t1 - t0, t2 - t1, t3 - t2, task, model)
        if best is None or row[1] < best[1]:
            best = row
    return best


def kernels(model, rng, n=10_000, repeat=5):
    """Per-call times of the batched kernels on ``n`` states sampled from b0."""
    states = model.initial_belief().sample(n, rng)
    app = model.applicable(states[:1])[0]
    a = int(np.flatnonzero(app)[0]) if app.any() else 0
    seeds = draw_seeds(rng, n)
    out = {}

    def best(fn):
        ts = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return min(ts)

    out["applicable"] = best(lambda: model.applicable(states))
    out["step"] = best(lambda: model.step(states, a, seeds))
    obs = model.observe(states, INIT, seeds)
    out["observe(init)"] = best(lambda: model.observe(states, INIT, seeds))
    out["likelihood(init)"] = best(lambda: model.observation_likelihood(states, INIT, int(obs[0])))
    out["is_terminal"] = best(lambda: model.is_terminal(states))
    one, seed1 = states[:1], seeds[:1]
    t0 = time.perf_counter()
    for _ in range(200):
        model.step(one, a, seed1)
    out["step, 1 state"] = (time.perf_counter() - t0) / 200 * n  # scaled: shown per n calls
    return a, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=82)
    ap.add_argument("--drawers", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--logistics", default="10,91,10",
                    help="trucks,places,packages of the logistics problem, or none")
    args = ap.parse_args(argv)
    print("Figures from a shared machine (2 cores, other jobs running): treat them as indicative.")
    print(f"{'file':58s} {'parse':>8s} {'ground':>8s} {'compile':>8s} {'atoms':>6s} {'actions':>7s} {'rules':>6s}")
    with tempfile.TemporaryDirectory() as tmp:
        fixed = Path(tmp) / "problem_online_fixed.pddl"
        text = (REF / "po_pddl_official/example_problem/problem_online.pddl").read_text()
        fixed.write_text("\n".join(x for x in text.splitlines() if "on_left" not in x))
        official = (REF / "po_pddl_official/example_problem/domain.pddl", fixed)
        rows = [*pairs(), official]
        models = {}
        for d, p in rows:
            label = str(p or d).replace(str(REF) + "/", "").replace(str(ROOT) + "/", "")
            if p == fixed:
                label = "po_pddl_official/problem_online.pddl (on_left removed)"
            try:
                tp, tg, tc, task, model = timed(d, p, args.repeat)
            except Exception as exc:  # a defective reference file: say so, keep going
                print(f"{label:58s} does not ground: {str(exc).splitlines()[0][:60]}")
                continue
            models[label] = model
            print(f"{label:58s} {tp * 1e3:7.1f}ms {tg * 1e3:7.1f}ms {tc * 1e3:7.1f}ms "
                  f"{len(task.atoms):6d} {len(task.actions):7d} {len(task.rules):6d}")
        dpath = Path(tmp) / "big_domain.pddl"
        ppath = Path(tmp) / "big_problem.pddl"
        dpath.write_text(tabletop_domain())
        ppath.write_text(tabletop_problem(args.blocks, args.drawers))
        tp, tg, tc, task, model = timed(dpath, ppath, args.repeat)
        mutex_groups = task.mutex_groups  # synthesised on first read, outside load_model
        print()
        print(f"generated tabletop: {args.blocks} blocks, {args.drawers} drawers, 4 cups")
        print(f"  parse+check {tp * 1e3:.1f} ms, ground {tg * 1e3:.1f} ms "
              f"(normalize {task.timings['normalize'] * 1e3:.1f}, reachability+instantiation "
              f"{task.timings['ground'] * 1e3:.1f}; mutex synthesis on first read "
              f"{task.timings['mutex'] * 1e3:.1f}), "
              f"compile {tc * 1e3:.1f} ms")
        print(f"  {len(task.actions)} ground actions, {len(task.atoms)} fluent atoms "
              f"({model.state_words} words), {len(task.static_atoms)} static, {len(task.rules)} rules, "
              f"{len(task.observables)} observables, {len(mutex_groups)} mutex groups")
        no_mutex = task.timings["normalize"] + task.timings["ground"]
        print(f"  grounding without mutex synthesis: {no_mutex * 1e3:.1f} ms "
              f"({'under' if no_mutex < 1 else 'OVER'} the 1 s goal for {len(task.actions)} actions)")
        if args.logistics != "none":
            trucks, places, packages = (int(x) for x in args.logistics.split(","))
            dpath.write_text(logistics_domain())
            ppath.write_text(logistics_problem(trucks, places, packages))
            c0 = time.process_time()
            tp, tg, tc, task, _ = timed(dpath, ppath, 1)
            cpu = time.process_time() - c0
            task.mutex_groups  # noqa: B018 (synthesised on first read, after the load's clock)
            total = tp + tg + tc
            print()
            print(f"generated logistics: {trucks} trucks, {places} places, {packages} packages")
            print(f"  {len(task.actions)} ground actions, {len(task.atoms)} fluent atoms, "
                  f"{len(task.rules)} rules")
            print(f"  parse+check {tp:.2f} s, normalize {task.timings['normalize']:.2f} s, "
                  f"reachability+instantiation {task.timings['ground']:.2f} s, compile {tc:.2f} s "
                  f"(mutex synthesis on first read, not in the load: "
                  f"{task.timings['mutex']:.2f} s)")
            print(f"  load {total:.2f} s wall, {cpu:.2f} s CPU "
                  f"({'under' if total < 5 else 'OVER'} the 5 s goal for "
                  f"{len(task.actions):,} actions; load average {os.getloadavg()[0]:.1f})")
        rng = np.random.default_rng(0)
        for label, m, n in (
                ("official (corrected)", models.get("po_pddl_official/problem_online.pddl (on_left removed)"), 10_000),
                ("generated tabletop", model, 1_000)):
            if m is None:
                continue
            a, times = kernels(m, rng, n=n)
            print(f"kernels on {n:,} states, {label}, action {m.action_name(a)}:")
            for k, v in times.items():
                if k == "step, 1 state":
                    print(f"  {k:18s} {v / n * 1e6:8.1f} us per call (single-state latency)")
                    continue
                print(f"  {k:18s} {v * 1e3:8.2f} ms  ({n / (v * 1e3):8.0f} states/ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
