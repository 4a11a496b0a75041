"""The comparison.json schema: replay results as JSON.

:func:`comparison_entry` turns one :class:`~dbbkit.sim.replay_result.ReplayResult` into a
``logs[]`` entry, :func:`build_comparison` a set of them into the whole document that
:func:`dbbkit.sim.replay_folder.replay_to_folder` writes (the only place replay results
become JSON). Layout (DESIGN.md keys; add keys, never rename)::

    {"dbbkit_replay": 1, "dbbkit_version": str,
     "profile": {"machine": str, "sample_period_s": float, "lead_mm": float},
     "design": "design(profile)" | "recorded-gains" | "given",
     "controllers": [str, ...],                 # the configurations replayed
     "metrics": ["tracking_x_max_um", "tracking_x_rms_um", "tracking_y_max_um",
                 "tracking_y_rms_um", "contour_max_um", "contour_rms_um", "G_um",
                 "reversal_um"],
     "baseline": "recorded",
     "conventions": {"pct_of_before": "100 (before - after) / before ...",
                     "pct_of_after": "100 (before - after) / after ..."},
     "validation_thresholds": {"nrmse_max": 0.25, "contour_diff_abs_um": 3.0,
                               "contour_diff_rel": 0.25},
     "logs": [{"name": str, "path": str|null, "sha256": str|null, "samples": int,
               "metadata": {...}, "recorded_controller": str|null,
               "reference": {"smoothed": bool, "quantum_mm": float|null,
                             "smooth_hz": float|null, "feedback_quantum_mm": float|null},
               "recorded": {metric: float|null} | null,
               "validation": {"controller": str, "gains": "recorded"|"design",
                              "fitted_gains": {axis: {"kp_rpm_per_mm", "vff_rpm_per_mm_s",
                                               "residual_rms_rpm"}} | null,
                              "nrmse": {axis: float}, "fit_percent": {axis: float},
                              "max_contour_recorded_um", "max_contour_replayed_um",
                              "max_contour_diff_um", "rms_contour_diff_um",
                              "ok": bool, "reasons": [str], "metrics": {metric: float},
                              "metrics_ci95": {metric: [lo, hi] | null} | null,
                              "recorded_within_ci95": bool | null,
                              "files": {"log": str, "analysis": str}} | null,
               "heldout_error": {metric: float | null} | null,   # validation - recorded
               "configurations": {controller: {
                    "metrics": {metric: float|null},
                    "metrics_ci95": {metric: [lo, hi] | null} | null,
                    "improvement_percent": {metric: {"pct_of_before": float|null,
                                                     "pct_of_after": float|null}},
                    "improvement_vs_replayed_percent": {...same, before = the replay
                                                       of the recorded configuration},
                    "files": {"log": str, "analysis": str}}},
               "notes": [str]}],
     "tables": {...}}                            # dbbkit.sim.tables.paper_tables

``metrics_ci95`` are 95 % prediction intervals
(:func:`dbbkit.sim.replay_log.prediction_intervals`: draws of the identified parameters,
encoder-grid phase and noise seed, widened by the held-out error);
the validation flag counts the max-contour difference from the nearer end of the
validation run's interval. ``heldout_error`` is the validation run's replayed minus
recorded value per metric: the prediction error on a test not used for identification.
Metric values are in the unit their name ends in; ``G_um`` is the ISO 230-4 circular
deviation with the least-squares centre (``circle.G_lsc_um`` of the log's direction;
``null`` for paths that are not circles); ``reversal_um`` is the friction signature at the
axis reversals, the larger over the axes of ``|diagnosis.backlash_um| +
|diagnosis.reversal_spike_um|`` (``null`` without a diagnosis). ``improvement_percent``
compares each configuration's *prediction* with the *measured* recording (the paper's
"before" is the existing controller); ``improvement_vs_replayed_percent`` compares it
with the replay of the recorded configuration on the same model, which cancels part of
the model error. A value is ``null`` when a denominator is 0 or a metric is missing. File
paths are relative to the output folder: ``<log stem>/<controller slug>.mcap`` and
``.json`` (slug: ``+`` -> ``-``), the validation run as ``<log stem>/recorded-<slug>.mcap``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from dbbkit._io import json_safe, sha256_file
from dbbkit.dbb.metric_registry import comparison_names
from dbbkit.ident.profile import MachineProfile
from dbbkit.ident.recorded_gains import RecordedGains
from dbbkit.log.model import AXES
from dbbkit.sim.replay_result import ReferenceInfo, ReplayResult, Validation
from dbbkit.sim.tables import paper_tables
from dbbkit.sim.validation import CONTOUR_DIFF_ABS_UM, CONTOUR_DIFF_REL, NRMSE_MAX

__all__ = ["REPLAY_VERSION", "CONVENTIONS", "improvement", "gains_entry", "reference_entry",
           "validation_entry", "comparison_entry", "build_comparison"]

#: ``dbbkit_replay`` of the document
REPLAY_VERSION = 1

#: the two percentage conventions of ``improvement_percent`` (NOTES.md pitfall 11)
CONVENTIONS = {
    "pct_of_before": "100 * (before - after) / before: the paper's 'reduced by 60 %' "
                     "(at most 100; negative = worse)",
    "pct_of_after": "100 * (before - after) / after: the paper's 'reduced by 135 %' "
                    "(unbounded; negative = worse)",
}


def improvement(before: float | None, after: float | None) -> dict[str, float | None]:
    """Both of the paper's percentage conventions (NOTES.md pitfall 11).

    ``pct_of_before = 100 (before - after) / before`` and
    ``pct_of_after = 100 (before - after) / after``; None where undefined. For the
    paper's DBB result 22.2 -> 8.2 um these are 63 % and 171 %.

    Parameters
    ----------
    before, after : float or None
        A metric before and after the change (any unit, the same for both).

    Returns
    -------
    dict
        ``pct_of_before`` and ``pct_of_after`` [%], None where undefined.
    """
    if before is None or after is None:
        return {"pct_of_before": None, "pct_of_after": None}
    d = float(before) - float(after)
    return {"pct_of_before": 100.0 * d / before if before != 0 else None,
            "pct_of_after": 100.0 * d / after if after != 0 else None}


def _improvements(before: Mapping[str, float | None] | None,
                  after: Mapping[str, float | None]) -> dict[str, dict[str, float | None]]:
    return {m: improvement(None if before is None else before.get(m), v)
            for m, v in after.items()}


def gains_entry(gains: RecordedGains) -> dict[str, float]:
    """One axis of ``validation.fitted_gains``.

    Parameters
    ----------
    gains : RecordedGains
        The fitted gains of one axis.

    Returns
    -------
    dict
        ``kp_rpm_per_mm`` [rpm/mm], ``vff_rpm_per_mm_s`` [rpm/(mm/s)],
        ``residual_rms_rpm`` [rpm], ``relative_residual``.
    """
    return {"kp_rpm_per_mm": gains.kp_rpm_per_mm, "vff_rpm_per_mm_s": gains.vff_rpm_per_mm_s,
            "residual_rms_rpm": gains.residual_rms_rpm,
            "relative_residual": gains.relative_residual}


def reference_entry(reference: ReferenceInfo, design_kind: str) -> dict[str, Any]:
    """The ``reference`` object of a ``logs[]`` entry.

    Parameters
    ----------
    reference : ReferenceInfo
        How the reference was prepared.
    design_kind : str
        How the design was obtained.

    Returns
    -------
    dict
        ``smoothed``, ``quantum_mm`` [mm], ``smooth_hz`` [Hz], ``feedback_quantum_mm``
        [mm], ``design``.
    """
    return {"smoothed": reference.smoothed, "quantum_mm": reference.quantum_mm,
            "smooth_hz": reference.smooth_hz,
            "feedback_quantum_mm": reference.feedback_quantum_mm, "design": design_kind}


def validation_entry(validation: Validation) -> dict[str, Any]:
    """The ``validation`` object of a ``logs[]`` entry, without its ``files``.

    Parameters
    ----------
    validation : Validation
        The validation of one replay.

    Returns
    -------
    dict
        The keys of the module docstring's ``validation`` (errors in µm).
    """
    v = validation
    return {"controller": v.controller, "gains": v.gains,
            "fitted_gains": None if v.fitted_gains is None else
            {a: gains_entry(g) for a, g in v.fitted_gains.items()},
            "nrmse": dict(v.nrmse),
            "fit_percent": v.fit_percent,
            "max_contour_recorded_um": v.max_contour_recorded_um,
            "max_contour_replayed_um": v.max_contour_replayed_um,
            "max_contour_diff_um": v.max_contour_diff_um,
            "rms_contour_diff_um": v.rms_contour_diff_um,
            "ok": v.ok, "reasons": list(v.reasons),
            "metrics": dict(v.run.metrics),
            "metrics_ci95": None if v.metrics_ci95 is None else dict(v.metrics_ci95),
            "recorded_within_ci95": v.recorded_within_ci95}


def comparison_entry(result: ReplayResult, files: Mapping[str, Mapping[str, str]] | None = None
                     ) -> dict[str, Any]:
    """The ``logs[]`` entry of comparison.json for one replay (module docstring).

    Parameters
    ----------
    result : ReplayResult
        One replay.
    files : mapping, optional
        controller (or ``'__validation__'``) -> ``{'log': path, 'analysis': path}``, the
        files written for its runs, relative to the output folder.

    Returns
    -------
    dict
        The entry (metrics in µm, improvements in %).
    """
    files = files or {}
    base = result.recorded_metrics
    vbase = result.validation.run.metrics if result.validation is not None else None
    confs = {}
    for c, r in result.runs.items():
        confs[c] = {"metrics": dict(r.metrics),
                    "metrics_ci95": {m: (result.intervals.get(c) or {}).get(m)
                                     for m in r.metrics} if result.intervals else None,
                    "improvement_percent": _improvements(base, r.metrics),
                    "improvement_vs_replayed_percent": _improvements(vbase, r.metrics)
                    if vbase is not None else None,
                    "files": dict(files.get(c, {}))}
    val = None
    if result.validation is not None:
        val = {**validation_entry(result.validation), "files": dict(files.get("__validation__", {}))}
    src = result.source
    return {"name": result.name, "path": src.source_path,
            "sha256": src.sha256 or sha256_file(src.source_path),
            "samples": src.n_samples, "metadata": src.metadata.to_mapping(),
            "recorded_controller": result.recorded_controller,
            "reference": reference_entry(result.reference, result.design_kind),
            "recorded": base, "validation": val,
            "heldout_error": None if result.heldout_error is None else
            dict(result.heldout_error),
            "configurations": confs, "notes": list(result.notes)}


def build_comparison(results: Sequence[ReplayResult], profile: MachineProfile, *,
                     files: Sequence[Mapping[str, Mapping[str, str]]] | None = None,
                     design_kind: str | None = None) -> dict[str, Any]:
    """The whole comparison.json object for a set of replays (module docstring).

    Parameters
    ----------
    results : sequence of ReplayResult
        The replays, in the order of ``logs``.
    profile : MachineProfile
        The profile they were replayed with.
    files : sequence of mappings, optional
        Per result, as :func:`comparison_entry`'s ``files``.
    design_kind : str, optional
        ``design``; default: how the first result's design was obtained.

    Returns
    -------
    dict
        The JSON-safe document, with ``tables`` (:func:`dbbkit.sim.tables.paper_tables`).
    """
    from dbbkit import __version__
    axes = sorted({a for r in results for a in r.source.axes if a in r.design.axes},
                  key=AXES.index)
    controllers = list(dict.fromkeys(c for r in results for c in r.runs))
    entries = [comparison_entry(r, None if files is None else files[i])
               for i, r in enumerate(results)]
    out = {"dbbkit_replay": REPLAY_VERSION, "dbbkit_version": __version__,
           "profile": {"machine": profile.machine, "sample_period_s": profile.sample_period_s,
                       "lead_mm": profile.lead_mm},
           "design": design_kind or (results[0].design_kind if results else None),
           "controllers": controllers, "metrics": comparison_names(axes or ("x", "y")),
           "baseline": "recorded", "conventions": dict(CONVENTIONS),
           "validation_thresholds": {"nrmse_max": NRMSE_MAX,
                                     "contour_diff_abs_um": CONTOUR_DIFF_ABS_UM,
                                     "contour_diff_rel": CONTOUR_DIFF_REL},
           "logs": entries}
    out["tables"] = paper_tables(out)
    return json_safe(out)

