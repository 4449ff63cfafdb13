"""``popddl run`` (simulate episodes with a planner) and ``popddl solve`` (exact value)."""

from __future__ import annotations

import json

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
                 scenarios: int, rollout_depth: int, lambda_: float, xi: float,
                 upper: str, rollout: str, r_max, c: float, horizon: int, seed: int,
                 debug: bool = False, engine: str = "auto", lower: str = "rollout",
                 n_init: int = 0, v_init: float = 0.0):
    """A planner factory for :func:`popddl.solvers.simulate.run_episodes`.

    ``engine``: ``tabular`` (old name ``kernel``) runs DESPOT / POMCP in
    :mod:`popddl.solvers.kernels` on the model's tabular form (enumerable models with at
    most 2 million reachable states), ``factored`` DESPOT on packed states
    (:mod:`popddl.solvers.factored`, nothing enumerated), ``numpy`` the array planners on
    the protocol, ``auto`` as :func:`resolve_engine`. ``upper``: ``auto`` (``mdp`` on the
    tabular and numpy engines, ``relaxed`` on the factored one), ``mdp``, ``relaxed``
    (factored only) or ``trivial``.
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
    engine = resolve_engine(model, engine, solver)
    if upper == "auto":
        upper = "relaxed" if engine == "factored" else "mdp"
    if engine == "factored":
        return _factored_planner(model, solver, policy, gamma=gamma, time_per_move=time_per_move,
                                 trials=trials, depth=depth, scenarios=scenarios,
                                 rollout_depth=rollout_depth, lambda_=lambda_, xi=xi,
                                 upper=upper, r_max=r_max, debug=debug, lower=lower, c=c,
                                 n_init=n_init, v_init=v_init)
    if upper == "relaxed":
        raise click.UsageError("--upper relaxed needs --engine factored")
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


def _factored_planner(model, solver, policy, *, gamma, time_per_move, trials, depth, scenarios,
                      rollout_depth, lambda_, xi, upper, r_max, debug, lower, c=10.0,
                      n_init=0, v_init=0.0):
    from popddl.solvers.despot import DespotConfig
    from popddl.solvers.factored import FactoredArrays, FactoredDespot, FactoredPomcp

    arrays = FactoredArrays(model)
    if solver == "pomcp":
        from popddl.solvers.pomcp import PomcpConfig

        pcfg = PomcpConfig(c=c, depth=depth, gamma=gamma, time_per_move=time_per_move,
                           trials=trials, n_init=n_init, v_init=v_init)
        return lambda: FactoredPomcp(model, pcfg, policy, arrays=arrays)
    if upper == "mdp":
        raise click.UsageError("--upper mdp enumerates the states; with --engine factored use "
                               "--upper relaxed or trivial")
    if lower != "rollout":
        raise click.UsageError("--lower expected needs the tabular engine")
    cfg = DespotConfig(K=scenarios, D=depth, rollout_depth=rollout_depth, lambda_=lambda_,
                       xi=xi, gamma=gamma, time_per_move=time_per_move, trials=trials,
                       debug=debug)
    return lambda: FactoredDespot(model, cfg, policy, upper=upper, r_max=r_max, arrays=arrays)


@click.command(help="Simulate episodes with a planner, the model acting as the environment.")
@click.argument("domain", type=click.Path(exists=True, dir_okay=False))
@click.argument("problem", type=click.Path(exists=True, dir_okay=False))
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
@click.option("--upper", type=click.Choice(["auto", "mdp", "relaxed", "trivial"]), default="auto",
              show_default=True,
              help="DESPOT upper bound; auto: mdp on the tabular/numpy engines, relaxed on "
                   "the factored one.")
@click.option("--rollout", type=click.Choice(["blind", "random"]), default="blind",
              show_default=True, help="Default policy: best blind action or random.")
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
def run(domain, problem, solver, episodes, seed, time_per_move, trials, gamma, max_steps, D,
        K, rollout_depth, lambda_, xi, upper, rollout, lower, engine, true_state, debug, r_max,
        c, n_init, v_init, horizon, belief, particles, dialect, as_json, verbose):
    from popddl.solvers.simulate import run_episodes

    if time_per_move is not None and trials is not None:
        raise click.UsageError("give --time-per-move or --trials, not both")
    if time_per_move is None and trials is None:
        time_per_move = 1.0
    model = _load(domain, problem, dialect)
    if solver != "exact":
        engine = resolve_engine(model, engine, solver)
        if engine == "factored" and belief == "auto":
            size = getattr(model.initial_belief(), "support_size", None)
            if size is not None and size() > FACTORED_EXACT_LIMIT:
                belief = "particle"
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
                              on_warning=on_warning, true_state=true_state)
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
