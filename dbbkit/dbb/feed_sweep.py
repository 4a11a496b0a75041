"""Feed sweep: error sources of one circle tested at several feeds, fitted jointly.

Each source is fitted against the feed ``F`` with the physics that governs it, on the
single-feed values and their 95 % intervals (:mod:`dbbkit.dbb.uncertainty`; standard
deviation ``u = half-width / 1.96``):

* **feed-invariant (geometry)**: centre offset, squareness, scale mismatch, backlash and
  cyclic error: the inverse-variance weighted mean over the feeds,
  ``x = sum(x_i / u_i^2) / sum(1 / u_i^2)``, ``u(x)^2 = 1 / sum(1 / u_i^2)``;
* **servo mismatch**: one time constant ``tau_x - tau_y`` over all feeds (its radial effect
  ``R Omega tau / 2`` grows with F). With both directions at every feed it is the weighted
  mean of the per-feed constants; with one direction per feed, the ``sin 2 theta`` term
  ``R alpha / 2 + s (F / 60) tau / 2`` is regressed on F, which separates squareness
  (intercept) from the servo constant (slope), something no single feed can do;
* **radius change**: ``dR(F) = dR_0 + k F^2`` (F in m/min): the static part at F -> 0 and
  the dynamic part ``k`` (lag of the servo and the acceleration ``v^2 / R``), a weighted
  linear regression on ``F^2``;
* reversal spikes and vibration are reported per feed.

Each fit's standard uncertainty is scaled by the Birge ratio ``sqrt(chi^2 / dof)`` when
the single-feed values scatter more than their intervals allow (ISO/IEC Guide 98-3,
F.2.4.5; Birge 1932), so an inconsistency widens the interval instead of hiding.
A periodic residual is decided across feeds: a vibration keeps its frequency [Hz], a
cyclic error its wavelength [mm] (``lambda = v / f``); the one that varies less wins.

JSON (``feed_sweep``), every figure ``{"value": v, "ci95": [lo, hi]}``:
``feeds_mm_min``; ``static`` (``center_offset_um.{x,y}``, ``squareness_urad``,
``scale_mismatch_ppm``, ``backlash_um.{x,y}``, ``cyclic_error_um.{x,y}``,
``radius_change_um``); ``dynamic`` (``servo_mismatch_ms``, ``radius_change_um_per_mpm2``);
``per_feed`` (one entry per feed); ``periodic_residual``; ``verdict``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dbbkit.dbb.uncertainty import Z95
from dbbkit.errors import AnalysisError

STATIC_PER_AXIS = ("center_offset_um", "backlash_um", "cyclic_error_um")
STATIC_SCALAR = ("squareness_urad", "scale_mismatch_ppm")
FEED_MATCH_REL = 0.02


def _fig(value: float | None, sd: float | None, unc: Any = None) -> dict[str, Any] | None:
    """``{"value", "ci95"}`` (and the single-feed ``significant`` flag when ``unc`` has one)."""
    if value is None or not math.isfinite(value):
        return None
    if sd is None or not math.isfinite(sd):
        out = {"value": float(value), "ci95": None}
    else:
        out = {"value": float(value),
               "ci95": [float(value - Z95 * sd), float(value + Z95 * sd)]}
    if isinstance(unc, Mapping) and "significant" in unc:
        out["significant"] = bool(unc["significant"])
    return out


def _sd(unc: Any) -> float | None:
    if isinstance(unc, Mapping) and unc.get("ci95"):
        lo, hi = unc["ci95"]
        return max((hi - lo) / (2 * Z95), 1e-12)
    return None


def weighted_mean(values: Sequence[float], sds: Sequence[float]) -> tuple[float, float]:
    """Inverse-variance mean and its standard uncertainty (Birge-scaled when dof > 0).

    ``x = sum(x_i / u_i^2) / sum(1 / u_i^2)``, ``u(x)^2 = 1 / sum(1 / u_i^2)``, ``u`` scaled
    by the Birge ratio ``sqrt(chi^2 / dof)`` when above 1 (GUM F.2.4.5).

    Parameters
    ----------
    values : sequence of float
        The single-feed values (any one unit).
    sds : sequence of float
        Their standard uncertainties (same unit), all positive.

    Returns
    -------
    (float, float)
        The mean and its standard uncertainty, in the unit of ``values``.
    """
    v, s = np.asarray(values, float), np.asarray(sds, float)
    w = 1.0 / s ** 2
    mean = float(np.sum(w * v) / np.sum(w))
    u = float(np.sqrt(1.0 / np.sum(w)))
    if v.size > 1:
        chi2 = float(np.sum(w * (v - mean) ** 2))
        u *= math.sqrt(max(1.0, chi2 / (v.size - 1)))
    return mean, u


def weighted_line(x: Sequence[float], y: Sequence[float], sds: Sequence[float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares ``y = a + b x``: ``([a, b], covariance)`` (Birge-scaled).

    Parameters
    ----------
    x : sequence of float
        Abscissae (e.g. the feed squared [(m/min)^2]).
    y : sequence of float
        Values at ``x``.
    sds : sequence of float
        Standard uncertainties of ``y`` (its unit), all positive.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``[a, b]`` (intercept in the unit of ``y``, slope in that unit per unit of ``x``)
        and their 2 x 2 covariance, scaled by ``chi^2 / dof`` when above 1 (more than two
        points).
    """
    x, y, s = (np.asarray(a, float) for a in (x, y, sds))
    w = 1.0 / s ** 2
    a = np.column_stack([np.ones_like(x), x])
    aw = a * w[:, None]
    cov = np.linalg.inv(a.T @ aw)
    coef = cov @ (aw.T @ y)
    if x.size > 2:
        chi2 = float(np.sum(w * (y - a @ coef) ** 2))
        cov = cov * max(1.0, chi2 / (x.size - 2))
    return coef, cov


