"""Error-source diagnosis of a circular test from its radial deviation.

Model
-----
For a circle of radius R about the nominal centre, a small error vector e of the
feedback point changes the radius by ``dr = e . u(theta)`` (u the outward unit
vector at the point's polar angle theta). Each error source has a known radial
signature; the radial deviation of every direction is fitted by linear least
squares on the stacked signatures (direction ``s = +1`` ccw, ``-1`` cw; ``sx``, ``sy``
the signs of the axis velocities at the feedback point, ``sx = -s sign(sin theta)``,
``sy = s sign(cos theta)``, so that the steps sit where the axis actually reverses,
which lags the commanded reversal by the servo delay):

==================== ================================ ==================================
source               injected error                   radial signature (coefficient)
==================== ================================ ==================================
radius change        radius R + c                     ``c`` (per direction)
centre offset        shift (ox, oy)                   ``ox cos t + oy sin t`` (per dir.)
scale mismatch       x(1+kx), y(1+ky)                 ``R (kx-ky)/2 cos 2t``
squareness           x + alpha y                      ``R alpha/2 sin 2t``
servo mismatch       x(t-tau_x), y(t-tau_y)           ``s R Omega (tau_x-tau_y)/2 sin 2t``
backlash x           x - bx/2 sign(xdot)              ``bx * (-sx cos t / 2)``
backlash y           y - by/2 sign(ydot)              ``by * (-sy sin t / 2)``
lateral play x       x - lx/2 sign(ydot)              ``lx * (-sy cos t / 2)``
lateral play y       y - ly/2 sign(xdot)              ``ly * (-sx sin t / 2)``
cyclic error x       x + a sin(2 pi x / lambda + p)   ``cos t (a1 sin + a2 cos)(2 pi x/lambda)``
==================== ================================ ==================================

Squareness and servo mismatch share ``sin 2t``; only the part that flips with the
direction is servo mismatch, so both need the two directions (one direction gives
their sum, reported as ``sin2theta_um`` with both figures null). The servo mismatch
is inverted exactly: a pure delay mismatch gives ``r = R sqrt(1 + sin(2a) sin 2t)``
with ``a = Omega (tau_x - tau_y) / 2``, so ``tau_x - tau_y = asin(2 M / R) / Omega``.
Lateral play needs both directions as well (its ``cos 2t`` part flips with the
direction where scale mismatch does not) and is fitted only then.

Positive signs: scale mismatch > 0 when X is longer than Y; squareness > 0 when the
angle between +X and +Y is smaller than 90 degrees; servo mismatch > 0 when X lags
Y; backlash > 0 for lost motion (the axis lags after each reversal).

Steps
-----
1. Fit the smooth + step model; residual ``res``.
2. **Reversal spikes**: at each axis reversal, the peak of the residual (3-sample
   median, then running mean over ~0.2 deg) in the 20 deg that follow; width = full width at
   half height [deg]. Spikes above 4 sigma (sigma = 1.4826 MAD of ``res``) are
   excluded from the fit, which is repeated.
3. **Cyclic error**: least-squares amplitude spectrum of ``res`` against each axis
   position, ``res ~ cos t (a sin + b cos)(2 pi x/lambda)`` (``sin t`` for y), over
   wavelengths from 4 sample spacings (>= 0.5 mm) to R/2; a peak above 5x the
   median amplitude is significant and its terms join the final fit.
4. **Vibration / stick-slip**: Hann-windowed amplitude spectrum of the final
   residual against time [Hz], above 10x the revolution frequency (and >= 1 Hz);
   on irregular time stamps the residual is first interpolated onto a uniform grid
   of the median step (the log's own times, never an assumed period).
5. **Contributions to G**: for each source, G (max - min of the radial deviation
   after removing the least-squares centre, i.e. the linearised G_lsc) predicted with
   that source's fitted signature removed; ranked by the percentage of G removed.

Observability (``observable``): a feedback-signal test (ISO 230-4 Annex E) sees
only what its position sensor sees. A motor **encoder** cannot see scale
(lead-screw) errors, squareness, guideway straightness, lateral play or the lost
motion between motor and table; a **linear scale** sees table lost motion but not
its own scale error, squareness, straightness or lateral play; an external
**ballbar** sees everything at the tool. The figures are computed regardless, and
with feedback signals the ``cos 2t`` term is then a servo gain mismatch.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit.errors import AnalysisError

MAX_FIT_ROWS = 10000
SPIKE_SEARCH_DEG = 20.0
SPIKE_SMOOTH_DEG = 0.2
SPIKE_SIGMA = 4.0
SPECTRUM_ROWS = 4096
CYCLIC_SIGNIFICANCE = 5.0

OBSERVABLE = {
    # key: (encoder, linear_scale, ballbar)
    "center_offset": (True, True, True),
    "radius_change": (True, True, True),
    "scale_mismatch": (False, False, True),
    "squareness": (False, False, True),
    "straightness": (False, False, True),
    "servo_mismatch": (True, True, True),
    "backlash": (False, True, True),
    "lateral_play": (False, False, True),
    "reversal_spike": (True, True, True),
    "cyclic_error": (True, True, True),
    "vibration": (True, True, True),
}


@dataclass(frozen=True, eq=False)
class DirectionData:
    """Evaluation-window samples of one direction (inputs of :func:`diagnose`).

    ``radial_um`` is the radial deviation from the nominal circle (nominal centre);
    ``angle_rad`` the polar angle of the feedback point, ``cmd_angle_rad`` of the
    command point, about the nominal centre; ``u_cmd_mm``, ``v_cmd_mm`` the commanded
    positions of the plane's two axes (for the cyclic-error spectrum).
    """

    direction: str
    t_s: np.ndarray
    angle_rad: np.ndarray
    cmd_angle_rad: np.ndarray
    radial_um: np.ndarray
    u_cmd_mm: np.ndarray
    v_cmd_mm: np.ndarray
    feed_mm_min: float

    @property
    def sign(self) -> float:
        return 1.0 if self.direction == "ccw" else -1.0


@dataclass(frozen=True)
class Spike:
    """One reversal spike (residual after the smooth model)."""

    axis: str
    direction: str
    angle_deg: float
    quadrant: int
    height_um: float
    width_deg: float
    significant: bool


@dataclass(eq=False)
class Diagnosis:
    """Fitted error sources; :meth:`to_json` gives DESIGN.md's ``diagnosis`` block."""

    json: dict[str, Any]
    model_um: dict[str, np.ndarray] = field(default_factory=dict)
    smooth_model_um: dict[str, np.ndarray] = field(default_factory=dict)
    residual_um: dict[str, np.ndarray] = field(default_factory=dict)
    spikes: list[Spike] = field(default_factory=list)
    cyclic_spectrum: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    vibration_spectrum: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return self.json


