"""Controller design assembly: :func:`design` turns a machine profile into a
:class:`ControllerDesign` holding every block of the integrated controller.

CONTRACT (shared by control/, sim/ and the replay; extend, do not rename):

Signal flow per axis, sample n (units: positions mm, velocity commands rpm,
torque in the friction model's unit)::

    r        nominal reference position (command buffer; r[n + preview] is available)
    r_z[n]   = sum_i zpetc.coef[i] * r[n + zpetc.preview - i]   (P+ZPETC..., else r_z = r)
               applied to r - r[0] (relative to the start point), then + r[0]
    e        = r_z - x
    e_ccc    = CCC correction at position-error level (NOTES.md 1.6), + ccc_gain * ...
               = control.ccc.ccc_correction(E_x, E_y, theta_tangent, R, ccc_gain), with
               E = r - x against the *nominal* r (not r_z) and theta the reference tangent
    u        = kp_rpm_per_mm * (e + e_ccc)   [+ vff_gain * dr/dt for P+VFF, dr/dt in mm/s]
    w        = u - dhat                      (DDOB: dhat = F1 v - F2 w, F2 acts on past w)
    vel      = V w + G_d (tau_comp - tau_friction - tau_load)
    tau_comp = friction_comp(v_ref_rpm)      (NC; zero at standstill, blended at joints)
               = control.friction_comp.compensation_torque(fc, v_ref_rpm), vectorised

Order within sample n (what the closed-loop TF of control.zpetc.position_loop assumes):
x[n] = x[n-1] + vel[n] lead/60 Ts first (vel[n] depends on w[n-1], w[n-2], ... only,
since V has delay >= 1), then e, u[n], dhat[n] (F1 on vel[n], F2 on w[n-1], ...), w[n].
Computing u[n] from x[n-1] instead adds one sample of loop delay: the printed ZPETC then
no longer matches the loop (tests/control/_circle_sim.py is a reference implementation).

Entry points: :func:`design`, :func:`paper_design`, :func:`design_to_json`,
:func:`design_from_json`, :func:`dbbkit.report.text.format_design` prints it. docs/method.md explains every block.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbbkit._record import JsonRecord
from dbbkit.control.ccc import CccMargins, cetf_margins
from dbbkit.control.ddob import DdobFilter, ddob
from dbbkit.control.friction_comp import (BLEND_RPM, STANDSTILL_RPM, FrictionCompensator,
                                          friction_compensator)
from dbbkit.control.lti import DiscreteTF, leading_zeros
from dbbkit.control.zpetc import (MAX_ZERO_RADIUS, MINUS_ONE_DISTANCE, ZpetcFilter,
                                  position_loop, zpetc)
from dbbkit.errors import DesignError
from dbbkit.ident.profile import AxisProfile, builtin_profile, paper_models


def _extra(**metadata: Any) -> Any:
    """An optional figure written in the ``extra`` object of the JSON (left out if None)."""
    return field(default=None, metadata={"group": "extra", "omit_none": True, **metadata})


@dataclass(frozen=True)
class LoopPolynomials(JsonRecord):
    """A transfer function as its polynomials, ascending powers of z^-1.

    Attributes
    ----------
    num, den : tuple of float
        Numerator and denominator coefficients.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]

    def tf(self, sample_period_s: float) -> DiscreteTF:
        """The polynomials as a :class:`~dbbkit.control.lti.DiscreteTF`.

        Parameters
        ----------
        sample_period_s : float
            Sample period [s].

        Returns
        -------
        DiscreteTF
        """
        return DiscreteTF(np.asarray(self.num, float), np.asarray(self.den, float),
                          sample_period_s)


@dataclass(frozen=True)
class PositionLoop(LoopPolynomials):
    """The closed position loop ``T = kp g V / (1 - z^-1 + kp g V)`` of one axis
    (:func:`dbbkit.control.zpetc.position_loop`): its polynomials and two figures.

    Attributes
    ----------
    num, den : tuple of float
        ``T`` in ascending powers of z^-1 (reference [mm] -> position [mm]).
    lag_ms : float
        Mean delay of the loop [ms] (the steady ramp lag ``1/Kv``).
    max_pole_radius : float
        Largest closed-loop pole magnitude [-].
    """

    lag_ms: float
    max_pole_radius: float


