"""Model validation: the recorded configuration replayed and compared with the recording.

Every replay also replays the configuration that was recorded (metadata ``controller``)
and compares it with the recorded feedback (:func:`validate_replay`):

* ``nrmse[axis] = ||e_sim - e_rec|| / ||e_rec - mean(e_rec)||`` over every sample, with
  ``e`` the tracking error ``cmd - fb`` (``fit_percent = 100 (1 - nrmse)``, the MATLAB
  convention of :mod:`dbbkit.ident.arx`);
* ``max_contour_diff_um`` = replayed minus recorded max contour error (and the RMS).

The model is **flagged** (``ok = False``) when any axis has ``nrmse >`` :data:`NRMSE_MAX`
or ``|max_contour_diff_um| > max(`` :data:`CONTOUR_DIFF_ABS_UM` ``,``
:data:`CONTOUR_DIFF_REL` ``* recorded max contour)``: the identified model then does not
explain the recording, and its predictions should not be trusted. With a prediction
interval of the validation run, the max-contour difference counts from the interval's
nearer end (0 inside it).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
import numpy as np

from dbbkit.ident.recorded_gains import RecordedGains
from dbbkit.log.model import ServoLog
from dbbkit.sim.replay_result import ConfigurationRun, Validation

__all__ = ["NRMSE_MAX", "CONTOUR_DIFF_ABS_UM", "CONTOUR_DIFF_REL", "nrmse",
           "validate_replay"]

#: largest tracking-error NRMSE of a validated model, per axis
NRMSE_MAX = 0.25
#: largest absolute max-contour difference of a validated model [µm] ...
CONTOUR_DIFF_ABS_UM = 3.0
#: ... or this fraction of the recorded max contour error, whichever is larger
CONTOUR_DIFF_REL = 0.25


def nrmse(e_sim: np.ndarray, e_rec: np.ndarray) -> float:
    """Normalised RMS difference ``||e_sim - e_rec|| / ||e_rec - mean(e_rec)||``.

    Parameters
    ----------
    e_sim, e_rec : ndarray
        Replayed and recorded tracking errors of one axis [mm].

    Returns
    -------
    float
        0 for identical signals; ``inf`` when the recorded error is constant and the
        replayed one differs from it.
    """
    den = float(np.linalg.norm(e_rec - np.mean(e_rec)))
    num = float(np.linalg.norm(e_sim - e_rec))
    return num / den if den > 0 else (0.0 if num == 0 else math.inf)


def _sub(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else float(a) - float(b)


def validate_replay(log: ServoLog, vrun: ConfigurationRun,
                    recorded: Mapping[str, float | None],
                    fitted: Mapping[str, RecordedGains] | None, gains: str,
                    axes: Sequence[str], *,
                    ci95: Mapping[str, list[float] | None] | None = None) -> Validation:
    """Compare the replay of the recorded configuration with the recording.

    Parameters
    ----------
    log : ServoLog
        The recorded test (``a_cmd``, ``a_fb`` of ``axes``).
    vrun : ConfigurationRun
        The replay of its recorded configuration.
    recorded : mapping metric -> float or None
        The recording's metrics
        (:func:`dbbkit.dbb.metric_registry.comparison_values`) [µm].
    fitted : dict axis -> RecordedGains, or None
        The fitted recorded gains (:func:`dbbkit.ident.recorded_gains.fit_recorded_gains`).
    gains : str
        ``'recorded'`` or ``'design'``: which gains the validation run used.
    axes : sequence of str
        The replayed axes.
    ci95 : mapping metric -> [lo, hi] or None, optional
        The validation run's prediction interval [µm].

    Returns
    -------
    Validation
        With ``ok`` and ``reasons`` by the rule of the module docstring.
    """
    sim = vrun.log
    fit = {}
    for a in axes:
        e_sim = sim[f"{a}_cmd"] - sim[f"{a}_fb"]
        e_rec = log[f"{a}_cmd"] - log[f"{a}_fb"]
        fit[a] = nrmse(e_sim, e_rec)
    mc_rec, mc_sim = recorded.get("contour_max_um"), vrun.metrics.get("contour_max_um")
    dmax = _sub(mc_sim, mc_rec)
    drms = _sub(vrun.metrics.get("contour_rms_um"), recorded.get("contour_rms_um"))
    reasons = [f"tracking-error NRMSE on {a.upper()} is {v:.3f} > {NRMSE_MAX:g}"
               for a, v in fit.items() if not v <= NRMSE_MAX]
    inside = None
    iv = None if ci95 is None else ci95.get("contour_max_um")
    if dmax is not None and mc_rec is not None:
        lim = max(CONTOUR_DIFF_ABS_UM, CONTOUR_DIFF_REL * abs(mc_rec))
        # with an interval, the difference counts from its nearer end (0 inside it)
        if iv is not None:
            inside = bool(iv[0] <= mc_rec <= iv[1])
            excess = 0.0 if inside else min(abs(mc_rec - iv[0]), abs(mc_rec - iv[1]))
            if excess > lim:
                reasons.append(f"max contour error recorded {mc_rec:.2f} um lies "
                               f"{excess:.2f} um outside the replay's 95 % interval "
                               f"[{iv[0]:.2f}, {iv[1]:.2f}] um (> {lim:.2f} um)")
        elif abs(dmax) > lim:
            reasons.append(f"max contour error replayed {mc_sim:.2f} um vs recorded "
                           f"{mc_rec:.2f} um (difference {dmax:+.2f} um > {lim:.2f} um)")
    return Validation(configuration=vrun.configuration, gains=gains, fitted_gains=fitted,
                      nrmse=fit, max_contour_recorded_um=mc_rec,
                      max_contour_replayed_um=mc_sim, max_contour_diff_um=dmax,
                      rms_contour_diff_um=drms, ok=not reasons, reasons=tuple(reasons),
                      run=vrun, metrics_ci95=None if ci95 is None else dict(ci95),
                      recorded_within_ci95=inside)