def _as_json(result: Any) -> Mapping[str, Any]:
    """An analysis result as its JSON mapping (typed results have ``to_json``)."""
    return result.to_json() if hasattr(result, "to_json") else result


def sweep_key(result: Mapping[str, Any]) -> tuple | None:
    """What makes analyses the same circle: machine, controller, plane, radius, centre, feedback.

    Parameters
    ----------
    result : CircleAnalysis, PathAnalysis or mapping
        An analysis result or its JSON object.

    Returns
    -------
    tuple or None
        ``(machine, controller, plane, radius_mm, center_mm, feedback)`` with the lengths
        rounded to 1e-6 mm, or None when the result is not a diagnosed circle test.
    """
    result = _as_json(result)
    circ = result.get("circle")
    if not circ or not result.get("diagnosis"):
        return None
    md = (result.get("logs") or [{}])[0].get("metadata", {})
    return (md.get("machine"), md.get("controller"), circ.get("plane"),
            round(float(circ["radius_mm"]), 6), tuple(round(float(c), 6)
                                                      for c in circ["center_mm"]),
            md.get("feedback"))


def with_feed_sweep(result: Any, sweep: Mapping[str, Any]) -> Any:
    """``result`` with its ``feed_sweep``.

    Parameters
    ----------
    result : CircleAnalysis or mapping
        An analysis result or its JSON object.
    sweep : mapping
        The joint model of :func:`feed_sweep`.

    Returns
    -------
    CircleAnalysis or dict
        A JSON dict gets the ``feed_sweep`` key; a typed result its ``feed_sweep`` field
        (when the type has one; any other object comes back unchanged).
    """
    if isinstance(result, Mapping):
        return {**result, "feed_sweep": sweep}
    import dataclasses
    if dataclasses.is_dataclass(result) and any(f.name == "feed_sweep"
                                                for f in dataclasses.fields(result)):
        return dataclasses.replace(result, feed_sweep=sweep)
    return result


