"""Fusion of a ballbar test with the encoder log(s) of the same run: inside and outside the loop.

The ballbar measures the tool's distance from the centre ball, so it sees every error at
the tool. The controller's recording (encoder feedback) sees only what its position
sensor sees. Their difference is what the loop could not see. With ``r_bb(t)`` the
ballbar's radial deviation at capture time ``t`` and ``r_enc(t')`` the encoder log's
(distance of the feedback point from the nominal centre minus the radius) at log time
``t'``:

1. **Alignment.** The two clocks differ by an unknown offset ``dt = t - t'`` (DESIGN.md
   ``time_offset_s``: ballbar capture time minus encoder log time of the same instant).
   A first guess comes from the schedule: the capture time of each data arc's middle
   (:func:`dbbkit.log.ballbar.locate_test`) minus the log time at which the encoder's
   feedback passes the same angle. It is refined by minimising over ``dt``

   ``S(dt) = || P(dt) [ r_bb(t) - r_enc(t - dt) ] ||^2``

   over the ballbar samples of the data arcs, ``r_enc`` interpolated by a cubic spline
   of the encoder's positions (any rates), ``P`` the projection that removes the
   outside-loop signatures (per direction: radius, centre, ``cos 2t``, ``sin 2t``, the
   reversal steps and lateral-play terms of :mod:`dbbkit.dbb.diagnosis`, at the
   encoder's angles ``t``). What remains to match is the servo error both instruments
   see (reversal spikes, lag transients, vibration): a 1 ms scan over the search window
   (four times the schedule's uncertainty, at least 0.25 s, at most an eighth of a
   revolution), then a bounded 1-D refinement. The 95 % interval is a delete-one-block
   jackknife over :data:`JACKKNIFE_BLOCKS` contiguous blocks of samples (robust to
   coloured residuals), ``+- t(0.975, K-1) SE``. When one log holds several directions,
   each direction's own offset is found too (same steps, +- :data:`DRIFT_WINDOW_S` about
   the common one); their change over the time between the arcs is the rate difference of
   the clocks (``drift_ppm``, with a 95 % interval from the two jackknife SEs), and when it
   is significant (beyond 2 SE) each direction is decomposed with its own offset.
2. **Decomposition.** On each ballbar sample of a data arc (the arc from ``start_deg``
   found on the encoder's aligned command angle): the *inside-loop* part is the
   encoder's radial deviation resampled there, the *outside-loop* part the ballbar's
   minus it. Each is diagnosed by :func:`dbbkit.dbb.diagnosis.diagnose` at the
   encoder's feedback angles: inside with the log's feedback (what the controller saw:
   servo lag and mismatch, reversal spikes), outside as ``ballbar`` (squareness, scale of
   encoder against table, mechanical backlash, lateral play, set-up centre offset).
3. **One direction.** ``sin 2t`` holds servo mismatch and squareness together and a
   one-direction test of either instrument cannot split them. Encoders cannot see
   squareness, and the difference holds no servo error, so fusion can: the inside
   ``sin 2t`` term is servo mismatch ``tau_x - tau_y = asin(2 s M / R) / Omega`` and
   the outside one is squareness ``2 M / R`` (:mod:`dbbkit.dbb.diagnosis`, table).
4. **Agreement**: RMS of ``r_bb - r_enc`` over the data arcs [µm], about its mean per
   direction unless the ballbar zero was calibrated (``length_at_radius_um``).

References
----------
.. [1] ISO 230-4:2022, circular tests; Annex E (feedback-signal tests).
.. [2] Efron B., Stein C. (1981), "The jackknife estimate of variance", Ann. Stat. 9(3).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit.dbb import arc as arcmod
from dbbkit.dbb.diagnosis import Diagnosis, DirectionData, diagnose
from dbbkit.errors import AnalysisError
from dbbkit.geometry import fit_circle_lsq
from dbbkit.log.ballbar import BallbarTest, Located, locate_test, radial_deviation_um
from dbbkit.log.ballbar_capture import BallbarCapture
from dbbkit.log.model import ServoLog
from dbbkit.log.testkey import PLANE_AXES

JACKKNIFE_BLOCKS = 10
SCAN_STEP_S = 0.001
MIN_WINDOW_S = 0.25
RADIUS_MATCH_MM = 0.05
MIN_ARC_COVERAGE = 0.9
REVERSAL_SMOOTH_S = 0.004
REVERSAL_MERGE_S = 0.02
DRIFT_WINDOW_S = 0.02

#: where each source comes from and what fixes it (report and JSON)
REMEDIES = {
    "servo_mismatch": ("inside the loop: the axes' position loops respond differently "
                       "(gain or feedforward mismatch)", "controller tuning: match the "
                       "position-loop gains / feedforward of the axes"),
    "reversal_spike": ("inside the loop: friction at the axis reversal that the loop takes "
                       "time to overcome", "controller tuning: friction (quadrant-glitch) "
                       "compensation, velocity-loop gain"),
    "servo_backlash": ("inside the loop: lost motion the feedback saw at reversals",
                       "controller tuning: the drive's backlash compensation and friction "
                       "compensation"),
    "squareness": ("outside the loop: the axes are not at 90 deg (geometry)",
                   "compensation table (squareness) or mechanics (realign the axes)"),
    "scale_mismatch": ("outside the loop: the encoder's scale against the real table travel "
                       "differs between the axes (lead-screw pitch error, thermal growth)",
                       "compensation table (pitch-error / linear compensation)"),
    "backlash": ("outside the loop: lost motion between motor and table (screw, nut, "
                 "bearings, couplings) that a motor encoder cannot see",
                 "mechanics (preload, replace worn parts), or the control's backlash "
                 "compensation"),
    "lateral_play": ("outside the loop: play across the travel (guideways, gibs) as the "
                     "other axis reverses", "mechanics (adjust gibs, guideways)"),
    "center_offset": ("outside the loop: the ballbar's centre ball is not at the programmed "
                      "centre (set-up)", "set-up only; removed by the least-squares centre"),
}

__all__ = ["Alignment", "FusedTrace", "FusionResult", "fuse", "servo_mismatch_ms_from_sin2",
           "squareness_urad_from_sin2"]


def servo_mismatch_ms_from_sin2(sin2_um: float, *, radius_mm: float, feed_mm_min: float,
                                direction: str) -> float:
    """Servo mismatch ``tau_x - tau_y`` [ms] from the ``sin 2t`` amplitude of one direction.

    A pure delay mismatch gives ``r = R sqrt(1 + sin(2a) sin 2t)``, ``a = s Omega
    (tau_x - tau_y) / 2`` (:mod:`dbbkit.dbb.diagnosis`), so ``tau_x - tau_y =
    asin(2 s M / R) / Omega`` for amplitude ``M``; valid when the ``sin 2t`` term holds no
    squareness (encoder data).

    Parameters
    ----------
    sin2_um : float
        Amplitude ``M`` of the ``sin 2t`` term of the radial deviation [µm].
    radius_mm : float
        Circle radius ``R`` [mm].
    feed_mm_min : float
        Feed [mm/min] (``Omega = F / 60 / R`` [rad/s]).
    direction : {'ccw', 'cw'}
        Direction of the test (the sign ``s``).

    Returns
    -------
    float
        ``tau_x - tau_y`` [ms] (the ``asin`` argument clipped into [-1, 1]).
    """
    s = 1.0 if direction == "ccw" else -1.0
    omega = feed_mm_min / 60.0 / radius_mm
    arg = float(np.clip(2.0 * s * sin2_um / (1000.0 * radius_mm), -1.0, 1.0))
    return float(math.asin(arg) / omega * 1e3)


def squareness_urad_from_sin2(sin2_um: float, *, radius_mm: float) -> float:
    """Squareness [µrad] from the ``sin 2t`` amplitude [µm]: ``alpha = 2 M / R``.

    Valid when the term holds no servo mismatch (the ballbar-minus-encoder difference).

    Parameters
    ----------
    sin2_um : float
        Amplitude ``M`` of the ``sin 2t`` term [µm].
    radius_mm : float
        Circle radius ``R`` [mm].

    Returns
    -------
    float
        The out-of-squareness ``alpha`` [µrad].
    """
    return float(2.0 * sin2_um / (1000.0 * radius_mm) * 1e6)


# ---- results --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Alignment:
    """The clock offset of one encoder log against the capture (module docstring, step 1).

    Attributes
    ----------
    log_index : int
        Index of the encoder log among those fused.
    path : str or None
        Its name.
    directions : tuple of str
        Directions the log holds.
    time_offset_s : float
        Capture time minus log time of the same instant [s].
    ci95_s : (float, float)
        95 % interval of ``time_offset_s`` (delete-one-block jackknife) [s].
    se_s : float
        Jackknife standard error of ``time_offset_s`` [s].
    coarse_offset_s : float
        First guess from the schedule [s].
    scan_s : float
        Half-width of the window searched about the first guess [s].
    samples : int
        Ballbar samples used.
    by_direction_s : dict of str to (float, float)
        Direction -> its own offset and standard error [s] (logs with several directions).
    drift_ppm : float or None
        Rate difference of the two clocks [ppm], from the change of the per-direction offsets.
    drift_ci95_ppm : (float, float) or None
        95 % interval of ``drift_ppm`` [ppm].
    drift_applied : bool
        True when the drift is significant (beyond 2 SE) and each direction uses its own
        offset.
    """

    log_index: int
    path: str | None
    directions: tuple[str, ...]
    time_offset_s: float
    ci95_s: tuple[float, float]
    se_s: float
    coarse_offset_s: float
    scan_s: float
    samples: int
    by_direction_s: dict[str, tuple[float, float]] = field(default_factory=dict)
    drift_ppm: float | None = None
    drift_ci95_ppm: tuple[float, float] | None = None
    drift_applied: bool = False

    def offset_for(self, direction: str) -> float:
        """The offset used for ``direction``: its own when the drift is significant.

        Parameters
        ----------
        direction : {'ccw', 'cw'}
            The direction.

        Returns
        -------
        float
            The clock offset [s] (capture time minus log time).
        """
        if self.drift_applied and direction in self.by_direction_s:
            return self.by_direction_s[direction][0]
        return self.time_offset_s

    def to_json(self) -> dict[str, Any]:
        """The entry of the ``fusion.alignment`` JSON list.

        Returns
        -------
        dict
            ``log``, ``path``, ``directions``, ``time_offset_s``, ``ci95``, ``se_s``,
            ``coarse_offset_s``, ``search_half_width_s``, ``samples``,
            ``time_offset_by_direction_s``, ``se_by_direction_s``, ``drift_ppm``,
            ``drift_ci95_ppm``, ``drift_applied`` (times in s, drift in ppm).
        """
        return {"log": self.log_index, "path": self.path, "directions": list(self.directions),
                "time_offset_s": self.time_offset_s, "ci95": list(self.ci95_s),
                "se_s": self.se_s, "coarse_offset_s": self.coarse_offset_s,
                "search_half_width_s": self.scan_s, "samples": self.samples,
                "time_offset_by_direction_s": {d: v[0] for d, v in self.by_direction_s.items()},
                "se_by_direction_s": {d: v[1] for d, v in self.by_direction_s.items()},
                "drift_ppm": self.drift_ppm,
                "drift_ci95_ppm": None if self.drift_ci95_ppm is None
                else list(self.drift_ci95_ppm),
                "drift_applied": self.drift_applied}


@dataclass(frozen=True, eq=False)
class FusedTrace:
    """Per-sample arrays of one direction's data arc (ballbar samples).

    Attributes
    ----------
    direction : {'ccw', 'cw'}
        The direction.
    t_s : numpy.ndarray
        Capture time of each ballbar sample [s].
    angle_rad : numpy.ndarray
        The encoder's feedback angle about the nominal centre at that instant [rad].
    ballbar_um : numpy.ndarray
        The ballbar's radial deviation [µm].
    encoder_um : numpy.ndarray
        The encoder's radial deviation resampled at the same instants [µm].
    difference_um : numpy.ndarray
        ``ballbar_um - encoder_um``: what the loop could not see [µm].
    """

    direction: str
    t_s: np.ndarray
    angle_rad: np.ndarray
    ballbar_um: np.ndarray
    encoder_um: np.ndarray
    difference_um: np.ndarray


@dataclass(frozen=True, eq=False)
class FusionResult:
    """A fused ballbar + encoder test; :meth:`to_json` gives the ``fusion`` JSON section.

    Attributes
    ----------
    alignments : tuple of Alignment
        One clock alignment per encoder log.
    inside_loop : dict
        Diagnosis JSON of the encoder's radial deviation (what the controller saw).
    outside_loop : dict
        Diagnosis JSON of the ballbar-minus-encoder difference (what it could not see).
    agreement_um : float
        RMS of ``ballbar - encoder`` over the data arcs [µm] (about each direction's mean
        unless the ballbar zero was calibrated).
    agreement_by_direction_um : dict of str to float
        The same per direction [µm].
    traces : tuple of FusedTrace
        Per-sample arrays per direction, ccw first.
    inside_diagnosis, outside_diagnosis : dbbkit.dbb.diagnosis.Diagnosis
        The two diagnoses as objects.
    radius_mm : float
        Test radius [mm].
    feed_mm_min : float
        Test feed [mm/min].
    encoder_feedback : str
        The encoder log's feedback kind (``encoder`` by default).
    zero_calibrated : bool
        True when the test gave the ballbar's absolute length at the radius.
    notes : tuple of str
        What the fusion noticed.
    """

    alignments: tuple[Alignment, ...]
    inside_loop: dict[str, Any]
    outside_loop: dict[str, Any]
    agreement_um: float
    agreement_by_direction_um: dict[str, float]
    traces: tuple[FusedTrace, ...]
    inside_diagnosis: Diagnosis
    outside_diagnosis: Diagnosis
    radius_mm: float
    feed_mm_min: float
    encoder_feedback: str
    zero_calibrated: bool = False
    notes: tuple[str, ...] = field(default=())

    @property
    def time_offset_s(self) -> float:
        """The first log's clock offset, capture minus log time [s]."""
        return self.alignments[0].time_offset_s

    def to_json(self) -> dict[str, Any]:
        """The ``fusion`` JSON section (DESIGN.md).

        Returns
        -------
        dict
            ``time_offset_s``, ``uncertainty``, ``alignment``, ``directions``,
            ``encoder_feedback``, ``inside_loop``, ``outside_loop``, ``agreement`` [µm],
            ``agreement_by_direction_um``, ``sources`` (one row per diagnosed source) and
            ``notes``.
        """
        a0 = self.alignments[0]
        return {
            "time_offset_s": a0.time_offset_s,
            "uncertainty": {"time_offset_s": {"ci95": list(a0.ci95_s)}},
            "alignment": [a.to_json() for a in self.alignments],
            "directions": [tr.direction for tr in self.traces],
            "encoder_feedback": self.encoder_feedback,
            "inside_loop": self.inside_loop,
            "outside_loop": self.outside_loop,
            "agreement": self.agreement_um,
            "agreement_by_direction_um": dict(self.agreement_by_direction_um),
            "sources": _sources_table(self),
            "notes": list(self.notes),
        }


