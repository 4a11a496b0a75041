"""The machine profile: what identification produces and design/replay consume.

JSON layout (DESIGN.md, "dbbkit identify"; extra keys are allowed and kept)::

    {"dbbkit_profile": 1, "machine": str, "sample_period_s": float, "lead_mm": float,
     "axes": {"x": {"velocity_model": {"num": [...], "den": [...], "delay": int,
                                       "fit_percent": float, "input": "vcmd", "output": "vel"},
                    "friction": {"velocity_unit": "rpm", "torque_unit": "A",
                                 "segments": [{"lo": float|null, "hi": float|null,
                                               "coef": [c0, c1, ...]}]},
                    "drive": {"type": "P", "inertia_A_s2_per_rad": float,
                              "loop_gain": float, "lag_pole": float}},
              "y": {...}}}

Units: the velocity model maps the velocity command [rpm] to the motor velocity
[rpm]; polynomials are in ascending powers of z^-1 with the delay's leading zeros
included. Position advances by ``vel_rpm * lead_mm / 60 * Ts`` [mm] per sample.

``drive`` (optional) says how a torque disturbance (friction, cutting force) in the
friction model's torque unit reaches the velocity, after NOTES.md 1.7 / 3.1 (12):
``G_d = h0 M / (1 + g D M)`` with ``M = z^-1/(1 - z^-1)``, ``D = z^-1 (1-p)/(1 - p z^-1)``,
``g`` = ``loop_gain``, ``p`` = ``lag_pole`` and ``h0 = Ts / J * 60 / (2 pi)`` rpm per
torque unit per sample, ``J`` = ``inertia_A_s2_per_rad`` (torque unit per rad/s^2 of
motor acceleration; J/Kt when the torque unit is amperes).
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit._io import write_text
from dbbkit._record import JsonRecord
from dbbkit.errors import ProfileError

PROFILE_VERSION = 1
BUILTIN_MACHINES: tuple[str, ...] = ("paper-vmc",)

#: a covariance matrix as written in a profile (rows of floats; NaN, unknown, as null)
Covariance = tuple[tuple[float | None, ...], ...]


def _opt(**metadata: Any) -> Any:
    """An optional field, left out of the JSON when None."""
    return field(default=None, metadata={"omit_none": True, **metadata})


@dataclass(frozen=True)
class FrictionCorrectionCheck(JsonRecord):
    """Whether identification kept the friction-feedback correction of a velocity model
    (:func:`dbbkit.ident.identify.validate_friction_correction`).

    Attributes
    ----------
    applied : bool
        True: the stored velocity model is the corrected one.
    nrmse_uncorrected, nrmse_corrected : float
        Velocity NRMSE of the two candidate plants over the identification logs [-].
    reason : str
        The verdict in words.
    """

    applied: bool
    nrmse_uncorrected: float | None
    nrmse_corrected: float | None
    reason: str = ""


@dataclass(frozen=True)
class VelocityModel(JsonRecord):
    """Discrete velocity-loop model, velocity command [rpm] -> velocity [rpm].

    Attributes
    ----------
    num, den : tuple of float
        Ascending powers of z^-1, the delay's leading zeros included in ``num``.
    delay : int
        Samples of dead time (leading zeros of ``num``; computed when a file omits it).
    fit_percent : float or None
        Simulation fit of the identification [%].
    input, output : str
        The logged signals the model maps (``'vcmd'`` -> ``'vel'``).
    na, nb, nk : int or None
        ARX orders and delay of the identification.
    fit_percent_prediction : float or None
        One-step prediction fit [%].
    order_selection : str or None
        Why these orders (information criterion, in words).
    residuals_white, residuals_independent_of_input : bool or None
        Residual tests of the ARX fit.
    friction_corrected : bool or None
        True: the model was corrected for the friction's viscous feedback.
    friction_correction : FrictionCorrectionCheck or None
        The check that decided it.
    coef_cov : tuple of tuple of float, or None
        Covariance of the ARX parameters ``[a_1..a_na, b_1..b_nb]`` (margins' model band,
        prediction intervals).
    coef_cov_order : tuple of str or None
        Parameter names of ``coef_cov``'s rows.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: int = field(metadata={"missing": None})
    fit_percent: float | None = None
    input: str = "vcmd"
    output: str = "vel"
    na: int | None = _opt()
    nb: int | None = _opt()
    nk: int | None = _opt()
    fit_percent_prediction: float | None = _opt()
    order_selection: str | None = _opt()
    residuals_white: bool | None = _opt()
    residuals_independent_of_input: bool | None = _opt()
    friction_corrected: bool | None = _opt()
    friction_correction: FrictionCorrectionCheck | None = _opt()
    coef_cov: Covariance | None = _opt()
    coef_cov_order: tuple[str, ...] | None = _opt()

    def __post_init__(self) -> None:
        object.__setattr__(self, "num", tuple(float(c) for c in self.num))
        object.__setattr__(self, "den", tuple(float(c) for c in self.den))
        if self.delay is None:
            object.__setattr__(self, "delay", _leading_zeros(self.num))

    @property
    def dc_gain(self) -> float:
        """Steady-state gain ``num(1) / den(1)`` [rpm per rpm]."""
        return float(np.sum(self.num) / np.sum(self.den))

    def _json_check(self) -> tuple[str, str] | None:
        if not self.den or self.den[0] == 0 or not any(self.num):
            return ("den" if not self.den or self.den[0] == 0 else "num",
                    "velocity_model needs den[0] != 0 and a non-zero numerator")
        return None


