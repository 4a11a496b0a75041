"""Fixtures shared across test packages."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from dbbkit.log.model import Metadata, ServoLog
from dbbkit.log.registry import write_log

# Under CI (CI=true) every property test draws the same examples on every run, so a green
# run is repeatable: a damaged-file case that crashes a third-party parser (scipy's MATLAB
# reader has segfaulted on rare damaged files) is found while developing, where the draws
# stay random, not as a flake on a clean checkout.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def ramped_capture_log(radius_mm: float = 20.0, feed_mm_min: float = 2000.0, ramp_s: float = 1.0,
                       ts: float = 0.001, lag_s: float = 0.002, seed: int = 0) -> ServoLog:
    """One commanded revolution with linear feed ramps inside it (a real capture's layout:
    less than 360 deg at constant feed, no ``feed_mm_min`` metadata) and a lagging feedback."""
    v = feed_mm_min / 60.0
    circ = 2 * np.pi * radius_mm
    t_const = (circ - v * ramp_s) / v
    t_end = 2 * ramp_s + t_const
    t = np.arange(int(t_end / ts) + 1) * ts

    def arc(tt):
        tt = np.clip(tt, 0.0, t_end)
        a = v / ramp_s
        t3 = np.clip(tt - ramp_s - t_const, 0.0, ramp_s)
        return np.where(tt < ramp_s, 0.5 * a * tt ** 2,
                        0.5 * v * ramp_s + v * np.minimum(tt - ramp_s, t_const)
                        + v * t3 - 0.5 * a * t3 ** 2)
    th, th_fb = arc(t) / radius_mm, arc(t - lag_s) / radius_mm
    rng = np.random.default_rng(seed)
    cols = {"t": t, "x_cmd": radius_mm * np.cos(th), "y_cmd": radius_mm * np.sin(th),
            "x_fb": radius_mm * np.cos(th_fb) + rng.normal(0, 2e-4, t.size),
            "y_fb": radius_mm * np.sin(th_fb) + rng.normal(0, 2e-4, t.size)}
    md = {"sample_period_s": ts, "test": "circle", "radius_mm": radius_mm, "center_x_mm": 0.0,
          "center_y_mm": 0.0, "direction": "ccw", "machine": "xy-stage"}
    return ServoLog(columns=cols, metadata=Metadata.from_mapping(md))


@pytest.fixture
def ramped_capture(tmp_path) -> Path:
    """A dbbkit CSV of :func:`ramped_capture_log` (about 170 deg at constant feed)."""
    path = tmp_path / "capture" / "run_0509.csv"
    path.parent.mkdir()
    write_log(ramped_capture_log(), path)
    return path
