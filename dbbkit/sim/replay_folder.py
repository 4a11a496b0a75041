"""Replays written to a folder: what ``dbbkit replay`` does.

:func:`replay_to_folder` replays every log (:func:`dbbkit.sim.replay_log.replay`, in worker
processes when asked), then writes per log (``<stem>/``) and configuration the simulated
log (``<slug>.mcap``) and its analysis (``<slug>.json``, DESIGN.md keys), the validation
run (``recorded-<slug>.*``), and ``OUTDIR/comparison.json``
(:mod:`dbbkit.sim.comparison`), every file atomically (:mod:`dbbkit._io`). The slug of a
configuration is :attr:`dbbkit.log.configuration.Configuration.slug` (``+`` -> ``-``).
"""
from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dbbkit.control.design import ControllerDesign
from dbbkit.control.variants import DesignCache
from dbbkit.errors import DbbkitError, SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.configuration import CONFIGURATIONS, Configuration
from dbbkit.log.model import ServoLog
from dbbkit.sim.comparison import build_comparison
from dbbkit.sim.replay_log import replay
from dbbkit.sim.replay_result import ReplayResult

__all__ = ["replay_to_folder"]


def _stems(logs: Sequence[ServoLog]) -> list[str]:
    stems, seen = [], {}
    for k, lg in enumerate(logs):
        s = Path(lg.source_path).stem if lg.source_path else f"log{k}"
        n = seen.get(s, 0)
        seen[s] = n + 1
        stems.append(s if n == 0 else f"{s}_{n + 1}")
    return stems


def _replay_one(args: tuple) -> ReplayResult:
    log, profile, controllers, kwargs = args
    return replay(log, profile, controllers, **kwargs)


def _replay_in_worker(args: tuple) -> ReplayResult:
    from dbbkit._blas import single_threaded_blas
    with single_threaded_blas():
        return _replay_one(args)


def _replay_all(logs: Sequence[ServoLog], profile: MachineProfile,
                controllers: Sequence[Configuration | str] | None, *, jobs: int | None,
                design_cache: DesignCache | None = None,
                **kwargs: Any) -> list[ReplayResult]:
    """:func:`replay` of every log, in ``jobs`` worker processes when that is > 1, all
    with one design cache (warmed before the workers start, so that they do not each
    design the profile again)."""
    cache = DesignCache() if design_cache is None else design_cache
    n = (os.cpu_count() or 1) if jobs is None else max(1, int(jobs))
    n = min(n, len(logs))
    if n > 1 and kwargs.get("design") in (None, "auto"):
        try:
            cache.design(profile)
        except DbbkitError:     # every replay raises it, after its own input checks
            pass
    tasks = [(lg, profile, controllers, {**kwargs, "design_cache": cache}) for lg in logs]
    if n <= 1:
        return [_replay_one(t) for t in tasks]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=n,
                             mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(_replay_in_worker, tasks))