@dataclass(frozen=True)
class FrictionSegment(JsonRecord):
    """One polynomial piece ``tau = sum c_k v^k`` on ``lo < v <= hi`` (None = unbounded).

    Attributes
    ----------
    lo, hi : float or None
        Velocity bounds [rpm]; None is unbounded.
    coef : tuple of float
        Ascending powers of v [torque unit per rpm^k].
    lo_incl, hi_incl : bool
        Whether the bounds belong to this piece.
    """

    lo: float | None = field(metadata={"missing": None})
    hi: float | None = field(metadata={"missing": None})
    coef: tuple[float, ...]
    lo_incl: bool = False
    hi_incl: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "coef", tuple(float(c) for c in self.coef))

    def contains(self, v: np.ndarray) -> np.ndarray:
        """Which velocities lie in this piece.

        Parameters
        ----------
        v : array_like
            Velocities [rpm].

        Returns
        -------
        ndarray of bool
        """
        v = np.asarray(v, dtype=float)
        ok = np.ones(v.shape, dtype=bool)
        if self.lo is not None:
            ok &= (v >= self.lo) if self.lo_incl else (v > self.lo)
        if self.hi is not None:
            ok &= (v <= self.hi) if self.hi_incl else (v < self.hi)
        return ok

    def evaluate(self, v: np.ndarray) -> np.ndarray:
        """The polynomial at ``v`` (ignores the bounds).

        Parameters
        ----------
        v : array_like
            Velocities [rpm].

        Returns
        -------
        ndarray
            Torque [the friction model's torque unit].
        """
        return np.polynomial.polynomial.polyval(np.asarray(v, dtype=float), self.coef)


@dataclass(frozen=True)
class FrictionModel(JsonRecord):
    """Piecewise polynomial friction torque against motor velocity (the paper's Sect. 4.1).

    Attributes
    ----------
    segments : tuple of FrictionSegment
        The pieces, the most positive velocities first.
    velocity_unit, torque_unit : str
        ``'rpm'`` and the drive's torque unit (``'A'``).
    coef_cov : tuple of tuple of float, or None
        Covariance of every segment's coefficients, in the stored segment order.
    """

    json_order = ("velocity_unit", "torque_unit", "segments")

    segments: tuple[FrictionSegment, ...]
    velocity_unit: str = "rpm"
    torque_unit: str = "A"
    coef_cov: Covariance | None = _opt()

    def torque(self, v_rpm: np.ndarray | float) -> np.ndarray:
        """Friction torque at ``v_rpm`` as printed: no blending across joints.

        Parameters
        ----------
        v_rpm : float or array_like
            Motor velocity [rpm].

        Returns
        -------
        ndarray
            Torque [``torque_unit``]; NaN where no segment covers the velocity.
        """
        v = np.asarray(v_rpm, dtype=float)
        out = np.full(v.shape, np.nan)
        done = np.zeros(v.shape, dtype=bool)
        for seg in self.segments:
            m = seg.contains(v) & ~done
            if m.any():
                out[m] = seg.evaluate(v[m])
                done |= m
        return out


