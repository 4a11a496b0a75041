"""What a report is made from: the files of ``dbbkit report``, loaded into a :class:`Report`.

:func:`load_inputs` is the thin loader under :func:`dbbkit.report.html.render_report`:
it reads each input once and hands the object to the matching ``add_*`` method of
:class:`dbbkit.report.report.Report`. An input is

- a folder: every file under it, recursively (a folder holding ``comparison.json`` is
  a replay folder, see below);
- a log, in any format of the log registry (:func:`dbbkit.log.registry.read_log`
  finds the format by sniffing the content) -> :meth:`Report.add_logs`;
- a dbbkit JSON document, whose kind is the version key it declares (never a guess from
  the other keys):

  ========================  =====================================  ========================
  declared key              written by                             goes to
  ========================  =====================================  ========================
  ``dbbkit_profile``        ``dbbkit identify``                    :meth:`Report.add_profile`
  ``dbbkit_design``         ``dbbkit design``, ``dbbkit tune``     :meth:`Report.add_design`
  ``dbbkit_replay``         ``dbbkit replay`` (``comparison.json``) :meth:`Report.add_replay`
  ``dbbkit_baseline``       ``dbbkit batch --update-baseline``     not a report input
  ``dbbkit_batch``          ``dbbkit batch`` (``results.json``)    not a report input
  ========================  =====================================  ========================

  ``dbbkit analyze --json`` writes the one dbbkit document without a kind key of its
  own (its keys are a stable interface that this loader does not change): an object
  with ``dbbkit_version`` and none of the keys above, a list of such objects, or an
  object whose ``results`` is such a list, is an analysis (read with
  :func:`dbbkit.dbb.result.analysis_from_json`, which checks it) ->
  :meth:`Report.add_analysis`. Any other JSON is not a dbbkit document.
- a replay folder (``dbbkit replay -o``, holding ``comparison.json``): the comparison,
  whose simulated logs the replay section reads from the folder as it needs them.

A file named explicitly must be usable (else :class:`~dbbkit.errors.DbbkitError`
naming it: exit 2 and one line from the CLI); inside a folder, files that are no log and
no report input (a README, a batch baseline) are listed as skipped, not fatal.

:class:`Inputs` is what a :class:`~dbbkit.report.report.Report` holds, by kind, in the
order added; :class:`InputFile` is one line of the report's *Inputs* table.
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbbkit.errors import DbbkitError, UnknownFormatError, UsageError
from dbbkit.log.model import ServoLog

_SKIP_SUFFIXES = {".md", ".txt~", ".rst", ".html", ".png", ".svg", ".toml", ".py", ".gitignore"}

#: declared version key -> the kind of dbbkit document it declares
DECLARED_KINDS = {"dbbkit_profile": "profile", "dbbkit_design": "design",
                  "dbbkit_replay": "replay", "dbbkit_baseline": "baseline",
                  "dbbkit_batch": "batch results"}
#: kinds a report does not show (a file of such a kind in a folder is skipped)
NOT_REPORT_INPUTS = ("baseline", "batch results")


@dataclass(frozen=True)
class InputFile:
    """One line of the report's *Inputs* table: a file the report used (or skipped).

    Attributes
    ----------
    path : Path or None
        The file (None: an object held in memory, written nowhere).
    kind : str
        ``'log'``, ``'analysis'``, ``'profile'``, ``'design'``, ``'replay'`` or
        ``'skipped'``.
    sha256 : str
        SHA-256 of the file's bytes ('' when unknown).
    note : str
        What it holds (samples and test of a log, the machine of a profile...), or why
        it was skipped.
    """

    path: Path | None
    kind: str
    sha256: str
    note: str = ""


@dataclass
class Inputs:
    """Everything a report holds, by kind, in the order added.

    Attributes
    ----------
    files : list of InputFile
        The *Inputs* table (skipped files included).
    logs : list of ServoLog
    analyses : list
        CircleAnalysis, PathAnalysis or AnalysisDetails objects.
    profiles : list of (Path or None, MachineProfile)
    designs : list of (Path or None, ControllerDesign)
    replays : list of (Path or None, dict, dict)
        (replay folder, comparison.json object, relative name -> object held in memory).
    identification : IdentificationResult or None
        When given, the identification logs are not identified again.
    """

    files: list[InputFile] = field(default_factory=list)
    logs: list[ServoLog] = field(default_factory=list)
    analyses: list[Any] = field(default_factory=list)
    profiles: list[tuple[Path | None, Any]] = field(default_factory=list)
    designs: list[tuple[Path | None, Any]] = field(default_factory=list)
    replays: list[tuple[Path | None, dict[str, Any], dict[str, Any]]] = field(
        default_factory=list)
    identification: Any = None

    @property
    def skipped(self) -> list[InputFile]:
        """The files listed as skipped."""
        return [f for f in self.files if f.kind == "skipped"]


def json_kind(obj: Any) -> str | None:
    """The kind of a dbbkit JSON document, from the version key it declares.

    Parameters
    ----------
    obj : object
        A parsed JSON document.

    Returns
    -------
    str or None
        ``'profile'``, ``'design'``, ``'replay'``, ``'baseline'``, ``'batch results'``
        (the declared keys of :data:`DECLARED_KINDS`), ``'analysis'`` (``dbbkit
        analyze --json``: ``dbbkit_version`` and no declared key, alone, in a list or
        under ``results``), or None for a JSON that is no dbbkit document.
    """
    if isinstance(obj, list):
        return "analysis" if obj and all(_is_analysis(o) for o in obj) else None
    if not isinstance(obj, dict):
        return None
    for key, kind in DECLARED_KINDS.items():
        if key in obj:
            return kind
    if _is_analysis(obj):
        return "analysis"
    res = obj.get("results")
    if isinstance(res, list) and res and all(_is_analysis(r) for r in res):
        return "analysis"
    return None


def _is_analysis(obj: Any) -> bool:
    return (isinstance(obj, dict) and "dbbkit_version" in obj
            and not any(k in obj for k in DECLARED_KINDS))


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DbbkitError(f"cannot read: {exc.strerror or exc}", path=path) from None


def _parse_json(path: Path, raw: bytes) -> Any:
    try:
        return json.loads(raw.decode("utf-8"))
    except json.JSONDecodeError as exc:
        raise DbbkitError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    except UnicodeDecodeError:
        raise DbbkitError("not a UTF-8 JSON file", path=path) from None


def _analyses(path: Path, obj: Any) -> list[Any]:
    from dbbkit.dbb.result import analysis_from_json
    docs = obj if isinstance(obj, list) else obj.get("results", [obj])
    out = []
    for i, d in enumerate(docs):
        try:
            out.append(analysis_from_json(d))
        except DbbkitError as exc:
            raise DbbkitError(f"not a valid analysis ({exc.message})", path=path,
                              field=exc.field if len(docs) == 1 else f"[{i}]") from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DbbkitError(f"not a valid analysis ({type(exc).__name__}: {exc})",
                              path=path) from None
    return out


def _add_json(report: Any, path: Path, *, explicit: bool) -> None:
    raw = _read_bytes(path)
    sha = hashlib.sha256(raw).hexdigest()
    obj = _parse_json(path, raw)
    kind = json_kind(obj)
    if kind is None or kind in NOT_REPORT_INPUTS:
        if explicit:
            what = (f"a {kind} file, not a report input" if kind else
                    "not a dbbkit JSON document (none of dbbkit_profile, dbbkit_design, "
                    "dbbkit_replay, nor an analysis with dbbkit_version)")
            raise DbbkitError(what, path=path)
        report.add_skipped(path, f"JSON: {kind}" if kind else "JSON of another kind")
    elif kind == "profile":
        from dbbkit.ident.profile import MachineProfile
        report.add_profile(MachineProfile.from_json(obj, path=str(path)), source=path,
                           sha256=sha)
    elif kind == "design":
        from dbbkit.control.design import design_from_json
        report.add_design(design_from_json(obj, path=str(path)), source=path, sha256=sha)
    elif kind == "replay":
        report.add_replay(obj, folder=path.parent, source=path, sha256=sha)
    else:
        report.add_analysis(_analyses(path, obj), source=path, sha256=sha)


def _add_file(report: Any, path: Path, *, explicit: bool, map: str | None) -> None:
    from dbbkit.log.registry import read_log
    if path.suffix.lower() == ".json":
        _add_json(report, path, explicit=explicit)
        return
    if not explicit and (path.suffix.lower() in _SKIP_SUFFIXES or path.name.startswith(".")):
        report.add_skipped(path, "not a log")
        return
    try:
        log = read_log(path, map=map)
    except UnknownFormatError:
        if explicit:
            raise
        report.add_skipped(path, "not a recognised log format")
        return
    report.add_logs([log])


def _add_replay_folder(report: Any, folder: Path) -> None:
    comp = folder / "comparison.json"
    raw = _read_bytes(comp)
    obj = _parse_json(comp, raw)
    if json_kind(obj) != "replay":
        raise DbbkitError("not a replay comparison (no dbbkit_replay key)", path=comp)
    report.add_replay(obj, folder=folder, source=comp, sha256=hashlib.sha256(raw).hexdigest())


def load_inputs(report: Any, paths: Iterable[str | os.PathLike], *,
                map: str | None = None) -> Any:
    """Read every input (module docstring) once and add it to ``report``.

    Parameters
    ----------
    report : Report
        A :class:`dbbkit.report.report.Report` (its ``add_*`` methods are called).
    paths : iterable of path
        Files and folders.
    map : path, optional
        Column map for logs of a foreign layout (docs/formats.md).

    Returns
    -------
    Report
        ``report``.

    Raises
    ------
    DbbkitError
        An input that does not exist, or an explicit file that is not usable.
    UsageError
        No inputs.
    """
    seen: set[Path] = set()
    paths = list(paths)
    if not paths:
        raise UsageError("no inputs given; pass logs, folders, analysis JSON or a replay folder")
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise DbbkitError("no such file or folder", path=p)
        if p.is_dir():
            if (p / "comparison.json").is_file():
                _add_replay_folder(report, p)
                continue
            found = sorted(q for q in p.rglob("*") if q.is_file())
            replay_dirs = {q.parent for q in found if q.name == "comparison.json"}
            for rd in sorted(replay_dirs):
                _add_replay_folder(report, rd)
            for q in found:
                if any(rd in q.parents or q.parent == rd for rd in replay_dirs):
                    continue
                rq = q.resolve()
                if rq in seen:
                    continue
                seen.add(rq)
                _add_file(report, q, explicit=False, map=map)
        else:
            rp = p.resolve()
            if rp in seen:
                continue
            seen.add(rp)
            _add_file(report, p, explicit=True, map=map)
    return report
