"""Synthetic circular tests with known injected errors (the truth for the dbb tests).

A commanded circle (feed ramp up inside a run-in overshoot arc, 360 deg data arc at
constant feed, ramp down inside a run-out overshoot arc) is evaluated analytically
at any time, so a pure axis delay is exact. The feedback is the command plus the
injected errors, each defined exactly as in :mod:`dbbkit.dbb.diagnosis`:

* centre offset: ``(ox, oy)`` mm added to both axes;
* scale: ``x_c + (x - x_c)(1 + kx)``, same for y;
* squareness: ``x += alpha (y - y_c)``;
* servo lag: ``x_fb(t) = x_cmd(t - tau_x)`` (and y);
* backlash: ``x -= bx/2 sign(xdot)`` (the velocity of the lagged command, i.e. of the
  axis itself, so the step is where the axis reverses);
* lateral play: ``x -= lx/2 sign(ydot)``;
* reversal spike: after each reversal of an axis, that axis is pushed
  outward along itself by ``h exp(-(t - t_r)/tau)``, ``tau`` = ``width_deg`` of arc;
* cyclic error: ``x += a sin(2 pi x_cmd / lambda)``;
* noise: white Gaussian on each axis; optional quantisation of all positions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbkit.log.model import Metadata, ServoLog


@dataclass(frozen=True)
class Errors:
    """Injected errors (mm, rad, s; ``None``/0 = absent)."""

    ox_mm: float = 0.0
    oy_mm: float = 0.0
    kx: float = 0.0
    ky: float = 0.0
    alpha_rad: float = 0.0
    tau_x_s: float = 0.0
    tau_y_s: float = 0.0
    backlash_x_mm: float = 0.0
    backlash_y_mm: float = 0.0
    lateral_x_mm: float = 0.0
    lateral_y_mm: float = 0.0
    spike_x_mm: float = 0.0
    spike_y_mm: float = 0.0
    spike_width_deg: float = 3.0
    cyclic_x_mm: float = 0.0
    cyclic_y_mm: float = 0.0
    cyclic_lambda_mm: float = 10.0
    noise_mm: float = 0.0
    quantum_mm: float = 0.0


class CircleCommand:
    """Analytic commanded circle: position at any time (mm), ccw or cw."""

    def __init__(self, radius_mm: float, feed_mm_min: float, direction: str = "ccw",
                 center=(0.0, 0.0), start_deg: float = 0.0, overshoot_deg: float = 20.0,
                 settle_s: float = 0.05):
        self.r = radius_mm
        self.v = feed_mm_min / 60.0
        self.sign = 1.0 if direction == "ccw" else -1.0
        self.cx, self.cy = center
        self.start = np.radians(start_deg)
        ov = np.radians(overshoot_deg) * radius_mm  # overshoot arc length [mm]
        self.acc = self.v ** 2 / ov  # ramp distance = ov / 2
        self.t_ramp = self.v / self.acc
        self.s_ramp = 0.5 * self.v * self.t_ramp
        self.s_total = 2 * np.pi * radius_mm + 2 * ov
        self.t_const = (self.s_total - 2 * self.s_ramp) / self.v
        self.settle = settle_s
        self.t_end = 2 * settle_s + 2 * self.t_ramp + self.t_const
        self.phi0 = self.start - self.sign * np.radians(overshoot_deg)

    def arc_mm(self, t: np.ndarray) -> np.ndarray:
        tt = np.clip(t - self.settle, 0.0, 2 * self.t_ramp + self.t_const)
        s = np.where(tt < self.t_ramp, 0.5 * self.acc * tt ** 2,
                     self.s_ramp + self.v * (tt - self.t_ramp))
        t3 = tt - self.t_ramp - self.t_const
        s = np.where(t3 > 0, self.s_ramp + self.v * self.t_const + self.v * t3
                     - 0.5 * self.acc * t3 ** 2, s)
        return s

    def angle(self, t: np.ndarray) -> np.ndarray:
        return self.phi0 + self.sign * self.arc_mm(t) / self.r

    def xy(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.angle(t)
        return self.cx + self.r * np.cos(a), self.cy + self.r * np.sin(a)


def circle_log(radius_mm: float = 50.0, feed_mm_min: float = 3000.0, direction: str = "ccw",
               errors: Errors = Errors(), *, sample_period_s: float = 0.001,
               center=(0.0, 0.0), start_deg: float = 0.0, overshoot_deg: float = 20.0,
               seed: int = 0, feedback: str | None = "ballbar", metadata: dict | None = None,
               plane: str = "xy") -> ServoLog:
    """A circle test log with ``errors`` injected into the feedback (module docstring)."""
    cmd = CircleCommand(radius_mm, feed_mm_min, direction, center, start_deg, overshoot_deg)
    n = int(np.floor(cmd.t_end / sample_period_s)) + 1
    t = np.arange(n) * sample_period_s
    xc, yc = cmd.xy(t)
    e = errors
    x_lag, _ = cmd.xy(t - e.tau_x_s)
    _, y_lag = cmd.xy(t - e.tau_y_s)
    cx, cy = center
    x = cx + (x_lag - cx) * (1 + e.kx)
    y = cy + (y_lag - cy) * (1 + e.ky)
    x = x + e.alpha_rad * (y_lag - cy)
    x = x + e.ox_mm
    y = y + e.oy_mm
    # velocity signs of each axis as it actually moves (its lagged command), so that
    # steps and spikes start where the axis itself reverses
    ang_x, ang_y = cmd.angle(t - e.tau_x_s), cmd.angle(t - e.tau_y_s)
    sxd = np.where(np.gradient(cmd.arc_mm(t - e.tau_x_s)) > 0,
                   -cmd.sign * np.sign(np.sin(ang_x)), 0.0)
    syd = np.where(np.gradient(cmd.arc_mm(t - e.tau_y_s)) > 0,
                   cmd.sign * np.sign(np.cos(ang_y)), 0.0)
    x = x - 0.5 * e.backlash_x_mm * sxd - 0.5 * e.lateral_x_mm * syd
    y = y - 0.5 * e.backlash_y_mm * syd - 0.5 * e.lateral_y_mm * sxd
    tau_spike = np.radians(e.spike_width_deg) * radius_mm / cmd.v
    for amp, sg, is_x in ((e.spike_x_mm, sxd, True), (e.spike_y_mm, syd, False)):
        if amp == 0:
            continue
        rev = np.nonzero((np.diff(sg) != 0) & (sg[1:] != 0) & (sg[:-1] != 0))[0] + 1
        for i in rev:
            bump = np.zeros(n)
            bump[i:] = amp * np.exp(-(t[i:] - t[i]) / tau_spike)
            if is_x:
                x = x + bump * np.sign(xc[i] - cx)
            else:
                y = y + bump * np.sign(yc[i] - cy)
    if e.cyclic_x_mm:
        x = x + e.cyclic_x_mm * np.sin(2 * np.pi * xc / e.cyclic_lambda_mm)
    if e.cyclic_y_mm:
        y = y + e.cyclic_y_mm * np.sin(2 * np.pi * yc / e.cyclic_lambda_mm)
    rng = np.random.default_rng(seed)
    if e.noise_mm:
        x = x + rng.normal(0, e.noise_mm, n)
        y = y + rng.normal(0, e.noise_mm, n)
    if e.quantum_mm:
        q = e.quantum_mm
        xc, yc, x, y = (np.round(a / q) * q for a in (xc, yc, x, y))
    a1, a2 = {"xy": ("x", "y"), "yz": ("y", "z"), "zx": ("z", "x")}[plane]
    md = {"sample_period_s": sample_period_s, "test": "circle", "feed_mm_min": feed_mm_min,
          "radius_mm": radius_mm, "center_x_mm": cx, "center_y_mm": cy,
          "direction": direction, "machine": "synthetic", "controller": "P+VFF"}
    if plane != "xy":
        md["plane"] = plane
    if feedback:
        md["feedback"] = feedback
    md.update(metadata or {})
    cols = {"t": t, f"{a1}_cmd": xc, f"{a2}_cmd": yc, f"{a1}_fb": x, f"{a2}_fb": y}
    return ServoLog(columns=cols, metadata=Metadata.from_mapping(md))


def circle_pair(radius_mm: float = 50.0, feed_mm_min: float = 3000.0,
                errors: Errors = Errors(), **kw) -> list[ServoLog]:
    """The ccw and cw logs of the same circle with the same injected errors."""
    seed = kw.pop("seed", 0)
    return [circle_log(radius_mm, feed_mm_min, "ccw", errors, seed=seed, **kw),
            circle_log(radius_mm, feed_mm_min, "cw", errors, seed=seed + 1, **kw)]


# ---- one revolution with the feed ramps inside it (a real capture's layout) --------------
class RampedRevolution:
    """One commanded revolution whose cosine feed ramps (``ramp_s`` each) lie inside it.

    Arc length ``s(t)``: standstill for ``settle_s``, ramp ``v = V (1 - cos(pi t / T)) / 2``,
    constant ``V``, the mirror ramp down, standstill; ``s`` ends at ``2 pi R``. The
    plateau (exactly ``V``) sweeps ``plateau_deg`` = 360 - ``V T / R`` rad in degrees.
    """

    def __init__(self, radius_mm: float, feed_mm_min: float, ramp_s: float = 2.0,
                 direction: str = "ccw", start_deg: float = 0.0, settle_s: float = 0.2):
        self.r, self.v, self.tr = radius_mm, feed_mm_min / 60.0, ramp_s
        self.sign = 1.0 if direction == "ccw" else -1.0
        self.start = np.radians(start_deg)
        self.settle = settle_s
        circ = 2 * np.pi * radius_mm
        ramp_mm = self.v * ramp_s / 2
        if 2 * ramp_mm >= circ:
            raise ValueError("the ramps do not fit in one revolution")
        self.t_const = (circ - 2 * ramp_mm) / self.v
        self.t_end = 2 * settle_s + 2 * ramp_s + self.t_const
        self.plateau_deg = float(np.degrees((circ - 2 * ramp_mm) / radius_mm))

    def arc_mm(self, t):
        T, V = self.tr, self.v
        tt = np.clip(np.asarray(t, float) - self.settle, 0.0, 2 * T + self.t_const)
        up = 0.5 * V * (tt - T / np.pi * np.sin(np.pi * tt / T))
        const = 0.5 * V * T + V * (tt - T)
        t3 = np.clip(tt - T - self.t_const, 0.0, T)
        down = 0.5 * V * T + V * self.t_const + 0.5 * V * (t3 + T / np.pi * np.sin(np.pi * t3 / T))
        return np.where(tt < T, up, np.where(tt < T + self.t_const, const, down))

    def speed_mm_min(self, t):
        T, V = self.tr, self.v
        tt = np.asarray(t, float) - self.settle
        t3 = tt - T - self.t_const
        v = np.where(tt < T, 0.5 * V * (1 - np.cos(np.pi * tt / T)),
                     np.where(t3 < 0, V, 0.5 * V * (1 + np.cos(np.pi * np.clip(t3, 0, T) / T))))
        return np.where((tt < 0) | (t3 > T), 0.0, v) * 60.0

    def angle(self, t):
        return self.start + self.sign * self.arc_mm(t) / self.r

    def xy(self, t):
        a = self.angle(t)
        return self.r * np.cos(a), self.r * np.sin(a)


def coloured_noise(n: int, sigma: float, rng, *, pole: float = 0.97) -> np.ndarray:
    """AR(1) noise ``e_k = pole e_(k-1) + w_k`` scaled to standard deviation ``sigma``."""
    from scipy.signal import lfilter
    w = rng.normal(0.0, 1.0, n + 2000)
    e = lfilter([1.0], [1.0, -pole], w)[2000:]
    return sigma * e / np.std(e)


def ramped_revolution_log(radius_mm: float = 60.0, feed_mm_min: float = 2886.0, *,
                          ramp_s: float = 2.0, direction: str = "ccw", start_deg: float = 30.0,
                          radius_error_mm: float = 0.0, backlash_x_mm: float = 0.0,
                          lag_s: float = 0.002, noise_mm: float = 0.0,
                          repeats: tuple[int, ...] = (), skips: tuple[int, ...] = (),
                          sample_period_s: float = 0.001, jitter_s: float = 0.0,
                          drift: float = 0.0, vibration: tuple[float, float] = (0.0, 0.0),
                          seed: int = 0, metadata: dict | None = None):
    """A one-revolution capture (:class:`RampedRevolution`) with known errors and glitches.

    Feedback = the command ``lag_s`` earlier, its radius grown by ``radius_error_mm``,
    x moved by ``-backlash_x_mm/2 sign(xdot)``, plus AR(1) coloured noise per axis.
    The **recorded command** then gets the glitches: a sample index in ``repeats`` holds
    the previous sample's command, and from there on the command is recorded one
    sample late until the next index in ``skips``, which jumps two steps (a held sample
    when the skip follows at once). ``jitter_s``: the true sample instants are
    ``t_k + U(-jitter, jitter)`` and ``t`` records them (the log's own time stamps), with
    the period drifting linearly from ``T (1 - drift)`` to ``T (1 + drift)`` over the log.
    ``vibration = (amplitude_mm, frequency_hz)``: a radial vibration of the feedback at
    the true instants.

    Returns ``(log, cmd)``; the metadata holds no ``feed_mm_min`` unless given.
    """
    cmd = RampedRevolution(radius_mm, feed_mm_min, ramp_s, direction, start_deg)
    n = int(np.floor(cmd.t_end / sample_period_s)) + 1
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    t = sample_period_s * (k + drift * (k * k / (n - 1) - k))  # period T (1 - d) .. T (1 + d)
    if jitter_s:
        t = t + rng.uniform(-jitter_s, jitter_s, n)
    xc, yc = cmd.xy(t)
    a_fb = cmd.angle(t - lag_s)
    r_fb = radius_mm + radius_error_mm + vibration[0] * np.sin(2 * np.pi * vibration[1] * t)
    x, y = r_fb * np.cos(a_fb), r_fb * np.sin(a_fb)
    moving = cmd.speed_mm_min(t - lag_s) > 0
    sx = np.where(moving, -cmd.sign * np.sign(np.sin(a_fb)), 0.0)
    x = x - 0.5 * backlash_x_mm * sx
    if noise_mm:
        x = x + coloured_noise(n, noise_mm, rng)
        y = y + coloured_noise(n, noise_mm, rng)
    lag = np.zeros(n, dtype=int)
    for i in repeats:
        lag[i:] += 1
    for i in skips:
        lag[i:] -= 1
    src = np.clip(np.arange(n) - lag, 0, n - 1)
    xr, yr = xc[src], yc[src]
    md = {"sample_period_s": sample_period_s, "test": "circle", "radius_mm": radius_mm,
          "center_x_mm": 0.0, "center_y_mm": 0.0, "direction": direction,
          "machine": "xy-stage", "feedback": "linear_scale"}
    md.update(metadata or {})
    log = ServoLog(columns={"t": t, "x_cmd": xr, "y_cmd": yr, "x_fb": x, "y_fb": y},
                   metadata=Metadata.from_mapping(md))
    return log, cmd
