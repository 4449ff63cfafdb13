import numpy as np
import pytest

from popddl.tabletop.state import WorldState


@pytest.fixture
def scene() -> WorldState:
    """Cups block both drawers, the box on the green top, one block in each drawer."""
    return WorldState.build(
        {
            "pink_cup": "front:yellow_drawer",
            "green_cup": "front:green_drawer",
            "blue_block": "in:green_drawer",
            "red_block": "in:yellow_drawer",
            "black_box": "top:green_drawer",
        },
        liquid=["pink_cup"],
    )


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
