"""Pure metric functions: tracking error, contour error, max and RMS.

Each function takes arrays in the unit its argument names say and returns the
unit its own name says. Nothing here reads a log or knows about ISO 230-4; the
evaluation window is passed in as a boolean mask (``window``), ``None`` meaning
every sample.

Definitions (DESIGN.md, "Units and sign conventions"):

* tracking error of an axis = command - feedback;
* contour error = signed shortest distance from the feedback point to the
  commanded path (:mod:`dbbkit.geometry`), never the norm of the tracking error;
* max = largest absolute value over the window; RMS = sqrt(mean(e^2)) over the window.
"""
from __future__ import annotations

import numpy as np

from dbbkit.errors import AnalysisError

MM_TO_UM = 1000.0

__all__ = ["MM_TO_UM", "tracking_error_um", "max_abs", "rms", "max_abs_um", "rms_um",
           "max_rms_um", "peak_to_valley", "median"]


def tracking_error_um(cmd_mm: np.ndarray, fb_mm: np.ndarray) -> np.ndarray:
    """Tracking error ``cmd - fb`` of one axis from positions in mm.

    Parameters
    ----------
    cmd_mm, fb_mm : array_like
        Commanded and feedback position of the axis [mm].

    Returns
    -------
    ndarray
        Command - feedback [µm].
    """
    return (np.asarray(cmd_mm, float) - np.asarray(fb_mm, float)) * MM_TO_UM


def _windowed(values: np.ndarray, window: np.ndarray | None) -> np.ndarray:
    v = np.asarray(values, float)
    if window is not None:
        w = np.asarray(window, bool)
        if w.shape != v.shape:
            raise AnalysisError(f"window mask has {w.size} samples but the signal has {v.size}")
        v = v[w]
    if v.size == 0:
        raise AnalysisError("the evaluation window holds no samples")
    return v


def max_abs(values: np.ndarray, window: np.ndarray | None = None) -> float:
    """Largest absolute value over the window.

    Parameters
    ----------
    values : array_like
        A signal, in any unit.
    window : ndarray of bool, optional
        Evaluation window (same shape); None: every sample.

    Returns
    -------
    float
        ``max |values|`` in the unit of ``values``.

    Raises
    ------
    AnalysisError
        The window does not match the signal or holds no samples.
    """
    return float(np.max(np.abs(_windowed(values, window))))


def rms(values: np.ndarray, window: np.ndarray | None = None) -> float:
    """Root mean square over the window, computed without overflow (scaled by the max).

    Parameters
    ----------
    values : array_like
        A signal, in any unit.
    window : ndarray of bool, optional
        Evaluation window (same shape); None: every sample.

    Returns
    -------
    float
        ``sqrt(mean(values**2))`` in the unit of ``values`` (never above the max).

    Raises
    ------
    AnalysisError
        The window does not match the signal or holds no samples.
    """
    v = _windowed(values, window)
    return _rms_scaled(v, float(np.max(np.abs(v))))


def _rms_scaled(v: np.ndarray, m: float) -> float:
    """RMS of ``v`` whose max magnitude is ``m``."""
    if m == 0.0 or not np.isfinite(m):
        return m
    u = v / m  # scaled: no overflow or underflow of the squares, and rms <= max exactly
    np.multiply(u, u, out=u)
    return m * float(np.sqrt(np.mean(u)))


def peak_to_valley(values: np.ndarray, window: np.ndarray | None = None) -> float:
    """Peak to valley: max - min over the window.

    Parameters
    ----------
    values : array_like
        A signal, in any unit.
    window : ndarray of bool, optional
        Evaluation window (same shape); None: every sample.

    Returns
    -------
    float
        In the unit of ``values``.

    Raises
    ------
    AnalysisError
        The window does not match the signal or holds no samples.
    """
    v = _windowed(values, window)
    return float(np.max(v) - np.min(v))


def max_abs_um(values_um: np.ndarray, window: np.ndarray | None = None) -> float:
    """Max absolute error of an error signal (:func:`max_abs`).

    Parameters
    ----------
    values_um : array_like
        The error signal [µm].
    window : ndarray of bool, optional
        Evaluation window (same shape); None: every sample.

    Returns
    -------
    float
        ``max |e|`` [µm].
    """
    return max_abs(values_um, window)


def rms_um(values_um: np.ndarray, window: np.ndarray | None = None) -> float:
    """RMS error of an error signal (:func:`rms`).

    Parameters
    ----------
    values_um : array_like
        The error signal [µm].
    window : ndarray of bool, optional
        Evaluation window (same shape); None: every sample.

    Returns
    -------
    float
        RMS [µm].
    """
    return rms(values_um, window)


def max_rms_um(values_um: np.ndarray, window: np.ndarray | None = None) -> dict[str, float]:
    """Max and RMS of an error signal, in the shape of the analysis JSON.

    Parameters
    ----------
    values_um : array_like
        The error signal [µm].
    window : ndarray of bool, optional
        Evaluation window (same shape); None: every sample.

    Returns
    -------
    dict
        ``{"max": max_abs_um, "rms": rms_um}`` [µm].
    """
    v = _windowed(values_um, window)
    m = float(np.max(np.abs(v)))  # once for both (rms scales by it)
    return {"max": m, "rms": _rms_scaled(v, m)}


def median(values: np.ndarray, axis: int | None = None):
    """``numpy.median(values, axis=axis)``, value for value, without its first-call cost.

    numpy's median checks its result for NaN through ``numpy.ma.isMaskedArray``, which
    imports :mod:`numpy.ma` on first use (~9 ms of a command's start-up). This is the same
    computation -- a partition at the middle order statistics (and the last position, for
    NaN), the mean of the one or two middle values, NaN where the data hold a NaN --
    for plain (not masked) arrays.

    Parameters
    ----------
    values : array_like
        The data (any unit; the result has the same unit).
    axis : int, optional
        Axis along which the median is taken; None: over every element.

    Returns
    -------
    float or numpy.ndarray
        What :func:`numpy.median` returns for the same arguments (a numpy scalar for
        ``axis=None``).
    """
    a = np.asarray(values)
    size = a.size if axis is None else a.shape[axis]
    half = size // 2
    kth = [half - 1, half] if size % 2 == 0 else [(size - 1) // 2]
    nans = np.issubdtype(a.dtype, np.inexact) or a.dtype.kind in "Mm"
    if nans:
        kth.append(-1)
    part = np.partition(a, kth, axis=axis)
    if part.shape == ():
        return part.item()
    axis = 0 if axis is None else axis
    index = [slice(None)] * part.ndim
    mid = part.shape[axis] // 2
    index[axis] = slice(mid, mid + 1) if part.shape[axis] % 2 == 1 else slice(mid - 1, mid + 1)
    out = np.mean(part[tuple(index)], axis=axis)
    if nans and size > 0:
        last = part.take(-1, axis=axis)
        bad = np.isnan(last)
        if bad.any():
            if isinstance(out, np.generic):
                return last
            np.copyto(out, last, where=bad)
    return out
