"""dbbkit: offline motion-accuracy analysis for CNC machine tools.

The library API (everything the CLI does):

- :func:`read_log`, :func:`write_log` -- any supported log format (:mod:`dbbkit.log`)
- :func:`analyze` -- tracking/contour error, ISO 230-4 circular test, diagnosis
- :func:`analyze_ballbar` -- a ballbar capture (:func:`read_capture`, :func:`load_ballbar_test`),
  fused with encoder logs; :func:`feed_sweep` -- one circle at several feeds
- :func:`identify` -- ARX velocity models and friction models -> machine profile
- :func:`design` -- the integrated controller (P, ZPETC, DDOB, CCC, NC, VFF)
- :func:`simulate` -- closed-loop simulation of a built-in or identified machine
- :func:`replay` -- what-if: recorded commands through every controller configuration
- :func:`tune` -- the integrated controller's parameters tuned on recorded tests
- :func:`render_report` -- self-contained HTML report of files; :class:`Report` of objects
- :func:`run_batch` -- folders of logs against a baseline
- :func:`run_pipeline` -- identify, design, replay and report a folder (``dbbkit pipeline``)
- ``format_*`` -- the plain-text summaries the CLI prints (:mod:`dbbkit.report.text`)
"""
from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_API = {
    "ServoLog": "dbbkit.log.model",
    "Metadata": "dbbkit.log.model",
    "read_log": "dbbkit.log.registry",
    "write_log": "dbbkit.log.registry",
    "DbbkitError": "dbbkit.errors",
    "MachineProfile": "dbbkit.ident.profile",
    "load_profile": "dbbkit.ident.profile",
    "builtin_profile": "dbbkit.ident.profile",
    "analyze": "dbbkit.dbb.analyze",
    "analyze_details": "dbbkit.dbb.analyze",
    "analyze_ballbar": "dbbkit.dbb.ballbar",
    "load_ballbar_test": "dbbkit.log.ballbar",
    "read_capture": "dbbkit.log.ballbar_capture",
    "feed_sweep": "dbbkit.dbb.feed_sweep",
    "CircleAnalysis": "dbbkit.dbb.result",
    "PathAnalysis": "dbbkit.dbb.result",
    "analysis_from_json": "dbbkit.dbb.result",
    "group_logs": "dbbkit.dbb.analyze",
    "TestKey": "dbbkit.log.testkey",
    "pair_directions": "dbbkit.log.testkey",
    "file_info": "dbbkit.log.info",
    "IdentificationResult": "dbbkit.ident.identify",
    "ControllerDesign": "dbbkit.control.design",
    "design_to_json": "dbbkit.control.design",
    "design_from_json": "dbbkit.control.design",
    "load_design": "dbbkit.control.design",
    "tune": "dbbkit.sim.tuning",
    "TuningSpace": "dbbkit.control.tune",
    "TuningConstraints": "dbbkit.control.tune",
    "replay_to_folder": "dbbkit.sim.replay_folder",
    "run_pipeline": "dbbkit.pipeline",
    "identify": "dbbkit.ident.identify",
    "design": "dbbkit.control.design",
    "simulate": "dbbkit.sim.simulate",
    "replay": "dbbkit.sim.replay_log",
    "ReplayResult": "dbbkit.sim.replay_result",
    "Configuration": "dbbkit.log.configuration",
    "render_report": "dbbkit.report.html",
    "Report": "dbbkit.report.report",
    "render_ballbar_report": "dbbkit.report.html",
    "run_batch": "dbbkit.batch",
    "format_info": "dbbkit.report.text",
    "format_summary": "dbbkit.report.text",
    "format_feed_sweep": "dbbkit.report.text",
    "format_fusion": "dbbkit.report.text",
    "format_identification": "dbbkit.report.text",
    "format_design": "dbbkit.report.text",
    "format_comparison": "dbbkit.report.text",
    "format_tuning": "dbbkit.report.text",
    "format_batch": "dbbkit.report.text",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:  # PEP 562: keep `import dbbkit` fast
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'dbbkit' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted(__all__)
