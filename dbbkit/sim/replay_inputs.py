"""What a replay takes from a recording: its name, the input checks, the recorded
configuration and the plant with the recording's feedback quantum.

Shared by the full replay (:mod:`dbbkit.sim.replay_log`), the fast replays
(:mod:`dbbkit.sim.replay_case`) and the objective replays (:mod:`dbbkit.sim.objective`),
so that all of them refuse the same inputs with the same messages.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from dbbkit.errors import SimulationError
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import AXES, ServoLog
from dbbkit.sim.conditioning import command_quantum_mm
from dbbkit.sim.machine import PlantModel

__all__ = ["log_name", "check_inputs", "recorded_configuration", "replay_plant"]


def log_name(log: ServoLog, k: int = 0) -> str:
    """The name a replay gives a recorded log: its file name, or ``log<k>``.

    Parameters
    ----------
    log : ServoLog
        The recorded log.
    k : int
        Its index, for a log that was not read from a file.

    Returns
    -------
    str
        The file name of ``log.source_path``, or ``log<k>`` for a log in memory.
    """
    return os.path.basename(log.source_path) if log.source_path else f"log{k}"


def check_inputs(log: ServoLog, profile: MachineProfile, name: str) -> tuple[str, ...]:
    """Check that a log can be replayed with a profile; the axes it commands.

    Parameters
    ----------
    log : ServoLog
        The recorded test.
    profile : MachineProfile
        The identified machine.
    name : str
        The log's name in the messages (:func:`log_name`).

    Returns
    -------
    tuple of str
        The axes with a commanded position ``a_cmd``, in :data:`~dbbkit.log.model.AXES`
        order.

    Raises
    ------
    SimulationError
        Not a ServoLog or a MachineProfile, no commands, commands that never move, a
        sample period or lead different from the profile's.
    """
    if not isinstance(log, ServoLog):
        raise SimulationError("replay needs a ServoLog (dbbkit.read_log)", field="log")
    if not isinstance(profile, MachineProfile):
        raise SimulationError("replay needs a MachineProfile (dbbkit.load_profile or "
                              "dbbkit.identify)", field="profile")
    cmd_axes = tuple(a for a in AXES if f"{a}_cmd" in log.columns)
    if not cmd_axes:
        raise SimulationError("the log has no commanded positions (x_cmd, y_cmd...): replay "
                              "needs the command trajectory; record the command signals or map "
                              "them with --map", path=name, field="x_cmd")
    moving = [a for a in cmd_axes if np.ptp(log[f"{a}_cmd"]) > 0]
    if not moving:
        raise SimulationError("the commanded positions never move: nothing to replay; give a "
                              "log of a circle, line or path test", path=name, field="x_cmd")
    ts, tp = log.sample_period_s, profile.sample_period_s
    if not math.isclose(ts, tp, rel_tol=1e-6):
        raise SimulationError(f"the log is sampled every {ts:g} s but the profile "
                              f"'{profile.machine}' at {tp:g} s: resample the log to {tp:g} s "
                              f"(or record at that period), or identify the machine from logs "
                              f"sampled at {ts:g} s", path=name, field="sample_period_s")
    lead = log.metadata.lead_mm
    if lead is not None and not math.isclose(lead, profile.lead_mm, rel_tol=1e-6):
        raise SimulationError(f"the log's lead_mm {lead:g} differs from the profile's "
                              f"{profile.lead_mm:g}: replay the log with the profile of its "
                              f"machine", path=name, field="lead_mm")
    return cmd_axes


def recorded_configuration(log: ServoLog, notes: list[str]
                           ) -> tuple[str | None, Configuration | None]:
    """The configuration a log was recorded with (metadata ``controller``).

    Parameters
    ----------
    log : ServoLog
        The recorded test.
    notes : list of str
        Receives a note when the configuration is missing or cannot be simulated.

    Returns
    -------
    name : str or None
        Canonical name; the raw text when it is not a configuration dbbkit can simulate;
        None without metadata ``controller``.
    configuration : Configuration or None
        The configuration (None when there is none or it cannot be simulated).
    """
    ctrl = log.metadata.controller
    if not ctrl:
        notes.append("the log's metadata has no 'controller': the recorded configuration "
                     "cannot be replayed, so the model is not validated (set the metadata "
                     "'controller', e.g. P+VFF)")
        return None, None
    conf = Configuration.parse_or_none(ctrl)
    if conf is not None:
        return conf.name, conf
    notes.append(f"the recorded controller {ctrl!r} is not a configuration dbbkit can "
                 f"simulate (blocks P, VFF, ZPETC, DDOB, CCC, NC): the model is not "
                 f"validated; predictions are compared with the measured recording only")
    return ctrl, None


def replay_plant(profile: MachineProfile, log: ServoLog, axes: Sequence[str]
                 ) -> tuple[PlantModel, float | None]:
    """The identified plant a log is replayed on, with the recording's feedback quantum.

    Parameters
    ----------
    profile : MachineProfile
        The identified machine.
    log : ServoLog
        The recorded test: its feedback's quantum is the plant's encoder resolution (0 when
        the feedback is not quantised), its metadata ``feedback`` the plant's feedback
        topology (``encoder`` unless ``linear_scale``).
    axes : sequence of str
        The replayed axes.

    Returns
    -------
    plant : PlantModel
        :meth:`~dbbkit.sim.machine.PlantModel.from_profile`.
    quantum_mm : float or None
        The feedback quantum [mm], None when not quantised.
    """
    qs = [command_quantum_mm(log[f"{a}_fb"]) for a in axes if f"{a}_fb" in log.columns]
    quantum = max((q for q in qs if q is not None), default=0.0)
    fbk = log.metadata.feedback if log.metadata.feedback in ("encoder", "linear_scale") \
        else "encoder"
    return PlantModel.from_profile(profile, encoder_resolution_mm=quantum, feedback=fbk), \
        (quantum or None)
