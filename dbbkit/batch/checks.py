"""Checked metrics, tolerances and the comparison with a baseline.

A *metric* is a dotted path into the analysis JSON of DESIGN.md ("JSON
results"), e.g. ``contour_um.max``, ``tracking_um.x.rms``,
``circle.G_lsc_um.ccw``, ``diagnosis.backlash_um.y``. Which metrics are checked,
with which default tolerance, and how each is read from a result, is the metric
registry's (:mod:`dbbkit.dbb.metric_registry`, the metrics with a tolerance);
:data:`CHECKED` lists them as ``(glob pattern, default tolerance)`` in report order.
Every checked metric is an error magnitude: smaller is better, and the comparison
uses the absolute value (servo mismatch and backlash carry a sign).

Tolerance rule
--------------
With baseline value ``b`` and new value ``v`` (magnitudes), ``delta = v - b``
and ``allowed = max(abs, rel * b)``: a *regression* when ``delta > allowed``,
an *improvement* when ``delta < -allowed``, otherwise *unchanged*. Both
tolerances have to be exceeded, so tiny metrics do not trip on relative noise
and large ones not on absolute noise.

Tolerance specs
---------------
``METRIC=abs:A,rel:R`` where ``METRIC`` is a metric name or a glob
(``tracking_um.*.max``, ``*``), ``A`` is in the metric's unit and ``R`` a
fraction (``0.05``) or a percentage (``5%``). A part left out is zero. Several
specs are separated by ``;`` or given as repeated ``--tolerance`` options; a
later spec wins over an earlier one and over the defaults.
"""
from __future__ import annotations

import fnmatch
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from dbbkit.dbb.metric_registry import Tolerance, checked, checked_values
from dbbkit.dbb.metric_registry import metric as registry_metric
from dbbkit.errors import UsageError

__all__ = ["Tolerance", "CHECKED", "SIGNIFICANT_DIGITS", "stable_float", "stable",
           "checked_metrics", "parse_tolerances", "tolerance_for",
           "Comparison", "compare_metrics"]


#: (pattern, default tolerance) of every checked metric, in report order (from the
#: metric registry: :func:`dbbkit.dbb.metric_registry.checked`).
CHECKED: tuple[tuple[str, Tolerance], ...] = tuple((m.glob, m.tolerance) for m in checked())

#: Rounding of every float written by the batch (significant digits): results and
#: baselines are then identical byte for byte across runs, processes and machines
#: even if a library sums in a different order in the last bits.
SIGNIFICANT_DIGITS = 12


def stable_float(x: float) -> float | None:
    """``x`` rounded to :data:`SIGNIFICANT_DIGITS`; None for NaN or infinity.

    Parameters
    ----------
    x : float
        Any number (its unit is kept).

    Returns
    -------
    float or None
        The rounded value (never negative zero).
    """
    x = float(x)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{SIGNIFICANT_DIGITS}g}") + 0.0  # + 0.0: no negative zero


