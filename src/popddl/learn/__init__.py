"""Learning a PO-PDDL domain from demonstrations (paper, section 4).

``learn(dataset_dir, out, options)`` runs the staged pipeline (:mod:`popddl.learn.pipeline`)
with a backend (:mod:`popddl.learn.backend`, which finds backends by name; the
deterministic offline backend is :mod:`popddl.learn.offline`, one module per stage:
``concepts``, ``grounding``, ``reconstruction``, ``operators``, ``review``,
``observability``, ``observation_model``) and writes ``domain.pddl``, ``report.json``, the
initial-state prior and every stage's JSON output in the run directory. ``analyze``
compares two domains. Nothing here imports :mod:`popddl.llm`, which builds on this package.
"""

from popddl.learn.artifacts import STAGES
from popddl.learn.options import LearnOptions
from popddl.learn.pipeline import VARIANTS, LearnResult, learn, learn_dataset

__all__ = ["STAGES", "VARIANTS", "LearnOptions", "LearnResult", "learn", "learn_dataset"]
