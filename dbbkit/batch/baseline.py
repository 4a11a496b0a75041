"""Baseline files: the checked metrics per entry, keyed by a stable identity.

An *entry* is one unit of analysis: a single log (id = its path relative to the
batch folder, POSIX separators) or a pair of opposite-direction logs of one
circle analysed together (id = ``pair:<ccw path>+<cw path>``). Its identity is
the id plus the SHA-256 of the file contents, and it carries a readable name
built from the metadata (machine, test, radius, feed, direction, controller).

File layout (JSON, keys sorted)::

    {"dbbkit_baseline": 1, "dbbkit_version": "...", "created_utc": "...",
     "entries": {"<id>": {"name": "...", "paths": ["..."], "sha256": ["..."],
                          "metrics": {"contour_um.max": 1.23, ...}}}}

Matching a current entry with the baseline: by id (a changed hash means the log
was re-recorded or replaced: it is compared and flagged ``content changed``),
else by identical hashes under another id (a moved file: compared, flagged
``moved``), else the entry is *new*. Baseline entries matched by nothing are
*missing*. New and missing entries are reported, never fatal.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbbkit.errors import DbbkitError

FORMAT_VERSION = 1


@dataclass(frozen=True)
class BaselineEntry:
    """The stored identity and metrics of one entry.

    Attributes
    ----------
    id : str
        The entry's id (relative path, or ``pair:<ccw>+<cw>``).
    name : str
        Its readable name.
    paths : tuple of str
        The logs' relative paths.
    sha256 : tuple of str
        SHA-256 (hex) of each log file.
    metrics : mapping of str to float
        Checked metric (JSON path) -> value, in the metric's unit (µm, ms).
    """

    id: str
    name: str
    paths: tuple[str, ...]
    sha256: tuple[str, ...]
    metrics: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The entry as stored in the baseline file (keyed by id there).

        Returns
        -------
        dict
            ``name``, ``paths``, ``sha256`` and ``metrics`` (sorted by name).
        """
        return {"name": self.name, "paths": list(self.paths), "sha256": list(self.sha256),
                "metrics": dict(sorted(self.metrics.items()))}


def load_baseline(path: str | os.PathLike) -> dict[str, BaselineEntry]:
    """Read a baseline file.

    Parameters
    ----------
    path : path-like
        The baseline file (module docstring for its layout).

    Returns
    -------
    dict of str to BaselineEntry
        By entry id.

    Raises
    ------
    DbbkitError
        Missing file, not JSON, or not a dbbkit baseline; the message names the file.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DbbkitError("baseline file not found (create it with --update-baseline)",
                          path=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DbbkitError(f"cannot read baseline: {exc}", path=p) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DbbkitError(f"baseline is not valid JSON: {exc.msg}", path=p,
                          line=exc.lineno) from None
    if not isinstance(doc, dict) or doc.get("dbbkit_baseline") != FORMAT_VERSION:
        raise DbbkitError(f"not a dbbkit baseline (expected key 'dbbkit_baseline': "
                          f"{FORMAT_VERSION})", path=p, field="dbbkit_baseline")
    entries = doc.get("entries")
    if not isinstance(entries, dict):
        raise DbbkitError("baseline has no 'entries' object", path=p, field="entries")
    out = {}
    for key, e in entries.items():
        try:
            metrics = {str(m): float(v) for m, v in e["metrics"].items()}
            out[key] = BaselineEntry(key, str(e["name"]), tuple(e["paths"]),
                                     tuple(e["sha256"]), metrics)
        except (KeyError, TypeError, ValueError, AttributeError):
            raise DbbkitError(f"baseline entry {key!r} is malformed (needs name, paths, "
                              f"sha256 and numeric metrics)", path=p, field=key) from None
    return out


def is_baseline_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds a readable dbbkit baseline.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    bool
    """
    try:
        load_baseline(path)
    except DbbkitError:
        return False
    return True


def baseline_text(entries: Mapping[str, BaselineEntry], *, version: str, created_utc: str) -> str:
    """The baseline file's text (deterministic apart from ``created_utc``).

    Parameters
    ----------
    entries : mapping of str to BaselineEntry
        By entry id.
    version : str
        The dbbkit version writing it.
    created_utc : str
        ISO 8601 time stamp (UTC).

    Returns
    -------
    str
        JSON, keys sorted, one trailing newline.
    """
    doc = {"dbbkit_baseline": FORMAT_VERSION, "dbbkit_version": version,
           "created_utc": created_utc,
           "entries": {k: entries[k].to_json() for k in sorted(entries)}}
    return json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"


@dataclass(frozen=True)
class Match:
    """How a current entry relates to the baseline.

    Attributes
    ----------
    entry : str
        The current entry's id.
    baseline : BaselineEntry or None
        The baseline entry it is compared with; None for a new entry.
    note : str
        ``'same'``, ``'content changed'``, ``'moved'`` or ``'new'``.
    """

    entry: str
    baseline: BaselineEntry | None
    note: str  # "same", "content changed", "moved", "new"


def match_entries(current: Mapping[str, BaselineEntry], baseline: Mapping[str, BaselineEntry]
                  ) -> tuple[list[Match], list[BaselineEntry]]:
    """Match current entries with baseline entries (module docstring).

    Parameters
    ----------
    current : mapping of str to BaselineEntry
        This run's entries, by id.
    baseline : mapping of str to BaselineEntry
        The baseline's, by id.

    Returns
    -------
    matches : list of Match
        One per current entry, sorted by id.
    missing : list of BaselineEntry
        Baseline entries no current entry matched, sorted by id.
    """
    used: set[str] = set()
    matches: list[Match] = []
    by_hash: dict[tuple[str, ...], list[str]] = {}
    for key in sorted(baseline):
        by_hash.setdefault(baseline[key].sha256, []).append(key)
    pending = []
    for key in sorted(current):
        cur = current[key]
        if key in baseline:
            used.add(key)
            note = "same" if baseline[key].sha256 == cur.sha256 else "content changed"
            matches.append(Match(key, baseline[key], note))
        else:
            pending.append(key)
    for key in pending:
        cands = [k for k in by_hash.get(current[key].sha256, []) if k not in used
                 and k not in current]
        if cands:
            used.add(cands[0])
            matches.append(Match(key, baseline[cands[0]], "moved"))
        else:
            matches.append(Match(key, None, "new"))
    matches.sort(key=lambda m: m.entry)
    missing = [baseline[k] for k in sorted(baseline) if k not in used]
    return matches, missing
