"""Recorder glitches in the command: found where injected, never on clean commands."""
import numpy as np
import pytest

from dbbkit.dbb.glitches import CommandGlitches, find_command_glitches, repair_command, repair_log

from .synth import circle_log, ramped_revolution_log


def test_found_and_repaired_exactly():
    log, cmd = ramped_revolution_log(60.0, 2886.0, repeats=(2100, 4000, 5200),
                                     skips=(2101, 4350, 5600))
    g = find_command_glitches(log["x_cmd"], log["y_cmd"])
    assert g.repeated == (2100, 4000, 5200) and g.skipped == (2101, 4350, 5600)
    assert g.count == 6 and "3 repeated samples (2100, 4000, 5200)" in g.describe()
    u, v = repair_command(log["x_cmd"], log["y_cmd"], g)
    x, y = cmd.xy(log.t)
    # re-timed samples are exact; the three lost ones (2100, 4349, 5599) lie on the chord
    # of two steps, its sagitta (2 s)^2 / 8R off the arc
    step = 2886.0 / 60 * 1e-3
    err = np.hypot(u - x, v - y)
    assert np.nonzero(err > 1e-9)[0].tolist() == [2100, 4349, 5599]
    assert err.max() < (2 * step) ** 2 / (8 * 60) * 1.01
    fixed, g2 = repair_log(log, ("x", "y"))
    assert g2 == g and np.array_equal(fixed["x_cmd"], u) and fixed["x_fb"] is log["x_fb"]


def test_open_lag_at_the_end_is_extrapolated():
    log, cmd = ramped_revolution_log(60.0, 2886.0, repeats=(5000,))
    g = find_command_glitches(log["x_cmd"], log["y_cmd"])
    assert g.repeated == (5000,) and g.skipped == ()
    u, v = repair_command(log["x_cmd"], log["y_cmd"], g)
    x, y = cmd.xy(log.t)
    moving = cmd.speed_mm_min(log.t) > 0
    assert np.max(np.hypot(u - x, v - y)[moving][:-50]) < 1e-9


@pytest.mark.parametrize("case", ["clean", "quantised_slow", "every_other", "reversal",
                                  "standstill"])
def test_nothing_found_on_clean_commands(case):
    if case == "clean":
        log = circle_log(50.0, 3000.0, "ccw")
        u, v = log["x_cmd"], log["y_cmd"]
    elif case == "quantised_slow":  # 1 um counts, 0.6 count per sample: steps of 0 and 1
        u = np.round(0.6e-3 * np.arange(20000) / 1e-3) * 1e-3
        v = np.zeros_like(u)
    elif case == "every_other":  # recorded at twice the interpolator rate
        x = np.cos(np.linspace(0, 2 * np.pi, 4001))
        u, v = np.repeat(x, 2), np.repeat(np.sin(np.linspace(0, 2 * np.pi, 4001)), 2)
    elif case == "reversal":  # a line out and back, the turn at one sample
        s = np.concatenate([np.arange(0, 500), np.arange(500, 0, -1)]) * 0.05
        u, v = s, 0.5 * s
    else:
        u = np.concatenate([np.zeros(100), np.linspace(0, 1, 200), np.ones(100)])
        v = np.zeros_like(u)
    assert find_command_glitches(u, v) == CommandGlitches()
    assert repair_command(u, v, CommandGlitches())[0] is u


@pytest.mark.parametrize("seed", range(12))
def test_median_only_at_candidate_steps_changes_nothing(monkeypatch, seed):
    """The median is taken only where a step can be a glitch; taking it everywhere finds the
    same samples (random quantised paths with repeated and skipped samples)."""
    from dbbkit.dbb import glitches
    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 4000))
    t = np.cumsum(rng.choice([0, 1, 1, 1, 1, 2, 1, 1, 1], n)).astype(float)
    u, v = np.round(50 * np.cos(t / 400), 3), np.round(50 * np.sin(t / 400), 3 + seed % 3)
    fast = find_command_glitches(u, v)
    monkeypatch.setattr(glitches, "_candidate_steps",
                        lambda step, k: np.arange(k, max(k, step.size - k)))
    assert find_command_glitches(u, v) == fast


def test_running_min_max_is_the_sliding_window_one():
    """The doubling running min/max equals the window-by-window reduction, every width."""
    from numpy.lib.stride_tricks import sliding_window_view

    from dbbkit.dbb.glitches import _running
    rng = np.random.default_rng(0)
    for n in (1, 2, 9, 10, 57, 1000):
        x = np.round(rng.normal(size=n), 1)  # ties too
        for w in range(1, min(n, 19) + 1):
            for op, red in ((np.minimum, "min"), (np.maximum, "max")):
                ref = getattr(sliding_window_view(x, w), red)(axis=1)
                assert np.array_equal(_running(op, x, w), ref), (n, w, red)
