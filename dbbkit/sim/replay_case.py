"""Fast replays: one recorded test prepared once for many objective replays.

:func:`replay_case` builds the :class:`~dbbkit.sim.prediction.ReplayCase` that the tuner
(:mod:`dbbkit.sim.tuning`) and the prediction intervals
(:func:`dbbkit.sim.replay_log.prediction_intervals`) replay designs on: the prepared
reference, the identified plant with the recording's feedback quantum, the CCC geometry,
the evaluation window and commanded path of the full analysis of one replay, the
recording's actuator maxima and its measurement noise (:func:`noise_levels`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dbbkit.control.design import ControllerDesign
from dbbkit.errors import SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.configuration import FULL, Configuration
from dbbkit.log.model import ServoLog
from dbbkit.sim.conditioning import command_quantum_mm, prepare_reference
from dbbkit.sim.prediction import ReplayCase
from dbbkit.sim.replay_inputs import check_inputs, log_name, replay_plant
from dbbkit.sim.simulate import run_closed_loop

__all__ = ["noise_levels", "replay_case"]


def noise_levels(log: ServoLog, axes: Sequence[str], quantum_mm: float
                 ) -> tuple[dict[str, float], dict[str, float]]:
    """Feedback [mm] and velocity [rpm] measurement noise of a recording per axis.

    The spread at standstill (samples where the command holds still for the first
    dwell, at least 20 of them), floored by the quantisation noise ``q / sqrt(12)`` of the
    signal's quantum (the encoder count; the recorder's velocity step).

    Parameters
    ----------
    log : ServoLog
        The recorded test (``a_cmd``, ``a_fb``, and ``a_vel`` when recorded).
    axes : sequence of str
        The axes to measure.
    quantum_mm : float
        The feedback quantum [mm] (0 when not quantised).

    Returns
    -------
    feedback_mm : dict axis -> float
        Feedback noise standard deviation [mm].
    velocity_rpm : dict axis -> float
        Velocity noise standard deviation [rpm] (0 without ``a_vel``).
    """
    fb, vel = {}, {}
    for a in axes:
        cmd = np.asarray(log[f"{a}_cmd"], float)
        moving = np.flatnonzero(np.abs(cmd - cmd[0]) > 0)
        still = slice(0, int(moving[0]) if moving.size else cmd.size)
        f = np.asarray(log[f"{a}_fb"], float)
        sfb = float(np.std(f[still])) if still.stop >= 20 else 0.0
        fb[a] = max(sfb, quantum_mm / math.sqrt(12.0))
        v = log.get(f"{a}_vel")
        if v is None:
            vel[a] = 0.0
            continue
        v = np.asarray(v, float)
        qv = command_quantum_mm(v, min_quantum_mm=1e-9) or 0.0
        sv = float(np.std(v[still])) if still.stop >= 20 else 0.0
        vel[a] = max(sv, qv / math.sqrt(12.0))
    return fb, vel


def replay_case(log: ServoLog, profile: MachineProfile, *, paper: ControllerDesign | None = None,
                controller: Configuration | str = FULL, smooth_hz: float | None = None
                ) -> ReplayCase:
    """Prepare one recorded test for fast replays (module docstring).

    Parameters
    ----------
    log : ServoLog
        A recorded circle, line or path test in a plane of the profile's axes.
    profile : MachineProfile
        The identified machine.
    paper : ControllerDesign, optional
        The design of the one full replay that finds the evaluation window (default
        ``design(profile)``).
    controller : Configuration or str
        The configuration of that replay (default the full integrated controller).
    smooth_hz : float, optional
        Reference smoothing [Hz] (:func:`dbbkit.sim.conditioning.prepare_reference`).

    Returns
    -------
    ReplayCase
        What every fast replay of the test shares.

    Raises
    ------
    SimulationError
        As :func:`dbbkit.sim.replay_log.replay` (no commands, sample period or lead mismatch).
    """
    from dbbkit.dbb.analyze import analyze_details
    from dbbkit.sim import trajectories as tr

    conf = Configuration.parse(controller)
    name = log_name(log)
    cmd_axes = check_inputs(log, profile, name)
    axes = tuple(a for a in cmd_axes if a in profile.axes)
    if len(axes) < 2:
        raise SimulationError("tuning needs a test in a plane (two axes of the profile)",
                              path=name, field="axes")
    reference, _ = prepare_reference(log, axes, smooth_hz=smooth_hz)
    plant, quantum = replay_plant(profile, log, axes)
    md = {k: v for k, v in log.metadata.to_mapping().items()
          if k not in ("controller", "source", "seed", "sample_period_s")}
    md.update({"source": "dbbkit-tune", "replay_of": name})
    ts = profile.sample_period_s
    if md.get("test") == "circle" and md.get("radius_mm"):
        geom = tr.circle_geometry(reference[axes[0]], reference[axes[1]],
                                  (float(md.get("center_x_mm") or 0.0),
                                   float(md.get("center_y_mm") or 0.0)),
                                  float(md["radius_mm"]), str(md.get("direction") or "ccw"))
    else:
        geom = tr.sampled_geometry(reference[axes[0]], reference[axes[1]], ts)
    if paper is None:
        from dbbkit.control.design import design
        paper = design(profile)
    sim = run_closed_loop(plant, paper, conf, reference,
                          metadata={**md, "controller": conf.name}, geometry=geom)
    det = analyze_details(sim)
    if not det.runs:
        raise SimulationError("the replayed test has no evaluation window", path=name)
    window = np.zeros(sim.n_samples, dtype=bool)
    for r in det.runs:
        window |= np.asarray(r.window, bool)
    path = det.path
    if path is None:
        raise SimulationError("fast replays need a circle, line or path test", path=name)
    rec_max = {}
    for a in axes:
        for sig in ("vcmd", "cur"):
            col = log.get(f"{a}_{sig}")
            if col is not None:
                rec_max[f"{sig}_{a}"] = float(np.max(np.abs(col)))
    fbn, veln = noise_levels(log, axes, quantum or 0.0)
    return ReplayCase(name, log, axes, reference, plant, md, geom, window, path, rec_max,
                      fbn, veln, log.metadata.feed_mm_min, log.metadata.direction,
                      float(quantum or 0.0))
