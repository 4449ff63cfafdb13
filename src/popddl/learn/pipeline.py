"""The learning pipeline: stages in order, each saved, resumable and timed.

Run directory layout::

    RUN_DIR/stages/01_concepts.json ... 07_observation.json   stage outputs
    RUN_DIR/domain.pddl            the learned domain (popddl.lang writer)
    RUN_DIR/initial_state_prior.json   reconstructed initial states + hidden-fact marginals
    RUN_DIR/report.json            counts, timings, revisions, which stages ran (and why not)

``from_stage=NAME`` reloads the saved outputs of the stages before NAME from RUN_DIR and runs
NAME and the later ones. ``extend=SOURCE_RUN`` adds the source run's grounded evidence to
the new dataset's, so operators already known get their statistics updated and unseen ones
are learned; the source run is only read.
"""

from __future__ import annotations

import gc
import json
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import BaseModel, ValidationError

from popddl.diagnostics import Diagnostic, PopddlError
from popddl.learn.artifacts import (
    RUN_STATUS,
    STAGE_MODELS,
    STAGES,
    Concepts,
    Grounding,
    ObservationModel,
    OperatorSpec,
    PredicateSpec,
    TypeSpec,
    mark_complete,
    mark_incomplete,
)
from popddl.learn.backend import LearningBackend, get_backend
from popddl.learn.data import learn_error, load_episodes
from popddl.learn.emit import build_domain
from popddl.learn.options import LearnOptions
from popddl.learn.support import support_report
from popddl.util.io import atomic_write_json, atomic_write_text

SCHEMA_VERSION = 1
SCENE_STAGES = ("reconstruction", "review", "observability", "observation")


def stage_path(run_dir: Path, name: str) -> Path:
    return run_dir / "stages" / f"{STAGES.index(name) + 1:02d}_{name}.json"


def save_stage(run_dir: Path, name: str, artifact: BaseModel) -> Path:
    # pydantic's own encoder: the large stages (thousands of episodes) stay cheap to save
    text = (
        f'{{"stage": "{name}", "schema_version": {SCHEMA_VERSION},\n"data": '
        + artifact.model_dump_json(indent=1)
        + "}\n"
    )
    return atomic_write_text(stage_path(run_dir, name), text)


