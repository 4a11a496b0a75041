"""The gains of a recorded P or P+VFF controller, estimated from its log.

A replay validates the identified plant by replaying the configuration that was recorded
and comparing with the recorded feedback. When that configuration is ``P`` or ``P+VFF``
and the log has the velocity command ``a_vcmd``, its gains are estimated from the log by
least squares of ``vcmd = kp (r - fb) + vff dr/dt`` per axis (:func:`fit_recorded_gains`),
so that the validation tests the plant model, not a guess of the recorded tuning.

The fit needs only the recording (and the reference the replay follows): it is
identification, below the control design that uses its ``kp``
(:func:`dbbkit.control.variants.design_with_gains`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dbbkit.log.model import ServoLog

__all__ = ["GAIN_FIT_MAX_RESIDUAL", "RecordedGains", "fit_recorded_gains"]

#: a fit of the recorded P/VFF gains is used when its residual is below this fraction of
#: the velocity command's standard deviation
GAIN_FIT_MAX_RESIDUAL = 0.05


@dataclass(frozen=True)
class RecordedGains:
    """The gains of one axis of a recorded P or P+VFF controller, fitted from its log.

    Attributes
    ----------
    kp_rpm_per_mm : float
        Position gain [rpm/mm].
    vff_rpm_per_mm_s : float
        Velocity feedforward gain [rpm/(mm/s)] (0 for a P controller).
    residual_rms_rpm : float
        RMS of the fit's residual [rpm].
    relative_residual : float
        The residual as a fraction of the velocity command's standard deviation.
    """

    kp_rpm_per_mm: float
    vff_rpm_per_mm_s: float
    residual_rms_rpm: float
    relative_residual: float


def fit_recorded_gains(log: ServoLog, reference: Mapping[str, np.ndarray], blocks: frozenset[str]
                       ) -> dict[str, RecordedGains] | None:
    """Least-squares estimate of a recorded P or P+VFF controller's gains per axis.

    ``vcmd = kp (r - fb) + vff dr/dt`` (``vff`` only when ``'VFF'`` is in ``blocks``), with
    ``r`` the prepared reference and ``dr/dt`` its central difference [mm/s] (the
    feedforward of :func:`dbbkit.sim.simulate.run_closed_loop`).

    Parameters
    ----------
    log : ServoLog
        The recorded test, with ``a_vcmd`` [rpm] and ``a_fb`` [mm] of every axis fitted.
    reference : mapping axis -> ndarray
        The reference the recorded controller followed [mm]
        (:func:`dbbkit.sim.conditioning.prepare_reference`); its keys are the axes fitted.
    blocks : frozenset of str
        The recorded configuration's blocks (e.g. ``{'P', 'VFF'}``).

    Returns
    -------
    dict axis -> RecordedGains, or None
        None when the log has no ``a_vcmd`` for every axis, the configuration has other
        blocks, or a fit's residual exceeds :data:`GAIN_FIT_MAX_RESIDUAL` of the
        command's spread.
    """
    if not blocks <= {"P", "VFF"}:
        return None
    ts = log.sample_period_s
    out = {}
    for a, r in reference.items():
        vcmd = log.get(f"{a}_vcmd")
        fb = log.get(f"{a}_fb")
        if vcmd is None or fb is None:
            return None
        cols = [r - fb]
        if "VFF" in blocks:
            cols.append(np.gradient(r) / ts)
        A = np.column_stack(cols)
        coef, *_ = np.linalg.lstsq(A, vcmd, rcond=None)
        res = float(np.sqrt(np.mean((vcmd - A @ coef) ** 2)))
        spread = float(np.std(vcmd))
        if not spread > 0 or res > GAIN_FIT_MAX_RESIDUAL * spread or not coef[0] > 0:
            return None
        out[a] = RecordedGains(kp_rpm_per_mm=float(coef[0]),
                               vff_rpm_per_mm_s=float(coef[1]) if len(coef) > 1 else 0.0,
                               residual_rms_rpm=res, relative_residual=res / spread)
    return out
