"""Fixtures and recorded-log helpers of the replay tests (imported by the test modules:
a ``conftest.py`` here would shadow ``tests/report/conftest.py``, which tests import by
name)."""
from __future__ import annotations

import numpy as np
import pytest

from dbbkit.control.design import design
from dbbkit.ident.profile import MachineProfile, builtin_profile
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.simulate import simulate

FEED, RADIUS = 8000.0, 50.0      # the shortest circle (3.6k samples) keeps this fast


@pytest.fixture(scope="session")
def truth():
    """The built-in machine, its profile and the design of that profile."""
    plant = paper_vmc()
    prof = plant.profile
    return plant, prof, design(prof)


@pytest.fixture(scope="session")
def recorded(truth):
    """A P+VFF circle 'recorded' on the true machine (float commands, 1 um feedback)."""
    plant, _, des = truth
    return simulate(plant, "circle", FEED, RADIUS, "ccw", "P+VFF", design=des)


def quantised(log: ServoLog, q: float = 1e-3) -> ServoLog:
    """The log as a PMC6000 recorder stores it: commands in whole counts."""
    cols = dict(log.columns)
    for a in log.axes:
        cols[f"{a}_cmd"] = np.round(log[f"{a}_cmd"] / q) * q
    return log.replace(columns=cols)


def circle_log(ts=1e-3, n=400, cmd=True):
    """A short P+VFF circle; without commands when ``cmd`` is False."""
    t = np.arange(n) * ts
    th = np.linspace(0, 2 * np.pi, n)
    cols = {"t": t, "x_fb": 50 * np.cos(th), "y_fb": 50 * np.sin(th)}
    if cmd:
        cols.update({"x_cmd": 50 * np.cos(th), "y_cmd": 50 * np.sin(th)})
    return ServoLog(cols, Metadata(sample_period_s=ts, test="circle", controller="P+VFF",
                                   lead_mm=10.0))


def profile_with(num=None, den=None):
    """The built-in profile with the velocity model's numerator or denominator replaced."""
    data = builtin_profile().to_json()
    for ax in data["axes"].values():
        if num is not None:
            ax["velocity_model"]["num"] = num
        if den is not None:
            ax["velocity_model"]["den"] = den
    return MachineProfile.from_json(data)


UNSTABLE = profile_with(den=[1.0, -1.05])
DDOB_UNREALISABLE = profile_with(num=[0.0, 0.0, 0.0, 0.1, 0.1])   # zero at -1
