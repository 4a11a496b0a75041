"""Library entry points of the simulator: :func:`run_closed_loop` and :func:`simulate`.

:func:`run_closed_loop` runs any controller configuration of DESIGN.md (``P``,
``P+ZPETC``, ``P+ZPETC+DDOB``, ``P+ZPETC+DDOB+CCC``, ``P+ZPETC+DDOB+CCC+NC``, ``P+VFF``, or
any other ``+``-combination of those blocks) on a :class:`~dbbkit.sim.machine.PlantModel`
with a :class:`~dbbkit.control.design.ControllerDesign`, against given reference
positions, in the one kernel (:mod:`dbbkit.sim.kernel`). The replay uses it with
identified plants and recorded commands. :func:`simulate` builds the machine, the design
and the test trajectory by name (what ``dbbkit simulate`` calls).

Derived reference signals (precomputed from the reference, as a CNC interpolator would):
``dr/dt`` by central differences [mm/s]; ``v_ref = 60 / lead * dr/dt`` [rpm] drives the
friction compensator (NC, :func:`dbbkit.control.friction_comp.compensation_torque`); VFF
adds ``vff_gain * dr/dt`` to the velocity command.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbbkit.control.design import (AxisDesign, ControllerDesign, DdobFilter, ZpetcFilter)
from dbbkit.errors import DbbkitError, SimulationError
from dbbkit.ident.profile import MachineProfile, load_profile
from dbbkit.log import configuration as _conf
from dbbkit.log.configuration import Configuration
from dbbkit.log.model import AXES, Metadata, ServoLog
from dbbkit.sim import trajectories as tr
from dbbkit.sim.machine import PlantModel, paper_vmc

#: the blocks and the configurations of DESIGN.md by name (:mod:`dbbkit.log.configuration`
#: holds the one list; these are its names, for callers that name configurations as text)
BLOCKS = _conf.BLOCKS
CONFIGURATIONS = tuple(c.name for c in _conf.CONFIGURATIONS)
FULL = _conf.FULL.name
TESTS = ("circle", "line", "rectangle", "sweep", "prbs", "chirp")
OPEN_LOOP = "open-loop"


def parse_controller(controller: str | Configuration) -> tuple[str, frozenset[str]]:
    """Canonical name and block set of a configuration (``'p+zpetc'`` -> ``'P+ZPETC'``).

    :meth:`Configuration.parse <dbbkit.log.configuration.Configuration.parse>` as a
    ``(name, blocks)`` pair, for callers that have not moved to the object.

    Parameters
    ----------
    controller : str or Configuration
        A configuration name (any form :meth:`~dbbkit.log.configuration.Configuration.parse`
        reads).

    Returns
    -------
    name : str
        Canonical name.
    blocks : frozenset of str
        Its blocks.

    Raises
    ------
    ConfigurationError
        Unknown or repeated blocks, or no ``P`` (a :class:`~dbbkit.errors.SimulationError`).
    """
    conf = Configuration.parse(controller)
    return conf.name, conf.blocks


# ---- the kernel call ---------------------------------------------------------------------------
def _pad(rows: list[np.ndarray], min_len: int = 1) -> np.ndarray:
    n = max([min_len] + [len(r) for r in rows])
    out = np.zeros((len(rows), n))
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def _norm(num: Any, den: Any) -> tuple[np.ndarray, np.ndarray]:
    n = np.asarray(num, dtype=float)
    d = np.asarray(den, dtype=float)
    if d.size == 0 or d[0] == 0:
        raise SimulationError("filter denominator needs a non-zero leading coefficient")
    return n / d[0], d / d[0]


def _per_sample(rows: list[np.ndarray | None], n: int) -> tuple[np.ndarray, int]:
    """Stack per-axis per-sample arrays, or a (A, 1) zero array when all are None."""
    if all(r is None for r in rows):
        return np.zeros((len(rows), 1)), 0
    return np.vstack([np.zeros(n) if r is None else np.asarray(r, float) for r in rows]), -1


def _kernel():
    from dbbkit.sim import kernel
    return kernel


@dataclass(frozen=True, eq=False)
class KernelInputs:
    """One closed-loop run prepared for the kernel (:func:`kernel_inputs`).

    Attributes
    ----------
    axes : tuple of str
        The simulated axes, in kernel order.
    reference_mm : (A, N) ndarray
        The nominal reference [mm] (the simulated log's ``a_cmd``).
    t_s : (N,) ndarray
        Time [s].
    controller : str
        Canonical configuration name (or ``'open-loop'``).
    args : tuple
        The 32 inputs of :func:`dbbkit.sim.kernel.closed_loop` (without its outputs).
    """

    axes: tuple[str, ...]
    reference_mm: np.ndarray
    t_s: np.ndarray
    controller: str
    args: tuple


def kernel_inputs(plant: PlantModel, design: ControllerDesign | None,
                  controller: str | Configuration,
                    reference_mm: Mapping[str, np.ndarray], *,
                    metadata: Mapping[str, Any] | None = None, seed: int = 0,
                    geometry: tr.PathGeometry | None = None,
                    velocity_command_rpm: Mapping[str, np.ndarray] | None = None,
                    x0_mm: Mapping[str, float] | None = None,
                    load_torque: Mapping[str, np.ndarray] | None = None,
                    ddob_in_open_loop: bool = False,
                    memo: dict | None = None) -> KernelInputs:
    """The prepared inputs of one closed-loop run (what :func:`run_closed_loop` simulates).

    Parameters are those of :func:`run_closed_loop`, and ``memo``: a dict kept across
    calls that prepare runs of one reference (many designs): the plant's stability check
    and the friction compensator's torque are then computed once per plant and compensator
    object (keyed by identity; the objects are immutable). The kernel arguments
    (:attr:`KernelInputs.args`) run in :func:`dbbkit.sim.kernel.closed_loop` (one run) or,
    many at once, :func:`dbbkit.sim.kernel.closed_loop_batch` (what
    :mod:`dbbkit.sim.objective` does for parameter draws and tuning candidates).

    Parameters
    ----------
    plant, design, controller, reference_mm, metadata, seed, geometry
        As :func:`run_closed_loop`.
    velocity_command_rpm, x0_mm, load_torque, ddob_in_open_loop
        As :func:`run_closed_loop`.
    memo : dict, optional
        Kept by the caller across the runs of one reference (see above).

    Returns
    -------
    KernelInputs
        The kernel's arguments, the axes, the reference [mm], the time base [s] and the
        canonical controller name.

    Raises
    ------
    SimulationError
        As :func:`run_closed_loop`.
    """
    if memo is None or ("check", id(plant)) not in memo:
        plant.check()
        if memo is not None:
            memo[("check", id(plant))] = plant     # keeps the object (and its id) alive
    axes = tuple(a for a in AXES if a in reference_mm)
    if not axes or len(axes) != len(reference_mm):
        raise SimulationError(f"reference axes must be among {', '.join(AXES)}; got "
                              f"{', '.join(map(str, reference_mm))}", field="reference_mm")
    missing = [a for a in axes if a not in plant.axes]
    if missing:
        raise SimulationError(f"the plant '{plant.machine}' has no axis {', '.join(missing)}",
                              field="axes")
    ref = np.vstack([np.asarray(reference_mm[a], dtype=float) for a in axes])
    n = ref.shape[1]
    if n < 2 or not np.all(np.isfinite(ref)):
        raise SimulationError("reference needs >= 2 finite samples per axis",
                              field="reference_mm")
    ts, lead = plant.sample_period_s, plant.lead_mm
    open_loop = controller == OPEN_LOOP
    if open_loop:
        if velocity_command_rpm is None:
            raise SimulationError("controller 'open-loop' needs velocity_command_rpm",
                                  field="velocity_command_rpm")
        name, blocks = OPEN_LOOP, frozenset({"DDOB"} if ddob_in_open_loop else ())
    else:
        conf = Configuration.parse(controller)
        name, blocks = conf.name, conf.blocks
    if design is None and (not open_loop or ddob_in_open_loop):
        raise SimulationError(f"controller {name} needs a design", field="design")
    if design is not None:
        if not math.isclose(design.sample_period_s, ts, rel_tol=1e-9):
            raise SimulationError(f"design sample period {design.sample_period_s} s differs from "
                                  f"the plant's {ts} s", field="sample_period_s")
        lacking = [a for a in axes if a not in design.axes]
        if lacking:
            raise SimulationError(f"the design has no axis {', '.join(lacking)}", field="axes")
    if "CCC" in blocks and len(axes) < 2:
        raise SimulationError("CCC needs two axes in the reference", field="controller")

    dr = np.gradient(ref, axis=1) / ts                      # mm/s
    v_ref_rpm = dr * 60.0 / lead
    ad: list[AxisDesign | None] = [None if design is None else design.axes[a] for a in axes]

    # feedforward / open-loop velocity command
    if open_loop:
        ff = np.vstack([np.asarray(velocity_command_rpm.get(a, np.zeros(n)), float)
                        for a in axes])
        if ff.shape[1] != n:
            raise SimulationError("velocity_command_rpm and reference_mm differ in length",
                                  field="velocity_command_rpm")
        ffmask = -1
    elif "VFF" in blocks:
        ff = np.vstack([d.vff_gain * dr[i] for i, d in enumerate(ad)])
        ffmask = -1
    else:
        ff, ffmask = np.zeros((len(axes), 1)), 0

    # ZPETC: the position command read ahead in the command buffer
    k = _kernel()
    if "ZPETC" in blocks:
        rz = np.vstack([k.zpetc_command(ref[i], d.zpetc.coef, int(d.zpetc.preview))
                        for i, d in enumerate(ad)])
    else:
        rz = ref
    kp = np.array([0.0 if d is None else float(d.kp_rpm_per_mm) for d in ad])

    # DDOB
    f1, f2 = [], []
    for d in ad:
        if "DDOB" in blocks:
            f1.append(_norm(d.ddob.f1_num, d.ddob.f1_den))
            f2.append(_norm(d.ddob.f2_num, d.ddob.f2_den))
            if f2[-1][0].size and f2[-1][0][0] != 0:
                raise SimulationError("DDOB F2 must be strictly proper (act on past w)",
                                      field="ddob")
        else:
            f1.append((np.zeros(1), np.ones(1)))
            f2.append((np.zeros(1), np.ones(1)))
    f1n, f1d = _pad([f[0] for f in f1]), _pad([f[1] for f in f1])
    f2n, f2d = _pad([f[0] for f in f2]), _pad([f[1] for f in f2])

    # NC and load torques
    t = np.arange(n) * ts
    known: list[np.ndarray | None] = []
    for i, a in enumerate(axes):
        tau = None
        if "NC" in blocks:
            fc = ad[i].friction_comp
            if fc is None:
                raise SimulationError(f"NC needs a friction compensator for axis {a}; the "
                                      "profile has no friction model", field="friction_comp")
            from dbbkit.control.friction_comp import compensation_torque
            key = ("nc", id(fc), i)
            if memo is not None and key in memo:
                tau = memo[key][1]
            else:
                tau = np.asarray(compensation_torque(fc, v_ref_rpm[i]), float)
                if memo is not None:
                    memo[key] = (fc, tau)

        cut = plant.axes[a].cutting
        if cut is not None:
            tau = (0.0 if tau is None else tau) - cut.torque(t)
        if load_torque is not None and a in load_torque:
            tau = (0.0 if tau is None else tau) - np.asarray(load_torque[a], float)
        known.append(tau)
    tau_known, tmask = _per_sample(known, n)

    # plant arrays
    pa = [plant.axes[a] for a in axes]
    vn = _pad([_norm(p.velocity_num, p.velocity_den)[0] for p in pa])
    vd = _pad([_norm(p.velocity_num, p.velocity_den)[1] for p in pa])
    gn = _pad([_norm(p.drive_num, p.drive_den)[0] for p in pa], 2)
    gd = _pad([_norm(p.drive_num, p.drive_den)[1] for p in pa])
    fric = np.array([[p.friction.coulomb_pos, p.friction.viscous_pos, p.friction.coulomb_neg,
                      p.friction.viscous_neg] for p in pa])
    backlash = np.array([p.backlash_mm for p in pa])
    quantum = np.array([p.encoder_resolution_mm for p in pa])
    x0 = np.array([ref[i, 0] if x0_mm is None or a not in x0_mm else float(x0_mm[a])
                   for i, a in enumerate(axes)])

    # noise: an independent, reproducible stream per (seed, axis, signal)
    noise = []
    for kind, attr in enumerate(("noise_fb_mm", "noise_vel_rpm", "noise_cur")):
        rows = []
        for i, a in enumerate(axes):
            sd = getattr(pa[i], attr)
            rows.append(None if sd == 0 else
                        sd * np.random.default_rng([int(seed), AXES.index(a), kind])
                        .standard_normal(n))
        noise.append(rows)
    if all(r is None for rows in noise for r in rows):
        nfb = nvel = ncur = np.zeros((len(axes), 1))
        nmask = 0
    else:
        nfb, nvel, ncur = (np.vstack([np.zeros(n) if r is None else r for r in rows])
                           for rows in noise)
        nmask = -1

    # geometry for CCC
    sin_t = cos_t = kappa = np.zeros(1)
    if "CCC" in blocks:
        geom = geometry or _default_geometry(ref[0], ref[1], metadata, ts)
        sin_t, cos_t, kappa = (np.ascontiguousarray(g, dtype=float)
                               for g in (geom.sin_t, geom.cos_t, geom.kappa))
        if not (sin_t.size == cos_t.size == kappa.size == n):
            raise SimulationError("geometry arrays must have one value per sample",
                                  field="geometry")

    args = (ref, rz, kp, np.ascontiguousarray(ff), ffmask,
            int(not open_loop), float(design.ccc_gain if design is not None else 0.0),
            sin_t, cos_t, kappa, int("CCC" in blocks),
            f1n, f1d, f2n, f2d, int("DDOB" in blocks),
            vn, vd, gn, gd, fric, tau_known, tmask,
            float(lead / 60.0 * ts), backlash, int(plant.feedback == "linear_scale"),
            quantum, x0, nfb, nvel, ncur, nmask)
    return KernelInputs(axes=axes, reference_mm=ref, t_s=t, controller=name, args=args)


def run_closed_loop(plant: PlantModel, design: ControllerDesign | None,
                    controller: str | Configuration,
                    reference_mm: Mapping[str, np.ndarray], *,
                    metadata: Mapping[str, Any] | None = None, seed: int = 0,
                    geometry: tr.PathGeometry | None = None,
                    velocity_command_rpm: Mapping[str, np.ndarray] | None = None,
                    x0_mm: Mapping[str, float] | None = None,
                    load_torque: Mapping[str, np.ndarray] | None = None,
                    ddob_in_open_loop: bool = False) -> ServoLog:
    """Simulate one test: reference in, a ServoLog with every canonical signal out.

    Parameters
    ----------
    plant : PlantModel
    design : ControllerDesign or None
        Gains and filters per axis; required for every closed-loop configuration (None
        only for open-loop runs).
    controller : str or Configuration
        Configuration (:class:`~dbbkit.log.configuration.Configuration` or a name it
        parses), or ``'open-loop'`` with
        ``velocity_command_rpm`` (identification runs: the position loop is open).
    reference_mm : mapping axis -> array
        Nominal reference positions [mm], one sample per ``plant.sample_period_s``; the
        ZPETC preview reads ahead in it (the command buffer), held at the ends.
    metadata : mapping, optional
        Metadata keys (DESIGN.md) merged over the defaults (machine, controller,
        sample_period_s, lead_mm, feedback, source=dbbkit-sim; extra keys are kept, and
        the seed is recorded as the extra key ``seed``).
    seed : int
        Seeds the measurement noise (one independent stream per axis and signal).
    geometry : PathGeometry, optional
        CCC tangent and curvature; default from ``metadata`` (a circle's centre, radius and
        direction: :func:`~dbbkit.sim.trajectories.circle_geometry`) or from the samples
        (:func:`~dbbkit.sim.trajectories.sampled_geometry`).
    velocity_command_rpm : mapping axis -> array, optional
        Open-loop velocity command (with ``controller='open-loop'``).
    x0_mm : mapping axis -> float, optional
        Initial position; default the first reference sample.
    load_torque : mapping axis -> array, optional
        Extra disturbance torque per sample (added to each axis's ``CuttingForce``).
    ddob_in_open_loop : bool
        With ``controller='open-loop'``: keep the disturbance observer in the velocity
        loop (an identification run of the DDOB-compensated drive).

    Returns
    -------
    ServoLog
        Columns ``t``, and per axis ``a_cmd`` (nominal reference), ``a_fb`` (quantised
        feedback), ``a_vcmd`` (velocity command ``w``), ``a_vel`` (measured velocity),
        ``a_cur`` (drive torque command, friction-model unit).

    Raises
    ------
    SimulationError
        Unknown controller, axes missing from the plant or design, inconsistent lengths
        or sample periods, missing friction compensator for NC.
    """
    inp = kernel_inputs(plant, design, controller, reference_mm, metadata=metadata, seed=seed,
                        geometry=geometry, velocity_command_rpm=velocity_command_rpm,
                        x0_mm=x0_mm, load_torque=load_torque,
                        ddob_in_open_loop=ddob_in_open_loop)
    axes, ref, t, name, n = inp.axes, inp.reference_mm, inp.t_s, inp.controller, inp.t_s.size
    ts, lead = plant.sample_period_s, plant.lead_mm
    out = np.zeros((5, len(axes), n))
    _kernel().closed_loop(*inp.args, out[0], out[1], out[2], out[3], out[4])
    cols: dict[str, np.ndarray] = {"t": t}
    for i, a in enumerate(axes):
        cols[f"{a}_cmd"] = ref[i]
        cols[f"{a}_fb"] = out[0, i]
        cols[f"{a}_vcmd"] = out[1, i]
        cols[f"{a}_vel"] = out[2, i]
        cols[f"{a}_cur"] = out[3, i]
    md: dict[str, Any] = {"sample_period_s": ts, "machine": plant.machine, "controller": name,
                          "lead_mm": lead, "feedback": plant.feedback, "source": "dbbkit-sim"}
    md.update({k_: v for k_, v in (metadata or {}).items() if v is not None})
    md["seed"] = str(int(seed))
    try:
        meta = Metadata.from_mapping(md)
    except DbbkitError as exc:
        raise SimulationError(str(exc), field=exc.field) from None
    units = {f"{a}_cur": plant_torque_unit(plant, a) for a in axes}
    return ServoLog(columns=cols, metadata=meta, units=units, source_format="memory")


def plant_torque_unit(plant: PlantModel, axis: str) -> str:
    """Torque unit of the plant's friction model (``A`` unless the profile says otherwise).

    Parameters
    ----------
    plant : PlantModel
        The simulated machine.
    axis : str
        ``'x'``, ``'y'`` or ``'z'``.

    Returns
    -------
    str
        The unit of the ``<axis>_cur`` signal the simulation writes.
    """
    prof = plant.profile
    if isinstance(prof, MachineProfile) and axis in prof.axes and prof.axes[axis].friction:
        return prof.axes[axis].friction.torque_unit
    return "A"


def _default_geometry(x: np.ndarray, y: np.ndarray, metadata: Mapping[str, Any] | None,
                      ts: float) -> tr.PathGeometry:
    md = dict(metadata or {})
    if md.get("test") == "circle" and md.get("radius_mm"):
        centre = (float(md.get("center_x_mm") or 0.0), float(md.get("center_y_mm") or 0.0))
        return tr.circle_geometry(x, y, centre, float(md["radius_mm"]),
                                  str(md.get("direction") or "ccw").lower())
    return tr.sampled_geometry(x, y, ts)


#: Recorder resolution of the sample logs (powers of two, so that float64 values end in
#: zero bits and compress): positions 2^-24 mm (0.06 nm), velocities 2^-12 rpm,
#: current 2^-16 A. Far below the encoder count (1 um) and any analysis threshold.
RECORDER_LSB = {"cmd": 2.0 ** -24, "fb": 2.0 ** -24, "vcmd": 2.0 ** -12, "vel": 2.0 ** -12,
                "cur": 2.0 ** -16}


def round_to_recorder(log: ServoLog, lsb: Mapping[str, float] = RECORDER_LSB) -> ServoLog:
    """``log`` with every signal rounded to the nearest multiple of its recorder LSB.

    A fixed-point recorder model: the rounding is exact in binary, so the float64 values
    carry trailing zero bits (what makes the sample logs compress 2-2.5x in MCAP).

    Parameters
    ----------
    log : ServoLog
        A simulated log.
    lsb : mapping of str to float
        The resolution per signal suffix (``cmd``, ``fb`` [mm], ``vcmd``, ``vel`` [rpm],
        ``cur`` [A]); ``t`` is never rounded.

    Returns
    -------
    ServoLog
        The same log with rounded signals.
    """
    cols = {}
    for name, arr in log.columns.items():
        q = lsb.get(name.partition("_")[2]) if name != "t" else None
        cols[name] = arr if not q else np.round(arr / q) * q
    return log.replace(columns=cols)


# ---- machines and designs by name ------------------------------------------------------------
def resolve_machine(machine: str | os.PathLike | MachineProfile | PlantModel
                    ) -> tuple[PlantModel, MachineProfile]:
    """The plant and profile of ``'paper-vmc'``, a profile path, a profile or a plant.

    Parameters
    ----------
    machine : str, path, MachineProfile or PlantModel
        ``'paper-vmc'`` (the built-in machine), a profile JSON file, a profile (its
        identified plant) or a plant that carries its profile.

    Returns
    -------
    plant : PlantModel
        The machine to simulate.
    profile : MachineProfile
        The profile the controller is designed from.

    Raises
    ------
    SimulationError
        Unknown machine name or missing file; a plant without a profile.
    """
    if isinstance(machine, PlantModel):
        prof = machine.profile
        if not isinstance(prof, MachineProfile):
            raise SimulationError("this plant carries no profile to design a controller from; "
                                  "pass design=", field="machine")
        return machine, prof
    if isinstance(machine, MachineProfile):
        return PlantModel.from_profile(machine), machine
    if str(machine) == "paper-vmc":
        plant = paper_vmc()
        return plant, plant.profile
    if not os.path.exists(os.fspath(machine)):
        raise SimulationError(f"unknown machine {str(machine)!r}: give 'paper-vmc' or a "
                              "profile JSON file", field="machine")
    prof = load_profile(machine)
    return PlantModel.from_profile(prof), prof


def design_for(profile: MachineProfile, design: str | ControllerDesign | None = "auto"
               ) -> ControllerDesign:
    """The controller design a simulation runs.

    Parameters
    ----------
    profile : MachineProfile
        The machine the design is for.
    design : ``'auto'``, ``'paper-printed'``, ControllerDesign or None
        ``'auto'`` (or None): :func:`dbbkit.control.design.design` of the profile;
        ``'paper-printed'``: the paper's printed coefficients
        (:func:`paper_printed_design`); a design is returned as is.

    Returns
    -------
    ControllerDesign
        Gains and filters per axis.

    Raises
    ------
    SimulationError
        An unknown design name.
    """
    if isinstance(design, ControllerDesign):
        return design
    if design in (None, "auto"):
        from dbbkit.control import design as _design_mod
        fn = getattr(_design_mod, "design", None)
        if fn is None:
            raise SimulationError("dbbkit.control.design.design() is not available; use "
                                  "design='paper-printed'", field="design")
        return fn(profile)
    if design == "paper-printed":
        return paper_printed_design(profile)
    raise SimulationError(f"unknown design {design!r}: 'auto', 'paper-printed' or a "
                          "ControllerDesign", field="design")


def paper_printed_design(profile: MachineProfile | None = None) -> ControllerDesign:
    """The controller as printed in the paper's Sect. 4.1 (corrected, NOTES.md 3.1 items 6-10).

    Kp = 0.035 vu/um, i.e. ``kp_rpm_per_mm = 210 k`` (k from the profile's
    ``k_position_increment_per_velocity_unit``); ZPETC the printed Zx/Zy renormalised to
    Z(1) = 1 with 3 samples of preview; DDOB ``F1 = LPF D_n/(b0 N)``, ``F2 = z^-3 LPF``;
    C = 1.3; NC the paper's piecewise friction, blended (control.friction_comp); VFF the
    plain velocity feedforward ``60 / lead`` rpm per mm/s.

    Parameters
    ----------
    profile : MachineProfile, optional
        The machine (its lead, sample period, friction model and position increment per
        velocity unit); default the built-in ``paper-vmc``.

    Returns
    -------
    ControllerDesign
        The printed design, ``source='paper-printed'``.
    """
    from dbbkit.control.friction_comp import friction_compensator
    from dbbkit.ident.profile import builtin_profile, paper_models

    prof = profile or builtin_profile("paper-vmc")
    pm = paper_models()
    axes = {}
    for a in ("x", "y"):
        if a not in prof.axes:
            continue
        ax = prof.axes[a]
        k = float(1.0 if ax.k_position_increment_per_velocity_unit is None
                  else ax.k_position_increment_per_velocity_unit)
        coef = np.asarray(pm[f"Z{a}"]["coef_zpos3_to_zneg2"], float)
        coef = coef / coef.sum()
        dd = pm[f"DDOB{a}"]
        lpf = pm["LPF"]
        ddob = DdobFilter(np.asarray(dd["F1_on_v"]["num"]), np.asarray(dd["F1_on_v"]["den"]),
                          np.asarray(dd["F2_on_w"]["num"]), np.asarray(dd["F2_on_w"]["den"]),
                          np.asarray(lpf["num"]), np.asarray(lpf["den"]), 30.0)
        fc = friction_compensator(ax.friction, axis=a) if ax.friction is not None else None
        axes[a] = AxisDesign(kp_rpm_per_mm=float(pm[f"Kp{a}"]) * 6.0 * k * 1000.0,
                             vff_gain=60.0 / prof.lead_mm,
                             zpetc=ZpetcFilter(coef, int(pm[f"Z{a}"]["preview"])),
                             ddob=ddob, friction_comp=fc, source="paper-printed")
    return ControllerDesign(prof.machine, prof.sample_period_s, prof.lead_mm,
                            float(pm["C_ccc"]), axes, source="paper-printed")


# ---- simulate() ---------------------------------------------------------------------------------
def simulate(machine: str | os.PathLike | MachineProfile | PlantModel = "paper-vmc",
             test: str = "circle", feed_mm_min: float = 3000.0, radius_mm: float = 50.0,
             direction: str = "ccw", controller: str = FULL, seed: int = 0, *,
             design: str | ControllerDesign | None = "auto", axis: str = "x",
             center_mm: tuple[float, float] = (0.0, 0.0), plant_options: Mapping[str, Any]
             | None = None, **options: Any) -> ServoLog:
    """Simulate a test on a machine with a controller configuration.

    Parameters
    ----------
    machine : ``'paper-vmc'``, profile path, MachineProfile or PlantModel
    test : ``'circle'``, ``'line'``, ``'rectangle'``, ``'sweep'``, ``'prbs'``, ``'chirp'``
        ``sweep``/``prbs``/``chirp`` are open-loop identification runs of ``axis``
        (``controller`` is ignored and recorded as ``'open-loop'``).
    feed_mm_min, radius_mm, direction, center_mm
        Circle (and rectangle corner, line length = 2 radius) parameters.
    controller : str or Configuration
        A configuration of DESIGN.md (:data:`CONFIGURATIONS`; any name
        :meth:`~dbbkit.log.configuration.Configuration.parse` reads).
    seed : int
        Measurement-noise seed (the default plant has no noise; same seed, same log).
    design : ``'auto'``, ``'paper-printed'`` or ControllerDesign
        The controller (:func:`design_for`).
    axis : str
        The axis of a single-axis identification run (``sweep``, ``prbs``, ``chirp``).
    plant_options : mapping, optional
        AxisPlant fields applied to every axis (``noise_fb_mm``, ``backlash_mm``,
        ``encoder_resolution_mm``...), plus ``feedback``.
    **options
        Passed to the trajectory function (``ramp_s``, ``settle_s``, ``start_angle_deg``,
        ``revolutions``, ``overshoot_deg``, ``levels_rpm``, ``duration_s``, ``offset_rpm``...).

    Returns
    -------
    ServoLog
        The simulated log (commands, feedback, velocities, currents; test metadata).

    Raises
    ------
    SimulationError
        Unknown machine, test or controller; bad parameters.
    """
    plant, profile = resolve_machine(machine)
    if plant_options:
        po = dict(plant_options)
        fbk = po.pop("feedback", None)
        try:
            plant = plant.with_axes(**po)
        except TypeError as exc:
            raise SimulationError(f"unknown plant option: {exc}", field="plant_options") from None
        if fbk is not None:
            from dataclasses import replace
            plant = replace(plant, feedback=fbk)
    ts = plant.sample_period_s
    if test not in TESTS:
        raise SimulationError(f"unknown test {test!r}; tests are {', '.join(TESTS)}",
                              field="test")
    try:
        if test in ("sweep", "prbs", "chirp"):
            fn = {"sweep": tr.velocity_sweep, "prbs": tr.prbs_excitation,
                  "chirp": tr.chirp_excitation}[test]
            traj = fn(axis, sample_period_s=ts, lead_mm=plant.lead_mm,
                      axes=tuple(a for a in AXES if a in plant.axes), **options)
            md = {**traj.metadata, "plane": None}
            return run_closed_loop(plant, None, OPEN_LOOP, traj.reference_mm, metadata=md,
                                   seed=seed, velocity_command_rpm=traj.velocity_command_rpm)
        if test == "circle":
            traj = tr.circle(radius_mm, feed_mm_min, direction, center_mm=center_mm,
                             sample_period_s=ts, **options)
        elif test == "line":
            traj = tr.line(center_mm, (center_mm[0] + 2 * radius_mm, center_mm[1]), feed_mm_min,
                           sample_period_s=ts, **options)
        else:
            traj = tr.rounded_rectangle(4 * radius_mm, 2 * radius_mm, radius_mm / 2, feed_mm_min,
                                        center_mm=center_mm, direction=direction,
                                        sample_period_s=ts, **options)
    except TypeError as exc:
        raise SimulationError(f"bad option for test {test!r}: {exc}", field="options") from None
    conf = Configuration.parse(controller)
    des = design_for(profile, design)
    return run_closed_loop(plant, des, conf, traj.reference_mm, metadata=traj.metadata,
                           seed=seed, geometry=traj.geometry)
