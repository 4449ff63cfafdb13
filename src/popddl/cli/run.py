"""``popddl run`` (simulate episodes with a planner) and ``popddl solve`` (exact value)."""

from __future__ import annotations

import json
from functools import partial

import click

from popddl.diagnostics import Diagnostic, PopddlError


def _load(domain: str, problem: str, dialect: str):
    try:
        from popddl.ground import load_model
    except ImportError as exc:  # the grounder is another part; say so instead of a traceback
        raise PopddlError(Diagnostic(
            "error", "R000", "the grounder (popddl.ground.load_model) is not available",
            file=domain, expected="an installed popddl.ground", found=str(exc))) from None
    return load_model(domain, problem, dialect=dialect)


def _tabular(model, engine: str):
    """The tabular form for the compiled kernels, or None for the numpy planners."""
    if engine == "numpy" or not hasattr(model, "successors"):
        if engine == "kernel":
            raise PopddlError(Diagnostic("error", "R016", "--engine kernel needs an enumerable model",
                                         expected="a model with successors()",
                                         found=type(model).__name__))
        return None
    from popddl.solvers.tabular import TabularModel

    try:
        return TabularModel.build(model, limit=2_000_000 if engine == "kernel" else 500_000)
    except PopddlError:
        if engine == "kernel":
            raise
        return None


def make_planner(model, solver: str, *, gamma: float, time_per_move, trials, depth: int,
                 clock: str = "wall",
                 scenarios: int, rollout_depth: int, lambda_: float, xi: float,
                 upper: str, rollout: str, r_max, c: float, horizon: int, seed: int,
                 debug: bool = False, engine: str = "auto", lower: str = "rollout",
                 n_init: int = 0, v_init: float = 0.0):
    """A planner factory for :func:`popddl.solvers.simulate.run_episodes`.

    ``engine``: ``kernel`` runs DESPOT / POMCP in :mod:`popddl.solvers.kernels` on the
    model's tabular form (enumerable models with at most 2 million reachable states),
    ``numpy`` the array planners on the protocol, ``auto`` the kernel when it fits.
    """
    import numpy as np

    from popddl.solvers.policies import BlindPolicy, RandomPolicy

    if solver == "exact":
        from popddl.solvers.exact import ExactSolver

        solver_obj = ExactSolver(model, horizon=horizon, gamma=gamma)

        class ExactPlanner:
            def plan(self, belief, rng):
                return solver_obj.action(belief)

        return ExactPlanner
    if rollout == "random":
        policy = RandomPolicy()
    else:
        b0 = model.initial_belief().sample(256, np.random.default_rng(seed))
        policy = BlindPolicy.best(model, b0, gamma, rollout_depth, np.random.default_rng(seed))
    tab = _tabular(model, engine)
    if solver == "pomcp":
        from popddl.solvers.pomcp import Pomcp, PomcpConfig

        cfg = PomcpConfig(c=c, depth=depth, gamma=gamma, time_per_move=time_per_move,
                          trials=trials, clock=clock, n_init=n_init, v_init=v_init)
        if tab is not None:
            from popddl.solvers.tabular import TabularPomcp

            return lambda: TabularPomcp(model, cfg, tab, policy)
        return lambda: Pomcp(model, cfg, policy)
    from popddl.solvers.bounds import MDPUpperBound, TrivialUpperBound, reward_bound
    from popddl.solvers.despot import Despot, DespotConfig

    if upper == "mdp":
        bound = MDPUpperBound(model, gamma, depth)
    else:
        bound = TrivialUpperBound(reward_bound(model) if r_max is None else r_max, gamma)
    cfg = DespotConfig(K=scenarios, D=depth, rollout_depth=rollout_depth, lambda_=lambda_,
                       xi=xi, gamma=gamma, time_per_move=time_per_move, trials=trials,
                       clock=clock, debug=debug)
    if tab is not None:
        from popddl.solvers.tabular import TabularDespot

        values = bound.values(tab.index.states, depth)
        return lambda: TabularDespot(model, cfg, tab, values, policy, lower=lower)
    if lower != "rollout":
        raise click.UsageError("--lower expected needs the kernel engine (a tabular model)")
    return lambda: Despot(model, cfg, bound, policy)


