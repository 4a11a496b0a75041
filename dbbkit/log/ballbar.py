"""Ballbar test description (``--ballbar-test TEST.toml``) and circle logs from a capture.

A ballbar records the length of the bar, not where the machine is. The test description
says what the machine did, so that each sample gets its nominal angle::

    radius_mm = 50.0           # bar length
    feed_mm_min = 3000.0
    directions = ["ccw", "cw"] # in the order run
    lead_in_deg = 20.0         # per direction: arc before the data arc ...
    data_deg = 360.0           # ... the data arc ...
    lead_out_deg = 20.0        # ... and the arc after it
    start_deg = 0.0            # machine angle where each data arc starts
    pause_s = 1.0              # still time between directions
    start_s = 1.234            # optional: capture time at which the first lead-in starts

Optional keys: ``center_x_mm``, ``center_y_mm`` (0), ``plane`` (``xy``), ``machine``,
``controller``, ``length_at_radius_um`` (the reading at exactly ``radius_mm``, from a
calibrator; without it the radial deviation is taken about its mean over the data arcs,
so D and the radius change are zero by construction).

Schedule. With ``Omega = feed / R`` each direction runs lead-in, data and lead-out arcs
at constant feed, ``(lead_in + data + lead_out) / Omega`` seconds, followed by
``pause_s`` before the next direction. A ccw data arc runs from ``start_deg`` to
``start_deg + data_deg``, a cw one from ``start_deg`` to ``start_deg - data_deg``; the
angle at capture time ``t`` is ``start_deg + s Omega (t - t_data)`` (``s`` = +1 ccw).

Locating the test without ``start_s`` (:func:`locate_test`). A test starts and ends with
a radial move (the machine feeds the bar in, and out at the end): a length change of at
least :data:`STEP_MIN_UM` within :data:`STEP_WINDOW_S`, far beyond the circle's
deviations. Between radial moves the bar rests at circle length: these are the
*stretches on the circle*. The test is the stretch whose duration matches the
schedule's (within :data:`DURATION_TOLERANCE` and :data:`DURATION_SLACK_S`), or one
stretch per direction when the bar is fed in and out for each direction. The first
lead-in starts at the stretch's start plus half the slack (its duration minus the
schedule's). The timing is then good to about half the slack plus the acceleration lag;
fusion with the encoder log refines it (:mod:`dbbkit.dbb.fusion`).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogValidationError
from dbbkit.log.ballbar_capture import BallbarCapture
from dbbkit.log.model import DIRECTIONS, PLANES, Metadata, ServoLog
from dbbkit.log.testkey import PLANE_AXES

STEP_MIN_UM = 200.0
STEP_WINDOW_S = 0.2
DURATION_TOLERANCE = 0.03
DURATION_SLACK_S = 0.5
SMOOTH_S = 0.01

_REQUIRED = ("radius_mm", "feed_mm_min", "directions", "lead_in_deg", "data_deg",
             "lead_out_deg", "start_deg", "pause_s")
_OPTIONAL = ("start_s", "center_x_mm", "center_y_mm", "plane", "machine", "controller",
             "length_at_radius_um")

__all__ = ["BallbarTest", "DirectionSchedule", "Located", "load_ballbar_test", "locate_test",
           "ballbar_logs", "whole_test_log", "radial_deviation_um"]


@dataclass(frozen=True)
class DirectionSchedule:
    """Capture times [s] of one direction: lead-in start, data start and end, lead-out end.

    Attributes
    ----------
    direction : {'ccw', 'cw'}
        The direction run.
    lead_in_s : float
        Capture time at which the lead-in arc starts [s].
    data_start_s, data_stop_s : float
        Capture times at which the data arc starts and ends [s].
    lead_out_stop_s : float
        Capture time at which the lead-out arc ends [s].
    """

    direction: str
    lead_in_s: float
    data_start_s: float
    data_stop_s: float
    lead_out_stop_s: float

    @property
    def sign(self) -> float:
        """``+1`` for ccw, ``-1`` for cw (the sign ``s`` of the angle's rate)."""
        return 1.0 if self.direction == "ccw" else -1.0


@dataclass(frozen=True)
class BallbarTest:
    """A ballbar test description (module docstring); angles in degrees.

    Attributes
    ----------
    radius_mm : float
        Bar length, the circle's radius [mm].
    feed_mm_min : float
        Feed [mm/min].
    directions : tuple of str
        ``'ccw'`` and/or ``'cw'`` in the order run.
    lead_in_deg, data_deg, lead_out_deg : float
        Per direction: the arcs before, of and after the data [deg].
    start_deg : float
        Machine angle where each data arc starts [deg].
    pause_s : float
        Still time between directions [s].
    start_s : float or None
        Capture time at which the first lead-in starts [s]; None: located from the signal.
    center_x_mm, center_y_mm : float
        Circle centre [mm].
    plane : str
        The circle's plane, ``'xy'``, ``'yz'`` or ``'zx'``.
    machine, controller : str or None
        Metadata copied into the logs built.
    length_at_radius_um : float or None
        The bar's reading at exactly ``radius_mm`` (from a calibrator) [µm]; None: the
        radial deviation is taken about its mean over the data arcs.
    path : str or None
        The TOML file read.
    """

    radius_mm: float
    feed_mm_min: float
    directions: tuple[str, ...]
    lead_in_deg: float
    data_deg: float
    lead_out_deg: float
    start_deg: float
    pause_s: float
    start_s: float | None = None
    center_x_mm: float = 0.0
    center_y_mm: float = 0.0
    plane: str = "xy"
    machine: str | None = None
    controller: str | None = None
    length_at_radius_um: float | None = None
    path: str | None = None

    @property
    def omega_rad_s(self) -> float:
        """Angular speed [rad/s] = feed / radius."""
        return self.feed_mm_min / 60.0 / self.radius_mm

    def arc_s(self, deg: float) -> float:
        """Time [s] to run ``deg`` degrees at the feed.

        Parameters
        ----------
        deg : float
            Arc [deg].

        Returns
        -------
        float
            ``radians(deg) / omega`` [s].
        """
        return math.radians(deg) / self.omega_rad_s

    @property
    def direction_s(self) -> float:
        """Duration of one direction: lead-in + data + lead-out [s]."""
        return self.arc_s(self.lead_in_deg + self.data_deg + self.lead_out_deg)

    @property
    def total_s(self) -> float:
        """From the first lead-in to the last lead-out [s]."""
        n = len(self.directions)
        return n * self.direction_s + (n - 1) * self.pause_s

    def schedule(self, start_s: float, *, per_direction: tuple[float, ...] | None = None
                 ) -> list[DirectionSchedule]:
        """Capture times of every direction.

        Parameters
        ----------
        start_s : float
            Capture time at which the first lead-in starts [s].
        per_direction : tuple of float, optional
            Capture time of each direction's lead-in [s] (the bar fed in and out for each
            direction); overrides ``start_s`` and the pauses.

        Returns
        -------
        list of DirectionSchedule
            One per direction, in the order run.
        """
        out = []
        t = start_s
        for k, d in enumerate(self.directions):
            if per_direction is not None:
                t = per_direction[k]
            t1 = t + self.arc_s(self.lead_in_deg)
            t2 = t1 + self.arc_s(self.data_deg)
            t3 = t2 + self.arc_s(self.lead_out_deg)
            out.append(DirectionSchedule(d, t, t1, t2, t3))
            t = t3 + self.pause_s
        return out

    def to_json(self) -> dict[str, Any]:
        """The description's keys as in the TOML file (tuples as lists, None values left out).

        Returns
        -------
        dict
            Key -> value, in the order of the known keys.
        """
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in
                ((f, getattr(self, f)) for f in _REQUIRED + _OPTIONAL) if v is not None}


