"""Test trajectories: what the CNC interpolator (or the identification run) commands.

Closed-loop tests (circle, line, rounded rectangle) are paths sampled along their arc
length ``s(t)`` with a raised-cosine feed ramp at both ends:
``ds/dt = F/60 * (1 - cos(pi t / T_ramp)) / 2`` during a ramp of ``T_ramp`` s (distance
``F/60 * T_ramp / 2``), constant feed ``F`` [mm/min] in between, and a dwell at rest before
and after. A circle test adds overshoot arcs before and after the evaluation revolution,
long enough for the ramp plus ``settle_s`` at constant feed (ISO 230-4 asks for arcs in
and out; NOTES.md 3.1 items 15-16 evaluate one revolution starting 0.3 s after the ramp).

Identification runs are in velocity-command mode (position loop open): the velocity
command is given directly, the "command position" is its integral.

- :func:`velocity_sweep`: steady plateaus from -800 to +800 rpm in both directions
  (alternating signs, so the axis returns near its start), for friction identification.
- :func:`prbs_excitation` and :func:`chirp_excitation`: ARX identification inputs around a
  velocity **offset** (default 200 rpm, amplitude 100 rpm): the axis never reverses, so
  the friction stays on one branch (a constant Coulomb level plus a small viscous slope,
  which an ARX fit with detrending absorbs; see
  :meth:`dbbkit.sim.machine.PlantModel.linearised_velocity_model`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit.errors import SimulationError
from dbbkit.log.testkey import PLANE_AXES


@dataclass(frozen=True)
class PathGeometry:
    """Per-sample geometry of the reference path, for the CCC's variable gains.

    Attributes
    ----------
    sin_t, cos_t : numpy.ndarray
        Sine and cosine of the path's tangent angle in the direction of travel.
    kappa : numpy.ndarray
        Signed curvature [1/mm] (+1/R for a CCW arc, -1/R for CW, 0 on a line).
    """

    sin_t: np.ndarray
    cos_t: np.ndarray
    kappa: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    """A sampled test.

    Attributes
    ----------
    t : ndarray
        Time [s], ``n * Ts``.
    reference_mm : mapping axis -> ndarray
        Nominal reference position [mm] (closed loop), or the integral of the velocity
        command (open loop).
    velocity_command_rpm : mapping axis -> ndarray or None
        Open-loop (velocity-command mode) input; None for closed-loop tests.
    geometry : PathGeometry or None
        Tangent and curvature per sample for the CCC (None for velocity-command tests).
    metadata : mapping
        DESIGN.md metadata keys (``test``, ``feed_mm_min``, ``radius_mm``...), and extra
        keys (``eval_start_s``, ``eval_stop_s`` for circles).
    """

    t: np.ndarray
    reference_mm: Mapping[str, np.ndarray]
    velocity_command_rpm: Mapping[str, np.ndarray] | None = None
    geometry: PathGeometry | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)


# ---- speed profile -------------------------------------------------------------------------
def feed_profile(length_mm: float, feed_mm_min: float, sample_period_s: float, *,
                 ramp_s: float = 0.2, dwell_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Arc length ``s(t)`` [mm] and time [s] of a raised-cosine-ramped move of ``length_mm``.

    Parameters
    ----------
    length_mm : float
        Path length of the move [mm].
    feed_mm_min : float
        Feed at constant speed [mm/min].
    sample_period_s : float
        Sample period ``Ts`` [s].
    ramp_s : float
        Duration of each raised-cosine ramp (up and down) [s].
    dwell_s : float
        Standstill before and after the move [s].

    Returns
    -------
    t, s : ndarray
        Samples ``n * Ts``; ``s`` rises from 0 to ``length_mm``.

    Raises
    ------
    SimulationError
        Non-positive feed, or a move too short for its two ramps.
    """
    if not feed_mm_min > 0:
        raise SimulationError(f"feed must be > 0 mm/min, got {feed_mm_min}", field="feed_mm_min")
    if ramp_s < 0 or dwell_s < 0:
        raise SimulationError("ramp_s and dwell_s must be >= 0", field="ramp_s")
    v = feed_mm_min / 60.0
    d_ramp = v * ramp_s / 2.0
    if length_mm < 2 * d_ramp:
        raise SimulationError(f"a {length_mm:g} mm move is shorter than its two feed ramps "
                              f"({2 * d_ramp:g} mm); lower the feed or ramp_s", field="feed_mm_min")
    t_const = (length_mm - 2 * d_ramp) / v
    t_move = 2 * ramp_s + t_const
    total = 2 * dwell_s + t_move
    n = int(math.ceil(total / sample_period_s)) + 1
    t = np.arange(n) * sample_period_s
    tau = np.clip(t - dwell_s, 0.0, t_move)
    s = np.empty(n)
    if ramp_s > 0:
        a = np.minimum(tau, ramp_s)
        s = v / 2 * (a - ramp_s / np.pi * np.sin(np.pi * a / ramp_s))
        b = np.clip(tau - ramp_s, 0.0, t_const)
        s = s + v * b
        c = np.clip(tau - ramp_s - t_const, 0.0, ramp_s)
        s = s + v / 2 * (c + ramp_s / np.pi * np.sin(np.pi * c / ramp_s))
    else:
        s = v * tau
    return t, np.minimum(s, length_mm)


