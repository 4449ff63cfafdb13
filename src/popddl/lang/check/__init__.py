"""The checker: a separate pass over the AST that returns every diagnostic it finds.

Parsing succeeds on anything grammatical (a learner may build partial models); this pass
says what is wrong with a domain and problem, each diagnostic with a ``C`` code, a span and a
breadcrumb. Codes (stable; docs/language.md lists them with examples):

C001 undeclared type            C002 undeclared predicate       C003 undeclared observable
C004 undeclared constant/object C005 wrong number of arguments  C006 argument of wrong type
C007 unbound variable           C008 unused variable            C009 problem names another domain
C010 duplicate declaration      C011 cyclic type hierarchy      C012 observable used as state
C013 predicate in a distribution C014 construct not allowed here C015 unknown numeric fluent
C016 argument type broader than the parameter's (warning)       C017 fluent of the other dialect
C018 :last-action names no action C019 duplicate requirement   C020 negative probability
C021 probability above 1        C022 weights sum far from 1     C023 no positive weight
C024 hint: weights sum well below 1, the file may be PPDDL      C025 duplicate :init atom
C026 probabilistic :init in PO-PDDL C027 :init-belief in PPDDL C028 goal-reward without goal
C029 PO-PDDL problem without :init or :init-belief              C030 belief factor not summing to 1
C031 belief factors overlap     C032 belief factor overlaps a certain fact
C033 contradictory certain facts C035 belief row sets an atom true and false
C036 repeated belief row        C037 empty oneof
C038 :init outside the support of :init-belief (warning)       C039 hint: :init-belief omits
facts that :init makes true                                     C040 outcome sets an atom true and false
C050 observation rules can emit contradictory values            C060 hint: marker predicates

This package is the checker's entry point: :func:`check`, :func:`analyze`, :func:`load` and
:func:`errors_only` live here, with :class:`_Checker`, which combines one mixin per kind of
check and runs them in order. The rooms:

- :mod:`popddl.lang.check.base`: shared state, reporting, the type hierarchy, atom keys.
- :mod:`popddl.lang.check.declarations`: types, constants, predicates, observables (C001, C010,
  C011, C015, C019, C060).
- :mod:`popddl.lang.check.formulas`: terms, atoms, conditions, effects, distributions, reward
  fluents (C002-C008, C012-C017).
- :mod:`popddl.lang.check.probabilities`: weights and probabilities (C020-C024).
- :mod:`popddl.lang.check.actions`: action schemas and observation rules (C010, C014, C018).
- :mod:`popddl.lang.check.conflicts`: contradictory outcomes and observation rules (C040, C050).
- :mod:`popddl.lang.check.problem`: the problem, ``:init``, goal, metric (C009, C010, C019,
  C025-C029).
- :mod:`popddl.lang.check.belief`: ``:init-belief`` and its agreement with ``:init``
  (C030-C039).

A new check goes into the room of its kind, as a method of that room's mixin; ``_Checker.run``
calls the entry methods (``declarations``, ``actions_``, ``observations_``, ``problem_``),
which reach the other rooms' methods through ``self``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

from popddl.diagnostics import Diagnostic, PopddlError, has_errors
from popddl.lang import ast
from popddl.lang.check.actions import ActionChecks
from popddl.lang.check.base import REWARD_FLUENTS, TOLERANCE, WELL_BELOW
from popddl.lang.check.belief import BeliefChecks
from popddl.lang.check.conflicts import ConflictChecks
from popddl.lang.check.declarations import DeclarationChecks
from popddl.lang.check.formulas import FormulaChecks
from popddl.lang.check.probabilities import ProbabilityChecks
from popddl.lang.check.problem import ProblemChecks
from popddl.lang.parser import detect_dialect, parse_file

__all__ = ["REWARD_FLUENTS", "TOLERANCE", "WELL_BELOW", "analyze", "check", "errors_only", "load"]


class _Checker(DeclarationChecks, FormulaChecks, ProbabilityChecks, ActionChecks, ConflictChecks,
               ProblemChecks, BeliefChecks):
    """The checker: every room's checks, run in order over a domain (and its problem)."""

    def run(self) -> list[Diagnostic]:
        self._objects: set[str] = set()
        self.declarations()
        self.actions_()
        self.observations_()
        if self.problem is not None:
            self.problem_()
        return self.out


# ---------------------------------------------------------------------------------------
# Public API


def _order(d: Diagnostic):
    return (d.file or "", d.line or 0, d.column or 0)