# ---- design matrix ------------------------------------------------------------------------
def _signs(d: DirectionData, trans: dict[str, tuple[float, float]] | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Axis velocity signs at the feedback point, with a finite reversal transition.

    ``trans[axis] = (delay, width)`` [rad]: after the feedback point crosses the
    axis's reversal angle, the sign stays at its old value for ``delay`` and then
    approaches the new one exponentially with angle constant ``width`` (a first-order
    take-up of the lost motion); ``(0, 0)`` is an ideal step.
    """
    th = d.angle_rad
    s = d.sign
    psi = s * th  # increasing along the travel in both directions
    out = []
    for axis, sigma in (("x", -s * np.sign(np.sin(th))), ("y", s * np.sign(np.cos(th)))):
        delay, width = (trans or {}).get(axis, (0.0, 0.0))
        if delay == 0.0 and width == 0.0:
            out.append(sigma)
            continue
        p = np.mod(psi - (0.0 if axis == "x" else np.pi / 2), np.pi)  # angle since crossing
        if width > 0:
            h = np.where(p < delay, -1.0,
                         1.0 - 2.0 * np.exp(-np.maximum(p - delay, 0.0) / width))
        else:
            h = np.where(p < delay, -1.0, 1.0)
        out.append(sigma * h)
    return out[0], out[1]


def _columns(d: DirectionData, both: bool, cfg: dict) -> dict[str, np.ndarray]:
    """Design-matrix columns of one direction (module docstring table).

    The columns other than the cyclic ones depend only on ``both`` and the reversal
    transitions: they are kept on ``d`` (a small cache; ``DirectionData`` is immutable)
    and reused by the many refits of :func:`diagnose` (the arrays are never modified).
    """
    cyclic = cfg.get("cyclic", {})
    trans = cfg.get("trans") or {}
    key = (both, tuple(sorted(trans.items())))
    cache = d.__dict__.setdefault("_column_cache", {})
    base = cache.get(key)
    if base is None:
        base = cache[key] = _base_columns(d, both, trans)
    cols = dict(base)
    c1, s1 = base[f"ox_{d.direction}"], base[f"oy_{d.direction}"]
    for axis, lam in cyclic.items():
        pos, proj = (d.u_cmd_mm, c1) if axis == "x" else (d.v_cmd_mm, s1)
        ph = 2 * np.pi * pos / lam
        cols[f"cyc_{axis}_s"] = proj * np.sin(ph)
        cols[f"cyc_{axis}_c"] = proj * np.cos(ph)
    return cols


def _base_columns(d: DirectionData, both: bool, trans: dict) -> dict[str, np.ndarray]:
    th = d.angle_rad
    c1, s1 = np.cos(th), np.sin(th)
    c2, s2 = c1 * c1 - s1 * s1, 2.0 * s1 * c1
    s = d.sign
    sx, sy = _signs(d, trans)
    cols = {f"r0_{d.direction}": np.ones_like(th), f"ox_{d.direction}": c1,
            f"oy_{d.direction}": s1, "scale": c2}
    if both:
        cols["square"] = s2
        cols["servo"] = s * s2
        cols["lat_x"] = -0.5 * sy * c1
        cols["lat_y"] = -0.5 * sx * s1
    else:
        cols["sin2"] = s2
    cols["back_x"] = -0.5 * sx * c1
    cols["back_y"] = -0.5 * sy * s1
    return cols


def _block_mean(a: np.ndarray, k: int) -> np.ndarray:
    n = (a.size // k) * k
    out = a[:n].reshape(-1, k).mean(axis=1)
    if n < a.size:
        out = np.concatenate([out, [a[n:].mean()]])
    return out


def _fit(data: list[DirectionData], both: bool, cfg: dict,
         exclude: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray, dict[str, dict]]:
    """Least squares over all directions; returns names, coefficients, per-dir columns."""
    names, per_dir, a, b = _design(data, both, cfg, exclude)
    scale = np.sqrt(np.mean(a * a, axis=0))
    scale[scale == 0] = 1.0
    coef, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    return names, coef / scale, per_dir


def _design(data: list[DirectionData], both: bool, cfg: dict, exclude: dict[str, np.ndarray]
            ) -> tuple[list[str], dict[str, dict], np.ndarray, np.ndarray]:
    """Names, per-direction columns, stacked design matrix and right-hand side of
    :func:`_fit` (excluded rows dropped)."""
    names: list[str] = []
    per_dir = {}
    for d in data:
        cols = _columns(d, both, cfg)
        per_dir[d.direction] = cols
        for k in cols:
            if k not in names:
                names.append(k)
    rows, rhs = [], []
    for d in data:
        cols = per_dir[d.direction]
        keep = ~exclude.get(d.direction, np.zeros(d.radial_um.size, bool))
        n_keep = int(keep.sum())
        k = max(1, int(np.ceil(n_keep / MAX_FIT_ROWS)))
        x = np.column_stack([cols[nm][keep] if nm in cols else np.zeros(n_keep) for nm in names])
        y = d.radial_um[keep]
        if k > 1:  # block means of consecutive samples: same least-squares problem, fewer rows
            x = np.column_stack([_block_mean(x[:, j], k) for j in range(x.shape[1])])
            y = _block_mean(y, k)
        rows.append(x)
        rhs.append(y)
    return names, per_dir, np.vstack(rows), np.concatenate(rhs)


def _evaluate(names, coef, cols, subset=None) -> np.ndarray:
    out = None
    for nm, c in zip(names, coef):
        if nm in cols and (subset is None or nm in subset):
            term = c * cols[nm]
            out = term if out is None else out + term
    if out is None:
        n = next(iter(cols.values())).size
        return np.zeros(n)
    return out


def _robust_sigma(x: np.ndarray) -> float:
    med = np.median(x)
    return float(1.4826 * np.median(np.abs(x - med)))


def _running_mean(x: np.ndarray, w: int) -> np.ndarray:
    if w <= 1:
        return x
    c = np.cumsum(np.concatenate([[0.0], x]))
    half = w // 2
    lo = np.clip(np.arange(x.size) - half, 0, x.size)
    hi = np.clip(np.arange(x.size) + half + 1, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def _reversals(d: DirectionData) -> list[tuple[str, int]]:
    """(axis, first sample after the reversal) of every axis reversal in the window.

    The feedback angle is monotonic in the window; x reverses where it crosses a
    multiple of pi, y where it crosses pi/2 + a multiple of pi. A reversal less than
    ``SPIKE_SEARCH_DEG`` before the window counts, at the first sample.
    """
    a = np.unwrap(d.angle_rad)
    if d.sign < 0:
        a = -a  # increasing in both directions; crossings of -m are crossings of m
    a = np.maximum.accumulate(a)  # noise must not make the angle step back
    lo, hi = float(a[0]), float(a[-1])
    # a reversal up to SPIKE_SEARCH_DEG before the window still leaves its spike (and
    # transition) at the start of the window: it is listed at the first sample
    tol = np.radians(SPIKE_SEARCH_DEG)
    quarter = np.pi / 2
    out = []
    for m in range(int(np.ceil((lo - tol) / quarter)), int(np.floor(hi / quarter)) + 1):
        i = int(np.searchsorted(a, m * quarter - 1e-9))
        if i >= a.size:
            continue
        axis = "x" if m % 2 == 0 else "y"
        out.append((axis, i))
    return out


def _step_transition(data: list[DirectionData], res: dict[str, np.ndarray], axis: str,
                     b_um: float, *, max_deg: float = 20.0, step_deg: float = 0.1
                     ) -> tuple[float, float]:
    """(delay, width) [rad] of the reversal step of ``axis`` (see :func:`_signs`).

    The step basis ``B = -sx cos t / 2`` was fitted with coefficient ``b`` as an ideal
    step, leaving residual ``r``. A transition ``(delay, width)`` changes the model only
    in the ``max_deg`` after each reversal; the pair minimising the sum of squares
    there, ``sum (r - b (B_trans - B_ideal))^2``, is found on a 0.5 deg grid over
    0..10 deg, refined to 0.1 deg by alternating 1-D searches (a lost motion taken up against Coulomb friction completes over a few
    degrees, not at the crossing). Returns ``(0, 0)`` when the ideal step fits best.
    """
    if b_um == 0:
        return 0.0, 0.0
    zones = []
    for d in data:
        zone = np.zeros(d.angle_rad.size, dtype=bool)
        ang = np.maximum.accumulate(np.unwrap(d.angle_rad) * d.sign)
        for ax, i in _reversals(d):
            if ax == axis:
                zone[i:] |= ang[i:] - ang[i] <= np.radians(max_deg)
        idx = np.nonzero(zone)[0]
        k = max(1, int(np.ceil(idx.size / 4000)))
        idx = idx[::k]
        if idx.size:
            th = d.angle_rad[idx]
            sub = DirectionData(d.direction, d.t_s[idx], th, th, res[d.direction][idx],
                                th, th, d.feed_mm_min)
            zones.append(sub)
    if not zones:
        return 0.0, 0.0
    # with sign = sigma h(p) (see _signs), the model changes by b (-sx cos t / 2) terms:
    # e = r - b * (-0.5 sigma (h - 1) proj) = r - q (h - 1), q = -0.5 b sigma proj
    pre = []
    for z in zones:
        th, s = z.angle_rad, z.sign
        if axis == "x":
            sigma, proj, p = -s * np.sign(np.sin(th)), np.cos(th), np.mod(s * th, np.pi)
        else:
            sigma, proj = s * np.sign(np.cos(th)), np.sin(th)
            p = np.mod(s * th - np.pi / 2, np.pi)
        pre.append((z.radial_um, -0.5 * b_um * sigma * proj, p))

    sse = _TransitionSSE(pre)
    coarse = np.radians(np.arange(0.0, max_deg / 2 + 1e-9, 0.5))
    g = sse.grid(coarse, coarse)  # [delay, width]; first minimum in (delay, width) order
    i, j = np.unravel_index(int(np.argmin(g)), g.shape)
    delay, width = float(coarse[i]), float(coarse[j])
    fine = np.radians(np.arange(-0.5, 0.5 + 1e-9, step_deg))
    for _ in range(2):  # alternate 1-D refinements around the coarse optimum
        cand = np.maximum(delay + fine, 0.0)
        delay = float(cand[int(np.argmin(sse.grid(cand, [width])[:, 0]))])
        cand = np.maximum(width + fine, 0.0)
        width = float(cand[int(np.argmin(sse.grid([delay], cand)[0]))])
    return delay, width


class _TransitionSSE:
    """Sum of squares ``sum (r - q (h - 1))^2`` of :func:`_step_transition` on a grid.

    With ``g = (1 - h) / 2`` (1 before the delay, ``exp(-(p - delay) / width)`` after),
    ``sse = sum r^2 + 4 sum r q g + 4 sum q^2 g^2``. The points are sorted by ``p``, so
    the sums over ``p < delay`` are prefix sums and, for one width, the sums over
    ``p >= delay`` of every delay are suffix sums of ``exp(-(p - d0) / width)`` terms
    times ``exp((delay - d0) / width)``: one exponential per point and width instead of
    one per point and grid node (the same value up to rounding).
    """

    def __init__(self, pre: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
        r = np.concatenate([t[0] for t in pre])
        q = np.concatenate([t[1] for t in pre])
        p = np.concatenate([t[2] for t in pre])
        o = np.argsort(p, kind="stable")
        self.r, self.q, self.p = r[o], q[o], p[o]
        self.rr = float(self.r @ self.r)
        self.rq = self.r * self.q
        self.qq = self.q * self.q
        zero = np.zeros(1)
        self.c_rq = np.concatenate([zero, np.cumsum(self.rq)])
        self.c_qq = np.concatenate([zero, np.cumsum(self.qq)])

    @staticmethod
    def _suffix(x: np.ndarray) -> np.ndarray:
        return np.concatenate([np.cumsum(x[::-1])[::-1], np.zeros(1)])

    def grid(self, delays, widths) -> np.ndarray:
        """``sse[i, j]`` at ``delays[i]``, ``widths[j]`` [rad]."""
        delays = np.asarray(delays, float)
        widths = np.asarray(widths, float)
        j = np.searchsorted(self.p, delays, side="left")  # points with p < delay
        pre_rq, pre_qq = self.c_rq[j], self.c_qq[j]
        out = np.empty((delays.size, widths.size))
        d0 = float(delays.min())
        for k, w in enumerate(widths):
            if w <= 0:
                s_rq, s_qq = pre_rq, pre_qq
            elif (float(delays.max()) - d0) / w <= 300.0:  # exp((delay - d0)/w) is finite
                e = np.exp(-np.maximum(self.p - d0, 0.0) / w)
                f = np.exp((delays - d0) / w)
                s_rq = pre_rq + f * self._suffix(self.rq * e)[j]
                s_qq = pre_qq + f * f * self._suffix(self.qq * e * e)[j]
            else:  # tiny width: one delay at a time
                s_rq, s_qq = np.empty(delays.size), np.empty(delays.size)
                for i, dl in enumerate(delays):
                    e = np.exp(-np.maximum(self.p[j[i]:] - dl, 0.0) / w)
                    s_rq[i] = pre_rq[i] + float(self.rq[j[i]:] @ e)
                    s_qq[i] = pre_qq[i] + float(self.qq[j[i]:] @ (e * e))
            out[:, k] = self.rr + 4.0 * s_rq + 4.0 * s_qq
        return out


def _spikes(d: DirectionData, res: np.ndarray, sigma: float) -> tuple[list[Spike], np.ndarray]:
    """Reversal spikes of one direction and the mask of samples they occupy."""
    n = res.size
    ang = np.unwrap(d.angle_rad)
    deg_per_sample = float(np.degrees(abs(ang[-1] - ang[0])) / max(n - 1, 1))
    deg_per_sample = max(deg_per_sample, 1e-9)
    w = max(1, int(round(SPIKE_SMOOTH_DEG / deg_per_sample)))
    from scipy.ndimage import median_filter
    # a 3-sample median first: a step placed one sample off (the reversal falls between
    # samples) must not read as a spike; then the running mean against noise
    sm = _running_mean(median_filter(res, size=3, mode="nearest"), w)
    span = max(2, int(round(SPIKE_SEARCH_DEG / deg_per_sample)))
    thr = SPIKE_SIGMA * sigma / np.sqrt(w) if w > 1 else SPIKE_SIGMA * sigma
    mask = np.zeros(n, dtype=bool)
    out: list[Spike] = []
    for axis, i in _reversals(d):
        seg = sm[i:min(n, i + span)]
        if seg.size < 2:
            continue
        j = int(np.argmax(np.abs(seg)))
        h = float(seg[j])
        half = abs(h) / 2
        lo = j
        while lo > 0 and abs(seg[lo - 1]) >= half:
            lo -= 1
        hi = j
        while hi < seg.size - 1 and abs(seg[hi + 1]) >= half:
            hi += 1
        sig = abs(h) > thr
        a = float(np.degrees(np.mod(d.angle_rad[i], 2 * np.pi)))
        step = np.radians(1.0) * d.sign
        q = int(np.mod(d.angle_rad[i] + step, 2 * np.pi) // (np.pi / 2)) + 1
        out.append(Spike(axis=axis, direction=d.direction, angle_deg=round(a, 6) % 360.0,
                         quadrant=q, height_um=h, width_deg=(hi - lo + 1) * deg_per_sample,
                         significant=bool(sig)))
        if sig:
            end = hi
            floor_ = max(2 * sigma / np.sqrt(max(w, 1)), 0.05 * abs(h))
            while end < seg.size - 1 and abs(seg[end + 1]) >= floor_:
                end += 1
            # the tail below the floor still biases the fit: exclude half as much again
            margin = max(1, int(round(0.5 / deg_per_sample)))
            mask[max(0, i - margin):min(n, i + int(1.5 * (end + 1)) + margin)] = True
    return out, mask


def _cyclic_spectrum(data: list[DirectionData], res: dict[str, np.ndarray], axis: str,
                     radius_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude [µm] vs wavelength [mm] of a cyclic error of ``axis`` in the residual."""
    pos_l, proj_l, y_l = [], [], []
    ds_mm = []
    for d in data:
        k = max(1, int(np.ceil(d.radial_um.size / SPECTRUM_ROWS)))
        pos = d.u_cmd_mm if axis == "x" else d.v_cmd_mm
        proj = np.cos(d.angle_rad) if axis == "x" else np.sin(d.angle_rad)
        pos_l.append(_block_mean(pos, k))
        proj_l.append(_block_mean(proj, k))
        y_l.append(_block_mean(res[d.direction], k))
        path = np.hypot(np.diff(d.u_cmd_mm), np.diff(d.v_cmd_mm))
        ds_mm.append(float(np.median(path)) * k if path.size else 0.0)
    pos = np.concatenate(pos_l)
    proj = np.concatenate(proj_l)
    y = np.concatenate(y_l)
    lam_min = max(4 * max(ds_mm), 0.5)
    lam_max = radius_mm / 2
    if lam_min >= lam_max:
        return np.zeros(0), np.zeros(0)
    f = np.arange(1 / lam_max, 1 / lam_min, 1 / (8 * radius_mm))
    w = proj * proj
    denom = float(w.sum()) / 2
    yp = y * proj
    z = np.exp(-2j * np.pi * f[0] * pos)
    step = np.exp(-2j * np.pi * (f[1] - f[0] if f.size > 1 else 0.0) * pos)
    ypc = yp.astype(complex)  # complex once, not per frequency
    spec = np.empty(f.size, complex)
    for k in range(f.size):  # recurrence over the uniform frequency grid
        spec[k] = ypc @ z
        z *= step
    return 1 / f, np.abs(spec) / denom


def _vibration_spectrum(d: DirectionData, res: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hann-windowed amplitude spectrum [µm] of the residual against frequency [Hz]."""
    from scipy.fft import next_fast_len, rfft, rfftfreq

    if res.size < 16:
        return np.zeros(0), np.zeros(0)
    t = np.asarray(d.t_s, float)
    steps = np.diff(t)
    dt = float(np.median(steps))
    if float(np.max(np.abs(steps - dt))) > 1e-3 * dt:
        # the log's own time stamps are irregular (jitter): the FFT needs a uniform grid,
        # so the residual is interpolated onto one with the median step, never assumed
        # to have been sampled on it
        res = np.interp(t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1), t, res)
    n = res.size
    win = np.hanning(n)
    nfft = next_fast_len(n, real=True)  # zero padding to a fast length
    spec = rfft((res - res.mean()) * win, nfft)
    amp = 2 * np.abs(spec) / win.sum()
    freq = rfftfreq(nfft, dt)
    return freq, amp


class _Centred:
    """Removes the least-squares [1, cos t, sin t] part of a signal (the LSC, linearised)."""

    def __init__(self, theta: np.ndarray):
        self.c, self.s = np.cos(theta), np.sin(theta)
        n = float(theta.size)
        sc, ss = float(self.c.sum()), float(self.s.sum())
        self.gram = np.array([[n, sc, ss], [sc, float(self.c @ self.c), float(self.c @ self.s)],
                              [ss, float(self.c @ self.s), float(self.s @ self.s)]])

    def zone(self, y: np.ndarray) -> float:
        """max - min of ``y`` after the fitted centre and radius are removed."""
        _, b, c = np.linalg.solve(self.gram, [float(y.sum()), float(self.c @ y),
                                              float(self.s @ y)])
        r = self.c * -b
        r += y
        r -= c * self.s
        return float(r.max() - r.min())


def diagnose(data: list[DirectionData], *, radius_mm: float, feedback: str | None = None,
             lead_mm: float | None = None, axes: tuple[str, ...] = ("x", "y")) -> Diagnosis:
    """Fit the error-source model of the module docstring to one or two directions.

    Parameters
    ----------
    data : list of DirectionData
        One entry per direction (evaluation windows).
    radius_mm : float
        Nominal radius.
    feedback : {'encoder', 'linear_scale', 'ballbar'}, optional
        Feedback topology, for the observability flags (``None`` = encoder).
    lead_mm : float, optional
        Unused by the fit; reported beside the cyclic wavelengths for comparison.
    axes : tuple of str
        Names of the plane's axes (``'x', 'y'`` unless the circle is in another plane);
        the result keys are always ``x`` and ``y`` for the plane's first and second axis.

    Returns
    -------
    Diagnosis
    """
    if not data:
        raise AnalysisError("no direction to diagnose")
    both = len(data) == 2
    dirs = [d.direction for d in data]
    # fit on block means (<= MAX_FIT_ROWS per direction); evaluate at full rate at the end
    full = {d.direction: d for d in data}
    kfac = {d.direction: max(1, int(np.ceil(d.radial_um.size / MAX_FIT_ROWS))) for d in data}
    data = [_decimated(d, MAX_FIT_ROWS) for d in data]
    exclude: dict[str, np.ndarray] = {}
    cyclic: dict[str, float] = {}
    cfg: dict = {"cyclic": cyclic, "trans": {}}
    names, coef, cols = _fit(data, both, cfg, exclude)
    # reversal transitions: the residual of the current coefficients on *ideal* steps is
    # explained by a transition; refit and repeat (the ideal-step fit underestimates b)
    ideal_cfg = {**cfg, "trans": {}}
    res = {d.direction: d.radial_um - _evaluate(names, coef, cols[d.direction]) for d in data}
    sigma0 = _robust_sigma(np.concatenate(list(res.values())))
    for _ in range(2):
        c0 = dict(zip(names, coef))
        ideal = {d.direction: _columns(d, both, ideal_cfg) for d in data}
        res = {d.direction: d.radial_um - _evaluate(names, coef, ideal[d.direction])
               for d in data}
        # a transition is only defined for a step well above the noise
        cfg["trans"] = {axis: (_step_transition(data, res, axis, float(c0[f"back_{axis}"]))
                               if abs(c0[f"back_{axis}"]) > 3.0 * sigma0 else (0.0, 0.0))
                        for axis in ("x", "y")}
        names, coef, cols = _fit(data, both, cfg, exclude)
        if all(v == (0.0, 0.0) for v in cfg["trans"].values()):
            break
    spikes: list[Spike] = []
    for _ in range(2):  # fit, find spikes, refit without them
        res = {d.direction: d.radial_um - _evaluate(names, coef, cols[d.direction])
               for d in data}
        sigma = _robust_sigma(np.concatenate(list(res.values())))
        spikes = []
        for d in data:
            sp, mask = _spikes(d, res[d.direction], sigma)
            spikes.extend(sp)
            exclude[d.direction] = mask
        names, coef, cols = _fit(data, both, cfg, exclude)
    res = {d.direction: d.radial_um - _evaluate(names, coef, cols[d.direction]) for d in data}
    # cyclic error: spectra of the residual against axis position
    cyc_spec: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cyc_sig: dict[str, bool] = {}
    cyc_lambda: dict[str, float | None] = {}
    cyc_peak: dict[str, float | None] = {}
    # greedy: the axis with the strongest significant peak first, then refit and look again
    for _ in range(2):
        res_noexcl = {d: np.where(exclude[d], 0.0, r) for d, r in res.items()}
        best_axis, best_amp = None, 0.0
        for axis in ("x", "y"):
            if axis in cyclic:
                continue
            lam, amp = _cyclic_spectrum(data, res_noexcl, axis, radius_mm)
            cyc_spec[axis] = (lam, amp)
            if not amp.size:
                cyc_peak[axis], cyc_lambda[axis], cyc_sig[axis] = None, None, False
                continue
            j = int(np.argmax(amp))
            cyc_peak[axis] = float(amp[j])
            cyc_lambda[axis] = float(lam[j])
            cyc_sig[axis] = bool(amp[j] > CYCLIC_SIGNIFICANCE * np.median(amp))
            if cyc_sig[axis] and amp[j] > best_amp:
                best_axis, best_amp = axis, float(amp[j])
        if best_axis is None:
            break
        cyclic[best_axis] = _refine_wavelength(data, both, cfg, exclude, best_axis,
                                               cyc_lambda[best_axis], radius_mm)
        cyc_lambda[best_axis] = cyclic[best_axis]
        names, coef, cols = _fit(data, both, cfg, exclude)
        res = {d.direction: d.radial_um - _evaluate(names, coef, cols[d.direction])
               for d in data}
    if len(cyclic) == 2:  # re-refine each wavelength with the other axis's terms present
        for axis in ("x", "y"):
            cyclic[axis] = _refine_wavelength(data, both, cfg, exclude, axis, cyclic[axis],
                                              radius_mm)
            cyc_lambda[axis] = cyclic[axis]
        names, coef, cols = _fit(data, both, cfg, exclude)
    c = dict(zip(names, coef))
    cyc_amp: dict[str, float | None] = {}
    for axis in ("x", "y"):
        if axis in cyclic:
            cyc_amp[axis] = float(np.hypot(c[f"cyc_{axis}_s"], c[f"cyc_{axis}_c"]))
        else:
            cyc_amp[axis] = cyc_peak[axis]
    feed = float(np.mean([d.feed_mm_min for d in data]))
    v_mm_s = feed / 60.0
    omega = v_mm_s / radius_mm
    to_ratio = 1.0 / (1000.0 * radius_mm)  # µm coefficient -> fraction of R
    scale_ppm = 2.0 * c["scale"] * to_ratio * 1e6
    if both:
        squareness = 2.0 * c["square"] * to_ratio * 1e6
        arg = float(np.clip(2.0 * c["servo"] * to_ratio, -1.0, 1.0))
        servo_ms = float(np.arcsin(arg) / omega * 1e3)
        sin2 = None
    else:
        squareness = None
        servo_ms = None
        sin2 = float(c["sin2"])
    # spikes: the largest measured reversal spike per axis (signed)
    spike_um: dict[str, float | None] = {}
    for axis in ("x", "y"):
        sp = [s for s in spikes if s.axis == axis]
        spike_um[axis] = (float(max(sp, key=lambda s: abs(s.height_um)).height_um)
                          if sp else None)
    # full-rate model, residual and spike mask
    cols = {d: _columns(full[d], both, cfg) for d in dirs}
    model = {d: _evaluate(names, coef, cols[d]) for d in dirs}
    res = {d: full[d].radial_um - model[d] for d in dirs}
    exclude = {d: (np.repeat(exclude[d], kfac[d])[:full[d].radial_um.size] if kfac[d] > 1
                   else exclude[d]) for d in dirs}
    data = [full[d] for d in dirs]
    # vibration
    vib_spec = {}
    vib = {"frequency_hz": None, "amplitude_um": None, "significant": False}
    best = 0.0
    f_rot = omega / (2 * np.pi)
    for d in data:
        freq, amp = _vibration_spectrum(d, res[d.direction])
        vib_spec[d.direction] = (freq, amp)
        band = freq >= max(1.0, 10 * f_rot)
        if band.sum() > 4:
            j = int(np.argmax(np.where(band, amp, -1)))
            if amp[j] > best:
                best = float(amp[j])
                vib = {"frequency_hz": float(freq[j]), "amplitude_um": float(amp[j]),
                       "significant": bool(amp[j] > 5 * np.median(amp[band])),
                       "direction": d.direction}
    # models for the plots
    smooth_names = {n for n in names if not n.startswith(("back_", "lat_"))}
    smooth = {d.direction: _evaluate(names, coef, cols[d.direction], smooth_names)
              for d in data}
    contributions = _contributions(data, names, coef, cols, res, exclude, both, cyclic)
    fb = feedback if feedback in ("encoder", "linear_scale", "ballbar") else "encoder"
    col = {"encoder": 0, "linear_scale": 1, "ballbar": 2}[fb]
    observable = {k: v[col] for k, v in OBSERVABLE.items()}
    sigma = _robust_sigma(np.concatenate([res[d] for d in dirs]))
    out = {
        "backlash_um": {"x": float(c["back_x"]), "y": float(c["back_y"])},
        "reversal_spike_um": spike_um,
        "servo_mismatch_ms": servo_ms,
        "squareness_urad": squareness,
        "scale_mismatch_ppm": float(scale_ppm),
        "center_offset_um": {"x": float(np.mean([c[f"ox_{d}"] for d in dirs])),
                             "y": float(np.mean([c[f"oy_{d}"] for d in dirs]))},
        "cyclic_error_um": cyc_amp,
        "contributions": contributions,
        "observable": observable,
        # extras
        "axes": {"x": axes[0], "y": axes[1] if len(axes) > 1 else None},
        "radius_change_um": {d: float(c[f"r0_{d}"]) for d in dirs},
        "center_offset_by_direction_um": {d: {"x": float(c[f"ox_{d}"]),
                                              "y": float(c[f"oy_{d}"])} for d in dirs},
        "sin2theta_um": sin2,
        "lateral_play_um": ({"x": float(c["lat_x"]), "y": float(c["lat_y"])} if both
                            else {"x": None, "y": None}),
        "reversal_spikes": [{"axis": s.axis, "direction": s.direction,
                             "angle_deg": s.angle_deg, "quadrant": s.quadrant,
                             "height_um": s.height_um, "width_deg": s.width_deg,
                             "significant": s.significant} for s in spikes],
        "reversal_spike_threshold_um": SPIKE_SIGMA * sigma,
        "cyclic_wavelength_mm": cyc_lambda,
        "cyclic_significant": cyc_sig,
        "lead_mm": lead_mm,
        "vibration": vib,
        "reversal_transition_deg": {axis: {"delay": float(np.degrees(cfg["trans"][axis][0])),
                                           "width": float(np.degrees(cfg["trans"][axis][1]))}
                                    for axis in ("x", "y")},
        "residual_rms_um": float(np.sqrt(np.mean(np.concatenate(
            [res[d][~exclude[d]] for d in dirs]) ** 2))),
        "noise_sigma_um": sigma,
        "feedback": fb if feedback else None,
        "notes": _notes(both, fb, feedback),
    }
    return Diagnosis(json=out, model_um=model, smooth_model_um=smooth, residual_um=res,
                     spikes=spikes, cyclic_spectrum=cyc_spec, vibration_spectrum=vib_spec)


def _notes(both: bool, fb: str, feedback: str | None) -> list[str]:
    notes = []
    if not both:
        notes.append("one direction only: squareness and servo mismatch are not separable "
                     "(their sum is sin2theta_um); lateral play is not fitted")
    if fb != "ballbar":
        notes.append(f"{fb} feedback (ISO 230-4 Annex E feedback test): scale mismatch, "
                     f"squareness, straightness and lateral play of the machine are not "
                     f"observable; the cos 2theta term is a servo gain mismatch between axes")
    if fb == "encoder":
        notes.append("a motor encoder does not see lost motion between motor and table; "
                     "steps at the reversals of encoder data are servo effects (friction on "
                     "a proportional position loop, or the drive's backlash compensation)")
    if feedback is None:
        notes.append("feedback topology not stated; assumed encoder")
    return notes


def _decimated(d: DirectionData, rows: int) -> DirectionData:
    """Block means of consecutive samples (angles unwrapped first), at most ``rows``."""
    k = max(1, int(np.ceil(d.radial_um.size / rows)))
    if k == 1:
        return d
    ang = np.mod(_block_mean(np.unwrap(d.angle_rad), k), 2 * np.pi)
    cang = np.mod(_block_mean(np.unwrap(d.cmd_angle_rad), k), 2 * np.pi)
    return DirectionData(d.direction, _block_mean(d.t_s, k), ang, cang,
                         _block_mean(d.radial_um, k), _block_mean(d.u_cmd_mm, k),
                         _block_mean(d.v_cmd_mm, k), d.feed_mm_min)


def _refine_wavelength(data: list[DirectionData], both: bool, cfg: dict,
                       exclude: dict[str, np.ndarray], axis: str, lam0: float,
                       radius_mm: float) -> float:
    """Wavelength [mm] of the cyclic error of ``axis`` minimising the full model's SSE.

    The spectrum of the residual locates the peak to one grid step; the residual is
    distorted by what the other terms absorbed, so the wavelength is refined by a
    bounded 1-D search on the sum of squares of the **whole** model refitted with the
    cyclic terms at that wavelength (on block means, <= 4096 rows per direction).
    """
    from scipy.optimize import minimize_scalar

    small = [_decimated(d, SPECTRUM_ROWS) for d in data]
    excl = {}
    for d, sd in zip(data, small):
        k = max(1, int(np.ceil(d.radial_um.size / SPECTRUM_ROWS)))
        excl[d.direction] = (_block_mean(exclude[d.direction].astype(float), k) > 0
                             if k > 1 else exclude[d.direction])

    # the model without this axis's cyclic terms is the same for every trial wavelength:
    # project it out once (orthonormal basis of its column space, rank as lstsq decides),
    # then each trial is a two-column least squares on the projected residual
    base = {**cfg, "cyclic": {k: v for k, v in cfg["cyclic"].items() if k != axis}}
    _, _, a0, y = _design(small, both, base, excl)
    scale = np.sqrt(np.mean(a0 * a0, axis=0))
    scale[scale == 0] = 1.0
    u, sv, _ = np.linalg.svd(a0 / scale, full_matrices=False)
    q0 = u[:, sv > np.finfo(float).eps * max(a0.shape) * (sv[0] if sv.size else 0.0)]
    r0 = y - q0 @ (q0.T @ y)
    pos = np.concatenate([(sd.u_cmd_mm if axis == "x" else sd.v_cmd_mm)[~excl[sd.direction]]
                          for sd in small])
    proj = np.concatenate([(np.cos(sd.angle_rad) if axis == "x" else np.sin(sd.angle_rad))
                           [~excl[sd.direction]] for sd in small])

    def sse(f: float) -> float:
        ph = 2 * np.pi * pos / (1.0 / f)
        c = np.column_stack([proj * np.sin(ph), proj * np.cos(ph)])
        c -= q0 @ (q0.T @ c)
        coef, *_ = np.linalg.lstsq(c, r0, rcond=None)
        e = r0 - c @ coef
        return float(e @ e)

    df = 1 / (8 * radius_mm)
    f0 = 1 / lam0
    r = minimize_scalar(sse, bounds=(f0 - df, f0 + df), method="bounded",
                        options={"xatol": df * 1e-4})
    return float(1 / r.x)


def _contributions(data, names, coef, cols, res, exclude, both, cyclic) -> list[dict]:
    groups = {"scale_mismatch": ["scale"]}
    if both:
        groups["squareness"] = ["square"]
        groups["servo_mismatch"] = ["servo"]
        groups["lateral_play_x"] = ["lat_x"]
        groups["lateral_play_y"] = ["lat_y"]
    else:
        groups["squareness_or_servo_mismatch"] = ["sin2"]
    groups["backlash_x"] = ["back_x"]
    groups["backlash_y"] = ["back_y"]
    groups["backlash"] = ["back_x", "back_y"]  # both axes: their steps interleave
    for axis in cyclic:
        groups[f"cyclic_error_{axis}"] = [f"cyc_{axis}_s", f"cyc_{axis}_c"]
    qs = {d.direction: _Centred(d.angle_rad) for d in data}
    g0 = max(qs[d.direction].zone(d.radial_um) for d in data)
    out = []

    def add(source: str, comp: dict[str, np.ndarray]) -> None:
        g = max(qs[d.direction].zone(d.radial_um - comp[d.direction]) for d in data)
        out.append({"source": source, "percent": 100.0 * (g0 - g) / g0 if g0 > 0 else 0.0,
                    "G_after_um": g})
    for source, members in groups.items():
        add(source, {d.direction: _evaluate(names, coef, cols[d.direction], set(members))
                     for d in data})
    add("reversal_spikes", {d.direction: np.where(exclude[d.direction], res[d.direction], 0.0)
                            for d in data})
    add("unexplained (noise, vibration, other)", {
        d.direction: np.where(exclude[d.direction], 0.0, res[d.direction]) for d in data})
    out.sort(key=lambda e: -e["percent"])
    return out