# ---- paths -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Piece:
    kind: str            # "line" | "arc"
    start: tuple[float, float]
    heading: float       # tangent angle at the start [rad]
    length: float
    kappa: float = 0.0   # signed curvature (arcs)


def _sample_pieces(pieces: list[_Piece], s: np.ndarray) -> tuple[np.ndarray, ...]:
    x = np.empty_like(s)
    y = np.empty_like(s)
    th = np.empty_like(s)
    ka = np.empty_like(s)
    s0 = 0.0
    for i, p in enumerate(pieces):
        last = i == len(pieces) - 1
        m = (s >= s0) & ((s < s0 + p.length) | last)
        u = s[m] - s0
        if p.kind == "line":
            x[m] = p.start[0] + u * math.cos(p.heading)
            y[m] = p.start[1] + u * math.sin(p.heading)
            th[m] = p.heading
            ka[m] = 0.0
        else:
            r = 1.0 / p.kappa  # signed radius; centre on the left for kappa > 0
            cx = p.start[0] - r * math.sin(p.heading)
            cy = p.start[1] + r * math.cos(p.heading)
            ang = p.heading + u * p.kappa
            x[m] = cx + r * np.sin(ang)
            y[m] = cy - r * np.cos(ang)
            th[m] = ang
            ka[m] = p.kappa
        s0 += p.length
    return x, y, th, ka


def _closed_trajectory(pieces, feed_mm_min, ts, ramp_s, dwell_s, plane, metadata):
    total = sum(p.length for p in pieces)
    t, s = feed_profile(total, feed_mm_min, ts, ramp_s=ramp_s, dwell_s=dwell_s)
    x, y, th, ka = _sample_pieces(pieces, s)
    a, b = _plane_axes(plane)
    geom = PathGeometry(np.sin(th), np.cos(th), ka)
    md = {"test": "path", "feed_mm_min": float(feed_mm_min), "plane": plane,
          "sample_period_s": ts, **metadata}
    return Trajectory(t, {a: x, b: y}, None, geom, md)


def _plane_axes(plane: str) -> tuple[str, str]:
    if plane not in PLANE_AXES:
        raise SimulationError(f"plane must be one of xy, yz, zx, got {plane!r}", field="plane")
    return PLANE_AXES[plane]