def check(domain: ast.Domain, problem: ast.Problem | None = None) -> list[Diagnostic]:
    """Every diagnostic of ``domain`` (and ``problem``), errors and warnings, in file order."""
    out = _Checker(domain, problem).run()
    return sorted(out, key=_order)


def _pick(defs, kind, name, path, word):
    found = [d for d in defs if isinstance(d, kind)]
    if name is not None:
        named = [d for d in found if d.name == name]
        if named:
            return named[0], []
    if not found:
        return None, []
    notes = []
    if len(found) > 1:
        notes.append(
            Diagnostic(
                "warning",
                "C010",
                f"{path} holds {len(found)} {word} definitions; using '{found[0].name}'",
                file=str(path),
                line=found[0].span.line if found[0].span else None,
                column=found[0].span.column if found[0].span else None,
            )
        )
    return found[0], notes


def analyze(
    domain_path: str | Path, problem_path: str | Path | None = None, dialect: str = "auto"
) -> tuple[ast.Domain | None, ast.Problem | None, list[Diagnostic]]:
    """Like :func:`load` but never raises for bad input: what could be read, and every
    diagnostic (parse errors included)."""
    diags: list[Diagnostic] = []
    try:
        dfile = parse_file(domain_path, dialect=dialect)
    except PopddlError as exc:
        return None, None, list(exc.diagnostics)
    diags.extend(dfile.diagnostics)
    pfile = None
    if problem_path is not None:
        try:
            pfile = parse_file(problem_path, dialect=dialect)
        except PopddlError as exc:
            diags.extend(exc.diagnostics)
            pfile = ast.PddlFile((), path=str(problem_path))
        else:
            diags.extend(pfile.diagnostics)
    problems = (pfile or dfile).problems
    wanted = problems[0].domain_name if len(problems) == 1 else None
    domain, notes = _pick(dfile.definitions, ast.Domain, wanted, domain_path, "domain")
    diags.extend(notes)
    if domain is None:
        diags.append(
            Diagnostic(
                "error",
                "C070",
                "no domain definition in this file",
                file=str(domain_path),
                line=1,
                column=1,
                expected="'(define (domain NAME) ...)'",
                found="only problem definitions" if dfile.definitions else "no definition",
            )
        )
        return None, None, sorted(diags, key=_order)
    problem = None
    if pfile is not None or dfile.problems:
        source = pfile if pfile is not None else dfile
        where = problem_path or domain_path
        problem, notes = _pick(source.definitions, ast.Problem, None, where, "problem")
        diags.extend(notes)
        if problem is None and not has_errors(diags):
            diags.append(
                Diagnostic(
                    "error",
                    "C071",
                    "no problem definition in this file",
                    file=str(where),
                    line=1,
                    column=1,
                    expected="'(define (problem NAME) ...)'",
                    found="only domain definitions" if source.definitions else "no definition",
                )
            )
        if problem is not None and dialect == "auto" and problem.dialect != domain.dialect:
            own, why = detect_dialect(problem)
            if own is not None and own != domain.dialect:
                sp = problem.span
                diags.append(
                    Diagnostic(
                        "warning",
                        "P103",
                        f"dialect of problem '{problem.name}': it follows its "
                        f"domain ({domain.dialect}) although it shows {why}",
                        file=sp.file if sp else None,
                        line=sp.line if sp else None,
                        column=sp.column if sp else None,
                        breadcrumb=(f"problem '{problem.name}'",),
                    )
                )
            problem = replace(problem, dialect=domain.dialect)
    diags.extend(check(domain, problem))
    diags.sort(key=_order)
    return domain, problem, diags


def load(
    domain_path: str | Path, problem_path: str | Path | None = None, dialect: str = "auto"
) -> tuple[ast.Domain, ast.Problem | None, list[Diagnostic]]:
    """Parse and check a domain (and problem) file; raise :class:`PopddlError` on errors.

    The domain file may also hold the problem (mdpsim style); then it is used when no
    problem path is given. The problem takes the domain's dialect unless ``dialect`` is
    given. Returns the warnings and hints with the trees.
    """
    domain, problem, diags = analyze(domain_path, problem_path, dialect)
    if has_errors(diags) or domain is None:
        raise PopddlError(diags)
    return domain, problem, diags


def errors_only(diagnostics: Iterable[Diagnostic]) -> list[Diagnostic]:
    return [d for d in diagnostics if d.is_error]

