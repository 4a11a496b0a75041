"""Nonlinear friction compensation (NC), the paper's Sect. 3.2 with NOTES.md pitfall 8.

The compensator adds the modelled friction torque ``tau_hat(v_ref)`` where friction acts
(the drive's torque/current command), evaluated on the *reference* velocity [motor rpm]
so that it cannot chatter at reversals. The model is the piecewise polynomial of the
profile (:class:`dbbkit.ident.profile.FrictionModel`, the paper's five segments per axis).
Two changes to the model as printed, both documented in NOTES.md section 2 / pitfall 8:

* **blended joints**: at every joint ``v_j`` between two segments the torque is
  ``(1 - w) tau_below(v) + w tau_above(v)`` over ``|v - v_j| <= blend_rpm / 2`` with
  ``w`` the smoothstep ``3 s^2 - 2 s^3`` of ``s = (v - v_j + blend_rpm/2) / blend_rpm``;
  the paper's jumps (0.17 at -5 rpm for X, 0.4 at +300 rpm for Y) become ramps;
* **zero at standstill**: ``tau_hat`` is multiplied by ``smoothstep(|v| / standstill_rpm)``,
  so ``tau_hat(0) = 0`` (the printed low-speed polynomial gives 0.13 / 0.141 at v = 0:
  a torque at rest that would push a stationary axis).

Defaults: ``blend_rpm = 2``, ``standstill_rpm = 0.5`` (a 0.5 rpm reference velocity is
0.08 mm/s with a 10 mm lead, reached in ~15 ms around a quadrant reversal at F1000 R50).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dbbkit._record import JsonRecord
from dbbkit.errors import DesignError
from dbbkit.ident.profile import FrictionModel, FrictionSegment

__all__ = ["FrictionCompensator", "friction_compensator", "compensation_torque", "BLEND_RPM", "STANDSTILL_RPM"]

BLEND_RPM = 2.0
STANDSTILL_RPM = 0.5


@dataclass(frozen=True)
class FrictionCompensator(JsonRecord):
    """Nonlinear friction compensation (NC) from a piecewise model, driven by the
    reference velocity [rpm]; output in the model's torque unit.

    Attributes
    ----------
    segments : tuple of FrictionSegment
        The friction model's pieces [torque unit over rpm].
    blend_rpm : float
        Width over which neighbouring pieces are blended at a joint [rpm].
    standstill_rpm : float
        Below this reference speed the compensation is zero [rpm].
    torque_unit : str
        The drive's torque unit (``'A'``).
    velocity : str
        ``'reference'``: the velocity it is driven by (a constant of the file format).
    """

    json_order = ("blend_rpm", "standstill_rpm", "torque_unit", "velocity", "segments")

    segments: tuple[FrictionSegment, ...]
    blend_rpm: float
    standstill_rpm: float
    torque_unit: str = "A"
    #: the velocity the compensation is driven by (a constant of the file format)
    velocity: str = field(default="reference", init=False, repr=False, compare=False)


def _smoothstep(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _lo(seg: FrictionSegment) -> float:
    return -math.inf if seg.lo is None else float(seg.lo)


def _hi(seg: FrictionSegment) -> float:
    return math.inf if seg.hi is None else float(seg.hi)


def friction_compensator(model: FrictionModel, *, blend_rpm: float = BLEND_RPM,
                         standstill_rpm: float = STANDSTILL_RPM,
                         axis: str = "") -> FrictionCompensator:
    """Check a piecewise friction model and wrap it as a compensator.

    Parameters
    ----------
    model : FrictionModel
        The profile's piecewise model of the axis.
    blend_rpm : float
        Width of the blend at each joint [rpm].
    standstill_rpm : float
        Fade-out velocity at standstill [rpm].
    axis : str
        Axis name for error messages.

    Returns
    -------
    FrictionCompensator
        The checked compensator.

    Raises
    ------
    DesignError
        Segments that overlap, leave a gap or do not cover all velocities; blend zones
        wider than a segment; negative widths.
    """
    where = f"axis {axis}: " if axis else ""
    if not (math.isfinite(blend_rpm) and blend_rpm >= 0 and math.isfinite(standstill_rpm)
            and standstill_rpm >= 0):
        raise DesignError(f"{where}blend_rpm and standstill_rpm must be finite and >= 0")
    segs = sorted(model.segments, key=_lo)
    if not segs:
        raise DesignError(f"{where}the friction model has no segments")
    if _lo(segs[0]) != -math.inf or _hi(segs[-1]) != math.inf:
        raise DesignError(f"{where}friction segments cover only {_lo(segs[0])} .. "
                          f"{_hi(segs[-1])} rpm; the first needs lo = null and the last "
                          f"hi = null so that every reference velocity has a torque")
    for a, b in zip(segs, segs[1:]):
        if _hi(a) != _lo(b):
            raise DesignError(f"{where}friction segments leave a gap or overlap between "
                              f"{_hi(a)} and {_lo(b)} rpm; make each segment's lo equal the "
                              f"previous one's hi")
    for s in segs:
        width = _hi(s) - _lo(s)
        if width <= blend_rpm:
            raise DesignError(f"{where}friction segment {_lo(s)} .. {_hi(s)} rpm is narrower "
                              f"than the blend width {blend_rpm} rpm; lower blend_rpm")
    return FrictionCompensator(segments=tuple(segs), blend_rpm=float(blend_rpm),
                               standstill_rpm=float(standstill_rpm),
                               torque_unit=model.torque_unit)


def compensation_torque(fc: FrictionCompensator, v_ref_rpm) -> np.ndarray:
    """Compensation torque at reference velocities (vectorised).

    Parameters
    ----------
    fc : FrictionCompensator
        From :func:`friction_compensator`.
    v_ref_rpm : array_like
        Reference motor velocity [rpm] (``60 / lead_mm * dr/dt`` with ``dr/dt`` in mm/s).

    Returns
    -------
    ndarray
        ``tau_hat`` in ``fc.torque_unit``, same shape as ``v_ref_rpm``; exactly 0 at 0.
    """
    v = np.asarray(v_ref_rpm, dtype=float)
    segs = fc.segments
    tau = np.zeros(v.shape)
    for s in segs:
        m = (v > _lo(s)) & (v <= _hi(s))
        if m.any():
            tau[m] = s.evaluate(v[m])
    half = 0.5 * fc.blend_rpm
    if half > 0:
        for a, b in zip(segs, segs[1:]):
            vj = _hi(a)
            m = np.abs(v - vj) <= half
            if m.any():
                w = _smoothstep((v[m] - vj + half) / fc.blend_rpm)
                tau[m] = (1.0 - w) * a.evaluate(v[m]) + w * b.evaluate(v[m])
    if fc.standstill_rpm > 0:
        tau = tau * _smoothstep(np.abs(v) / fc.standstill_rpm)
    else:
        tau = np.where(v == 0.0, 0.0, tau)
    return tau
