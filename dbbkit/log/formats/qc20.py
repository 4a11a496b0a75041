"""QC20-W open capture as a log format: ``ballbar.csv`` sniffed by its header row.

The capture and its checks are :mod:`dbbkit.log.ballbar_capture`; a length record becomes
a circle log only with its test description (:mod:`dbbkit.log.ballbar`): the one given, or
``ballbar_test.toml`` beside the capture, which is how :func:`dbbkit.read_log`, the report
and batch read it (one log holding every direction of the test).
"""
from __future__ import annotations

from pathlib import Path

from dbbkit.errors import LogValidationError
from dbbkit.log.ballbar import load_ballbar_test, whole_test_log
from dbbkit.log.ballbar_capture import (HEADER, SCHEMA, TEST_TOML, BallbarCapture,  # noqa: F401
                                        read_capture, sniff, write_capture)
from dbbkit.log.logformat import LogFormat
from dbbkit.log.model import ServoLog


def read(path: Path, *, ballbar_test: str | Path | None = None) -> ServoLog:
    """The registry reader: the whole test as one circle log (every direction in it).

    The test description is ``ballbar_test`` or, when not given, ``ballbar_test.toml``
    beside the capture (:func:`dbbkit.log.ballbar.whole_test_log`).

    Parameters
    ----------
    path : pathlib.Path
        The ``ballbar.csv`` capture (with ``capture.json`` beside it).
    ballbar_test : str or pathlib.Path, optional
        The test description TOML.

    Returns
    -------
    ServoLog
        The whole test as a circle log, positions in mm.

    Raises
    ------
    LogValidationError
        No test description, or the test cannot be located in the capture.
    LogParseError
        A malformed capture or description.
    """
    if ballbar_test is None:
        cand = path.parent / TEST_TOML
        if not cand.is_file():
            raise LogValidationError(
                f"a QC20-W capture records length only; it needs the test description: pass "
                f"--ballbar-test TEST.toml, or put {TEST_TOML} beside it", path=path,
                field=TEST_TOML)
        ballbar_test = cand
    return whole_test_log(read_capture(path), load_ballbar_test(ballbar_test))


#: this module's entry in the registry's table (:data:`dbbkit.log.registry.BUILTIN`)
FORMAT = LogFormat("qc20", (".csv",), sniff, read, None,
                   "QC20-W ballbar capture: ballbar.csv (sample_index,time_s,length_delta_um,"
                   "host_rx_elapsed_s) beside capture.json")