def replay_to_folder(logs: ServoLog | Sequence[ServoLog], profile: MachineProfile,
                     outdir: str | os.PathLike, *,
                     controllers: Sequence[Configuration | str] | None = None,
                     force: bool = False, design: ControllerDesign | str | None = None,
                     seed: int = 0, smooth_hz: float | None = None,
                     jobs: int | None = 1, n_draws: int = 12,
                     written: dict[Path, tuple[Any, str | None]] | None = None,
                     design_cache: DesignCache | None = None) -> dict[str, Any]:
    """Replay every log and write the outputs into ``outdir`` (what ``dbbkit replay`` does).

    ``jobs`` replays that many logs at once in worker processes (``None``: one per core);
    the results are the same as with ``jobs=1``. ``n_draws`` plant draws give every metric
    its 95 % prediction interval (:func:`~dbbkit.sim.replay_log.prediction_intervals`;
    0 = none).

    Writes per log (``<stem>/``) and configuration the simulated log (``<slug>.mcap``) and
    its analysis (``<slug>.json``, DESIGN.md keys), the validation run
    (``recorded-<slug>.*``), and ``OUTDIR/comparison.json`` (:mod:`dbbkit.sim.comparison`),
    every file atomically (:mod:`dbbkit._io`).

    ``written``, when given, receives for every file written ``path -> (object, sha256)``:
    the simulated :class:`ServoLog` (sha256 None), the run's analysis object, and the
    comparison dict (sha256 of the JSON text), so that a caller (the main job's report)
    uses them without reading the folder back.

    Parameters
    ----------
    logs : ServoLog or sequence of ServoLog
        Recorded tests with commands (``a_cmd``).
    profile : MachineProfile
        The identified machine.
    outdir : str or path-like
        The folder to write (created if absent).
    controllers : sequence of Configuration or str, optional
        Configurations to replay (default: the six of DESIGN.md); names are parsed once
        (:meth:`~dbbkit.log.configuration.Configuration.parse`).
    force : bool
        Overwrite existing outputs.
    design : ControllerDesign or str, optional
        As :func:`~dbbkit.sim.replay_log.replay`.
    seed : int
        Noise seed of the simulated plant.
    smooth_hz : float, optional
        Low-pass cut-off for a quantised command [Hz] (default: automatic).
    jobs : int or None
        Worker processes (see above).
    n_draws : int
        Plant draws for the prediction intervals (see above).
    written : dict, optional
        Receives what was written (see above).
    design_cache : DesignCache, optional
        The designs shared by the replays (default: a new cache for this call).

    Returns
    -------
    dict
        The comparison.json object.

    Raises
    ------
    OutputError
        An output exists and ``force`` is False (checked for every file before anything is
        written), or the folder cannot be created.
    SimulationError, DesignError
        As :func:`~dbbkit.sim.replay_log.replay`.
    """
    from dbbkit._io import check_writable, sha256_text, write_text
    from dbbkit.errors import OutputError
    from dbbkit.log.registry import write_log

    if isinstance(logs, ServoLog):
        logs = [logs]
    logs = list(logs)
    if not logs:
        raise SimulationError("no logs to replay", field="logs")
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise OutputError("output must be a folder", path=out)
    confs = list(dict.fromkeys(Configuration.parse(c) for c in (controllers or CONFIGURATIONS)))
    if not force:   # fail before the (slow) replays when the planned outputs exist
        planned = [out / "comparison.json"]
        for stem, lg in zip(_stems(logs), logs):
            rec = Configuration.parse_or_none(lg.metadata.controller)
            for base in [c.slug for c in confs] + ([f"recorded-{rec.slug}"] if rec else []):
                planned += [out / stem / f"{base}.mcap", out / stem / f"{base}.json"]
        for p in planned:
            if p.exists():
                raise OutputError("output already exists; pass --force (force=True) to "
                                  "overwrite", path=p)
    results = _replay_all(logs, profile, confs, design=design, seed=seed,
                          smooth_hz=smooth_hz, jobs=jobs, n_draws=n_draws,
                          design_cache=design_cache)
    plan: list[tuple[Path, Any]] = []          # (path, ServoLog or text)
    objects: dict[Path, Any] = {}               # what a JSON text of the plan encodes
    files: list[dict[str, dict[str, str]]] = []
    for stem, r in zip(_stems(logs), results):
        fmap: dict[str, dict[str, str]] = {}
        runs = list(r.runs.values())
        keys = list(r.runs)
        if r.validation is not None:
            runs.append(r.validation.run)
            keys.append("__validation__")
        for key, run in zip(keys, runs):
            base = ("recorded-" if key == "__validation__" else "") + run.configuration.slug
            rel_log, rel_json = f"{stem}/{base}.mcap", f"{stem}/{base}.json"
            fmap[key] = {"log": rel_log, "analysis": rel_json}
            plan.append((out / rel_log, run.log))
            objects[out / rel_json] = run.analysis
            plan.append((out / rel_json, json.dumps(run.analysis.to_json(), indent=1,
                                                    allow_nan=False) + "\n"))
        files.append(fmap)
    comparison = build_comparison(results, profile, files=files)
    plan.append((out / "comparison.json", json.dumps(comparison, indent=1, allow_nan=False)
                 + "\n"))
    objects[out / "comparison.json"] = comparison
    if not force:
        for p, _ in plan:
            if p.exists():
                raise OutputError("output already exists; pass --force (force=True) to "
                                  "overwrite", path=p)
    try:
        for d in sorted({p.parent for p, _ in plan}):
            d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder: {exc.strerror or exc}", path=out) from None
    for p, what in plan:
        check_writable(p, force=force)
        if isinstance(what, ServoLog):
            write_log(what, p, force=force)
        else:
            write_text(p, what, force=force)
        if written is not None:
            written[p] = ((what, None) if isinstance(what, ServoLog)
                          else (objects.get(p), sha256_text(what)))
    return comparison

