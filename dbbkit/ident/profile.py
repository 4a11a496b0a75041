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
from dbbkit.errors import ProfileError

PROFILE_VERSION = 1
BUILTIN_MACHINES: tuple[str, ...] = ("paper-vmc",)


@dataclass(frozen=True)
class VelocityModel:
    """Discrete velocity-loop model, velocity command [rpm] -> velocity [rpm]."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay: int
    fit_percent: float | None = None
    input: str = "vcmd"
    output: str = "vel"
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def dc_gain(self) -> float:
        """Steady-state gain ``num(1) / den(1)``."""
        return float(np.sum(self.num) / np.sum(self.den))

    def to_json(self) -> dict[str, Any]:
        out = {"num": list(map(float, self.num)), "den": list(map(float, self.den)),
               "delay": int(self.delay), "fit_percent": self.fit_percent,
               "input": self.input, "output": self.output}
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class FrictionSegment:
    """One polynomial piece ``tau = sum c_k v^k`` on ``lo < v <= hi`` (None = unbounded).

    ``lo_incl``/``hi_incl`` say whether the bounds belong to this piece.
    """

    lo: float | None
    hi: float | None
    coef: tuple[float, ...]
    lo_incl: bool = False
    hi_incl: bool = True

    def contains(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        ok = np.ones(v.shape, dtype=bool)
        if self.lo is not None:
            ok &= (v >= self.lo) if self.lo_incl else (v > self.lo)
        if self.hi is not None:
            ok &= (v <= self.hi) if self.hi_incl else (v < self.hi)
        return ok

    def evaluate(self, v: np.ndarray) -> np.ndarray:
        """The polynomial at ``v`` (ignores the bounds)."""
        return np.polynomial.polynomial.polyval(np.asarray(v, dtype=float), self.coef)


@dataclass(frozen=True)
class FrictionModel:
    """Piecewise polynomial friction torque against motor velocity (the paper's Sect. 4.1)."""

    segments: tuple[FrictionSegment, ...]
    velocity_unit: str = "rpm"
    torque_unit: str = "A"
    extra: Mapping[str, Any] = field(default_factory=dict)

    def torque(self, v_rpm: np.ndarray | float) -> np.ndarray:
        """Friction torque at ``v_rpm`` as printed: no blending across joints.

        Velocities that no segment covers give NaN.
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

    def to_json(self) -> dict[str, Any]:
        segs = []
        for s in self.segments:
            d: dict[str, Any] = {"lo": s.lo, "hi": s.hi, "coef": list(map(float, s.coef))}
            d["lo_incl"], d["hi_incl"] = s.lo_incl, s.hi_incl
            segs.append(d)
        out = {"velocity_unit": self.velocity_unit, "torque_unit": self.torque_unit,
               "segments": segs}
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class DriveModel:
    """How a torque disturbance reaches the velocity (see module docstring)."""

    inertia_A_s2_per_rad: float
    loop_gain: float
    lag_pole: float
    type: str = "P"
    extra: Mapping[str, Any] = field(default_factory=dict)

    def h0_rpm_per_torque(self, sample_period_s: float) -> float:
        """First Markov parameter: rpm per torque unit per sample."""
        return sample_period_s / self.inertia_A_s2_per_rad * 60.0 / (2.0 * math.pi)

    def to_json(self) -> dict[str, Any]:
        out = {"type": self.type, "inertia_A_s2_per_rad": self.inertia_A_s2_per_rad,
               "loop_gain": self.loop_gain, "lag_pole": self.lag_pole}
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class AxisProfile:
    """Identified models of one axis."""

    velocity_model: VelocityModel
    friction: FrictionModel | None = None
    drive: DriveModel | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class MachineProfile:
    """Identified machine: sample period, lead and per-axis models.

    Attributes
    ----------
    machine : str
    sample_period_s : float
        Sample period of the identification logs [s].
    lead_mm : float
        Table travel per motor revolution [mm].
    axes : mapping of axis to AxisProfile
        Velocity model, friction model and drive model per axis.
    extra : mapping
        Other keys of the profile JSON (kept verbatim).
    """

    machine: str
    sample_period_s: float
    lead_mm: float
    axes: Mapping[str, AxisProfile]
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        axes: dict[str, Any] = {}
        for name, ax in self.axes.items():
            d: dict[str, Any] = {"velocity_model": ax.velocity_model.to_json()}
            if ax.friction is not None:
                d["friction"] = ax.friction.to_json()
            if ax.drive is not None:
                d["drive"] = ax.drive.to_json()
            d.update(ax.extra)
            axes[name] = d
        out = {"dbbkit_profile": PROFILE_VERSION, "machine": self.machine,
               "sample_period_s": self.sample_period_s, "lead_mm": self.lead_mm, "axes": axes}
        out.update(self.extra)
        return out

    def save(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the profile as JSON, atomically."""
        return write_text(path, json.dumps(self.to_json(), indent=1) + "\n", force=force)

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, path: str | None = None) -> "MachineProfile":
        """Parse and check a profile mapping.

        Raises
        ------
        ProfileError
            Missing or mistyped keys; the message names the key.
        """
        def need(d: Mapping[str, Any], key: str, where: str) -> Any:
            if not isinstance(d, Mapping) or key not in d:
                raise ProfileError(f"missing key '{where}{key}'", path=path, field=where + key)
            return d[key]

        if need(data, "dbbkit_profile", "") != PROFILE_VERSION:
            raise ProfileError(f"unsupported dbbkit_profile {data['dbbkit_profile']!r} "
                               f"(this dbbkit reads {PROFILE_VERSION})", path=path,
                               field="dbbkit_profile")
        try:
            ts = float(need(data, "sample_period_s", ""))
            lead = float(need(data, "lead_mm", ""))
        except (TypeError, ValueError):
            raise ProfileError("sample_period_s and lead_mm must be numbers", path=path) from None
        if not (ts > 0 and lead > 0):
            raise ProfileError("sample_period_s and lead_mm must be > 0", path=path)
        raw_axes = need(data, "axes", "")
        if not isinstance(raw_axes, Mapping) or not raw_axes:
            raise ProfileError("'axes' must name at least one axis", path=path, field="axes")
        axes: dict[str, AxisProfile] = {}
        known_vm = {"num", "den", "delay", "fit_percent", "input", "output"}
        for name, ax in raw_axes.items():
            w = f"axes.{name}."
            vm = need(ax, "velocity_model", w)
            try:
                num = tuple(float(c) for c in need(vm, "num", w + "velocity_model."))
                den = tuple(float(c) for c in need(vm, "den", w + "velocity_model."))
                delay = int(vm.get("delay", _leading_zeros(num)))
            except (TypeError, ValueError):
                raise ProfileError("velocity_model num/den must be lists of numbers", path=path,
                                   field=w + "velocity_model") from None
            if not den or den[0] == 0 or not any(num):
                raise ProfileError("velocity_model needs den[0] != 0 and a non-zero numerator",
                                   path=path, field=w + "velocity_model")
            velocity_model = VelocityModel(num, den, delay, vm.get("fit_percent"),
                                           vm.get("input", "vcmd"), vm.get("output", "vel"),
                                           {k: v for k, v in vm.items() if k not in known_vm})
            friction = None
            if ax.get("friction") is not None:
                fr = ax["friction"]
                segs = []
                for k, s in enumerate(need(fr, "segments", w + "friction.")):
                    try:
                        segs.append(FrictionSegment(
                            None if s.get("lo") is None else float(s["lo"]),
                            None if s.get("hi") is None else float(s["hi"]),
                            tuple(float(c) for c in s["coef"]),
                            bool(s.get("lo_incl", False)), bool(s.get("hi_incl", True))))
                    except (TypeError, ValueError, KeyError, AttributeError):
                        raise ProfileError(f"friction segment {k} needs lo, hi and coef",
                                           path=path, field=f"{w}friction.segments") from None
                friction = FrictionModel(tuple(segs), fr.get("velocity_unit", "rpm"),
                                         fr.get("torque_unit", "A"),
                                         {k: v for k, v in fr.items()
                                          if k not in {"segments", "velocity_unit",
                                                       "torque_unit"}})
            drive = None
            if ax.get("drive") is not None:
                dr = ax["drive"]
                try:
                    drive = DriveModel(float(dr["inertia_A_s2_per_rad"]), float(dr["loop_gain"]),
                                       float(dr["lag_pole"]), str(dr.get("type", "P")),
                                       {k: v for k, v in dr.items()
                                        if k not in {"inertia_A_s2_per_rad", "loop_gain",
                                                     "lag_pole", "type"}})
                except (TypeError, ValueError, KeyError):
                    raise ProfileError("drive needs inertia_A_s2_per_rad, loop_gain, lag_pole",
                                       path=path, field=w + "drive") from None
                if drive.inertia_A_s2_per_rad <= 0:
                    raise ProfileError("drive inertia must be > 0", path=path, field=w + "drive")
            extra = {k: v for k, v in ax.items() if k not in {"velocity_model", "friction",
                                                               "drive"}}
            axes[str(name)] = AxisProfile(velocity_model, friction, drive, extra)
        extra = {k: v for k, v in data.items()
                 if k not in {"dbbkit_profile", "machine", "sample_period_s", "lead_mm", "axes"}}
        return cls(str(data.get("machine", "unknown")), ts, lead, axes, extra)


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
    """The corrected models of the method paper (package copy of ``paper_models.json``)."""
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
            {"kp_paper_vu_per_um": pm[f"Kp{a}"],
             "k_position_increment_per_velocity_unit":
                 pm["derived"][a.upper()]["k_position_increment_per_velocity_unit"]})
    return MachineProfile("paper-vmc", float(pm["Ts"]), 10.0, axes,
                          {"source": pm["source"], "ccc_gain_paper": pm["C_ccc"]})
