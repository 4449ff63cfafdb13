"""The PO-PDDL language front end: text <-> AST, and the checker.

``parse_text``/``parse_file`` read domains and problems (PO-PDDL, the paper's appendix
dialect, PPDDL), ``check`` returns every diagnostic of a domain (and problem), ``load``
does both for files, ``write`` gives canonical text back.
"""

from popddl.lang import ast
from popddl.lang.check import check, load
from popddl.lang.parser import parse_domain, parse_file, parse_problem, parse_text
from popddl.lang.writer import write, write_file

__all__ = [
    "ast",
    "check",
    "load",
    "parse_domain",
    "parse_file",
    "parse_problem",
    "parse_text",
    "write",
    "write_file",
]
