"""Fixtures of the fitting tests."""

import pytest

from brdf.merl import grid_directions


@pytest.fixture(scope="module")
def directions():
    """The full MERL grid's (wi, wo) at the bin centres."""
    return grid_directions("centre")
