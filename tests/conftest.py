"""Suite-wide settings: how the tests are spread over pytest-xdist's workers.

The suite runs on every core (``-n auto --dist loadgroup`` in pyproject.toml). Numba compiles
each kernel once per worker process, and on a fresh clone (empty cache) the factored kernels
alone take several minutes to compile. So every test that calls them goes into one group,
run by one worker, and that group is put first so its compile overlaps the rest of the suite
on the other workers instead of ending it. The tests of a file that builds a fixture once per
module (a learned run, a local model server, a Dask cluster) also stay together.
"""

from __future__ import annotations

import pytest

# The test files whose tests run the compiled factored kernels (solvers/factored_kernels.py).
FACTORED_KERNEL_FILES = (
    "tests/solvers/test_factored.py",
    "tests/solvers/test_goal_directed.py",
    "tests/solvers/test_relaxed_rollout.py",
)


_WIDE_SCOPES = ("class", "module", "package")


def _uses_a_wide_fixture(item: pytest.Item) -> bool:
    """Whether the test uses a fixture built once per class, module or package (a learned
    run, a model server, a cluster): its file then stays on one worker, so the fixture is
    built once."""
    info = getattr(item, "_fixtureinfo", None)
    for defs in getattr(info, "name2fixturedefs", {}).values():
        if defs and str(getattr(defs[-1], "scope", "")) in _WIDE_SCOPES:
            return True
    return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    first, rest = [], []
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        if path in FACTORED_KERNEL_FILES:
            item.add_marker(pytest.mark.xdist_group("factored-kernels"))
            first.append(item)
            continue
        if _uses_a_wide_fixture(item):
            item.add_marker(pytest.mark.xdist_group(path))
        rest.append(item)
    items[:] = first + rest
