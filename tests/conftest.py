"""Shared fixtures: the embedded paper scenario and small, fast variants of it."""

from __future__ import annotations

import pytest

from isci.scenario import default_scenario
from isci.system import System


@pytest.fixture(scope="session")
def paper():
    """The embedded paper scenario (validated)."""
    return default_scenario()


@pytest.fixture(scope="session")
def paper_system(paper):
    """System of the paper scenario at its default 0.05 m grid."""
    return System(paper)


@pytest.fixture(scope="session")
def coarse_system(paper):
    """Paper scenario on a 0.1 m grid: same physics, 4x fewer points, for fast tests."""
    return System(paper.with_overrides({"receiver.grid_spacing_m": 0.1}))