@dataclass(frozen=True)
class AxisDesign(JsonRecord):
    """Every block of one axis.

    The JSON object (``axes.<a>`` of a design file) holds the blocks and, in ``extra``,
    the design figures (the attributes from ``kv_per_s`` on).

    Attributes
    ----------
    kp_rpm_per_mm : float
        Proportional position gain [rpm/mm].
    vff_gain : float
        Velocity feedforward of P+VFF [rpm per mm/s].
    zpetc : ZpetcFilter
    ddob : DdobFilter
    friction_comp : FrictionCompensator or None
        Nonlinear friction compensation (None without a friction model).
    kv_per_s : float or None
        Velocity constant ``Kv = kp V(1) lead / 60`` [1/s].
    kp_rule : str or None
        How ``kp`` was chosen, in words.
    v_dc_gain : float or None
        DC gain of the velocity model [-].
    v_delay : int or None
        Delay of the velocity model [samples].
    position_loop : PositionLoop or None
        The closed position loop with this ``kp``.
    vff_gain_unit : str or None
        ``'rpm per mm/s'``.
    zpetc_inverted_loop : LoopPolynomials or None
        The loop the ZPETC inverts (the position loop, or the paper's printed P).
    kp_paper_rpm_per_mm : float or None
        The paper's Kp in rpm/mm when the profile gives it [rpm/mm].
    source : str or None
        Where a design's numbers come from (``'paper-printed'``).
    """

    kp_rpm_per_mm: float
    vff_gain: float
    zpetc: ZpetcFilter
    ddob: DdobFilter
    friction_comp: FrictionCompensator | None = None
    kv_per_s: float | None = _extra()
    kp_rule: str | None = _extra()
    v_dc_gain: float | None = _extra()
    v_delay: int | None = _extra()
    position_loop: PositionLoop | None = _extra()
    vff_gain_unit: str | None = _extra()
    zpetc_inverted_loop: LoopPolynomials | None = _extra()
    kp_paper_rpm_per_mm: float | None = _extra()
    source: str | None = _extra()


#: the ``units`` object of a design file
DESIGN_UNITS = {"position": "mm", "velocity_command": "rpm", "kp": "rpm/mm",
                "vff_gain": "rpm per mm/s", "polynomials": "ascending powers of z^-1"}


@dataclass(frozen=True)
class ControllerDesign(JsonRecord):
    """The integrated controller of the method paper for one machine.

    The JSON object (``dbbkit design -o``) holds ``dbbkit_design``, the attributes up to
    ``axes``, the design-wide figures in ``extra``, the ``units`` and, for a tuned
    design, the ``tuning`` record.

    Attributes
    ----------
    machine : str
    sample_period_s : float
        Controller sample period [s].
    lead_mm : float
        Table travel per motor revolution [mm].
    ccc_gain : float
        Cross-coupled compensator gain C at position-error level [-].
    axes : mapping of axis to AxisDesign
        Every block of each axis (gains, ZPETC, DDOB, friction compensator).
    zpetc_source : str or None
        What the ZPETC filters invert (``'velocity-model'`` or ``'printed'``).
    ccc_level : str or None
        Where the CCC correction enters (``'position-error'``).
    axes_order : tuple of str or None
        The contouring plane's two axes, in order.
    kv_mismatch_percent : float or None
        Spread of the axes' velocity constants, ``(max - min) / mean`` [%].
    ccc_margins : CccMargins or None
        Stability of the contouring loop (None when not checked).
    gains : str or None
        ``'recorded'`` for a design built on a log's recorded gains.
    source : str or None
        Where the design comes from (``'dbbkit tune'``, ``'paper-printed'``).
    units : mapping
        The units of the file's numbers (a constant of the format, always written).
    tuning : mapping or None
        The tuning record of a tuned design (:mod:`dbbkit.sim.tuning`).
    """

    json_version = ("dbbkit_design", 1)
    json_error = DesignError
    json_order = ("machine", "sample_period_s", "lead_mm", "ccc_gain", "axes", "extra",
                  "units", "tuning")

    machine: str = field(metadata={"missing": "unknown"})
    sample_period_s: float
    lead_mm: float
    ccc_gain: float
    axes: Mapping[str, AxisDesign]
    zpetc_source: str | None = _extra()
    ccc_level: str | None = _extra()
    axes_order: tuple[str, ...] | None = _extra()
    kv_mismatch_percent: float | None = _extra()
    ccc_margins: CccMargins | None = _extra()
    gains: str | None = _extra()
    source: str | None = _extra()
    units: Mapping[str, str] = field(default_factory=lambda: dict(DESIGN_UNITS), init=False,
                                     repr=False, compare=False)
    tuning: Mapping[str, Any] | None = field(default=None, metadata={"omit_none": True})

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, path: str | None = None) -> "ControllerDesign":
        """Rebuild a design from its JSON object (:func:`design_from_json`).

        Parameters
        ----------
        data : mapping
            The JSON object of ``dbbkit design -o`` or ``dbbkit tune -o``.
        path : str, optional
            The file it came from, for error messages.

        Returns
        -------
        ControllerDesign

        Raises
        ------
        DesignError
            Missing or mistyped keys or an unsupported version (the message names the key).
        """
        try:
            return super().from_json(data, path=path)
        except DesignError as exc:
            if exc.field == "dbbkit_design":
                raise
            raise DesignError(f"{exc.message} (a malformed design: regenerate it with "
                              "'dbbkit design')", path=exc.path, field=exc.field) from None