@dataclass(frozen=True)
class DriveModel(JsonRecord):
    """How a torque disturbance reaches the velocity (see module docstring).

    Attributes
    ----------
    inertia_A_s2_per_rad : float
        ``J``: torque unit per rad/s^2 of motor acceleration (J/Kt with a current).
    loop_gain : float
        ``g`` of the P-type velocity loop [-].
    lag_pole : float
        ``p`` of the loop's first-order lag [-].
    type : str
        ``'P'`` (the only drive type simulated).
    inertia_r2 : float or None
        R^2 of the inertia estimate [-].
    inertia_lag_samples : int or None
        Lag between current and acceleration the inertia estimate used [samples].
    loop_fit_max_error : float or None
        Largest response error of the loop fit in its band [-].
    loop_fit_band_hz : float or None
        Upper end of the loop fit's band [Hz].
    """

    json_order = ("type", "inertia_A_s2_per_rad", "loop_gain", "lag_pole")

    inertia_A_s2_per_rad: float
    loop_gain: float
    lag_pole: float
    type: str = "P"
    inertia_r2: float | None = _opt()
    inertia_lag_samples: int | None = _opt()
    loop_fit_max_error: float | None = _opt()
    loop_fit_band_hz: float | None = _opt()

    def h0_rpm_per_torque(self, sample_period_s: float) -> float:
        """First Markov parameter of the disturbance path.

        Parameters
        ----------
        sample_period_s : float
            Sample period [s].

        Returns
        -------
        float
            ``Ts / J * 60 / (2 pi)`` [rpm per torque unit per sample].
        """
        return sample_period_s / self.inertia_A_s2_per_rad * 60.0 / (2.0 * math.pi)

    def _json_check(self) -> tuple[str, str] | None:
        if not self.inertia_A_s2_per_rad > 0:
            return "inertia_A_s2_per_rad", "drive inertia must be > 0"
        return None


@dataclass(frozen=True)
class CoulombViscousSide(JsonRecord):
    """Coulomb + viscous friction of one direction: ``tau = s Fc + b v``.

    Attributes
    ----------
    coulomb : float
        ``Fc`` [torque unit], positive on both sides.
    viscous_per_rpm : float
        ``b`` [torque unit per rpm].
    cov : tuple of tuple of float, or None
        Covariance of ``(coulomb, viscous_per_rpm)``; null entries are unknown.
    """

    coulomb: float
    viscous_per_rpm: float
    cov: Covariance | None = _opt()


@dataclass(frozen=True)
class CoulombViscousFit(JsonRecord):
    """The Coulomb + viscous fit of an axis' friction sweep, per direction.

    Attributes
    ----------
    positive, negative : CoulombViscousSide
        Fits for ``v > 0`` and ``v < 0``.
    rms_residual : float or None
        RMS residual over both sides [torque unit].
    cov_order : tuple of str
        Parameter names of the covariances' rows.
    """

    positive: CoulombViscousSide
    negative: CoulombViscousSide
    rms_residual: float | None = None
    cov_order: tuple[str, ...] = ("coulomb", "viscous_per_rpm")