def circle(radius_mm: float = 50.0, feed_mm_min: float = 3000.0, direction: str = "ccw", *,
           center_mm: tuple[float, float] = (0.0, 0.0), start_angle_deg: float = -45.0,
           revolutions: float = 1.0, settle_s: float = 0.3, overshoot_deg: float | None = None,
           ramp_s: float = 0.2, dwell_s: float = 0.1, sample_period_s: float = 1e-3,
           plane: str = "xy") -> Trajectory:
    """A circular test: overshoot arc in, ``revolutions`` at constant feed, overshoot arc out.

    The evaluation arc (``revolutions`` x 360 deg at constant feed) starts at polar angle
    ``start_angle_deg`` about ``center_mm``; the overshoot arcs before and after it are the
    larger of ``overshoot_deg`` and the angle covering the feed ramp plus ``settle_s`` at
    constant feed. Metadata ``eval_start_s`` / ``eval_stop_s`` give the evaluation window.

    Parameters
    ----------
    radius_mm : float
        Circle radius [mm].
    feed_mm_min : float
        Feed [mm/min].
    direction : {'ccw', 'cw'}
        Direction of travel.
    center_mm : (float, float)
        Circle centre in the plane [mm].
    start_angle_deg : float
        Polar angle where the evaluation arc starts [deg].
    revolutions : float
        Revolutions at constant feed evaluated.
    settle_s : float
        Time at constant feed after the ramp before the evaluation arc [s].
    overshoot_deg : float, optional
        Least overshoot arc before and after the evaluation arc [deg].
    ramp_s : float
        Duration of each raised-cosine feed ramp [s].
    dwell_s : float
        Standstill before and after the move [s].
    sample_period_s : float
        Sample period ``Ts`` [s].
    plane : {'xy', 'yz', 'zx'}
        The plane of the path (its two axes get the reference).

    Returns
    -------
    Trajectory
        Reference positions [mm], the CCC geometry and the metadata of a circle test.

    Raises
    ------
    SimulationError
        Non-positive radius or feed, unknown direction or plane.
    """
    if not radius_mm > 0:
        raise SimulationError(f"radius must be > 0 mm, got {radius_mm}", field="radius_mm")
    if direction not in ("ccw", "cw"):
        raise SimulationError(f"direction must be ccw or cw, got {direction!r}",
                              field="direction")
    if not feed_mm_min > 0:
        raise SimulationError(f"feed must be > 0 mm/min, got {feed_mm_min}", field="feed_mm_min")
    if not revolutions > 0:
        raise SimulationError("revolutions must be > 0", field="revolutions")
    sgn = 1.0 if direction == "ccw" else -1.0
    v = feed_mm_min / 60.0
    over = (v * ramp_s / 2 + v * settle_s) / radius_mm
    if overshoot_deg is not None:
        over = max(over, math.radians(overshoot_deg))
    phi0 = math.radians(start_angle_deg) - sgn * over
    sweep = 2 * math.pi * revolutions + 2 * over
    start = (center_mm[0] + radius_mm * math.cos(phi0), center_mm[1] + radius_mm * math.sin(phi0))
    piece = _Piece("arc", start, phi0 + sgn * math.pi / 2, sweep * radius_mm, sgn / radius_mm)
    t_eval0 = dwell_s + ramp_s + (over * radius_mm - v * ramp_s / 2) / v
    md = {"test": "circle", "radius_mm": float(radius_mm), "center_x_mm": float(center_mm[0]),
          "center_y_mm": float(center_mm[1]), "direction": direction,
          "start_angle_deg": float(start_angle_deg), "eval_start_s": round(t_eval0, 9),
          "eval_stop_s": round(t_eval0 + 2 * math.pi * revolutions * radius_mm / v, 9)}
    return _closed_trajectory([piece], feed_mm_min, sample_period_s, ramp_s, dwell_s, plane, md)


