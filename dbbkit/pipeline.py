"""The main job: one folder of logs in, a machine study out (``dbbkit pipeline``).

Steps, each a library call that also has its own command:

1. read every log under the folder (any registered format, found by sniffing);
2. **identify** the machine from the identification logs (metadata ``test`` = ``sweep``,
   ``prbs`` or ``chirp``) -> ``profile.json`` (:func:`dbbkit.ident.identify.identify`);
3. **design** the integrated controller -> ``design.json`` (:func:`dbbkit.control.design.design`);
4. **replay** the recorded tests -> ``replay/`` (:func:`dbbkit.sim.replay.replay_to_folder`):
   every circle, line or path log recorded with the machine's existing controller
   (``recorded``, default ``P+VFF``, the stand-in for a commercial controller) or with no
   controller metadata -- what a user records today;
5. with ``tune``, **tune** the integrated controller on the recorded circles
   (:func:`dbbkit.sim.tuning.tune`, a reduced budget: :data:`PIPELINE_TUNE_BUDGET`) ->
   ``tuned_design.json`` (the report's "Tuning" section compares it with the paper design);
6. **report**: the logs (analysed, ISO 230-4 and diagnosis), the profile, the design and the
   replay in one self-contained HTML file -> ``report.html``
   (:class:`dbbkit.report.report.Report`).

Each step hands its objects to the next: the report is built from the logs, the
identification, the design(s) and the replay in memory (``Report.add_logs``,
``add_identification``, ``add_design``, ``add_replay``), so no file the job has read or
written is read again.

Nothing existing is overwritten without ``force``; every file is written atomically.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from dbbkit._io import check_writable, sha256_text, write_text
from dbbkit.errors import DbbkitError
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import ServoLog

IDENTIFICATION_TESTS = ("sweep", "prbs", "chirp")
REPLAYED_TESTS = ("circle", "line", "path")
RECORDED_CONTROLLERS = ("P+VFF",)
#: differential-evolution budget of ``pipeline --tune`` (``dbbkit tune`` defaults to more)
PIPELINE_TUNE_BUDGET = {"maxiter": 6, "popsize": 4, "n_draws": 12}


@dataclass
class PipelineResult:
    """What :func:`run_pipeline` wrote and used.

    Attributes
    ----------
    outdir : pathlib.Path
        The output folder.
    report : pathlib.Path
        ``report.html``.
    profile : pathlib.Path
        ``profile.json`` (the identified machine).
    design : pathlib.Path
        ``design.json`` (the paper's controller designed on it).
    replay : pathlib.Path or None
        The ``replay/`` folder (None when no recorded test was replayed).
    logs : list of str
        Every log read.
    identification_logs : list of str
        Those used for identification.
    replayed_logs : list of str
        Those replayed.
    skipped : list of str
        Files skipped (not logs).
    tuned_design : pathlib.Path or None
        ``tuned_design.json`` with ``tune=True``.
    """

    outdir: Path
    report: Path
    profile: Path
    design: Path
    replay: Path | None
    logs: list[str] = field(default_factory=list)
    identification_logs: list[str] = field(default_factory=list)
    replayed_logs: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    tuned_design: Path | None = None


def discover_logs(folder: str | os.PathLike) -> tuple[list[ServoLog], list[str]]:
    """Read every log under ``folder`` (:func:`dbbkit.batch.discover.discover_logs`: by
    content sniffing, recursively, sorted by path).

    Files that no format recognises (READMEs, baselines) are skipped and listed; a file
    that looks like a log but cannot be read, or a recognised but malformed one, raises
    its :class:`~dbbkit.errors.DbbkitError`.

    Parameters
    ----------
    folder : str or path-like
        The folder.

    Returns
    -------
    (list of ServoLog, list of str)
        The logs, and the paths of the files skipped.

    Raises
    ------
    DbbkitError
        Not a folder, no log in it, or a file that looks like a log but cannot be read.
    """
    from dbbkit.batch.discover import discover_logs as find
    from dbbkit.log.registry import read_log
    root = Path(folder)
    if not root.is_dir():
        raise DbbkitError("not a folder of logs", path=root)
    found = find(root)
    if found.suspect:
        bad = found.suspect[0]
        raise DbbkitError(bad.problem or "not a readable log", path=bad.path)
    if not found.logs:
        raise DbbkitError("no logs found in the folder", path=root)
    logs = [read_log(f.path, format=f.format) for f in found.logs]
    return logs, [str(root / rel) for rel in found.skipped]


def _controller_key(controller: str | Configuration) -> Configuration | str:
    conf = Configuration.parse_or_none(controller)
    return conf if conf is not None else str(controller).strip().upper()


def is_recorded_test(log: ServoLog,
                     recorded: Sequence[str | Configuration] = RECORDED_CONTROLLERS) -> bool:
    """True for a path test run with one of the ``recorded`` controllers (the machine's
    existing one), or one without controller metadata.

    Names compare as configurations (:meth:`Configuration.parse
    <dbbkit.log.configuration.Configuration.parse>`: block order, case and ``+``/``-``
    do not matter); a name that is not a configuration (a commercial controller's)
    compares as text, ignoring case.

    Parameters
    ----------
    log : ServoLog
        A log of the folder.
    recorded : sequence of str or Configuration
        The machine's existing controller(s).

    Returns
    -------
    bool
        Whether the log is a circle, line or path test recorded with one of them.
    """
    if log.metadata.test not in REPLAYED_TESTS:
        return False
    ctrl = log.metadata.controller
    if not ctrl:
        return True
    return _controller_key(ctrl) in {_controller_key(c) for c in recorded}


def run_pipeline(folder: str | os.PathLike, outdir: str | os.PathLike, *,
                 force: bool = False,
                 controllers: Sequence[Configuration | str] | None = None,
                 recorded: Sequence[str] = RECORDED_CONTROLLERS,
                 command_line: str | None = None, jobs: int | None = None,
                 progress: Callable[[str], None] | None = None,
                 allow_partial_arc: bool = False, tune: bool = False) -> PipelineResult:
    """Identify, design, replay and report a folder of logs (module docstring).

    Parameters
    ----------
    folder : path
        Folder of logs (e.g. ``sample_logs``).
    outdir : path
        Output folder (created if absent): ``profile.json``, ``design.json``,
        ``replay/`` and ``report.html``.
    force : bool
        Overwrite outputs that exist.
    controllers : sequence of Configuration or str, optional
        Configurations to replay (default: all six of DESIGN.md); names are parsed first,
        so that a bad one fails before the identification.
    recorded : sequence of str
        The machine's existing controller(s): path tests recorded with them are replayed.
    command_line : str, optional
        Shown in the report header.
    jobs : int, optional
        Worker processes for the replay (default: one per core).
    progress : callable, optional
        Called with one line per step.
    allow_partial_arc : bool
        Evaluate circles with less than 360 deg at constant feed in the report (flagged).
    tune : bool
        Also tune the controller on the recorded circles -> ``tuned_design.json``.

    Returns
    -------
    PipelineResult
        The files written and the logs used.

    Raises
    ------
    DbbkitError
        No identification logs, a malformed log, or an output that exists without ``force``.
    """
    from dbbkit.control.design import design, design_to_json
    from dbbkit.ident.identify import identify
    from dbbkit.report.report import Report
    from dbbkit.sim.replay_folder import replay_to_folder

    say = progress or (lambda line: None)
    if controllers is not None:
        controllers = [Configuration.parse(c) for c in controllers]
    out = Path(outdir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DbbkitError(f"cannot create the output folder: {exc.strerror}", path=out) from None
    paths = {"profile": out / "profile.json", "design": out / "design.json",
             "report": out / "report.html"}
    if tune:
        paths["tuned_design"] = out / "tuned_design.json"
    for p in paths.values():  # fail before the long work
        check_writable(p, force=force)

    logs, skipped = discover_logs(folder)
    say(f"read {len(logs)} logs from {folder}" + (f" ({len(skipped)} other files skipped)"
                                                   if skipped else ""))
    ident = [lg for lg in logs if lg.metadata.test in IDENTIFICATION_TESTS]
    if not ident:
        raise DbbkitError("no identification logs (metadata test: sweep, prbs or chirp) in "
                          "the folder: record a friction sweep and a PRBS/chirp run per axis",
                          path=folder)
    identification = identify(ident)
    profile = identification.profile
    profile_text = json.dumps(profile.to_json(), indent=1) + "\n"
    write_text(paths["profile"], profile_text, force=force)
    say(f"identified {profile.machine} from {len(ident)} logs -> {paths['profile']}")

    d = design(profile)
    design_text = json.dumps(design_to_json(d), indent=1) + "\n"
    write_text(paths["design"], design_text, force=force)
    say(f"designed the integrated controller -> {paths['design']}")

    # everything the report needs is in memory: it reads none of these files back
    report = Report(command_line=command_line, jobs=None,
                    allow_partial_arc=allow_partial_arc)
    report.add_skipped(skipped)
    report.add_logs(logs)
    report.add_identification(identification, source=paths["profile"],
                              sha256=sha256_text(profile_text))
    report.add_design(d, source=paths["design"], sha256=sha256_text(design_text))

    existing = recorded
    recorded = [lg for lg in logs if is_recorded_test(lg, existing)]
    replay_dir: Path | None = None
    if recorded:
        replay_dir = out / "replay"
        written: dict[Path, tuple] = {}
        comparison = replay_to_folder(recorded, profile, replay_dir, controllers=controllers,
                                      force=force, design=d, jobs=jobs, written=written)
        comp_path = replay_dir / "comparison.json"
        replay_args = dict(folder=replay_dir, source=comp_path, sha256=written[comp_path][1],
                           files={p.relative_to(replay_dir).as_posix(): obj
                                  for p, (obj, _) in written.items() if p != comp_path})
        say(f"replayed {len(recorded)} recorded tests through "
            f"{len(controllers) if controllers else 6} configurations -> {replay_dir}")
    else:
        say(f"no path tests recorded with {', '.join(existing)}: replay skipped")

    tuned_path = None
    if tune:
        from dbbkit.sim.tuning import tune as run_tune
        circles = [lg for lg in recorded if lg.metadata.test == "circle"]
        if not circles:
            say("no recorded circles to tune on: tuning skipped")
        else:
            res = run_tune(circles, profile, progress=say, **PIPELINE_TUNE_BUDGET)
            tuned_path = paths["tuned_design"]
            tuned_text = json.dumps(design_to_json(res.design), indent=1,
                                    allow_nan=False) + "\n"
            write_text(tuned_path, tuned_text, force=force)
            report.add_tuning(res, source=tuned_path, sha256=sha256_text(tuned_text))
            o = res.record["objective"]
            say(f"tuned on {len(circles)} recorded circles: worst max contour "
                f"{o['paper_value_um']:.2f} -> {o['value_um']:.2f} um (predicted) -> "
                f"{tuned_path}")

    if replay_dir is not None:
        report.add_replay(comparison, **replay_args)
    report.save(paths["report"], force=force)
    say(f"wrote the report -> {paths['report']}")
    return PipelineResult(out, paths["report"], paths["profile"], paths["design"], replay_dir,
                          [lg.source_path or "" for lg in logs],
                          [lg.source_path or "" for lg in ident],
                          [lg.source_path or "" for lg in recorded], skipped,
                          tuned_design=tuned_path)