def stable(obj: Any) -> Any:
    """A JSON-ready deep copy of ``obj`` with floats made stable (numpy scalars too).

    Parameters
    ----------
    obj : any
        Mappings, sequences, numpy values, JSON scalars (others become ``str``).

    Returns
    -------
    any
        Dicts, lists, str, int, float (:func:`stable_float`), bool or None.
    """
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Mapping):
        return {str(k): stable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [stable(v) for v in obj]
    if isinstance(obj, int):
        return int(obj)
    if hasattr(obj, "tolist"):  # numpy scalar or array
        return stable(obj.tolist())
    if isinstance(obj, float):
        return stable_float(obj)
    if isinstance(obj, (bytes, bytearray)):
        return obj.hex()
    return str(obj)


def checked_metrics(analysis: Any, *, pair: bool = False) -> dict[str, float]:
    """The checked metrics present in ``analysis``, sorted by name.

    Parameters
    ----------
    analysis : CircleAnalysis, PathAnalysis or mapping
        A result object or its JSON (any mapping with the JSON's keys).
    pair : bool
        Only the metrics checked on a CCW/CW pair entry (the bi-directional figures
        and the diagnosis; the per-direction ones are checked on each log).

    Returns
    -------
    dict of str to float
        ``{JSON path: value}`` (:func:`dbbkit.dbb.metric_registry.checked_values`),
        finite numbers only, in the metrics' units.
    """
    return checked_values(analysis, pair=pair)


def _parse_fraction(text: str, spec: str) -> float:
    t = text.strip()
    pct = t.endswith("%")
    try:
        val = float(t[:-1] if pct else t)
    except ValueError:
        raise UsageError(f"tolerance {spec!r}: {text!r} is not a number (write e.g. "
                         f"'rel:5%' or 'rel:0.05')", field="--tolerance") from None
    val = val / 100.0 if pct else val
    if not math.isfinite(val) or val < 0:
        raise UsageError(f"tolerance {spec!r}: {text!r} must be a finite number >= 0",
                         field="--tolerance")
    return val


def parse_tolerances(specs: str | Iterable[str] | Mapping[str, Any] | None
                     ) -> dict[str, Tolerance]:
    """Parse tolerance specs (module docstring) into ``{pattern: Tolerance}``.

    Parameters
    ----------
    specs : str, iterable of str, mapping or None
        ``'contour_um.max=abs:0.5,rel:5%'``, several joined by ``;`` or in a list;
        or a mapping ``{pattern: Tolerance | "abs:..,rel:.." | (abs, rel)}``.

    Returns
    -------
    dict of str to Tolerance
        By pattern, in the order given (a later one wins).

    Raises
    ------
    UsageError
        A malformed spec or a pattern matching no checked metric.
    """
    if specs is None:
        return {}
    out: dict[str, Tolerance] = {}
    if isinstance(specs, Mapping):
        items = []
        for pat, val in specs.items():
            if isinstance(val, Tolerance):
                out[_check_pattern(str(pat), str(pat))] = val
            elif isinstance(val, str):
                items.append(f"{pat}={val}")
            else:
                a, r = val
                out[_check_pattern(str(pat), str(pat))] = Tolerance(float(a), float(r))
        return {**out, **parse_tolerances(items)}
    if isinstance(specs, str):
        specs = [specs]
    for group in specs:
        for spec in str(group).split(";"):
            spec = spec.strip()
            if not spec:
                continue
            pattern, sep, body = spec.partition("=")
            pattern = pattern.strip()
            if not sep or not pattern or not body.strip():
                raise UsageError(f"tolerance {spec!r}: expected METRIC=abs:A,rel:R (e.g. "
                                 f"'contour_um.max=abs:0.5,rel:5%')", field="--tolerance")
            a = r = 0.0
            for part in body.split(","):
                kind, sep2, value = part.partition(":")
                kind = kind.strip().lower()
                if not sep2 or kind not in ("abs", "rel"):
                    raise UsageError(f"tolerance {spec!r}: each part is 'abs:A' or 'rel:R', got "
                                     f"{part.strip()!r}", field="--tolerance")
                if kind == "abs":
                    if value.strip().endswith("%"):
                        raise UsageError(f"tolerance {spec!r}: 'abs' is in the metric's unit; "
                                         f"use 'rel' for a percentage", field="--tolerance")
                    a = _parse_fraction(value, spec)
                else:
                    r = _parse_fraction(value, spec)
            out[_check_pattern(pattern, spec)] = Tolerance(a, r)
    return out


def _check_pattern(pattern: str, spec: str) -> str:
    """Refuse a pattern that can match no checked metric (a typo would silently do nothing)."""
    probes = {pat for pat, _ in CHECKED}
    concrete = {p.replace("*", a) for p in probes for a in ("x", "y", "z", "ccw", "cw")}
    if pattern == "*" or any(fnmatch.fnmatchcase(c, pattern) for c in concrete | probes) \
            or any(fnmatch.fnmatchcase(pattern, p) for p in probes):
        return pattern
    names = ", ".join(p for p, _ in CHECKED)
    raise UsageError(f"tolerance {spec!r}: '{pattern}' matches no checked metric (checked: "
                     f"{names})", field="--tolerance")


def tolerance_for(metric: str, overrides: Mapping[str, Tolerance]) -> Tolerance:
    """The tolerance of ``metric``: the last matching override, else its default.

    Parameters
    ----------
    metric : str
        A concrete metric path (``tracking_um.x.max``).
    overrides : mapping of str to Tolerance
        Patterns from :func:`parse_tolerances`.

    Returns
    -------
    Tolerance
        The registry's default when no override matches; zero for an unknown metric.
    """
    chosen = None
    for pat, tol in overrides.items():
        if fnmatch.fnmatchcase(metric, pat):
            chosen = tol
    if chosen is not None:
        return chosen
    for pat, tol in CHECKED:
        if fnmatch.fnmatchcase(metric, pat):
            return tol
    return Tolerance()


@dataclass(frozen=True)
class Comparison:
    """One checked metric of one entry against the baseline.

    Attributes
    ----------
    entry : str
        The entry's id.
    name : str
        The entry's readable name.
    metric : str
        The metric's JSON path.
    baseline, value : float or None
        The baseline's and this run's value, in the metric's unit (µm, ms).
    delta : float or None
        ``|value| - |baseline|`` [metric's unit].
    allowed : float or None
        The change allowed by the tolerance [metric's unit].
    status : str
        ``regressed``, ``improved``, ``unchanged``, ``new_metric`` (not in the
        baseline) or ``missing_metric`` (in the baseline, not computed now).
    """

    entry: str
    name: str
    metric: str
    baseline: float | None
    value: float | None
    delta: float | None
    allowed: float | None
    status: str

    def to_json(self) -> dict[str, Any]:
        """The comparison as in ``results.json`` ``comparisons``.

        Returns
        -------
        dict
            The attributes by name, floats made stable.
        """
        return stable({"entry": self.entry, "name": self.name, "metric": self.metric,
                       "baseline": self.baseline, "value": self.value, "delta": self.delta,
                       "allowed": self.allowed, "status": self.status})


def _lower_is_better(name: str) -> bool:
    """The registry's direction of ``name`` (a metric it does not know: lower is better)."""
    try:
        return registry_metric(name).lower_is_better
    except KeyError:
        return True


def compare_metrics(entry: str, name: str, baseline: Mapping[str, float],
                    current: Mapping[str, float], overrides: Mapping[str, Tolerance]
                    ) -> list[Comparison]:
    """Compare the checked metrics of one entry (rule in the module docstring).

    Parameters
    ----------
    entry : str
        The entry's id.
    name : str
        Its readable name.
    baseline, current : mapping of str to float
        Checked metric -> value of the baseline and of this run [metric's unit].
    overrides : mapping of str to Tolerance
        Tolerance patterns (:func:`parse_tolerances`).

    Returns
    -------
    list of Comparison
        One per metric of either, sorted by metric.
    """
    out = []
    for metric in sorted(set(baseline) | set(current)):
        b = baseline.get(metric)
        v = current.get(metric)
        if b is None or v is None:
            out.append(Comparison(entry, name, metric, b, v, None, None,
                                  "new_metric" if b is None else "missing_metric"))
            continue
        tol = tolerance_for(metric, overrides)
        delta = abs(v) - abs(b)
        allowed = tol.allowed(b)
        worse = delta if _lower_is_better(metric) else -delta
        if worse > allowed:
            status = "regressed"
        elif worse < -allowed:
            status = "improved"
        else:
            status = "unchanged"
        out.append(Comparison(entry, name, metric, b, v, delta, allowed, status))
    return out
