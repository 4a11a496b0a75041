"""Automatic evaluation arc of a circular test (ISO 230-4:2022, test procedure).

A recorded circle holds more than the evaluation arc: the feed ramps up from and
down to standstill, and the trajectory usually includes overshoot arcs (run-in and
run-out at constant feed) so that the evaluated 360 degrees are contoured at the
programmed feed. The standard evaluates only the data arc traversed at constant
feed. This module finds it from the **command** signals, so that servo errors
cannot move the window:

1. the command angle about the nominal centre, unwrapped; samples whose command
   lies off the nominal circle (lead-in lines) are excluded;
2. the path speed from a centred difference over ``2m`` samples, with ``m`` chosen
   so that the difference spans >= 0.25 mm of arc (command quantisation < 0.2 %);
3. the nominal feed: metadata ``feed_mm_min`` when the commands reach it, else the
   plateau of the path speed (:func:`plateau_speed`: the most populated 1 % band,
   so that long feed ramps inside the revolution do not pull it down); a sample is at constant feed when its speed is
   within ``feed_tolerance`` (default 1 %) of it; ``m`` samples are trimmed from
   each end of every constant-feed run (the smoothing width);
4. per direction (sign of the angular speed: ccw positive) the longest constant-feed
   run; when it sweeps >= 360 degrees the evaluation arc is the **360 degrees centred
   in the run** (overshoot arcs dropped symmetrically); otherwise the arc is partial,
   which is an error unless ``allow_partial=True`` (then it is evaluated and flagged).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbkit.errors import AnalysisError
from dbbkit.geometry import on_circle_tolerance_mm
from dbbkit.metrics import median

TWO_PI = 2.0 * np.pi
MIN_ARC_SAMPLES = 36
FEED_TOLERANCE = 0.01
SMOOTH_ARC_MM = 0.25


@dataclass(frozen=True)
class EvaluationArc:
    """The evaluated samples of one direction of a circular test.

    Attributes
    ----------
    direction : {'ccw', 'cw'}
        Direction of travel (ccw: positive angular speed about the centre).
    start, stop : int
        Sample slice ``start:stop`` of the log.
    sweep_deg : float
        Angle swept by the command over the window [deg] (< 360 means partial).
    partial : bool
        True when less than one full revolution at constant feed was available.
    feed_mm_min : float
        Mean commanded path speed over the window [mm/min].
    run_sweep_deg : float
        Angle of the whole constant-feed run the window was taken from [deg].
    dropped_deg : tuple of float
        Constant-feed arc dropped before and after the window [deg] (overshoot arcs).
    start_angle_deg : float
        Command angle about the nominal centre at the window's first sample, in
        ``[0, 360)`` [deg].
    notes : tuple of str
        What the search noticed (metadata feed not reached, several runs, partial arc).
    """

    direction: str
    start: int
    stop: int
    sweep_deg: float
    partial: bool
    feed_mm_min: float
    run_sweep_deg: float
    dropped_deg: tuple[float, float]
    start_angle_deg: float
    notes: tuple[str, ...] = field(default=())

    @property
    def n_samples(self) -> int:
        """Samples in the window, ``stop - start``."""
        return self.stop - self.start

    def mask(self, n: int) -> np.ndarray:
        """Boolean mask of the window over a log of ``n`` samples.

        Parameters
        ----------
        n : int
            Samples in the log.

        Returns
        -------
        numpy.ndarray of bool
            True on ``start:stop``.
        """
        m = np.zeros(n, dtype=bool)
        m[self.start:self.stop] = True
        return m


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the True runs of ``mask``."""
    mask = np.asarray(mask, bool)
    if mask.size == 0:
        return []
    # the runs of equal values start where the mask changes; keep the True ones
    edges = np.concatenate([[0], np.flatnonzero(mask[1:] != mask[:-1]) + 1, [mask.size]])
    true = mask[edges[:-1]]
    return list(zip(edges[:-1][true].tolist(), edges[1:][true].tolist()))


