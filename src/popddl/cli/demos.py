"""``popddl demos``: generate, validate and replay demonstration datasets."""

from __future__ import annotations

import time
from dataclasses import replace

import click

from popddl.cli.options import FiniteFloat, seed_option


@click.group("demos")
def demos() -> None:
    """Generate or inspect demonstration datasets."""


@demos.command("generate")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="Dataset folder to write (new, empty, or an earlier dataset).")
@seed_option("Seed of the simulation (a non-negative integer).")
@click.option("--scale", default=1.0, show_default=True, type=FiniteFloat(0.0, 10_000.0, lo_open=True),
              help="Multiply the 29-episode dataset (10, 100, 1000 for scaling runs; at most 10000).")
def generate(out: str, seed: int, scale: float) -> None:
    """Simulate the paper's 29 demonstrations (x SCALE) and write them to OUT."""
    from popddl.dataset import load_dataset
    from popddl.tabletop.demos import generate_dataset

    started = time.perf_counter()
    count = generate_dataset(out, seed=seed, scale=scale)
    elapsed = time.perf_counter() - started
    if count <= 2000:
        data = load_dataset(out)
        click.echo(f"wrote {count} episodes, {data.num_steps} steps "
                   f"({data.num_failures} failed attempts) to {out} in {elapsed:.2f} s")
    else:
        click.echo(f"wrote {count} episodes to {out} in {elapsed:.2f} s")


@demos.command("validate")
@click.argument("directory", type=click.Path(exists=True, file_okay=False))
def validate(directory: str) -> None:
    """Load DIRECTORY strictly and print its counts."""
    from popddl.dataset import load_dataset

    data = load_dataset(directory)
    with_scene = sum(1 for e in data if e.has_scene_data)
    click.echo(f"{directory}: {len(data)} episodes, {data.num_steps} steps, "
               f"{data.num_failures} failed attempts, {with_scene} with scene data")
    for group, count in data.groups().items():
        click.echo(f"  {group}: {count}")


@demos.command("replay")
@click.argument("directory", type=click.Path(exists=True, file_okay=False))
@seed_option("The seed the dataset was generated with.")
def replay(directory: str, seed: int) -> None:
    """Re-run every episode's actions in the world and compare with the recorded outcomes."""
    from popddl.dataset import load_dataset
    from popddl.diagnostics import Diagnostic, PopddlError
    from popddl.tabletop.demos import replay_episode

    data = load_dataset(directory)
    problems = []
    for index, (episode, path) in enumerate(zip(data.episodes, data.paths, strict=True)):
        # only `demos generate` output can be re-simulated: episode k comes from seed and k
        if episode.episode_name != f"episode{index}" or not episode.has_scene_data:
            problems.append(Diagnostic(
                "error", "B405", "not an episode of a generated dataset", file=str(path),
                breadcrumb=(episode.episode_name,),
                expected=f"episode{index} with scene data, as popddl demos generate writes it",
                found=episode.episode_name + ("" if episode.has_scene_data else " without scene data")))
            continue
        try:
            differences = replay_episode(episode, seed, index)
        except PopddlError as exc:  # an edited action text the world cannot run
            problems.extend(replace(d, file=d.file or str(path),
                                    breadcrumb=d.breadcrumb or (episode.episode_name,))
                            for d in exc.diagnostics)
            continue
        for text in differences:
            problems.append(Diagnostic("error", "B406", text, file=str(path),
                                       breadcrumb=(episode.episode_name,)))
    if problems:
        foreign = len({d.file for d in problems if d.code == "B405"})
        differ = len({d.file for d in problems if d.code != "B405"})
        if differ:
            problems.append(Diagnostic(
                "error", "B406", f"{differ} of {len(data)} episodes do not replay with seed {seed}",
                file=str(directory), expected="the seed the dataset was generated with, unedited files"))
        if foreign:
            problems.append(Diagnostic(
                "error", "B405", f"{foreign} of {len(data)} episodes are not from popddl demos generate",
                file=str(directory), expected="a dataset written by popddl demos generate"))
        raise PopddlError(problems)
    click.echo(f"{len(data)} episodes replay to their recorded outcomes (seed {seed})")
