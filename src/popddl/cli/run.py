"""``popddl run`` (simulate episodes with a planner) and ``popddl solve`` (exact value)."""

from __future__ import annotations

import json
from functools import partial

import click

from popddl.cli.options import (
    DISCOUNT,
    MAX_COUNT,
    MAX_DEPTH,
    MAX_MAGNITUDE,
    FiniteFloat,
    count,
    despot_options,
    dialect_option,
    json_option,
    particles_option,
    seed_option,
    show_states_option,
)
from popddl.diagnostics import Diagnostic, PopddlError


def _load(domain: str, problem: str | None, dialect: str, fmt: str = "auto"):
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


ENGINES = ("auto", "factored", "tabular", "numpy")
# --belief auto with the factored engine: exact up to this b0 support, particles above
FACTORED_EXACT_LIMIT = 4096


def resolve_engine(model, engine: str, solver: str = "despot") -> str:
    """``--engine``: ``kernel`` is the old name of ``tabular``; ``auto`` counts the reachable
    states with a cap and a 1 s limit (:func:`popddl.solvers.factored.choose_engine`) and
    takes ``tabular`` only when that count finishes, else ``factored`` (DESPOT on a compiled
    model) or ``numpy``."""
    if engine == "kernel":
        engine = "tabular"
    if engine == "auto":
        from popddl.solvers.factored import choose_engine

        engine = choose_engine(model)
    if engine == "factored" and not (hasattr(model, "_pre") and hasattr(model, "part_start")):
        raise PopddlError(Diagnostic("error", "R016", "--engine factored needs a compiled model",
                                     expected="a model loaded from PO-PDDL files",
                                     found=type(model).__name__))
    if engine == "tabular" and not hasattr(model, "successors"):
        raise PopddlError(Diagnostic("error", "R016", "--engine tabular needs an enumerable model",
                                     expected="a model with successors()",
                                     found=type(model).__name__))
    return engine


def _tabular(model, engine: str):
    """The tabular form for the compiled kernels, or None for the other engines."""
    if engine != "tabular":
        return None
    from popddl.solvers.tabular import TabularModel

    return TabularModel.build(model, limit=2_000_000)


def make_planner(model, solver: str, *, gamma: float, time_per_move, trials, depth: int,
                 clock: str = "wall",
                 scenarios: int, rollout_depth: int, lambda_: float, xi: float,
                 upper: str, rollout: str, r_max, c: float, horizon: int, seed: int,
                 debug: bool = False, engine: str = "auto", lower: str = "rollout",
                 n_init: int = 0, v_init: float = 0.0, search_observe: str = "relevant",
                 merge_noise: bool = True):
    """A planner factory for :func:`popddl.solvers.simulate.run_episodes`.

    ``engine``: ``tabular`` (old name ``kernel``) runs DESPOT / POMCP in
    :mod:`popddl.solvers.kernels` on the model's tabular form (enumerable models with at
    most 2 million reachable states), ``factored`` DESPOT on packed states
    (:mod:`popddl.solvers.factored`, nothing enumerated), ``numpy`` the array planners on
    the protocol, ``auto`` as :func:`resolve_engine`. ``upper``: ``auto`` (``mdp`` on the
    tabular and numpy engines, ``relaxed`` on the factored one), ``mdp``, ``relaxed``
    (factored only) or ``trivial``. ``search_observe`` and ``merge_noise``: the factored
    DESPOT's observation function in the search (``FactoredDespot``'s ``observe`` and
    ``merge_noise``).
    """
    import numpy as np

    from popddl.solvers.policies import BlindPolicy, RandomPolicy, RelaxedPolicy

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
    engine = resolve_engine(model, engine, solver)
    if rollout == "auto":
        rollout = "relaxed" if engine == "factored" and solver == "despot" else "blind"
    if rollout == "relaxed":
        if engine != "factored" or solver != "despot":
            raise click.UsageError("--rollout relaxed needs --engine factored and the DESPOT "
                                   "solver")
        policy = RelaxedPolicy(policy.action)
    if upper == "auto":
        upper = "relaxed" if engine == "factored" else "mdp"
    if engine == "factored":
        return _factored_planner(model, solver, policy, gamma=gamma, time_per_move=time_per_move,
                                 trials=trials, depth=depth, scenarios=scenarios,
                                 rollout_depth=rollout_depth, lambda_=lambda_, xi=xi,
                                 upper=upper, r_max=r_max, debug=debug, lower=lower, c=c,
                                 n_init=n_init, v_init=v_init, clock=clock,
                                 search_observe=search_observe, merge_noise=merge_noise)
    if upper == "relaxed":
        raise click.UsageError("--upper relaxed needs --engine factored")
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