#: velocity constant the P gains are matched to when the profile gives no paper gain [1/s]
DEFAULT_KV_PER_S = 30.5
ZPETC_SOURCES = ("velocity-model", "printed")


def _velocity_tf(profile, name: str):
    """The axis' velocity model as a DiscreteTF, checked (stable, delay consistent)."""
    ax = profile.axes[name]
    vm = ax.velocity_model
    try:
        v = DiscreteTF(np.asarray(vm.num, float), np.asarray(vm.den, float),
                       profile.sample_period_s)
    except ValueError as exc:
        raise DesignError(f"axis {name}: velocity model: {exc}",
                          field=f"axes.{name}.velocity_model") from None
    d = leading_zeros(v.num)
    if int(vm.delay) != d:
        raise DesignError(f"axis {name}: velocity model declares delay {vm.delay} but its "
                          f"numerator has {d} leading zero coefficients; make 'delay' equal "
                          f"the number of leading zeros in 'num'",
                          field=f"axes.{name}.velocity_model.delay")
    r = v.max_pole_radius()
    if r >= 1.0:
        p = v.poles()[int(np.argmax(np.abs(v.poles())))]
        raise DesignError(f"axis {name}: the velocity model is unstable (pole at {p:.4g}, "
                          f"|p| = {r:.4f} >= 1); no controller can be designed on it: "
                          f"re-identify the velocity loop (more excitation, another model "
                          f"order) from a stable closed-loop drive",
                          field=f"axes.{name}.velocity_model")
    if v.dc_gain() <= 0:
        raise DesignError(f"axis {name}: the velocity model has DC gain {v.dc_gain():.4g} "
                          f"<= 0 (velocity against command reversed?); check the sign of "
                          f"the logged velocity", field=f"axes.{name}.velocity_model")
    return v


def velocity_constant_per_s(kp_rpm_per_mm: float, v_dc_gain: float, lead_mm: float) -> float:
    """``Kv = kp V(1) lead / 60`` [1/s]: steady ramp following error is ``feed / Kv``.

    Parameters
    ----------
    kp_rpm_per_mm : float
        Proportional position gain [rpm/mm].
    v_dc_gain : float
        DC gain of the velocity model [rpm per rpm].
    lead_mm : float
        Table travel per motor revolution [mm].

    Returns
    -------
    float
        Velocity constant [1/s].
    """
    return float(kp_rpm_per_mm) * float(v_dc_gain) * float(lead_mm) / 60.0


def kp_for_kv(kv_per_s: float, v_dc_gain: float, lead_mm: float) -> float:
    """Position gain giving the velocity constant ``kv_per_s`` (inverse of
    :func:`velocity_constant_per_s`).

    Parameters
    ----------
    kv_per_s : float
        Velocity constant [1/s].
    v_dc_gain : float
        DC gain of the velocity model [rpm per rpm].
    lead_mm : float
        Table travel per motor revolution [mm].

    Returns
    -------
    float
        Position gain [rpm/mm].
    """
    return float(kv_per_s) * 60.0 / (float(lead_mm) * float(v_dc_gain))


