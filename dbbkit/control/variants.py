"""Design variants: the integrated controller with given position gains, and a design cache.

:func:`design_with_gains` is :func:`dbbkit.control.design.design` with the position gain of
each axis given (a replay designs the controllers around the gains fitted from a recorded
P/P+VFF log, :func:`dbbkit.ident.recorded_gains.fit_recorded_gains`). A design takes about
half a second, and a replay of many logs asks for the same one again and again:
:class:`DesignCache` memoises designs on the profile's content. The cache is an object its
caller owns (one per :func:`dbbkit.sim.replay_folder.replay_to_folder` call, or passed to
:func:`dbbkit.sim.replay_log.replay`), never a process-wide global.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from dbbkit.control.ccc import cetf_margins
from dbbkit.control.design import (AxisDesign, ControllerDesign, design, kv_mismatch_percent,
                                   velocity_constant_per_s)
from dbbkit.errors import DesignError
from dbbkit.ident.profile import MachineProfile

__all__ = ["design_with_gains", "DesignCache"]


def design_with_gains(profile: MachineProfile, kp_rpm_per_mm: Mapping[str, float],
                      **design_options: Any) -> ControllerDesign:
    """:func:`dbbkit.control.design.design` with given position gains per axis.

    Each axis is designed with the velocity constant its ``kp`` gives
    (``Kv = kp V(1) lead / 60``), so the ZPETC inverts the loop with that gain; the CCC
    margins are recomputed for the pair.

    Parameters
    ----------
    profile : MachineProfile
        The identified machine.
    kp_rpm_per_mm : mapping axis -> float
        Position gain of each axis [rpm/mm]. When an axis of the design has no gain here
        (or no velocity model), the plain ``design(profile)`` is returned.
    **design_options
        Passed to :func:`~dbbkit.control.design.design` (``axes``, ``ccc_gain``...).

    Returns
    -------
    ControllerDesign
        The design, with ``gains = 'recorded'``, the recomputed ``ccc_margins`` and
        ``kv_mismatch_percent`` (spread of the axes' velocity constants [%]).

    Raises
    ------
    DesignError
        As :func:`~dbbkit.control.design.design` (e.g. the CCC gain destabilises the pair).
    """
    axes_order = tuple(design_options.pop("axes", ("x", "y")))
    per_axis: dict[str, AxisDesign] = {}
    base = None
    for a in axes_order:
        vm = profile.axes[a].velocity_model if a in profile.axes else None
        if vm is None or a not in kp_rpm_per_mm:
            return design(profile, axes=axes_order, **design_options)
        kv = velocity_constant_per_s(kp_rpm_per_mm[a], vm.dc_gain, profile.lead_mm)
        d = design(profile, kv_per_s=kv, axes=axes_order, **design_options)
        base = base or d
        per_axis[a] = d.axes[a]
    loops = [per_axis[a].position_loop.tf(profile.sample_period_s) for a in axes_order]
    margins = cetf_margins(loops[0], loops[1], base.ccc_gain)
    if margins.max_pole_radius >= 1.0:
        raise DesignError(f"CCC gain C = {base.ccc_gain:g} destabilises the contouring loop "
                          f"with the recorded gains; lower ccc_gain", field="ccc_gain")
    return replace(base, axes=per_axis, ccc_margins=margins, gains="recorded",
                   kv_mismatch_percent=kv_mismatch_percent(
                       [per_axis[a].kv_per_s for a in axes_order]))


class DesignCache:
    """``design(profile)`` and :func:`design_with_gains`, memoised on the profile's content.

    The key (:meth:`key`) is the SHA-256 of the JSON text of ``[profile.to_json(), gains]``
    (sorted keys), with the gains rounded to 4 significant digits; the design is computed
    with those rounded gains, so equal keys give equal designs. A profile edited in place
    or read again from its file hits the same entry when its content is the same. When the
    cache holds more than ``max_entries`` designs it is emptied before the next one is
    added.

    Parameters
    ----------
    max_entries : int
        Designs kept before the cache is emptied (default 32).

    Attributes
    ----------
    max_entries : int
        As given.
    """

    def __init__(self, max_entries: int = 32) -> None:
        self.max_entries = int(max_entries)
        self._designs: dict[str, ControllerDesign] = {}

    def __len__(self) -> int:
        return len(self._designs)

    @staticmethod
    def rounded_gains(kp_rpm_per_mm: Mapping[str, float] | None) -> dict[str, float] | None:
        """The gains as the key and the design use them: 4 significant digits, sorted.

        Parameters
        ----------
        kp_rpm_per_mm : mapping axis -> float, or None
            Position gains [rpm/mm].

        Returns
        -------
        dict or None
            axis -> rounded gain [rpm/mm], in axis order; None when no gains are given.
        """
        if kp_rpm_per_mm is None:
            return None
        return {a: float(f"{v:.4g}") for a, v in sorted(kp_rpm_per_mm.items())}

    @classmethod
    def key(cls, profile: MachineProfile,
            kp_rpm_per_mm: Mapping[str, float] | None = None) -> str:
        """The cache key of a profile and (optionally) position gains.

        Parameters
        ----------
        profile : MachineProfile
            The identified machine.
        kp_rpm_per_mm : mapping axis -> float, optional
            Position gains [rpm/mm] (None: the plain design).

        Returns
        -------
        str
            Hex SHA-256 of the JSON text of ``[profile.to_json(), rounded gains]``.
        """
        text = json.dumps([profile.to_json(), cls.rounded_gains(kp_rpm_per_mm)],
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def design(self, profile: MachineProfile,
               kp_rpm_per_mm: Mapping[str, float] | None = None) -> ControllerDesign:
        """The design of a profile, from the cache when it holds it.

        Parameters
        ----------
        profile : MachineProfile
            The identified machine.
        kp_rpm_per_mm : mapping axis -> float, optional
            Position gains [rpm/mm]: :func:`design_with_gains` with them rounded
            (:meth:`rounded_gains`); None: :func:`dbbkit.control.design.design`.

        Returns
        -------
        ControllerDesign
            The (shared, immutable) design.

        Raises
        ------
        DesignError
            As the design functions.
        """
        rk = self.rounded_gains(kp_rpm_per_mm)
        key = self.key(profile, kp_rpm_per_mm)
        if key not in self._designs:
            if len(self._designs) > self.max_entries:
                self._designs.clear()
            self._designs[key] = design(profile) if rk is None else design_with_gains(profile, rk)
        return self._designs[key]
