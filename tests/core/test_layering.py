"""The packages of ``src/popddl`` import one way, and never take another package's privates.

An AST walk over every module reads each static ``import`` and ``from ... import``
(top-level ones and those inside functions alike; relative ones resolved), maps it to the
top-level package it comes from and goes to (``learn``, ``llm``, ``bench``, ...; a module
directly under ``popddl`` such as ``diagnostics.py`` is a package of its own), and checks:

- no circle between packages (``learn -> llm -> learn``);
- no cross-package private import: a ``_name`` or a ``_module`` taken from another package
  (inside one package, modules may share their privates);
- the intended floors (``FORBIDDEN``): e.g. ``learn`` never imports ``llm``, ``bench`` or
  ``tabletop``, and ``llm`` never imports ``bench``.

Every failure names the offending file:line. Lookups by name (``importlib`` with a
``"module:function"`` string, as the learning-backend and bench-method registries do) are
not imports: what they name is checked to exist by :func:`test_the_registries_name_real_functions`.
The intended graph is drawn in ``docs/architecture.md``.
"""

from __future__ import annotations

import ast
import importlib
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "popddl"

# package -> packages it must never import (directly; a circle is caught separately)
FORBIDDEN = {
    "diagnostics": {"*"},
    "util": {"*"},
    "learn": {"llm", "bench", "tabletop", "cli"},
    "llm": {"bench", "cli"},
    "tabletop": {"bench", "llm", "learn", "cli"},
    "execution": {"bench", "llm", "learn", "tabletop", "cli"},
    "model": {"lang", "ground", "solvers", "belief", "learn", "llm", "bench", "cli"},
    "solvers": {"lang", "ground", "learn", "llm", "bench", "tabletop", "cli"},
    "belief": {"lang", "ground", "learn", "llm", "bench", "tabletop", "cli"},
    "bench": {"cli"},
}
ALLOWED_FOR_STAR = {"util": {"diagnostics"}}  # "*" = every other package but these


@dataclass(frozen=True)
class Import:
    file: str  # relative to src/popddl
    line: int
    source: str  # the importing package
    target: str  # the imported package
    module: str  # dotted module imported from
    names: tuple[str, ...]  # names taken (empty for ``import x``)

    @property
    def where(self) -> str:
        return f"src/popddl/{self.file}:{self.line}"

    def text(self) -> str:
        if self.names:
            return f"from {self.module} import {', '.join(self.names)}"
        return f"import {self.module}"


def package_of(rel: Path) -> str:
    """The top-level package of a file under src/popddl (``diagnostics`` for diagnostics.py)."""
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _module_name(rel: Path) -> list[str]:
    parts = ["popddl", *rel.with_suffix("").parts]
    return parts[:-1] if parts[-1] == "__init__" else parts


def imports_of(root: Path) -> list[Import]:
    """Every static import from one popddl package into another, anywhere in a module."""
    out = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        source = package_of(rel)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        here = _module_name(rel)
        is_package = rel.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    parts = alias.name.split(".")
                    if parts[0] == "popddl" and len(parts) > 1:
                        out.append(Import(str(rel), node.lineno, source, parts[1], alias.name, ()))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here if is_package else here[:-1]
                    base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                    parts = base + (node.module.split(".") if node.module else [])
                else:
                    parts = node.module.split(".") if node.module else []
                if not parts or parts[0] != "popddl":
                    continue
                names = tuple(a.name for a in node.names)
                if len(parts) == 1:  # from popddl import learn, bench
                    for name in names:
                        out.append(Import(str(rel), node.lineno, source, name, "popddl", (name,)))
                    continue
                out.append(Import(str(rel), node.lineno, source, parts[1], ".".join(parts), names))
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(imports: list[Import]) -> list[str]:
    """``file:line: ...`` for every ``_name`` or ``_module`` taken from another package."""
    bad = []
    for imp in imports:
        if imp.target == imp.source:
            continue
        modules = [p for p in imp.module.split(".")[2:] if _private(p)]
        names = [n for n in imp.names if _private(n)]
        if modules or names:
            what = ", ".join([*(f"module {m}" for m in modules), *names])
            bad.append(f"{imp.where}: {imp.source} takes {what} from {imp.target} "
                       f"({imp.text()})")
    return bad


def package_graph(imports: list[Import]) -> dict[str, dict[str, list[Import]]]:
    graph: dict[str, dict[str, list[Import]]] = defaultdict(lambda: defaultdict(list))
    for imp in imports:
        if imp.target != imp.source:
            graph[imp.source][imp.target].append(imp)
    return graph