def line(start_mm: tuple[float, float], end_mm: tuple[float, float], feed_mm_min: float, *,
         ramp_s: float = 0.2, dwell_s: float = 0.1, sample_period_s: float = 1e-3,
         plane: str = "xy") -> Trajectory:
    """A straight move from ``start_mm`` to ``end_mm`` with raised-cosine feed ramps.

    Parameters
    ----------
    start_mm, end_mm : (float, float)
        End points in the plane [mm].
    feed_mm_min : float
        Feed [mm/min].
    ramp_s : float
        Duration of each raised-cosine feed ramp [s].
    dwell_s : float
        Standstill before and after the move [s].
    sample_period_s : float
        Sample period ``Ts`` [s].
    plane : {'xy', 'yz', 'zx'}
        The plane of the path (its two axes get the reference).

    Returns
    -------
    Trajectory
        Reference positions [mm] and the line's geometry (test ``line``).

    Raises
    ------
    SimulationError
        Non-positive feed, a move too short for its ramps, or an unknown plane.
    """
    dx, dy = end_mm[0] - start_mm[0], end_mm[1] - start_mm[1]
    length = math.hypot(dx, dy)
    if length <= 0:
        raise SimulationError("a line needs distinct start and end points", field="end_mm")
    piece = _Piece("line", tuple(map(float, start_mm)), math.atan2(dy, dx), length)
    tr = _closed_trajectory([piece], feed_mm_min, sample_period_s, ramp_s, dwell_s, plane,
                            {"test": "line"})
    return tr


def rounded_rectangle(width_mm: float = 100.0, height_mm: float = 60.0,
                      corner_radius_mm: float = 10.0, feed_mm_min: float = 3000.0, *,
                      center_mm: tuple[float, float] = (0.0, 0.0), direction: str = "ccw",
                      ramp_s: float = 0.2, dwell_s: float = 0.1, sample_period_s: float = 1e-3,
                      plane: str = "xy") -> Trajectory:
    """One lap of a ``width_mm`` x ``height_mm`` rectangle with rounded corners about
    ``center_mm``, starting and ending at the middle of the bottom edge (test ``path``).

    Parameters
    ----------
    width_mm, height_mm : float
        Outer size of the rectangle [mm].
    corner_radius_mm : float
        Corner radius [mm], above 0 and below half the smaller side.
    feed_mm_min : float
        Feed [mm/min].
    center_mm : (float, float)
        Centre in the plane [mm].
    direction : {'ccw', 'cw'}
        Direction of travel.
    ramp_s : float
        Duration of each raised-cosine feed ramp [s].
    dwell_s : float
        Standstill before and after the move [s].
    sample_period_s : float
        Sample period ``Ts`` [s].
    plane : {'xy', 'yz', 'zx'}
        The plane of the path (its two axes get the reference).

    Returns
    -------
    Trajectory
        Reference positions [mm] and the path's geometry (curvature ``+-1/R`` on corners).

    Raises
    ------
    SimulationError
        Bad sizes, feed, direction or plane.
    """
    r = corner_radius_mm
    if not (width_mm > 2 * r and height_mm > 2 * r and r > 0):
        raise SimulationError("need width, height > 2 corner radius > 0", field="corner_radius_mm")
    if direction not in ("ccw", "cw"):
        raise SimulationError(f"direction must be ccw or cw, got {direction!r}",
                              field="direction")
    sgn = 1.0 if direction == "ccw" else -1.0
    lw, lh = width_mm - 2 * r, height_mm - 2 * r
    x, y = center_mm[0], center_mm[1] - height_mm / 2
    heading = 0.0 if sgn > 0 else math.pi
    pieces = []
    edges = [lw / 2, lh, lw, lh, lw / 2]
    for i, e in enumerate(edges):
        pieces.append(_Piece("line", (x, y), heading, e))
        x += e * math.cos(heading)
        y += e * math.sin(heading)
        if i < 4:
            pieces.append(_Piece("arc", (x, y), heading, r * math.pi / 2, sgn / r))
            cxr = x - (r / sgn) * math.sin(heading)
            cyr = y + (r / sgn) * math.cos(heading)
            heading += sgn * math.pi / 2
            x = cxr + (r / sgn) * math.sin(heading)
            y = cyr - (r / sgn) * math.cos(heading)
    return _closed_trajectory(pieces, feed_mm_min, sample_period_s, ramp_s, dwell_s, plane,
                              {"test": "path", "direction": direction,
                               "center_x_mm": float(center_mm[0]),
                               "center_y_mm": float(center_mm[1])})


