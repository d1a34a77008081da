"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest

from baselines.milp.constructive import constructive_start
from baselines.milp.synthetic import small_instance


@pytest.fixture(scope="module")
def small_milp():
    """The scaled-down section V instance at N = 6, R = 1950 m, and its constructive start
    ``(positions (7, 2, 3), velocities (6, 2, 3))``."""
    inst = small_instance(6, 1950.0)
    return inst, constructive_start(inst)
