"""What a replay produces: :class:`ReplayResult`, :class:`ConfigurationRun`, :class:`Validation`.

Plain records of objects (simulated logs, analyses, the design); their JSON form is
written only by the comparison schema (:mod:`dbbkit.sim.comparison`).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dbbkit.control.design import ControllerDesign
from dbbkit.dbb.result import CircleAnalysis, PathAnalysis
from dbbkit.ident.recorded_gains import RecordedGains
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import ServoLog

__all__ = ["ReferenceInfo", "ConfigurationRun", "Validation", "ReplayResult"]


@dataclass(frozen=True)
class ReferenceInfo:
    """How the reference of a replay was obtained from the recorded command.

    Attributes
    ----------
    smoothed : bool
        The command was low-passed (:func:`dbbkit.sim.conditioning.prepare_reference`).
    quantum_mm : float or None
        The command's quantum [mm] (largest over the axes; None if not quantised).
    smooth_hz : float or None
        Cut-off of the zero-phase low-pass [Hz] (None when not smoothed).
    feedback_quantum_mm : float or None
        The recorded feedback's quantum [mm], the replayed encoder's resolution (None
        when not quantised).
    """

    smoothed: bool
    quantum_mm: float | None
    smooth_hz: float | None
    feedback_quantum_mm: float | None = None

    @classmethod
    def from_info(cls, info: Mapping[str, Any],
                  feedback_quantum_mm: float | None = None) -> "ReferenceInfo":
        """The record of :func:`~dbbkit.sim.conditioning.prepare_reference`'s ``info``.

        Parameters
        ----------
        info : mapping
            ``smoothed``, ``quantum_mm`` [mm], ``smooth_hz`` [Hz].
        feedback_quantum_mm : float, optional
            The feedback quantum [mm].

        Returns
        -------
        ReferenceInfo
            The record (``feedback_quantum_mm`` as given).
        """
        return cls(bool(info["smoothed"]), info["quantum_mm"], info["smooth_hz"],
                   feedback_quantum_mm)


@dataclass(frozen=True, eq=False)
class ConfigurationRun:
    """One configuration replayed: the simulated log, its analysis and its metrics.

    Attributes
    ----------
    configuration : Configuration
        The configuration replayed (its ``name``, e.g. ``'P+ZPETC'``, is
        :attr:`controller`).
    log : ServoLog
        The simulated log.
    analysis : CircleAnalysis or PathAnalysis
        Its analysis (:func:`dbbkit.dbb.analyze.analyze`).
    metrics : dict metric -> float or None
        The comparison metrics of the analysis, in the unit their name ends in (µm).
    """

    configuration: Configuration
    log: ServoLog
    analysis: CircleAnalysis | PathAnalysis
    metrics: dict[str, float | None]

    @property
    def controller(self) -> str:
        """Canonical name of the configuration."""
        return self.configuration.name


@dataclass(frozen=True, eq=False)
class Validation:
    """The recorded configuration replayed and compared with the recording.

    :mod:`dbbkit.sim.validation` computes it (the thresholds and the rule).

    Attributes
    ----------
    configuration : Configuration
        The recorded configuration (its name is :attr:`controller`).
    gains : str
        ``'recorded'`` (gains fitted from the log) or ``'design'``.
    fitted_gains : dict axis -> RecordedGains, or None
        The fit of :func:`dbbkit.ident.recorded_gains.fit_recorded_gains`.
    nrmse : dict axis -> float
        Normalised RMS difference of the replayed and recorded tracking errors.
    max_contour_recorded_um, max_contour_replayed_um : float or None
        Max contour error of the recording and of its replay [µm].
    max_contour_diff_um, rms_contour_diff_um : float or None
        Replayed minus recorded max and RMS contour error [µm].
    ok : bool
        False when the model does not explain the recording.
    reasons : tuple of str
        Why it is not ok (empty when ok).
    run : ConfigurationRun
        The replay of the recorded configuration.
    metrics_ci95 : mapping metric -> [lo, hi] or None, or None
        95 % interval of the run's metrics (None without plant draws).
    recorded_within_ci95 : bool or None
        Whether the recorded max contour error lies inside its interval.
    """

    configuration: Configuration
    gains: str
    fitted_gains: Mapping[str, RecordedGains] | None
    nrmse: dict[str, float]
    max_contour_recorded_um: float | None
    max_contour_replayed_um: float | None
    max_contour_diff_um: float | None
    rms_contour_diff_um: float | None
    ok: bool
    reasons: tuple[str, ...]
    run: ConfigurationRun
    #: metric -> [lo, hi] of the replayed recorded configuration (None without draws)
    metrics_ci95: Mapping[str, list[float] | None] | None = None
    #: whether the recorded max contour error lies inside its interval
    recorded_within_ci95: bool | None = None

    @property
    def controller(self) -> str:
        """Canonical name of the recorded configuration."""
        return self.configuration.name

    @property
    def fit_percent(self) -> dict[str, float]:
        """``100 (1 - nrmse)`` per axis [%]."""
        return {a: 100.0 * (1.0 - v) for a, v in self.nrmse.items()}


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """Everything one replay produced.

    Attributes
    ----------
    name : str
        The recorded log's file name (or ``log<k>``).
    source : ServoLog
        The recorded log.
    recorded_controller : str or None
        Canonical name of the recorded configuration (metadata ``controller``; the raw
        text when it is not a configuration dbbkit can simulate).
    recorded : CircleAnalysis, PathAnalysis or None
        Analysis of the recorded log (None when it has no feedback).
    recorded_metrics : dict or None
        Its comparison metrics [µm].
    runs : mapping controller -> ConfigurationRun
        The predictions, in the order asked for.
    validation : Validation or None
        None when the recorded configuration is unknown or the log has no feedback.
    design : ControllerDesign
        The design of the predicted configurations.
    reference : ReferenceInfo
        How the reference was prepared.
    design_kind : str
        How the design was obtained: ``'design(profile)'``, ``'recorded-gains'`` or
        ``'given'``.
    notes : tuple of str
        What a reader of the result must know (smoothing, missing validation...).
    intervals : mapping controller -> metric -> [lo, hi] or None
        95 % prediction intervals (:func:`dbbkit.sim.replay_log.prediction_intervals`).
    validation_interval : mapping metric -> [lo, hi] or None, or None
        The same for the validation run.
    heldout_error : mapping metric -> float or None, or None
        Held-out prediction error of the validation run: replayed - recorded.
    recorded_configuration : Configuration or None
        The recorded configuration (None when the log names none or one dbbkit cannot
        simulate).
    """

    name: str
    source: ServoLog
    recorded_controller: str | None
    recorded: CircleAnalysis | PathAnalysis | None
    recorded_metrics: dict[str, float | None] | None
    runs: Mapping[str, ConfigurationRun]
    validation: Validation | None
    design: ControllerDesign
    reference: ReferenceInfo
    design_kind: str
    notes: tuple[str, ...] = field(default=())
    #: controller -> metric -> [lo, hi] (prediction intervals)
    intervals: Mapping[str, Mapping[str, list[float] | None]] = field(default_factory=dict)
    #: the same for the validation run (the recorded configuration)
    validation_interval: Mapping[str, list[float] | None] | None = None
    #: held-out prediction error of the validation run: metric -> replayed - recorded
    heldout_error: Mapping[str, float | None] | None = None
    recorded_configuration: Configuration | None = None

    @property
    def analyses(self) -> dict[str, CircleAnalysis | PathAnalysis]:
        """controller -> analysis of its simulated log."""
        return {c: r.analysis for c, r in self.runs.items()}
