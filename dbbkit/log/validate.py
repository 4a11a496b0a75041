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
        Median step of the time base [s].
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
        """The fields as a plain dict (``dbbkit info --json`` key ``timing``).

        Returns
        -------
        dict
            Field name -> value (times in s).
        """
        return asdict(self)


def timing(t: np.ndarray, period_s: float | None = None, *,
           dt: np.ndarray | None = None) -> Timing:
    """Jitter and dropped samples of the time base ``t`` (strictly increasing, >= 2 samples).

    Parameters
    ----------
    t : array of float
        Sample times [s].
    period_s : float, optional
        Reference period [s] (metadata ``sample_period_s``); default the median step.
    dt : array of float, optional
        ``numpy.diff(t)`` [s] when the caller has it already (it is not modified).

    Returns
    -------
    Timing
        Period, jitter and jumps of ``t``.
    """
    own = dt is None
    if own:
        dt = np.diff(np.asarray(t, dtype=np.float64))
    if period_s is None:
        median = float(np.median(dt))
        return _steps(dt, median, median)
    ref = float(period_s)
    tb = _steps(dt, ref, float("nan"))
    # the median last: a private step array is partitioned in place (no copy)
    median = float(np.median(dt, overwrite_input=own))
    return Timing(**{**tb.to_dict(), "median_step_s": median})


#: steps per block of the jitter's sum of squares (a cache-sized scratch array instead of a
#: second full-length one)
_BLOCK = 1 << 16


def _steps(dt: np.ndarray, ref: float, median: float) -> Timing:
    """:class:`Timing` of the steps ``dt`` [s] against the period ``ref`` [s]."""
    jumps = np.flatnonzero(dt > JUMP_FACTOR * ref)
    dropped = int(np.round(dt[jumps] / ref).sum() - jumps.size) if jumps.size else 0
    keep = np.delete(dt, jumps) if jumps.size else dt
    if keep.size:
        # max |step - ref| from the extreme steps: rounding of ``x - ref`` is monotonic, so
        # this is exactly the max of the deviations
        jitter_max = max(float(keep.max()) - ref, ref - float(keep.min()))
        scratch = np.empty(min(_BLOCK, keep.size))
        sumsq = 0.0
        for i in range(0, keep.size, _BLOCK):
            d = scratch[:min(_BLOCK, keep.size - i)]
            np.subtract(keep[i:i + _BLOCK], ref, out=d)
            sumsq += float(np.einsum("i,i->", d, d))  # not BLAS: no threads spun up
        jitter_rms = float(np.sqrt(sumsq / keep.size))
    else:
        jitter_max = jitter_rms = 0.0
    return Timing(period_s=ref, median_step_s=median, jitter_max_s=jitter_max,
                  jitter_rms_s=jitter_rms, jumps=int(jumps.size), dropped_samples=dropped,
                  first_jump_sample=int(jumps[0]) + 2 if jumps.size else None)


def _median_near(dt: np.ndarray, period: float, tolerance: float) -> bool:
    """True when the median of ``dt`` is certainly within ``tolerance`` (relative) of
    ``period``, decided by counting (no sort): both middle order statistics lie inside the
    band narrowed by 0.1 %, so no rounding can put the median outside. False means
    "compute the median" (it may still be inside)."""
    m = dt.size
    inner = 0.999 * tolerance * period
    below = int(np.count_nonzero(dt < period - inner))
    above = int(np.count_nonzero(dt > period + inner))
    return below <= (m - 1) // 2 and above <= m - 1 - m // 2


def _regular_steps(t: np.ndarray, period: float) -> Timing | None:
    """:class:`Timing` of ``t`` against the metadata ``period`` [s] in one pass over
    cache-sized blocks of steps, or None when a check needs the whole step array (a step
    that is not positive, a jump, a median not certainly near the period).

    The same numbers as ``_steps(numpy.diff(t), float(period), nan)`` and
    ``_median_near`` bit for bit: each block's steps are the same subtractions, minimum
    and maximum do not depend on the order, and the jitter's sum of squares runs over the
    same :data:`_BLOCK`-step blocks in the same order."""
    m = t.size - 1
    ref = float(period)
    jump = JUMP_FACTOR * ref
    inner = 0.999 * PERIOD_TOLERANCE * period  # as _median_near
    lo, hi = period - inner, period + inner
    steps = np.empty(min(_BLOCK, m))
    dev = np.empty_like(steps)
    low = high = float("nan")
    below = above = 0
    sumsq = 0.0
    for i in range(0, m, _BLOCK):
        k = min(_BLOCK, m - i)
        d = steps[:k]
        np.subtract(t[i + 1:i + 1 + k], t[i:i + k], out=d)
        dmin, dmax = float(d.min()), float(d.max())
        if not dmin > 0 or dmax > jump:
            return None
        low = dmin if i == 0 else min(low, dmin)
        high = dmax if i == 0 else max(high, dmax)
        below += int(np.count_nonzero(d < lo))
        above += int(np.count_nonzero(d > hi))
        e = dev[:k]
        np.subtract(d, ref, out=e)
        sumsq += float(np.einsum("i,i->", e, e))
    if not (below <= (m - 1) // 2 and above <= m - 1 - m // 2):
        return None
    return Timing(period_s=ref, median_step_s=float("nan"),
                  jitter_max_s=max(high - ref, ref - low),
                  jitter_rms_s=float(np.sqrt(sumsq / m)), jumps=0, dropped_samples=0,
                  first_jump_sample=None)


def validate_log(log: ServoLog, *, allow_time_jumps: bool = False) -> ServoLog:
    """Check ``log`` against the policy above; return it with warnings attached.

    Parameters
    ----------
    log : ServoLog
        The log as a reader returned it.
    allow_time_jumps : bool
        Accept gaps in the time base (a warning instead of an error).

    Returns
    -------
    ServoLog
        ``log``, with the jitter and time-jump warnings added to ``warnings``.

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
    warnings = list(log.warnings)
    period = log.metadata.sample_period_s
    tb = None if period is None else _regular_steps(t, period)
    if tb is None:  # no period, or a step to name: the whole-array checks
        dt = np.diff(t)
        if not dt.min() > 0:
            i = int(np.argmax(dt <= 0))
            what = "duplicate" if dt[i] == 0 else "decreasing"
            raise LogValidationError(f"{what} timestamp at sample {i + 2} (t = {t[i + 1]!r} "
                                     f"after {t[i]!r}); time must strictly increase",
                                     path=path, field="t")
        if period is None:
            tb = timing(t, dt=dt)
        else:
            tb = _steps(dt, float(period), float("nan"))
            if not _median_near(dt, period, PERIOD_TOLERANCE):
                median = float(np.median(dt, overwrite_input=True))  # dt is not used after
                if abs(period - median) > PERIOD_TOLERANCE * period:
                    raise LogValidationError(f"metadata sample_period_s = {period} s disagrees "
                                             f"with the time column (median step "
                                             f"{median:.9g} s)", path=path,
                                             field="sample_period_s")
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
