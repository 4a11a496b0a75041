"""Replay: what each controller configuration would do on a machine, from a recorded test.

The replay's public API, gathered from the modules that each own one part of it
(docs/replay.md explains the method):

==========================================  ===============================================
:mod:`dbbkit.sim.conditioning`              the reference from a recorded (quantised)
                                            command: :func:`prepare_reference`
:mod:`dbbkit.ident.recorded_gains`          the recorded P/P+VFF gains from the log:
                                            :func:`fit_recorded_gains`
:mod:`dbbkit.control.variants`              designs with given gains
                                            (:func:`design_with_gains`) and the
                                            :class:`~dbbkit.control.variants.DesignCache`
:mod:`dbbkit.sim.replay_inputs`             input checks, the recorded configuration,
                                            the identified plant of a log
:mod:`dbbkit.sim.replay_log`                :func:`replay` of one log and its
                                            :func:`prediction_intervals`
:mod:`dbbkit.sim.validation`                the recorded configuration replayed against
                                            the recording (:data:`NRMSE_MAX`...)
:mod:`dbbkit.dbb.metric_registry`           the compared metrics of an analysis
                                            (``comparison_values``, here
                                            :func:`metrics_of`)
:mod:`dbbkit.sim.replay_result`             :class:`ReplayResult`,
                                            :class:`ConfigurationRun`, :class:`Validation`
:mod:`dbbkit.sim.comparison`                the comparison.json schema
                                            (:func:`comparison_entry`,
                                            :func:`build_comparison`)
:mod:`dbbkit.sim.replay_folder`             :func:`replay_to_folder`, what
                                            ``dbbkit replay`` does
:mod:`dbbkit.sim.replay_case`               fast replays for the tuner and the intervals
                                            (:func:`replay_case`, :func:`noise_levels`)
==========================================  ===============================================

Every name below stays importable from here.
"""
from __future__ import annotations

# noqa: F401 throughout: the names the module had before it was split stay importable
from dbbkit.control.variants import design_with_gains  # noqa: F401
from dbbkit.dbb.metric_registry import comparison_names, comparison_values
from dbbkit.ident.recorded_gains import GAIN_FIT_MAX_RESIDUAL, fit_recorded_gains  # noqa: F401
from dbbkit.sim.comparison import (CONVENTIONS, REPLAY_VERSION, build_comparison,  # noqa: F401
                                   comparison_entry, improvement)
from dbbkit.sim.conditioning import (MIN_QUANTUM_MM, SMOOTH_HZ, SMOOTH_ORDER,  # noqa: F401
                                     command_quantum_mm, prepare_reference)
from dbbkit.sim.replay_case import noise_levels, replay_case  # noqa: F401
from dbbkit.sim.replay_folder import replay_to_folder  # noqa: F401
from dbbkit.sim.replay_log import prediction_intervals, replay  # noqa: F401
from dbbkit.sim.replay_result import ConfigurationRun, ReplayResult, Validation  # noqa: F401
from dbbkit.sim.validation import CONTOUR_DIFF_ABS_UM, CONTOUR_DIFF_REL, NRMSE_MAX  # noqa: F401

__all__ = ["replay", "replay_to_folder", "ReplayResult",
           "ConfigurationRun", "Validation", "prepare_reference", "command_quantum_mm",
           "fit_recorded_gains", "comparison_entry", "METRICS", "NRMSE_MAX",
           "CONTOUR_DIFF_ABS_UM", "CONTOUR_DIFF_REL", "SMOOTH_HZ"]

#: the comparison metrics of an analysis (:func:`dbbkit.dbb.metric_registry.comparison_values`)
metrics_of = comparison_values
#: their names for given axes (:func:`dbbkit.dbb.metric_registry.comparison_names`)
metric_names = comparison_names
#: the comparison metrics of an XY test
METRICS = tuple(comparison_names(("x", "y")))