def _factored_planner(model, solver, policy, *, gamma, time_per_move, trials, depth, scenarios,
                      rollout_depth, lambda_, xi, upper, r_max, debug, lower, c=10.0,
                      n_init=0, v_init=0.0, clock="wall", search_observe="relevant",
                      merge_noise=True):
    from popddl.solvers.despot import DespotConfig
    from popddl.solvers.factored import FactoredArrays, FactoredDespot, FactoredPomcp

    arrays = FactoredArrays(model)
    if solver == "pomcp":
        from popddl.solvers.pomcp import PomcpConfig

        pcfg = PomcpConfig(c=c, depth=depth, gamma=gamma, time_per_move=time_per_move,
                           trials=trials, clock=clock, n_init=n_init, v_init=v_init)
        return lambda: FactoredPomcp(model, pcfg, policy, arrays=arrays)
    if upper == "mdp":
        raise click.UsageError("--upper mdp enumerates the states; with --engine factored use "
                               "--upper relaxed or trivial")
    if lower != "rollout":
        raise click.UsageError("--lower expected needs the tabular engine")
    cfg = DespotConfig(K=scenarios, D=depth, rollout_depth=rollout_depth, lambda_=lambda_,
                       xi=xi, gamma=gamma, time_per_move=time_per_move, trials=trials,
                       clock=clock, debug=debug)
    return lambda: FactoredDespot(model, cfg, policy, upper=upper, r_max=r_max, arrays=arrays,
                                  observe=search_observe, merge_noise=merge_noise)



@click.command(help="Simulate episodes with a planner, the model acting as the environment. "
                    "DOMAIN may hold the problem too (one combined file, as `popddl problem "
                    "generate` writes it); then PROBLEM is left out.")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False), required=False)
@click.option("--solver", type=click.Choice(["despot", "pomcp", "exact"]), default="despot",
              show_default=True, help="The planner: online DESPOT, POMCP, or the exact "
              "finite-horizon policy (small models).")
@click.option("--episodes", type=count(1, MAX_COUNT), default=10, show_default=True,
              help="Episodes to simulate.")
@seed_option("Seed of the episodes (environment, planner and belief streams).")
@click.option("--budget", default=None,
              help="Search budget per move: trials:N (DESPOT trials / POMCP simulations), "
                   "time:S (wall seconds) or cpu:S (CPU seconds) [default: time:1.0].")
@click.option("--time-per-move", type=click.FloatRange(min=0, min_open=True), default=None,
              hidden=True)  # deprecated alias of --budget time:S
@click.option("--trials", type=click.IntRange(min=1), default=None,
              hidden=True)  # deprecated alias of --budget trials:N
@click.option("--discount", "gamma", type=DISCOUNT, default=0.95, show_default=True,
              help="Discount factor γ in (0, 1].")
@click.option("--max-steps", type=count(1, MAX_COUNT), default=90, show_default=True,
              help="Steps per episode at most.")
@despot_options(K=500, D=50, rollout_depth=20, lambda_=0.0, xi=0.95)
@click.option("--upper", type=click.Choice(["auto", "mdp", "relaxed", "trivial"]), default="auto",
              show_default=True,
              help="DESPOT upper bound; auto: mdp on the tabular/numpy engines, relaxed on "
                   "the factored one.")
@click.option("--rollout", type=click.Choice(["auto", "blind", "random", "relaxed"]),
              default="auto", show_default=True,
              help="Default policy: best blind action, random, or relaxed (factored DESPOT: "
                   "a relaxed plan to the best-supported reward, then the blind action); "
                   "auto: relaxed on the factored DESPOT, blind elsewhere.")
@click.option("--lower", type=click.Choice(["rollout", "expected"]), default="rollout",
              show_default=True,
              help="DESPOT ℓ0: rollouts on the scenario streams, or the default policy's "
                   "expected value (tabular engine only).")
@click.option("--engine", type=click.Choice([*ENGINES, "kernel"]), default="auto",
              show_default=True, metavar="[auto|factored|tabular|numpy]",
              help="tabular: compiled search on the enumerated model; factored: compiled "
                   "DESPOT on packed states (nothing enumerated); numpy: array planners; "
                   "auto: tabular when a capped count of the reachable states finishes "
                   "within 1 s, else factored.")
