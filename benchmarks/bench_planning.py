"""Planning benchmarks: returns against the published DESPOT figures, and throughput.

    python benchmarks/bench_planning.py            # a few minutes
    python benchmarks/bench_planning.py --quick    # about a minute, fewer episodes
    python benchmarks/bench_planning.py --full     # the published episode counts (long)
    python benchmarks/bench_planning.py --only tiger,throughput

Sections: ``tiger`` (the paper's Tiger: exact optimum, DESPOT over 2,000 episodes),
``classic`` (classic Tiger, 90 steps, 0.01 s/move), ``rocksample`` (RockSample(7,8) and
(11,11) at 0.1 s/move), ``throughput`` (DESPOT node expansions and trials per CPU-second
at K = 500), ``pomcp`` (POMCP simulations per CPU-second, with pomdp_py's POUCT side by
side when ``pomdp_py`` imports), ``pomcp-returns`` (POMCP's returns on RockSample(7,8)), ``pomcp-vs-pomdp-py`` (returns and
simulation rates of our POMCP and pomdp_py's POUCT, episode by episode at equal settings;
not in the default set, pomdp_py runs in the interpreter named by ``--pomdp-py-python``).
Reference figures are those quoted in issue 3 (C++ DESPOT, Release build, K = 500, depth
90, discount 0.95; pomdp_py 1.3.5). CPU-seconds are this process's ``time.process_time``;
on a shared, loaded machine wall time can be much longer.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import subprocess
import sys
import time

import numpy as np

from popddl.belief import ExactBelief
from popddl.solvers import kernels
from popddl.solvers.bounds import MDPUpperBound
from popddl.solvers.despot import Despot, DespotConfig
from popddl.solvers.exact import ExactSolver
from popddl.solvers.policies import BlindPolicy, RandomPolicy
from popddl.solvers.pomcp import Pomcp, PomcpConfig
from popddl.solvers.simulate import run_episodes
from popddl.solvers.tabular import TabularDespot, TabularModel, TabularPomcp
from popddl.solvers.toys import RockSample, Tiger, classic_tiger

GAMMA = 0.95


def line(text=""):
    print(text, flush=True)


def despot_factory(model, cfg, policy, lower="rollout", engine="kernel"):
    bound = MDPUpperBound(model, cfg.gamma, cfg.D)
    if engine == "numpy":
        return lambda: Despot(model, cfg, bound, policy)
    tab = TabularModel.build(model)
    values = bound.values(tab.index.states, cfg.D)
    return lambda: TabularDespot(model, cfg, tab, values, policy, lower=lower)


def report_returns(name, summary, reference=None, wall=None):
    t = summary.planning_time_per_step
    text = (f"  {name}: {summary.episodes} episodes, discounted return "
            f"{summary.mean_discounted_return:.2f} +- {summary.se_discounted_return:.2f} (s.e.), "
            f"undiscounted {summary.mean_return:.2f} +- {summary.se_return:.2f}, "
            f"{summary.mean_steps:.1f} steps, plan/step median {t['median'] * 1000:.1f} ms "
            f"max {t['max'] * 1000:.1f} ms")
    if wall is not None:
        text += f", wall {wall:.0f} s"
    line(text)
    if reference:
        line(f"    reference: {reference}")


# ---------------------------------------------------------------------------------------
def bench_tiger(episodes: int, trials: int):
    line("== The paper's Tiger (ends when a door is opened) ==")
    m = Tiger()
    v = ExactSolver(m, horizon=90, gamma=GAMMA).solve().value
    v1 = ExactSolver(m, horizon=90, gamma=1.0).solve().value
    line(f"  exact optimum from b0: {v:.4f} (discount 0.95), {v1:.4f} (undiscounted)")
    cfg = DespotConfig(K=500, D=50, rollout_depth=20, gamma=GAMMA, time_per_move=None,
                       trials=trials)
    t0 = time.perf_counter()
    s, _ = run_episodes(m, despot_factory(m, cfg, BlindPolicy(m.LISTEN)), episodes=episodes,
                        seed=1, gamma=GAMMA, max_steps=90)
    report_returns(f"DESPOT K=500 D=50 {trials} trials/move", s, wall=time.perf_counter() - t0)
    z = (s.mean_discounted_return - v) / s.se_discounted_return
    line(f"    distance to the optimum: {z:+.2f} standard errors "
         f"({'within' if abs(z) <= 2 else 'NOT within'} two)")


def bench_classic(episodes: int):
    line("== Classic Tiger (no termination, 90 steps, 0.01 s/move) ==")
    m = classic_tiger()
    cfg = DespotConfig(K=500, D=90, rollout_depth=20, gamma=GAMMA, time_per_move=0.01)
    t0 = time.perf_counter()
    s, _ = run_episodes(m, despot_factory(m, cfg, BlindPolicy(m.LISTEN)), episodes=episodes,
                        seed=2, gamma=GAMMA, max_steps=90)
    report_returns("DESPOT (kernel)", s, "C++ DESPOT 17.7 +- 2.4 over 100 runs; SARSOP bound 19.37",
                   time.perf_counter() - t0)


def bench_rocksample(sizes, per_move: float):
    for (n, k), episodes, ref in sizes:
        line(f"== RockSample({n},{k}) at {per_move:g} s/move ==")
        m = RockSample(n, k)
        cfg = DespotConfig(K=500, D=90, rollout_depth=90, gamma=GAMMA, time_per_move=per_move)
        t0 = time.perf_counter()
        s, _ = run_episodes(m, despot_factory(m, cfg, BlindPolicy(m.EAST), lower="expected"),
                            episodes=episodes, seed=3, gamma=GAMMA, max_steps=150)
        report_returns("DESPOT (kernel, east default policy, MDP upper bound)", s, ref,
                       time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------
def despot_throughput(model, policy, lower, engine, seconds, D=90):
    cfg = DespotConfig(K=500, D=D, rollout_depth=20, gamma=GAMMA, time_per_move=seconds)
    planner = despot_factory(model, cfg, policy, lower, engine)()
    if hasattr(planner, "warmup"):
        planner.warmup()
    b = ExactBelief.initial(model)
    c0 = time.process_time()
    planner.plan(b, np.random.default_rng(0))
    cpu = time.process_time() - c0
    st = planner.stats
    return st.expansions / cpu, st.trials / cpu, st.vnodes, cpu


def bench_throughput(seconds: float):
    line(f"== DESPOT throughput at K = 500, D = 90 (one {seconds:g} s search from b0) ==")
    cases = [
        ("classic Tiger", classic_tiger(), BlindPolicy(0), "rollout",
         "C++ 60,000-90,000 expansions/s"),
        ("RockSample(7,8)", RockSample(7, 8), BlindPolicy(1), "expected",
         "C++ 5,700-12,000 expansions/s"),
        ("RockSample(7,8) rollouts", RockSample(7, 8), BlindPolicy(1), "rollout", None),
    ]
    for name, m, pol, lower, ref in cases:
        engines = ["kernel", "numpy"] if lower == "rollout" else ["kernel"]
        for engine in engines:
            if engine == "kernel" and not kernels.COMPILED:
                line(f"  {name}: kernel engine interpreted (numba missing); skipped")
                continue
            e, t, nodes, cpu = despot_throughput(m, pol, lower, engine, seconds)
            line(f"  {name} [{engine}, lower={lower}]: {e:,.0f} expansions/CPU-s, "
                 f"{t:,.0f} trials/CPU-s ({nodes:,} belief nodes, {cpu:.2f} CPU-s)")
        if ref:
            line(f"    reference: {ref} (goal: at least half)")


def pomcp_rate(model, depth, c, engine, seconds):
    # N_init 1, V_init 0: pomdp_py's prior, so both count the same kind of simulation
    cfg = PomcpConfig(c=c, depth=depth, gamma=GAMMA, time_per_move=seconds, particles=500,
                      n_init=1, v_init=0.0)
    if engine == "kernel":
        planner = TabularPomcp(model, cfg, TabularModel.build(model), RandomPolicy())
        planner.warmup()
    else:
        planner = Pomcp(model, cfg, RandomPolicy())
    c0 = time.process_time()
    planner.plan(ExactBelief.initial(model), np.random.default_rng(0))
    cpu = time.process_time() - c0
    return planner.stats.simulations / cpu


def pomdp_py_rate(problem: str, depth: int, c: float, seconds: float):
    """POUCT simulations per CPU-second in pomdp_py, or None if it does not import."""
    try:
        import pomdp_py
        from pomdp_py.problems.rocksample import rocksample_problem as rs
        from pomdp_py.problems.tiger import tiger_problem as tg
    except ImportError:
        return None
    if problem == "tiger":
        p = tg.make_tiger()
    else:
        rocks, start = RockSample(7, 8).rock_pos, RockSample(7, 8).start
        rock_locs = {(int(x), int(y)): i for i, (x, y) in enumerate(rocks)}
        state = rs.State(tuple(start), tuple("good" if i % 2 else "bad" for i in range(8)), False)
        belief = rs.init_particles_belief(8, 500, state, belief="uniform")
        p = rs.RockSampleProblem(7, 8, state, rock_locs, belief)
    planner = pomdp_py.POUCT(max_depth=depth, discount_factor=GAMMA, planning_time=seconds,
                             exploration_const=c, num_visits_init=1, value_init=0,
                             rollout_policy=p.agent.policy_model, show_progress=False)
    c0 = time.process_time()
    planner.plan(p.agent)
    cpu = time.process_time() - c0
    return planner.last_num_sims / cpu


def bench_pomcp(seconds: float):
    line(f"== POMCP simulations per CPU-second (one {seconds:g} s search from b0) ==")
    cases = [("classic Tiger", classic_tiger(), 20, 110.0, "tiger", 11_000, 230_000),
             ("RockSample(7,8)", RockSample(7, 8), 90, 20.0, "rocksample", 2_300, 45_000)]
    for name, m, depth, c, key, ref_py, ref_cpp in cases:
        rates = {}
        for engine in ("kernel", "numpy"):
            if engine == "kernel" and not kernels.COMPILED:
                continue
            rates[engine] = pomcp_rate(m, depth, c, engine, seconds)
        other = pomdp_py_rate(key, depth, c, seconds)
        text = ", ".join(f"{e}: {r:,.0f}/CPU-s" for e, r in rates.items())
        line(f"  {name} depth {depth}: {text}")
        best = max(rates.values())
        if other is not None:
            line(f"    pomdp_py POUCT measured in this run: {other:,.0f}/CPU-s; ratio "
                 f"{best / other:.1f}x (goal 10x)")
        else:
            line(f"    pomdp_py not importable here; reference {ref_py:,}/s -> ratio "
                 f"{best / ref_py:.1f}x (goal 10x)")
        line(f"    C++ DESPOT's POMCP reference: about {ref_cpp:,}/s")


def bench_pomcp_returns(episodes: int, per_move: float):
    line(f"== POMCP returns, RockSample(7,8) at {per_move:g} s/move (kernel, depth 90) ==")
    m = RockSample(7, 8)
    tab = TabularModel.build(m)
    for name, policy in (("random rollouts", RandomPolicy()), ("east rollouts", BlindPolicy(m.EAST))):
        cfg = PomcpConfig(c=20.0, depth=90, gamma=GAMMA, time_per_move=per_move, particles=500)
        t0 = time.perf_counter()
        s, _ = run_episodes(m, lambda p=policy, c=cfg: TabularPomcp(m, c, tab, p), episodes=episodes,
                            seed=4, gamma=GAMMA, max_steps=150)
        report_returns(f"POMCP c=20, {name}", s, wall=time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------
# POMCP against pomdp_py's POUCT, returns at equal settings


def _pomdp_py_worker(cfg: dict) -> dict:
    """Episodes of pomdp_py's POUCT on its own Tiger or RockSample; runs in pomdp_py's venv.

    Only the standard library and pomdp_py are used here, so the function's source is sent
    to another interpreter. pomdp_py draws from Python's global ``random``, seeded once.
    The belief between moves is exact (Bayes over the enumerated support with pomdp_py's own
    transition and observation models), and POUCT searches from ``particles`` states drawn
    from it: the same scheme as our runner's exact belief and POMCP's root particles.
    """
    import random
    import time

    import pomdp_py
    from pomdp_py.problems.rocksample import rocksample_problem as rs
    from pomdp_py.problems.tiger import tiger_problem as tg

    random.seed(cfg["seed"])
    gamma = cfg["gamma"]
    out = {"returns": [], "discounted": [], "steps": [], "sims": 0, "cpu": 0.0, "wall": 0.0}
    for _ in range(cfg["episodes"]):
        if cfg["problem"] == "tiger":
            p = tg.make_tiger(init_state=random.choice(["tiger-left", "tiger-right"]))
            support = p.agent.transition_model.get_all_states()
            belief = {s: 0.5 for s in support}
            deterministic = False
        else:
            rock_locs = {tuple(xy): i for i, xy in enumerate(cfg["rocks"])}
            k = len(rock_locs)
            start = tuple(cfg["start"])
            truth = rs.State(start, tuple(rs.RockType.random() for _ in range(k)), False)
            support = [rs.State(start, tuple("good" if (m >> i) & 1 else "bad" for i in range(k)),
                                False) for m in range(1 << k)]
            belief = {s: 1.0 / len(support) for s in support}
            p = rs.RockSampleProblem(cfg["n"], k, truth, rock_locs, pomdp_py.Particles(support))
            deterministic = True
            if cfg.get("rules") == "despot":
                # the DESPOT code's rules, as our model has them: every move offered, -100
                # for a move into the north, south or west wall or a sample with no rock
                class AllActions(rs.RSPolicyModel):
                    def get_all_actions(self, **kwargs):
                        return list(self._all_actions)

                    def rollout(self, state, history=None):
                        return random.sample(self.get_all_actions(), 1)[0]

                class WallPenalty(rs.RSRewardModel):
                    def sample(self, state, action, next_state, normalized=False, **kwargs):
                        if state.terminal:
                            return 0
                        if isinstance(action, rs.SampleAction) and \
                                state.position not in self._rock_locs:
                            return -100
                        if isinstance(action, rs.MoveAction) and not next_state.terminal \
                                and next_state.position == state.position:
                            return -100
                        return super().sample(state, action, next_state)

                reward = WallPenalty(rock_locs, p.in_exit_area)
                p.agent.set_models(policy_model=AllActions(cfg["n"], k), reward_model=reward)
                p.env.set_models(reward_model=reward)
        agent, env = p.agent, p.env
        planner = pomdp_py.POUCT(max_depth=cfg["depth"], discount_factor=gamma,
                                 planning_time=cfg["per_move"], exploration_const=cfg["c"],
                                 num_visits_init=1, value_init=0,
                                 rollout_policy=agent.policy_model, show_progress=False)
        total = disc = 0.0
        discount = 1.0
        steps = 0
        for _ in range(cfg["max_steps"]):
            states, weights = list(belief), list(belief.values())
            agent.set_belief(pomdp_py.Particles(random.choices(states, weights,
                                                               k=cfg["particles"])))
            c0, w0 = time.process_time(), time.perf_counter()
            action = planner.plan(agent)
            out["cpu"] += time.process_time() - c0
            out["wall"] += time.perf_counter() - w0
            out["sims"] += planner.last_num_sims
            reward = env.state_transition(action, execute=True)
            obs = env.provide_observation(agent.observation_model, action)
            total += reward
            disc += discount * reward
            discount *= gamma
            steps += 1
            if cfg["problem"] != "tiger" and env.state.terminal:
                break
            agent.update_history(action, obs)
            planner.update(agent, action, obs)
            post: dict = {}
            for s, w in belief.items():
                if deterministic:
                    nxt = [(agent.transition_model.sample(s, action), 1.0)]
                else:
                    nxt = [(s2, agent.transition_model.probability(s2, s, action))
                           for s2 in support]
                for s2, t in nxt:
                    z = agent.observation_model.probability(obs, s2, action)
                    if w * t * z > 0:
                        post[s2] = post.get(s2, 0.0) + w * t * z
            norm = sum(post.values())
            belief = {s: w / norm for s, w in post.items()}
        out["returns"].append(total)
        out["discounted"].append(disc)
        out["steps"].append(steps)
    return out


def run_pomdp_py(python: str, cfg: dict) -> dict:
    code = (inspect.getsource(_pomdp_py_worker)
            + "\nimport json, sys\nprint(json.dumps(_pomdp_py_worker(json.loads(sys.argv[1]))))\n")
    done = subprocess.run([python, "-c", code, json.dumps(cfg)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"pomdp_py worker ({python}) failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


class _Counting:
    """Wraps a planner to add up its simulations and CPU time over all moves."""

    def __init__(self, planner):
        self.planner, self.sims, self.cpu = planner, 0, 0.0

    def warmup(self):
        if hasattr(self.planner, "warmup"):
            self.planner.warmup()

    def plan(self, belief, rng):
        c0 = time.process_time()
        action = self.planner.plan(belief, rng)
        self.cpu += time.process_time() - c0
        self.sims += self.planner.stats.simulations
        return action


class PomdpPyRulesRockSample(RockSample):
    """RockSample with pomdp_py's action set and sample reward, to see what the rules cost.

    pomdp_py offers no move into the north, south or west wall (its policy model leaves
    them out, in the tree and in rollouts) and pays 0 for sampling where there is no rock;
    our model (the DESPOT code's) offers them at -100. The optimal return is the same, but
    random rollouts here never pay those -100s.
    """

    def applicable(self, states):
        x, y, _, _ = self.unpack(states)
        ok = np.ones((len(states), self.num_actions), dtype=bool)
        ok[:, self.WEST] = x > 0
        ok[:, self.SOUTH] = y > 0
        ok[:, self.NORTH] = y + 1 < self.n
        return ok

    def _transition(self, states, action):
        nxt, rewards = super()._transition(states, action)
        if action == self.SAMPLE:
            rewards[rewards == -100.0] = 0.0
        return nxt, rewards


def _mean_se(x):
    x = np.asarray(x, dtype=float)
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0


def _play(model, cfg, episodes, max_steps):
    """Our POMCP (kernel) on ``model``: discounted and undiscounted returns, mean steps,
    simulations per CPU-second and wall seconds."""
    counter = _Counting(TabularPomcp(model, cfg, TabularModel.build(model), RandomPolicy()))
    t0 = time.perf_counter()
    _, res = run_episodes(model, lambda p=counter: p, episodes=episodes, seed=5, gamma=GAMMA,
                          max_steps=max_steps)
    return ([r.discounted_return for r in res], [r.total_return for r in res],
            float(np.mean([r.steps for r in res])), counter.sims / counter.cpu,
            time.perf_counter() - t0)


def bench_pomcp_vs_pomdp_py(cases, python: str):
    line("== POMCP (ours, kernel) against pomdp_py POUCT at equal settings ==")
    line(f"  pomdp_py runs in {python}, Python's global random seeded with random.seed(5); "
         "ours: SeedSequence(5)")
    line("  both: random rollouts, exact belief between moves, 500 root particles drawn "
         "from it per move, discount 0.95; pomdp_py: num_visits_init 1, value_init 0 (its "
         "defaults), its tree kept between moves")
    for name, m, depth, c, key, episodes, per_move, max_steps in cases:
        line(f"  {name}: {episodes} episodes, {max_steps} steps max, {per_move:g} s/move, "
             f"depth {depth}, c = {c:g}")

        def cfg(n_init, c=c, depth=depth, per_move=per_move):
            return PomcpConfig(c=c, depth=depth, gamma=GAMMA, time_per_move=per_move,
                               particles=500, n_init=n_init, v_init=0.0)

        # N_init 1 at V_init 0 is pomdp_py's prior: the equal setting; N_init 0 (untried
        # actions first) is our default, shown for what the prior is worth. RockSample is
        # played under both rule sets, each side on the same rules.
        settings = [("", m, None)] if key == "tiger" else [
            ("our rules: ", m, "despot"),
            ("pomdp_py's rules: ", PomdpPyRulesRockSample(m.n, m.k), "pomdp_py")]
        for label, model, rules in settings:
            rows = [(f"{label}ours, N_init 1 V_init 0", _play(model, cfg(1), episodes, max_steps)),
                    (f"{label}ours, N_init 0", _play(model, cfg(0), episodes, max_steps))]
            wcfg = {"problem": key, "episodes": episodes, "max_steps": max_steps,
                    "per_move": per_move, "depth": depth, "c": c, "gamma": GAMMA, "seed": 5,
                    "particles": 500, "rules": rules}
            if key == "rocksample":
                wcfg.update(n=m.n, rocks=m.rock_pos.tolist(), start=list(m.start))
            t0 = time.perf_counter()
            py = run_pomdp_py(python, wcfg)
            theirs = (py["discounted"], py["returns"], float(np.mean(py["steps"])),
                      py["sims"] / py["cpu"], time.perf_counter() - t0)
            rows.append((f"{label}pomdp_py POUCT", theirs))
            for who, (d, u, steps, rate, w) in rows:
                md, sd = _mean_se(d)
                mu, su = _mean_se(u)
                line(f"    {who:44s} discounted {md:7.2f} +- {sd:5.2f} (s.e.), undiscounted "
                     f"{mu:7.2f} +- {su:5.2f}, {steps:5.1f} steps, {rate:10,.0f} sims/CPU-s, "
                     f"wall {w:.0f} s")
            md1, sd1 = _mean_se(theirs[0])
            for who, row in rows[:-1]:
                md0, sd0 = _mean_se(row[0])
                z = (md0 - md1) / max(np.hypot(sd0, sd1), 1e-12)
                line(f"    {who} - pomdp_py: discounted {md0 - md1:+.2f} ({z:+.2f} combined "
                     f"s.e.); rate ratio {row[3] / theirs[3]:.0f}x")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true")
    mode.add_argument("--full", action="store_true")
    ap.add_argument("--only", default="tiger,classic,rocksample,throughput,pomcp,pomcp-returns")
    ap.add_argument("--pomdp-py-python", default=None,
                    help="interpreter with pomdp_py for pomcp-vs-pomdp-py (default: this one "
                    "if pomdp_py imports, else /tmp/pomdpenv/bin/python)")
    args = ap.parse_args(argv)
    only = set(args.only.split(","))
    line(f"numba kernels: {'compiled' if kernels.COMPILED else 'interpreted twin (no numba)'}; "
         "figures from a shared, loaded 2-core machine")
    start = time.perf_counter()
    if "tiger" in only:
        bench_tiger(300 if args.quick else 2000, 50 if args.quick else 100)
    if "classic" in only:
        bench_classic(5 if args.quick else 100 if args.full else 50)
    if "rocksample" in only:
        sizes = [((7, 8), 3 if args.quick else 50 if args.full else 8,
                  "C++ DESPOT 21.2 +- 0.9 (50 runs) at 0.1 s/move"),
                 ((11, 11), 2 if args.quick else 30 if args.full else 4,
                  "C++ DESPOT 22.5 +- 1.2 (30 runs) at 0.1 s/move")]
        bench_rocksample(sizes, 0.1)
        if args.full:
            bench_rocksample([((7, 8), 30, "C++ DESPOT 22.8 +- 1.2 (30 runs) at 1 s/move")], 1.0)
    if "throughput" in only:
        bench_throughput(0.5 if args.quick else 2.0)
    if "pomcp" in only:
        bench_pomcp(0.5 if args.quick else 2.0)
    if "pomcp-returns" in only:
        bench_pomcp_returns(3 if args.quick else 30 if args.full else 10, 0.1)
    if "pomcp-vs-pomdp-py" in only:
        python = args.pomdp_py_python or (sys.executable if importlib.util.find_spec("pomdp_py")
                                          else "/tmp/pomdpenv/bin/python")
        q = args.quick
        bench_pomcp_vs_pomdp_py([
            ("classic Tiger", classic_tiger(), 20, 110.0, "tiger",
             5 if q else 100 if args.full else 20, 0.01, 90),
            ("RockSample(7,8)", RockSample(7, 8), 90, 20.0, "rocksample", 3 if q else 10, 0.1,
             100),
        ], python)
    line(f"total wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
