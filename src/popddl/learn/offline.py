"""The offline backend: every stage as a deterministic algorithm over structured data.

Where the paper asks an LLM for a judgement (goal from the instruction, which quantified
constraint matters, whether a rare effect is a perception glitch, the intent of a look) this
backend applies a fixed, documented rule (see ``docs/learning.md``). Each stage lives in its
own module; this class only names them for the pipeline:

====================  ==================================================================
stage                 module
====================  ==================================================================
1 concepts            :mod:`popddl.learn.concepts`
2 grounding           :mod:`popddl.learn.grounding`
3 reconstruction      :mod:`popddl.learn.reconstruction`
4 operators           :mod:`popddl.learn.operators`
5 review              :mod:`popddl.learn.review`
6 observability       :mod:`popddl.learn.observability`
7 observation model   :mod:`popddl.learn.observation_model`
====================  ==================================================================

Shared by several stages: the per-episode arrays (:mod:`popddl.learn.readings`), the
perceiver's misreading rates (:mod:`popddl.learn.misreading`), literals over an action's
arguments (:mod:`popddl.learn.lifting`) and the statistics (:mod:`popddl.learn.evidence`).
"""

from __future__ import annotations

from popddl.learn.artifacts import (
    Concepts,
    Grounding,
    Observability,
    ObservationModel,
    Operators,
    Reconstruction,
    Review,
)
from popddl.learn.backend import Episodes
from popddl.learn.concepts import learn_concepts
from popddl.learn.grounding import ground_episodes
from popddl.learn.observability import decide_observability
from popddl.learn.observation_model import learn_observation_model
from popddl.learn.operators import learn_operators
from popddl.learn.options import LearnOptions
from popddl.learn.reconstruction import reconstruct
from popddl.learn.review import review_operators


class OfflineBackend:
    """:class:`popddl.learn.backend.LearningBackend` with every stage offline."""

    name = "offline"

    def concepts(self, episodes: Episodes, options: LearnOptions) -> Concepts:
        return learn_concepts(episodes, options)

    def grounding(self, episodes: Episodes, concepts: Concepts, options: LearnOptions) -> Grounding:
        return ground_episodes(episodes, concepts, options)

    def reconstruction(
        self, grounding: Grounding, concepts: Concepts, options: LearnOptions
    ) -> Reconstruction:
        return reconstruct(grounding, concepts, options)

    def operators(
        self,
        grounding: Grounding,
        reconstruction: Reconstruction,
        concepts: Concepts,
        options: LearnOptions,
    ) -> Operators:
        return learn_operators(grounding, reconstruction, concepts, options)

    def review(
        self,
        grounding: Grounding,
        reconstruction: Reconstruction,
        operators: Operators,
        concepts: Concepts,
        options: LearnOptions,
    ) -> Review:
        return review_operators(grounding, reconstruction, operators, concepts, options)

    def observability(
        self, grounding: Grounding, review: Review, concepts: Concepts, options: LearnOptions
    ) -> Observability:
        return decide_observability(grounding, review, concepts, options)

    def observation(
        self,
        grounding: Grounding,
        review: Review,
        observability: Observability,
        concepts: Concepts,
        options: LearnOptions,
    ) -> ObservationModel:
        return learn_observation_model(grounding, review, observability, concepts, options)
