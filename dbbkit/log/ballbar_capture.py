"""QC20-W open capture (``ballbar.csv`` beside ``capture.json``): a ballbar's raw length record.

The reader and writer of the capture itself; the format module
:mod:`dbbkit.log.formats.qc20` sniffs it and reads it as a circle log.

The open capture tools for the Renishaw QC20-W ballbar write two files into one folder::

    ballbar.csv      sample_index,time_s,length_delta_um,host_rx_elapsed_s
                     0,0.000,1503.21,0.0213
                     ...
    capture.json     {"schema": "qc20_capture_v1", "nominal_sample_rate_hz": 1000.0,
                      "downsampling_factor": 1, "sample_count": 40000, ...}

``sample_index`` counts the bar's samples (gaps are dropped samples), ``time_s =
sample_index / nominal_sample_rate_hz`` (the bar's clock), ``length_delta_um`` the bar's
relative length change [µm] (longer is positive) and ``host_rx_elapsed_s`` the host's
receive time (radio latency and jitter included; kept, not used for timing).

The file is sniffed by its header row. It holds no angle: a length record becomes circle
logs only with a test description (:mod:`dbbkit.log.ballbar`): ``dbbkit analyze
ballbar.csv --ballbar-test TEST.toml``, or a ``ballbar_test.toml`` beside the capture,
which is how :func:`dbbkit.read_log`, the report and batch read it (one log holding every
direction of the test).

Checks on read (each failure names the file and the line or field): ``capture.json``
present, valid JSON, ``schema`` = ``qc20_capture_v1``, ``nominal_sample_rate_hz`` > 0,
``downsampling_factor`` a positive integer; the CSV's four columns numeric and finite,
``sample_index`` integral and strictly increasing, ``time_s`` equal to ``sample_index /
nominal_sample_rate_hz`` (to a quarter sample); a sample count in ``capture.json``
(``sample_count``, ``samples`` or ``n_samples``) equal to the number of rows.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError, LogValidationError
from dbbkit.log.formats._text import rescan
from dbbkit.log.formats.dbbcsv import _fast

COLUMNS = ("sample_index", "time_s", "length_delta_um", "host_rx_elapsed_s")
HEADER = ",".join(COLUMNS)
SCHEMA = "qc20_capture_v1"
CAPTURE_JSON = "capture.json"
TEST_TOML = "ballbar_test.toml"
COUNT_KEYS = ("sample_count", "samples", "n_samples")
#: ``time_s`` may differ from ``sample_index / rate`` by this fraction of a sample
TIME_TOLERANCE_SAMPLES = 0.25

__all__ = ["BallbarCapture", "read_capture", "write_capture", "sniff", "HEADER", "SCHEMA"]


@dataclass(frozen=True, eq=False)
class BallbarCapture:
    """One QC20-W capture: the four columns and ``capture.json``.

    Attributes
    ----------
    sample_index : ndarray of int64
        The bar's sample counter (a gap is a dropped sample).
    time_s : ndarray
        The bar's clock [s] (``sample_index / nominal_sample_rate_hz``).
    length_delta_um : ndarray
        Relative length change of the bar [µm].
    host_rx_elapsed_s : ndarray
        Host receive time [s].
    nominal_sample_rate_hz : float
        The bar's sample rate [Hz] (``capture.json``).
    downsampling_factor : int
        Samples of the bar per recorded sample (``capture.json``).
    info : mapping
        ``capture.json`` as read.
    path : str or None
        The ``ballbar.csv`` read.
    """

    sample_index: np.ndarray
    time_s: np.ndarray
    length_delta_um: np.ndarray
    host_rx_elapsed_s: np.ndarray
    nominal_sample_rate_hz: float
    downsampling_factor: int = 1
    info: Mapping[str, Any] = field(default_factory=dict)
    path: str | None = None

    @property
    def n_samples(self) -> int:
        """Samples in the capture."""
        return int(self.time_s.size)

    @property
    def sample_period_s(self) -> float:
        """Nominal sample period, ``1 / nominal_sample_rate_hz`` [s]."""
        return 1.0 / self.nominal_sample_rate_hz

    @property
    def dropped_samples(self) -> int:
        """Samples missing from the index sequence (gaps in ``sample_index``)."""
        if self.sample_index.size < 2:
            return 0
        return int(self.sample_index[-1] - self.sample_index[0] + 1 - self.sample_index.size)


def sniff(head: bytes, path: Path) -> bool:
    """True when the first line is exactly the QC20-W capture header.

    Parameters
    ----------
    head : bytes
        The file's first bytes (a UTF-8 byte-order mark is skipped).
    path : pathlib.Path
        The file (unused: the header alone decides; the registry's sniff signature).

    Returns
    -------
    bool
        Whether the file is a QC20-W ``ballbar.csv``.
    """
    text = head.lstrip(b"\xef\xbb\xbf")
    first = text.split(b"\n", 1)[0].rstrip(b"\r").strip()
    return first.replace(b" ", b"") == HEADER.encode()


def _load_info(path: Path) -> dict[str, Any]:
    jpath = path.parent / CAPTURE_JSON
    if not jpath.is_file():
        raise LogValidationError(f"no {CAPTURE_JSON} beside it: a QC20-W capture is "
                                 f"{path.name} with {CAPTURE_JSON} (schema '{SCHEMA}') in the "
                                 f"same folder", path=path, field=CAPTURE_JSON)
    try:
        info = json.loads(jpath.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise LogParseError("not UTF-8 text", path=jpath) from None
    except json.JSONDecodeError as exc:
        raise LogParseError(f"not valid JSON: {exc.msg}", path=jpath, line=exc.lineno) from None
    except OSError as exc:
        raise LogParseError(f"cannot read: {exc.strerror or exc}", path=jpath) from None
    if not isinstance(info, dict):
        raise LogParseError("must hold a JSON object", path=jpath)
    schema = info.get("schema")
    if schema != SCHEMA:
        raise LogValidationError(f"schema must be '{SCHEMA}', got {str(schema)[:40]!r}",
                                 path=jpath, field="schema")
    rate = info.get("nominal_sample_rate_hz")
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) \
            or rate <= 0:
        raise LogValidationError(f"nominal_sample_rate_hz must be a number > 0, got "
                                 f"{str(rate)[:40]!r}", path=jpath,
                                 field="nominal_sample_rate_hz")
    ds = info.get("downsampling_factor", 1)
    if isinstance(ds, bool) or not isinstance(ds, (int, float)) or ds != int(ds) or ds < 1:
        raise LogValidationError(f"downsampling_factor must be a positive integer, got "
                                 f"{str(ds)[:40]!r}", path=jpath, field="downsampling_factor")
    return info


def read_capture(path: str | Path) -> BallbarCapture:
    """Read ``ballbar.csv`` and the ``capture.json`` beside it (module docstring checks).

    Parameters
    ----------
    path : str or pathlib.Path
        The ``ballbar.csv`` file.

    Returns
    -------
    BallbarCapture
        The columns (time [s], length change [µm]) and ``capture.json``.

    Raises
    ------
    LogParseError, LogValidationError
        Missing or bad ``capture.json``, a bad header, a non-numeric or non-finite value
        (with its line), a non-increasing index, a time base that does not match the
        index, a row count that disagrees with ``capture.json``.
    """
    path = Path(path)
    info = _load_info(path)
    rate = float(info["nominal_sample_rate_hz"])
    data = path.read_bytes()
    start = 3 if data.startswith(b"\xef\xbb\xbf") else 0
    nl = data.find(b"\n", start)
    header = data[start:nl if nl >= 0 else len(data)].decode("utf-8", errors="replace")
    if not sniff(data[:nl + 1 if nl >= 0 else len(data)], path):
        raise LogParseError(f"header must be {HEADER!r}, got {header.strip()[:80]!r}", path=path,
                            line=1)
    body = memoryview(data)[nl + 1:] if nl >= 0 else memoryview(b"")
    if not bytes(body).strip():
        raise LogParseError("header only: no samples", path=path, line=2)
    names = list(COLUMNS)
    cols = _fast(body, names)
    if cols is None:
        text = bytes(body).decode("utf-8", errors="replace")
        mat = rescan(text.splitlines(), 2, names, path, lambda s: s.split(","))
        cols = {n: mat[:, i] for i, n in enumerate(names)}
    idx = np.asarray(cols["sample_index"], dtype=np.float64)
    n = idx.size
    if n < 2:
        raise LogValidationError(f"only {n} sample; a capture needs at least 2", path=path)
    bad = np.flatnonzero(idx != np.round(idx))
    if bad.size:
        raise LogParseError(f"sample_index must be an integer, got {idx[bad[0]]!r}", path=path,
                            line=int(bad[0]) + 2, field="sample_index")
    step = np.diff(idx)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        raise LogValidationError(f"sample_index must strictly increase; {idx[bad[0] + 1]:.0f} "
                                 f"follows {idx[bad[0]]:.0f}", path=path, line=int(bad[0]) + 3,
                                 field="sample_index")
    t = np.asarray(cols["time_s"], dtype=np.float64)
    dev = np.abs(t - idx / rate) * rate
    bad = np.flatnonzero(dev > TIME_TOLERANCE_SAMPLES)
    if bad.size:
        i = int(bad[0])
        raise LogValidationError(f"time_s {t[i]!r} is not sample_index / nominal_sample_rate_hz "
                                 f"= {idx[i] / rate!r} (rate {rate:g} Hz from {CAPTURE_JSON})",
                                 path=path, line=i + 2, field="time_s")
    for key in COUNT_KEYS:
        val = info.get(key)
        if isinstance(val, int) and not isinstance(val, bool):
            if val != n:
                raise LogValidationError(f"{CAPTURE_JSON} says {key} = {val}, {path.name} holds "
                                         f"{n} samples (truncated or mismatched files?)",
                                         path=path, field=key)
            break
    frozen = []
    for arr in (idx.astype(np.int64), t, np.asarray(cols["length_delta_um"], np.float64),
                np.asarray(cols["host_rx_elapsed_s"], np.float64)):
        arr = np.array(arr, copy=True) if arr.flags.writeable is False else arr
        arr.setflags(write=False)
        frozen.append(arr)
    return BallbarCapture(*frozen, nominal_sample_rate_hz=rate,
                          downsampling_factor=int(info.get("downsampling_factor", 1)),
                          info=dict(info), path=str(path))


def write_capture(folder: str | Path, length_delta_um: np.ndarray, *,
                  nominal_sample_rate_hz: float = 1000.0, first_index: int = 0,
                  sample_index: np.ndarray | None = None,
                  host_rx_elapsed_s: np.ndarray | None = None, downsampling_factor: int = 1,
                  extra: Mapping[str, Any] | None = None) -> Path:
    """Write a capture in the QC20-W open layout (``ballbar.csv`` + ``capture.json``).

    For tests, simulations and conversions. ``time_s`` is written as ``sample_index /
    nominal_sample_rate_hz``; ``host_rx_elapsed_s`` defaults to ``time_s``.

    Parameters
    ----------
    folder : str or pathlib.Path
        Folder to write the two files into (created if missing; existing files of those
        names are replaced, atomically).
    length_delta_um : numpy.ndarray
        Relative length change of the bar per sample [µm].
    nominal_sample_rate_hz : float
        The bar's sample rate [Hz].
    first_index : int
        ``sample_index`` of the first sample (when ``sample_index`` is not given).
    sample_index : numpy.ndarray, optional
        Index of every sample (gaps are dropped samples); default consecutive.
    host_rx_elapsed_s : numpy.ndarray, optional
        Host receive time per sample [s]; default ``time_s``.
    downsampling_factor : int
        Written to ``capture.json``.
    extra : mapping, optional
        More keys for ``capture.json``.

    Returns
    -------
    pathlib.Path
        The ``ballbar.csv`` written.
    """
    from dbbkit._io import write_text
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    dl = np.asarray(length_delta_um, dtype=np.float64)
    idx = (np.arange(dl.size, dtype=np.int64) + first_index if sample_index is None
           else np.asarray(sample_index, dtype=np.int64))
    t = idx / float(nominal_sample_rate_hz)
    host = t if host_rx_elapsed_s is None else np.asarray(host_rx_elapsed_s, dtype=np.float64)
    lines = [HEADER]
    lines.extend(f"{i},{a!r},{b!r},{c!r}" for i, a, b, c in
                 zip(idx.tolist(), t.tolist(), dl.tolist(), host.tolist()))
    csv_path = folder / "ballbar.csv"
    write_text(csv_path, "\n".join(lines) + "\n", force=True)
    info = {"schema": SCHEMA, "nominal_sample_rate_hz": float(nominal_sample_rate_hz),
            "downsampling_factor": int(downsampling_factor), "sample_count": int(dl.size)}
    info.update(extra or {})
    write_text(folder / CAPTURE_JSON, json.dumps(info, indent=1) + "\n", force=True)
    return csv_path


