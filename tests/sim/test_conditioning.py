"""Command conditioning: quantum detection and the zero-phase smoothing of a quantised command.

Known truth: a float command rounded to 1 um counts (what a PMC6000 recorder stores) and
smoothed must come back to the float command within 2 counts (docs/replay.md: 0.7 um on
the sample logs).
"""
from __future__ import annotations

import numpy as np
import pytest
from _replay_logs import quantised, recorded, truth  # noqa: F401 (fixtures)

from dbbkit.errors import SimulationError
from dbbkit.sim.conditioning import SMOOTH_HZ, command_quantum_mm, prepare_reference


def test_command_quantum_detection():
    t = np.linspace(0, 1, 2001)
    x = 50 * np.cos(t)
    assert command_quantum_mm(x) is None                      # float command
    assert command_quantum_mm(np.round(x * 1000) / 1000) == pytest.approx(1e-3)
    assert command_quantum_mm(np.round(x * 2 ** 24) / 2 ** 24) is None   # below 1 nm
    assert command_quantum_mm(np.zeros(10)) is None


def test_quantised_command_is_smoothed_back_to_the_float_command(recorded):
    q = quantised(recorded)
    ref, info = prepare_reference(q, ("x", "y"))
    assert info == {"smoothed": True, "quantum_mm": pytest.approx(1e-3), "smooth_hz": SMOOTH_HZ}
    for a in ("x", "y"):    # the smoothed staircase is the original command within 2 counts
        dev = ref[a] - recorded[f"{a}_cmd"]
        assert np.max(np.abs(dev)) < 2e-3 and np.sqrt(np.mean(dev ** 2)) < 3e-4
        # zero phase: no lag between the smoothed and the float command
        lag = np.argmax(np.correlate(ref[a] - ref[a].mean(),
                                     recorded[f"{a}_cmd"] - recorded[f"{a}_cmd"].mean(),
                                     "full")) - (ref[a].size - 1)
        assert lag == 0


def test_float_commands_are_used_as_they_are_unless_asked(recorded):
    ref, info = prepare_reference(recorded, ("x", "y"))
    assert info == {"smoothed": False, "quantum_mm": None, "smooth_hz": None}
    for a in ("x", "y"):
        assert np.array_equal(ref[a], recorded[f"{a}_cmd"])
        assert ref[a] is not recorded[f"{a}_cmd"]        # a copy, the log stays as it is
    forced, info = prepare_reference(recorded, ("x",), smooth_hz=5.0)
    assert info["smoothed"] and info["smooth_hz"] == 5.0 and list(forced) == ["x"]
    raw, info = prepare_reference(quantised(recorded), ("x", "y"), smooth_hz=0)
    assert not info["smoothed"] and info["quantum_mm"] == pytest.approx(1e-3)
    assert np.array_equal(raw["x"], quantised(recorded)["x_cmd"])


@pytest.mark.parametrize("fc", [-1.0, 500.0, 2000.0])
def test_a_cut_off_outside_zero_to_nyquist_is_refused(recorded, fc):
    with pytest.raises(SimulationError, match="Nyquist"):
        prepare_reference(recorded, ("x",), smooth_hz=fc)
