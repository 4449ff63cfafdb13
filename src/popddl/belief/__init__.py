"""Beliefs over packed states: exact (enumerated support) and particle."""

from popddl.belief.common import Recovery, ZeroLikelihoodError, fact_filter, merge_duplicates
from popddl.belief.exact import ExactBelief
from popddl.belief.particle import ParticleBelief

__all__ = [
    "ExactBelief",
    "ParticleBelief",
    "Recovery",
    "ZeroLikelihoodError",
    "fact_filter",
    "merge_duplicates",
]