@dataclass(frozen=True)
class AxisProfile(JsonRecord):
    """Identified models of one axis.

    Attributes
    ----------
    velocity_model : VelocityModel
    friction : FrictionModel or None
        The piecewise friction model (design's friction compensation, the plant).
    drive : DriveModel or None
        How torque reaches the velocity (the plant's disturbance path).
    friction_coulomb_viscous : CoulombViscousFit or None
        The sweep's Coulomb + viscous fit, with covariances (prediction intervals).
    kp_paper_vu_per_um : float or None
        The position gain the machine was commissioned with, in the paper's unit
        [velocity units per um] (``paper-vmc``: 0.035); with the next field it fixes the
        default Kp of :func:`dbbkit.control.design.design`.
    k_position_increment_per_velocity_unit : float or None
        ``k``: 1 velocity unit = ``k`` mm/s (NOTES.md 3.1 item 4).
    """

    velocity_model: VelocityModel
    friction: FrictionModel | None = _opt()
    drive: DriveModel | None = _opt()
    friction_coulomb_viscous: CoulombViscousFit | None = _opt()
    kp_paper_vu_per_um: float | None = _opt()
    k_position_increment_per_velocity_unit: float | None = _opt()

    def paper_kp_rpm_per_mm(self, lead_mm: float) -> float | None:
        """The commissioned position gain (the paper's ``Kp``) in rpm/mm.

        ``1 vu = k mm/s`` (NOTES.md 3.1 item 4) and ``1 mm/s = 60/lead rpm``, so
        ``kp = Kp * 1000 * k * 60 / lead`` (0.035 * 1000 * 6 * 0.8673 = 182.1 rpm/mm for X).

        Parameters
        ----------
        lead_mm : float
            Table travel per motor revolution [mm].

        Returns
        -------
        float or None
            [rpm/mm]; None unless both ``kp_paper_vu_per_um`` and
            ``k_position_increment_per_velocity_unit`` are given.
        """
        if self.kp_paper_vu_per_um is None or self.k_position_increment_per_velocity_unit is None:
            return None
        return (float(self.kp_paper_vu_per_um) * 1000.0
                * float(self.k_position_increment_per_velocity_unit) * 60.0 / float(lead_mm))


