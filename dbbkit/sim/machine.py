"""The simulated machine: per-axis plant models and the built-in ``paper-vmc``.

Units (DESIGN.md; the same as :mod:`dbbkit.ident.profile`): positions mm, motor
velocity and velocity command rpm, torque in the friction model's unit (``A``),
sample period ``Ts`` s. Per axis and sample ``n`` the plant is (NOTES.md 3.1)::

    vel[n] = V(z) vcmd[n] + G_d(z) tau_ext[n]                 (superposition, rpm)
    tau_ext = tau_comp - tau_friction - tau_load
    x[n]   = x[n-1] + vel[n] * lead_mm / 60 * Ts              (motor side, mm)

``V`` is the identified (printed) velocity loop, ascending powers of z^-1 with its
delay zeros. ``G_d = h0 M / (1 + g D M)`` (NOTES.md 1.7 and 3.1 item 12) is how a torque
disturbance reaches the velocity through the drive's P-type velocity loop, with
``M = z^-1 / (1 - z^-1)`` (inertia), ``D = z^-1 (1 - p) / (1 - p z^-1)`` (delay + lag) and
``h0 = Ts / J * 60 / (2 pi)`` rpm per torque unit per sample. The friction is asymmetric
Coulomb + viscous with exact Karnopp stiction (the stick band is ``|v*| <= h0 F_c``, where
``v*`` is the next velocity without this sample's friction; see :mod:`dbbkit.sim.kernel`).

Measurement: the feedback is the motor encoder (``feedback='encoder'``) or the table
(``'linear_scale'``; the table follows the motor through an optional backlash dead band),
plus seeded Gaussian noise, quantised to ``encoder_resolution_mm`` (nearest count). The
logged velocity is the true motor velocity plus seeded noise; the logged current is the
drive's torque command ``(vel[n+1] - vel[n]) / h0 - tau_ext[n]``, which equals the friction
torque on a constant-velocity plateau (what a friction sweep measures).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dbbkit._record import JsonRecord
from dbbkit.errors import SimulationError
from dbbkit.ident.profile import (PAPER_J_EFF, FrictionModel, MachineProfile, builtin_profile)

FEEDBACKS = ("encoder", "linear_scale")


@dataclass(frozen=True)
class CoulombViscousFriction(JsonRecord):
    """Asymmetric Coulomb + viscous friction ``tau(v)`` [torque unit], ``v`` in rpm.

    ``tau = coulomb_pos + viscous_pos * v`` for ``v > 0`` and
    ``tau = coulomb_neg + viscous_neg * v`` for ``v < 0`` (``coulomb_neg < 0``); at
    ``v = 0`` the stiction force holds the axis up to the Coulomb level of the side it
    is pushed towards (Karnopp; no Stribeck effect, no pre-sliding).

    Attributes
    ----------
    coulomb_pos, coulomb_neg : float
        Coulomb levels of the two directions [torque unit] (``coulomb_neg < 0``).
    viscous_pos, viscous_neg : float
        Viscous slopes [torque unit per rpm].
    """

    coulomb_pos: float = 0.0
    viscous_pos: float = 0.0
    coulomb_neg: float = 0.0
    viscous_neg: float = 0.0

    def torque(self, v_rpm: np.ndarray | float) -> np.ndarray:
        """Kinetic friction torque at ``v_rpm`` (0 at standstill).

        Parameters
        ----------
        v_rpm : float or array_like
            Motor velocity [rpm].

        Returns
        -------
        ndarray
            Torque [torque unit].
        """
        v = np.asarray(v_rpm, dtype=float)
        return np.where(v > 0, self.coulomb_pos + self.viscous_pos * v,
                        np.where(v < 0, self.coulomb_neg + self.viscous_neg * v, 0.0))

    @classmethod
    def fit(cls, model: FrictionModel, *, v_min_rpm: float = 5.5,
            v_max_rpm: float = 800.0, n_points: int = 1000) -> "CoulombViscousFriction":
        """Least-squares Coulomb + viscous fit per side of a piecewise friction model.

        The model is sampled on ``n_points`` speeds uniformly spaced over
        ``[v_min_rpm, v_max_rpm]`` on each side (NOTES.md 3.1 item 14 uses 5.5-800 rpm).

        Parameters
        ----------
        model : FrictionModel
            The piecewise friction model of a profile.
        v_min_rpm, v_max_rpm : float
            Speed range of the fit on each side [rpm].
        n_points : int
            Speeds sampled per side.

        Returns
        -------
        CoulombViscousFriction

        Raises
        ------
        SimulationError
            The model does not cover the fitting range.
        """
        grid = np.linspace(v_min_rpm, v_max_rpm, n_points)
        coef = []
        for side in (1.0, -1.0):
            v = side * grid
            tau = model.torque(v)
            if not np.all(np.isfinite(tau)):
                raise SimulationError(f"friction model does not cover {side * v_min_rpm:g} to "
                                      f"{side * v_max_rpm:g} rpm; add segments", field="friction")
            a = np.column_stack([np.ones_like(v), v])
            coef.append(np.linalg.lstsq(a, tau, rcond=None)[0])
        return cls(float(coef[0][0]), float(coef[0][1]), float(coef[1][0]), float(coef[1][1]))


@dataclass(frozen=True)
class CuttingForce(JsonRecord):
    """A cutting-force disturbance torque on one axis [torque unit]:
    ``mean + amplitude * sin(2 pi frequency_hz t)`` while ``start_s <= t < stop_s``.

    Attributes
    ----------
    mean, amplitude : float
        [torque unit].
    frequency_hz : float
        [Hz].
    start_s, stop_s : float
        When the force acts [s]; ``stop_s`` infinite (null in JSON) for ever.
    """

    mean: float = 0.0
    amplitude: float = 0.0
    frequency_hz: float = 0.0
    start_s: float = 0.0
    stop_s: float = field(default=math.inf, metadata={"null": math.inf})

    def torque(self, t_s: np.ndarray) -> np.ndarray:
        """The torque at the times ``t_s``.

        Parameters
        ----------
        t_s : array_like
            Time [s].

        Returns
        -------
        ndarray
            Torque [torque unit], zero outside ``[start_s, stop_s)``.
        """
        t = np.asarray(t_s, dtype=float)
        on = (t >= self.start_s) & (t < self.stop_s)
        return np.where(on, self.mean + self.amplitude * np.sin(2 * np.pi * self.frequency_hz * t),
                        0.0)


@dataclass(frozen=True)
class AxisPlant(JsonRecord):
    """One axis of the plant (its JSON object has the attributes as keys).

    Attributes
    ----------
    velocity_num, velocity_den : tuple of float
        ``V``: velocity command [rpm] -> velocity [rpm], ascending z^-1, delay zeros
        included; must be strictly proper (delay >= 1).
    drive_num, drive_den : tuple of float
        ``G_d``: torque -> velocity [rpm per torque unit]; ``drive_num[0] == 0`` and
        ``drive_num[1] = h0`` (the first Markov parameter, used by the Karnopp step).
    friction : CoulombViscousFriction
    backlash_mm : float
        Dead band between motor and table (only visible with linear-scale feedback).
    encoder_resolution_mm : float
        Feedback quantum (0 = none).
    noise_fb_mm, noise_vel_rpm, noise_cur : float
        Standard deviation of seeded white Gaussian measurement noise.
    cutting : CuttingForce or None
    """

    velocity_num: tuple[float, ...]
    velocity_den: tuple[float, ...]
    drive_num: tuple[float, ...]
    drive_den: tuple[float, ...]
    friction: CoulombViscousFriction = field(default_factory=CoulombViscousFriction)
    backlash_mm: float = 0.0
    encoder_resolution_mm: float = 0.0
    noise_fb_mm: float = 0.0
    noise_vel_rpm: float = 0.0
    noise_cur: float = 0.0
    cutting: CuttingForce | None = None

    def __post_init__(self) -> None:
        for name in ("velocity_num", "velocity_den", "drive_num", "drive_den"):
            object.__setattr__(self, name, tuple(float(c) for c in getattr(self, name)))

    @property
    def h0_rpm_per_torque(self) -> float:
        """First Markov parameter of ``G_d`` [rpm per torque unit per sample]."""
        return float(self.drive_num[1])

    def check(self, name: str) -> None:
        """Raise :class:`SimulationError` if the axis cannot be simulated.

        Parameters
        ----------
        name : str
            The axis' name, for the error's field.

        Raises
        ------
        SimulationError
            Improper or unstable models, a drive path without ``h0``, orders above 31.
        """
        vn, vd = np.asarray(self.velocity_num), np.asarray(self.velocity_den)
        if vd.size == 0 or vd[0] == 0 or not np.any(vn):
            raise SimulationError("velocity model needs den[0] != 0 and a non-zero numerator",
                                  field=f"axes.{name}.velocity_num")
        if vn[0] != 0:
            raise SimulationError("velocity model must be strictly proper (delay >= 1)",
                                  field=f"axes.{name}.velocity_num")
        for what, den in (("velocity model", vd), ("drive path", np.asarray(self.drive_den))):
            if den.size > 1 and np.max(np.abs(np.roots(den))) >= 1.0:
                raise SimulationError(f"{what} is unstable (a pole on or outside the unit "
                                      f"circle); re-identify the axis", field=f"axes.{name}")
        if len(self.drive_num) < 2 or self.drive_num[0] != 0 or not self.drive_num[1] > 0:
            raise SimulationError("drive path needs num[0] = 0 and num[1] = h0 > 0",
                                  field=f"axes.{name}.drive_num")
        if max(len(vn), len(vd), len(self.drive_num), len(self.drive_den)) > 32:
            raise SimulationError("model orders above 31 are not supported", field=f"axes.{name}")


@dataclass(frozen=True)
class PlantModel(JsonRecord):
    """The simulated machine: sample period, lead, feedback topology and per-axis plants.

    Its JSON object has the attributes as keys (``dbbkit_plant`` first, the profile it
    was built from embedded as a profile object).

    Attributes
    ----------
    machine : str
    sample_period_s : float
        Sample period [s].
    lead_mm : float
        Table travel per motor revolution [mm].
    axes : mapping of axis to AxisPlant
    feedback : str
        ``'encoder'`` or ``'linear_scale'``.
    notes : tuple of str
        What construction assumed (a missing drive or friction model...).
    profile : MachineProfile or None
        The profile the plant was built from (what a controller is designed on).
    """

    json_version = ("dbbkit_plant", 1)
    json_error = SimulationError

    machine: str
    sample_period_s: float
    lead_mm: float
    axes: Mapping[str, AxisPlant]
    feedback: str = "encoder"
    notes: tuple[str, ...] = ()
    profile: MachineProfile | None = field(default=None, metadata={"omit_none": True})

    def _json_check(self) -> tuple[str, str] | None:
        try:
            self.check()
        except SimulationError as exc:
            return exc.field or "", exc.message
        return None

    def check(self) -> None:
        """Raise :class:`SimulationError` for an inconsistent plant.

        Raises
        ------
        SimulationError
            Non-positive sample period or lead, unknown feedback, no axes, an axis that
            cannot be simulated (:meth:`AxisPlant.check`).
        """
        if not (self.sample_period_s > 0 and self.lead_mm > 0):
            raise SimulationError("sample_period_s and lead_mm must be > 0")
        if self.feedback not in FEEDBACKS:
            raise SimulationError(f"feedback must be one of {', '.join(FEEDBACKS)}, got "
                                  f"{self.feedback!r}", field="feedback")
        if not self.axes:
            raise SimulationError("the plant has no axes", field="axes")
        for name, ax in self.axes.items():
            ax.check(name)

    def with_axes(self, **changes: Any) -> "PlantModel":
        """A copy with ``changes`` applied to every axis.

        Parameters
        ----------
        **changes
            :class:`AxisPlant` fields and their new values.

        Returns
        -------
        PlantModel
        """
        return replace(self, axes={a: replace(p, **changes) for a, p in self.axes.items()})

    def without_friction(self) -> "PlantModel":
        """A copy with the plant friction removed.

        Returns
        -------
        PlantModel
        """
        return self.with_axes(friction=CoulombViscousFriction())

    def linearised_velocity_model(self, axis: str, viscous: float | None = None
                                  ) -> tuple[np.ndarray, np.ndarray]:
        """vcmd -> vel of ``axis`` while moving in one direction (no reversal).

        The viscous friction ``b v`` closes a loop through ``G_d``, so what an ARX fit of a
        one-directional run sees is ``V / (1 + b G_d)`` (the Coulomb part is a constant
        offset). ``viscous`` defaults to the mean of both sides' slopes.

        Parameters
        ----------
        axis : str
            The axis.
        viscous : float, optional
            Viscous slope ``b`` [torque unit per rpm].

        Returns
        -------
        num, den : ndarray
            Ascending powers of z^-1.
        """
        ax = self.axes[axis]
        b = (0.5 * (ax.friction.viscous_pos + ax.friction.viscous_neg)
             if viscous is None else float(viscous))
        vn, vd = np.asarray(ax.velocity_num), np.asarray(ax.velocity_den)
        gn, gd = np.asarray(ax.drive_num), np.asarray(ax.drive_den)
        num = np.convolve(vn, gd)
        den = np.convolve(vd, _padd(gd, b * gn))
        return num, den / den[0]

    # ---- construction ----------------------------------------------------------------------
    @classmethod
    def from_profile(cls, profile: MachineProfile, *, encoder_resolution_mm: float = 0.001,
                     feedback: str = "encoder", v_fit_rpm: tuple[float, float] = (5.5, 800.0)
                     ) -> "PlantModel":
        """A plant from an identified :class:`~dbbkit.ident.profile.MachineProfile`.

        Velocity loop: the profile's velocity model. Drive path: the profile's ``drive``
        (P-type, :func:`drive_path`); if absent, J_eff = 8.6e-3 and the loop fitted to the
        velocity model (:func:`fit_p_drive`), noted in :attr:`notes`. Friction: a Coulomb +
        viscous fit per side (:meth:`CoulombViscousFriction.fit`) to the profile's piecewise
        model over ``v_fit_rpm``; none if the profile has no friction model (noted).

        Parameters
        ----------
        profile : MachineProfile
            The identified machine.
        encoder_resolution_mm : float
            Feedback quantum [mm].
        feedback : str
            ``'encoder'`` or ``'linear_scale'``.
        v_fit_rpm : (float, float)
            Speed range of the Coulomb + viscous fit [rpm].

        Returns
        -------
        PlantModel

        Raises
        ------
        SimulationError
            Unsupported drive type, unstable models.
        """
        ts = profile.sample_period_s
        axes: dict[str, AxisPlant] = {}
        notes: list[str] = []
        for name, ap in profile.axes.items():
            vm = ap.velocity_model
            if ap.drive is not None:
                if ap.drive.type.upper() != "P":
                    raise SimulationError(f"drive type {ap.drive.type!r} is not supported "
                                          "(only 'P'); fit a P-type drive loop",
                                          field=f"axes.{name}.drive.type")
                h0 = ap.drive.h0_rpm_per_torque(ts)
                g, p = ap.drive.loop_gain, ap.drive.lag_pole
            else:
                h0 = ts / PAPER_J_EFF * 60.0 / (2.0 * math.pi)
                g, p = fit_p_drive(vm.num, vm.den)
                notes.append(f"axis {name}: no drive model in the profile; assumed J_eff = "
                             f"{PAPER_J_EFF:g} and a P-type loop fitted to the velocity model "
                             f"(g = {g:.3f}, p = {p:.3f})")
            dn, dd = drive_path(h0, g, p)
            if ap.friction is not None:
                fr = CoulombViscousFriction.fit(ap.friction, v_min_rpm=v_fit_rpm[0],
                                                v_max_rpm=v_fit_rpm[1])
            else:
                fr = CoulombViscousFriction()
                notes.append(f"axis {name}: no friction model in the profile; plant is "
                             "friction-free")
            axes[name] = AxisPlant(tuple(map(float, vm.num)), tuple(map(float, vm.den)),
                                   dn, dd, fr, encoder_resolution_mm=encoder_resolution_mm)
        plant = cls(profile.machine, ts, profile.lead_mm, axes, feedback, tuple(notes),
                    profile=profile)
        try:
            plant.check()
        except SimulationError as exc:   # name the profile's keys, not the plant's
            where = (exc.field or "").replace(".velocity_num", ".velocity_model")
            raise SimulationError(exc.message, field=where.replace(".drive_num", ".drive")
                                  or None) from None
        return plant


def _padd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(a.size, b.size)
    out = np.zeros(n)
    out[:a.size] += a
    out[:b.size] += b
    return out


def drive_path(h0: float, loop_gain: float, lag_pole: float) -> tuple[tuple[float, ...],
                                                                       tuple[float, ...]]:
    """``G_d = h0 M / (1 + g D M)`` of a P-type drive (NOTES.md 1.7) as (num, den) in z^-1.

    With ``M = z^-1/(1 - z^-1)`` and ``D = z^-1 (1-p)/(1 - p z^-1)``:
    ``G_d = h0 z^-1 (1 - p z^-1) / (1 - (1+p) z^-1 + (p + g (1-p)) z^-2)``.

    Parameters
    ----------
    h0 : float
        First Markov parameter [rpm per torque unit per sample].
    loop_gain : float
        ``g`` [-].
    lag_pole : float
        ``p`` [-].

    Returns
    -------
    num, den : tuple of float
        Ascending powers of z^-1 [rpm per torque unit].
    """
    g, p = float(loop_gain), float(lag_pole)
    return (0.0, h0, -h0 * p), (1.0, -(1.0 + p), p + g * (1.0 - p))


def fit_p_drive(num: Any, den: Any, *, f_max_hz: float = 10.0, ts: float = 1e-3
                ) -> tuple[float, float]:
    """Fit the P-type rigid-inertia loop ``g D M / (1 + g D M)`` to a velocity model.

    Least squares on the complex frequency response below ``f_max_hz`` over a grid of
    ``(g, p)`` refined by Nelder-Mead (NOTES.md 1.7 obtains g = 0.157 / 0.139,
    p = 0.61 / 0.57 for the paper's Vx / Vy).

    Parameters
    ----------
    num, den : array_like
        Velocity model, ascending z^-1 (rpm -> rpm).
    f_max_hz : float
        Upper end of the fitted band [Hz].
    ts : float
        Sample period [s].

    Returns
    -------
    g, p : float
        Loop gain and lag pole [-].
    """
    from scipy.optimize import minimize
    from scipy.signal import freqz

    w = np.linspace(0.2, 2 * np.pi * f_max_hz * ts, 60)
    _, hv = freqz(np.asarray(num, float), np.asarray(den, float), worN=w)

    def cost(q: np.ndarray) -> float:
        g, p = q
        if not (0 < g < 2 and 0 <= p < 0.99):
            return 1e9
        z1 = np.exp(-1j * w)
        gdm = g * z1 * (1 - p) / (1 - p * z1) * z1 / (1 - z1)
        return float(np.sum(np.abs(gdm / (1 + gdm) - hv) ** 2))

    res = minimize(cost, np.array([0.15, 0.6]), method="Nelder-Mead",
                   options={"xatol": 1e-6, "fatol": 1e-12})
    return float(res.x[0]), float(res.x[1])


#: NOTES.md 3.1 item 14: plant friction fitted per side to the corrected paper model.
PAPER_PLANT_FRICTION = {
    "x": CoulombViscousFriction(0.739, 0.00185, -0.742, 0.00201),
    "y": CoulombViscousFriction(0.947, 0.00108, -0.790, 0.00133),
}


def paper_vmc(*, encoder_resolution_mm: float = 0.001) -> PlantModel:
    """The built-in ``paper-vmc``: the method paper's machine under NOTES.md 3.1.

    Ts = 1 ms; 10 mm lead, 1 count = 1 um (``encoder_resolution_mm``); command path the
    printed Vx/Vy; P-type drive (g, p) = (0.157, 0.61) / (0.139, 0.57) with the calibrated
    J_eff = 8.6e-3 (the only calibrated number); plant friction the Coulomb + viscous fit of
    NOTES.md 3.1 item 14 with exact Karnopp stiction; encoder feedback; no backlash, no noise.

    Parameters
    ----------
    encoder_resolution_mm : float
        Feedback quantum [mm].

    Returns
    -------
    PlantModel
    """
    profile = builtin_profile("paper-vmc")
    axes = {}
    for name, ap in profile.axes.items():
        h0 = ap.drive.h0_rpm_per_torque(profile.sample_period_s)
        dn, dd = drive_path(h0, ap.drive.loop_gain, ap.drive.lag_pole)
        axes[name] = AxisPlant(tuple(ap.velocity_model.num), tuple(ap.velocity_model.den),
                               dn, dd, PAPER_PLANT_FRICTION[name],
                               encoder_resolution_mm=encoder_resolution_mm)
    plant = PlantModel("paper-vmc", profile.sample_period_s, profile.lead_mm, axes, "encoder",
                       (), profile=profile)
    plant.check()
    return plant


#: the former name of :class:`PlantModel`, kept for scripts that import it
MachineModel = PlantModel