@click.option("--true-state", type=click.Choice(["belief", "init"]), default="belief",
              show_default=True,
              help="Each episode's hidden start state: drawn from :init-belief with the "
                   "episode's seeded Generator, or the problem's :init.")
@click.option("--search-observe", type=click.Choice(["relevant", "all"]), default="relevant",
              show_default=True,
              help="Factored DESPOT: the readings its search branches on; relevant: only those "
                   "about atoms uncertain in b0 that a positive reward's condition mentions; "
                   "all: every reading (the belief update always uses every reading).")
@click.option("--merge-noise/--no-merge-noise", default=True, show_default=True,
              help="Factored DESPOT: a reading that the same ground rule reports in every "
                   "scenario of a node does not split the node.")
@click.option("--debug", is_flag=True, help="DESPOT: fail on a lower > upper bound violation.")
@click.option("--r-max", type=FiniteFloat(-MAX_MAGNITUDE, MAX_MAGNITUDE), default=None,
              help="Reward bound for --upper trivial.")
@click.option("--c", "c", type=FiniteFloat(0.0, MAX_MAGNITUDE), default=10.0, show_default=True,
              help="POMCP exploration constant.")
@click.option("--n-init", type=count(0, MAX_COUNT), default=0, show_default=True,
              help="POMCP: pseudo-visits of a new action node (0: untried actions first).")
@click.option("--v-init", type=FiniteFloat(-MAX_MAGNITUDE, MAX_MAGNITUDE), default=0.0, show_default=True,
              help="POMCP: value of those pseudo-visits.")
@click.option("--horizon", type=count(1, MAX_DEPTH), default=90, show_default=True,
              help="Horizon of --solver exact.")
@click.option("--belief", type=click.Choice(["auto", "exact", "particle"]), default="auto",
              show_default=True, help="Belief filter: exact when small (auto), exact, particle.")
@particles_option()
@dialect_option
@json_option("Print the configuration and the summary as one JSON object.")
@click.option("--verbose", is_flag=True,
              help="Print every step, with the probabilities of the uncertain facts.")
@show_states_option
@click.option("--progress/--no-progress", default=None,
              help="Show progress on stderr (default: when stderr is a terminal).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="local: episodes in this process; dask: spread over a "
              "Dask cluster, the same episodes (docs/scale.md)")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="the Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, else a LocalCluster)")
@FORMAT_OPTION
@click.pass_context
def run(ctx, domain, problem, solver, episodes, seed, budget, time_per_move, trials, gamma,
        max_steps, K, D, rollout_depth, lambda_, xi, upper, rollout, lower, engine, true_state,
        search_observe, merge_noise, debug, r_max,
        c, n_init, v_init, horizon, belief, particles, dialect, as_json, verbose, show_states,
        progress, executor, scheduler, fmt):
    from popddl.belief.display import describe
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
    config = _configuration(ctx, solver=solver, budget=f"{chosen.kind}:{chosen.amount:g}")
    with _Progress(progress, episodes) as bar:
        bar.phase("loading and compiling the model")
        model = _load(domain, problem, dialect, fmt)
        gamma = _file_discount(model, gamma, _given(ctx, "gamma"))
        config["discount"] = gamma
        if solver != "exact":
            engine = resolve_engine(model, engine, solver)
            config["engine"] = engine
            for name in ("search_observe", "merge_noise"):
                if _given(ctx, name) and (engine != "factored" or solver != "despot"):
                    flag = "--" + name.replace("_", "-")
                    raise click.UsageError(f"{flag} needs --engine factored and the DESPOT "
                                           f"solver (this run: --engine {engine}, --solver "
                                           f"{solver})")
            if engine == "factored" and belief == "auto":
                size = getattr(model.initial_belief(), "support_size", None)
                if size is not None and size() > FACTORED_EXACT_LIMIT:
                    belief = "particle"
        bar.phase(f"preparing {solver}")
        factory = make_planner(model, solver, gamma=gamma, time_per_move=fields["time_per_move"],
                               trials=fields["trials"], clock=fields["clock"], depth=D,
                               scenarios=K, rollout_depth=rollout_depth, lambda_=lambda_, xi=xi,
                               upper=upper, rollout=rollout, r_max=r_max, c=c,
                               horizon=horizon, seed=seed, debug=debug, engine=engine,
                               lower=lower, n_init=n_init, v_init=v_init,
                               search_observe=search_observe, merge_noise=merge_noise)
        bar.phase("episodes")

        def on_step(tr):
            bar.step(tr.episode, tr.step)
            if verbose:
                bar.echo(f"episode {tr.episode} step {tr.step}: {tr.action_name} -> "
                         f"{tr.observation_name}, reward {tr.reward:g}, "
                         f"plan {tr.planning_time * 1000:.1f} ms")
                belief_now = getattr(tr, "belief_object", None)
                if belief_now is not None:
                    bar.echo("  belief: " + describe(belief_now, model, top=show_states))
                else:
                    bar.echo(f"  belief: {tr.belief}")

        def on_warning(text):
            bar.echo(text, err=True)

        from popddl.bench.executors import make_executor, run_model_episodes

        with make_executor(executor, None, scheduler) as pool:
            # dask: the same episodes (same seeds), spread over the cluster's workers
            spread = run_episodes if executor == "local" else partial(run_model_episodes, pool)
            summary, _ = spread(model, factory, episodes=episodes, seed=seed, gamma=gamma,
                                max_steps=max_steps,
                                belief=belief if solver != "exact" else "exact",
                                particles=particles, on_step=on_step, on_warning=on_warning,
                                true_state=true_state)
    if as_json:
        click.echo(json.dumps({"config": config, **summary.to_json()}))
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