@click.command(help="Simulate episodes with a planner, the model acting as the environment.")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False))
@click.option("--solver", type=click.Choice(["despot", "pomcp", "exact"]), default="despot",
              show_default=True)
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--budget", default=None,
              help="Search budget per move: trials:N (DESPOT trials / POMCP simulations), "
                   "time:S (wall seconds) or cpu:S (CPU seconds) [default: time:1.0].")
@click.option("--time-per-move", type=click.FloatRange(min=0, min_open=True), default=None,
              hidden=True)  # deprecated alias of --budget time:S
@click.option("--trials", type=click.IntRange(min=1), default=None,
              hidden=True)  # deprecated alias of --budget trials:N
@click.option("--discount", "gamma", type=click.FloatRange(0, 1, min_open=True), default=0.95,
              show_default=True)
@click.option("--max-steps", type=click.IntRange(min=1), default=90, show_default=True)
@click.option("--depth", "D", type=click.IntRange(min=1), default=50, show_default=True,
              help="Search depth D (POMCP: simulation depth).")
@click.option("--scenarios", "K", type=click.IntRange(min=1), default=500, show_default=True)
@click.option("--rollout-depth", type=click.IntRange(min=0), default=20, show_default=True)
@click.option("--lambda", "lambda_", type=float, default=0.0, show_default=True)
@click.option("--xi", type=float, default=0.95, show_default=True)
@click.option("--upper", type=click.Choice(["mdp", "trivial"]), default="mdp",
              show_default=True)
@click.option("--rollout", type=click.Choice(["blind", "random"]), default="blind",
              show_default=True, help="Default policy: best blind action or random.")
@click.option("--lower", type=click.Choice(["rollout", "expected"]), default="rollout",
              show_default=True,
              help="DESPOT ℓ0: rollouts on the scenario streams, or the default policy's "
                   "expected value (kernel engine only).")
@click.option("--engine", type=click.Choice(["auto", "kernel", "numpy"]), default="auto",
              show_default=True,
              help="kernel: compiled search on the tabular model; numpy: array planners.")
@click.option("--debug", is_flag=True, help="DESPOT: fail on a lower > upper bound violation.")
@click.option("--r-max", type=float, default=None, help="Reward bound for --upper trivial.")
@click.option("--c", "c", type=float, default=10.0, show_default=True,
              help="POMCP exploration constant.")
@click.option("--n-init", type=click.IntRange(min=0), default=0, show_default=True,
              help="POMCP: pseudo-visits of a new action node (0: untried actions first).")
@click.option("--v-init", type=float, default=0.0, show_default=True,
              help="POMCP: value of those pseudo-visits.")
@click.option("--horizon", type=click.IntRange(min=1), default=90, show_default=True,
              help="Horizon of --solver exact.")
@click.option("--belief", type=click.Choice(["auto", "exact", "particle"]), default="auto",
              show_default=True)
@click.option("--particles", type=click.IntRange(min=1), default=2000, show_default=True)
@click.option("--dialect", type=click.Choice(["auto", "popddl", "ppddl"]), default="auto",
              show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@click.option("--verbose", is_flag=True, help="Print every step.")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="local: episodes in this process; dask: spread over a "
              "Dask cluster, the same episodes (docs/scale.md)")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="the Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a LocalCluster)")
