"""The method registry: every planner the bench can evaluate, by id.

A method says which learned domain it plans with (``domain_variant``: the learner's full
pipeline, one of its ablations, its deterministic variant, or the world's true model) and
how it plans (``planner``: ``despot`` on the PO-PDDL belief, or ``det-mcts``: Monte Carlo tree
search over deterministic effects with the problem rebuilt from the current perception
every step, no observation model). LLM methods (VLM-Planner, pomdp_coder*) are registered
with ``needs_llm=True``: selecting one without a configured endpoint is a clear error. Their
implementation (:mod:`popddl.llm.methods`) is named here, ``"module:function"`` for the
preparation and the trial hook, and imported only when a run uses it: the bench imports no
LLM code, and the LLM package never imports the bench.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from popddl.diagnostics import Diagnostic, PopddlError


@dataclass(frozen=True)
class Method:
    id: str
    label: str
    domain_variant: str  # "full", "open-pass", "no-active-obs", "deterministic", "reference", "llm"
    planner: str  # "despot", "det-mcts", "llm"
    description: str
    needs_llm: bool = False
    # planner "llm": "module:function" of the preparation (once per run) and of one trial
    prepare_hook: str | None = None
    trial_hook: str | None = None


_LLM_PREPARE = "popddl.llm.methods:prepare_llm_method"
_LLM_TRIAL = "popddl.llm.methods:run_llm_trial"
# whether an LLM endpoint is configured (environment or config file, docs/llm.md)
_LLM_ENDPOINT_CHECK = ("popddl.llm.config", "endpoint_configured")

METHODS: dict[str, Method] = {
    m.id: m
    for m in (
        Method(
            "po-pddl",
            "PO-PDDL",
            "full",
            "despot",
            "learned PO-PDDL domain, DESPOT (K=500, D=50, rollout depth 20)",
        ),
        Method(
            "oracle",
            "Oracle",
            "reference",
            "despot",
            "the world's true model (upper reference), same DESPOT",
        ),
        Method(
            "det-pddl",
            "UniDomain*",
            "deterministic",
            "det-mcts",
            "deterministic fully observable PDDL (most frequent effect), re-planned from perception every step with MCTS",
        ),
        Method(
            "open-pass",
            "Open-Pass",
            "open-pass",
            "despot",
            "ablation: observables learned jointly with the fully observable model in one stage",
        ),
        Method(
            "no-active-obs",
            "No-ActiveObs",
            "no-active-obs",
            "despot",
            "ablation: active-perception operators modelled as passive observations",
        ),
        Method(
            "vlm-planner",
            "VLM-Planner",
            "llm",
            "llm",
            "a VLM picks the next action from image, history and demonstrations",
            needs_llm=True,
            prepare_hook=_LLM_PREPARE,
            trial_hook=_LLM_TRIAL,
        ),
        Method(
            "pomdp-coder",
            "pomdp_coder*",
            "llm",
            "llm",
            "LLM-written POMDP programs with coverage repair",
            needs_llm=True,
            prepare_hook=_LLM_PREPARE,
            trial_hook=_LLM_TRIAL,
        ),
    )
}

OFFLINE_METHODS = tuple(m for m, spec in METHODS.items() if not spec.needs_llm)


def _llm_configured() -> bool:
    module, attr = _LLM_ENDPOINT_CHECK
    try:
        endpoint_configured = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError):
        return False
    return endpoint_configured()


def resolve_methods(ids: list[str] | None) -> list[Method]:
    """Method specs for ``ids`` (default: every offline method); unknown ids list the valid ones."""
    if not ids:
        return [METHODS[m] for m in OFFLINE_METHODS]
    unknown = [i for i in ids if i not in METHODS]
    if unknown:
        raise PopddlError(
            Diagnostic(
                "error",
                "B001",
                f"unknown method id{'s' if len(unknown) > 1 else ''}: {', '.join(unknown)}",
                expected="one of " + ", ".join(METHODS),
                found=", ".join(unknown),
            )
        )
    out = [METHODS[i] for i in dict.fromkeys(ids)]
    for m in out:
        if m.needs_llm and not _llm_configured():
            raise PopddlError(
                Diagnostic(
                    "error",
                    "B002",
                    f"method '{m.id}' needs an LLM endpoint and none is configured",
                    expected="an endpoint (OPENAI_API_KEY, or POPDDL_LLM_BASE_URL for a local server; see docs/llm.md), or one of the offline methods "
                    + ", ".join(OFFLINE_METHODS),
                    found="no endpoint",
                )
            )
    return out