def _sources_table(res: FusionResult) -> list[dict[str, Any]]:
    """One row per diagnosed source: value, unit, where it comes from, what fixes it."""
    ins, out = res.inside_loop, res.outside_loop
    rows = []

    def add(key: str, side: str, label: str, value, unit: str) -> None:
        origin, fix = REMEDIES[key]
        rows.append({"source": label, "loop": side, "value": value, "unit": unit,
                     "origin": origin, "fix": fix})
    add("servo_mismatch", "inside", "servo mismatch", ins.get("servo_mismatch_ms"), "ms")
    sp = ins.get("reversal_spike_um") or {}
    add("reversal_spike", "inside", "reversal spikes x / y", [sp.get("x"), sp.get("y")], "um")
    bi = ins.get("backlash_um") or {}
    add("servo_backlash", "inside", "reversal steps seen by the feedback x / y",
        [bi.get("x"), bi.get("y")], "um")
    add("squareness", "outside", "squareness", out.get("squareness_urad"), "urad")
    add("scale_mismatch", "outside", "scale mismatch (encoder vs table)",
        out.get("scale_mismatch_ppm"), "ppm")
    bo = out.get("backlash_um") or {}
    add("backlash", "outside", "mechanical backlash x / y", [bo.get("x"), bo.get("y")], "um")
    lp = out.get("lateral_play_um") or {}
    add("lateral_play", "outside", "lateral play x / y", [lp.get("x"), lp.get("y")], "um")
    co = out.get("center_offset_um") or {}
    add("center_offset", "outside", "centre offset x / y", [co.get("x"), co.get("y")], "um")
    return rows