def _number(raw: Any, key: str, path: str, *, positive: bool = False,
            nonneg: bool = False) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        raise LogValidationError(f"{key} must be a finite number, got {str(raw)[:40]!r}",
                                 path=path, field=key)
    if positive and raw <= 0:
        raise LogValidationError(f"{key} must be > 0, got {raw!r}", path=path, field=key)
    if nonneg and raw < 0:
        raise LogValidationError(f"{key} must be >= 0, got {raw!r}", path=path, field=key)
    return float(raw)


def load_ballbar_test(path: str | Path) -> BallbarTest:
    """Read and check a test description TOML (module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The TOML file.

    Returns
    -------
    BallbarTest
        The description, ``path`` set to the file.

    Raises
    ------
    LogParseError, LogValidationError
        Not TOML, a missing or unknown key, a value of the wrong type or range; the
        message names the file and the key.
    """
    from dbbkit.errors import LogParseError
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LogValidationError("no such test description", path=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogParseError(f"cannot read the test description: {exc}", path=p) from None
    except tomllib.TOMLDecodeError as exc:
        raise LogParseError(f"not valid TOML: {str(exc)[:120]}", path=p) from None
    sp = str(p)
    for key in _REQUIRED:
        if key not in raw:
            raise LogValidationError(f"missing '{key}' (a ballbar test needs "
                                     f"{', '.join(_REQUIRED)})", path=sp, field=key)
    unknown = [k for k in raw if k not in _REQUIRED + _OPTIONAL]
    if unknown:
        raise LogValidationError(f"unknown key '{unknown[0]}' (known: "
                                 f"{', '.join(_REQUIRED + _OPTIONAL)})", path=sp,
                                 field=unknown[0])
    dirs = raw["directions"]
    if (not isinstance(dirs, list) or not dirs or len(dirs) > 2
            or any(not isinstance(d, str) or d.lower() not in DIRECTIONS for d in dirs)
            or len({d.lower() for d in dirs}) != len(dirs)):
        raise LogValidationError(f"directions must list 'ccw' and/or 'cw' in the order run, "
                                 f"each once, got {str(dirs)[:60]!r}", path=sp,
                                 field="directions")
    kw: dict[str, Any] = {
        "radius_mm": _number(raw["radius_mm"], "radius_mm", sp, positive=True),
        "feed_mm_min": _number(raw["feed_mm_min"], "feed_mm_min", sp, positive=True),
        "directions": tuple(d.lower() for d in dirs),
        "lead_in_deg": _number(raw["lead_in_deg"], "lead_in_deg", sp, nonneg=True),
        "data_deg": _number(raw["data_deg"], "data_deg", sp, positive=True),
        "lead_out_deg": _number(raw["lead_out_deg"], "lead_out_deg", sp, nonneg=True),
        "start_deg": _number(raw["start_deg"], "start_deg", sp),
        "pause_s": _number(raw["pause_s"], "pause_s", sp, nonneg=True),
        "path": sp,
    }
    if kw["data_deg"] > 720:
        raise LogValidationError(f"data_deg must be <= 720, got {kw['data_deg']!r}", path=sp,
                                 field="data_deg")
    for key in ("start_s", "center_x_mm", "center_y_mm", "length_at_radius_um"):
        if key in raw:
            kw[key] = _number(raw[key], key, sp, nonneg=key == "start_s")
    for key in ("machine", "controller", "plane"):
        if key in raw:
            if not isinstance(raw[key], str) or not raw[key].strip():
                raise LogValidationError(f"{key} must be a non-empty string", path=sp, field=key)
            kw[key] = raw[key].strip()
    if kw.get("plane", "xy") not in PLANES:
        raise LogValidationError(f"plane must be one of {', '.join(PLANES)}, got "
                                 f"{kw['plane'][:20]!r}", path=sp, field="plane")
    return BallbarTest(**kw)


# ---- locating the test in the capture -------------------------------------------------------
@dataclass(frozen=True)
class Located:
    """Where the test lies in the capture.

    Attributes
    ----------
    schedule : list of DirectionSchedule
        Capture times of each direction.
    how : str
        ``'start_s'`` (given) or ``'radial moves'`` (located from the signal).
    uncertainty_s : float
        Half the slack between the stretch found and the schedule [s] (0 when given).
    stretches : list of (float, float)
        The stretches on the circle that were found, start and stop [s] (located only).
    notes : tuple of str
        How the test was located.
    """

    schedule: list[DirectionSchedule]
    how: str
    uncertainty_s: float = 0.0
    stretches: list[tuple[float, float]] = field(default_factory=list)
    notes: tuple[str, ...] = ()


def _running_median(x: np.ndarray, k: int) -> np.ndarray:
    if k <= 1:
        return x
    from scipy.ndimage import median_filter
    return median_filter(x, size=k, mode="nearest")


def stretches_on_circle(capture: BallbarCapture) -> tuple[list[tuple[int, int]], list[bool]]:
    """Sample ranges between radial moves, and whether each is bounded by moves at both ends.

    A sample is in a radial move when the length (10 ms running median) changes by more
    than :data:`STEP_MIN_UM` between ``STEP_WINDOW_S / 2`` before and after it; each move is
    then trimmed to where the length comes within the band of the neighbouring stretch.

    Parameters
    ----------
    capture : BallbarCapture
        The capture.

    Returns
    -------
    (list of (int, int), list of bool)
        Sample slices ``(start, stop)`` of the stretches, and per stretch whether a radial
        move bounds it on both sides.
    """
    rate = capture.nominal_sample_rate_hz
    x = _running_median(np.asarray(capture.length_delta_um), max(1, int(round(SMOOTH_S * rate))
                                                               | 1))
    n = x.size
    h = max(1, int(round(STEP_WINDOW_S * rate / 2)))
    jump = np.zeros(n, dtype=bool)
    if n > 2 * h:
        d = np.abs(x[2 * h:] - x[:-2 * h])
        jump[h:n - h] = d > STEP_MIN_UM
    # runs of non-jump samples
    edges = np.diff(np.concatenate([[1], jump.astype(np.int8), [1]]))
    starts = np.flatnonzero(edges == -1)
    stops = np.flatnonzero(edges == 1)
    out, bounded = [], []
    for a, b in zip(starts.tolist(), stops.tolist()):
        if b - a < 2:
            continue
        core = x[a:b]
        lo, hi = np.percentile(core, [0.5, 99.5])
        pad = 0.25 * (hi - lo) + 2.0
        lo, hi = lo - pad, hi + pad
        # extend into the neighbouring moves while the length stays in the band
        while a > 0 and jump[a - 1] and lo <= x[a - 1] <= hi:
            a -= 1
        while b < n and jump[b] and lo <= x[b] <= hi:
            b += 1
        out.append((a, b))
        bounded.append(a > 0 and b < n and bool(jump[a - 1]) and bool(jump[b]))
    return out, bounded


def locate_test(capture: BallbarCapture, test: BallbarTest) -> Located:
    """The schedule of the test in the capture (module docstring).

    Parameters
    ----------
    capture : BallbarCapture
        The capture.
    test : BallbarTest
        The test description; with ``start_s`` the schedule is taken as given.

    Returns
    -------
    Located
        The schedule and how it was found.

    Raises
    ------
    LogValidationError
        ``start_s`` puts the test outside the capture, or (without ``start_s``) no stretch
        between radial moves matches the schedule; the message lists what was found and
        what was expected.
    """
    t = capture.time_s
    t0, t1 = float(t[0]), float(t[-1])
    where = capture.path
    if test.start_s is not None:
        sched = test.schedule(test.start_s)
        if sched[0].lead_in_s < t0 - 0.5 / capture.nominal_sample_rate_hz or \
                sched[-1].lead_out_stop_s > t1 + 0.5 / capture.nominal_sample_rate_hz:
            raise LogValidationError(
                f"the test described in {Path(test.path or 'TEST.toml').name} runs from "
                f"{sched[0].lead_in_s:.3f} s to {sched[-1].lead_out_stop_s:.3f} s (start_s "
                f"{test.start_s:g} s, {test.total_s:.3f} s long) but the capture holds "
                f"{t0:.3f} s to {t1:.3f} s: arcs cut off, or a wrong start_s, radius or feed",
                path=where, field="start_s")
        return Located(sched, "start_s")
    ranges, bounded = stretches_on_circle(capture)
    found = [(float(t[a]), float(t[b - 1])) for a, b in ranges]
    inner = [(s, e) for (s, e), ok in zip(found, bounded) if ok]

    def fits(duration: float, expected: float) -> bool:
        slack = duration - expected
        return -DURATION_SLACK_S <= slack <= max(DURATION_SLACK_S, DURATION_TOLERANCE * expected)

    for s, e in inner:
        if fits(e - s, test.total_s):
            slack = max(0.0, (e - s) - test.total_s)
            start = s + slack / 2 if (e - s) >= test.total_s else s
            return Located(test.schedule(start), "radial moves", slack / 2 + 0.5 *
                           capture.sample_period_s, found,
                           (f"test located between the radial moves at {s:.3f} s and {e:.3f} s "
                            f"(slack {slack:.3f} s split evenly)",))
    ndir = len(test.directions)
    if ndir > 1:
        # the bar fed in and out for each direction: the stretches of one direction's length
        # (off-circle stretches between them are where the bar rests outside)
        grp = [(s, e) for s, e in inner if fits(e - s, test.direction_s)]
        if len(grp) == ndir:
            starts = tuple(s + max(0.0, (e - s) - test.direction_s) / 2 for s, e in grp)
            slack = max(max(0.0, (e - s) - test.direction_s) for s, e in grp)
            return Located(test.schedule(starts[0], per_direction=starts),
                           "radial moves", slack / 2 + 0.5 * capture.sample_period_s,
                           found, ("each direction located between its own radial moves",))
    desc = ", ".join(f"{e - s:.2f} s" + ("" if ok else " (not bounded by radial moves)")
                     for (s, e), ok in zip(found, bounded)) or "none"
    per_dir = (f" (or {ndir} stretches of {test.direction_s:.2f} s, one per direction)"
               if ndir > 1 else "")
    raise LogValidationError(
        f"cannot locate the ballbar arcs: found {len(found)} stretch(es) on the circle between "
        f"radial moves ({desc}); the test description ({test.radius_mm:g} mm at "
        f"{test.feed_mm_min:g} mm/min, {'+'.join(test.directions)}) needs one of "
        f"{test.total_s:.2f} s{per_dir}, bounded by radial moves of >= {STEP_MIN_UM:g} um; "
        f"check radius_mm and feed_mm_min, or give start_s", path=where, field="start_s")


# ---- logs ---------------------------------------------------------------------------------
def radial_deviation_um(capture: BallbarCapture, test: BallbarTest,
                        schedule: list[DirectionSchedule]) -> tuple[np.ndarray, float]:
    """Radial deviation of every sample [µm] and the zero used (reading at ``radius_mm``).

    The zero is ``length_at_radius_um`` when given, else the mean reading over the data
    arcs (the bar's reading is relative).

    Parameters
    ----------
    capture : BallbarCapture
        The capture (length change [µm]).
    test : BallbarTest
        The test description.
    schedule : list of DirectionSchedule
        Where the data arcs are.

    Returns
    -------
    (numpy.ndarray, float)
        The radial deviation of every capture sample [µm] and the zero subtracted [µm].
    """
    L = np.asarray(capture.length_delta_um)
    if test.length_at_radius_um is not None:
        zero = float(test.length_at_radius_um)
    else:
        t = capture.time_s
        m = np.zeros(t.size, dtype=bool)
        for d in schedule:
            m |= (t >= d.data_start_s) & (t <= d.data_stop_s)
        zero = float(L[m].mean()) if m.any() else float(np.median(L))
    return L - zero, zero


def _metadata(capture: BallbarCapture, test: BallbarTest, direction: str | None,
              zero: float, how: str) -> Metadata:
    md: dict[str, Any] = {"sample_period_s": capture.sample_period_s, "test": "circle",
                          "feed_mm_min": test.feed_mm_min, "radius_mm": test.radius_mm,
                          "center_x_mm": test.center_x_mm, "center_y_mm": test.center_y_mm,
                          "feedback": "ballbar", "source": "qc20", "plane": test.plane}
    if direction is not None:
        md["direction"] = direction
    if test.machine:
        md["machine"] = test.machine
    if test.controller:
        md["controller"] = test.controller
    md["notes"] = (f"QC20-W capture; angle from time and feed ({how}); radial deviation about "
                   f"the reading {zero:.3f} um" + ("" if test.length_at_radius_um is not None
                                                    else " (mean over the data arcs)"))
    return Metadata.from_mapping(md)


def _header(capture: BallbarCapture, test: BallbarTest) -> dict[str, str]:
    hdr = {f"capture.{k}": str(v) for k, v in capture.info.items()}
    hdr.update({f"test.{k}": str(v) for k, v in test.to_json().items()})
    return hdr


def _columns(test: BallbarTest, t: np.ndarray, theta: np.ndarray, dr_um: np.ndarray) -> dict:
    a1, a2 = PLANE_AXES[test.plane]
    c, s = np.cos(theta), np.sin(theta)
    r = test.radius_mm
    rf = r + dr_um * 1e-3
    return {"t": t, f"{a1}_cmd": test.center_x_mm + r * c, f"{a2}_cmd": test.center_y_mm + r * s,
            f"{a1}_fb": test.center_x_mm + rf * c, f"{a2}_fb": test.center_y_mm + rf * s}


def nominal_angle_rad(test: BallbarTest, d: DirectionSchedule, t: np.ndarray) -> np.ndarray:
    """Nominal angle [rad] at capture times ``t`` of direction ``d`` (moving arcs only).

    ``start_deg + s Omega (t - t_data)`` (module docstring, "Schedule").

    Parameters
    ----------
    test : BallbarTest
        The test description (start angle, feed, radius).
    d : DirectionSchedule
        The direction's schedule.
    t : numpy.ndarray
        Capture times [s].

    Returns
    -------
    numpy.ndarray
        Angles [rad], not wrapped.
    """
    return math.radians(test.start_deg) + d.sign * test.omega_rad_s * (t - d.data_start_s)


def ballbar_logs(capture: BallbarCapture, test: BallbarTest, *,
                 located: Located | None = None) -> list[ServoLog]:
    """One circle log per direction, holding its data arc (module docstring).

    Each sample's nominal angle comes from its time and the feed; ``x_cmd, y_cmd`` are the
    nominal point, ``x_fb, y_fb`` the point at ``R + dr`` along the same angle (as for the
    polar trace); metadata ``feedback = ballbar``.

    Parameters
    ----------
    capture : BallbarCapture
        The capture.
    test : BallbarTest
        The test description.
    located : Located, optional
        Where the test is (default: :func:`locate_test`).

    Returns
    -------
    list of ServoLog
        One log per direction in the order run, positions in mm, time in s.

    Raises
    ------
    LogValidationError
        The test cannot be located (:func:`locate_test`).
    """
    loc = located or locate_test(capture, test)
    dr, zero = radial_deviation_um(capture, test, loc.schedule)
    t = np.asarray(capture.time_s)
    half = 0.5 * capture.sample_period_s
    logs = []
    for d in loc.schedule:
        # every sample within the data arc, and one past each end, so that it covers the arc
        i0 = max(0, int(np.searchsorted(t, d.data_start_s - half)) - 1)
        i1 = min(t.size, int(np.searchsorted(t, d.data_stop_s + half)) + 1)
        sl = slice(i0, i1)
        theta = nominal_angle_rad(test, d, t[sl])
        logs.append(ServoLog(columns=_columns(test, t[sl], theta, dr[sl]),
                             metadata=_metadata(capture, test, d.direction, zero, loc.how),
                             source_format="qc20", source_path=capture.path,
                             header=_header(capture, test)))
    return logs


def whole_test_log(capture: BallbarCapture, test: BallbarTest, *,
             located: Located | None = None) -> ServoLog:
    """The whole test as one circle log: every direction's lead-in, data and lead-out arcs
    and the pauses between them (the machine still at the end of the previous direction).

    Analyses of this log evaluate the 360 degrees centred in each constant-feed run, which
    is the data arc when ``lead_in_deg == lead_out_deg``; :func:`ballbar_logs` gives the
    data arcs exactly.

    Parameters
    ----------
    capture : BallbarCapture
        The capture.
    test : BallbarTest
        The test description.
    located : Located, optional
        Where the test is (default: :func:`locate_test`).

    Returns
    -------
    ServoLog
        One log, positions in mm, time in s; metadata ``direction`` only for a
        one-direction test.

    Raises
    ------
    LogValidationError
        The test cannot be located (:func:`locate_test`).
    """
    loc = located or locate_test(capture, test)
    dr, zero = radial_deviation_um(capture, test, loc.schedule)
    t = np.asarray(capture.time_s)
    first, last = loc.schedule[0].lead_in_s, loc.schedule[-1].lead_out_stop_s
    i0 = int(np.searchsorted(t, first))
    i1 = int(np.searchsorted(t, last, side="right"))
    tt = t[i0:i1]
    theta = np.full(tt.size, math.radians(test.start_deg))
    for k, d in enumerate(loc.schedule):
        nxt = loc.schedule[k + 1].lead_in_s if k + 1 < len(loc.schedule) else np.inf
        moving = (tt >= d.lead_in_s) & (tt <= d.lead_out_stop_s)
        theta[moving] = nominal_angle_rad(test, d, tt[moving])
        still = (tt > d.lead_out_stop_s) & (tt < nxt)
        theta[still] = nominal_angle_rad(test, d, np.array([d.lead_out_stop_s]))[0]
    md = _metadata(capture, test, None if len(test.directions) > 1 else test.directions[0],
                   zero, loc.how)
    return ServoLog(columns=_columns(test, tt, theta, dr[i0:i1]), metadata=md,
                    source_format="qc20", source_path=capture.path,
                    header=_header(capture, test))
