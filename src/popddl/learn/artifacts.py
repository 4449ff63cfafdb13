"""Typed stage outputs, saved as JSON in the run directory.

Every stage of the learning pipeline (paper, section 4) reads and writes one of these
models. They hold only JSON-friendly values (strings, numbers, lists, maps) so that an LLM
backend can produce the same objects from a prompt, a person can inspect or edit them, and
a run can resume from any stage (``--from-stage``) by reloading the earlier ones.

Conventions: a ground fact is the string ``pred(a,b)`` (as in the dataset), a lifted
literal names operator parameters ``?arg0 ...`` or rule variables ``?obs0 ...``.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

OperatorKind = Literal["manipulation", "perception"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---------------------------------------------------------------------------------------
# Stage 1: concepts


class TypeSpec(_Model):
    name: str
    parent: str = "object"


class PredicateSpec(_Model):
    name: str
    param_types: list[str]


class OperatorSpec(_Model):
    """An operator interface: a name and a typed signature, no precondition or effect."""

    name: str
    param_types: list[str]
    kind: OperatorKind
    phrases: list[str] = Field(default_factory=list)  # lifted phrases, e.g. "open {0} on the left"


class Concepts(_Model):
    types: list[TypeSpec]
    categories: dict[str, str]  # object name -> category, over the whole dataset
    predicates: list[PredicateSpec]
    operators: list[OperatorSpec]
    has_scene_data: bool


# ---------------------------------------------------------------------------------------
# Stage 2: goal and action grounding


class GroundLiteral(_Model):
    fact: str
    value: bool


class GroundStep(_Model):
    index: int
    text: str
    operator: str
    args: list[str]
    kind: OperatorKind
    failed: bool
    duration: Optional[float] = None
    visual: Optional[dict[str, Optional[int]]] = None  # perceived state after the step


class EpisodeGrounding(_Model):
    name: str
    instruction: str
    source: str
    objects: dict[str, str]
    initial_visual: Optional[dict[str, Optional[int]]] = None
    steps: list[GroundStep]
    goal: list[GroundLiteral]
    goal_rule: str = ""


class Grounding(_Model):
    episodes: list[EpisodeGrounding]


# ---------------------------------------------------------------------------------------
# Stage 3: trajectory reconstruction


class Revision(_Model):
    stage: str
    episode: Optional[str] = None
    step: Optional[int] = None
    kind: str
    detail: str
    # the steps ("episode:step") whose evidence caused a revision that is not about one step
    steps: list[str] = Field(default_factory=list)


class EpisodeTrajectory(_Model):
    name: str
    facts: list[str]  # the episode's ground-fact universe, in a fixed order
    initial: list[str]  # facts true in s_0
    initial_source: dict[str, Literal["observed", "backward", "default"]]
    effects: list[list[GroundLiteral]]  # effects[t-1] = effect of step t
    states: list[list[str]]  # states[t] = facts true in s_t, t = 0..T
    unexplained: list[str] = Field(default_factory=list)  # "step t: fact a->b"
    goal: list[GroundLiteral] = Field(default_factory=list)  # after goal-consistency revision


class Reconstruction(_Model):
    episodes: list[EpisodeTrajectory]
    revisions: list[Revision] = Field(default_factory=list)
    # predicate -> [condition predicate, argument positions]: the readings' misreading rates
    # are split by this atom (chosen by a likelihood-ratio test; see docs/learning.md)
    conditions: dict[str, list] = Field(default_factory=dict)


# ---------------------------------------------------------------------------------------
# Stage 4 and 5: stochastic operators, domain review


class LiftedLiteral(_Model):
    predicate: str
    args: list[str]
    value: bool


class QuantifiedConstraint(_Model):
    """``(forall (?v - var_type) (not (predicate ... ?v ... param ...)))``."""

    var_type: str
    predicate: str
    var_position: int
    param: str  # "?argK" at the other position
    support: int = 0  # demonstrated states where the blocking situation occurs


class Mode(_Model):
    label: str  # success_0, fail_0, ...
    success: bool
    effect: list[LiftedLiteral]
    count: int
    probability: float


class OperatorModel(_Model):
    name: str
    param_types: list[str]
    kind: OperatorKind
    precondition: list[LiftedLiteral]
    constraints: list[QuantifiedConstraint]
    modes: list[Mode]
    reward: Optional[float]
    instances: int
    mean_duration: Optional[float]


class StepMode(_Model):
    episode: str
    step: int
    operator: str
    mode: str


class Operators(_Model):
    operators: list[OperatorModel]
    step_modes: list[StepMode]
    revisions: list[Revision] = Field(default_factory=list)
    # the Beta prior on failure probability behind the posterior-mean mode probabilities
    prior: dict = Field(default_factory=dict)


class Review(_Model):
    operators: list[OperatorModel]
    trajectories: list[EpisodeTrajectory]
    revisions: list[Revision]
    unresolved: list[Revision]
    checked_steps: int


# ---------------------------------------------------------------------------------------
# Stage 6 and 7: partial observability, observation model


class PredicateObservability(_Model):
    predicate: str
    readings: int
    unknown: int
    contradictions: int
    rate: float
    observable: bool
    reason: str = ""


class Observability(_Model):
    method: Literal["contradiction", "open-pass"]
    threshold: float
    min_contradictions: int
    predicates: list[PredicateObservability]
    observables: list[str]  # predicate names that get an obs_<pred>
    # perception operator -> [predicate, *pattern]: the fact its looks are meant to reveal
    intents: dict[str, list[str]] = Field(default_factory=dict)


class ObservationRuleSpec(_Model):
    name: str
    kind: Literal["passive", "active", "init"]
    operator: Optional[str]  # None for init
    predicate: str
    pattern: list[str]  # the predicate's arguments: ?argK or ?obsK
    var_types: dict[str, str]  # every variable used -> type
    context: list[LiftedLiteral]  # successor-state literals the operator establishes
    truth: bool  # the rule's condition: the predicate holds (True) or not
    # a state literal over the observed fact's arguments that the evidence says changes the
    # likelihoods (e.g. (open ?d) for a block in a drawer); emitted in every encoding
    condition: list[LiftedLiteral] = Field(default_factory=list)
    p_positive: float  # Z(obs+ | truth, a)
    p_unreported: float = 0.0  # Z(no report | truth, a); Z(obs- | truth, a) is the rest
    samples: int


class ObservationModel(_Model):
    rules: list[ObservationRuleSpec]
    skipped: list[str] = Field(default_factory=list)
    # predicate -> the condition chosen for its passive rules, with the test's figures
    conditions: dict[str, dict] = Field(default_factory=dict)
    # rule group -> the empirical-Bayes pooling strength and pooled distribution
    pooling: dict[str, dict] = Field(default_factory=dict)
    # the replay of every reading against the rules (samples, zero-likelihood ones)
    replay: dict = Field(default_factory=dict)


# ---------------------------------------------------------------------------------------
# Saved stage file


STAGES: tuple[str, ...] = (
    "concepts",
    "grounding",
    "reconstruction",
    "operators",
    "review",
    "observability",
    "observation",
)

STAGE_MODELS: dict[str, type[BaseModel]] = {
    "concepts": Concepts,
    "grounding": Grounding,
    "reconstruction": Reconstruction,
    "operators": Operators,
    "review": Review,
    "observability": Observability,
    "observation": ObservationModel,
}


# ---------------------------------------------------------------------------------------
# Run-folder status: is this folder one complete run, or one being (or once) rewritten?

RUN_STATUS = "run-status.json"
# What the last stage writes; an interrupted rerun must not leave an earlier run's behind.
FINAL_OUTPUTS = ("domain.pddl", "report.json", "initial_state_prior.json")


def mark_incomplete(run_dir) -> None:
    """Say, before a run changes anything in ``run_dir``, that the folder is being written;
    remove the previous run's final outputs, so that an interruption leaves a folder that
    reads as incomplete, never as a mix of two runs."""
    import datetime as _dt
    from pathlib import Path

    from popddl.util.io import atomic_write_json

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run_dir / RUN_STATUS, {
        "complete": False,
        "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "meaning": "popddl learn is writing this folder, or was interrupted while writing "
                   "it: its stages and outputs are not one complete run",
    })
    for name in FINAL_OUTPUTS:
        (run_dir / name).unlink(missing_ok=True)


def mark_complete(run_dir) -> None:
    """Say that ``run_dir`` now holds one complete run (the last write of a run)."""
    import datetime as _dt
    from pathlib import Path

    from popddl.util.io import atomic_write_json

    run_dir = Path(run_dir)
    atomic_write_json(run_dir / RUN_STATUS, {
        "complete": True,
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "outputs": [n for n in FINAL_OUTPUTS if (run_dir / n).is_file()],
    })


def run_complete(run_dir) -> bool | None:
    """True for a complete run, False for one being written or interrupted, None for a
    folder without a status (a run from before the status file existed, or no run)."""
    import json
    from pathlib import Path

    path = Path(run_dir) / RUN_STATUS
    try:
        return bool(json.loads(path.read_text(encoding="utf-8")).get("complete"))
    except (OSError, ValueError, AttributeError):
        return None
