"""Demonstration datasets: the schema (:mod:`.schema`) and the strict loader (:mod:`.load`)."""

from popddl.dataset.load import Dataset, load_dataset, load_episode, natural_key
from popddl.dataset.schema import EpisodeRecord, StepRecord

__all__ = ["Dataset", "EpisodeRecord", "StepRecord", "load_dataset", "load_episode", "natural_key"]