def circles(graph) -> list[list[str]]:
    """The strongly connected components with more than one package (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, {})):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    nodes = set(graph) | {w for v in graph for w in graph[v]}
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def circle_report(graph) -> list[str]:
    """One message per circle, with every import that keeps it closed (file:line)."""
    msgs = []
    for comp in circles(graph):
        members = set(comp)
        lines = [f"import circle between packages {' <-> '.join(comp)}:"]
        for a in comp:
            for b in sorted(graph[a]):
                if b in members:
                    for imp in graph[a][b]:
                        lines.append(f"  {imp.where}: {a} -> {b} ({imp.text()})")
        msgs.append("\n".join(lines))
    return msgs


def forbidden_report(graph, forbidden=FORBIDDEN) -> list[str]:
    bad = []
    packages = set(graph) | {w for v in graph for w in graph[v]}
    for source, banned in forbidden.items():
        if "*" in banned:
            banned = packages - {source} - ALLOWED_FOR_STAR.get(source, set())
        for target in sorted(banned & set(graph.get(source, {}))):
            for imp in graph[source][target]:
                bad.append(f"{imp.where}: {source} must not import {target} ({imp.text()})")
    return bad


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return imports_of(SRC)


def test_no_import_circle_between_packages(imports):
    msgs = circle_report(package_graph(imports))
    assert not msgs, "\n".join(msgs)


def test_no_private_name_or_module_taken_from_another_package(imports):
    bad = private_imports(imports)
    assert not bad, "cross-package private imports:\n" + "\n".join(bad)


def test_the_floors_import_in_their_direction(imports):
    bad = forbidden_report(package_graph(imports))
    assert not bad, "imports against the intended direction:\n" + "\n".join(bad)


def test_the_registries_name_real_functions():
    """The by-name lookups that replace imports (learning backends, LLM bench methods, the
    endpoint check) must point at something that exists."""
    from popddl.bench import methods
    from popddl.learn.backend import BACKENDS, LearningBackend

    targets = list(BACKENDS.values())
    for m in methods.METHODS.values():
        if m.planner == "llm":
            assert m.prepare_hook and m.trial_hook, m.id
            targets += [m.prepare_hook, m.trial_hook]
    targets.append(":".join(methods._LLM_ENDPOINT_CHECK))
    for target in targets:
        module, _, attr = target.partition(":")
        assert callable(getattr(importlib.import_module(module), attr)), target
    offline = importlib.import_module(BACKENDS["offline"].split(":")[0])
    assert isinstance(offline.OfflineBackend(), LearningBackend)


# -- the checker itself, on a small tree ---------------------------------------------------


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "popddl"
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root


def test_the_checker_finds_circles_privates_and_wrong_directions(tmp_path):
    root = _tree(tmp_path, {
        "learn/__init__.py": "",
        "learn/backend.py": "def get():\n    from popddl.llm.stages import Backend\n",
        "learn/offline.py": "X = 1\n",
        "llm/__init__.py": "",
        "llm/stages.py": "from popddl.learn import offline\nfrom popddl.learn.offline import _helper\n",
        "llm/other.py": "import popddl.bench._impl\nfrom . import stages\nfrom ..learn import _x\n",
        "bench/__init__.py": "",
        "bench/_impl.py": "",
        "diagnostics.py": "",
    })
    imports = imports_of(root)
    graph = package_graph(imports)
    msgs = circle_report(graph)
    assert len(msgs) == 1 and "learn <-> llm" in msgs[0]
    assert "src/popddl/learn/backend.py:2: learn -> llm" in msgs[0]  # inside a function
    assert "src/popddl/llm/stages.py:1: llm -> learn" in msgs[0]
    bad = private_imports(imports)
    assert any(b.startswith("src/popddl/llm/stages.py:2: llm takes _helper from learn")
               for b in bad)
    assert any(b.startswith("src/popddl/llm/other.py:1: llm takes module _impl from bench")
               for b in bad)
    assert any(b.startswith("src/popddl/llm/other.py:3: llm takes _x from learn")
               for b in bad)  # a relative import, resolved
    assert len(bad) == 3  # same-package "from . import stages" is fine
    wrong = forbidden_report(graph)
    assert "src/popddl/learn/backend.py:2: learn must not import llm" in wrong[0]
    assert any("llm must not import bench" in w for w in wrong)


def test_the_checker_passes_a_one_way_tree(tmp_path):
    root = _tree(tmp_path, {
        "learn/__init__.py": "from popddl.learn.backend import get\n",
        "learn/backend.py": "from popddl.diagnostics import PopddlError\n",
        "llm/__init__.py": "",
        "llm/stages.py": "from popddl.learn.backend import get\nfrom popddl.llm import _own\n",
        "llm/_own.py": "",
        "diagnostics.py": "from __future__ import annotations\n",
    })
    imports = imports_of(root)
    graph = package_graph(imports)
    assert circle_report(graph) == [] and private_imports(imports) == []
    assert forbidden_report(graph) == []
    assert dict(graph["llm"]).keys() == {"learn"} and dict(graph["learn"]).keys() == {"diagnostics"}
