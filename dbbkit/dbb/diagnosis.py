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

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit.dbb.arc import unwrap_rad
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

    Attributes
    ----------
    direction : str
        ``'ccw'`` or ``'cw'``.
    t_s : ndarray
        Time of each sample [s].
    angle_rad : ndarray
        Polar angle of the feedback point about the nominal centre [rad].
    cmd_angle_rad : ndarray
        Polar angle of the command point about the nominal centre [rad].
    radial_um : ndarray
        Radial deviation from the nominal circle [µm], outward positive.
    u_cmd_mm, v_cmd_mm : ndarray
        Commanded positions of the plane's first and second axis [mm].
    feed_mm_min : float
        Feed of this direction [mm/min].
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
        """+1 for a counter-clockwise circle, -1 for a clockwise one."""
        return 1.0 if self.direction == "ccw" else -1.0


@dataclass(frozen=True)
class Spike:
    """One reversal spike: the residual after the smooth model, just past an axis reversal.

    Attributes
    ----------
    axis : str
        The axis that reverses (``'x'`` or ``'y'``).
    direction : str
        The direction of the circle it was found in (``'ccw'`` or ``'cw'``).
    angle_deg : float
        Polar angle of the reversal about the nominal centre [deg], in [0, 360).
    quadrant : int
        The quadrant (1-4) the feedback enters at the reversal.
    height_um : float
        Signed peak of the residual after the reversal [µm] (outward positive).
    width_deg : float
        Width of the spike at half its height [deg of arc].
    significant : bool
        Whether ``|height_um|`` exceeds the threshold of the analysis
        (``diagnosis.reversal_spike_threshold_um``).
    """

    axis: str
    direction: str
    angle_deg: float
    quadrant: int
    height_um: float
    width_deg: float
    significant: bool


@dataclass(eq=False)
class Diagnosis:
    """Fitted error sources; :meth:`to_json` gives DESIGN.md's ``diagnosis`` block.

    Attributes
    ----------
    json : dict
        The ``diagnosis`` JSON block (sources in µm, µrad, ppm, ms; uncertainties).
    model_um : dict of str to ndarray
        Per direction, the fitted model of the radial deviation over the evaluation
        window [µm].
    smooth_model_um : mapping of str to ndarray
        The same without the reversal steps (harmonics only) [µm] (for plots: computed
        when first read).
    residual_um : dict of str to ndarray
        Per direction, radial deviation minus the model [µm].
    spikes : list of Spike
        Every reversal spike found, significant or not.
    cyclic_spectrum : dict of str to (ndarray, ndarray)
        Per axis, trial wavelengths [mm] and the amplitude of a cyclic error at each [µm].
    vibration_spectrum : mapping of str to (ndarray, ndarray)
        Per direction, frequencies [Hz] and the amplitude spectrum of the residual [µm]
        (for plots: computed when first read).
    noise : NoiseModel or None
        The AR noise model of the full-rate residual (:mod:`dbbkit.dbb.noise`).
    exclude : dict of str to ndarray
        Per direction, a bool mask of the samples inside significant reversal spikes,
        left out of the fit.
    """

    json: dict[str, Any]
    model_um: dict[str, np.ndarray] = field(default_factory=dict)
    smooth_model_um: dict[str, np.ndarray] = field(default_factory=dict)
    residual_um: dict[str, np.ndarray] = field(default_factory=dict)
    spikes: list[Spike] = field(default_factory=list)
    cyclic_spectrum: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    vibration_spectrum: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    noise: Any = None  # the NoiseModel of the full-rate residual
    exclude: dict[str, np.ndarray] = field(default_factory=dict)  # samples of reversal spikes

    def to_json(self) -> dict[str, Any]:
        """The ``diagnosis`` JSON block.

        Returns
        -------
        dict
            DESIGN.md's ``diagnosis`` keys (``backlash_um``, ``squareness_urad`` ...).
        """
        return self.json


# ---- design matrix ------------------------------------------------------------------------
def _cached(d: DirectionData, key, make):
    """``make()`` once per ``d`` and ``key`` (kept on the immutable ``d`` like its
    design columns; the arrays are never modified)."""
    cache = d.__dict__.setdefault("_column_cache", {})
    hit = cache.get(key)
    if hit is None:
        hit = cache[key] = make()
    return hit


def _cos_sin(d: DirectionData) -> tuple[np.ndarray, np.ndarray]:
    """``cos`` and ``sin`` of the feedback angle (every projection of the diagnosis)."""
    return _cached(d, "cos_sin", lambda: (np.cos(d.angle_rad), np.sin(d.angle_rad)))


def _unwrapped(d: DirectionData) -> np.ndarray:
    """The feedback angle unwrapped [rad]."""
    return _cached(d, "unwrapped", lambda: unwrap_rad(d.angle_rad))


def _time_step(d: DirectionData) -> tuple[float, bool]:
    """The median time step [s] and whether the time stamps are irregular (a step more
    than 1e-3 of it away from it)."""
    def make():
        steps = np.diff(np.asarray(d.t_s, float))
        dt = float(_median(steps))
        return dt, bool(float(np.max(np.abs(steps - dt))) > 1e-3 * dt)
    return _cached(d, "time_step", make)


@functools.lru_cache(maxsize=8)
def _hann(n: int) -> np.ndarray:
    """``numpy.hanning(n)``, read-only (the same few lengths come back)."""
    w = np.hanning(n)
    w.setflags(write=False)
    return w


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
    cos_t, sin_t = _cos_sin(d)
    out = []
    for axis, sigma in (("x", -s * np.sign(sin_t)), ("y", s * np.sign(cos_t))):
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
    # a transition (0, 0) is the ideal step (:func:`_signs`): the same columns as none
    trans = {a: v for a, v in (cfg.get("trans") or {}).items() if v != (0.0, 0.0)}
    key = (both, tuple(sorted(trans.items())))
    cache = d.__dict__.setdefault("_column_cache", {})
    base = cache.get(key)
    if base is None:
        base = cache[key] = _base_columns(d, both, trans)
    cols = dict(base)
    for nm in cfg.get("drop", ()):
        cols.pop(nm, None)
    c1, s1 = base[f"ox_{d.direction}"], base[f"oy_{d.direction}"]
    vib = cfg.get("vib")
    if vib:
        vkey = ("vib", float(vib))
        vc = cache.get(vkey)
        if vc is None:
            vc = cache[vkey] = _vibration_columns(d, float(vib), c1, s1)
        cols.update(vc)
    for axis, lam in cyclic.items():
        ckey = ("cyc", axis, float(lam))
        cc = cache.get(ckey)
        if cc is None:
            pos, proj = (d.u_cmd_mm, c1) if axis == "x" else (d.v_cmd_mm, s1)
            ph = 2 * np.pi * pos / lam
            cc = cache[ckey] = (proj * np.sin(ph), proj * np.cos(ph))
        cols[f"cyc_{axis}_s"], cols[f"cyc_{axis}_c"] = cc
    return cols


def _vibration_columns(d: DirectionData, f_hz: float, c1: np.ndarray, s1: np.ndarray
                       ) -> dict[str, np.ndarray]:
    """Vibration at ``f_hz`` (its own phase in each direction's run): a radial part and
    a part along each axis (projected on the radius by ``cos t``, ``sin t``)."""
    ph = 2 * np.pi * f_hz * (d.t_s - d.t_s[0])
    sn, cs = np.sin(ph), np.cos(ph)
    k = d.direction
    return {f"vib_{k}_rs": sn, f"vib_{k}_rc": cs, f"vib_{k}_xs": c1 * sn,
            f"vib_{k}_xc": c1 * cs, f"vib_{k}_ys": s1 * sn, f"vib_{k}_yc": s1 * cs}