def group_sweeps(results: Sequence[Mapping[str, Any]]) -> list[list[int]]:
    """Indices of analyses that form a feed sweep (same circle, two or more distinct feeds).

    Parameters
    ----------
    results : sequence of CircleAnalysis, PathAnalysis or mapping
        Analysis results in any order.

    Returns
    -------
    list of list of int
        One list of indices into ``results`` per circle (:func:`sweep_key`) analysed at
        feeds differing by more than ``FEED_MATCH_REL`` (2 %).
    """
    groups: dict[tuple, list[int]] = {}
    results = [_as_json(r) for r in results]
    for i, r in enumerate(results):
        k = sweep_key(r)
        if k is not None:
            groups.setdefault(k, []).append(i)
    out = []
    for idx in groups.values():
        feeds = sorted(float(results[i]["circle"]["feed_mm_min"]) for i in idx)
        distinct = [f for j, f in enumerate(feeds)
                    if j == 0 or f - feeds[j - 1] > FEED_MATCH_REL * f]
        if len(distinct) >= 2:
            out.append(idx)
    return out


def _per_feed(r: Mapping[str, Any]) -> dict[str, Any]:
    """The single-feed figures of one analysis, each ``{"value", "ci95"}``."""
    d = r["diagnosis"]
    u = d.get("uncertainty") or {}
    circ = r["circle"]
    out: dict[str, Any] = {"feed_mm_min": float(circ["feed_mm_min"]),
                           "directions": list(circ["directions"])}
    for key in STATIC_PER_AXIS + ("lateral_play_um", "reversal_spike_um"):
        val = d.get(key) or {}
        unc = u.get(key) or {}
        out[key] = {a: (_fig(val.get(a), _sd(unc.get(a)), unc.get(a))
                        if val.get(a) is not None else None) for a in ("x", "y")}
    for key in STATIC_SCALAR + ("servo_mismatch_ms", "sin2theta_um"):
        out[key] = (_fig(d.get(key), _sd(u.get(key)), u.get(key))
                    if d.get(key) is not None else None)
    rc = d.get("radius_change_um") or {}
    ru = u.get("radius_change_um") or {}
    vals = [v for v in rc.values() if v is not None]
    sds = [_sd(ru.get(k)) for k, v in rc.items() if v is not None]
    if vals and all(s is not None for s in sds):
        out["radius_change_um"] = _fig(float(np.mean(vals)),
                                       float(np.sqrt(np.sum(np.square(sds)))) / len(vals))
    else:
        out["radius_change_um"] = _fig(float(np.mean(vals)), None) if vals else None
    vib = d.get("vibration") or {}
    vu = u.get("vibration") or {}
    out["vibration"] = {
        "frequency_hz": _fig(vib.get("frequency_hz"), _sd(vu.get("frequency_hz")))
        if vib.get("frequency_hz") is not None else None,
        "amplitude_um": _fig(vib.get("amplitude_um"), _sd(vu.get("amplitude_um")),
                             vu.get("amplitude_um"))
        if vib.get("amplitude_um") is not None else None,
        "significant": bool(vib.get("significant"))}
    out["cyclic_wavelength_mm"] = dict(d.get("cyclic_wavelength_mm") or {})
    out["cyclic_significant"] = dict(d.get("cyclic_significant") or {})
    out["periodic_residual"] = d.get("periodic_residual")
    out["feedback"] = d.get("feedback")
    out["not_observable"] = dict(d.get("not_observable") or {})
    return out


def _mean_of(per: list[dict], key: str, axis: str | None = None) -> dict | None:
    vals, sds = [], []
    for p in per:
        e = p.get(key)
        if axis is not None:
            e = (e or {}).get(axis)
        if e is None or e.get("ci95") is None:
            continue
        vals.append(e["value"])
        sds.append((e["ci95"][1] - e["ci95"][0]) / (2 * Z95))
    if not vals:
        return None
    m, s = weighted_mean(vals, sds)
    return _fig(m, s)


def is_significant(fig: Mapping[str, Any] | None) -> bool:
    """Whether a feed-sweep figure's 95 % interval excludes zero.

    Parameters
    ----------
    fig : mapping or None
        A figure of the ``feed_sweep`` section (``value``, ``ci95``).

    Returns
    -------
    bool
        True when ``ci95`` is present and lies wholly above or below 0.
    """
    return bool(fig and fig.get("ci95") and (fig["ci95"][0] > 0 or fig["ci95"][1] < 0))