def _configuration(ctx: click.Context, **resolved) -> dict:
    """Every option as parsed (so options added later are recorded too), the resolved
    defaults and the popddl version: enough to re-run the same experiment."""
    from importlib.metadata import PackageNotFoundError, version

    names = {"K": "scenarios", "D": "depth", "gamma": "discount", "lambda_": "lambda"}
    config = {names.get(k, k): v for k, v in ctx.params.items()
              if k not in ("as_json", "verbose", "progress", "show_states")}
    config.update(resolved)
    try:
        config["popddl_version"] = version("popddl")
    except PackageNotFoundError:  # running from a source tree
        config["popddl_version"] = None
    return config


class _Progress:
    """Rich progress on stderr: the phase (model, planner), then episodes and the step."""

    def __init__(self, enabled: bool | None, episodes: int):
        from rich.console import Console

        self.console = Console(stderr=True)
        self.enabled = self.console.is_terminal if enabled is None else enabled
        self.episodes = episodes
        self.progress = None
        self.task = None

    def __enter__(self):
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self.progress = Progress(SpinnerColumn(), TextColumn("{task.description}"),
                                     BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                     console=self.console, transient=True)
            self.progress.__enter__()
            self.task = self.progress.add_task("starting", total=self.episodes)
        return self

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
        return False

    def phase(self, text: str) -> None:
        if self.progress is not None:
            self.progress.update(self.task, description=text)

    def step(self, episode: int, step: int) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=episode,
                                 description=f"episode {episode + 1}/{self.episodes}, "
                                             f"step {step}")

    def echo(self, text: str, err: bool = False) -> None:
        if self.progress is not None:
            self.progress.console.print(text, markup=False, highlight=False, soft_wrap=True)
        else:
            click.echo(text, err=err)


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


@click.command(help="Solve a small model exactly: the optimal value of the initial belief. "
                    "DOMAIN may hold the problem too (one combined file).")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False), required=False)
@click.option("--exact", is_flag=True, default=True,
              help="The exact method (the default, and at present the only one; accepted for "
                   "compatibility): finite-horizon value iteration over reachable beliefs, or "
                   "with --horizon inf (the default for .pomdp/.pomdpx files) HSVI to a proven "
                   "tolerance.")
@click.option("--horizon", "horizon_text", default=None,
              help="Steps, or inf for the infinite discounted horizon  [default: 90 for "
                   "PDDL, inf for .pomdp/.pomdpx]")
@click.option("--discount", "gamma", type=DISCOUNT, default=0.95,
              show_default=True, help="Discount (a .pomdp/.pomdpx file's own by default).")
@click.option("--tolerance", type=FiniteFloat(0.0, MAX_MAGNITUDE, lo_open=True), default=1e-3,
              show_default=True, help="Infinite horizon: stop when upper - lower <= this.")
@click.option("--max-seconds", type=FiniteFloat(0.0, MAX_MAGNITUDE, lo_open=True), default=600.0,
              show_default=True, help="Infinite horizon: give up (bounds still printed).")
@dialect_option
@json_option("Print the value and the proven bounds (or horizon) as one JSON object.")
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