def unwrap_rad(angle_rad: np.ndarray) -> np.ndarray:
    """``numpy.unwrap(angle_rad)`` bit for bit, about 6x faster on long logs [rad].

    The correction is computed (by numpy's own formula) only at the steps of at least
    pi, where numpy's is non-zero; its running sum is then numpy's exactly, because
    adding the zeros in between changes no partial sum.

    Parameters
    ----------
    angle_rad : array_like
        Angles [rad], wrapped to any range.

    Returns
    -------
    numpy.ndarray of float64
        The unwrapped angles [rad]: consecutive differences below pi in magnitude.
    """
    p = np.asarray(angle_rad, dtype=np.float64)
    if p.size < 2:
        return p.copy()
    dd = np.diff(p)
    jumps = np.flatnonzero(np.abs(dd) >= np.pi)
    if jumps.size == 0:
        return p.copy()
    d = dd[jumps]
    ddmod = np.mod(d + np.pi, TWO_PI) - np.pi
    ddmod[(ddmod == -np.pi) & (d > 0)] = np.pi
    up = np.empty_like(p)
    up[0] = p[0]
    if jumps.size > 64:
        correct = np.zeros(dd.size)
        correct[jumps] = ddmod - d
        up[1:] = p[1:] + np.cumsum(correct)
        return up
    # few jumps: the running sum is constant between them, so each run of samples gets
    # its partial sum added (the sums numpy's cumsum forms, in its order)
    sums = np.cumsum(ddmod - d)
    edges = np.concatenate([[1], jumps + 1, [p.size]]).tolist()
    offsets = [0.0] + sums.tolist()
    for a, b, c in zip(edges[:-1], edges[1:], offsets):
        np.add(p[a:b], c, out=up[a:b])
    return up


