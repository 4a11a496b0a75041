"""Validation applied to every log on read (bad values, time base, units).

Policy
------
* ``t`` and the ``_cmd``/``_fb`` pair of at least one axis are required.
* All signals have the same length; at least 2 samples.
* Every value is finite. NaN or inf is an error naming the column and the first
  offending row (1-based sample index); dbbkit does not interpolate gaps.
* ``t`` strictly increases. A step larger than 1.5 periods is a *time jump*
  (dropped samples): an error unless ``allow_time_jumps``, then a warning.
* Jitter (max deviation of a step from the period) above 1 % of the period is a warning.
* ``sample_period_s`` from metadata must agree with the median step of ``t`` within 1 %.
* Metadata types and ranges are checked by :meth:`Metadata.from_mapping`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from dbbkit.errors import LogValidationError
from dbbkit.log.model import AXES, ServoLog

JUMP_FACTOR = 1.5
JITTER_WARN = 0.01
PERIOD_TOLERANCE = 0.01


@dataclass(frozen=True)
class Timing:
    """Regularity of a time base.

    Attributes
    ----------
    period_s : float
        Reference period: metadata ``sample_period_s`` if given, else the median step.
    median_step_s : float
    jitter_max_s, jitter_rms_s : float
        Max and RMS deviation of the regular steps (jumps excluded) from the period.
    jumps : int
        Steps longer than ``JUMP_FACTOR`` periods.
    dropped_samples : int
        Samples missing in those jumps (``round(step / period) - 1`` summed).
    first_jump_sample : int or None
        1-based index of the sample after the first jump.
    """

    period_s: float
    median_step_s: float
    jitter_max_s: float
    jitter_rms_s: float
    jumps: int
    dropped_samples: int
    first_jump_sample: int | None

    def to_dict(self) -> dict:
        return asdict(self)


def timing(t: np.ndarray, period_s: float | None = None, *,
           dt: np.ndarray | None = None) -> Timing:
    """Jitter and dropped samples of the time base ``t`` (strictly increasing, >= 2 samples).

    ``dt`` may pass ``numpy.diff(t)`` when the caller has it already.
    """
    if dt is None:
        dt = np.diff(np.asarray(t, dtype=np.float64))
    median = float(np.median(dt))
    ref = float(period_s) if period_s is not None else median
    jumps = np.flatnonzero(dt > JUMP_FACTOR * ref)
    dropped = int(np.round(dt[jumps] / ref).sum() - jumps.size) if jumps.size else 0
    dev = (np.delete(dt, jumps) if jumps.size else dt) - ref
    if dev.size:
        jitter_max = float(max(dev.max(), -dev.min()))
        jitter_rms = float(np.sqrt(dev @ dev / dev.size))
    else:
        jitter_max = jitter_rms = 0.0
    return Timing(period_s=ref, median_step_s=median, jitter_max_s=jitter_max,
                  jitter_rms_s=jitter_rms, jumps=int(jumps.size), dropped_samples=dropped,
                  first_jump_sample=int(jumps[0]) + 2 if jumps.size else None)


def validate_log(log: ServoLog, *, allow_time_jumps: bool = False) -> ServoLog:
    """Check ``log`` against the policy above; return it with warnings attached.

    Raises
    ------
    LogValidationError
        The first violation found, naming the file and field.
    """
    path = log.source_path
    cols = log.columns
    if "t" not in cols:
        raise LogValidationError("required column 't' is missing", path=path, field="t")
    if not log.axes:
        have = [a for a in AXES if f"{a}_cmd" in cols or f"{a}_fb" in cols]
        if have:
            a = have[0]
            missing = f"{a}_fb" if f"{a}_cmd" in cols else f"{a}_cmd"
            raise LogValidationError(f"required column '{missing}' is missing (each axis needs "
                                     f"both {a}_cmd and {a}_fb)", path=path, field=missing)
        raise LogValidationError("no axis has both '_cmd' and '_fb' columns (need e.g. x_cmd "
                                 "and x_fb)", path=path, field="x_cmd")
    n = cols["t"].size
    for name, arr in cols.items():
        if arr.size != n:
            raise LogValidationError(f"column '{name}' has {arr.size} samples but 't' has {n}",
                                     path=path, field=name)
    if n < 2:
        raise LogValidationError(f"log has {n} sample(s); at least 2 are needed", path=path)
    for name, arr in cols.items():
        with np.errstate(all="ignore"):
            if np.isfinite(arr.sum()):  # a finite sum has no NaN/inf terms (fast path)
                continue
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.argmax(bad))
            raise LogValidationError(f"non-finite value ({arr[i]}) at sample {i + 1}; dbbkit "
                                     f"does not fill gaps", path=path, field=name)
    t = cols["t"]
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0))
        what = "duplicate" if dt[i] == 0 else "decreasing"
        raise LogValidationError(f"{what} timestamp at sample {i + 2} (t = {t[i + 1]!r} after "
                                 f"{t[i]!r}); time must strictly increase", path=path, field="t")
    warnings = list(log.warnings)
    period = log.metadata.sample_period_s
    tb = timing(t, period, dt=dt)
    if period is not None and abs(period - tb.median_step_s) > PERIOD_TOLERANCE * period:
        raise LogValidationError(f"metadata sample_period_s = {period} s disagrees with the "
                                 f"time column (median step {tb.median_step_s:.9g} s)",
                                 path=path, field="sample_period_s")
    if tb.jumps:
        i = tb.first_jump_sample - 2
        msg = (f"time base jumps {tb.jumps} time(s) (first at sample {i + 2}: "
               f"t = {t[i]!r} -> {t[i + 1]!r}); about {tb.dropped_samples} sample(s) missing")
        if not allow_time_jumps:
            raise LogValidationError(msg + "; pass --allow-time-jumps to accept", path=path,
                                     field="t")
        warnings.append(msg)
    if tb.jitter_max_s > JITTER_WARN * tb.period_s:
        warnings.append(f"sample-time jitter up to {tb.jitter_max_s * 1e6:.3g} us "
                        f"({100 * tb.jitter_max_s / tb.period_s:.2g} % of the period; RMS "
                        f"{tb.jitter_rms_s * 1e6:.3g} us)")
    if tuple(warnings) != log.warnings:
        log = log.replace(warnings=tuple(warnings))
    return log
