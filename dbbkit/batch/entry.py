"""One entry of a batch run as an object: :class:`BatchEntry`.

An entry is one unit of analysis -- a log, or a CCW/CW pair of one circle analysed
together -- holding its analysis as the result object
(:class:`~dbbkit.dbb.result.CircleAnalysis` / :class:`~dbbkit.dbb.result.PathAnalysis`;
a mapping when an injected analysis function returns one) and the
:class:`~dbbkit.log.testkey.TestKey` of its first log. It becomes JSON only where a file
is written: :meth:`BatchEntry.to_json` is the entry of ``results.json`` (docs/batch.md).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dbbkit.batch.checks import stable
from dbbkit.log.testkey import TestKey

__all__ = ["GROUP_KEYS", "BatchEntry", "analysis_json"]

#: the metadata keys a batch groups its logs by (``groups`` of ``results.json``)
GROUP_KEYS = ("machine", "test", "radius_mm", "feed_mm_min", "direction", "controller")


def analysis_json(analysis: Any) -> dict[str, Any] | None:
    """An analysis as the JSON ``results.json`` holds (floats made stable).

    Parameters
    ----------
    analysis : CircleAnalysis, PathAnalysis, mapping or None
        A result object, or the mapping an injected analysis function returned.

    Returns
    -------
    dict or None
        :func:`dbbkit.batch.checks.stable` of its JSON; None for None.
    """
    if analysis is None:
        return None
    return stable(analysis.to_json() if hasattr(analysis, "to_json") else dict(analysis))


@dataclass(frozen=True)
class BatchEntry:
    """One log or direction pair of a batch run, with its analysis as an object.

    Attributes
    ----------
    id : str
        The log's path relative to the batch folder (POSIX), or
        ``pair:<ccw path>+<cw path>``.
    kind : str
        ``'log'`` or ``'pair'``.
    name : str
        Readable name from the metadata (``machine test R50 F3000 ccw P+VFF``).
    paths : tuple of str
        The logs' relative paths.
    sha256 : tuple of str
        SHA-256 (hex) of each log file.
    formats : tuple of str
        Each log's format name.
    samples : tuple of int
        Each log's number of samples.
    metadata : tuple of mapping
        Each log's metadata (DESIGN.md keys; floats made stable).
    key : TestKey or None
        The test of the first log (None when it could not be read).
    analysis : CircleAnalysis, PathAnalysis, mapping or None
        The analysis (log paths relative to the batch folder); None for a bad input.
    metrics : mapping of str to float
        The checked metrics (:func:`dbbkit.batch.checks.checked_metrics`), JSON path to
        value in the metric's unit (µm, ms), floats made stable.
    report : str or None
        The per-log report, relative to the output folder.
    status : str
        ``ok``, ``error``, ``new``, ``unchanged``, ``improved`` or ``regressed``.
    baseline_match : str or None
        How it matched the baseline (``same``, ``content changed``, ``moved``, ``new``);
        None without a baseline.
    """

    id: str
    kind: str
    name: str
    paths: tuple[str, ...]
    sha256: tuple[str, ...]
    formats: tuple[str, ...] = ()
    samples: tuple[int, ...] = ()
    metadata: tuple[Mapping[str, Any], ...] = ()
    key: TestKey | None = None
    analysis: Any = None
    metrics: Mapping[str, float] = field(default_factory=dict)
    report: str | None = None
    status: str = "ok"
    baseline_match: str | None = None

    @property
    def group(self) -> dict[str, Any]:
        """The grouping key: :data:`GROUP_KEYS` of the first log's metadata."""
        md = self.metadata[0] if self.metadata else {}
        return {k: md.get(k) for k in GROUP_KEYS}

    def to_json(self) -> dict[str, Any]:
        """The entry of ``results.json`` (docs/batch.md).

        Returns
        -------
        dict
            ``id``, ``kind``, ``name``, ``paths``, ``sha256``, ``formats``, ``samples``,
            ``metadata``, ``group``, ``analysis`` (JSON), ``metrics``, ``report``,
            ``status`` and, when compared with a baseline, ``baseline_match``.
        """
        out = {"id": self.id, "kind": self.kind, "name": self.name, "paths": list(self.paths),
               "sha256": list(self.sha256), "formats": list(self.formats),
               "samples": list(self.samples), "metadata": [dict(m) for m in self.metadata],
               "group": self.group, "analysis": analysis_json(self.analysis),
               "metrics": dict(self.metrics), "report": self.report, "status": self.status}
        if self.baseline_match is not None:
            out["baseline_match"] = self.baseline_match
        return out

    def __getitem__(self, key: str) -> Any:
        """The value :meth:`to_json` has under ``key`` (read access as to a dict entry).

        Parameters
        ----------
        key : str
            A key of :meth:`to_json`.

        Returns
        -------
        any
            The JSON value (the analysis as JSON, lists for tuples).

        Raises
        ------
        KeyError
            Not a key of the entry.
        """
        if key == "analysis":
            return analysis_json(self.analysis)
        if key == "baseline_match" and self.baseline_match is None:
            raise KeyError(key)
        if key == "group":
            return self.group
        if key in ("paths", "sha256", "formats", "samples", "metadata"):
            return self.to_json()[key]
        if key in ("id", "kind", "name", "metrics", "report", "status", "baseline_match"):
            return getattr(self, key)
        raise KeyError(key)

    def get(self, key: str, default: Any = None) -> Any:
        """:meth:`__getitem__`, or ``default`` for a key the entry does not have.

        Parameters
        ----------
        key : str
            A key of :meth:`to_json`.
        default : any
            Returned when the entry has no such key.

        Returns
        -------
        any
        """
        try:
            return self[key]
        except KeyError:
            return default