def _median(x: np.ndarray) -> float:
    """``numpy.median(x)`` exactly, for long arrays by selecting only among the values
    near the middle: a strided sample brackets the middle order statistics, one count
    checks the bracket holds them, and only the values inside it are partitioned (the
    same order statistics; their mean taken as numpy takes it). Falls back to
    ``numpy.median`` when the bracket misses or ``x`` is not all finite."""
    x = np.asarray(x, float)
    n = x.size
    if n < 1 << 14 or not np.isfinite(x.sum()):  # (a finite sum has no NaN)
        return float(median(x))
    k0, k1 = (n - 1) // 2, n // 2  # the middle order statistics (equal for odd n)
    sub = np.sort(x[::n // 2048])
    m = sub.size
    lo_v = sub[max(0, m // 2 - 64)]
    hi_v = sub[min(m - 1, m // 2 + 64)]
    below = int(np.count_nonzero(x < lo_v))
    inside = x[(x >= lo_v) & (x <= hi_v)]
    if not (below <= k0 and k1 < below + inside.size):
        return float(median(x))
    part = np.partition(inside, [k0 - below, k1 - below])
    if k0 == k1:
        return float(part[k0 - below])
    return float(np.mean(part[k0 - below:k1 - below + 1]))


def plateau_speed(speed: np.ndarray, tolerance: float = FEED_TOLERANCE) -> float:
    """The plateau of a path-speed series: the most populated ``+-tolerance`` band.

    The band ``[v (1 - tol), v (1 + tol)]`` holding the most samples is found on the
    sorted speeds (a feed ramp crosses any such band quickly, the plateau sits in
    one); the plateau is the median of the samples within ``tolerance`` of that
    band's median (one refinement). Unlike the median of the fast samples, it is not
    pulled down by long ramps or S-curves.

    Parameters
    ----------
    speed : array_like
        Path speeds of the moving samples (any unit; the result has the same unit).
        Non-positive values are ignored.
    tolerance : float
        Relative half-width of the band (default 1 %, the constant-feed tolerance).

    Returns
    -------
    float
        The plateau speed, in the unit of ``speed``.

    Raises
    ------
    AnalysisError
        If no speed is positive (no commanded motion).
    """
    s = np.sort(np.asarray(speed, float)[np.asarray(speed, float) > 0])
    if s.size == 0:
        raise AnalysisError("no commanded motion: the path speed is zero everywhere")
    # band [s_i, s_i (1 + tol) / (1 - tol)]: a +-tol band about its centre
    j = np.searchsorted(s, s * (1 + tolerance) / (1 - tolerance), side="right")
    counts = j - np.arange(s.size)
    i = int(np.argmax(counts))
    v = float(median(s[i:j[i]]))
    lo = int(np.searchsorted(s, v * (1 - tolerance), side="left"))
    hi = int(np.searchsorted(s, v * (1 + tolerance), side="right"))
    return float(median(s[lo:hi])) if hi > lo else v


def find_evaluation_arcs(t_s: np.ndarray, u_cmd_mm: np.ndarray, v_cmd_mm: np.ndarray,
                         center_mm: tuple[float, float], radius_mm: float, *,
                         feed_mm_min: float | None = None, allow_partial: bool = False,
                         feed_tolerance: float = FEED_TOLERANCE,
                         source: str | None = None,
                         command_radius_mm: np.ndarray | None = None) -> list[EvaluationArc]:
    """The evaluation arc of each direction present in a circle log (method in the module doc).

    Parameters
    ----------
    t_s : numpy.ndarray
        Sample times [s].
    u_cmd_mm, v_cmd_mm : numpy.ndarray
        Commanded coordinates in the circle's plane [mm].
    center_mm : (float, float)
        Nominal circle centre in that plane [mm].
    radius_mm : float
        Nominal circle radius [mm].
    feed_mm_min : float, optional
        Programmed feed (metadata) [mm/min]; used as the nominal feed when the commands
        reach it, else noted and the commanded plateau used.
    allow_partial : bool
        Evaluate less than 360 degrees (flagged ``partial``) instead of raising.
    feed_tolerance : float
        Relative band about the nominal feed that counts as constant feed (default 1 %).
    source : str, optional
        Name of the log (file name) that error messages start with.
    command_radius_mm : numpy.ndarray, optional
        ``hypot(u_cmd - cx, v_cmd - cy)`` [mm] when the caller has it (it is not
        computed again).

    Returns
    -------
    list of EvaluationArc
        One per direction found, ccw first.

    Raises
    ------
    AnalysisError
        No commanded motion, no constant-feed arc, less than one revolution (unless
        ``allow_partial``), or fewer than :data:`MIN_ARC_SAMPLES` samples in the window.
    """
    where = f"{source}: " if source else ""
    n = t_s.size
    cx, cy = center_mm
    du, dv = u_cmd_mm - cx, v_cmd_mm - cy
    theta = unwrap_rad(np.arctan2(dv, du))
    dist = np.hypot(du, dv) if command_radius_mm is None else command_radius_mm
    on = np.abs(dist - radius_mm) <= on_circle_tolerance_mm(radius_mm)
    step_mm = np.abs(np.diff(theta)) * radius_mm
    moving = step_mm[step_mm > 0]
    if moving.size == 0:
        raise AnalysisError(f"{where}the commanded position never moves; not a circular test")
    m = int(np.clip(np.ceil(SMOOTH_ARC_MM / (2 * _median(moving))), 1, max(1, n // 100)))
    omega = np.zeros(n)
    if n > 2 * m:
        omega[m:n - m] = (theta[2 * m:] - theta[:n - 2 * m]) / (t_s[2 * m:] - t_s[:n - 2 * m])
        # one-sided differences at the ends of the log (a trace may start at full feed)
        omega[:m] = (theta[m:2 * m] - theta[:m]) / (t_s[m:2 * m] - t_s[:m])
        omega[n - m:] = (theta[n - m:] - theta[n - 2 * m:n - m]) / (t_s[n - m:]
                                                                   - t_s[n - 2 * m:n - m])
    speed = np.abs(omega) * radius_mm * 60.0  # mm/min
    notes: list[str] = []
    fast = speed[on & (speed > 0)]
    if fast.size == 0:
        raise AnalysisError(f"{where}no commanded motion along the nominal circle")
    measured = plateau_speed(fast, feed_tolerance)
    nominal = measured
    if feed_mm_min is not None:
        at_meta = np.abs(speed - feed_mm_min) <= feed_tolerance * feed_mm_min
        if np.count_nonzero(at_meta & on) >= MIN_ARC_SAMPLES:
            nominal = float(feed_mm_min)
        else:
            notes.append(f"metadata feed {feed_mm_min:g} mm/min is not reached by the commands; "
                         f"evaluated at the commanded feed {measured:.6g} mm/min")
    const = on & (np.abs(speed - nominal) <= feed_tolerance * nominal)
    arcs: list[EvaluationArc] = []
    turn = np.sign(omega)
    for direction, sign in (("ccw", 1.0), ("cw", -1.0)):
        runs = []
        for a, b in _runs(const & (turn == sign)):
            # trim the smoothing width where the run meets a ramp (not at the log's ends)
            a, b = (a + m if a > 0 else a), (b - m if b < n else b)
            if b - a >= 2:
                # the window is half-open: N samples 1/N revolution apart cover 360 deg
                runs.append((abs(theta[b - 1] - theta[a]) + abs(theta[b - 1] - theta[b - 2]),
                             a, b))
        if not runs:
            continue
        sweep, a, b = max(runs)
        run_notes = list(notes)
        if len(runs) > 1 and sorted(r[0] for r in runs)[-2] >= TWO_PI:
            run_notes.append(f"{len(runs)} separate {direction} constant-feed runs; the longest "
                             f"was evaluated")
        if sweep >= TWO_PI * (1 - 1e-9):
            # one revolution = the samples less than 360 deg (minus half a step) from the
            # first; centred in the run so the overshoot arcs are dropped equally
            seg = np.abs(theta[a:b] - theta[a])
            half_step = 0.5 * _median(np.abs(np.diff(theta[a:b])))
            k = int(np.searchsorted(seg, TWO_PI - half_step))
            off = (b - a - k) // 2
            seg = np.abs(theta[a + off:b] - theta[a + off])
            k = int(np.searchsorted(seg, TWO_PI - half_step))
            s0, s1 = a + off, a + off + k
            partial = False
            if sweep >= 2 * TWO_PI:
                run_notes.append(f"the constant-feed run holds {sweep / TWO_PI:.2f} revolutions; "
                                 f"the middle 360 degrees were evaluated")
        else:
            if not allow_partial:
                raise AnalysisError(
                    f"{where}less than one revolution at constant feed in the {direction} "
                    f"direction (longest constant-feed arc {np.degrees(sweep):.1f} deg); ISO "
                    f"230-4 evaluates 360 deg: record overshoot arcs, or pass "
                    f"allow_partial_arc=True (--allow-partial-arc) to evaluate a partial arc")
            s0, s1 = a, b
            partial = True
            run_notes.append(f"partial arc: the whole constant-feed arc, {np.degrees(sweep):.1f} "
                             f"deg, evaluated instead of 360 deg")
        if s1 - s0 < MIN_ARC_SAMPLES:
            raise AnalysisError(f"{where}too few samples: the {direction} evaluation arc holds "
                                f"{s1 - s0} samples; at least {MIN_ARC_SAMPLES} are needed")
        win_sweep = abs(theta[s1 - 1] - theta[s0])
        if not partial:  # the last sample sits one step short of 360 deg
            win_sweep = abs(theta[s1 - 1] - theta[s0]) + abs(theta[s1 - 1] - theta[s1 - 2])
        dt = t_s[s1 - 1] - t_s[s0]
        feed = float(abs(theta[s1 - 1] - theta[s0]) * radius_mm / dt * 60.0) if dt > 0 else nominal
        arcs.append(EvaluationArc(
            direction=direction, start=s0, stop=s1, sweep_deg=float(np.degrees(win_sweep)),
            partial=partial, feed_mm_min=feed, run_sweep_deg=float(np.degrees(sweep)),
            dropped_deg=(float(np.degrees(abs(theta[s0] - theta[a]))),
                         float(np.degrees(abs(theta[b - 1] - theta[s1 - 1])))),
            start_angle_deg=float(np.degrees(theta[s0]) % 360.0), notes=tuple(run_notes)))
    if not arcs:
        raise AnalysisError(f"{where}no arc at constant feed was found on the nominal circle "
                            f"(feed {nominal:.6g} mm/min +- {100 * feed_tolerance:g} %)")
    return arcs
