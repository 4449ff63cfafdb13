"""Suite-wide settings: how the tests are spread over pytest-xdist's workers.

The suite runs on every core (``-n auto --dist loadgroup`` in pyproject.toml). Numba compiles
each kernel once per worker process, and on a fresh clone (empty cache) the factored kernels
alone take several minutes to compile. So every test that calls them goes into one group,
run by one worker, and that group is put first so its compile overlaps the rest of the suite
on the other workers instead of ending it.
"""

from __future__ import annotations

import pytest

# The test files whose tests run the compiled factored kernels (solvers/factored_kernels.py).
FACTORED_KERNEL_FILES = (
    "tests/solvers/test_factored.py",
    "tests/solvers/test_relaxed_rollout.py",
)


def _in_factored_group(item: pytest.Item) -> bool:
    path = item.nodeid.split("::", 1)[0]
    return path in FACTORED_KERNEL_FILES


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    first, rest = [], []
    for item in items:
        if _in_factored_group(item):
            item.add_marker(pytest.mark.xdist_group("factored-kernels"))
            first.append(item)
        else:
            rest.append(item)
    items[:] = first + rest
