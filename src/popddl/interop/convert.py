"""Conversions between PO-PDDL, ``.pomdp`` and POMDPX (``popddl convert``)."""

from __future__ import annotations

from pathlib import Path

from popddl.diagnostics import Diagnostic, error
from popddl.interop import detect_format, is_pomdp_file, read_factored

TARGETS = ("po-pddl", "pomdp", "pomdpx")


def source_spec(inputs: list[str], target: str, fmt: str, dialect: str, gamma: float | None,
                limit: int):
    """``(spec, warnings)``: the inputs as a :class:`FactoredPOMDP`.

    A ``.pomdp``/``.pomdpx`` file is read as it is; PDDL files are grounded and
    enumerated (the states reachable from b0), factored by mutex groups for POMDPX.
    """
    domain = inputs[0]
    problem = inputs[1] if len(inputs) > 1 else None
    if len(inputs) > 2:
        raise error("F091", "too many inputs", file=inputs[2],
                    expected="one .pomdp/.pomdpx file, or DOMAIN [PROBLEM]",
                    found=f"{len(inputs)} files")
    if is_pomdp_file(domain, problem, fmt):
        spec = read_factored(domain, fmt)
        if gamma is not None:
            spec.discount = gamma
        return spec, list(spec.diagnostics)
    from popddl.ground import load_model
    from popddl.interop.from_model import factored_spec, flat_model

    model = load_model(domain, problem, dialect=dialect)
    g = 0.95 if gamma is None else gamma
    name = Path(problem or domain).stem
    if target == "pomdpx":
        spec = factored_spec(model, g, limit=limit, source=problem or domain, name=name)
    else:
        spec = flat_model(model, g, limit=limit, source=problem or domain, name=name)
    notes = list(spec.diagnostics if target == "pomdpx" else spec.spec.diagnostics)
    if gamma is None:
        notes.append(Diagnostic("warning", "F062", "PO-PDDL has no discount; 0.95 written "
                                "(give --discount)", file=domain))
    return spec, notes


def convert(inputs: list[str], target: str, out: str, fmt: str = "auto",
            dialect: str = "auto", gamma: float | None = None, limit: int = 20_000):
    """Write the conversion; returns ``(written paths, warnings)``. Nothing is written
    unless the whole conversion succeeded (each file is replaced atomically)."""
    from popddl.util.io import atomic_write_text

    if target not in TARGETS:
        raise error("F092", "unknown target format", expected=" | ".join(TARGETS),
                    found=target)
    src_kind = detect_format(inputs[0], fmt)
    if target == "po-pddl":
        from popddl.lang.writer import write

        if src_kind == "pddl":
            from popddl.lang import load

            d, p, diags = load(inputs[0], inputs[1] if len(inputs) > 1 else None,
                               dialect=dialect)
            warnings = [x for x in diags if not x.is_error]
        else:
            spec, warnings = source_spec(inputs, target, fmt, dialect, gamma, limit)
            from popddl.interop.pddl_out import to_pddl

            d, p, more = to_pddl(spec)
            warnings += more
        texts = {Path(out) / "domain.pddl": write(d)}
        if p is not None:
            texts[Path(out) / "problem.pddl"] = write(p)
    elif target == "pomdp":
        from popddl.interop.factored import flatten
        from popddl.interop.pomdp import write_pomdp_text

        spec, warnings = source_spec(inputs, target, fmt, dialect, gamma, limit)
        flat = spec if src_kind == "pddl" else flatten(spec)
        spec = flat.spec
        if len(spec.states) > 1 or any(v.observed for v in spec.states):
            warnings.append(Diagnostic(
                "warning", "F063", f"{len(spec.states)} state variables flattened into "
                f"{flat.num_states} states (and observations into {flat.num_observations})",
                file=inputs[0]))
        texts = {Path(out): write_pomdp_text(flat, comment=f"converted by popddl from "
                                             f"{' '.join(Path(x).name for x in inputs)}")}
    else:
        from popddl.interop.pomdpx import write_pomdpx_text

        spec, warnings = source_spec(inputs, target, fmt, dialect, gamma, limit)
        texts = {Path(out): write_pomdpx_text(
            spec, description=f"converted by popddl from "
                              f"{' '.join(Path(x).name for x in inputs)}")}
    for path, text in texts.items():
        atomic_write_text(path, text)
    return list(texts), warnings
