"""The tuning problem of the integrated controller: search space, constraints, optimiser.

``dbbkit tune`` (:func:`dbbkit.sim.tuning.tune`) searches the free parameters of the
integrated controller (P+ZPETC+DDOB+CCC+NC, the paper's Fig. 21) to minimise the worst
predicted max contour error over the user's recorded tests. This module holds what does
not need a simulation:

* :class:`TuningSpace`: the parameters and their bounds. Per-axis velocity constant
  ``Kv`` [1/s] (the position gain is ``kp = Kv 60 / (lead V(1))``), CCC gain ``C``, DDOB
  low-pass cut-off [Hz] and order (integer), friction-compensation joint blend [rpm]. The
  ZPETC is designed for each candidate (it inverts the loop with that ``Kv``, as
  :func:`dbbkit.control.design.design` does).
* :class:`TuningConstraints`: the margins every loop must keep on the identified model
  (gain margin >= 6 dB, phase margin >= 40 deg by default), robust stability against the
  model's band plus an unmodelled-dynamics weight (one sample of delay, 10 % gain), the
  actuator limits (velocity command and current within the recorded maxima times
  ``limit_factor``) and the noise amplification (standstill velocity-command RMS under the
  recorded feedback noise at most ``noise_ratio`` times the paper design's).
* :func:`candidate_design` and :func:`linear_constraints` (margins, robust stability,
  noise: no simulation, ~0.1 s per candidate).
* :func:`optimise`: :func:`scipy.optimize.differential_evolution` over the bounded space
  (Storn & Price 1997), with the order as an integer variable, a fixed seed, and a
  progress callback. Infeasible candidates score ``PENALTY + total violation`` (so that
  every feasible candidate beats every infeasible one, and less violation beats more:
  Deb's feasibility rules, as a penalty that DE can rank).

docs/tuning.md explains the method and how to read the margins.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dbbkit.control.design import ControllerDesign, design
from dbbkit.errors import DbbkitError, DesignError

__all__ = ["TuningSpace", "TuningConstraints", "candidate_design", "linear_constraints",
           "optimise", "PENALTY", "OptimisationResult"]

#: score offset of infeasible candidates [um]
PENALTY = 1.0e6


@dataclass(frozen=True)
class TuningSpace:
    """Bounds of the tuned parameters, each ``(lo, hi)``.

    Attributes
    ----------
    kv_per_s : (float, float)
        Velocity constant ``Kv`` of each axis' position loop [1/s].
    ccc_gain : (float, float)
        CCC gain ``C`` (dimensionless).
    ddob_cutoff_hz : (float, float)
        DDOB low-pass cut-off [Hz].
    ddob_order : (int, int)
        DDOB low-pass order (an integer variable).
    nc_blend_rpm : (float, float)
        Friction-compensation joint blend [rpm].
    axes : (str, str)
        The axes tuned (one ``Kv`` each).
    """

    kv_per_s: tuple[float, float] = (15.0, 60.0)
    ccc_gain: tuple[float, float] = (0.0, 4.0)
    ddob_cutoff_hz: tuple[float, float] = (10.0, 250.0)
    ddob_order: tuple[int, int] = (1, 4)
    nc_blend_rpm: tuple[float, float] = (0.5, 10.0)
    axes: tuple[str, str] = ("x", "y")

    def names(self) -> list[str]:
        """Parameter names in the optimiser's vector order.

        Returns
        -------
        list of str
            ``kv_<axis>_per_s`` per axis, ``ccc_gain``, ``ddob_cutoff_hz``, ``ddob_order``,
            ``nc_blend_rpm``.
        """
        return [f"kv_{a}_per_s" for a in self.axes] + ["ccc_gain", "ddob_cutoff_hz",
                                                        "ddob_order", "nc_blend_rpm"]

    def bounds(self) -> list[tuple[float, float]]:
        """The bounds in the optimiser's vector order.

        Returns
        -------
        list of (float, float)
            One ``(lo, hi)`` per name of :meth:`names`.
        """
        return ([tuple(map(float, self.kv_per_s))] * len(self.axes)
                + [tuple(map(float, self.ccc_gain)), tuple(map(float, self.ddob_cutoff_hz)),
                   tuple(map(float, self.ddob_order)), tuple(map(float, self.nc_blend_rpm))])

    def integrality(self) -> list[bool]:
        """Which parameters are integers, in the optimiser's vector order.

        Returns
        -------
        list of bool
            True for ``ddob_order`` only.
        """
        return [False] * len(self.axes) + [False, False, True, False]

    def decode(self, x: np.ndarray) -> dict[str, float]:
        """Vector -> named parameters (the order rounded to an integer).

        Parameters
        ----------
        x : numpy.ndarray
            A parameter vector in the order of :meth:`names`.

        Returns
        -------
        dict of str to float
            Name -> value (``ddob_order`` an int).
        """
        out = {n: float(v) for n, v in zip(self.names(), np.asarray(x, float))}
        out["ddob_order"] = int(round(out["ddob_order"]))
        return out

    def encode(self, params: Mapping[str, float]) -> np.ndarray:
        """Named parameters -> vector (the inverse of :meth:`decode`).

        Parameters
        ----------
        params : mapping of str to float
            A value for every name of :meth:`names`.

        Returns
        -------
        numpy.ndarray
            The vector.
        """
        return np.array([float(params[n]) for n in self.names()])

    def check(self) -> None:
        """Raise :class:`DesignError` for empty or unphysical bounds."""
        for n, (lo, hi) in zip(self.names(), self.bounds()):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise DesignError(f"tuning bound {n} must be finite with lo <= hi, got "
                                  f"({lo:g}, {hi:g})", field=n)
        if self.kv_per_s[0] <= 0 or self.ddob_cutoff_hz[0] <= 0 or self.nc_blend_rpm[0] <= 0:
            raise DesignError("Kv, DDOB cut-off and NC blend bounds must be > 0",
                              field="bounds")
        if self.ccc_gain[0] < 0 or self.ddob_order[0] < 1 or self.ddob_order[1] > 8:
            raise DesignError("C must be >= 0 and the DDOB order in 1..8", field="bounds")

    def to_json(self) -> dict[str, Any]:
        """The bounds by name (the tuning record's ``space``).

        Returns
        -------
        dict of str to list of float
            Name -> ``[lo, hi]``.
        """
        return {n: list(b) for n, b in zip(self.names(), self.bounds())}


@dataclass(frozen=True)
class TuningConstraints:
    """What a tuned design must satisfy (module docstring).

    Attributes
    ----------
    gain_margin_db : float
        Least gain margin of every loop [dB].
    phase_margin_deg : float
        Least phase margin of every loop [deg].
    extra_delay_samples : int
        Unmodelled delay of the robust-stability weight [samples].
    gain_error : float
        Unmodelled relative gain error of that weight.
    limit_factor : float
        Factor on the actuator limit bases (velocity command, current).
    noise_ratio : float
        Largest standstill velocity-command noise relative to the paper design's.
    robust_peak_max : float
        Largest peak of the robust-stability test (below 1 is robustly stable).
    limit_base : {'recorded', 'recorded-or-paper'}
        What the actuator limits multiply: the recorded maxima, or the larger of the
        recorded and the paper design's predicted maximum.
    """

    gain_margin_db: float = 6.0
    phase_margin_deg: float = 40.0
    extra_delay_samples: int = 1
    gain_error: float = 0.1
    limit_factor: float = 1.2
    noise_ratio: float = 2.0
    robust_peak_max: float = 1.0
    #: what the actuator limits multiply: 'recorded' maxima, or 'recorded-or-paper' (the
    #: larger of the recorded and the paper design's predicted maximum)
    limit_base: str = "recorded-or-paper"

    def to_json(self) -> dict[str, Any]:
        """The constraints by name (the tuning record's ``constraints``).

        Returns
        -------
        dict
            Field name -> value.
        """
        return asdict(self)


def paper_parameters(paper: ControllerDesign, axes=("x", "y")) -> dict[str, float]:
    """The tuning parameters of a design (the paper design's starting point).

    Parameters
    ----------
    paper : ControllerDesign
        The design whose parameters are read (``Kv`` from each axis).
    axes : tuple of str
        The axes tuned.

    Returns
    -------
    dict of str to float
        A value for every name of :meth:`TuningSpace.names` (blend 2 rpm without friction
        compensation).
    """
    out = {f"kv_{a}_per_s": float(paper.axes[a].kv_per_s) for a in axes}
    fc = paper.axes[axes[0]].friction_comp
    out.update({"ccc_gain": float(paper.ccc_gain),
                "ddob_cutoff_hz": float(paper.axes[axes[0]].ddob.cutoff_hz),
                "ddob_order": int(paper.axes[axes[0]].ddob.order),
                "nc_blend_rpm": float(fc.blend_rpm) if fc is not None else 2.0})
    return out


def candidate_design(profile, params: Mapping[str, float], *, axes=("x", "y"),
                     final: bool = False, **design_options: Any) -> ControllerDesign:
    """The design of one candidate (:func:`dbbkit.control.design.design` with the parameters).

    Parameters
    ----------
    profile : MachineProfile
        The identified machine.
    params : mapping of str to float
        A value for every name of :meth:`TuningSpace.names`.
    axes : tuple of str
        The axes designed.
    final : bool
        Also compute the design's own CETF margins (the chosen design).
    **design_options
        Further keywords of :func:`dbbkit.control.design.design`.

    Returns
    -------
    ControllerDesign
        The candidate's design.

    Raises
    ------
    DesignError
        The design cannot be made (e.g. an unstable loop).
    """
    kv = {a: float(params[f"kv_{a}_per_s"]) for a in axes}
    opts = dict(design_options)
    if any(ax.friction is not None for ax in profile.axes.values()):
        opts.setdefault("blend_rpm", float(params["nc_blend_rpm"]))
    return design(profile, kv_per_s=kv, ccc_gain=float(params["ccc_gain"]),
                  ddob_cutoff_hz=float(params["ddob_cutoff_hz"]),
                  ddob_order=int(params["ddob_order"]), axes=tuple(axes),
                  check_ccc=final, **opts)


def linear_constraints(profile, des: ControllerDesign, constraints: TuningConstraints, *,
                       noise_fb_mm: Mapping[str, float], noise_vel_rpm: Mapping[str, float],
                       noise_reference_rpm: Mapping[str, float] | None = None,
                       band_cache: dict | None = None) -> dict[str, Any]:
    """Margins, robust stability and noise amplification of a design (no simulation).

    Parameters
    ----------
    profile : MachineProfile
        The identified machine (its models' parameter bands give the robust-stability test).
    des : ControllerDesign
        The candidate design.
    constraints : TuningConstraints
        The limits.
    noise_fb_mm : mapping of str to float
        Recorded position-feedback noise RMS per axis [mm].
    noise_vel_rpm : mapping of str to float
        Recorded velocity noise RMS per axis [rpm].
    noise_reference_rpm : mapping of str to float, optional
        The paper design's standstill velocity-command noise RMS per axis [rpm] (the base
        of ``noise_ratio``); without it the noise is computed but not constrained.
    band_cache : dict, optional
        Cache of the models' frequency bands shared between candidates.

    Returns
    -------
    dict
        ``margins`` (loop -> :class:`~dbbkit.control.margins.LoopMargins` as JSON),
        ``values`` (constraint name -> value), ``limits`` (name -> limit), ``violation``
        (sum of normalised violations, 0 when feasible), ``noise_vcmd_rms_rpm`` per axis.
    """
    from dbbkit.control.lti import DiscreteTF
    from dbbkit.control.margins import axis_loops, design_margins, standstill_vcmd_rms_rpm
    c = constraints
    margins = design_margins(profile, des, delay_samples=c.extra_delay_samples,
                             gain_error=c.gain_error, band_cache=band_cache)
    values: dict[str, float] = {}
    limits: dict[str, tuple[str, float]] = {}
    viol = 0.0
    for name, m in margins.items():
        values[f"{name}.gain_margin_db"] = m.gain_margin_db
        limits[f"{name}.gain_margin_db"] = (">=", c.gain_margin_db)
        values[f"{name}.phase_margin_deg"] = m.phase_margin_deg
        limits[f"{name}.phase_margin_deg"] = (">=", c.phase_margin_deg)
        if not m.stable:
            viol += 10.0 + (m.max_pole_radius - 1.0) * 100.0
        viol += max(0.0, (c.gain_margin_db - m.gain_margin_db) / c.gain_margin_db) \
            if math.isfinite(m.gain_margin_db) else (0.0 if m.gain_margin_db > 0 else 10.0)
        viol += max(0.0, (c.phase_margin_deg - m.phase_margin_deg) / c.phase_margin_deg) \
            if math.isfinite(m.phase_margin_deg) else (0.0 if m.phase_margin_deg > 0 else 10.0)
        if m.robust_peak is not None:
            values[f"{name}.robust_peak"] = m.robust_peak
            limits[f"{name}.robust_peak"] = ("<", c.robust_peak_max)
            viol += max(0.0, m.robust_peak - c.robust_peak_max + 1e-9) * 10.0 \
                if m.robust_peak >= c.robust_peak_max else 0.0
    noise = {}
    for a in des.axes:
        vm = profile.axes[a].velocity_model
        loops = axis_loops(DiscreteTF(np.asarray(vm.num, float), np.asarray(vm.den, float),
                                      profile.sample_period_s), des.axes[a].kp_rpm_per_mm,
                           des.lead_mm, des.axes[a].ddob)
        noise[a] = standstill_vcmd_rms_rpm(loops, noise_fb_mm=noise_fb_mm.get(a, 0.0),
                                           noise_vel_rpm=noise_vel_rpm.get(a, 0.0))
        if noise_reference_rpm is not None and noise_reference_rpm.get(a, 0) > 0:
            ratio = noise[a] / noise_reference_rpm[a]
            values[f"noise_{a}.ratio_to_paper"] = ratio
            limits[f"noise_{a}.ratio_to_paper"] = ("<=", c.noise_ratio)
            viol += max(0.0, ratio - c.noise_ratio) / c.noise_ratio
    return {"margins": {k: m.to_json() for k, m in margins.items()}, "values": values,
            "limits": {k: list(v) for k, v in limits.items()}, "violation": float(viol),
            "noise_vcmd_rms_rpm": noise}


@dataclass(frozen=True)
class OptimisationResult:
    """What :func:`optimise` found.

    Attributes
    ----------
    params : dict of str to float
        The best parameters.
    score : float
        Their score (``PENALTY`` plus the violation when infeasible).
    evaluations : int
        Candidates scored.
    feasible_evaluations : int
        Of those, the feasible ones.
    seconds : float
        Wall time of the search [s].
    converged : bool
        Whether differential evolution reported convergence.
    message : str
        Its message.
    history : tuple of (int, float)
        ``(evaluations so far, best score)`` at every improvement.
    """

    params: dict[str, float]
    score: float
    evaluations: int
    feasible_evaluations: int
    seconds: float
    converged: bool
    message: str
    history: tuple[tuple[int, float], ...] = field(default=())


def optimise(score: Callable[[dict[str, float]], tuple[float, bool]] | None,
             space: TuningSpace, *, maxiter: int = 12, popsize: int = 6, seed: int = 0,
             start: Mapping[str, float] | None = None,
             progress: Callable[[str], None] | None = None,
             progress_every_s: float = 2.0,
             score_batch: Callable[[list[dict[str, float]]], list[tuple[float, bool]]]
             | None = None) -> OptimisationResult:
    """Minimise ``score(params) -> (value, feasible)`` over ``space`` by differential
    evolution (``scipy.optimize.differential_evolution``: ``best1bin``, Latin-hypercube
    initial population of ``popsize`` x number of parameters, the DDOB order integral,
    ``polish=False`` since the score is piecewise constant in the encoder counts).

    ``score_batch(list of params) -> list of (value, feasible)`` instead scores a whole
    generation at once (``vectorized=True``, ``updating='deferred'``), so that the replays
    of all candidates can run in one batched call.

    ``start`` (e.g. the paper design, clipped to the bounds) replaces one member of the
    initial population, so the result is never worse than it when it is feasible.
    ``progress`` receives lines "evaluated N candidates (F feasible), best S".

    Parameters
    ----------
    score : callable or None
        ``score(params) -> (value, feasible)``; None when ``score_batch`` is given.
    space : TuningSpace
        Parameters and bounds.
    maxiter : int
        Generations of differential evolution.
    popsize : int
        Population size per parameter.
    seed : int
        Seed (the search is reproducible).
    start : mapping of str to float, optional
        A starting member of the population.
    progress : callable, optional
        Receives progress lines.
    progress_every_s : float
        Least time between progress lines [s].
    score_batch : callable, optional
        Scores a whole generation at once.

    Returns
    -------
    OptimisationResult
        The best parameters and the search's record.

    Raises
    ------
    DesignError
        Bad bounds; no feasible candidate found.
    """
    from scipy.optimize import differential_evolution
    space.check()
    bounds = space.bounds()
    n = len(bounds)
    count = {"n": 0, "feasible": 0, "best": math.inf, "t_last": 0.0}
    history: list[tuple[int, float]] = []
    t0 = time.perf_counter()

    def note(val: float, ok: bool) -> None:
        count["n"] += 1
        count["feasible"] += int(ok)
        if val < count["best"]:
            count["best"] = val
            history.append((count["n"], float(val)))

    def tick() -> None:
        now = time.perf_counter()
        if progress is not None and now - count["t_last"] >= progress_every_s:
            count["t_last"] = now
            progress(_progress_line(count, now - t0))

    def f(x: np.ndarray) -> float:
        params = space.decode(x)
        try:
            val, ok = score(params)
        except DbbkitError:
            val, ok = PENALTY * 10.0, False
        note(val, ok)
        tick()
        return float(val)

    def fv(xs: np.ndarray) -> np.ndarray:
        res = score_batch([space.decode(x) for x in np.asarray(xs).T])
        for val, ok in res:
            note(val, ok)
        tick()
        return np.array([v for v, _ in res], float)

    if (score is None) == (score_batch is None):
        raise DesignError("give either score or score_batch", field="score")

    rng = np.random.default_rng(seed)
    npop = max(5, int(popsize) * n)
    init = _latin_hypercube(rng, npop, bounds)
    if start is not None:
        x0 = np.clip(space.encode(start), [b[0] for b in bounds], [b[1] for b in bounds])
        init[0] = x0
    if score_batch is not None:
        res = differential_evolution(fv, bounds, maxiter=int(maxiter), popsize=int(popsize),
                                     init=init, seed=int(seed), polish=False, tol=1e-6,
                                     integrality=space.integrality(), updating="deferred",
                                     vectorized=True)
    else:
        res = differential_evolution(f, bounds, maxiter=int(maxiter), popsize=int(popsize),
                                     init=init, seed=int(seed), polish=False, tol=1e-6,
                                     integrality=space.integrality(), updating="immediate")
    secs = time.perf_counter() - t0
    if progress is not None:
        progress(_progress_line(count, secs) + " (done)")
    if not res.fun < PENALTY:
        raise DesignError(f"no candidate met the constraints after {count['n']} evaluations "
                          f"(best violation {res.fun - PENALTY:.3g}): relax the margins "
                          f"(--gain-margin-db, --phase-margin-deg), --limit-factor or the bounds",
                          field="constraints")
    return OptimisationResult(space.decode(res.x), float(res.fun), count["n"],
                              count["feasible"], secs, bool(res.success), str(res.message),
                              tuple(history))


def _progress_line(count: Mapping[str, Any], secs: float) -> str:
    best = count["best"]
    txt = "none feasible yet" if not best < PENALTY else f"best worst-case max contour " \
                                                        f"{best:.3f} um"
    return (f"tune: evaluated {count['n']} candidates ({count['feasible']} feasible) in "
            f"{secs:.1f} s, {txt}")


def _latin_hypercube(rng: np.random.Generator, n: int, bounds) -> np.ndarray:
    d = len(bounds)
    u = (np.argsort(rng.random((n, d)), axis=0) + rng.random((n, d))) / n
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    return lo + u * (hi - lo)
