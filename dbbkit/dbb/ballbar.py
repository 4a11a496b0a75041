"""A ballbar test from its raw capture: the circle analysis, and fusion with encoder logs.

``analyze_ballbar(capture, test, encoder_logs=())`` reads nothing itself: it locates the
test in the capture (:func:`dbbkit.log.ballbar.locate_test`), builds one circle log per
direction (:func:`dbbkit.log.ballbar.ballbar_logs`), analyses them together like any
circle test (:func:`dbbkit.dbb.analyze.analyze_details`) and, given the encoder log(s) of
the same run, fuses them (:func:`dbbkit.dbb.fusion.fuse`). ``dbbkit analyze ballbar.csv
--ballbar-test TEST.toml [--fuse LOG ...]`` is this function.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from dbbkit._io import json_safe
from dbbkit.dbb.analyze import AnalysisDetails, analyze_details
from dbbkit.dbb.fusion import FusionResult, fuse
from dbbkit.log.ballbar import BallbarTest, Located, ballbar_logs, locate_test
from dbbkit.log.ballbar_capture import BallbarCapture
from dbbkit.log.model import ServoLog

__all__ = ["BallbarAnalysis", "analyze_ballbar"]


@dataclass(frozen=True, eq=False)
class BallbarAnalysis:
    """The circle analysis of a ballbar capture, and its fusion when encoder logs were given.

    ``to_json()`` is the analysis dict of :func:`dbbkit.dbb.analyze.analyze` plus
    ``ballbar_test`` (the description and where the test was found) and, with encoder
    logs, ``fusion`` (:meth:`dbbkit.dbb.fusion.FusionResult.to_json`).

    Attributes
    ----------
    details : dbbkit.dbb.analyze.AnalysisDetails
        The circle analysis of the per-direction logs, with its intermediate arrays.
    logs : tuple of ServoLog
        One circle log per direction built from the capture (positions in mm).
    located : dbbkit.log.ballbar.Located
        Where the test's arcs were found in the capture, and how surely.
    test : dbbkit.log.ballbar.BallbarTest
        The test description (radius, feed, arcs) the capture was read with.
    fusion : dbbkit.dbb.fusion.FusionResult or None
        The fusion with the encoder logs; None without them.
    """

    details: AnalysisDetails
    logs: tuple[ServoLog, ...]
    located: Located
    test: BallbarTest
    fusion: FusionResult | None = None

    def to_json(self) -> dict[str, Any]:
        """The JSON form written by ``dbbkit analyze --json`` for a ballbar capture.

        Returns
        -------
        dict
            The analysis keys plus ``ballbar_test`` (times in s) and, fused, ``fusion``.
        """
        out = self.details.result.to_json()
        out["ballbar_test"] = json_safe({
            **self.test.to_json(),
            "located": {"how": self.located.how, "uncertainty_s": self.located.uncertainty_s,
                        "first_lead_in_s": self.located.schedule[0].lead_in_s,
                        "data_arcs_s": {d.direction: [d.data_start_s, d.data_stop_s]
                                        for d in self.located.schedule},
                        "stretches_s": [list(s) for s in self.located.stretches]}})
        if self.fusion is not None:
            out["fusion"] = json_safe(self.fusion.to_json())
        return out


def analyze_ballbar(capture: BallbarCapture, test: BallbarTest,
                    encoder_logs: Sequence[ServoLog] = (), *, allow_partial_arc: bool = False
                    ) -> BallbarAnalysis:
    """Analyse a ballbar capture with its test description, fused with encoder logs if given.

    Parameters
    ----------
    capture : BallbarCapture
        The raw ballbar capture (length deviation over time).
    test : BallbarTest
        The test description (radius [mm], feed [mm/min], overshoot and data arcs [deg]).
    encoder_logs : sequence of ServoLog
        Encoder (feedback) logs of the same run to fuse with the capture; empty: no fusion.
    allow_partial_arc : bool
        Evaluate less than 360 degrees (implied when the test's data arc is shorter).

    Returns
    -------
    BallbarAnalysis
        The analysis, the logs built, where the test was found, and the fusion.

    Raises
    ------
    DbbkitError
        The arcs cannot be located, or the analysis or the fusion fails (see
        :func:`~dbbkit.log.ballbar.locate_test`, :func:`~dbbkit.dbb.fusion.fuse`).
    """
    loc = locate_test(capture, test)
    logs = ballbar_logs(capture, test, located=loc)
    det = analyze_details(logs, allow_partial_arc=allow_partial_arc or test.data_deg < 360)
    fused = None
    if encoder_logs:
        fused = fuse(capture, test, list(encoder_logs), located=loc,
                     allow_partial_arc=allow_partial_arc or test.data_deg < 360)
    return BallbarAnalysis(det, tuple(logs), loc, test, fused)
