"""The backend interface: one method per learning stage, and the backends by name.

The offline backend (:mod:`popddl.learn.offline`) implements every stage with deterministic
algorithms over the structured scene data. An LLM backend implements the same methods by
prompting for the same JSON artifacts; the pipeline (:mod:`popddl.learn.pipeline`) does not
care which one produced a stage's output, and it may mix them (e.g. LLM concepts and goals,
offline reconstruction), because every boundary is one of the models in
:mod:`popddl.learn.artifacts`.

Backends are registered by name as ``"module:factory"`` (:data:`BACKENDS`,
:func:`register_backend`) and imported only when :func:`get_backend` is asked for one, so
``learn/`` never imports the packages built on it: the ``llm`` backend lives in
:mod:`popddl.llm.stages`, which imports ``learn/``, never the reverse.
"""

from __future__ import annotations

import importlib
from typing import Protocol, runtime_checkable

from popddl.dataset.schema import EpisodeRecord
from popddl.learn.artifacts import (
    Concepts,
    Grounding,
    Observability,
    ObservationModel,
    Operators,
    Reconstruction,
    Review,
)
from popddl.learn.options import LearnOptions

Episodes = list[tuple[EpisodeRecord, str]]  # record and the file it came from


@runtime_checkable
class LearningBackend(Protocol):
    name: str

    def concepts(self, episodes: Episodes, options: LearnOptions) -> Concepts:
        """Stage 1: types, predicate schemas, operator interfaces and their kinds."""
        ...

    def grounding(self, episodes: Episodes, concepts: Concepts, options: LearnOptions) -> Grounding:
        """Stage 2: each step an operator with arguments; a goal per episode."""
        ...

    def reconstruction(
        self, grounding: Grounding, concepts: Concepts, options: LearnOptions
    ) -> Reconstruction:
        """Stage 3: effects, completed initial states, replayed trajectories, goal check."""
        ...

    def operators(
        self,
        grounding: Grounding,
        reconstruction: Reconstruction,
        concepts: Concepts,
        options: LearnOptions,
    ) -> Operators:
        """Stage 4: preconditions, effect modes with probabilities, rewards."""
        ...

    def review(
        self,
        grounding: Grounding,
        reconstruction: Reconstruction,
        operators: Operators,
        concepts: Concepts,
        options: LearnOptions,
    ) -> Review:
        """Stage 5: replay every step against the learned operators and revise."""
        ...

    def observability(
        self, grounding: Grounding, review: Review, concepts: Concepts, options: LearnOptions
    ) -> Observability:
        """Stage 6: which predicates are partially observable."""
        ...

    def observation(
        self,
        grounding: Grounding,
        review: Review,
        observability: Observability,
        concepts: Concepts,
        options: LearnOptions,
    ) -> ObservationModel:
        """Stage 7: passive, initial and active observation rules with likelihoods."""
        ...


# name -> "module:factory"; the factory takes no argument and returns a LearningBackend
BACKENDS: dict[str, str] = {
    "offline": "popddl.learn.offline:OfflineBackend",
    # every stage the paper gives a model; the endpoint comes from the LLM configuration
    # (environment or config file, see docs/llm.md)
    "llm": "popddl.llm.stages:default_backend",
}


def register_backend(name: str, target: str) -> None:
    """Make ``get_backend(name)`` call ``target`` (``"package.module:factory"``)."""
    module, sep, attr = target.partition(":")
    if not (module and sep and attr):
        raise ValueError(f"a backend target is 'module:factory', not {target!r}")
    BACKENDS[name] = target


def get_backend(name: str) -> LearningBackend:
    """A fresh backend registered as ``name``; its module is imported only now."""
    from popddl.learn.data import learn_error

    target = BACKENDS.get(name)
    if target is None:
        raise learn_error(
            "L002", "unknown learning backend", expected=" or ".join(BACKENDS), found=repr(name)
        )
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)()
