"""Objective-only replays: max/RMS contour and tracking error of many designs, fast.

:func:`replay_objectives` replays one recorded test (its command trajectory, prepared as
:func:`dbbkit.sim.replay.replay` prepares it) through ``N`` controller designs -- tuning
candidates, or draws of identified model parameters with their own plants -- in one call
of the batched kernel (:func:`dbbkit.sim.kernel.closed_loop_batch`, GIL-free threads, one
per core), and returns per design the numbers a tuner or an interval estimate needs
(:class:`ObjectiveMetrics`), without building a ServoLog or running the ISO 230-4
figures and the diagnosis.

The numbers are the full analysis' numbers of the same run: the contour error is the
signed distance of the feedback to the commanded path (never the norm of the tracking
error), over the evaluation window :func:`dbbkit.dbb.analyze.analyze` uses for the
simulated log (the ISO 230-4 evaluation arc of a circle, every sample of another path:
:func:`dbbkit.dbb.analyze.evaluation_of`), reduced by the same functions
(:func:`dbbkit.metrics.max_rms_um`); ``tests/sim/test_objective.py`` checks equality with
``replay(...).runs[c].metrics`` on a sample log.

Typical use (prepare once, replay many)::

    prep = prepare_replay(log, profile)                    # reference, plant, window
    out = replay_objectives(prep, designs, controller="P+ZPETC+DDOB+CCC+NC")
    out = replay_objectives(prep, [(plant_k, design_k) for ...], controller="P+VFF")
    out[0].contour_max_um, out[0].tracking_max_um["x"]
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbbkit.control.design import ControllerDesign
from dbbkit.errors import SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.metrics import MM_TO_UM, max_rms_um
from dbbkit.sim.machine import PlantModel

__all__ = ["ObjectiveMetrics", "PreparedReplay", "prepare_replay", "replay_objectives"]

#: designs per kernel call (bounds the feedback buffer: chunk x axes x samples doubles)
CHUNK = 64


@dataclass(frozen=True)
class ObjectiveMetrics:
    """What one replayed design scores (the units are in the names).

    Attributes
    ----------
    contour_max_um, contour_rms_um : float or None
        Max of ``|contour error|`` and its RMS over the evaluation window [um], the
        analysis' ``contour_um.max`` / ``.rms``; None for a single-axis path.
    tracking_max_um, tracking_rms_um : mapping axis -> float
        Max ``|command - feedback|`` and RMS per axis over the window [um]
        (``tracking_um[axis].max`` / ``.rms``).
    vcmd_max_rpm : mapping axis -> float
        Largest ``|velocity command|`` over every sample [rpm] (saturation checks).
    cur_max_A : mapping axis -> float
        Largest ``|drive torque command|`` over every sample, in the profile's friction
        torque unit (A for the built-in machines).
    """

    contour_max_um: float | None
    contour_rms_um: float | None
    tracking_max_um: Mapping[str, float]
    tracking_rms_um: Mapping[str, float]
    vcmd_max_rpm: Mapping[str, float]
    cur_max_A: Mapping[str, float]

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (the attribute names as keys).

        Returns
        -------
        dict
            ``contour_max_um``, ``contour_rms_um`` [µm] and per-axis dicts
            ``tracking_max_um``, ``tracking_rms_um`` [µm], ``vcmd_max_rpm``, ``cur_max_A``.
        """
        return {"contour_max_um": self.contour_max_um, "contour_rms_um": self.contour_rms_um,
                "tracking_max_um": dict(self.tracking_max_um),
                "tracking_rms_um": dict(self.tracking_rms_um),
                "vcmd_max_rpm": dict(self.vcmd_max_rpm), "cur_max_A": dict(self.cur_max_A)}


@dataclass(frozen=True, eq=False)
class PreparedReplay:
    """A recorded test prepared once for many objective-only replays.

    Attributes
    ----------
    name : str
        The log's file name (or ``log0``).
    axes : tuple of str
        The replayed axes (the log's command axes that the profile has).
    reference_mm : dict axis -> ndarray
        The reference the replays follow (:func:`dbbkit.sim.replay.prepare_reference`:
        the quantised command smoothed) [mm].
    reference_info : dict
        How it was prepared (``smoothed``, ``quantum_mm``, ``smooth_hz``,
        ``feedback_quantum_mm``).
    plant : PlantModel
        The profile's plant with the recording's feedback quantum and topology (what
        :func:`~dbbkit.sim.replay.replay` simulates); the default plant of every design.
    metadata : dict
        The metadata of the simulated logs (without ``controller``).
    geometry : PathGeometry
        The CCC's path geometry of the reference.
    evaluation : dbbkit.dbb.analyze.Evaluation
        The commanded path and window(s) the full analysis uses for the simulated log.
    """

    name: str
    axes: tuple[str, ...]
    reference_mm: dict[str, np.ndarray]
    reference_info: dict[str, Any]
    plant: PlantModel
    metadata: dict[str, Any]
    geometry: Any
    evaluation: Any


