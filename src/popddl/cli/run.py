"""``popddl run`` (simulate episodes with a planner) and ``popddl solve`` (exact value)."""

from __future__ import annotations

import json

import click

from popddl.diagnostics import Diagnostic, PopddlError


def _load(domain: str, problem: str, dialect: str, fmt: str = "auto"):
    try:
        from popddl.interop import load_any
    except ImportError as exc:  # the grounder is another part; say so instead of a traceback
        raise PopddlError(Diagnostic(
            "error", "R000", "the grounder (popddl.ground.load_model) is not available",
            file=domain, expected="an installed popddl.ground", found=str(exc))) from None
    return load_any(domain, problem, fmt=fmt, dialect=dialect)


def _file_discount(model, gamma: float, given: bool) -> float:
    """A .pomdp/.pomdpx model carries its discount: it applies unless --discount is given."""
    return gamma if given or getattr(model, "discount", None) is None else model.discount


FORMAT_OPTION = click.option(
    "--format", "fmt", type=click.Choice(["auto", "pddl", "pomdp", "pomdpx"]), default="auto",
    show_default=True, help="Input format (auto: .pomdp / .pomdpx by extension, else PDDL).")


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
                          trials=trials, n_init=n_init, v_init=v_init)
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
                       debug=debug)
    if tab is not None:
        from popddl.solvers.tabular import TabularDespot

        values = bound.values(tab.index.states, depth)
        return lambda: TabularDespot(model, cfg, tab, values, policy, lower=lower)
    if lower != "rollout":
        raise click.UsageError("--lower expected needs the kernel engine (a tabular model)")
    return lambda: Despot(model, cfg, bound, policy)


@click.command(help="Simulate episodes with a planner, the model acting as the environment.")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False), required=False)
@click.option("--solver", type=click.Choice(["despot", "pomcp", "exact"]), default="despot",
              show_default=True)
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--time-per-move", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Search seconds per move (default 1.0 unless --trials is given).")
@click.option("--trials", type=click.IntRange(min=1), default=None,
              help="Trials (DESPOT) or simulations (POMCP) per move instead of a time budget.")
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
@FORMAT_OPTION
@click.pass_context
def run(ctx, domain, problem, solver, episodes, seed, time_per_move, trials, gamma, max_steps,
        D, K, rollout_depth, lambda_, xi, upper, rollout, lower, engine, debug, r_max, c, n_init,
        v_init, horizon, belief, particles, dialect, as_json, verbose, fmt):
    from popddl.solvers.simulate import run_episodes

    if time_per_move is not None and trials is not None:
        raise click.UsageError("give --time-per-move or --trials, not both")
    if time_per_move is None and trials is None:
        time_per_move = 1.0
    model = _load(domain, problem, dialect, fmt)
    gamma = _file_discount(model, gamma, _given(ctx, "gamma"))
    factory = make_planner(model, solver, gamma=gamma, time_per_move=time_per_move,
                           trials=trials, depth=D, scenarios=K, rollout_depth=rollout_depth,
                           lambda_=lambda_, xi=xi, upper=upper, rollout=rollout, r_max=r_max,
                           c=c, horizon=horizon, seed=seed, debug=debug, engine=engine,
                           lower=lower, n_init=n_init, v_init=v_init)

    def on_step(tr):
        click.echo(f"episode {tr.episode} step {tr.step}: {tr.action_name} -> "
                   f"{tr.observation_name}, reward {tr.reward:g}, "
                   f"plan {tr.planning_time * 1000:.1f} ms | belief {tr.belief}")

    def on_warning(text):
        click.echo(text, err=True)

    summary, _ = run_episodes(model, factory, episodes=episodes, seed=seed, gamma=gamma,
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


def _given(ctx, name: str) -> bool:
    return ctx.get_parameter_source(name) is not click.core.ParameterSource.DEFAULT


def _horizon(text: str) -> int | None:
    if text.lower() in ("inf", "infinite"):
        return None
    try:
        h = int(text)
    except ValueError:
        raise click.BadParameter(f"expected a positive integer or inf, found {text!r}",
                                 param_hint="--horizon") from None
    if h < 1:
        raise click.BadParameter(f"expected a positive integer or inf, found {h}",
                                 param_hint="--horizon")
    return h


@click.command(help="Solve a small model exactly: the optimal value of the initial belief.")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False), required=False)
@click.option("--exact", is_flag=True, required=True,
              help="Finite-horizon value iteration over reachable beliefs, or with --horizon "
                   "inf (the default for .pomdp/.pomdpx files) HSVI to a proven tolerance.")
@click.option("--horizon", "horizon_text", default=None,
              help="Steps, or inf for the infinite discounted horizon  [default: 90 for "
                   "PDDL, inf for .pomdp/.pomdpx]")
@click.option("--discount", "gamma", type=click.FloatRange(0, 1, min_open=True), default=0.95,
              show_default=True, help="Discount (a .pomdp/.pomdpx file's own by default).")
@click.option("--tolerance", type=click.FloatRange(0, min_open=True), default=1e-3,
              show_default=True, help="Infinite horizon: stop when upper - lower <= this.")
@click.option("--max-seconds", type=click.FloatRange(0, min_open=True), default=600.0,
              show_default=True, help="Infinite horizon: give up (bounds still printed).")
@click.option("--dialect", type=click.Choice(["auto", "popddl", "ppddl"]), default="auto",
              show_default=True)
@click.option("--json", "as_json", is_flag=True)
@FORMAT_OPTION
@click.pass_context
def solve(ctx, domain, problem, exact, horizon_text, gamma, tolerance, max_seconds, dialect,
          as_json, fmt):
    from popddl.interop import detect_format
    from popddl.solvers.exact import ExactSolver, HSVISolver

    model = _load(domain, problem, dialect, fmt)
    gamma = _file_discount(model, gamma, _given(ctx, "gamma"))
    flat_file = detect_format(domain, fmt) != "pddl"
    horizon = _horizon(horizon_text) if horizon_text is not None else (None if flat_file else 90)
    if horizon is None:
        sol = HSVISolver(model, gamma, tolerance, max_seconds=max_seconds).solve()
        if as_json:
            click.echo(json.dumps({"value": sol.value, "lower": sol.lower, "upper": sol.upper,
                                   "gap": sol.gap, "tolerance": tolerance,
                                   "converged": sol.converged, "horizon": "inf",
                                   "discount": gamma, "states": sol.states,
                                   "alpha_vectors": sol.alpha_vectors,
                                   "seconds": round(sol.seconds, 3)}))
        else:
            click.echo(f"optimal value of the initial belief: {sol.value:.6f} (infinite "
                       f"horizon, discount {gamma:g}, {sol.states} states)")
            verdict = "<=" if sol.converged else "> (not converged: --max-seconds reached)"
            click.echo(f"proven bounds: {sol.lower:.6f} <= V*(b0) <= {sol.upper:.6f}, gap "
                       f"{sol.gap:.3g} {verdict} tolerance {tolerance:g} ({sol.alpha_vectors} "
                       f"alpha vectors, {sol.upper_points} upper-bound points, "
                       f"{sol.seconds:.2f} s)")
        if not sol.converged:
            raise click.exceptions.Exit(1)
        return
    solution = ExactSolver(model, horizon=horizon, gamma=gamma).solve()
    if as_json:
        click.echo(json.dumps({"value": float(solution.value), "horizon": horizon,
                               "discount": gamma, "beliefs": solution.beliefs}))
    else:
        click.echo(f"optimal value of the initial belief: {solution.value:.6f} "
                   f"(horizon {horizon}, discount {gamma:g}, {solution.beliefs} beliefs)")