def _base_columns(d: DirectionData, both: bool, trans: dict) -> dict[str, np.ndarray]:
    th = d.angle_rad
    c1, s1 = _cos_sin(d)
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
    """Means of consecutive blocks of ``k`` samples (the last block may be shorter)."""
    n = (a.size // k) * k
    if 1 < k < 8:
        # numpy sums fewer than 8 elements in order: the same values as the reshaped
        # mean, from strided slices without the reduction's per-row overhead
        out = a[0:n:k] + a[1:n:k]
        for i in range(2, k):
            out += a[i:n:k]
        out /= k
    else:
        out = a[:n].reshape(-1, k).mean(axis=1)
    if n < a.size:
        out = np.concatenate([out, [a[n:].mean()]])
    return out


#: the normal equations of a fit are solved when the extreme eigenvalues of its unit-scaled
#: Gram matrix are at most this far apart (otherwise the SVD least squares of the design)
GRAM_CONDITION_MAX = 1e8


def _fit(data: list[DirectionData], both: bool, cfg: dict,
         exclude: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray, dict[str, dict]]:
    """Least squares over all directions; returns names, coefficients, per-dir columns.

    Solved by the normal equations on unit-scaled columns with one step of iterative
    refinement (:func:`_gram_solve`): the Gram matrix ``X'X`` and ``X'y`` of each
    direction's design are kept with it, and the rows excluded from a fit (reversal
    spikes, a few per cent) are subtracted from them, so a refit costs two products
    with the design instead of a copy and an SVD. An ill-conditioned design (or block
    means of more than ``MAX_FIT_ROWS`` rows) goes to the SVD least squares of
    :func:`_fit_lstsq`.
    """
    names, per_dir = _design_columns(data, both, cfg)
    parts = []
    for d in data:
        keep_n = d.radial_um.size - int(np.count_nonzero(exclude[d.direction])
                                        if d.direction in exclude else 0)
        if keep_n > MAX_FIT_ROWS:
            return _fit_lstsq(data, both, cfg, exclude)
        x, gram, xty = _stacked_gram(d, names, per_dir[d.direction])
        ex = exclude.get(d.direction)
        if ex is not None and ex.any():
            xe, ye = x[ex], d.radial_um[ex]
            gram, xty = gram - xe.T @ xe, xty - xe.T @ ye
        else:
            ex = None
        parts.append((x, d.radial_um, ex, gram, xty))
    gram = parts[0][3] if len(parts) == 1 else sum(p[3] for p in parts)
    xty = parts[0][4] if len(parts) == 1 else sum(p[4] for p in parts)

    def xt_residual(coef):  # X'(y - X coef) over the rows kept
        out = None
        for x, y, ex, _, _ in parts:
            r = y - x @ coef
            if ex is not None:
                r[ex] = 0.0
            g = r @ x
            out = g if out is None else out + g
        return out
    coef = _gram_solve(gram, xty, xt_residual)
    if coef is None:
        return _fit_lstsq(data, both, cfg, exclude)
    return names, coef, per_dir


def _gram_solve(gram: np.ndarray, xty: np.ndarray, xt_residual) -> np.ndarray | None:
    """Least-squares coefficients from the normal equations ``X'X b = X'y``.

    The columns are scaled to a unit diagonal of ``X'X``; when the extreme eigenvalues
    of that matrix are within ``GRAM_CONDITION_MAX`` of each other, ``b`` is solved
    and improved by one step of iterative refinement, ``b += (X'X)^-1 X'(y - X b)``
    (``xt_residual(b)`` computes ``X'(y - X b)`` from the design itself, so the
    refined solution is the least-squares one to about the condition number of ``X``
    times the rounding unit, as an orthogonal factorisation gives). Returns None for
    a zero column or a worse conditioned matrix (the caller then takes the SVD).
    """
    diag = np.diag(gram)
    if not np.all(diag > 0):
        return None
    s = np.sqrt(diag)
    gs = gram / np.outer(s, s)
    w = np.linalg.eigvalsh(gs)
    if not w[0] > w[-1] / GRAM_CONDITION_MAX:
        return None
    coef = np.linalg.solve(gs, xty / s) / s
    coef = coef + np.linalg.solve(gs, xt_residual(coef) / s) / s
    return coef


def _fit_lstsq(data: list[DirectionData], both: bool, cfg: dict,
               exclude: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray, dict[str, dict]]:
    """:func:`_fit` by the SVD least squares of the stacked design (unit-scaled columns)."""
    names, per_dir, a, b = _design(data, both, cfg, exclude)
    scale = np.sqrt(np.mean(a * a, axis=0))
    scale[scale == 0] = 1.0
    coef, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    return names, coef / scale, per_dir


def _fit_key(cfg: dict, exclude: dict[str, np.ndarray], dirs: list[str]) -> tuple:
    """What decides the result of :func:`_fit` besides the data: the cyclic wavelengths,
    the reversal transitions (``(0, 0)`` is the ideal step, the same as none), the
    vibration frequency, the dropped columns and the excluded samples."""
    trans = tuple(sorted((a, v) for a, v in (cfg.get("trans") or {}).items()
                         if v != (0.0, 0.0)))
    vib = cfg.get("vib")
    return (tuple(sorted(cfg.get("cyclic", {}).items())), trans,
            None if not vib else float(vib), tuple(sorted(cfg.get("drop", ()))),
            tuple(exclude[d].tobytes() if d in exclude else None for d in dirs))


def _design(data: list[DirectionData], both: bool, cfg: dict, exclude: dict[str, np.ndarray]
            ) -> tuple[list[str], dict[str, dict], np.ndarray, np.ndarray]:
    """Names, per-direction columns, stacked design matrix and right-hand side of
    :func:`_fit` (excluded rows dropped)."""
    names, per_dir = _design_columns(data, both, cfg)
    rows, rhs = [], []
    for d in data:
        cols = per_dir[d.direction]
        keep = ~exclude.get(d.direction, np.zeros(d.radial_um.size, bool))
        n_keep = int(keep.sum())
        k = max(1, int(np.ceil(n_keep / MAX_FIT_ROWS)))
        x = _stacked(d, names, cols)
        y = d.radial_um
        if n_keep < keep.size:  # (all kept: the same values without a copy)
            x, y = x[keep], y[keep]
        if k > 1:  # block means of consecutive samples: same least-squares problem, fewer rows
            x = np.column_stack([_block_mean(x[:, j], k) for j in range(x.shape[1])])
            y = _block_mean(y, k)
        rows.append(x)
        rhs.append(y)
    if len(rows) == 1:
        return names, per_dir, rows[0], rhs[0]
    return names, per_dir, np.vstack(rows), np.concatenate(rhs)


def _design_columns(data: list[DirectionData], both: bool, cfg: dict
                    ) -> tuple[list[str], dict[str, dict]]:
    """The design's column names (first appearance over the directions) and each
    direction's columns."""
    names: list[str] = []
    per_dir = {}
    for d in data:
        cols = _columns(d, both, cfg)
        per_dir[d.direction] = cols
        for k in cols:
            if k not in names:
                names.append(k)
    return names, per_dir


def _stacked_gram(d: DirectionData, names: list[str], cols: dict[str, np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_stacked` with its Gram matrix ``X'X`` and ``X'y`` (``y`` the radial
    deviation), kept with the matrix."""
    x = _stacked(d, names, cols)
    cache = d.__dict__.setdefault("_column_cache", {})
    key = ("gram", id(x))
    hit = cache.get(key)
    if hit is None or hit[0] is not x:
        hit = cache[key] = (x, x.T @ x, d.radial_um @ x)
    return hit


def _stacked(d: DirectionData, names: list[str], cols: dict[str, np.ndarray]) -> np.ndarray:
    """The columns ``names`` of one direction side by side (zeros where ``cols`` has
    none), cached on ``d`` by the identity of the column arrays (kept alive with it, so
    an identity is never reused): the refits of :func:`diagnose` share one matrix."""
    arrays = tuple(cols.get(nm) for nm in names)
    key = ("stacked", tuple(names), tuple(id(a) for a in arrays))
    cache = d.__dict__.setdefault("_column_cache", {})
    hit = cache.get(key)
    if hit is None:
        n = d.radial_um.size
        hit = cache[key] = (np.column_stack([a if a is not None else np.zeros(n)
                                             for a in arrays]), arrays)
    return hit[0]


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


def _median(x: np.ndarray):
    """``numpy.median`` of a finite 1-D array, the same value: the middle element of one
    partition, or the mean of the two middle ones (the lower one is the largest of the
    partition's lower part), without numpy's partition at several ranks (which is slower)."""
    n = x.size
    if n == 0:
        return np.median(x)
    k = n // 2
    p = np.partition(x, k)
    if n % 2:
        return p[k]
    return np.mean(np.array([p[:k].max(), p[k]]))


def _robust_sigma(x: np.ndarray) -> float:
    med = _median(x)
    return float(1.4826 * _median(np.abs(x - med)))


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
    ``SPIKE_SEARCH_DEG`` before the window counts, at the first sample. Cached on ``d``.
    """
    cache = d.__dict__.setdefault("_column_cache", {})
    if "reversals" not in cache:
        cache["reversals"] = _find_reversals(d)
    return list(cache["reversals"])


def _travel_angle(d: DirectionData) -> np.ndarray:
    """The unwrapped feedback angle times the direction's sign (increasing in both
    directions; crossings of -m are crossings of m), its running maximum (noise must not
    make the angle step back) [rad]; cached on ``d``."""
    return _cached(d, "travel_angle",
                   lambda: np.maximum.accumulate(_unwrapped(d) * d.sign))


def _find_reversals(d: DirectionData) -> list[tuple[str, int]]:
    a = _travel_angle(d)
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
        ang = _travel_angle(d)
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

    def grid(self, delays, widths) -> np.ndarray:
        """``sse[i, j]`` at ``delays[i]``, ``widths[j]`` [rad]."""
        delays = np.asarray(delays, float)
        widths = np.asarray(widths, float)
        j = np.searchsorted(self.p, delays, side="left")  # points with p < delay
        pre_rq, pre_qq = self.c_rq[j], self.c_qq[j]
        if delays.size == 1:  # one delay: the sums over p >= delay as products
            return self._one_delay(float(delays[0]), int(j[0]), float(pre_rq[0]),
                                   float(pre_qq[0]), widths)[None, :]
        out = np.empty((delays.size, widths.size))
        d0 = float(delays.min())
        span = float(delays.max()) - d0
        # every width whose exp((delay - d0)/w) is finite at once, one row per width (the
        # same element-wise arithmetic and running sums as one width at a time)
        regular = np.nonzero([w > 0 and span / w <= 300.0 for w in widths])[0]
        if regular.size:
            w = widths[regular][:, None]
            e = np.exp(-np.maximum(self.p - d0, 0.0)[None, :] / w)
            f = np.exp((delays[None, :] - d0) / w)
            s_rq = pre_rq + f * self._suffix_rows(self.rq * e)[:, j]
            s_qq = pre_qq + f * f * self._suffix_rows(self.qq * e * e)[:, j]
            out[:, regular] = (self.rr + 4.0 * s_rq + 4.0 * s_qq).T
        for k, w in enumerate(widths):
            if w <= 0:
                s_rq, s_qq = pre_rq, pre_qq
            elif span / w <= 300.0:
                continue  # done above
            else:  # tiny width: one delay at a time
                s_rq, s_qq = np.empty(delays.size), np.empty(delays.size)
                for i, dl in enumerate(delays):
                    e = np.exp(-np.maximum(self.p[j[i]:] - dl, 0.0) / w)
                    s_rq[i] = pre_rq[i] + float(self.rq[j[i]:] @ e)
                    s_qq[i] = pre_qq[i] + float(self.qq[j[i]:] @ (e * e))
            out[:, k] = self.rr + 4.0 * s_rq + 4.0 * s_qq
        return out

    def _one_delay(self, delay: float, j: int, pre_rq: float, pre_qq: float,
                   widths: np.ndarray) -> np.ndarray:
        """:meth:`grid` at one delay: ``sum_{p >= delay} rq g`` and ``qq g^2`` for every
        width as two matrix-vector products (the same sums in another order)."""
        out = np.full(widths.size, self.rr + 4.0 * pre_rq + 4.0 * pre_qq)
        pos = np.nonzero(widths > 0)[0]
        if pos.size and j < self.p.size:
            e = np.exp(-(self.p[j:] - delay)[None, :] / widths[pos][:, None])
            s_rq = pre_rq + e @ self.rq[j:]
            e *= e
            s_qq = pre_qq + e @ self.qq[j:]
            out[pos] = self.rr + 4.0 * s_rq + 4.0 * s_qq
        return out

    @staticmethod
    def _suffix_rows(x: np.ndarray) -> np.ndarray:
        """Suffix sums of every row of ``x``, a zero appended (sums over ``p >= delay``)."""
        out = np.zeros((x.shape[0], x.shape[1] + 1))
        out[:, :-1] = np.cumsum(x[:, ::-1], axis=1)[:, ::-1]
        return out


def _smoothed(d: DirectionData, res: np.ndarray) -> tuple[np.ndarray, int, float, int]:
    """Smoothed residual of the spike search (3-sample median, then a running mean over
    ``SPIKE_SMOOTH_DEG``); returns ``(sm, w, deg_per_sample, span)``, ``w`` the running
    mean's length and ``span`` the search window after a reversal [samples]."""
    n = res.size
    ang = _unwrapped(d)
    deg_per_sample = float(np.degrees(abs(ang[-1] - ang[0])) / max(n - 1, 1))
    deg_per_sample = max(deg_per_sample, 1e-9)
    w = max(1, int(round(SPIKE_SMOOTH_DEG / deg_per_sample)))
    # a 3-sample median first: a step placed one sample off (the reversal falls between
    # samples) must not read as a spike; then the running mean against noise
    sm = _running_mean(_median3(res), w)
    span = max(2, int(round(SPIKE_SEARCH_DEG / deg_per_sample)))
    return sm, w, deg_per_sample, span


def _median3(x: np.ndarray) -> np.ndarray:
    """3-sample running median, the ends repeated (``scipy.ndimage.median_filter(x,
    size=3, mode="nearest")``): ``max(min(a, b), min(max(a, b), c))``, exact."""
    if x.size < 2:
        return x.copy()
    a = np.concatenate([x[:1], x[:-1]])
    c = np.concatenate([x[1:], x[-1:]])
    return np.maximum(np.minimum(a, x), np.minimum(np.maximum(a, x), c))


def _spikes(d: DirectionData, sm: np.ndarray, w: int, deg_per_sample: float, span: int,
            thr: float, sigma_sm: float) -> tuple[list[Spike], np.ndarray]:
    """Reversal spikes of one direction (smoothed residual ``sm``, see :func:`_smoothed`)
    and the mask of samples they occupy; a spike is significant above ``thr`` [µm]."""
    n = sm.size
    mask = np.zeros(n, dtype=bool)
    out: list[Spike] = []
    for axis, i in _reversals(d):
        seg = sm[i:min(n, i + span)]
        if seg.size < 2:
            continue
        a_seg = np.abs(seg)
        j = int(np.argmax(a_seg))
        h = float(seg[j])
        half = abs(h) / 2
        # the run of samples at or above half height around the peak: from the last one
        # below it before the peak to the first one below it after
        below = np.flatnonzero(a_seg[:j] < half)
        lo = int(below[-1]) + 1 if below.size else 0
        below = np.flatnonzero(a_seg[j + 1:] < half)
        hi = j + int(below[0]) if below.size else seg.size - 1
        sig = abs(h) > thr
        a = float(np.degrees(np.mod(d.angle_rad[i], 2 * np.pi)))
        step = np.radians(1.0) * d.sign
        q = int(np.mod(d.angle_rad[i] + step, 2 * np.pi) // (np.pi / 2)) + 1
        out.append(Spike(axis=axis, direction=d.direction, angle_deg=round(a, 6) % 360.0,
                         quadrant=q, height_um=h, width_deg=(hi - lo + 1) * deg_per_sample,
                         significant=bool(sig)))
        if sig:
            floor_ = max(2 * sigma_sm, 0.05 * abs(h))
            below = np.flatnonzero(a_seg[hi + 1:] < floor_)  # the tail down to the floor
            end = hi + int(below[0]) if below.size else seg.size - 1
            # the tail below the floor still biases the fit: exclude half as much again
            margin = max(1, int(round(0.5 / deg_per_sample)))
            mask[max(0, i - margin):min(n, i + int(1.5 * (end + 1)) + margin)] = True
    return out, mask


def _cyclic_spectrum(data: list[DirectionData], res: dict[str, np.ndarray], axis: str,
                     radius_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude [µm] vs wavelength [mm] of a cyclic error of ``axis`` in the residual."""
    grid = _cyclic_grid(data, axis, radius_mm)
    if grid is None:
        return np.zeros(0), np.zeros(0)
    return grid.wavelength_mm, np.abs(grid.dft(_cyclic_weights(data, res, grid))) / grid.denom


def _cyclic_weights(data: list[DirectionData], res: dict[str, np.ndarray],
                    grid: "_CyclicGrid") -> np.ndarray:
    """The weights of the cyclic spectrum's sums: block means of the residual times the
    projection (``|dft(weights)| / denom`` is the amplitude spectrum)."""
    y = np.concatenate([_block_mean(res[d.direction], k) for d, k in zip(data, grid.blocks)])
    return y * grid.proj


def _spectrum_peak(grid: "_CyclicGrid", w: np.ndarray,
                   prior: tuple[np.ndarray, np.ndarray] | None) -> int:
    """Index of the largest amplitude of the cyclic spectrum of weights ``w``.

    ``prior = (w1, |dft(w1)|)``, another spectrum of the same grid, bounds this one:
    ``| |dft(w)| - |dft(w1)| | <= sum |w - w1|`` at every wavelength (each term has modulus
    ``|w_n - w1_n|``). So only the wavelengths where the prior plus that bound reaches this
    spectrum's value at the prior's peak can hold the peak; the sums are taken there only.
    When the two largest of them are within 1e-9 of each other (where the rounding of
    another summation order could decide), or without a prior, the whole spectrum is
    taken.
    """
    if prior is not None:
        w1, abs1 = prior
        bound = float(np.abs(w - w1).sum())
        slack = 1e-9 * (bound + float(np.abs(w).sum()))  # the rounding of both sums
        j1 = int(np.argmax(abs1))
        m0 = float(np.abs(grid.dft.at(w, np.array([j1])))[0])
        cand = np.nonzero(abs1 + (bound + slack) >= m0)[0]
        vals = np.abs(grid.dft.at(w, cand))
        k = int(np.argmax(vals))
        rest = np.delete(vals, k)
        if not rest.size or float(rest.max()) < float(vals[k]) * (1.0 - 1e-9):
            return int(cand[k])
    return int(np.argmax(np.abs(grid.dft(w)) / grid.denom))


@dataclass(frozen=True, eq=False)
class _CyclicGrid:
    """What the cyclic spectrum of one axis needs besides the residual (it depends only
    on the commanded positions and angles, so the many spectra of one diagnosis share
    it): block lengths per direction, the block-mean projection, the wavelength grid,
    the normalisation and the DFT matrices."""

    blocks: tuple[int, ...]
    proj: np.ndarray
    wavelength_mm: np.ndarray
    denom: float
    dft: "_UniformGridDFT"


def _path_step_mm(d: DirectionData) -> float:
    """The median commanded path step [mm] (0 for a single sample)."""
    def make():
        path = np.hypot(np.diff(d.u_cmd_mm), np.diff(d.v_cmd_mm))
        return float(_median(path)) if path.size else 0.0
    return _cached(d, "path_step", make)


def _cyclic_grid(data: list[DirectionData], axis: str, radius_mm: float
                 ) -> _CyclicGrid | None:
    """The :class:`_CyclicGrid` of ``axis`` (None when the wavelength range is empty),
    cached on the first direction's data (immutable) like the design columns."""
    key = ("cyclic_grid", axis, float(radius_mm), tuple(id(d) for d in data[1:]))
    cache = data[0].__dict__.setdefault("_column_cache", {})
    if key in cache:
        return cache[key][0]
    pos_l, proj_l, ks = [], [], []
    ds_mm = []
    for d in data:
        k = max(1, int(np.ceil(d.radial_um.size / SPECTRUM_ROWS)))
        pos = d.u_cmd_mm if axis == "x" else d.v_cmd_mm
        proj = _cos_sin(d)[0 if axis == "x" else 1]
        ks.append(k)
        pos_l.append(_block_mean(pos, k))
        proj_l.append(_block_mean(proj, k))
        ds_mm.append(_path_step_mm(d) * k)
    pos = np.concatenate(pos_l)
    proj = np.concatenate(proj_l)
    lam_min = max(4 * max(ds_mm), 0.5)
    lam_max = radius_mm / 2
    grid = None
    if lam_min < lam_max:
        f = np.arange(1 / lam_max, 1 / lam_min, 1 / (8 * radius_mm))
        lam = 1 / f
        lam.setflags(write=False)
        grid = _CyclicGrid(tuple(ks), proj, lam, float((proj * proj).sum()) / 2,
                           _UniformGridDFT(pos, float(f[0]),
                                           float(f[1] - f[0]) if f.size > 1 else 0.0, f.size))
    cache[key] = (grid, tuple(data[1:]))  # kept alive with it: the ids stay theirs
    return grid


class _UniformGridDFT:
    """``w -> sum_n w_n exp(-2 pi i (f0 + k df) x_n)`` for ``k = 0..nf-1`` (non-uniform
    points ``x``, a uniform frequency grid), as one complex matrix product.

    With ``k = i b + j`` (``b ~ sqrt(nf)``, ``j < b``) the exponential splits into
    ``exp(-2 pi i j df x)`` (``b`` rows, by powers of one step) times
    ``exp(-2 pi i (f0 + i b df) x)`` (``nf / b`` rows, by powers of a ``b``-fold step),
    so the sums are the ``b x nf/b`` entries of one product of those two matrices
    (weights in the second): ``nf n`` multiply-adds in BLAS instead of a loop over the
    frequencies. The phase of every term comes from at most ``2 sqrt(nf)``
    multiplications (a recurrence over all ``nf`` frequencies takes ``nf``). The two
    matrices depend only on ``x`` and the grid, and are built once.
    """

    def __init__(self, x: np.ndarray, f0: float, df: float, nf: int):
        b = max(1, int(np.ceil(np.sqrt(nf))))
        nb = -(-nf // b)
        step = np.exp(-2j * np.pi * df * x)
        e = np.empty((b, x.size), complex)
        e[0] = 1.0
        for j in range(1, b):
            np.multiply(e[j - 1], step, out=e[j])
        step_b = np.exp(-2j * np.pi * (b * df) * x)
        v = np.empty((nb, x.size), complex)
        v[0] = np.exp(-2j * np.pi * f0 * x)
        for i in range(1, nb):
            np.multiply(v[i - 1], step_b, out=v[i])
        self.nf, self.e, self.v = nf, e, v
        self._vw = None  # the weighted second matrix (one buffer for every call)

    def __call__(self, w: np.ndarray) -> np.ndarray:
        """The ``nf`` sums for weights ``w`` (one per point)."""
        if self._vw is None:
            self._vw = np.empty_like(self.v)
        vw = np.multiply(self.v, w, out=self._vw)
        return (self.e @ vw.T).T.ravel()[:self.nf]  # [j, i] -> frequency i b + j

    def at(self, w: np.ndarray, ks: np.ndarray) -> np.ndarray:
        """The sums at the frequency indices ``ks`` only (the same terms; one matrix-vector
        product per row block ``i`` of ``k = i b + j`` instead of the whole product)."""
        ks = np.asarray(ks, dtype=np.intp)
        i, j = np.divmod(ks, self.e.shape[0])
        out = np.empty(ks.size, complex)
        for ii in np.unique(i):
            sel = i == ii
            js = j[sel]
            if js[-1] - js[0] == js.size - 1 and np.all(np.diff(js) == 1):
                rows = self.e[js[0]:js[-1] + 1]  # a run of rows: a view, not a copy
            else:
                rows = self.e[js]
            out[sel] = rows @ (self.v[ii] * w)
        return out


def _dft_uniform_grid(x: np.ndarray, w: np.ndarray, f0: float, df: float, nf: int
                      ) -> np.ndarray:
    """``sum_n w_n exp(-2 pi i (f0 + k df) x_n)`` for ``k = 0..nf-1`` (see
    :class:`_UniformGridDFT`)."""
    return _UniformGridDFT(x, f0, df, nf)(w)


def _vibration_spectrum(d: DirectionData, res: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hann-windowed amplitude spectrum [µm] of the residual against frequency [Hz]."""
    if res.size < 16:
        return np.zeros(0), np.zeros(0)
    t = np.asarray(d.t_s, float)
    dt, irregular = _time_step(d)
    if irregular:
        # the log's own time stamps are irregular (jitter): the FFT needs a uniform grid,
        # so the residual is interpolated onto one with the median step, never assumed
        # to have been sampled on it
        res = np.interp(t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1), t, res)
    n = res.size
    win = _hann(n)
    nfft = _next_fast_len(n)  # zero padding to a fast length
    spec = np.fft.rfft((res - res.mean()) * win, nfft)
    amp = 2 * np.abs(spec) / win.sum()
    freq = np.fft.rfftfreq(nfft, dt)
    return freq, amp


class _Centred:
    """Removes the least-squares [1, cos t, sin t] part of a signal (the LSC, linearised)."""

    def __init__(self, theta: np.ndarray, cos_sin: tuple | None = None):
        self.c, self.s = cos_sin if cos_sin is not None else (np.cos(theta), np.sin(theta))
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


def _unobservable_columns(data: list[DirectionData], both: bool, cfg: dict
                          ) -> dict[str, str]:
    """Columns the evaluated arc cannot separate from the ones before them (name -> why).

    Gram-Schmidt in the design's column order on the unit-scaled columns, taken on their
    Gram matrix (a Cholesky factor of the accepted columns grown one column at a time): a
    column whose part orthogonal to the accepted ones is below ``1e-4`` of its norm is not
    observable (a backlash of an axis that does not reverse in the arc is a constant
    offset of that axis, i.e. a centre offset).
    """
    if len(data) == 1:  # the design's Gram matrix, kept for the fits (the same product)
        names, per_dir = _design_columns(data, both, cfg)
        _, gram, _ = _stacked_gram(data[0], names, per_dir[data[0].direction])
    else:
        names, _, a, _ = _design(data, both, cfg, {})
        gram = a.T @ a
    out: dict[str, str] = {}
    acc: list[int] = []  # accepted columns
    chol = np.zeros((len(names), len(names)))  # lower factor of their unit-scaled Gram
    norms = np.sqrt(np.maximum(np.diag(gram), 0.0))
    for j, nm in enumerate(names):
        if norms[j] == 0:
            out[nm] = "no signature on the evaluated arc"
            continue
        k = len(acc)
        g = gram[acc, j] / (norms[acc] * norms[j]) if k else np.zeros(0)
        z = np.zeros(k)
        for i in range(k):  # forward substitution: the coordinates on the accepted basis
            z[i] = (g[i] - chol[i, :i] @ z[:i]) / chol[i, i]
        rest2 = 1.0 - float(z @ z)
        rest = float(np.sqrt(rest2)) if rest2 > 0 else 0.0
        if rest < 1e-4:
            if nm.startswith("back_") or nm.startswith("lat_"):
                axis = nm[-1] if nm.startswith("back_") else {"x": "y", "y": "x"}[nm[-1]]
                out[nm] = f"no {axis} reversal inside the evaluated arc"
            else:
                out[nm] = "the evaluated arc does not separate it from the other terms"
            continue
        chol[k, :k] = z
        chol[k, k] = rest
        acc.append(j)
    return out


def _next_fast_len(n: int) -> int:
    """Smallest ``2^a 3^b 5^c >= n`` (``scipy.fft.next_fast_len(n, real=True)``)."""
    if n <= 1:
        return 1
    best = 2 * n
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = p35
            while q < n:
                q *= 2
            best = min(best, q)
            if p35 >= n:
                break
            p35 *= 3
        if p5 >= n:
            break
        p5 *= 5
    return best


def _running_median(x: np.ndarray, size: int, at: int | None = None) -> np.ndarray | float:
    """Running median over ``size`` samples, the ends repeated (``scipy.ndimage.
    median_filter(x, size=size, mode="nearest")``, the same element of each window: rank
    ``size // 2``); with ``at``, only the value at that index (one window)."""
    h = size // 2
    if at is not None:
        idx = np.clip(np.arange(at - h, at - h + size), 0, x.size - 1)
        return float(np.partition(x[idx], h)[h])
    xp = np.concatenate([np.full(h, x[0]), x, np.full(size - 1 - h, x[-1])])
    return np.partition(np.lib.stride_tricks.sliding_window_view(xp, size), h, axis=-1)[:, h]


def _background(power: np.ndarray, half: int, at: int | None = None
                ) -> np.ndarray | float:
    """Local noise level of a periodogram: running median over ``2 half + 1`` bins / ln 2
    (the median of an exponential variable is its mean times ln 2); with ``at``, only
    the level at that bin."""
    if power.size == 0:
        return power
    size = int(min(2 * half + 1, max(1, power.size)))
    if at is not None:
        return max(_running_median(power, size, at) / np.log(2.0), 1e-300)
    return np.maximum(_running_median(power, size) / np.log(2.0), 1e-300)


def _periodograms(data: list[DirectionData], res: dict[str, np.ndarray],
                  exclude: dict[str, np.ndarray]) -> list[tuple | None]:
    """Per direction, what :func:`_detect_vibration` computes from the residual alone:
    ``(spec, freq, dt, pad, win2)`` (the Hann-windowed periodogram with 4x zero padding,
    its frequencies [Hz], the median time step [s], the padding factor and the window's
    sum of squares), or None for a run too short to test."""
    out: list[tuple | None] = []
    for d in data:
        r = np.where(exclude.get(d.direction, np.zeros(d.radial_um.size, bool)), 0.0,
                     res[d.direction])
        if r.size < 64:
            out.append(None)
            continue
        t = np.asarray(d.t_s, float)
        dt, irregular = _time_step(d)
        if irregular:
            # irregular time stamps (jitter): onto a uniform grid of the median step, as
            # in _vibration_spectrum (the log's own times, never an assumed period)
            r = np.interp(t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1),
                          t, r)
        n = r.size
        win = _hann(n)
        nfft = _next_fast_len(4 * n)
        spec = np.abs(np.fft.rfft((r - r.mean()) * win, nfft)) ** 2
        freq = np.fft.rfftfreq(nfft, dt)
        out.append((spec, freq, dt, nfft / n, float(win @ win)))
    return out


def _background_peak(power: np.ndarray, band: np.ndarray, half: int,
                     stride: int = 12) -> tuple[int, float]:
    """``(j, ratio[j])`` of ``ratio = where(band, power / _background(power, half), 0)``,
    ``j = argmax(ratio)``, with the running median taken only where it can matter.

    The median of a window is at least the rank ``h - s`` element of the window ``s``
    positions before it (``s`` elements left, ``s`` joined it), so the exact medians at
    every ``stride``-th position give a lower bound of the background, hence an upper
    bound of the ratio, at the positions between; the exact ratio is then computed only
    where that bound reaches the largest exact ratio so far. The result is the same
    element as the full running median's (the same ranks, the same arithmetic).
    """
    n = power.size
    size = int(min(2 * half + 1, max(1, n)))
    h = size // 2
    if h < stride or n < 4 * stride:
        bg = _background(power, half)
        ratio = np.where(band, power / bg, 0.0)
        j = int(np.argmax(ratio))
        return j, float(ratio[j])
    xp = np.concatenate([np.full(h, power[0]), power, np.full(size - 1 - h, power[-1])])
    win = np.lib.stride_tricks.sliding_window_view(xp, size)
    ln2 = np.log(2.0)
    anchors = np.arange(0, n, stride)
    rows = win[anchors]
    med = np.partition(rows, h, axis=-1)[:, h]  # (one rank per call: numpy's several-rank
    lower = np.partition(rows, h - stride + 1, axis=-1)[:, h - stride + 1]  # one is slower)
    exact = np.where(band[anchors], power[anchors] / np.maximum(med / ln2, 1e-300), 0.0)
    best = float(exact.max())
    if not best > 0.0:  # nothing in the band above zero: the plain computation
        bg = _background(power, half)
        ratio = np.where(band, power / bg, 0.0)
        j = int(np.argmax(ratio))
        return j, float(ratio[j])
    low = np.repeat(np.maximum(lower / ln2, 1e-300), stride)[:n]
    with np.errstate(divide="ignore", invalid="ignore"):
        cand = np.nonzero(band & (power / low >= best))[0]
    ratio = power[cand] / np.maximum(np.partition(win[cand], h, axis=-1)[:, h] / ln2, 1e-300)
    k = int(np.argmax(ratio))  # the first of equal maxima, as argmax over all positions
    return int(cand[k]), float(ratio[k])


def _detect_vibration(data: list[DirectionData], res: dict[str, np.ndarray],
                      exclude: dict[str, np.ndarray], f_lo_hz: float, model=None, *,
                      pgrams: list[tuple | None] | None = None
                      ) -> tuple[float | None, float, int]:
    """Strongest fixed-frequency peak of the residual against its local noise level.

    Per direction, the Hann-windowed periodogram (4x zero padding) is divided by its
    running-median background (:func:`_background`); under Gaussian noise of any smooth
    spectrum the ratio is exponential with mean 1, so the largest of ``M`` independent
    bins has the look-elsewhere p-value ``min(1, M exp(-ratio))``. Returns
    ``(frequency_hz, p_value, M)``; the frequency is the padded peak, refined by a
    parabola through the log-power of the three bins around it. ``pgrams``: the
    :func:`_periodograms` of ``res`` when already computed (a second test of the same
    residual against another background).
    """
    best = (None, 1.0, 0)
    m_total = 0
    cands = []
    if pgrams is None:
        pgrams = _periodograms(data, res, exclude)
    for pg in pgrams:
        if pg is None:
            continue
        spec, freq, dt, pad, win2 = pg
        coarse = spec[::int(max(1, round(pad)))]
        fc = freq[::int(max(1, round(pad)))]
        band = (fc >= f_lo_hz) & (fc < 0.45 / dt)
        if band.sum() < 8:
            continue
        if model is not None and model.sigma_um > 0:
            # the AR model's spectrum: E |rfft(x w)|^2 = S(f) sum w^2
            bg = np.maximum(model.spectrum(fc * dt) * win2, 1e-300)
            ratio = np.where(band, coarse / bg, 0.0)
            j = int(np.argmax(ratio))
            ratio_j = float(ratio[j])
        else:
            j, ratio_j = _background_peak(coarse, band, 25)
        m_total += int(band.sum())
        # the padded peak next to the coarse one, then a parabola on log power
        lo = max(0, int((j - 1.5) * round(pad)))
        hi = min(spec.size, int((j + 1.5) * round(pad)) + 1)
        k = lo + int(np.argmax(spec[lo:hi]))
        f = float(freq[k])
        if 0 < k < spec.size - 1:
            y0, y1, y2 = np.log(np.maximum(spec[k - 1:k + 2], 1e-300))
            den = y0 - 2 * y1 + y2
            if den < 0:
                f += float(0.5 * (y0 - y2) / den) * float(freq[1] - freq[0])
        cands.append((ratio_j, f))
    if not cands:
        return best
    ratio, f = max(cands)
    p = min(1.0, m_total * float(np.exp(-ratio)))
    return f, p, m_total


def _ess(design: np.ndarray, y: np.ndarray) -> float:
    """Explained sum of squares of ``y`` by the columns of ``design``.

    It only enters a comparison (:func:`_vibration_alternative`), so it is taken from the
    normal equations on unit-scaled columns (``y'X (X'X)^-1 X'y``) when they are well
    conditioned, and from the least-squares fit otherwise.
    """
    if design.size == 0:
        return 0.0
    g = design.T @ design
    r = design.T @ y
    d = np.sqrt(np.diag(g))
    if np.all(d > 0):
        gs = g / np.outer(d, d)
        w = np.linalg.eigvalsh(gs)
        if w[0] > 1e-8 * w[-1]:
            rs = r / d
            return float(np.linalg.solve(gs, rs) @ rs)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    fit = design @ coef
    return float(fit @ fit)


def _cyclic_alternative(data, target: dict[str, np.ndarray], exclude, radius_mm,
                        stop_above: float = np.inf, prior: dict | None = None) -> float:
    """Sum of squares of ``target`` that cyclic errors (best wavelength of each axis,
    fitted one axis after the other) explain.

    Each trial is a two-column least squares (``proj sin``, ``proj cos`` of the phase at
    the spectrum's peak wavelength) over the rows not excluded, solved by its normal
    equations; its explained sum of squares is ``coef . X'y``.

    The sum only grows from one axis to the next and each step adds the larger of the two
    axes' trials, so once the sum so far plus one trial exceeds ``stop_above`` the
    comparison ``sum > stop_above`` is decided: that partial sum is returned (it is then
    a lower bound, exceeding ``stop_above``) and the spectra that would not change the
    comparison (the other axis's, the next step's) are not computed. Below
    ``stop_above`` the full sum is returned. ``prior``: per axis, the weights and the
    ``|dft|`` of a spectrum of the same grid already computed, which narrows the search
    of each peak (:func:`_spectrum_peak`; the same peak).
    """
    sizes = [d.radial_um.size for d in data]
    cuts = np.cumsum(sizes)[:-1]

    def joined(arrays):  # (one direction: the array itself, never modified)
        return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)
    keep = joined([~exclude.get(d.direction, np.zeros(d.radial_um.size, bool))
                   for d in data]).astype(float)
    pos = {"x": joined([d.u_cmd_mm for d in data]), "y": joined([d.v_cmd_mm for d in data])}
    proj = {"x": joined([_cos_sin(d)[0] for d in data]),
            "y": joined([_cos_sin(d)[1] for d in data])}
    part = joined([target[d.direction] for d in data])
    total = 0.0
    for _ in range(2):
        masked = part * keep
        masked_d = dict(zip([d.direction for d in data], np.split(masked, cuts)))
        best = (0.0, None)
        for axis in ("x", "y"):
            grid = _cyclic_grid(data, axis, radius_mm)
            if grid is None:
                continue
            j0 = _spectrum_peak(grid, _cyclic_weights(data, masked_d, grid),
                                (prior or {}).get(axis))
            lam0 = float(grid.wavelength_mm[j0])
            ph = 2 * np.pi * pos[axis] / lam0
            xs, xc = proj[axis] * np.sin(ph), proj[axis] * np.cos(ph)
            ks, kc = xs * keep, xc * keep
            gram = np.array([[ks @ ks, ks @ kc], [ks @ kc, kc @ kc]])
            rhs = np.array([ks @ masked, kc @ masked])
            coef, *_ = np.linalg.lstsq(gram, rhs, rcond=None)
            ess = float(coef @ rhs)
            if total + ess > stop_above:
                return total + ess  # decided: the full sum is at least this
            if ess > best[0]:
                best = (ess, (xs, xc, coef))
        if best[1] is None:
            break
        total += best[0]
        xs, xc, coef = best[1]
        part = part - (xs * coef[0] + xc * coef[1])
    return total


def _vibration_matrix(d: DirectionData, f_hz: float) -> np.ndarray:
    """The six vibration columns of ``d`` at ``f_hz`` side by side (the columns the fit
    takes if the vibration joins the model, cached with them)."""
    cache = d.__dict__.setdefault("_column_cache", {})
    vkey = ("vib", float(f_hz))
    vc = cache.get(vkey)
    if vc is None:
        vc = cache[vkey] = _vibration_columns(d, float(f_hz), *_cos_sin(d))
    return _cached(d, ("vib_matrix", float(f_hz)), lambda: np.column_stack(list(vc.values())))


def _vibration_alternative(data, part, exclude, f_lo_hz, f_hz: float | None = None
                           ) -> tuple[float, float | None]:
    """Best fixed-frequency (vibration) explanation (ESS, frequency) of ``part``."""
    f = f_hz if f_hz is not None else _detect_vibration(data, part, exclude, f_lo_hz)[0]
    if f is None:
        return 0.0, None
    ess = 0.0
    for d in data:
        keep = ~exclude.get(d.direction, np.zeros(d.radial_um.size, bool))
        x, y = _vibration_matrix(d, f), part[d.direction]
        if not keep.all():
            x, y = x[keep], y[keep]
        ess += _ess(x, y)
    return ess, f


#: one feed: the periodic residual is this kind when its model explains this many
#: times more than the other; in between it is "cyclic or vibration"
PERIODIC_DECISION_RATIO = 1.25
AMBIGUOUS = "cyclic or vibration (a second feed decides)"


def _family(both: bool, observable: dict[str, bool], drop: dict[str, str],
            dirs: list[str]) -> list[str]:
    """The sources tested in one analysis (the Holm family); spikes are listed too."""
    fam = ["center_offset_um.x", "center_offset_um.y"]
    fam += [f"radius_change_um.{d}" for d in dirs]
    fam += [f"backlash_um.{a}" for a in ("x", "y") if f"back_{a}" not in drop]
    fam += ["reversal_spike_um.x", "reversal_spike_um.y"]
    if both:
        fam.append("servo_mismatch_ms")
        if observable["squareness"] and "square" not in drop:
            fam.append("squareness_urad")
        if observable["lateral_play"]:
            fam += [f"lateral_play_um.{a}" for a in ("x", "y") if f"lat_{a}" not in drop]
    elif "sin2" not in drop:
        fam.append("sin2theta_um")
    if observable["scale_mismatch"] and "scale" not in drop:
        fam.append("scale_mismatch_ppm")
    fam += ["cyclic_error_um.x", "cyclic_error_um.y", "vibration"]
    return fam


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
    from dbbkit.dbb import noise as noisemod
    from dbbkit.dbb import uncertainty as unc

    if not data:
        raise AnalysisError("no direction to diagnose")
    both = len(data) == 2
    dirs = [d.direction for d in data]
    fb = feedback if feedback in ("encoder", "linear_scale", "ballbar") else "encoder"
    col = {"encoder": 0, "linear_scale": 1, "ballbar": 2}[fb]
    observable = {k: v[col] for k, v in OBSERVABLE.items()}
    # fit on block means (<= MAX_FIT_ROWS per direction); evaluate at full rate at the end
    full = {d.direction: d for d in data}
    kfac = {d.direction: max(1, int(np.ceil(d.radial_um.size / MAX_FIT_ROWS))) for d in data}
    data = [_decimated(d, MAX_FIT_ROWS) for d in data]
    exclude: dict[str, np.ndarray] = {d.direction: np.zeros(d.radial_um.size, bool)
                                      for d in data}
    cyclic: dict[str, float] = {}
    cfg: dict = {"cyclic": cyclic, "trans": {}, "vib": None, "drop": {}}
    cfg["drop"] = _unobservable_columns(data, both, cfg)
    family = _family(both, observable, cfg["drop"], dirs)
    alpha_m = unc.ALPHA / len(family)  # the first Holm step (fixed-threshold tests)
    feed = float(np.mean([d.feed_mm_min for d in data]))
    v_mm_s = feed / 60.0
    omega = v_mm_s / radius_mm
    f_rot = omega / (2 * np.pi)
    f_lo = max(1.0, 10 * f_rot)
    # the refits of one diagnosis repeat the same problem now and then (a transition of
    # (0, 0) is the ideal step; a spike mask or a vibration decision that changes
    # nothing): the same inputs give the same fit, so each one is solved once
    fits: dict[tuple, tuple] = {}
    residual_of: dict[int, dict[str, np.ndarray]] = {}

    def fit() -> tuple[list[str], np.ndarray, dict[str, dict]]:
        key = _fit_key(cfg, exclude, dirs)
        hit = fits.get(key)
        if hit is None:
            hit = fits[key] = _fit(data, both, cfg, exclude)
        return hit

    names, coef, cols = fit()

    def residuals() -> dict[str, np.ndarray]:
        hit = residual_of.get(id(coef))  # the fits are kept in ``fits``: ids stay theirs
        if hit is None:
            hit = residual_of[id(coef)] = {
                d.direction: d.radial_um - _evaluate(names, coef, cols[d.direction])
                for d in data}
        return dict(hit)

    # reversal transitions: the residual of the current coefficients on *ideal* steps is
    # explained by a transition; refit and repeat (the ideal-step fit underestimates b)
    ideal_cfg = {**cfg, "trans": {}}
    res = residuals()
    sigma0 = _robust_sigma(np.concatenate(list(res.values())))
    for _ in range(2):
        c0 = dict(zip(names, coef))
        ideal = {d.direction: _columns(d, both, ideal_cfg) for d in data}
        res = {d.direction: d.radial_um - _evaluate(names, coef, ideal[d.direction])
               for d in data}
        # a transition is only defined for a step well above the noise
        cfg["trans"] = {axis: (_step_transition(data, res, axis, float(c0[f"back_{axis}"]))
                               if abs(c0.get(f"back_{axis}", 0.0)) > 3.0 * sigma0
                               else (0.0, 0.0))
                        for axis in ("x", "y")}
        names, coef, cols = fit()
        if all(v == (0.0, 0.0) for v in cfg["trans"].values()):
            break
    # vibration first (a vibration must not read as reversal spikes or cyclic error):
    # a fixed-frequency peak above the residual's local noise level joins the model
    res = residuals()
    # the noise level for the test comes from an AR model of the residual *without* the
    # candidate peak (a strong sinusoid would otherwise be modelled as an AR resonance):
    # candidate from the running-median background, then the test against the AR
    # spectrum of the residual with the candidate's fixed-frequency terms removed
    pgrams = _periodograms(data, res, exclude)  # both detections below use the same
    f_cand, p_cand, _ = _detect_vibration(data, res, exclude, f_lo, pgrams=pgrams)
    clean = res
    if f_cand is not None and p_cand < unc.ALPHA:  # a candidate worth removing
        clean = {}
        for d in data:
            x = _vibration_matrix(d, f_cand)
            b, *_ = np.linalg.lstsq(x, res[d.direction], rcond=None)
            clean[d.direction] = res[d.direction] - x @ b
    nm_pre = noisemod.fit_ar([(clean[d.direction], ~exclude[d.direction]) for d in data],
                             max_order=4, innovations=False)
    f_vib, p_vib_detect, m_vib = _detect_vibration(data, res, exclude, f_lo, nm_pre,
                                                   pgrams=pgrams)
    periodic_kind = None
    if f_vib is not None and p_vib_detect < alpha_m:
        # which explains the residual better: this frequency, or fixed wavelengths?
        ess_v, _ = _vibration_alternative(data, res, exclude, f_lo, f_vib)
        # only compared with ess_v below: past this bound the comparisons are decided
        ess_c = _cyclic_alternative(data, res, exclude, radius_mm,
                                    stop_above=PERIODIC_DECISION_RATIO * ess_v)
        if ess_c > PERIODIC_DECISION_RATIO * ess_v:
            # a fixed wavelength explains it better: cyclic error, and the model stays
            # without the vibration terms (the fit is the one above)
            p_vib_detect = 1.0
        else:
            cfg["vib"] = f_vib
            names, coef, cols = fit()
            periodic_kind = ("vibration" if ess_v > PERIODIC_DECISION_RATIO * ess_c
                             else AMBIGUOUS)
    # reversal spikes: fit, find spikes, refit without them. The test is on the
    # smoothed residual against its own (robust) spread and correlation time: a spike
    # is significant when its height exceeds what the largest of the independent
    # windows searched reaches by chance at the level ALPHA / m
    spikes: list[Spike] = []
    spike_thr = 0.0
    spike_stats = {"sigma_um": 0.0, "windows": 0.0}
    for _ in range(2):
        res = residuals()
        segs = [(res[d.direction], ~exclude[d.direction]) for d in data]
        nm0 = noisemod.fit_ar(segs, max_order=4, innovations=False)
        sm = {d.direction: _smoothed(d, res[d.direction]) for d in data}
        sigma_sm = _robust_sigma(np.concatenate([v[0] for v in sm.values()]))
        n_windows = 0.0
        for d in data:
            _, w, _, span = sm[d.direction]
            m_eff = max(1.0, span / max(1.0, nm0.correlation_time + w - 1))
            n_windows += m_eff * len(_reversals(d))
        n_windows = max(n_windows, 1.0)
        spike_thr = sigma_sm * unc.normal_isf(alpha_m / (2.0 * n_windows))
        spike_stats = {"sigma_um": sigma_sm, "windows": n_windows}
        spikes = []
        for d in data:
            smd, w, dps, span = sm[d.direction]
            sp, mask = _spikes(d, smd, w, dps, span, spike_thr, sigma_sm)
            spikes.extend(sp)
            exclude[d.direction] = mask
        names, coef, cols = fit()
    res = residuals()
    # cyclic error: spectra of the residual against axis position; a peak is detected
    # when it stands out of the spectrum's local level (look-elsewhere over the grid)
    cyc_spec: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    cyc_p: dict[str, float] = {"x": 1.0, "y": 1.0}
    cyc_m: dict[str, int] = {"x": 1, "y": 1}
    cyc_lambda: dict[str, float | None] = {"x": None, "y": None}
    cyc_peak: dict[str, float | None] = {"x": None, "y": None}
    prior_spec: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # last full spectrum per axis
    for _ in range(2):  # greedy: the most significant axis first, then refit and look again
        res_noexcl = {d: np.where(exclude[d], 0.0, r) for d, r in res.items()}
        best_axis, best_amp = None, 0.0
        for axis in ("x", "y"):
            if axis in cyclic:
                continue
            grid = _cyclic_grid(data, axis, radius_mm)
            if grid is None:
                lam, amp = np.zeros(0), np.zeros(0)
            else:
                w = _cyclic_weights(data, res_noexcl, grid)
                spec_abs = np.abs(grid.dft(w))
                lam, amp = grid.wavelength_mm, spec_abs / grid.denom
                prior_spec[axis] = (w, spec_abs)
            cyc_spec[axis] = (lam, amp)
            if not amp.size:
                continue
            power = amp * amp
            j = int(np.argmax(power))
            # the peak against the spectrum's level over a window wider than the
            # peak's own leakage (which spreads over tens of grid steps)
            ratio_j = float(power[j] / _background(power, 100, at=j))
            cyc_m[axis] = max(1, amp.size // 4)
            cyc_p[axis] = min(1.0, cyc_m[axis] * float(np.exp(-ratio_j)))
            cyc_peak[axis] = float(amp[j])
            cyc_lambda[axis] = float(lam[j])
            if cyc_p[axis] < alpha_m and cyc_peak[axis] > best_amp:
                best_axis, best_amp = axis, cyc_peak[axis]
        if best_axis is None:
            break
        cyclic[best_axis] = _refine_wavelength(data, both, cfg, exclude, best_axis,
                                               cyc_lambda[best_axis], radius_mm)
        cyc_lambda[best_axis] = cyclic[best_axis]
        names, coef, cols = fit()
        res = residuals()
    if len(cyclic) == 2:  # re-refine each wavelength with the other axis's terms present
        for axis in ("x", "y"):
            cyclic[axis] = _refine_wavelength(data, both, cfg, exclude, axis, cyclic[axis],
                                              radius_mm)
            cyc_lambda[axis] = cyclic[axis]
        names, coef, cols = fit()
        res = residuals()
    if cyclic and cfg["vib"] is None:
        # a cyclic error that a fixed frequency explains as well is ambiguous on one feed
        cyc_names = {n for n in names if n.startswith("cyc_")}
        target = {d.direction: res[d.direction] + _evaluate(names, coef, cols[d.direction],
                                                             cyc_names) for d in data}
        ess_v, _ = _vibration_alternative(data, target, exclude, f_lo)
        ess_c = _cyclic_alternative(data, target, exclude, radius_mm,
                                    stop_above=PERIODIC_DECISION_RATIO * ess_v,
                                    prior=prior_spec)
        periodic_kind = "cyclic" if ess_c > PERIODIC_DECISION_RATIO * ess_v else AMBIGUOUS
    c = dict(zip(names, coef))
    # ---- noise model and the covariance of the coefficients ----------------------------
    segs = [(res[d.direction], ~exclude[d.direction]) for d in data]
    nmodel = noisemod.fit_ar(segs)
    # two noise origins: in the radius (a ballbar's sensor) or in the axes (servo noise,
    # seen modulated by cos t and sin t); every figure takes the larger variance
    covs = _coefficient_covariance(data, names, cols, exclude, nmodel)
    # the residual is shorter than the noise by the fitted terms: the usual degrees-of-
    # freedom correction on the effective number of samples
    n_eff = nmodel.effective_samples(nmodel.n)
    covs = [cv * (n_eff / max(n_eff - len(names), 0.25 * n_eff)) for cv in covs]
    idx = {n: i for i, n in enumerate(names)}

    def var(g: np.ndarray) -> float:
        return max(max(float(g @ cv @ g) for cv in covs), 0.0)

    def lin(weights: dict[str, float]) -> tuple[float, float]:
        """Value and standard deviation of sum w_k c_k."""
        g = np.zeros(len(names))
        for k, w in weights.items():
            if k in idx:
                g[idx[k]] += w
        val = float(g @ coef)
        return val, float(np.sqrt(var(g)))

    def quad_p(members: list[str], m_search: int) -> float:
        """Look-elsewhere-corrected chi-square p-value of a group of coefficients."""
        ii = [idx[k] for k in members if k in idx]
        if not ii:
            return 1.0
        b = coef[ii]
        q = min(float(b @ np.linalg.pinv(cv[np.ix_(ii, ii)]) @ b) for cv in covs)
        return float(min(1.0, m_search * unc.chi2_sf(len(ii), q)))

    to_ratio = 1.0 / (1000.0 * radius_mm)  # µm coefficient -> fraction of R
    est: dict[str, tuple[float | None, float | None]] = {}  # source -> (value, sd)
    pvals: dict[str, float] = {}

    def put(key: str, weights: dict[str, float], *, test: bool = True) -> None:
        if not any(k in idx for k in weights):
            est[key] = (None, None)
            return
        v, sd = lin(weights)
        est[key] = (v, sd)
        if test and key in family:
            pvals[key] = unc.two_sided_p(v, sd)

    put("center_offset_um.x", {f"ox_{d}": 1.0 / len(dirs) for d in dirs})
    put("center_offset_um.y", {f"oy_{d}": 1.0 / len(dirs) for d in dirs})
    for d in dirs:
        put(f"radius_change_um.{d}", {f"r0_{d}": 1.0})
    for a in ("x", "y"):
        put(f"backlash_um.{a}", {f"back_{a}": 1.0})
    put("scale_mismatch_ppm", {"scale": 2.0 * to_ratio * 1e6})
    put("cos2theta_um", {"scale": 1.0}, test=False)
    if both:
        put("squareness_urad", {"square": 2.0 * to_ratio * 1e6})
        for a in ("x", "y"):
            put(f"lateral_play_um.{a}", {f"lat_{a}": 1.0})
        # servo: tau = asin(2 c / R) / Omega, first-order propagation
        v, sd = lin({"servo": 1.0})
        if "servo" in idx:
            arg = float(np.clip(2.0 * v * to_ratio, -0.999999, 0.999999))
            dtau = 2.0 * to_ratio / np.sqrt(1.0 - arg * arg) / omega * 1e3
            est["servo_mismatch_ms"] = (float(np.arcsin(arg) / omega * 1e3), abs(dtau) * sd)
            pvals["servo_mismatch_ms"] = unc.two_sided_p(v, sd)
        else:
            est["servo_mismatch_ms"] = (None, None)
    else:
        put("sin2theta_um", {"sin2": 1.0})
    for a in ("x", "y"):
        key = f"cyclic_error_um.{a}"
        if a in cyclic:
            cs, cc = c[f"cyc_{a}_s"], c[f"cyc_{a}_c"]
            amp = float(np.hypot(cs, cc))
            g = np.zeros(len(names))
            g[idx[f"cyc_{a}_s"]], g[idx[f"cyc_{a}_c"]] = cs / amp, cc / amp
            est[key] = (amp, float(np.sqrt(var(g))))
            pvals[key] = quad_p([f"cyc_{a}_s", f"cyc_{a}_c"], cyc_m[a])
        else:
            est[key] = (cyc_peak[a], None)
            pvals[key] = cyc_p[a]
    # vibration: amplitude = sqrt(2) rms of the fitted vibration term (the amplitude of
    # a radial sinusoid), first-order propagation; frequency interval from the
    # Cramer-Rao bound of a sinusoid's frequency in noise of the local spectral level
    vib = {"frequency_hz": None, "amplitude_um": None, "significant": False}
    vib_unc = {"frequency_hz": None, "amplitude_um": None}
    if cfg["vib"] is not None:
        vn = [n for n in names if n.startswith("vib_")]
        terms, grads, n_tot = [], np.zeros(len(names)), 0
        sq = 0.0
        per_dir = {}
        for d in data:
            keep = ~exclude[d.direction]
            own = [n for n in vn if n.startswith(f"vib_{d.direction}_")]
            vmat = np.column_stack([cols[d.direction][n][keep] for n in own])
            b = np.array([c[n] for n in own])
            term = vmat @ b
            sq += float(term @ term)
            n_tot += term.size
            gi = 2.0 * (vmat.T @ term)
            for n_, gv in zip(own, gi):
                grads[idx[n_]] += gv
            per_dir[d.direction] = float(np.sqrt(2.0 * np.mean(term ** 2))) if term.size else 0.
            terms.append(term)
        amp = float(np.sqrt(2.0 * sq / max(n_tot, 1)))
        g = grads * (1.0 / max(n_tot, 1)) / max(amp, 1e-12)  # d amp / d b
        sd_amp = float(np.sqrt(var(g)))
        dt = float(_median(np.diff(data[0].t_s)))
        s_loc = float(nmodel.spectrum(np.array([cfg["vib"] * dt]))[0])
        # Cramer-Rao (var omega = 12 / (SNR N^3), SNR = A^2 / (2 S)) per run, combined over
        # the runs, in quadrature with the peak interpolation's resolution (a tenth of
        # the 4x zero-padded bin of the shortest run)
        n_run = min(d.radial_um.size for d in data)
        crlb = (float(np.sqrt(24.0 * s_loc / max(amp * amp, 1e-300) / n_run ** 3
                              / len(data))) / (2 * np.pi * dt)) if amp > 0 else np.inf
        res_hz = 0.1 / (4.0 * n_run * dt)
        sd_f = float(np.hypot(crlb, res_hz)) if np.isfinite(crlb) else None
        p_v = quad_p(vn, max(m_vib, 1))
        pvals["vibration"] = p_v
        best_dir = max(per_dir, key=per_dir.get)
        vib = {"frequency_hz": float(cfg["vib"]), "amplitude_um": amp, "significant": False,
               "direction": best_dir, "amplitude_by_direction_um": per_dir,
               "kind": periodic_kind}
        vib_unc = {"frequency_hz": {"ci95": unc.interval(cfg["vib"], sd_f)},
                   "amplitude_um": {"ci95": [max(0.0, amp - unc.Z95 * sd_amp),
                                             amp + unc.Z95 * sd_amp]}}
    else:
        pvals["vibration"] = min(1.0, p_vib_detect)
    # spikes: the largest measured reversal spike per axis (signed)
    spike_um: dict[str, float | None] = {}
    spike_sig: dict[str, bool] = {}
    for axis in ("x", "y"):
        sp = [s for s in spikes if s.axis == axis]
        spike_um[axis] = (float(max(sp, key=lambda s: abs(s.height_um)).height_um)
                          if sp else None)
        spike_sig[axis] = any(s.significant for s in sp)
    # ---- Holm over the family (spikes at ALPHA / m, the first step) ---------------------
    sig = unc.holm({k: v for k, v in pvals.items() if k in family}, m=len(family))
    sig.update({f"reversal_spike_um.{a}": spike_sig[a] for a in ("x", "y")})
    vib["significant"] = bool(sig.get("vibration", False))
    cyc_sig = {a: bool(sig.get(f"cyclic_error_um.{a}", False)) for a in ("x", "y")}
    # ---- the full-rate model, residual and spike mask ---------------------------------
    cols = {d: _columns(full[d], both, cfg) for d in dirs}
    model = {d: _evaluate(names, coef, cols[d]) for d in dirs}
    res = {d: full[d].radial_um - model[d] for d in dirs}
    exclude = {d: (np.repeat(exclude[d], kfac[d])[:full[d].radial_um.size] if kfac[d] > 1
                   else exclude[d]) for d in dirs}
    data = [full[d] for d in dirs]
    noise_full = nmodel if all(k == 1 for k in kfac.values()) else noisemod.fit_ar(
        [(res[d], ~exclude[d]) for d in dirs])
    # for the plots only: computed when first read (an analysis' numbers never read them)
    vib_spec = _LazyPerDirection(dirs, functools.partial(_vibration_spectrum_of, full, res))
    smooth_names = {n for n in names if not n.startswith(("back_", "lat_"))}
    smooth = _LazyPerDirection(dirs, functools.partial(_smooth_model_of, names, coef, cols,
                                                       smooth_names))
    contributions = _contributions(data, names, coef, cols, res, exclude, both, cyclic)
    sigma = _robust_sigma(np.concatenate([res[d] for d in dirs]))
    # ---- values, nulls for what cannot be observed, and the uncertainty block ----------
    why: dict[str, str] = {}
    feedback_why = {"scale_mismatch": f"{fb} feedback cannot see the scale of the axes",
                    "squareness": f"{fb} feedback cannot see the squareness of the axes",
                    "lateral_play": f"{fb} feedback cannot see lateral play"}
    for src, text in feedback_why.items():
        if not observable[src]:
            why[src] = text
    for nm_, text in cfg["drop"].items():
        key = {"back_x": "backlash_x", "back_y": "backlash_y", "lat_x": "lateral_play_x",
               "lat_y": "lateral_play_y", "scale": "scale_mismatch", "square": "squareness",
               "servo": "servo_mismatch", "sin2": "squareness_or_servo_mismatch"}.get(nm_, nm_)
        why.setdefault(key, text)

    def value(key: str) -> float | None:
        v = est.get(key, (None, None))[0]
        return None if v is None else float(v)

    def hidden(src: str) -> bool:
        return src in why

    def entry(key: str, src: str, *, tested: bool = True) -> dict | None:
        if hidden(src) or est.get(key, (None, None))[0] is None:
            return None
        v, sd = est[key]
        e: dict[str, Any] = {"ci95": unc.interval(v, sd) if sd is not None else None}
        if tested:
            e["significant"] = bool(sig.get(key, False))
            if key in pvals:
                e["p_value"] = float(pvals[key])
        return e

    scale_v = None if hidden("scale_mismatch") else value("scale_mismatch_ppm")
    if both:
        squareness = None if hidden("squareness") else value("squareness_urad")
        servo_ms = None if hidden("servo_mismatch") else value("servo_mismatch_ms")
        sin2 = None
        lat = {a: (None if hidden("lateral_play") or hidden(f"lateral_play_{a}")
                   else value(f"lateral_play_um.{a}")) for a in ("x", "y")}
    else:
        squareness = servo_ms = None
        sin2 = None if hidden("squareness_or_servo_mismatch") else value("sin2theta_um")
        lat = {"x": None, "y": None}
    backlash = {a: None if hidden(f"backlash_{a}") else value(f"backlash_um.{a}")
                for a in ("x", "y")}
    cyc_amp = {a: value(f"cyclic_error_um.{a}") for a in ("x", "y")}
    spike_ci = {}
    for a in ("x", "y"):
        h = spike_um[a]
        spike_ci[a] = None if h is None else {
            "ci95": unc.interval(h, spike_stats["sigma_um"]), "significant": spike_sig[a]}
    uncertainty = {
        "backlash_um": {a: entry(f"backlash_um.{a}", f"backlash_{a}") for a in ("x", "y")},
        "reversal_spike_um": spike_ci,
        "servo_mismatch_ms": entry("servo_mismatch_ms", "servo_mismatch") if both else None,
        "squareness_urad": entry("squareness_urad", "squareness") if both else None,
        "scale_mismatch_ppm": entry("scale_mismatch_ppm", "scale_mismatch"),
        "center_offset_um": {a: entry(f"center_offset_um.{a}", "center_offset")
                             for a in ("x", "y")},
        "cyclic_error_um": {a: ({"ci95": (unc.interval(*est[f"cyclic_error_um.{a}"])
                                          if a in cyclic else None),
                                 "significant": cyc_sig[a],
                                 "p_value": float(pvals[f"cyclic_error_um.{a}"])}
                                if cyc_amp[a] is not None else None) for a in ("x", "y")},
        "lateral_play_um": ({a: entry(f"lateral_play_um.{a}", f"lateral_play_{a}")
                             if not hidden("lateral_play") else None for a in ("x", "y")}
                            if both else {"x": None, "y": None}),
        "radius_change_um": {d: entry(f"radius_change_um.{d}", "radius_change") for d in dirs},
        "sin2theta_um": None if both else entry("sin2theta_um",
                                                "squareness_or_servo_mismatch"),
        "vibration": ({"frequency_hz": vib_unc["frequency_hz"],
                       "amplitude_um": {**(vib_unc["amplitude_um"] or {}),
                                        "significant": vib["significant"],
                                        "p_value": float(pvals["vibration"])}}
                      if cfg["vib"] is not None else
                      {"frequency_hz": None, "amplitude_um": None,
                       "significant": False, "p_value": float(pvals["vibration"])}),
    }
    noise_json = {
        "model": f"AR({nmodel.order})",
        "ar_coefficients": [float(x) for x in nmodel.phi],
        "sigma_um": nmodel.sigma_um,
        "innovation_sigma_um": nmodel.innovation_sigma_um,
        "correlation_time_samples": nmodel.correlation_time,
        "samples": int(nmodel.n),
        "effective_samples": nmodel.effective_samples(nmodel.n),
        "fit_rows_per_sample": {d: kfac[d] for d in dirs},
        "family": family,
        "family_alpha": unc.ALPHA,
        "method": "model-based 95 % intervals with the AR noise covariance "
                  "(GLS sandwich); Holm-Bonferroni over the family at 5 %",
    }
    out = {
        "backlash_um": backlash,
        "reversal_spike_um": spike_um,
        "servo_mismatch_ms": servo_ms,
        "squareness_urad": squareness,
        "scale_mismatch_ppm": scale_v,
        "center_offset_um": {"x": value("center_offset_um.x"),
                             "y": value("center_offset_um.y")},
        "cyclic_error_um": cyc_amp,
        "contributions": contributions,
        "observable": observable,
        "uncertainty": uncertainty,
        "not_observable": why,
        # extras
        "axes": {"x": axes[0], "y": axes[1] if len(axes) > 1 else None},
        "radius_change_um": {d: value(f"radius_change_um.{d}") for d in dirs},
        "center_offset_by_direction_um": {d: {"x": float(c[f"ox_{d}"]),
                                              "y": float(c[f"oy_{d}"])} for d in dirs},
        "sin2theta_um": sin2,
        "cos2theta_um": value("cos2theta_um"),
        "lateral_play_um": lat,
        "reversal_spikes": [{"axis": s.axis, "direction": s.direction,
                             "angle_deg": s.angle_deg, "quadrant": s.quadrant,
                             "height_um": s.height_um, "width_deg": s.width_deg,
                             "significant": s.significant} for s in spikes],
        "reversal_spike_threshold_um": float(spike_thr),
        "reversal_spike_test": {"smoothed_sigma_um": float(spike_stats["sigma_um"]),
                                "independent_windows": float(spike_stats["windows"]),
                                "level": alpha_m},
        "cyclic_wavelength_mm": cyc_lambda,
        "cyclic_significant": cyc_sig,
        "periodic_residual": periodic_kind,
        "lead_mm": lead_mm,
        "vibration": vib,
        "reversal_transition_deg": {axis: {"delay": float(np.degrees(cfg["trans"][axis][0])),
                                           "width": float(np.degrees(cfg["trans"][axis][1]))}
                                    for axis in ("x", "y")},
        "residual_rms_um": float(np.sqrt(np.mean(np.concatenate(
            [res[d][~exclude[d]] for d in dirs]) ** 2))),
        "noise_sigma_um": sigma,
        "noise": noise_json,
        "feedback": fb if feedback else None,
        "notes": _notes(both, fb, feedback) + [f"{k.replace('_', ' ')}: not observable "
                                               f"({v})" for k, v in why.items()],
    }
    return Diagnosis(json=out, model_um=model, smooth_model_um=smooth, residual_um=res,
                     spikes=spikes, cyclic_spectrum=cyc_spec, vibration_spectrum=vib_spec,
                     noise=noise_full, exclude=exclude)


class _LazyPerDirection(Mapping):
    """A read-only mapping direction -> value whose values are computed when first read
    (``make(direction)``); it pickles, compares and copies as the plain dict it stands for."""

    def __init__(self, keys, make):
        self._keys = list(keys)
        self._make = make
        self._done: dict = {}

    def __getitem__(self, key):
        if key not in self._done:
            if key not in self._keys:
                raise KeyError(key)
            self._done[key] = self._make(key)
        return self._done[key]

    def __iter__(self):
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)

    def __reduce__(self):
        return dict, (dict(self.items()),)

    def __repr__(self) -> str:
        return repr(dict(self.items()))


def _vibration_spectrum_of(full: dict, res: dict, direction: str):
    return _vibration_spectrum(full[direction], res[direction])


def _smooth_model_of(names, coef, cols, smooth_names, direction: str) -> np.ndarray:
    return _evaluate(names, coef, cols[direction], smooth_names)


def _coefficient_covariance(data, names, cols, exclude, nmodel) -> tuple[np.ndarray, ...]:
    """Covariance of the least-squares coefficients under the AR noise model.

    ``(X'X)^-1 X' Sigma X (X'X)^-1`` (:mod:`dbbkit.dbb.noise`), rows excluded from the
    fit carrying no weight; on scaled columns (the rms of each column over all rows,
    the excluded ones as zeros), then unscaled. ``X'X`` comes from the fit's Gram
    matrices; the noise model filters only the rows of :func:`_covariance_basis`.
    """
    gram = None
    for d in data:
        x, g, _ = _stacked_gram(d, names, cols[d.direction])
        ex = exclude[d.direction]
        if ex.any():
            xe = x[ex]
            g = g - xe.T @ xe
        gram = g if gram is None else gram + g
    n_rows = sum(d.radial_um.size for d in data)
    scale = np.sqrt(np.maximum(np.diag(gram), 0.0) / n_rows)
    scale[scale == 0] = 1.0
    inv = np.linalg.pinv(gram / np.outer(scale, scale))
    unscale = np.outer(scale, scale)
    basis = [_covariance_basis(d, names, cols[d.direction], ~exclude[d.direction], scale)
             for d in data]
    meat_r, meat_a = nmodel.coefficient_covariances(basis=basis)
    return inv @ meat_r @ inv / unscale, inv @ meat_a @ inv / unscale


#: the harmonic columns of the design (module docstring table) as functions of the angle
#: (``c2 = cos 2t``, ``s2 = sin 2t``; ``servo`` is ``s2`` times the direction's sign)
_HARMONIC = {"r0": "1", "ox": "c", "oy": "s", "scale": "c2", "square": "s2", "sin2": "s2",
             "servo": "s2"}
#: a harmonic times 1, cos t, sin t as a combination of the rows 1, c, s, c2, s2,
#: c2 cos t, c2 sin t (``c cos t = (1 + c2) / 2``, ``s2 cos t = s + c2 sin t`` ...)
_HARMONIC_PRODUCTS = {
    "1": ({"1": 1.0}, {"c": 1.0}, {"s": 1.0}),
    "c": ({"c": 1.0}, {"1": 0.5, "c2": 0.5}, {"s2": 0.5}),
    "s": ({"s": 1.0}, {"s2": 0.5}, {"1": 0.5, "c2": -0.5}),
    "c2": ({"c2": 1.0}, {"c2c": 1.0}, {"c2s": 1.0}),
    "s2": ({"s2": 1.0}, {"s": 1.0, "c2s": 1.0}, {"c": 1.0, "c2c": -1.0}),
}
#: (column, projection) pairs equal to another column's projection: ``lat_y cos t =
#: back_x sin t`` (both ``-sx cos t sin t / 2``), ``lat_x sin t = back_y cos t``
_SAME_PRODUCT = {("lat_y", 1): ("back_x", 2), ("lat_x", 2): ("back_y", 1)}


def _covariance_basis(d: DirectionData, names: list[str], cols: dict[str, np.ndarray],
                      keep: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows of :meth:`~dbbkit.dbb.noise.NoiseModel.coefficient_covariances`'s
    ``basis`` for one direction: ``[X, X cos t, X sin t]' = mix B`` with ``X`` the
    design of ``d`` on columns scaled by ``1 / scale`` and the excluded rows zero.

    The products of the harmonic columns (``1, cos t, sin t, cos 2t, sin 2t``) with
    ``cos t`` and ``sin t`` are harmonics up to the third: their 15 rows are
    combinations of 7 (``_HARMONIC_PRODUCTS``); a column that is zero in this direction
    (the other direction's radius and centre) needs none; the others take their own
    three rows (``_SAME_PRODUCT`` shares one). ``B`` is time reversed (the backward
    filter runs along its rows).
    """
    k = len(names)
    specs: list[tuple] = []  # what each row of B is
    index: dict = {}

    def row(spec) -> int:
        if spec not in index:
            if spec in (("h", "c2c"), ("h", "c2s")):
                row(("h", "c2"))  # (made from that row)
            index[spec] = len(specs)
            specs.append(spec)
        return index[spec]

    entries: list[tuple[int, int, float]] = []  # (design row, basis row, weight)
    for j, nm in enumerate(names):
        col = cols.get(nm)
        if col is None:
            continue  # zero in this direction
        base = nm.rsplit("_", 1)[0] if nm.endswith(("_ccw", "_cw")) else nm
        fn = _HARMONIC.get(base)
        if fn is not None:
            sign = d.sign if base == "servo" else 1.0
            for m in range(3):
                for f, wgt in _HARMONIC_PRODUCTS[fn][m].items():
                    entries.append((m * k + j, row(("h", f)), sign * wgt / scale[j]))
            continue
        for m in range(3):
            other = _SAME_PRODUCT.get((nm, m))
            if other is not None and other[0] in cols:
                spec = ("col", other[0], other[1])
            else:
                spec = ("col", nm, m)
            entries.append((m * k + j, row(spec), 1.0 / scale[j]))
    # the rows, time reversed, written in place (a multiplication by a kept 1.0 is exact
    # and left out when nothing is excluded)
    c1, s1 = _cos_sin(d)
    c_r, s_r = c1[::-1], s1[::-1]
    keep_f = None if keep.all() else keep[::-1].astype(float)
    proj = (None, c_r, s_r)
    b = np.empty((len(specs), d.radial_um.size))
    for i, spec in enumerate(specs):
        out = b[i]
        if spec[0] == "h":
            f = spec[1]
            if f == "1":
                out[...] = 1.0 if keep_f is None else keep_f
                continue
            if f in ("c2c", "c2s"):
                np.multiply(b[index[("h", "c2")]], c_r if f == "c2c" else s_r, out=out)
                continue
            if f == "c":
                out[...] = c_r
            elif f == "s":
                out[...] = s_r
            elif f == "c2":
                np.multiply(c_r, c_r, out=out)
                out -= s_r * s_r
            else:  # s2 = 2 sin t cos t
                np.multiply(2.0 * s_r, c_r, out=out)
        else:
            src, pm = cols[spec[1]][::-1], spec[2]
            if pm == 0:
                out[...] = src
            else:
                np.multiply(src, proj[pm], out=out)
        if keep_f is not None:
            out *= keep_f
    mix = np.zeros((3 * k, len(specs)))
    for i, r, w in entries:
        mix[i, r] += w
    return b, mix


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
    ang = np.mod(_block_mean(unwrap_rad(d.angle_rad), k), 2 * np.pi)
    cang = np.mod(_block_mean(unwrap_rad(d.cmd_angle_rad), k), 2 * np.pi)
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
    small = [_spectrum_rows(d) for d in data]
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
    proj = np.concatenate([_cos_sin(sd)[0 if axis == "x" else 1][~excl[sd.direction]]
                           for sd in small])

    two_pi_pos = 2 * np.pi * pos  # (the same products as in the phase below)
    c = np.empty((pos.size, 2))

    def sse(f: float) -> float:
        ph = two_pi_pos / (1.0 / f)
        np.multiply(proj, np.sin(ph), out=c[:, 0])
        np.multiply(proj, np.cos(ph), out=c[:, 1])
        c[...] -= q0 @ (q0.T @ c)
        coef, *_ = np.linalg.lstsq(c, r0, rcond=None)
        e = r0 - c @ coef
        return float(e @ e)

    df = 1 / (8 * radius_mm)
    f0 = 1 / lam0
    return float(1 / _fminbound(sse, f0 - df, f0 + df, xatol=df * 1e-4))


def _spectrum_rows(d: DirectionData) -> DirectionData:
    """:func:`_decimated` to ``SPECTRUM_ROWS`` rows for the wavelength refinement, kept
    on ``d`` (its design columns are then kept with it); its ``cmd_angle_rad`` is the
    feedback angle's (the refinement never reads the command angle)."""
    def make():
        k = max(1, int(np.ceil(d.radial_um.size / SPECTRUM_ROWS)))
        if k == 1:
            return d
        ang = np.mod(_block_mean(_unwrapped(d), k), 2 * np.pi)
        return DirectionData(d.direction, _block_mean(d.t_s, k), ang, ang,
                             _block_mean(d.radial_um, k), _block_mean(d.u_cmd_mm, k),
                             _block_mean(d.v_cmd_mm, k), d.feed_mm_min)
    return _cached(d, "spectrum_rows", make)


def _fminbound(func, lo: float, hi: float, *, xatol: float, maxfun: int = 500) -> float:
    """Minimiser of ``func`` on ``[lo, hi]``: Brent's golden-section and parabolic search
    (Brent 1973, ch. 5; Forsythe, Malcolm and Moler 1977, ``fmin``), step for step the
    bounded method of :func:`scipy.optimize.minimize_scalar` (same trial points, same
    result) without importing scipy.optimize."""
    sqrt_eps = math.sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - math.sqrt(5.0))
    a, b = lo, hi
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    x = xf
    fx = func(x)
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = True
        if abs(e) > tol1:  # parabolic fit
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r = e
            e = rat
            if abs(p) < abs(0.5 * q * r) and p > q * (a - xf) and p < q * (b - xf):
                rat = (p + 0.0) / q
                x = xf + rat
                if (x - a) < tol2 or (b - x) < tol2:
                    rat = tol1 * (_sign(xm - xf) + ((xm - xf) == 0))
            else:
                golden = True
        if golden:
            e = (a - xf) if xf >= xm else (b - xf)
            rat = golden_mean * e
        x = xf + (_sign(rat) + (rat == 0)) * max(abs(rat), tol1)
        fu = func(x)
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if fu <= fnfc or nfc == xf:
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif fu <= ffulc or fulc == xf or fulc == nfc:
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxfun:
            break
    return xf


def _sign(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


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
    for axis in cyclic:
        groups[f"cyclic_error_{axis}"] = [f"cyc_{axis}_s", f"cyc_{axis}_c"]
    vib = [n for n in names if n.startswith("vib_")]
    if vib:
        groups["vibration"] = vib
    # each source once, and only the sources the fit contains (not observable: absent)
    groups = {k: v for k, v in groups.items() if any(m in names for m in v)}
    qs = {d.direction: _Centred(d.angle_rad, _cos_sin(d)) for d in data}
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
    add("unexplained (noise, other)", {
        d.direction: np.where(exclude[d.direction], 0.0, res[d.direction]) for d in data})
    out.sort(key=lambda e: -e["percent"])
    return out
