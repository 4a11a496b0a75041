"""Fixtures of the replay tests: the true machine and a circle recorded on it."""
from __future__ import annotations

import pytest

from dbbkit.control.design import design
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.simulate import simulate

FEED, RADIUS = 8000.0, 50.0      # the shortest circle (3.6k samples) keeps this fast


@pytest.fixture(scope="session")
def truth():
    """The built-in machine, its profile and the design of that profile."""
    plant = paper_vmc()
    prof = plant.extra["profile"]
    return plant, prof, design(prof)


@pytest.fixture(scope="session")
def recorded(truth):
    """A P+VFF circle 'recorded' on the true machine (float commands, 1 um feedback)."""
    plant, _, des = truth
    return simulate(plant, "circle", FEED, RADIUS, "ccw", "P+VFF", design=des)