# ---- encoder side ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Encoder:
    """One encoder log, prepared: splines of its positions and its evaluation arcs."""

    index: int
    log: ServoLog
    name: str
    t0: float
    t1: float
    fb: Any  # CubicSpline of (u_fb, v_fb)
    cmd: Any  # CubicSpline of (u_cmd, v_cmd)
    arcs: dict[str, arcmod.EvaluationArc]
    center: tuple[float, float]
    radius_mm: float
    reversals: dict[str, tuple[float, np.ndarray]]  # axis -> (sign before, reversal times)

    def axis_signs(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity signs of the plane's two axes at log times ``t``, from the encoder's own
        reversals (where the motor reverses, so where lost motion is taken up)."""
        out = []
        for axis in ("u", "v"):
            s0, rev = self.reversals[axis]
            k = np.searchsorted(rev, t)
            out.append(s0 * np.where(k % 2 == 0, 1.0, -1.0))
        return out[0], out[1]

    def radial_um(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(radial deviation [µm], feedback angle [rad]) at log times ``t``."""
        p = self.fb(t)
        du, dv = p[:, 0] - self.center[0], p[:, 1] - self.center[1]
        return (np.hypot(du, dv) - self.radius_mm) * 1e3, np.arctan2(dv, du)

    def cmd_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.cmd(t)
        return p[:, 0], p[:, 1]


def _prepare(index: int, log: ServoLog, test: BallbarTest, axes: tuple[str, str],
             allow_partial: bool) -> _Encoder:
    from scipy.interpolate import CubicSpline
    name = log.source_path or f"encoder log {index + 1}"
    for a in axes:
        if f"{a}_cmd" not in log or f"{a}_fb" not in log:
            raise AnalysisError(f"the encoder log has no {a}_cmd/{a}_fb: the ballbar test is in "
                                f"the {test.plane} plane", path=log.source_path, field=f"{a}_fb")
    if log.metadata.feedback == "ballbar":
        raise AnalysisError("this is a ballbar trace, not an encoder log: --fuse takes the "
                            "controller's recording of the same run", path=log.source_path)
    t = np.asarray(log.t)
    u_c, v_c = np.asarray(log[f"{axes[0]}_cmd"]), np.asarray(log[f"{axes[1]}_cmd"])
    md = log.metadata
    cx = md.center_x_mm if md.center_x_mm is not None else test.center_x_mm
    cy = md.center_y_mm if md.center_y_mm is not None else test.center_y_mm
    on = np.abs(np.hypot(u_c - cx, v_c - cy) - test.radius_mm) <= 10 * \
        arcmod.on_circle_tolerance_mm(test.radius_mm)
    if on.mean() < 0.5:
        fx, fy, fr = fit_circle_lsq(u_c, v_c)
        r_log = md.radius_mm if md.radius_mm is not None else fr
        raise AnalysisError(f"the encoder log's circle (R {r_log:g} mm, centre {cx:g}, {cy:g}) "
                            f"is not the ballbar test's (R {test.radius_mm:g} mm, centre "
                            f"{test.center_x_mm:g}, {test.center_y_mm:g}): check radius_mm in "
                            f"the test description", path=log.source_path, field="radius_mm")
    if md.radius_mm is not None and abs(md.radius_mm - test.radius_mm) > RADIUS_MATCH_MM:
        raise AnalysisError(f"the encoder log says R {md.radius_mm:g} mm, the ballbar test "
                            f"{test.radius_mm:g} mm", path=log.source_path, field="radius_mm")
    found = arcmod.find_evaluation_arcs(t, u_c, v_c, (cx, cy), test.radius_mm,
                                        feed_mm_min=md.feed_mm_min or test.feed_mm_min,
                                        allow_partial=allow_partial, source=name)
    pos_fb = np.column_stack([log[f"{axes[0]}_fb"], log[f"{axes[1]}_fb"]])
    pos_cmd = np.column_stack([u_c, v_c])
    reversals = {k: _reversals(t, pos_fb[:, j]) for j, k in enumerate(("u", "v"))}
    return _Encoder(index=index, log=log, name=name, t0=float(t[0]), t1=float(t[-1]),
                    fb=CubicSpline(t, pos_fb), cmd=CubicSpline(t, pos_cmd),
                    arcs={a.direction: a for a in found}, center=(float(cx), float(cy)),
                    radius_mm=test.radius_mm, reversals=reversals)


def _reversals(t: np.ndarray, pos_mm: np.ndarray) -> tuple[float, np.ndarray]:
    """(sign before the first, times [s]) of the reversals of one axis's feedback.

    The velocity of the feedback smoothed over :data:`REVERSAL_SMOOTH_S`; its zero
    crossings (linear interpolation), those closer than :data:`REVERSAL_MERGE_S` to each
    other (noise at a slow reversal) merged into their median, and pairs of crossings
    that close together (a dither, not a reversal) dropped.
    """
    dt = float(np.median(np.diff(t)))
    w = max(1, int(round(REVERSAL_SMOOTH_S / dt)))
    c = np.cumsum(np.concatenate([[0.0], pos_mm]))
    sm = (c[w:] - c[:-w]) / w  # moving average, centred at index + (w-1)/2
    ts = t[: sm.size] + 0.5 * (w - 1) * dt
    v = np.gradient(sm, ts)
    moving = np.abs(v) > 1e-6  # mm/s: standstill has no sign
    idx = np.flatnonzero(moving)
    if idx.size < 2:
        return 1.0, np.array([])
    vs, tv = v[idx], ts[idx]
    flip = np.flatnonzero(np.sign(vs[1:]) != np.sign(vs[:-1]))
    tc = tv[flip] + (tv[flip + 1] - tv[flip]) * vs[flip] / (vs[flip] - vs[flip + 1])
    groups: list[list[float]] = []
    for x in tc.tolist():
        if groups and x - groups[-1][-1] < REVERSAL_MERGE_S:
            groups[-1].append(x)
        else:
            groups.append([x])
    rev = [float(np.median(g)) for g in groups if len(g) % 2 == 1]
    return float(np.sign(vs[0])), np.asarray(rev)


def _outside_basis(theta: np.ndarray, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    """Outside-loop signatures of one direction (diagnosis table): 9 columns; ``sx``,
    ``sy`` the axes' velocity signs (steps where each axis reverses)."""
    c1, s1 = np.cos(theta), np.sin(theta)
    return np.column_stack([np.ones_like(theta), c1, s1, c1 * c1 - s1 * s1, 2 * s1 * c1,
                            -0.5 * sx * c1, -0.5 * sy * s1, -0.5 * sy * c1, -0.5 * sx * s1])


class _Objective:
    """``S(dt)`` of the module docstring for one encoder log, on a fixed sample set."""

    def __init__(self, enc: _Encoder, t_b: np.ndarray, r_b: np.ndarray, groups: np.ndarray,
                 signs: np.ndarray):
        self.enc, self.t_b, self.r_b, self.groups, self.signs = enc, t_b, r_b, groups, signs
        self.ngroup = int(groups.max()) + 1

    def design(self, theta: np.ndarray, t_log: np.ndarray) -> np.ndarray:
        sx, sy = self.enc.axis_signs(t_log)
        blocks = []
        for g in range(self.ngroup):
            m = self.groups == g
            b = np.zeros((theta.size, 9))
            b[m] = _outside_basis(theta[m], sx[m], sy[m])
            blocks.append(b)
        return np.hstack(blocks)

    def residual(self, dt: float, keep: np.ndarray | None = None,
                 q: np.ndarray | None = None) -> np.ndarray:
        r_e, th = self.enc.radial_um(self.t_b - dt)
        y = self.r_b - r_e
        if q is None:
            a = self.design(th, self.t_b - dt)
            if keep is not None:
                y, a = y[keep], a[keep]
            q, _ = np.linalg.qr(a)
        elif keep is not None:
            raise ValueError("keep and q are exclusive")
        return y - q @ (q.T @ y)

    def sse(self, dt: float, keep: np.ndarray | None = None, q=None) -> float:
        e = self.residual(dt, keep, q)
        return float(e @ e)


def _minimise(obj: _Objective, lo: float, hi: float, keep: np.ndarray | None = None) -> float:
    from scipy.optimize import minimize_scalar
    r = minimize_scalar(lambda d: obj.sse(d, keep), bounds=(lo, hi), method="bounded",
                        options={"xatol": 1e-6})
    return float(r.x)


def _align(enc: _Encoder, obj: _Objective, coarse: float, half_width: float
           ) -> tuple[float, float, tuple[float, float]]:
    """(offset, SE, ci95) of one encoder log (module docstring, step 1)."""
    from scipy.stats import t as student
    # scan with the projection of the coarse guess (the signatures move little with dt)
    _, th0 = enc.radial_um(obj.t_b - coarse)
    q0, _ = np.linalg.qr(obj.design(th0, obj.t_b - coarse))
    grid = coarse + np.arange(-half_width, half_width + SCAN_STEP_S / 2, SCAN_STEP_S)
    sse = np.array([obj.sse(d, q=q0) for d in grid])
    j = int(np.argmin(sse))
    lo, hi = grid[max(j - 2, 0)], grid[min(j + 2, grid.size - 1)]
    best = _minimise(obj, lo, hi)
    # delete-one-block jackknife: each replicate's S(dt) on a small grid about the optimum
    # (residuals projected with every sample; dropping a block barely moves the fitted
    # signatures), its minimum from the parabola through the grid
    n = obj.t_b.size
    k = JACKKNIFE_BLOCKS
    edges = np.linspace(0, n, k + 1).astype(int)
    h = 0.5 * SCAN_STEP_S
    steps = np.arange(-3, 4) * h
    sq = np.array([obj.residual(best + d) ** 2 for d in steps])  # (7, n)
    block = np.add.reduceat(sq, edges[:-1], axis=1)  # (7, k)
    total = block.sum(axis=1)
    reps = []
    for b in range(k):
        c2, c1, _ = np.polyfit(steps, total - block[:, b], 2)
        reps.append(best + (-c1 / (2 * c2) if c2 > 0 else 0.0))
    reps = np.asarray(reps)
    se = float(np.sqrt((k - 1) / k * np.sum((reps - reps.mean()) ** 2)))
    q = float(student.ppf(0.975, k - 1))
    return best, se, (best - q * se, best + q * se)


def _run_times(enc: _Encoder, direction: str, omega: float) -> tuple[float, float]:
    """Log times [s] of the start and end of ``direction``'s whole constant-feed run (the
    evaluation arc widened by the overshoot arcs the arc finder dropped)."""
    a = enc.arcs[direction]
    t = np.asarray(enc.log.t)
    before, after = a.dropped_deg
    return (float(t[a.start]) - math.radians(before) / omega,
            float(t[a.stop - 1]) + math.radians(after) / omega)


def _time_of_angle(enc: _Encoder, direction: str, theta_rad: float) -> float:
    """Log time at which the feedback, in ``direction``'s evaluation run, passes the angle
    ``theta_rad`` (the crossing nearest the run's middle)."""
    a = enc.arcs[direction]
    t = np.asarray(enc.log.t)
    lo, hi = a.start, a.stop
    tt = t[lo:hi]
    _, th = enc.radial_um(tt)
    s = 1.0 if direction == "ccw" else -1.0
    psi = np.unwrap(th) * s
    target = theta_rad * s
    mid = 0.5 * (psi[0] + psi[-1])
    target += 2 * np.pi * np.round((mid - target) / (2 * np.pi))
    psi = np.maximum.accumulate(psi)
    i = int(np.clip(np.searchsorted(psi, target), 1, psi.size - 1))
    f = (target - psi[i - 1]) / max(psi[i] - psi[i - 1], 1e-12)
    return float(tt[i - 1] + f * (tt[i] - tt[i - 1]))


# ---- the fusion -----------------------------------------------------------------------------
def fuse(capture: BallbarCapture, test: BallbarTest, encoder_logs: Sequence[ServoLog], *,
         located: Located | None = None, allow_partial_arc: bool = False) -> FusionResult:
    """Align a ballbar capture with the encoder log(s) of the same run and decompose it.

    Parameters
    ----------
    capture : BallbarCapture
        The ballbar's capture (:func:`dbbkit.log.ballbar_capture.read_capture`).
    test : BallbarTest
        Its test description (:func:`dbbkit.log.ballbar.load_ballbar_test`).
    encoder_logs : sequence of ServoLog
        One log holding every direction of the test, or one log per direction.
    located : Located, optional
        Where the test lies in the capture (default :func:`~dbbkit.log.ballbar.locate_test`).
    allow_partial_arc : bool
        Accept encoder logs with less than one revolution at constant feed.

    Returns
    -------
    FusionResult
        Alignments, inside/outside-loop diagnoses, agreement [µm] and per-sample traces.

    Raises
    ------
    AnalysisError
        Encoder logs that do not match the test (radius, plane, directions), too short
        to cover the ballbar's data arcs, or an alignment with no data.
    """
    from dbbkit._blas import single_threaded_blas
    with single_threaded_blas():  # small matrices, many of them: threads only spin
        return _fuse(capture, test, encoder_logs, located, allow_partial_arc)


def _fuse(capture, test, encoder_logs, located, allow_partial_arc) -> FusionResult:
    logs = list(encoder_logs)
    if not logs:
        raise AnalysisError("no encoder log to fuse with", field="--fuse")
    loc = located or locate_test(capture, test)
    axes = PLANE_AXES[test.plane]
    encs = [_prepare(i, lg, test, axes, allow_partial_arc) for i, lg in enumerate(logs)]
    owner: dict[str, _Encoder] = {}
    for e in encs:
        for d in e.arcs:
            if d in test.directions:
                if d in owner:
                    raise AnalysisError(f"two encoder logs hold the {d} circle ({owner[d].name} "
                                        f"and {e.name}); give one log per direction or one for "
                                        f"all", field="--fuse")
                owner[d] = e
    missing = [d for d in test.directions if d not in owner]
    if missing:
        raise AnalysisError(f"no encoder log holds the {' and '.join(missing)} circle of the "
                            f"ballbar test (logs hold: "
                            f"{'; '.join(e.name + ': ' + ','.join(e.arcs) for e in encs)})",
                            field="--fuse")
    dr, zero = radial_deviation_um(capture, test, loc.schedule)
    t_cap = np.asarray(capture.time_s)
    notes: list[str] = list(loc.notes)
    sched = {d.direction: d for d in loc.schedule}
    omega = test.omega_rad_s
    quarter_s = (math.pi / 2) / omega
    alignments: list[Alignment] = []
    for e in encs:
        dirs = tuple(d for d in test.directions if owner[d] is e)
        if not dirs:
            continue
        coarse = []
        for d in dirs:
            ds = sched[d]
            t_mid = 0.5 * (ds.data_start_s + ds.data_stop_s)
            th_mid = math.radians(test.start_deg) + ds.sign * math.radians(test.data_deg) / 2
            coarse.append(t_mid - _time_of_angle(e, d, th_mid))
        c0 = float(np.mean(coarse))
        half = float(min(max(4 * loc.uncertainty_s, MIN_WINDOW_S), quarter_s / 2))
        tb, rb, grp, sg = [], [], [], []
        for g, d in enumerate(dirs):
            ds = sched[d]
            r0, r1 = _run_times(e, d, omega)
            # capture samples of the data arc whose log time stays inside the encoder's
            # constant-feed run for every offset searched
            lo = max(ds.data_start_s + half, r0 + c0 + half)
            hi = min(ds.data_stop_s - half, r1 + c0 - half)
            m = (t_cap >= lo) & (t_cap <= hi)
            if m.sum() < 100:
                raise AnalysisError(f"the {d} data arc of the ballbar and the encoder log "
                                    f"{e.name} overlap in {int(m.sum())} samples only (coarse "
                                    f"offset {c0:.3f} s); they do not seem to record the same run",
                                    field="--fuse")
            tb.append(t_cap[m])
            rb.append(dr[m])
            grp.append(np.full(int(m.sum()), g))
            sg.append(np.full(int(m.sum()), ds.sign))
        obj = _Objective(e, np.concatenate(tb), np.concatenate(rb), np.concatenate(grp),
                         np.concatenate(sg))
        best, se, ci = _align(e, obj, c0, half)
        if abs(best - c0) > half - 2 * SCAN_STEP_S:
            notes.append(f"{e.name}: the best clock offset lies at the edge of the search "
                         f"window ({c0:.3f} +- {half:.3f} s); the alignment may be wrong")
        by_dir: dict[str, tuple[float, float]] = {}
        drift = drift_ci = None
        applied = False
        if len(dirs) > 1:
            # the clocks' rates: each direction's own offset, the drift from their change
            mids = {}
            for g, d in enumerate(dirs):
                m = obj.groups == g
                sub = _Objective(e, obj.t_b[m], obj.r_b[m], np.zeros(int(m.sum()), dtype=int),
                                 obj.signs[m])
                b_d, se_d, _ = _align(e, sub, best, DRIFT_WINDOW_S)
                by_dir[d] = (b_d, se_d)
                mids[d] = float(np.mean(obj.t_b[m]))
            d1, d2 = dirs[0], dirs[-1]
            span = mids[d2] - mids[d1]
            rate = (by_dir[d2][0] - by_dir[d1][0]) / span
            rate_se = math.hypot(by_dir[d1][1], by_dir[d2][1]) / abs(span)
            drift = rate * 1e6
            drift_ci = ((rate - 1.96 * rate_se) * 1e6, (rate + 1.96 * rate_se) * 1e6)
            applied = abs(rate) > 2.0 * rate_se
            if applied:
                notes.append(f"{e.name}: the clocks run at different rates ({drift:.0f} ppm, 95 % "
                             f"{drift_ci[0]:.0f} to {drift_ci[1]:.0f}); each direction is "
                             f"decomposed with its own offset")
        alignments.append(Alignment(e.index, e.log.source_path, dirs, best, ci, se, c0, half,
                                    int(obj.t_b.size), by_dir, drift, drift_ci, applied))
    align_of = {d: a for a in alignments for d in a.directions}
    # decomposition on every data arc
    traces: list[FusedTrace] = []
    din: list[DirectionData] = []
    dout: list[DirectionData] = []
    for d in test.directions:
        e = owner[d]
        off = align_of[d].offset_for(d)
        ds = sched[d]
        r0, r1 = _run_times(e, d, omega)
        pad = math.radians(test.lead_in_deg + test.lead_out_deg) / omega + 0.5
        m = (t_cap >= ds.data_start_s - pad) & (t_cap <= ds.data_stop_s + pad)
        m &= (t_cap - off >= r0) & (t_cap - off <= r1)
        tt = t_cap[m]
        te = tt - off
        uc, vc = e.cmd_at(te)
        cang = np.arctan2(vc - e.center[1], uc - e.center[0])
        psi = np.unwrap(cang) * ds.sign - ds.sign * math.radians(test.start_deg)
        if psi.size:
            # the revolution of start_deg nearest the located data start
            j = int(np.argmin(np.abs(tt - ds.data_start_s)))
            psi -= 2 * np.pi * np.round(psi[j] / (2 * np.pi))
        sel = (psi >= 0) & (psi < math.radians(test.data_deg))
        cover = float(psi[sel].max() - psi[sel].min()) if sel.sum() > 1 else 0.0
        if cover < MIN_ARC_COVERAGE * math.radians(test.data_deg) - 1e-9:
            raise AnalysisError(f"the encoder log {e.name} covers {math.degrees(cover):.1f} deg "
                                f"of the {test.data_deg:g} deg {d} data arc at constant feed; "
                                f"fusion needs the whole arc recorded by both", field="--fuse")
        if cover < math.radians(test.data_deg) * (1 - 1e-3) - 2 * omega / \
                capture.nominal_sample_rate_hz:
            notes.append(f"{d}: {math.degrees(cover):.1f} of {test.data_deg:g} deg of the data "
                         f"arc are recorded at constant feed by both instruments")
        tt, te, uc, vc, cang = tt[sel], te[sel], uc[sel], vc[sel], cang[sel]
        r_e, th = e.radial_um(te)
        r_b = dr[m][sel]
        diff = r_b - r_e
        traces.append(FusedTrace(d, tt, np.mod(th, 2 * np.pi), r_b, r_e, diff))
        feed = test.feed_mm_min
        for lst, radial in ((din, r_e), (dout, diff)):
            lst.append(DirectionData(direction=d, t_s=tt, angle_rad=np.mod(th, 2 * np.pi),
                                     cmd_angle_rad=cang, radial_um=radial, u_cmd_mm=uc,
                                     v_cmd_mm=vc, feed_mm_min=feed))
    order = sorted(range(len(din)), key=lambda k: ("ccw", "cw").index(din[k].direction))
    din = [din[k] for k in order]
    dout = [dout[k] for k in order]
    fb = encs[0].log.metadata.feedback or "encoder"
    lead = encs[0].log.metadata.lead_mm
    diag_in = diagnose(din, radius_mm=test.radius_mm, feedback=fb, lead_mm=lead, axes=axes)
    diag_out = diagnose(dout, radius_mm=test.radius_mm, feedback="ballbar", lead_mm=lead,
                        axes=axes)
    inside = dict(diag_in.to_json())
    outside = dict(diag_out.to_json())
    if len(din) == 1:
        d = din[0].direction
        if inside.get("sin2theta_um") is not None:
            inside["servo_mismatch_ms"] = servo_mismatch_ms_from_sin2(
                inside["sin2theta_um"], radius_mm=test.radius_mm, feed_mm_min=test.feed_mm_min,
                direction=d)
        if outside.get("sin2theta_um") is not None:
            outside["squareness_urad"] = squareness_urad_from_sin2(outside["sin2theta_um"],
                                                                   radius_mm=test.radius_mm)
        inside["squareness_urad"] = None
        outside["servo_mismatch_ms"] = None
        note = ("one direction: the encoder's sin 2theta term is servo mismatch (encoders "
                "cannot see squareness) and the difference's is squareness (it holds no servo "
                "error)")
        inside.setdefault("notes", []).append(note)
        outside.setdefault("notes", []).append(note)
        notes.append(note)
    outside["notes"] = list(outside.get("notes", [])) + [
        "outside the loop = ballbar minus encoder radial deviation; the centre offset includes "
        "the set-up of the ballbar's centre ball"]
    by_dir = {}
    allres = []
    for tr in traces:
        x = tr.difference_um
        if test.length_at_radius_um is None:
            x = x - x.mean()
        by_dir[tr.direction] = float(np.sqrt(np.mean(x * x)))
        allres.append(x)
    agreement = float(np.sqrt(np.mean(np.concatenate(allres) ** 2)))
    if test.length_at_radius_um is None:
        notes.append(f"the ballbar zero is relative (reading {zero:.3f} um taken as the radius): "
                     f"agreement is about the mean difference of each direction")
    return FusionResult(alignments=tuple(alignments), inside_loop=inside, outside_loop=outside,
                        agreement_um=agreement, agreement_by_direction_um=by_dir,
                        traces=tuple(traces), inside_diagnosis=diag_in,
                        outside_diagnosis=diag_out, radius_mm=test.radius_mm,
                        feed_mm_min=test.feed_mm_min, encoder_feedback=fb,
                        zero_calibrated=test.length_at_radius_um is not None, notes=tuple(notes))
