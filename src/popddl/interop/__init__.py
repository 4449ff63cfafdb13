"""Standard POMDP formats in and out: Cassandra ``.pomdp`` and POMDPX.

``load_any(paths, fmt="auto")`` is the one entry point of the commands: a ``.pomdp`` or
``.pomdpx`` file stands where ``DOMAIN PROBLEM`` stand (chosen by extension or ``fmt``).
See docs/formats.md.
"""

from __future__ import annotations

FORMATS = ("auto", "pddl", "pomdp", "pomdpx")


def detect_format(path: str | None, fmt: str = "auto") -> str:
    """``pomdp``, ``pomdpx`` or ``pddl`` for a file name (``fmt`` wins unless ``auto``)."""
    if fmt != "auto":
        return fmt
    low = (path or "").lower()
    if low.endswith(".pomdpx"):
        return "pomdpx"
    if low.endswith(".pomdp"):
        return "pomdp"
    return "pddl"


def read_factored(path: str, fmt: str = "auto"):
    """A :class:`popddl.interop.factored.FactoredPOMDP` from a ``.pomdp`` or POMDPX file."""
    kind = detect_format(path, fmt)
    if kind == "pomdp":
        from popddl.interop.pomdp import read_pomdp

        return read_pomdp(path)
    if kind == "pomdpx":
        from popddl.interop.pomdpx import read_pomdpx

        return read_pomdpx(path)
    raise ValueError(f"{path}: not a .pomdp or .pomdpx file")


def is_pomdp_file(domain: str | None, problem: str | None = None, fmt: str = "auto") -> bool:
    """True when the command's first argument is a ``.pomdp``/``.pomdpx`` file."""
    from popddl.diagnostics import error

    kind = detect_format(domain, fmt)
    if kind == "pddl":
        return False
    if problem is not None:
        raise error("F091", f"a .{kind} file is a whole model: give it alone", file=problem,
                    expected=f"one .{kind} file", found="a second file")
    return True


def load_any(domain: str, problem: str | None = None, fmt: str = "auto", dialect: str = "auto"):
    """The model the commands plan on: a flat tabular model for ``.pomdp``/``.pomdpx``
    (:class:`popddl.interop.factored.FlatModel`), else the compiled PO-PDDL model."""
    if is_pomdp_file(domain, problem, fmt):
        from popddl.interop.factored import flatten

        return flatten(read_factored(domain, fmt))
    from popddl.ground import load_model

    return load_model(domain, problem, dialect=dialect)


def as_pddl(domain: str, problem: str | None = None, fmt: str = "auto"):
    """``(domain_ast, problem_ast, warnings)``: PO-PDDL for a ``.pomdp``/``.pomdpx`` file."""
    from popddl.interop.pddl_out import to_pddl

    spec = read_factored(domain, fmt)
    d, p, warnings = to_pddl(spec)
    return d, p, [*spec.diagnostics, *warnings]


def analyze_any(domain: str, problem: str | None = None, fmt: str = "auto",
                dialect: str = "auto"):
    """``popddl check``'s reader: like :func:`popddl.lang.check.analyze` (never raises for
    bad input), a ``.pomdp``/``.pomdpx`` file read and checked as its PO-PDDL form."""
    from popddl.diagnostics import PopddlError
    from popddl.lang.check import analyze, check

    try:
        if not is_pomdp_file(domain, problem, fmt):
            return analyze(domain, problem, dialect=dialect)
        spec = read_factored(domain, fmt)
        from popddl.interop.pddl_out import to_pddl

        d, p, warnings = to_pddl(spec)
    except PopddlError as exc:
        return None, None, list(exc.diagnostics)
    warnings = [w for w in warnings if w.code != "F061"]  # the discount is kept here
    return d, p, [*spec.diagnostics, *warnings, *check(d, p)]


def load_task_any(domain: str, problem: str | None = None, fmt: str = "auto",
                  dialect: str = "auto", config=None):
    """``popddl ground``'s loader: the ground task of PDDL files or of a ``.pomdp``/``.pomdpx``
    file's PO-PDDL form."""
    from popddl.ground import load_task

    if not is_pomdp_file(domain, problem, fmt):
        return load_task(domain, problem, dialect, config)
    import time

    from popddl.diagnostics import PopddlError, has_errors
    from popddl.ground import ground
    from popddl.lang.check import check

    t0 = time.perf_counter()
    d, p, warnings = as_pddl(domain, None, fmt)
    diags = check(d, p)
    if has_errors(diags):
        raise PopddlError(diags)
    task = ground(d, p, config)
    task.timings = {"read+check": time.perf_counter() - t0, **task.timings}
    warnings = [w for w in warnings if w.code != "F061"]
    task.diagnostics = [*warnings, *diags, *task.diagnostics]
    return task