def load_stage(run_dir: Path, name: str) -> BaseModel:
    path = stage_path(run_dir, name)
    if not path.is_file():
        raise learn_error(
            "L001",
            f"cannot resume: the saved output of stage '{name}' is missing",
            file=str(path),
            expected=f"a run directory where stage '{name}' has run",
            found="no file",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise learn_error(
            "L001", f"cannot read the saved stage output: {exc}", file=str(path)
        ) from None
    try:
        doc = json.loads(text)
    except RecursionError:  # the json module recurses per nesting level
        raise learn_error(
            "L001", "saved stage output is nested too deeply to read", file=str(path)
        ) from None
    except json.JSONDecodeError as exc:
        raise PopddlError(
            Diagnostic(
                "error",
                "L001",
                f"saved stage output is not valid JSON: {exc.msg}",
                file=str(path),
                line=exc.lineno,
                column=exc.colno,
            )
        ) from None
    if not isinstance(doc, dict) or doc.get("stage") != name or "data" not in doc:
        raise learn_error(
            "L001",
            "saved stage output has the wrong shape",
            file=str(path),
            expected=f'{{"stage": "{name}", "data": ...}}',
            found=str(doc)[:60],
        )
    try:
        return STAGE_MODELS[name].model_validate(doc["data"])
    except ValidationError as exc:
        first = exc.errors()[0]
        raise PopddlError(
            Diagnostic(
                "error",
                "L001",
                f"saved stage output does not match its schema: {first['msg']}",
                file=str(path),
                breadcrumb=tuple(str(x) for x in first["loc"]),
            )
        ) from None


@dataclass
class LearnResult:
    run_dir: Path
    domain_text: str
    report: dict
    artifacts: dict[str, BaseModel] = field(default_factory=dict)

    @property
    def domain_path(self) -> Path:
        return self.run_dir / "domain.pddl"

    @property
    def prior_path(self) -> Path | None:
        path = self.run_dir / "initial_state_prior.json"
        return path if path.is_file() else None


VARIANTS = {
    "full": {},
    "open-pass": {"open_pass": True},
    "no-active-obs": {"no_active_obs": True},
    "deterministic": {"deterministic": True},
}


def learn_dataset(
    dataset_dir: str | Path, out: str | Path, variant: str = "full", **options
) -> LearnResult:
    """The bench's entry point: learn one domain variant (the paper's method, its two
    ablations, or the deterministic UniDomain*-style baseline)."""
    if variant not in VARIANTS:
        raise learn_error(
            "L002", "unknown learning variant", expected=", ".join(VARIANTS), found=repr(variant)
        )
    return learn(dataset_dir, out, LearnOptions(**{**VARIANTS[variant], **options}))


def _domain_name(dataset_dir: Path, options: LearnOptions) -> str:
    if options.domain_name:
        base = options.domain_name
    else:
        base = "learned_" + (dataset_dir.resolve().name or "domain")
    base = re.sub(r"[^a-z0-9_\-]+", "_", base.lower()).strip("_-") or "learned"
    return base if base[0].isalpha() else "d_" + base


def _is_root(parent: str | None) -> bool:
    return parent in (None, "object")


def _merge_concepts(old: Concepts, new: Concepts) -> Concepts:
    """Union of two vocabularies; a parameter typed differently gets the common type."""
    from popddl.learn.concepts import TypeTree

    types = {t.name: t for t in old.types}
    for t in new.types:
        known = types.get(t.name)
        # text-only data gives a flat list of categories; scene data places them under
        # movable_item / fixed_item, and the predicates are typed by those parents, so the
        # more specific parent wins whichever run brought it
        if known is None or (_is_root(known.parent) and not _is_root(t.parent)):
            types[t.name] = t
    type_list = list(types.values())
    tree = TypeTree(type_list)

    def merge_sig(a: list[str], b: list[str]) -> list[str]:
        return [tree.lca([x, y]) for x, y in zip(a, b, strict=True)]

    preds = {p.name: p for p in old.predicates}
    for p in new.predicates:
        if p.name in preds:
            q = preds[p.name]
            preds[p.name] = PredicateSpec(name=p.name, param_types=merge_sig(q.param_types, p.param_types))
        else:
            preds[p.name] = p
    ops = {o.name: o for o in old.operators}
    for o in new.operators:
        if o.name in ops:
            q = ops[o.name]
            ops[o.name] = OperatorSpec(
                name=o.name,
                param_types=merge_sig(q.param_types, o.param_types),
                kind="perception" if "perception" in (q.kind, o.kind) else "manipulation",
                phrases=list(dict.fromkeys(q.phrases + o.phrases)),
            )
        else:
            ops[o.name] = o
    return Concepts(
        types=[TypeSpec(name=t.name, parent=t.parent) for t in type_list],
        categories={**old.categories, **new.categories},
        predicates=[preds[k] for k in sorted(preds)],
        operators=[ops[k] for k in sorted(ops)],
        has_scene_data=old.has_scene_data or new.has_scene_data,
    )


@contextmanager
def _fewer_collections():
    """Large datasets build millions of small objects that live until the run ends; the
    cyclic collector would rescan them again and again (superlinear time), so it runs less
    often while learning."""
    old = gc.get_threshold()
    gc.set_threshold(max(old[0], 200_000), max(old[1], 50), max(old[2], 50))
    try:
        yield
    finally:
        gc.set_threshold(*old)


def learn(
    dataset_dir: str | Path,
    out: str | Path,
    options: LearnOptions | None = None,
    *,
    from_stage: str | None = None,
    extend: str | Path | None = None,
    backend: LearningBackend | None = None,
) -> LearnResult:
    """Run the learning pipeline on ``dataset_dir`` and write the run directory ``out``.

    ``backend`` overrides ``options.backend`` with a ready object (e.g. an LLM backend with
    its client); it must implement :class:`popddl.learn.backend.LearningBackend`."""
    from popddl.learn.readings import clear_caches

    try:
        with _fewer_collections():
            return _learn(
                dataset_dir, out, options, from_stage=from_stage, extend=extend, backend=backend
            )
    except OSError as exc:
        # an unwritable or impossible run directory (or a disk that fills up): every file
        # is written atomically, so what exists is whole; say which path failed
        raise learn_error(
            "L004",
            f"cannot write the run directory: {exc.strerror or exc}",
            file=str(exc.filename or out),
            expected="a run directory that can be created and written",
            found=type(exc).__name__,
        ) from None
    finally:
        clear_caches()  # a long process (the bench) learns many runs: keep no episode alive


def _learn(
    dataset_dir: str | Path,
    out: str | Path,
    options: LearnOptions | None = None,
    *,
    from_stage: str | None = None,
    extend: str | Path | None = None,
    backend: LearningBackend | None = None,
) -> LearnResult:
    options = options or LearnOptions()
    run_dir = Path(out)
    dataset_dir = Path(dataset_dir)
    if from_stage is not None and from_stage not in STAGES:
        raise learn_error(
            "L002", "unknown stage", expected=", ".join(STAGES), found=repr(from_stage)
        )
    data_root = dataset_dir.resolve()
    if run_dir.resolve() == data_root or data_root in run_dir.resolve().parents:
        # the run's stages/ folder would read as a broken episode from then on
        raise learn_error(
            "L004",
            "the run directory must be outside the dataset folder",
            file=str(run_dir),
            expected=f"an --out that is not {dataset_dir} or inside it",
            found=str(run_dir),
        )
    if run_dir.is_dir() and not (run_dir / "stages").is_dir() and not (run_dir / "report.json").is_file():
        strangers = sorted(e.name for e in run_dir.iterdir()
                           if not e.name.startswith(".") and e.name != RUN_STATUS)
        if strangers:
            # a run writes domain.pddl and report.json: never over someone's own files
            raise learn_error(
                "L004",
                "refusing to write a run into a non-empty folder that is not a run directory",
                file=str(run_dir),
                expected="a new or empty folder, or an earlier run (with stages/)",
                found=f"{len(strangers)} other entries: " + ", ".join(strangers[:5]),
            )
    source_run = Path(extend) if extend is not None else None
    if source_run is not None:
        if not source_run.is_dir():
            raise learn_error(
                "L003",
                "run to extend not found",
                file=str(source_run),
                expected="a run directory written by popddl learn",
                found="no such directory",
            )
        if not stage_path(source_run, "concepts").is_file():
            raise learn_error(
                "L003",
                "the run to extend is not a learned run directory",
                file=str(source_run),
                expected=f"{stage_path(Path(), 'concepts')} inside it (written by popddl learn)",
                found="no saved stages",
            )
        if from_stage is not None:
            # extending merges the source run at the first two stages; resuming later
            # stages would silently ignore it
            raise learn_error(
                "L003",
                "--extend and --from-stage cannot be combined",
                file=str(source_run),
                expected="--extend (a fresh run over both datasets) or --from-stage (resume)",
                found=f"--extend {source_run} --from-stage {from_stage}",
            )
        if source_run.resolve() == run_dir.resolve():
            raise learn_error(
                "L003",
                "--extend must write a new run directory (the source run is never modified)",
                file=str(run_dir),
                expected="an --out different from the run being extended",
                found=str(source_run),
            )
    if backend is None:
        backend = get_backend(options.backend)
    elif not isinstance(backend, LearningBackend):
        raise learn_error(
            "L002",
            "backend does not implement the learning stages",
            expected="an object with the LearningBackend methods",
            found=type(backend).__name__,
        )
    start = STAGES.index(from_stage) if from_stage else 0
    timings: dict[str, float] = {}
    ran: list[str] = []
    reloaded: list[str] = []
    not_run: dict[str, str] = {}
    artifacts: dict[str, BaseModel] = {}
    episodes = None
    renamed: list[str] = []

    def need_episodes():
        nonlocal episodes
        if episodes is None:
            t0 = time.perf_counter()
            episodes = load_episodes(dataset_dir)
            timings["load"] = round(time.perf_counter() - t0, 6)
        return episodes

    for name in STAGES[:start]:
        if name in SCENE_STAGES and "concepts" in artifacts and not artifacts["concepts"].has_scene_data:
            continue  # a text-only run never had this stage; the loop below says why
        artifacts[name] = load_stage(run_dir, name)
        reloaded.append(name)
    mark_incomplete(run_dir)  # until mark_complete, the folder reads as incomplete
    # outputs of the stages about to run are stale: never leave one from an earlier run
    # behind for a later --from-stage to pick up
    for name in STAGES[start:]:
        stage_path(run_dir, name).unlink(missing_ok=True)

    scene = None
    for idx, name in enumerate(STAGES):
        if idx < start and not (name in SCENE_STAGES and scene is False):
            if name == "concepts":
                scene = artifacts[name].has_scene_data
            continue
        if name in SCENE_STAGES and scene is False:
            not_run[name] = (
                "the dataset has no scene data (no visual_state): without perceived states "
                "there is nothing to reconstruct, review or compare"
            )
            continue
        t0 = time.perf_counter()
        if name == "concepts":
            result = backend.concepts(need_episodes(), options)
            if source_run is not None:
                result = _merge_concepts(load_stage(source_run, "concepts"), result)
            scene = result.has_scene_data
        elif name == "grounding":
            result = backend.grounding(need_episodes(), artifacts["concepts"], options)
            if source_run is not None:
                old = load_stage(source_run, "grounding")
                taken = {e.name for e in old.episodes}
                fresh = []
                for e in result.episodes:
                    if e.name in taken:
                        k = 2
                        while f"{e.name}_{k}" in taken:
                            k += 1
                        renamed.append(f"{e.name} -> {e.name}_{k}")
                        e = e.model_copy(update={"name": f"{e.name}_{k}"})
                    taken.add(e.name)
                    fresh.append(e)
                result = Grounding(episodes=list(old.episodes) + fresh)
        elif name == "reconstruction":
            result = backend.reconstruction(artifacts["grounding"], artifacts["concepts"], options)
        elif name == "operators":
            result = backend.operators(
                artifacts["grounding"], artifacts.get("reconstruction"), artifacts["concepts"], options
            )
        elif name == "review":
            result = backend.review(
                artifacts["grounding"],
                artifacts["reconstruction"],
                artifacts["operators"],
                artifacts["concepts"],
                options,
            )
        elif name == "observability":
            result = backend.observability(
                artifacts["grounding"], artifacts["review"], artifacts["concepts"], options
            )
        else:
            result = backend.observation(
                artifacts["grounding"],
                artifacts["review"],
                artifacts["observability"],
                artifacts["concepts"],
                options,
            )
        timings[name] = round(time.perf_counter() - t0, 6)
        artifacts[name] = result
        save_stage(run_dir, name, result)
        ran.append(name)

    t0 = time.perf_counter()
    concepts: Concepts = artifacts["concepts"]
    final_ops = (artifacts["review"].operators if "review" in artifacts else artifacts["operators"].operators)
    observables = artifacts["observability"].observables if "observability" in artifacts else []
    observations: ObservationModel | None = artifacts.get("observation")
    domain = build_domain(
        _domain_name(dataset_dir, options),
        concepts,
        final_ops,
        observables,
        observations,
        options.observation_encoding,
    )
    text, diagnostics = write_and_check(domain)
    timings["output"] = round(time.perf_counter() - t0, 6)
    report = _report(
        artifacts, options, timings, ran, reloaded, not_run, diagnostics, source_run, renamed
    )
    report["backend"] = getattr(backend, "name", options.backend)
    usage = getattr(backend, "usage", None)
    if callable(usage):
        report["llm_usage"] = usage()
    if "review" in artifacts:
        atomic_write_json(run_dir / "initial_state_prior.json", initial_state_prior(artifacts))
        report["outputs"].append("initial_state_prior.json")
    else:  # no reconstructed states, no prior: do not leave an older run's behind
        (run_dir / "initial_state_prior.json").unlink(missing_ok=True)
    atomic_write_text(run_dir / "domain.pddl", text)
    atomic_write_json(run_dir / "report.json", report)
    mark_complete(run_dir)
    return LearnResult(run_dir=run_dir, domain_text=text, report=report, artifacts=artifacts)


def write_and_check(domain) -> tuple[str, list[Diagnostic]]:
    """Canonical text through the project's writer; the checker's verdict, when present."""
    from popddl.lang.writer import write

    try:
        text = write(domain)
    except ValueError as exc:  # e.g. a non-finite reward: a learner bug, never a traceback
        raise PopddlError(
            Diagnostic("error", "L900", f"the learned domain cannot be written: {exc}")
        ) from None
    diagnostics: list[Diagnostic] = []
    try:
        from popddl.lang import parse_text

        parsed = parse_text(text, file="domain.pddl").domains[0]
    except PopddlError as exc:  # our own output must read back: a bug, say so clearly
        raise PopddlError(
            [Diagnostic("error", "L900", "the learned domain does not parse back"), *exc.diagnostics]
        ) from None
    check = _checker()
    if check is not None:
        diagnostics = list(check(parsed))
        errors = [d for d in diagnostics if d.is_error]
        if errors:
            raise PopddlError(
                [Diagnostic("error", "L901", "the learned domain fails popddl check"), *errors]
            )
    return text, diagnostics


def _checker():
    try:
        from popddl.lang.check import check  # type: ignore[import-not-found]
    except ImportError:
        try:
            from popddl.lang import check  # type: ignore[attr-defined]
        except ImportError:
            return None
    if not callable(check):
        return getattr(check, "check", None)
    return check


def initial_state_prior(artifacts) -> dict:
    """The problem generator's empirical prior (read by popddl.problems.prior).

    ``initial_states``: each episode's reconstructed s_0 over its hidden facts (1/0, null
    where no evidence reached the fact and it was assumed false); ``facts``: each hidden
    fact's frequency of being true among the episodes that had evidence for it.
    """
    hidden = set(artifacts["observability"].observables) if "observability" in artifacts else set()
    states = []
    counts: dict[str, list[int]] = {}
    for traj in artifacts["review"].trajectories:
        true = set(traj.initial)
        row = {}
        for f in traj.facts:
            pred = f.split("(", 1)[0]
            if pred not in hidden:
                continue
            if traj.initial_source.get(f) == "default":
                row[f] = None
                continue
            v = int(f in true)
            row[f] = v
            c = counts.setdefault(f, [0, 0])
            c[0] += 1
            c[1] += v
        states.append(row)
    return {
        "hidden_predicates": sorted(hidden),
        "episodes": [t.name for t in artifacts["review"].trajectories],
        "initial_states": states,
        "facts": {f: round(p / n, 6) for f, (n, p) in sorted(counts.items())},
    }


def _report(artifacts, options, timings, ran, reloaded, not_run, diagnostics, source_run, renamed):
    concepts = artifacts["concepts"]
    grounding = artifacts.get("grounding")
    revisions = []
    unresolved = []
    for name in ("reconstruction", "operators", "review"):
        art = artifacts.get(name)
        if art is not None:
            revisions += [r.model_dump() for r in art.revisions]
    if "review" in artifacts:
        unresolved = [r.model_dump() for r in artifacts["review"].unresolved]
    ops = artifacts["review"].operators if "review" in artifacts else artifacts["operators"].operators
    report = {
        "backend": options.backend,
        "options": options.to_json(),
        "stages_run": ran,
        "stages_reloaded": reloaded,
        "stages_not_run": not_run,
        "extended_from": str(source_run) if source_run else None,
        "renamed_episodes": renamed,
        "timings_sec": timings,
        "total_sec": round(sum(timings.values()), 6),
        "counts": {
            "episodes": len(grounding.episodes) if grounding else 0,
            "steps": sum(len(e.steps) for e in grounding.episodes) if grounding else 0,
            "types": len(concepts.types),
            "predicates": len(concepts.predicates),
            "operators": len(ops),
            "perception_operators": sum(o.kind == "perception" for o in ops),
            "effect_modes": sum(len(o.modes) for o in ops),
            "observables": len(artifacts["observability"].observables)
            if "observability" in artifacts
            else 0,
            "observation_rules": len(artifacts["observation"].rules) if "observation" in artifacts else 0,
            "revisions": len(revisions),
            "unresolved": len(unresolved),
        },
        "operators": [
            {
                "name": o.name,
                "kind": o.kind,
                "instances": o.instances,
                "reward": o.reward,
                "success_probability": round(sum(m.probability for m in o.modes if m.success), 6),
                "modes": {m.label: m.probability for m in o.modes},
            }
            for o in ops
        ],
        "observables": artifacts["observability"].observables if "observability" in artifacts else [],
        "support": support_report(
            ops,
            artifacts["operators"].prior if "operators" in artifacts else None,
            artifacts.get("observation"),
        ),
        "observation_conditions": artifacts["observation"].conditions
        if "observation" in artifacts
        else {},
        "observation_replay": artifacts["observation"].replay if "observation" in artifacts else {},
        "revisions": revisions,
        "unresolved": unresolved,
        "check": [d.to_json() for d in diagnostics],
        "outputs": ["domain.pddl", "report.json", "stages/"],
    }
    return report
