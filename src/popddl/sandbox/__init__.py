"""An OS-level sandbox for model-written programs (the pomdp_coder* baseline).

Every program runs in its own fresh child interpreter (``python -I -S``: isolated mode, no
``site``, standard library only), with an empty environment, an empty throwaway directory
as its root (``chroot`` where allowed) and working directory, resource limits, a new
network namespace where the OS allows one, root dropped, and a PEP 578 audit hook that
refuses every audited operation once set-up is over. The parent talks to it over pipes in
length-prefixed JSON frames and checks everything it gets back. See ``docs/llm.md``,
section "Sandbox", for the design, the limits and what holds where namespaces are missing.
"""

from __future__ import annotations

from popddl.sandbox.process import (
    DEFAULT_LIMITS,
    Limits,
    SandboxedProgram,
    SandboxStartError,
    default_limits,
)

__all__ = ["DEFAULT_LIMITS", "Limits", "SandboxStartError", "SandboxedProgram",
           "default_limits", "notice", "probe"]

_PROBE = "def sample_initial_state(rng):\n    return {}\n" \
         "def sample_next_state(s, a, rng):\n    return s\n" \
         "def sample_observation(s, a, rng):\n    return {'positive': [], 'negative': []}\n" \
         "def reward(s, a, n):\n    return 0.0\n"


def probe(limits: Limits | None = None) -> dict:
    """The layers a child gets on this machine (starts and stops one child)."""
    program = SandboxedProgram(_PROBE, [], limits)
    try:
        return program.layers
    finally:
        program.close()


def notice(method: str = "pomdp-coder") -> str:
    """One line for the bench: where the method's model-written code runs."""
    try:
        layers = probe()
    except SandboxStartError as exc:
        return f"{method}: model-written code runs in the sandbox, which cannot start: {exc}"
    net = str(layers.get("netns", "unknown"))
    root = "an empty chroot" if str(layers.get("chroot", "")).startswith("yes") \
        else "a throwaway directory"
    return (f"{method}: model-written code runs in the sandbox (a fresh interpreter per "
            f"program, empty environment, {root}, audit hook; network namespace: {net}; "
            f"{default_limits().describe()}; see docs/llm.md#sandbox)")