def prepare_replay(log: ServoLog, profile: MachineProfile, *, smooth_hz: float | None = None
                   ) -> PreparedReplay:
    """Prepare a recorded test once: reference, plant, path geometry and evaluation window.

    The same steps as :func:`dbbkit.sim.replay.replay` (input checks, reference
    preparation, plant from the profile with the recording's feedback quantum), and the
    window of the full analysis of the simulated log (which depends only on the commands
    and the metadata).

    Parameters
    ----------
    log : ServoLog
        The recorded test (commands in mm, sample period equal to the profile's).
    profile : MachineProfile
        The identified machine whose plant the replays simulate.
    smooth_hz : float, optional
        Cut-off of the zero-phase smoothing of the quantised command [Hz]; the default
        of :func:`dbbkit.sim.replay.replay`.

    Returns
    -------
    PreparedReplay
        The reference, plant, geometry and evaluation window, reusable by
        :func:`replay_objectives`.

    Raises
    ------
    SimulationError
        As :func:`~dbbkit.sim.replay.replay` (no commands, a sample period or lead
        different from the profile's...).
    AnalysisError
        The commanded path cannot be analysed (as :func:`dbbkit.dbb.analyze.analyze`).
    """
    from dbbkit.dbb.analyze import evaluation_of
    from dbbkit.sim.conditioning import prepare_reference
    from dbbkit.sim.replay_inputs import check_inputs, log_name, replay_plant
    from dbbkit.sim.simulate import _default_geometry

    name = log_name(log)
    cmd_axes = check_inputs(log, profile, name)
    axes = tuple(a for a in cmd_axes if a in profile.axes)
    if not axes:
        raise SimulationError(f"the log's axes ({', '.join(cmd_axes)}) are not in the profile "
                              f"'{profile.machine}' ({', '.join(profile.axes)})", path=name,
                              field="axes")
    reference, info = prepare_reference(log, axes, smooth_hz=smooth_hz)
    plant, fb_quantum = replay_plant(profile, log, axes)
    info["feedback_quantum_mm"] = fb_quantum
    md = {k: v for k, v in log.metadata.to_mapping().items()
          if k not in ("controller", "source", "seed", "sample_period_s")}
    md.update({"source": "dbbkit-replay", "replay_of": name, "replay_profile": profile.machine})
    ts = plant.sample_period_s
    ref = [reference[a] for a in axes]
    geometry = _default_geometry(ref[0], ref[1], md, ts) if len(axes) >= 2 else None
    # the simulated log as the analysis sees it: its commands and metadata (the feedback
    # does not enter the path or the window)
    n = ref[0].size
    cols = {"t": np.arange(n) * ts}
    for a, r in zip(axes, ref):
        cols[f"{a}_cmd"] = r
        cols[f"{a}_fb"] = r
    full_md = {"sample_period_s": ts, "machine": plant.machine, "lead_mm": plant.lead_mm,
               "feedback": plant.feedback, "source": "dbbkit-sim"}
    full_md.update({k: v for k, v in md.items() if v is not None})
    template = ServoLog(columns=cols, metadata=Metadata.from_mapping(full_md),
                        source_format="memory")
    evaluation = evaluation_of(template)
    return PreparedReplay(name=name, axes=axes, reference_mm=reference, reference_info=info,
                          plant=plant, metadata=md, geometry=geometry, evaluation=evaluation)


def _pairs(prep: PreparedReplay, designs: Sequence[Any],
           plants: Sequence[PlantModel] | None) -> list[tuple[PlantModel, ControllerDesign]]:
    if isinstance(designs, ControllerDesign) or (
            isinstance(designs, tuple) and len(designs) == 2
            and isinstance(designs[0], PlantModel)):
        designs = [designs]
    designs = list(designs)
    if plants is not None and len(plants) != len(designs):
        raise SimulationError(f"{len(plants)} plants given for {len(designs)} designs",
                              field="plants")
    out = []
    for k, d in enumerate(designs):
        if isinstance(d, tuple) and len(d) == 2:
            p, d = d
        else:
            p = prep.plant if plants is None else plants[k]
        if not isinstance(p, PlantModel) or not isinstance(d, ControllerDesign):
            raise SimulationError(f"designs[{k}] must be a ControllerDesign or a (PlantModel, "
                                  f"ControllerDesign) pair", field="designs")
        out.append((p, d))
    return out