def _periodic(per: list[dict]) -> dict[str, Any] | None:
    """Vibration (fixed Hz) or cyclic error (fixed mm) from the feeds that show one."""
    pts = []
    for p in per:
        v = (p.get("vibration") or {}).get("frequency_hz")
        if v is not None and (p["vibration"].get("significant")
                              or p.get("periodic_residual")):
            f = v["value"]
            pts.append((p["feed_mm_min"], f, p["feed_mm_min"] / 60.0 / f))
    if len(pts) < 2:
        return None
    fr = [q[1] for q in pts]
    lam = [q[2] for q in pts]
    spread_f = max(fr) / min(fr) - 1.0
    spread_l = max(lam) / min(lam) - 1.0
    if spread_f <= spread_l:
        return {"kind": "vibration", "frequency_hz": float(np.mean(fr)),
                "relative_spread": spread_f, "feeds_mm_min": [q[0] for q in pts]}
    return {"kind": "cyclic", "wavelength_mm": float(np.mean(lam)),
            "relative_spread": spread_l, "feeds_mm_min": [q[0] for q in pts]}


def feed_sweep(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The joint feed model of analyses of one circle at two or more feeds (module docstring).

    Parameters
    ----------
    results : sequence of CircleAnalysis or mapping
        Analysis results (:func:`dbbkit.dbb.analyze.analyze`) of one circle (same
        :func:`sweep_key`); results that are not circle tests are ignored.

    Returns
    -------
    dict
        The ``feed_sweep`` JSON object (module docstring): ``feeds_mm_min``, ``static``,
        ``dynamic``, ``per_feed``, ``periodic_residual``, ``notes``, ``verdict``; every
        figure ``{"value", "ci95"}`` in the unit its name states.

    Raises
    ------
    AnalysisError
        No circle analysis, analyses of different circles, or fewer than two feeds.
    """
    results = [_as_json(r) for r in results]
    results = [r for r in results if sweep_key(r) is not None]
    if not results:
        raise AnalysisError("a feed sweep needs circle analyses")
    keys = {sweep_key(r) for r in results}
    if len(keys) > 1:
        raise AnalysisError("a feed sweep takes analyses of one circle (same machine, "
                            "controller, plane, radius, centre and feedback)")
    per = sorted((_per_feed(r) for r in results), key=lambda p: p["feed_mm_min"])
    feeds = [p["feed_mm_min"] for p in per]
    if len({round(f, 3) for f in feeds}) < 2:
        raise AnalysisError("a feed sweep needs at least two different feeds")
    radius = float(results[0]["circle"]["radius_mm"])
    static: dict[str, Any] = {}
    for key in STATIC_PER_AXIS:
        static[key] = {a: _mean_of(per, key, a) for a in ("x", "y")}
    static["scale_mismatch_ppm"] = _mean_of(per, "scale_mismatch_ppm")
    notes = []
    dynamic: dict[str, Any] = {}
    both = [p for p in per if len(p["directions"]) == 2]
    one = [p for p in per if len(p["directions"]) == 1 and p.get("sin2theta_um")
           and p["sin2theta_um"].get("ci95")]
    if len(both) == len(per):
        static["squareness_urad"] = _mean_of(per, "squareness_urad")
        dynamic["servo_mismatch_ms"] = _mean_of(per, "servo_mismatch_ms")
    elif len(one) >= 2 and len({p["feed_mm_min"] for p in one}) >= 2:
        # sin2 = R alpha / 2 + s (F/60) tau / 2  [um, with R in um and tau in s]
        x = [(1.0 if p["directions"][0] == "ccw" else -1.0) * p["feed_mm_min"] / 60.0
             * 1000.0 / 2.0 for p in one]
        y = [p["sin2theta_um"]["value"] for p in one]
        s = [(p["sin2theta_um"]["ci95"][1] - p["sin2theta_um"]["ci95"][0]) / (2 * Z95)
             for p in one]
        coef, cov = weighted_line(x, y, s)
        to_urad = 2.0 / (radius * 1000.0) * 1e6
        static["squareness_urad"] = _fig(coef[0] * to_urad, math.sqrt(cov[0, 0]) * to_urad)
        dynamic["servo_mismatch_ms"] = _fig(coef[1] * 1e3, math.sqrt(cov[1, 1]) * 1e3)
        notes.append("one direction per feed: squareness and servo mismatch separated by "
                     "their feed dependence (sin 2theta = R alpha/2 + s v tau/2)")
    else:
        static["squareness_urad"] = _mean_of(both, "squareness_urad") if both else None
        dynamic["servo_mismatch_ms"] = _mean_of(both, "servo_mismatch_ms") if both else None
    rc = [(p["feed_mm_min"], p["radius_change_um"]) for p in per
          if p.get("radius_change_um") and p["radius_change_um"].get("ci95")]
    if len({f for f, _ in rc}) >= 2:
        x = [(f / 1000.0) ** 2 for f, _ in rc]
        y = [e["value"] for _, e in rc]
        s = [(e["ci95"][1] - e["ci95"][0]) / (2 * Z95) for _, e in rc]
        coef, cov = weighted_line(x, y, s)
        static["radius_change_um"] = _fig(coef[0], math.sqrt(cov[0, 0]))
        dynamic["radius_change_um_per_mpm2"] = _fig(coef[1], math.sqrt(cov[1, 1]))
    else:
        static["radius_change_um"] = None
        dynamic["radius_change_um_per_mpm2"] = None
    for p in per:  # what a feedback cannot observe stays null in the sweep too
        for src in p.get("not_observable") or {}:
            base = src.rsplit("_", 1)[0] if src.endswith(("_x", "_y")) else src
            for key in list(static):
                if key.startswith(base):
                    if isinstance(static[key], dict) and src.endswith(("_x", "_y")) \
                            and "value" not in static[key]:
                        static[key][src[-1]] = None
                    else:
                        static[key] = None
    out = {"feeds_mm_min": feeds, "static": static, "dynamic": dynamic, "per_feed": per,
           "periodic_residual": _periodic(per), "notes": notes}
    out["verdict"] = verdict(out)
    return out


def verdict(sweep: Mapping[str, Any]) -> str:
    """One line: which errors are geometry (compensate) and which are servo (tune).

    Parameters
    ----------
    sweep : mapping
        The joint model of :func:`feed_sweep` (``static``, ``dynamic``, ``per_feed``).

    Returns
    -------
    str
        The significant geometry errors (to compensate) and servo errors (to tune), each
        with its value and 95 % half-width in its unit.
    """
    st, dy = sweep["static"], sweep["dynamic"]
    geo, servo = [], []

    def add(lst, label, fig, unit, fmt="{:.3g}"):
        if is_significant(fig):
            half = (fig["ci95"][1] - fig["ci95"][0]) / 2
            lst.append(f"{label} {fmt.format(fig['value'])} ± {fmt.format(half)} {unit}")
    add(geo, "squareness", st.get("squareness_urad"), "µrad")
    add(geo, "scale mismatch", st.get("scale_mismatch_ppm"), "ppm")
    fb = [p.get("feedback") for p in sweep.get("per_feed") or []]
    encoder = all(f in (None, "encoder") for f in fb)
    for a in ("x", "y"):
        # a motor encoder does not see mechanical backlash: its reversal step is servo
        # lost motion (friction on the position loop)
        if encoder:
            add(servo, f"lost motion {a} (reversal step seen by the encoder)",
                (st.get("backlash_um") or {}).get(a), "µm")
        else:
            add(geo, f"backlash {a}", (st.get("backlash_um") or {}).get(a), "µm")
        add(geo, f"cyclic error {a}", (st.get("cyclic_error_um") or {}).get(a), "µm")
    add(servo, "servo mismatch", dy.get("servo_mismatch_ms"), "ms")
    add(servo, "radius change", dy.get("radius_change_um_per_mpm2"), "µm/(m/min)²")
    per = sweep.get("periodic_residual") or {}
    if per.get("kind") == "vibration":
        servo.append(f"vibration at {per['frequency_hz']:.3g} Hz")
    elif per.get("kind") == "cyclic":
        geo.append(f"cyclic error of wavelength {per['wavelength_mm']:.3g} mm")
    g = "; ".join(geo) if geo else "none significant"
    s = "; ".join(servo) if servo else "none significant"
    return f"geometry (fix by compensation): {g} | servo (fix by tuning): {s}"