def paper_kp_rpm_per_mm(axis: "AxisProfile | Mapping[str, Any]", lead_mm: float
                        ) -> float | None:
    """The paper's ``Kp`` [vu/um] of a profile axis in rpm/mm.

    ``1 vu = k mm/s`` (NOTES.md 3.1 item 4) and ``1 mm/s = 60/lead rpm``, so
    ``kp = Kp * 1000 * k * 60 / lead`` (0.035 * 1000 * 6 * 0.8673 = 182.1 rpm/mm for X);
    :meth:`dbbkit.ident.profile.AxisProfile.paper_kp_rpm_per_mm`.

    Parameters
    ----------
    axis : AxisProfile or mapping
        A profile axis, or its JSON object (keys ``kp_paper_vu_per_um`` and
        ``k_position_increment_per_velocity_unit``).
    lead_mm : float
        Table travel per motor revolution [mm].

    Returns
    -------
    float or None
        [rpm/mm]; None when the axis does not give both numbers.
    """
    if isinstance(axis, AxisProfile):
        return axis.paper_kp_rpm_per_mm(lead_mm)
    try:
        kp = float(axis["kp_paper_vu_per_um"])
        k = float(axis["k_position_increment_per_velocity_unit"])
    except (KeyError, TypeError, ValueError):
        return None
    return kp * 1000.0 * k * 60.0 / float(lead_mm)