def replay_objectives(log: ServoLog | PreparedReplay, designs: Sequence[Any], *,
                      controller: str, profile: MachineProfile | None = None,
                      plants: Sequence[PlantModel] | None = None, seed: int = 0,
                      smooth_hz: float | None = None, threads: int | None = None
                      ) -> list[ObjectiveMetrics]:
    """Replay one recorded test through many designs; objective numbers only.

    Parameters
    ----------
    log : ServoLog or PreparedReplay
        The recorded test, or its :func:`prepare_replay` (prepare once when replaying the
        same test repeatedly; then ``profile`` and ``smooth_hz`` are not used).
    designs : sequence
        ``ControllerDesign`` per replay (on the prepared plant, or on ``plants[k]``), or
        ``(PlantModel, ControllerDesign)`` pairs (a plant per draw of identified model
        parameters, e.g. ``PlantModel.from_profile(drawn_profile,
        encoder_resolution_mm=prep.plant.axes['x'].encoder_resolution_mm,
        feedback=prep.plant.feedback)``). A single design is accepted too.
    controller : str
        The configuration every design runs (``'P+ZPETC+DDOB+CCC+NC'``...).
    profile : MachineProfile
        Required with a ServoLog (:func:`prepare_replay`).
    plants : sequence of PlantModel, optional
        One plant per design (instead of pairs).
    seed : int
        Measurement-noise seed, the same for every design (common random numbers; the
        identified plants have no noise).
    smooth_hz : float, optional
        Command smoothing cut-off [Hz] when ``log`` is a ServoLog (as
        :func:`prepare_replay`).
    threads : int, optional
        Replays at once (default one per core).

    Returns
    -------
    list of ObjectiveMetrics
        In the order of ``designs``; equal to the full analysis of each replay
        (:func:`dbbkit.sim.replay.replay` with that design and ``seed``).

    Raises
    ------
    SimulationError
        Bad designs or plants (axes missing, another sample period), unknown controller.
    """
    from dbbkit.sim.kernel import closed_loop_batch
    from dbbkit.sim.simulate import kernel_inputs

    if isinstance(log, PreparedReplay):
        prep = log
    else:
        if profile is None:
            raise SimulationError("replay_objectives needs the profile with a ServoLog (or a "
                                  "prepare_replay result)", field="profile")
        prep = prepare_replay(log, profile, smooth_hz=smooth_hz)
    name = Configuration.parse(controller).name
    pairs = _pairs(prep, designs, plants)
    ts = prep.plant.sample_period_s
    for k, (p, _) in enumerate(pairs):
        if not math.isclose(p.sample_period_s, ts, rel_tol=1e-9) or \
                not math.isclose(p.lead_mm, prep.plant.lead_mm, rel_tol=1e-12):
            raise SimulationError(f"plant {k} has another sample period or lead than the "
                                  f"recording's", field="plants")
    md = {**prep.metadata, "controller": name}
    ev = prep.evaluation
    axes = prep.axes
    out: list[ObjectiveMetrics] = []
    memo: dict = {}      # one plant check / NC torque per object, for this reference
    for start in range(0, len(pairs), CHUNK):
        chunk = pairs[start:start + CHUNK]
        runs = [kernel_inputs(p, d, name, prep.reference_mm, metadata=md, seed=seed,
                              geometry=prep.geometry, memo=memo).args for p, d in chunk]
        fb, vmax, cmax = closed_loop_batch(runs, threads=threads)
        ref = runs[0][0]
        for d in range(len(chunk)):
            out.append(_metrics(ev, axes, ref, fb[d], vmax[d], cmax[d]))
    return out


def _metrics(ev, axes, ref, fb, vmax, cmax) -> ObjectiveMetrics:
    """The analysis' reductions of one run (:func:`dbbkit.dbb.analyze.analyze`)."""
    idx = {a: i for i, a in enumerate(axes)}
    tmax, trms = {}, {}
    for a in ev.tracking_axes:
        e = (ref[idx[a]] - fb[idx[a]]) * MM_TO_UM
        r = max_rms_um(np.concatenate([e[w] for w in ev.windows]))
        tmax[a], trms[a] = r["max"], r["rms"]
    cmax_um = crms_um = None
    if ev.path is not None:
        u, v = ev.plane
        ce = ev.path.contour_error_mm(fb[idx[u]], fb[idx[v]]) * MM_TO_UM
        r = max_rms_um(np.concatenate([ce[w] for w in ev.windows]))
        cmax_um, crms_um = r["max"], r["rms"]
    return ObjectiveMetrics(contour_max_um=cmax_um, contour_rms_um=crms_um,
                            tracking_max_um=tmax, tracking_rms_um=trms,
                            vcmd_max_rpm={a: float(vmax[i]) for i, a in enumerate(axes)},
                            cur_max_A={a: float(cmax[i]) for i, a in enumerate(axes)})