def run(domain, problem, solver, episodes, seed, budget, time_per_move, trials, gamma, max_steps,
        D,
        K, rollout_depth, lambda_, xi, upper, rollout, lower, engine, debug, r_max, c, n_init,
        v_init, horizon, belief, particles, dialect, as_json, verbose, executor, scheduler):
    from popddl.cli.execute import _budget
    from popddl.solvers.simulate import run_episodes

    if time_per_move is not None and trials is not None:
        raise click.UsageError("give --budget (or one of its deprecated aliases --time-per-move "
                               "and --trials), not both")
    if trials is not None:
        if budget is not None:
            raise click.UsageError("give --budget or the deprecated --trials, not both")
        click.echo(f"--trials is deprecated: use --budget trials:{trials}", err=True)
        budget = f"trials:{trials}"
    chosen = _budget(budget, time_per_move)
    fields = chosen.solver_fields()
    model = _load(domain, problem, dialect)
    factory = make_planner(model, solver, gamma=gamma, time_per_move=fields["time_per_move"],
                           trials=fields["trials"], clock=fields["clock"], depth=D, scenarios=K, rollout_depth=rollout_depth,
                           lambda_=lambda_, xi=xi, upper=upper, rollout=rollout, r_max=r_max,
                           c=c, horizon=horizon, seed=seed, debug=debug, engine=engine,
                           lower=lower, n_init=n_init, v_init=v_init)

    def on_step(tr):
        click.echo(f"episode {tr.episode} step {tr.step}: {tr.action_name} -> "
                   f"{tr.observation_name}, reward {tr.reward:g}, "
                   f"plan {tr.planning_time * 1000:.1f} ms | belief {tr.belief}")

    def on_warning(text):
        click.echo(text, err=True)

    from popddl.bench.executors import make_executor, run_model_episodes

    with make_executor(executor, None, scheduler) as pool:
        # dask: the same episodes (same seeds), spread over the cluster's workers
        spread = run_episodes if executor == "local" else partial(run_model_episodes, pool)
        summary, _ = spread(model, factory, episodes=episodes, seed=seed, gamma=gamma,
                            max_steps=max_steps, belief=belief if solver != "exact" else "exact",
                            particles=particles, on_step=on_step if verbose else None,
                            on_warning=on_warning)
    if as_json:
        click.echo(json.dumps(summary.to_json()))
        return
    t = summary.planning_time_per_step
    click.echo(f"episodes: {summary.episodes}")
    click.echo(f"mean return: {summary.mean_return:.3f} +- {summary.se_return:.3f} (s.e.)")
    click.echo(f"mean discounted return (gamma {gamma:g}): "
               f"{summary.mean_discounted_return:.3f} +- {summary.se_discounted_return:.3f}")
    click.echo(f"mean steps: {summary.mean_steps:.2f}")
    click.echo(f"planning time per step: median {t['median'] * 1000:.1f} ms, "
               f"max {t['max'] * 1000:.1f} ms")
    if summary.warnings:
        click.echo(f"belief warnings: {summary.warnings}")


@click.command(help="Solve a small model exactly: the optimal value of the initial belief.")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False))
@click.option("--exact", is_flag=True, required=True,
              help="Finite-horizon value iteration over reachable beliefs (the only method).")
@click.option("--horizon", type=click.IntRange(min=1), default=90, show_default=True)
@click.option("--discount", "gamma", type=click.FloatRange(0, 1, min_open=True), default=0.95,
              show_default=True)
@click.option("--dialect", type=click.Choice(["auto", "popddl", "ppddl"]), default="auto",
              show_default=True)
@click.option("--json", "as_json", is_flag=True)
def solve(domain, problem, exact, horizon, gamma, dialect, as_json):
    from popddl.solvers.exact import ExactSolver

    model = _load(domain, problem, dialect)
    solution = ExactSolver(model, horizon=horizon, gamma=gamma).solve()
    if as_json:
        click.echo(json.dumps({"value": float(solution.value), "horizon": horizon,
                               "discount": gamma, "beliefs": solution.beliefs}))
    else:
        click.echo(f"optimal value of the initial belief: {solution.value:.6f} "
                   f"(horizon {horizon}, discount {gamma:g}, {solution.beliefs} beliefs)")
