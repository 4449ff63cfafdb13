"""Learning a PO-PDDL domain from demonstrations (paper, section 4).

``learn(dataset_dir, out, options)`` runs the staged pipeline (:mod:`popddl.learn.pipeline`)
with a backend (:mod:`popddl.learn.backend`; the deterministic offline backend is
:mod:`popddl.learn.offline`) and writes ``domain.pddl``, ``report.json``, the initial-state
prior and every stage's JSON output in the run directory. ``analyze`` compares two domains.
"""

from popddl.learn.artifacts import STAGES
from popddl.learn.options import LearnOptions
from popddl.learn.pipeline import VARIANTS, LearnResult, learn, learn_dataset

__all__ = ["STAGES", "VARIANTS", "LearnOptions", "LearnResult", "learn", "learn_dataset"]