def design(profile, *, ddob_cutoff_hz: float = 30.0, ccc_gain: float = 1.3,
           kv_per_s: float | Mapping[str, float] | None = None,
           zpetc_source: str = "velocity-model", ddob_order: int = 3,
           check_ccc: bool = True,
           axes: tuple[str, str] = ("x", "y"), vff_fraction: float = 1.0,
           blend_rpm: float | None = None, standstill_rpm: float | None = None,
           ddob_allpass: bool = True, max_zero_radius: float | None = None,
           minus_one_distance: float | None = None) -> "ControllerDesign":
    """Design the integrated controller of the paper (Fig. 21) for a machine profile.

    Parameters
    ----------
    profile : MachineProfile
        Identified (or built-in) machine; must have both axes of ``axes``.
    ddob_cutoff_hz : float
        DDOB low-pass cut-off (paper: 30 Hz).
    ddob_order : int
        Order of the DDOB's Butterworth low-pass (paper: 3).
    check_ccc : bool
        Compute the CETF margins and reject a destabilising CCC gain (default). The
        tuner checks its own margins (:mod:`dbbkit.control.margins`) and skips this.
    ccc_gain : float
        CCC compensator C at position-error level (paper: 1.3; NOTES.md 1.6).
    kv_per_s : float or mapping axis -> float, optional
        Velocity constant to match on every axis (or per axis). None: the commissioned Kp
        when the profile axis gives it (:meth:`AxisProfile.paper_kp_rpm_per_mm
        <dbbkit.ident.profile.AxisProfile.paper_kp_rpm_per_mm>`, from its typed fields
        ``kp_paper_vu_per_um`` and ``k_position_increment_per_velocity_unit``;
        ``paper-vmc``: Kv = 30.23 / 30.80 1/s, the loops that the printed P and Z
        describe), else :data:`DEFAULT_KV_PER_S` on every axis.
    zpetc_source : {'velocity-model', 'printed'}
        Invert the loop built from V, kp and the integrator (default), or the paper's
        printed (corrected) Px/Py (``paper-vmc`` only, with the paper's Kp).
    axes : (str, str)
        The two axes of the contouring plane.
    vff_fraction : float
        Velocity feedforward of P+VFF as a fraction of the DC-exact gain ``60/(lead V(1))``.
    blend_rpm, standstill_rpm : float, optional
        Friction compensator joint-blend width and standstill window (friction_comp).
    ddob_allpass : bool
        Handle velocity-model zeros outside the unit circle by Eq. 18 (default).
    max_zero_radius, minus_one_distance : float, optional
        ZPETC thresholds for unacceptable zeros (zpetc module).

    Returns
    -------
    ControllerDesign

    Raises
    ------
    DesignError
        Missing axis, unstable velocity model or loop, unrealisable DDOB, bad cut-off,
        unknown ZPETC source, destabilising CCC gain.
    """
    if zpetc_source not in ZPETC_SOURCES:
        raise DesignError(f"zpetc_source must be one of {', '.join(ZPETC_SOURCES)}, got "
                          f"{zpetc_source!r}", field="zpetc_source")
    for nm, val in (("ccc_gain", ccc_gain), ("vff_fraction", vff_fraction)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
            raise DesignError(f"{nm} must be a finite number >= 0, got {val!r}", field=nm)
    kv_map = dict(kv_per_s) if isinstance(kv_per_s, Mapping) else None
    for kv_val in (kv_map.values() if kv_map is not None else [kv_per_s]):
        if kv_val is not None and not (isinstance(kv_val, (int, float)) and
                                       math.isfinite(kv_val) and kv_val > 0):
            raise DesignError(f"kv_per_s must be > 0 [1/s], got {kv_val!r}", field="kv_per_s")
    if zpetc_source == "printed" and kv_per_s is not None:
        raise DesignError("zpetc_source='printed' inverts the paper's loops, which hold only "
                          "with the paper's Kp: leave kv_per_s unset, or use "
                          "zpetc_source='velocity-model'", field="kv_per_s")
    ts = float(profile.sample_period_s)
    lead = float(profile.lead_mm)
    for a in axes:
        if a not in profile.axes:
            have = ", ".join(sorted(profile.axes)) or "none"
            raise DesignError(f"the profile has no axis '{a}' (it has: {have}); the "
                              f"{''.join(axes)}-plane controller (CCC couples two axes) needs "
                              f"both: identify the missing axis or choose axes=...",
                              path=None, field=f"axes.{a}")
    pm = None
    if zpetc_source == "printed":
        pm = paper_models()
        if profile.machine != "paper-vmc" or set(axes) != {"x", "y"}:
            raise DesignError("zpetc_source='printed' is the paper machine's printed Px/Py: "
                              "only for the built-in 'paper-vmc' (x, y); use "
                              "zpetc_source='velocity-model' for other profiles",
                              field="zpetc_source")
    zkw = {"max_zero_radius": MAX_ZERO_RADIUS if max_zero_radius is None else max_zero_radius,
           "minus_one_distance": (MINUS_ONE_DISTANCE if minus_one_distance is None
                                  else minus_one_distance)}
    out: dict[str, AxisDesign] = {}
    loops: dict[str, Any] = {}
    for a in axes:
        ax = profile.axes[a]
        v = _velocity_tf(profile, a)
        vdc = v.dc_gain()
        kp_paper = ax.paper_kp_rpm_per_mm(lead)
        kv_a = kv_map.get(a) if kv_map is not None else kv_per_s
        if kv_a is not None:
            kp, kp_rule = kp_for_kv(kv_a, vdc, lead), f"matched Kv = {kv_a:g} 1/s"
        elif kp_paper is not None:
            kp, kp_rule = kp_paper, "paper Kp = 0.035 vu/um (NOTES.md 3.1 items 4, 6)"
        else:
            kp = kp_for_kv(DEFAULT_KV_PER_S, vdc, lead)
            kp_rule = f"matched Kv = {DEFAULT_KV_PER_S:g} 1/s (default)"
        loop = position_loop(v, kp, lead)
        if not loop.is_stable():
            raise DesignError(f"axis {a}: the position loop with kp = {kp:.4g} rpm/mm is "
                              f"unstable (pole radius {loop.max_pole_radius():.4f}); lower "
                              f"kv_per_s", field="kv_per_s")
        loops[a] = loop
        if zpetc_source == "printed":
            P = pm["P" + a]
            inv = DiscreteTF(P["num"], P["den"], ts)
        else:
            inv = loop
        try:
            zf = zpetc(inv, source=zpetc_source, **zkw)
        except DesignError as exc:
            raise DesignError(f"axis {a}: ZPETC: {exc.message}") from None
        dd = ddob(v, cutoff_hz=ddob_cutoff_hz, allpass=ddob_allpass, axis=a, order=ddob_order)
        fc = None
        if ax.friction is not None:
            fc = friction_compensator(
                ax.friction, blend_rpm=BLEND_RPM if blend_rpm is None else blend_rpm,
                standstill_rpm=STANDSTILL_RPM if standstill_rpm is None else standstill_rpm,
                axis=a)
        kv = velocity_constant_per_s(kp, vdc, lead)
        out[a] = AxisDesign(
            kp_rpm_per_mm=float(kp), vff_gain=float(vff_fraction) * 60.0 / (lead * vdc),
            zpetc=zf, ddob=dd, friction_comp=fc, kv_per_s=kv, kp_rule=kp_rule, v_dc_gain=vdc,
            v_delay=int(v.delay),
            position_loop=PositionLoop(tuple(loop.num.tolist()), tuple(loop.den.tolist()),
                                       loop.mean_delay() * ts * 1e3, loop.max_pole_radius()),
            vff_gain_unit="rpm per mm/s",
            zpetc_inverted_loop=LoopPolynomials(tuple(inv.num.tolist()),
                                                tuple(inv.den.tolist())),
            kp_paper_rpm_per_mm=kp_paper)
    margins = cetf_margins(loops[axes[0]], loops[axes[1]], float(ccc_gain)) if check_ccc \
        else None
    if margins is not None and margins.max_pole_radius >= 1.0:
        raise DesignError(f"CCC gain C = {ccc_gain:g} destabilises the contouring-error loop "
                          f"(CETF pole radius {margins.max_pole_radius:.4f}); lower "
                          f"ccc_gain", field="ccc_gain")
    return ControllerDesign(machine=profile.machine, sample_period_s=ts, lead_mm=lead,
                            ccc_gain=float(ccc_gain), axes=out, zpetc_source=zpetc_source,
                            ccc_level="position-error", axes_order=tuple(axes),
                            kv_mismatch_percent=kv_mismatch_percent(
                                [out[a].kv_per_s for a in axes]),
                            ccc_margins=margins)


def kv_mismatch_percent(kv_per_s: Sequence[float]) -> float:
    """Spread of the axes' velocity constants, ``100 (max - min) / mean`` [%].

    Parameters
    ----------
    kv_per_s : sequence of float
        Velocity constant of each axis [1/s].

    Returns
    -------
    float
        [%]; 0 for equal constants.
    """
    kvs = [float(k) for k in kv_per_s]
    return 100.0 * (max(kvs) - min(kvs)) / float(np.mean(kvs))


def paper_design(**kw) -> "ControllerDesign":
    """The paper's design: ``design(builtin_profile('paper-vmc'), zpetc_source='printed')``.

    Its ZPETC filters are the printed Zx/Zy renormalised (``z^3 A/A(1)``, NOTES.md 1.5).

    Parameters
    ----------
    **kw
        Options of :func:`design` (``zpetc_source`` defaults to ``'printed'``).

    Returns
    -------
    ControllerDesign
    """
    kw.setdefault("zpetc_source", "printed")
    return design(builtin_profile("paper-vmc"), **kw)


# ---- JSON ---------------------------------------------------------------------------------
def design_to_json(d: "ControllerDesign") -> dict[str, Any]:
    """The design as a JSON-ready mapping (``dbbkit design -o``); inverse of
    :func:`design_from_json` (:meth:`ControllerDesign.to_json`).

    Parameters
    ----------
    d : ControllerDesign

    Returns
    -------
    dict
        Units: kp rpm/mm, vff_gain rpm per mm/s, torque in the friction model's unit,
        filters as ascending z^-1 coefficient lists; an unlimited margin (inf) is null.
    """
    return d.to_json()


def design_from_json(data: Mapping[str, Any], *, path: str | None = None
                     ) -> "ControllerDesign":
    """Rebuild a :class:`ControllerDesign` from :func:`design_to_json` output
    (:meth:`ControllerDesign.from_json`).

    Parameters
    ----------
    data : mapping
        The JSON object of ``dbbkit design -o``.
    path : str, optional
        The file it came from, for error messages.

    Returns
    -------
    ControllerDesign

    Raises
    ------
    DesignError
        Missing or mistyped keys (the message names the key).
    """
    return ControllerDesign.from_json(data, path=path)


def load_design(path) -> "ControllerDesign":
    """Read a DESIGN.json written by ``dbbkit design`` or ``dbbkit tune``.

    Parameters
    ----------
    path : str or path-like
        The design file.

    Returns
    -------
    ControllerDesign

    Raises
    ------
    DesignError
        Unreadable file, invalid JSON or a malformed design (the message names the key).
    """
    import json
    from pathlib import Path
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DesignError("no such design file", path=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError(f"cannot read: {exc}", path=p) from None
    except json.JSONDecodeError as exc:
        raise DesignError(f"invalid JSON: {exc.msg}", path=p, line=exc.lineno) from None
    if not isinstance(data, Mapping) or "dbbkit_design" not in data:
        raise DesignError("not a dbbkit design (no 'dbbkit_design' key); write one with "
                          "'dbbkit design' or 'dbbkit tune'", path=p, field="dbbkit_design")
    return design_from_json(data, path=str(p))
