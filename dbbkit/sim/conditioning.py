"""Command conditioning: the reference a replay follows, from a recorded command.

A recorder stores the command in encoder counts (a PMC6000 trace: 1 count = 1 um). The
ZPETC is an inverse of the position loop with a high-frequency gain of order 10^3
(NOTES.md pitfall 3): fed a staircase it turns each 1 um step into a millimetre spike.
So a command whose increments are integer multiples of a quantum >= :data:`MIN_QUANTUM_MM`
(:func:`command_quantum_mm`) is first smoothed by a zero-phase (forward-backward)
:data:`SMOOTH_ORDER`-th order Butterworth low-pass at :data:`SMOOTH_HZ` (what a CNC
interpolator would have produced before rounding; on the sample logs this reproduces the
unrounded command to 0.7 um and every replayed metric to 0.03 um). Floating-point commands
are used as they are (:func:`prepare_reference`). Errors of a replay are against this
reference (its ``a_cmd``).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dbbkit.errors import SimulationError
from dbbkit.log.model import ServoLog

__all__ = ["SMOOTH_HZ", "SMOOTH_ORDER", "MIN_QUANTUM_MM", "command_quantum_mm",
           "prepare_reference"]

#: zero-phase low-pass applied to quantised commands [Hz] (module docstring)
SMOOTH_HZ = 20.0
#: order of the Butterworth low-pass (applied forward and backward: twice this order)
SMOOTH_ORDER = 4
#: commands quantised coarser than this are smoothed [mm]
MIN_QUANTUM_MM = 1e-6


def command_quantum_mm(values: np.ndarray, *, min_quantum_mm: float = MIN_QUANTUM_MM
                       ) -> float | None:
    """The quantum of a recorded position signal, or None if it is not quantised.

    A signal is quantised with quantum ``q`` (the smallest non-zero step) when ``q >=
    min_quantum_mm`` and >= 99 % of its non-zero steps are integer multiples of ``q``
    (within 1e-3 q).

    Parameters
    ----------
    values : ndarray
        The samples of one signal [mm] (any unit: the quantum is in the same unit).
    min_quantum_mm : float
        Steps finer than this are taken as floating-point noise, not a quantum [mm].

    Returns
    -------
    float or None
        The quantum [mm], or None when the signal is not quantised (or never moves).
    """
    d = np.abs(np.diff(np.asarray(values, dtype=float)))
    nz = d[d > 0]
    if nz.size == 0:
        return None
    q = float(nz.min())
    if q < min_quantum_mm:
        return None
    r = nz / q
    if np.mean(np.abs(r - np.round(r)) < 1e-3) < 0.99:
        return None
    return q


def _smooth(x: np.ndarray, ts: float, fc_hz: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt
    if not (0 < fc_hz < 0.5 / ts):
        raise SimulationError(f"smooth_hz must be > 0 and below the Nyquist frequency "
                              f"{0.5 / ts:g} Hz, got {fc_hz!r}", field="smooth_hz")
    sos = butter(SMOOTH_ORDER, fc_hz, fs=1.0 / ts, output="sos")
    if x.size <= 3 * (2 * sos.shape[0] + 1):
        return x.copy()
    x0 = x[0]
    return sosfiltfilt(sos, x - x0, padtype="constant") + x0


def prepare_reference(log: ServoLog, axes: Sequence[str], *, smooth_hz: float | None = None
                      ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The reference positions to replay and how they were obtained.

    Parameters
    ----------
    log : ServoLog
        The recorded test.
    axes : sequence of str
        Axes whose ``a_cmd`` is used.
    smooth_hz : float, optional
        Cut-off of the zero-phase low-pass [Hz]. None: smooth at :data:`SMOOTH_HZ` only
        when the command is quantised; 0: never; a positive value: always, at that
        cut-off.

    Returns
    -------
    reference : dict axis -> ndarray [mm]
        The positions the replay follows.
    info : dict
        ``smoothed`` (bool), ``quantum_mm`` (largest over the axes [mm], None if not
        quantised), ``smooth_hz`` (the cut-off used [Hz], None when not smoothed).

    Raises
    ------
    SimulationError
        ``smooth_hz`` is negative or not below the Nyquist frequency.
    """
    ts = log.sample_period_s
    quanta = [command_quantum_mm(log[f"{a}_cmd"]) for a in axes]
    quantum = max((q for q in quanta if q is not None), default=None)
    if smooth_hz is None:
        fc = SMOOTH_HZ if quantum is not None else None
    elif smooth_hz == 0:
        fc = None
    else:
        fc = float(smooth_hz)
    ref = {}
    for a in axes:
        x = np.asarray(log[f"{a}_cmd"], dtype=float)
        ref[a] = _smooth(x, ts, fc) if fc else x.copy()
    return ref, {"smoothed": fc is not None, "quantum_mm": quantum, "smooth_hz": fc}