# ---- open-loop identification inputs ----------------------------------------------------------
#: Sweep command levels [rpm]. With the P-type drive the velocity settles below the
#: command by G_d(1) * friction (about 5 rpm on paper-vmc), and a 5 rpm command sticks.
SWEEP_LEVELS_RPM = (10.0, 15.0, 20.0, 35.0, 50.0, 75.0, 100.0, 150.0, 200.0, 250.0, 300.0,
                    400.0, 500.0, 600.0, 700.0, 800.0)


def _open_loop(axis: str, vcmd: np.ndarray, ts: float, lead_mm: float, axes: tuple[str, ...],
               metadata: Mapping[str, Any]) -> Trajectory:
    t = np.arange(vcmd.size) * ts
    cmds = {a: np.zeros(vcmd.size) for a in axes}
    vel = {a: np.zeros(vcmd.size) for a in axes}
    vel[axis] = vcmd
    cmds[axis] = np.cumsum(vcmd) * lead_mm / 60.0 * ts
    md = {"sample_period_s": ts, **metadata}
    return Trajectory(t, cmds, vel, None, md)


def velocity_sweep(axis: str = "x", *, levels_rpm: tuple[float, ...] = SWEEP_LEVELS_RPM,
                   plateau_s: float = 0.4, ramp_s: float = 0.05, sample_period_s: float = 1e-3,
                   lead_mm: float = 10.0, axes: tuple[str, ...] = ("x", "y")) -> Trajectory:
    """Steady velocity plateaus for friction identification (velocity-command mode).

    For each level ``v`` in ``levels_rpm`` the command goes to ``+v`` and then ``-v`` (each
    held ``plateau_s``), joined by raised-cosine transitions of ``ramp_s``, starting and
    ending at rest. The other axes are commanded zero.

    Parameters
    ----------
    axis : str
        The axis swept.
    levels_rpm : tuple of float
        Plateau velocities [rpm], each run in both directions.
    plateau_s : float
        Duration of each plateau [s].
    ramp_s : float
        Duration of each transition [s].
    sample_period_s : float
        Sample period [s].
    lead_mm : float
        Table travel per motor revolution [mm] (reference position = integral of the
        command).
    axes : tuple of str
        All axes of the trajectory (the others are commanded zero).

    Returns
    -------
    Trajectory
        Velocity-command mode trajectory (test ``sweep``).

    Raises
    ------
    SimulationError
        ``axis`` not in ``axes``.
    """
    if axis not in axes:
        raise SimulationError(f"axis {axis!r} not in {axes}", field="axis")
    targets = [0.0]
    for v in levels_rpm:
        targets += [float(v), -float(v)]
    targets.append(0.0)
    n_r = max(1, int(round(ramp_s / sample_period_s)))
    n_p = int(round(plateau_s / sample_period_s))
    k = np.arange(n_r) / n_r
    shape = (1 - np.cos(np.pi * k)) / 2
    parts = [np.zeros(n_p // 2)]
    for a, b in zip(targets[:-1], targets[1:]):
        parts.append(a + (b - a) * shape)
        parts.append(np.full(n_p if b != 0.0 else n_p // 2, b))
    vcmd = np.concatenate(parts)
    return _open_loop(axis, vcmd, sample_period_s, lead_mm, axes,
                      {"test": "sweep", "notes": f"friction sweep of axis {axis.upper()}: "
                       f"plateaus of {plateau_s:g} s at +-{', '.join(f'{v:g}' for v in levels_rpm)}"
                       " rpm (velocity-command mode, position loop open)"})


def _ident_envelope(excitation: np.ndarray, offset_rpm: float, ts: float, lead_s: float
                    ) -> np.ndarray:
    n_l = int(round(lead_s / ts))
    k = np.arange(n_l) / n_l
    ramp = offset_rpm * (1 - np.cos(np.pi * k)) / 2
    settle = np.full(n_l, offset_rpm)
    return np.concatenate([np.zeros(10), ramp, settle, offset_rpm + excitation, ramp[::-1],
                           np.zeros(10)])


def prbs_sequence(n: int, *, bits: int = 11, period: int = 1) -> np.ndarray:
    """A maximum-length PRBS of +-1 from a ``bits``-bit Fibonacci LFSR.

    Taps are known for 7, 9, 10, 11 and 15 bits; each value is held ``period`` samples;
    deterministic (all-ones start).

    Parameters
    ----------
    n : int
        Samples wanted.
    bits : int
        LFSR length (the sequence repeats after ``2**bits - 1`` values).
    period : int
        Samples each value is held.

    Returns
    -------
    numpy.ndarray
        ``n`` values of +1 or -1.

    Raises
    ------
    SimulationError
        No taps known for ``bits``.
    """
    taps = {7: (7, 6), 9: (9, 5), 10: (10, 7), 11: (11, 9), 15: (15, 14)}
    if bits not in taps:
        raise SimulationError(f"bits must be one of {sorted(taps)}", field="bits")
    t1, t2 = taps[bits]
    state = (1 << bits) - 1
    out = np.empty(n)
    val = 1.0
    for i in range(n):
        if i % period == 0:
            bit = ((state >> (t1 - 1)) ^ (state >> (t2 - 1))) & 1
            state = ((state << 1) | bit) & ((1 << bits) - 1)
            val = 1.0 if bit else -1.0
        out[i] = val
    return out


def prbs_excitation(axis: str = "x", *, duration_s: float = 8.0, offset_rpm: float = 200.0,
                    amplitude_rpm: float = 100.0, period_samples: int = 1,
                    sample_period_s: float = 1e-3, lead_mm: float = 10.0,
                    axes: tuple[str, ...] = ("x", "y")) -> Trajectory:
    """PRBS velocity command for ARX identification, around ``offset_rpm`` (no reversal).

    0.5 s raised-cosine ramp to the offset and 0.5 s settling, ``duration_s`` of PRBS of
    +-``amplitude_rpm``, then the ramp back to rest. The excitation window is in ``notes``.

    Parameters
    ----------
    axis : str
        The axis excited.
    duration_s : float
        Duration of the PRBS [s].
    offset_rpm : float
        Mean velocity command [rpm].
    amplitude_rpm : float
        PRBS amplitude about the offset [rpm].
    period_samples : int
        Samples each PRBS value is held.
    sample_period_s : float
        Sample period [s].
    lead_mm : float
        Table travel per motor revolution [mm] (reference position = integral of the
        command).
    axes : tuple of str
        All axes of the trajectory (the others are commanded zero).

    Returns
    -------
    Trajectory
        Velocity-command mode trajectory (test ``prbs``).

    Raises
    ------
    SimulationError
        Not ``0 < amplitude_rpm < |offset_rpm|`` (the axis must never reverse).
    """
    if not 0 < amplitude_rpm < abs(offset_rpm):
        raise SimulationError("need 0 < amplitude_rpm < |offset_rpm| so the axis never "
                              "reverses", field="amplitude_rpm")
    n = int(round(duration_s / sample_period_s))
    ex = amplitude_rpm * prbs_sequence(n, period=period_samples)
    vcmd = _ident_envelope(ex, offset_rpm, sample_period_s, 0.5)
    t0 = (10 + 2 * int(round(0.5 / sample_period_s))) * sample_period_s
    return _open_loop(axis, vcmd, sample_period_s, lead_mm, axes,
                      {"test": "prbs", "notes": f"PRBS on axis {axis.upper()}: offset "
                       f"{offset_rpm:g} rpm, amplitude {amplitude_rpm:g} rpm, excitation from "
                       f"t = {t0:g} s to {t0 + duration_s:g} s (velocity-command mode)"})


def chirp_excitation(axis: str = "x", *, duration_s: float = 8.0, offset_rpm: float = 200.0,
                     amplitude_rpm: float = 100.0, f0_hz: float = 0.5, f1_hz: float = 200.0,
                     sample_period_s: float = 1e-3, lead_mm: float = 10.0,
                     axes: tuple[str, ...] = ("x", "y")) -> Trajectory:
    """Logarithmic chirp ``f0_hz`` -> ``f1_hz`` around ``offset_rpm`` (as :func:`prbs_excitation`).

    Parameters
    ----------
    axis : str
        The axis excited.
    duration_s : float
        Duration of the chirp [s].
    offset_rpm : float
        Mean velocity command [rpm].
    amplitude_rpm : float
        Chirp amplitude about the offset [rpm].
    f0_hz, f1_hz : float
        Start and end frequencies [Hz].
    sample_period_s : float
        Sample period [s].
    lead_mm : float
        Table travel per motor revolution [mm] (reference position = integral of the
        command).
    axes : tuple of str
        All axes of the trajectory (the others are commanded zero).

    Returns
    -------
    Trajectory
        Velocity-command mode trajectory (test ``chirp``).

    Raises
    ------
    SimulationError
        Not ``0 < amplitude_rpm < |offset_rpm|``.
    """
    from scipy.signal import chirp

    if not 0 < amplitude_rpm < abs(offset_rpm):
        raise SimulationError("need 0 < amplitude_rpm < |offset_rpm| so the axis never "
                              "reverses", field="amplitude_rpm")
    n = int(round(duration_s / sample_period_s))
    tt = np.arange(n) * sample_period_s
    ex = amplitude_rpm * chirp(tt, f0_hz, duration_s, f1_hz, method="logarithmic", phi=-90)
    vcmd = _ident_envelope(ex, offset_rpm, sample_period_s, 0.5)
    t0 = (10 + 2 * int(round(0.5 / sample_period_s))) * sample_period_s
    return _open_loop(axis, vcmd, sample_period_s, lead_mm, axes,
                      {"test": "chirp", "notes": f"log chirp {f0_hz:g}-{f1_hz:g} Hz on axis "
                       f"{axis.upper()}: offset {offset_rpm:g} rpm, amplitude {amplitude_rpm:g} "
                       f"rpm, from t = {t0:g} s to {t0 + duration_s:g} s"})


def circle_geometry(x_mm: np.ndarray, y_mm: np.ndarray, center_mm: tuple[float, float],
                    radius_mm: float, direction: str) -> PathGeometry:
    """CCC geometry of a circular reference: tangent = polar angle +- 90 deg, kappa = +-1/R.

    Parameters
    ----------
    x_mm, y_mm : numpy.ndarray
        Reference positions in the plane [mm].
    center_mm : (float, float)
        Circle centre [mm].
    radius_mm : float
        Circle radius [mm].
    direction : {'ccw', 'cw'}
        Direction of travel.

    Returns
    -------
    PathGeometry
        Tangent per sample and constant curvature.
    """
    sgn = 1.0 if direction == "ccw" else -1.0
    phi = np.arctan2(np.asarray(y_mm) - center_mm[1], np.asarray(x_mm) - center_mm[0])
    th = phi + sgn * np.pi / 2
    return PathGeometry(np.sin(th), np.cos(th), np.full(phi.shape, sgn / radius_mm))


def sampled_geometry(x_mm: np.ndarray, y_mm: np.ndarray, sample_period_s: float, *,
                     min_speed_mm_s: float = 1e-3) -> PathGeometry:
    """CCC geometry of an arbitrary sampled reference.

    The tangent comes from central differences (held through standstill), ``kappa = 0``
    (Koren's line gains; curvature is not estimated from samples, which may be quantised).

    Parameters
    ----------
    x_mm, y_mm : numpy.ndarray
        Reference positions in the plane [mm].
    sample_period_s : float
        Sample period [s].
    min_speed_mm_s : float
        Speed below which the previous tangent is held [mm/s].

    Returns
    -------
    PathGeometry
        Tangent per sample, zero curvature.
    """
    dx = np.gradient(np.asarray(x_mm, float))
    dy = np.gradient(np.asarray(y_mm, float))
    moving = np.hypot(dx, dy) > min_speed_mm_s * sample_period_s
    th = np.arctan2(dy, dx)
    if moving.any():
        idx = np.where(moving, np.arange(th.size), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(moving))
        idx[:first] = first
        th = th[idx]
    else:
        th = np.zeros_like(th)
    return PathGeometry(np.sin(th), np.cos(th), np.zeros_like(th))