@dataclass(frozen=True)
class MachineProfile(JsonRecord):
    """Identified machine: sample period, lead and per-axis models.

    Attributes
    ----------
    machine : str
        Machine name (``'unknown'`` when a file has none).
    sample_period_s : float
        Sample period of the identification logs [s].
    lead_mm : float
        Table travel per motor revolution [mm].
    axes : mapping of axis to AxisProfile
        Velocity model, friction model and drive model per axis.
    identified_from : tuple of str or None
        The logs identification used.
    source : str or None
        Where a built-in profile's numbers come from.
    ccc_gain_paper : float or None
        The paper's cross-coupled gain C (built-in profile).
    """

    json_version = ("dbbkit_profile", PROFILE_VERSION)
    json_error = ProfileError

    machine: str = field(metadata={"missing": "unknown"})
    sample_period_s: float
    lead_mm: float
    axes: Mapping[str, AxisProfile]
    identified_from: tuple[str, ...] | None = _opt()
    source: str | None = _opt()
    ccc_gain_paper: float | None = _opt()

    def _json_check(self) -> tuple[str, str] | None:
        for name in ("sample_period_s", "lead_mm"):
            if not getattr(self, name) > 0:
                return name, "sample_period_s and lead_mm must be > 0"
        if not self.axes:
            return "axes", "'axes' must name at least one axis"
        return None

    def to_json(self) -> dict[str, Any]:
        """The profile as the JSON object of ``dbbkit identify`` (module docstring).

        Returns
        -------
        dict
            Plain JSON values; ``dbbkit_profile`` first.
        """
        return super().to_json()

    def save(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the profile as JSON, atomically.

        Parameters
        ----------
        path : str or path-like
            Output file.
        force : bool
            Overwrite an existing file.

        Returns
        -------
        Path
            The file written.
        """
        return write_text(path, json.dumps(self.to_json(), indent=1) + "\n", force=force)

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, path: str | None = None) -> "MachineProfile":
        """Parse and check a profile mapping.

        Parameters
        ----------
        data : mapping
            The JSON object of a profile file.
        path : str, optional
            The file it came from, for error messages.

        Returns
        -------
        MachineProfile

        Raises
        ------
        ProfileError
            Missing or mistyped keys, an unsupported version, a non-positive sample
            period or lead, an empty ``axes``; the message names the key.
        """
        return super().from_json(data, path=path)


def _leading_zeros(num: tuple[float, ...]) -> int:
    k = 0
    while k < len(num) and num[k] == 0.0:
        k += 1
    return k


def load_profile(path: str | os.PathLike) -> MachineProfile:
    """Read a profile JSON file, or a built-in machine by name (``'paper-vmc'``).

    Parameters
    ----------
    path : str or path-like
        A ``dbbkit identify`` JSON file, or a built-in machine's name.

    Returns
    -------
    MachineProfile

    Raises
    ------
    ProfileError
        Unreadable file, invalid JSON or a malformed profile.
    """
    if str(path) in BUILTIN_MACHINES and not Path(path).exists():
        return builtin_profile(str(path))
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProfileError("no such profile file (or built-in machine: "
                           f"{', '.join(BUILTIN_MACHINES)})", path=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"cannot read: {exc}", path=p) from None
    except json.JSONDecodeError as exc:
        raise ProfileError(f"invalid JSON: {exc.msg}", path=p, line=exc.lineno) from None
    return MachineProfile.from_json(data, path=str(p))


def paper_models() -> dict[str, Any]:
    """The corrected models of the method paper (package copy of ``paper_models.json``).

    Returns
    -------
    dict
        The parsed JSON: printed velocity models, gains, filters, friction (NOTES.md 1).
    """
    text = resources.files("dbbkit").joinpath("data/paper_models.json").read_text("utf-8")
    return json.loads(text)


#: Velocity-loop fit of NOTES.md 1.7 (P-type drive) and the calibrated J_eff of 3.1 (13).
_PAPER_DRIVE = {"x": (0.157, 0.61), "y": (0.139, 0.57)}
PAPER_J_EFF = 8.6e-3


def builtin_profile(name: str = "paper-vmc") -> MachineProfile:
    """The profile of a built-in machine.

    Parameters
    ----------
    name : str
        ``'paper-vmc'``.

    Returns
    -------
    MachineProfile

    Raises
    ------
    ProfileError
        Unknown name.

    Notes
    -----
    ``paper-vmc`` is the paper's Leadwell vertical machining centre (Yeh, Tsai, Hsu 2009,
    Sect. 4.1) with the corrections of NOTES.md: printed Vx/Vy, the corrected piecewise
    friction (Y c5 = 3.95e-12), 10 mm lead, 1 ms sampling, a P-type drive with the
    calibrated J_eff = 8.6e-3.
    """
    if name not in BUILTIN_MACHINES:
        raise ProfileError(f"unknown built-in machine '{name}'; built-in: "
                           f"{', '.join(BUILTIN_MACHINES)}", field="machine")
    pm = paper_models()
    axes: dict[str, AxisProfile] = {}
    for a in ("x", "y"):
        v = pm[f"V{a}"]
        segs = tuple(FrictionSegment(s["lo"], s["hi"], tuple(s["c"]), s["lo_incl"], s["hi_incl"])
                     for s in pm["friction"]["segments"][a.upper()])
        g, p = _PAPER_DRIVE[a]
        axes[a] = AxisProfile(
            VelocityModel(tuple(v["num"]), tuple(v["den"]), int(v["delay"]), None),
            FrictionModel(segs, "rpm", "A"),
            DriveModel(PAPER_J_EFF, g, p, "P"),
            kp_paper_vu_per_um=pm[f"Kp{a}"],
            k_position_increment_per_velocity_unit=pm["derived"][a.upper()][
                "k_position_increment_per_velocity_unit"])
    return MachineProfile("paper-vmc", float(pm["Ts"]), 10.0, axes, source=pm["source"],
                          ccc_gain_paper=pm["C_ccc"])
