"""What a report is made from: classify and load the inputs of ``dbbkit report``.

An input is a log file (any registered format), a folder (searched
recursively), an analysis JSON (``dbbkit analyze --json``), a machine profile
(``dbbkit identify``), a design JSON (``dbbkit design -o``) or a replay output
folder (one holding ``comparison.json``). Each file is listed in the report
with its SHA-256.

A file named explicitly must be usable (else :class:`~dbbkit.errors.DbbkitError`
naming it); inside a folder, files that are no log and no known JSON (a
README, a batch baseline) are listed as skipped, not fatal.

Objects a caller already holds (the main job's logs, profile, design and replay) are
passed as ``loaded``, keyed by the file they were read from or written to: such a file
is not read again, and its kind is the object's type, not a guess from JSON keys.
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbbkit._io import sha256_file
from dbbkit.errors import DbbkitError, UnknownFormatError, UsageError
from dbbkit.log.model import ServoLog

_SKIP_SUFFIXES = {".md", ".txt~", ".rst", ".html", ".png", ".svg", ".toml", ".py", ".gitignore"}


@dataclass(frozen=True)
class InputFile:
    """One file the report used (or skipped)."""

    path: Path
    kind: str  # 'log' | 'analysis' | 'profile' | 'design' | 'replay' | 'skipped'
    sha256: str
    note: str = ""


@dataclass(frozen=True)
class Loaded:
    """An object already in memory standing for the file it came from or was written to.

    Attributes
    ----------
    obj : object
        A ServoLog, MachineProfile, IdentificationResult, ControllerDesign, analysis
        result, or the JSON object of the file (a replay's ``comparison.json``, a
        replayed run's analysis).
    sha256 : str, optional
        SHA-256 of the file's bytes (a ServoLog carries its own).
    """

    obj: Any
    sha256: str | None = None


@dataclass
class Inputs:
    """Everything loaded from the inputs, by kind, in input order.

    ``identification`` is the :class:`~dbbkit.ident.identify.IdentificationResult`
    the caller passed with the profile (then the report does not identify again);
    ``loaded`` maps resolved file paths to the objects standing for them.
    """

    files: list[InputFile] = field(default_factory=list)
    logs: list[ServoLog] = field(default_factory=list)
    analyses: list[dict[str, Any]] = field(default_factory=list)
    profiles: list[tuple[Path, Any]] = field(default_factory=list)
    designs: list[tuple[Path, Any]] = field(default_factory=list)
    replays: list[tuple[Path, dict[str, Any]]] = field(default_factory=list)
    identification: Any = None
    loaded: dict[Path, Loaded] = field(default_factory=dict)

    def memory(self, path: Path) -> Loaded | None:
        """The object standing for ``path``, if the caller passed one."""
        if not self.loaded:
            return None
        return self.loaded.get(Path(path).resolve())

    @property
    def skipped(self) -> list[InputFile]:
        return [f for f in self.files if f.kind == "skipped"]


def json_kind(obj: Any) -> str | None:
    """The kind of a dbbkit JSON document, or None if it is none of them."""
    if isinstance(obj, list) and obj and all(isinstance(o, dict) for o in obj):
        return "analysis" if all(json_kind(o) == "analysis" for o in obj) else None
    if not isinstance(obj, dict):
        return None
    if "dbbkit_profile" in obj:
        return "profile"
    if "dbbkit_replay" in obj or "dbbkit_comparison" in obj or (
            "rows" in obj and "configurations" in obj):
        return "replay"
    if "dbbkit_design" in obj or ("axes" in obj and "ccc_gain" in obj):
        return "design"
    if "contour_um" in obj or "tracking_um" in obj:
        return "analysis"
    if isinstance(obj.get("results"), list) and obj["results"] and all(
            json_kind(r) == "analysis" for r in obj["results"] if isinstance(r, dict)):
        return "analysis"
    return None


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


def _add_json(inp: Inputs, path: Path, obj: Any, kind: str, sha: str) -> None:
    if kind == "profile":
        from dbbkit.ident.profile import MachineProfile
        inp.profiles.append((path, MachineProfile.from_json(obj, path=str(path))))
        note = str(obj.get("machine", ""))
    elif kind == "design":
        inp.designs.append((path, obj))
        note = str(obj.get("machine", ""))
    elif kind == "replay":
        inp.replays.append((path.parent if path.name == "comparison.json" else path, obj))
        note = "replay comparison"
    else:
        docs = obj if isinstance(obj, list) else obj.get("results", [obj])
        docs = [d for d in docs if isinstance(d, dict)]
        inp.analyses.extend(docs)
        note = f"{len(docs)} analysis result(s)"
    inp.files.append(InputFile(path, kind, sha, note))


def _add_object(inp: Inputs, path: Path, held: Loaded) -> bool:
    """Add a file the caller holds in memory, by the object's type; False if unknown."""
    from dbbkit.control.design import ControllerDesign
    from dbbkit.dbb.result import CircleAnalysis, PathAnalysis
    from dbbkit.ident.identify import IdentificationResult
    from dbbkit.ident.profile import MachineProfile
    obj = held.obj
    if isinstance(obj, ServoLog):
        _add_log(inp, path, obj, held.sha256 or obj.sha256 or "")
    elif isinstance(obj, IdentificationResult):
        inp.identification = obj
        inp.profiles.append((path, obj.profile))
        inp.files.append(InputFile(path, "profile", held.sha256 or "", obj.profile.machine))
    elif isinstance(obj, MachineProfile):
        inp.profiles.append((path, obj))
        inp.files.append(InputFile(path, "profile", held.sha256 or "", obj.machine))
    elif isinstance(obj, ControllerDesign):
        inp.designs.append((path, obj))
        inp.files.append(InputFile(path, "design", held.sha256 or "", obj.machine))
    elif isinstance(obj, (CircleAnalysis, PathAnalysis)):
        _add_json(inp, path, obj.to_json(), "analysis", held.sha256 or "")
    else:
        return False
    return True


def _add_log(inp: Inputs, path: Path, log: ServoLog, sha: str) -> None:
    inp.logs.append(log)
    md = log.metadata
    bits = [md.test or "", md.controller or "",
            f"F{md.feed_mm_min:g}" if md.feed_mm_min else "",
            f"R{md.radius_mm:g}" if md.radius_mm else "", (md.direction or "").upper()]
    inp.files.append(InputFile(path, "log", sha,
                               f"{log.n_samples} samples; " + " ".join(b for b in bits if b)))


def _add_file(inp: Inputs, path: Path, *, explicit: bool, map: str | None) -> None:
    from dbbkit.log.registry import read_log
    held = inp.memory(path)
    if held is not None and _add_object(inp, path, held):
        return
    if path.suffix.lower() == ".json":
        raw = _read_bytes(path)
        sha = hashlib.sha256(raw).hexdigest()
        obj = _parse_json(path, raw)
        kind = json_kind(obj)
        if kind is None:
            if explicit:
                raise DbbkitError("JSON is not a dbbkit analysis, profile, design or replay "
                                  "comparison", path=path)
            inp.files.append(InputFile(path, "skipped", sha, "JSON of another kind"))
            return
        _add_json(inp, path, obj, kind, sha)
        return
    if not explicit and (path.suffix.lower() in _SKIP_SUFFIXES or path.name.startswith(".")):
        inp.files.append(InputFile(path, "skipped", sha256_file(path) or "", "not a log"))
        return
    try:
        log = read_log(path, map=map)
    except UnknownFormatError:
        if explicit:
            raise
        inp.files.append(InputFile(path, "skipped", sha256_file(path) or "",
                                   "not a recognised log format"))
        return
    _add_log(inp, path, log, log.sha256 or "")


def _add_replay_folder(inp: Inputs, folder: Path) -> None:
    comp = folder / "comparison.json"
    held = inp.memory(comp)
    if held is not None:
        obj, sha = held.obj, held.sha256 or ""
    else:
        raw = _read_bytes(comp)
        obj, sha = _parse_json(comp, raw), hashlib.sha256(raw).hexdigest()
    inp.replays.append((folder, obj))
    inp.files.append(InputFile(comp, "replay", sha, "replay comparison"))


def collect_inputs(paths: Iterable[str | os.PathLike], *, map: str | None = None,
                   loaded: Mapping[str | os.PathLike, Any] | None = None) -> Inputs:
    """Load every input (see the module docstring) into an :class:`Inputs`.

    Parameters
    ----------
    paths : iterable of path
        Files and folders (module docstring).
    map : path, optional
        Column map for logs of a foreign layout.
    loaded : mapping of path to object, optional
        Objects standing for files (a :class:`Loaded`, or a bare object, e.g. a
        ServoLog); those files are not read.

    Returns
    -------
    Inputs

    Raises
    ------
    DbbkitError
        An input that does not exist, or an explicit file that is not usable.
    """
    inp = Inputs(loaded={Path(k).resolve(): (v if isinstance(v, Loaded) else Loaded(v))
                         for k, v in (loaded or {}).items()})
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
                _add_replay_folder(inp, p)
                continue
            found = sorted(q for q in p.rglob("*") if q.is_file())
            replay_dirs = {q.parent for q in found if q.name == "comparison.json"}
            for rd in sorted(replay_dirs):
                _add_replay_folder(inp, rd)
            for q in found:
                if any(rd in q.parents or q.parent == rd for rd in replay_dirs):
                    continue
                rq = q.resolve()
                if rq in seen:
                    continue
                seen.add(rq)
                _add_file(inp, q, explicit=False, map=map)
        else:
            rp = p.resolve()
            if rp in seen:
                continue
            seen.add(rp)
            _add_file(inp, p, explicit=True, map=map)
    return inp
