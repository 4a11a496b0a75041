"""Fast objective replays and prediction intervals (what the tuner and the replay share).

A :class:`ReplayCase` holds what every replay of one recorded test shares: the prepared
reference, the identified plant with the recording's feedback quantum, the CCC geometry,
the evaluation window and commanded path of the analysis, and the recording's actuator
maxima and feedback noise (built by :func:`dbbkit.sim.replay_case.replay_case`).
:func:`objective_metrics` replays one design in the closed-loop kernel and computes only the
metrics the tuner needs (contour max/RMS, tracking max/RMS per axis, velocity-command and
current maxima per axis) on exactly the samples and path the full analysis uses (a test
checks they agree to 1e-9 um).

Prediction intervals (:func:`predict_intervals`): the design is replayed on ``n_draws``
plants whose velocity-model parameters are drawn from the ARX covariance and whose
Coulomb + viscous friction is drawn from its fit covariance (both stored in the profile
by ``dbbkit identify``; :func:`draw_plants`), each with a random phase of the feedback
quantiser (the true position of the machine relative to the encoder grid is unknown: the
reference and start are shifted by a uniform fraction of a count per axis) and its own
measurement-noise seed. ``ci95 = [2.5 %, 97.5 %]`` percentiles of each metric over the
draws, widened to include the nominal prediction, then on each side by ``model_error_um``
when the caller has one (docs/tuning.md).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dbbkit.control.design import ControllerDesign
from dbbkit.ident.profile import MachineProfile
from dbbkit.log.model import ServoLog
from dbbkit.sim.machine import CoulombViscousFriction, PlantModel
from dbbkit.sim.simulate import FULL, run_closed_loop

__all__ = ["ReplayCase", "objective_metrics", "draw_plants", "predict_intervals",
           "OBJECTIVE_METRICS", "objective_metric_names"]

MM_TO_UM = 1000.0


def objective_metric_names(axes: Sequence[str]) -> list[str]:
    """The names of the objective metrics for ``axes``, in the order the tuner reports them.

    Parameters
    ----------
    axes : sequence of str
        The replayed axes.

    Returns
    -------
    list of str
        ``tracking_<a>_max_um``, ``tracking_<a>_rms_um`` per axis, ``contour_max_um``,
        ``contour_rms_um``, then ``vcmd_<a>_max_rpm``, ``cur_<a>_max`` per axis.
    """
    out = []
    for a in axes:
        out += [f"tracking_{a}_max_um", f"tracking_{a}_rms_um"]
    out += ["contour_max_um", "contour_rms_um"]
    for a in axes:
        out += [f"vcmd_{a}_max_rpm", f"cur_{a}_max"]
    return out


OBJECTIVE_METRICS = tuple(objective_metric_names(("x", "y")))


@dataclass(frozen=True, eq=False)
class ReplayCase:
    """Everything the replays of one recorded test share (module docstring).

    Built by :func:`dbbkit.sim.replay.replay_case`.

    Attributes
    ----------
    name : str
        The recorded log's name.
    log : ServoLog
        The recording.
    axes : tuple of str
        The two replayed axes (those of the profile in the test's plane).
    reference : dict of str to numpy.ndarray
        Prepared reference position per axis [mm].
    plant : PlantModel
        The identified plant, with the recording's feedback quantum.
    metadata : dict
        Metadata of the replayed logs (``source = dbbkit-tune``, ``replay_of``).
    geometry : PathGeometry
        CCC geometry of the reference.
    window : numpy.ndarray of bool
        Samples the analysis evaluates.
    path : object
        The commanded-path model the analysis measures the contour error to.
    recorded_max : dict of str to float
        ``vcmd_<a>`` [rpm] and ``cur_<a>`` [torque unit] maxima of the recording.
    noise_fb_mm : dict of str to float
        Feedback noise RMS per axis [mm].
    noise_vel_rpm : dict of str to float
        Velocity noise RMS per axis [rpm].
    feed_mm_min : float or None
        The test's feed [mm/min].
    direction : str or None
        The test's direction.
    quantum_mm : float
        Feedback quantum (encoder count) [mm]; 0 when unknown.
    """

    name: str
    log: ServoLog
    axes: tuple[str, ...]
    reference: dict[str, np.ndarray]
    plant: PlantModel
    metadata: dict[str, Any]
    geometry: Any
    window: np.ndarray
    path: Any
    recorded_max: dict[str, float]
    noise_fb_mm: dict[str, float]
    noise_vel_rpm: dict[str, float]
    feed_mm_min: float | None
    direction: str | None
    quantum_mm: float

    @property
    def label(self) -> str:
        """The case in words: name, feed and direction (``"circle.mcap F3000 CCW"``)."""
        f = "" if self.feed_mm_min is None else f"F{self.feed_mm_min:g}"
        d = (self.direction or "").upper()
        return " ".join(x for x in (self.name, f, d) if x)


def objective_metrics(case: ReplayCase, des: ControllerDesign, *, controller: str = FULL,
                      plant: PlantModel | None = None, offset_mm: Mapping[str, float] | None
                      = None, seed: int = 0) -> dict[str, float]:
    """Replay ``des`` on the case's plant (or ``plant``) and compute the objective metrics.

    Module docstring; the metrics are those of :func:`objective_metric_names`.

    Parameters
    ----------
    case : ReplayCase
        The recorded test.
    des : ControllerDesign
        The design replayed.
    controller : str
        The controller configuration (default the full integrated controller).
    plant : PlantModel, optional
        Another plant (e.g. a draw of :func:`draw_plants`).
    offset_mm : mapping of str to float, optional
        Shift of the machine against the encoder grid per axis [mm] (the errors are
        computed back in the commanded frame).
    seed : int
        Measurement-noise seed.

    Returns
    -------
    dict of str to float
        Errors in µm, ``vcmd_<a>_max_rpm`` in rpm, ``cur_<a>_max`` in the friction model's
        torque unit.
    """
    pl = case.plant if plant is None else plant
    off = {a: 0.0 for a in case.axes} if offset_mm is None else dict(offset_mm)
    ref = {a: case.reference[a] + off.get(a, 0.0) for a in case.axes}
    sim = run_closed_loop(pl, des, controller, ref, metadata=None, seed=seed,
                          geometry=case.geometry)
    return _metrics_of(case, off, {a: np.asarray(sim[f"{a}_fb"]) for a in case.axes},
                       {a: float(np.max(np.abs(sim[f"{a}_vcmd"]))) for a in case.axes},
                       {a: float(np.max(np.abs(sim[f"{a}_cur"]))) for a in case.axes})


def _metrics_of(case: ReplayCase, off: Mapping[str, float], fb_mm: Mapping[str, np.ndarray],
                vcmd_max: Mapping[str, float], cur_max: Mapping[str, float]
                ) -> dict[str, float]:
    """:func:`objective_metrics` of one replay from its feedback (in the shifted frame) and
    its actuator maxima."""
    w = case.window
    out: dict[str, float] = {}
    fb = {}
    for a in case.axes:
        fb[a] = fb_mm[a] - off.get(a, 0.0)
        e = (case.reference[a] - fb[a])[w] * MM_TO_UM
        out[f"tracking_{a}_max_um"] = float(np.max(np.abs(e)))
        out[f"tracking_{a}_rms_um"] = float(np.sqrt(np.mean(e * e)))
    ce = case.path.contour_error_mm(fb[case.axes[0]], fb[case.axes[1]])[w] * MM_TO_UM
    out["contour_max_um"] = float(np.max(np.abs(ce)))
    out["contour_rms_um"] = float(np.sqrt(np.mean(ce * ce)))
    for a in case.axes:
        out[f"vcmd_{a}_max_rpm"] = float(vcmd_max[a])
        out[f"cur_{a}_max"] = float(cur_max[a])
    return out


def _objective_metrics_batch(case: ReplayCase, des: ControllerDesign, controller: str,
                             jobs: Sequence[tuple[PlantModel, Mapping[str, float], int]]
                             ) -> list[dict[str, float]]:
    """:func:`objective_metrics` of ``(plant, offset_mm, seed)`` jobs, all replayed in one
    call of the batched kernel (:func:`dbbkit.sim.kernel.closed_loop_batch`, whose runs
    give the numbers of their own single runs)."""
    from dbbkit.sim.kernel import closed_loop_batch
    from dbbkit.sim.simulate import kernel_inputs

    runs = []
    for pl, off, seed in jobs:       # no memo: the references (and so NC's torque) differ
        ref = {a: case.reference[a] + off.get(a, 0.0) for a in case.axes}
        inp = kernel_inputs(pl, des, controller, ref, metadata=None, seed=seed,
                            geometry=case.geometry)
        runs.append(inp.args)
    axes = [a for a in ("x", "y", "z") if a in case.axes]
    fb, vmax, cmax = closed_loop_batch(runs)
    return [_metrics_of(case, off, {a: fb[k, i] for i, a in enumerate(axes)},
                        {a: vmax[k, i] for i, a in enumerate(axes)},
                        {a: cmax[k, i] for i, a in enumerate(axes)})
            for k, (_, off, _) in enumerate(jobs)]


# ---- draws of the identified plant -------------------------------------------------------
def draw_plants(profile: MachineProfile, plant: PlantModel, n_draws: int, *, seed: int = 0
                ) -> list[PlantModel]:
    """``n_draws`` plants with the profile's parameter uncertainty (module docstring).

    Velocity models are drawn from ``velocity_model.coef_cov``, Coulomb + viscous friction
    from ``friction_coulomb_viscous.<side>.cov``; axes without a covariance keep their model.

    Parameters
    ----------
    profile : MachineProfile
        The identified machine, with its covariances.
    plant : PlantModel
        The nominal plant.
    n_draws : int
        Plants wanted.
    seed : int
        Seed of the random generator.

    Returns
    -------
    list of PlantModel
        The drawn plants.
    """
    from dbbkit.ident.arx import draw_parameters
    rng = np.random.default_rng([int(seed), 7])
    per_axis: dict[str, list] = {}
    for a, ap in plant.axes.items():
        vm = profile.axes[a].velocity_model if a in profile.axes else None
        cov = None if vm is None else vm.coef_cov
        if cov is not None:
            per_axis[a] = draw_parameters(vm.num, vm.den, int(vm.delay), cov, n_draws,
                                          seed=int(rng.integers(2 ** 31)))
        else:
            per_axis[a] = []
    out = []
    for k in range(n_draws):
        axes = {}
        for a, ap in plant.axes.items():
            changes: dict[str, Any] = {}
            if k < len(per_axis[a]):
                num, den = per_axis[a][k]
                changes["velocity_num"] = tuple(float(c) for c in num)
                changes["velocity_den"] = tuple(float(c) for c in den)
            cv = (profile.axes[a].friction_coulomb_viscous
                  if a in profile.axes else None)
            fr = ap.friction
            if cv is not None and cv.positive.cov is not None and cv.negative.cov is not None:
                d = {}
                for side in ("positive", "negative"):
                    c = np.asarray(getattr(cv, side).cov, float)
                    if np.all(np.isfinite(c)):
                        dfc, db = rng.multivariate_normal([0.0, 0.0], 0.5 * (c + c.T),
                                                          method="eigh")
                    else:
                        dfc = db = 0.0
                    d[side] = (float(dfc), float(db))
                # the positive side's Coulomb level is +Fc, the negative side's -Fc
                fr = CoulombViscousFriction(fr.coulomb_pos + d["positive"][0],
                                            fr.viscous_pos + d["positive"][1],
                                            fr.coulomb_neg - d["negative"][0],
                                            fr.viscous_neg + d["negative"][1])
                changes["friction"] = fr
            axes[a] = replace(ap, **changes) if changes else ap
        out.append(replace(plant, axes=axes))
    return out


def predict_intervals(case: ReplayCase, des: ControllerDesign, profile: MachineProfile, *,
                      controller: str = FULL, n_draws: int = 16, seed: int = 0,
                      model_error_um: Mapping[str, float] | None = None,
                      plants: Sequence[PlantModel] | None = None
                      ) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Nominal objective metrics and their ``ci95`` (module docstring).

    Parameters
    ----------
    case : ReplayCase
        The recorded test.
    des : ControllerDesign
        The design replayed.
    profile : MachineProfile
        The identified machine (covariances of the draws).
    controller : str
        The controller configuration.
    n_draws : int
        Plant draws.
    seed : int
        Seed of the draws, quantiser phases and noise.
    model_error_um : mapping of str to float, optional
        Metric -> model error [µm] by which each side of the interval is widened.
    plants : sequence of PlantModel, optional
        Draws already made (default :func:`draw_plants`).

    Returns
    -------
    nominal : dict of str to float
        Metric -> nominal prediction (units as :func:`objective_metrics`).
    ci95 : dict of str to list of float
        Metric -> ``[lo, hi]``.
    """
    draws = list(plants) if plants is not None else draw_plants(profile, case.plant, n_draws,
                                                                seed=seed)
    rng = np.random.default_rng([int(seed), 11])
    q = case.quantum_mm
    jobs = [(case.plant, {a: 0.0 for a in case.axes}, 0)]        # the nominal prediction
    for k, pl in enumerate(draws):
        off = {a: float(rng.uniform(-0.5, 0.5)) * q for a in case.axes} if q > 0 else None
        jobs.append((pl, {a: 0.0 for a in case.axes} if off is None else off, seed + 1 + k))
    nominal, *per_draw = _objective_metrics_batch(case, des, controller, jobs)
    vals: dict[str, list[float]] = {m: [] for m in nominal}
    for m in per_draw:
        for key, v in m.items():
            vals[key].append(v)
    ci: dict[str, list[float]] = {}
    extra = dict(model_error_um or {})
    for key, v in vals.items():
        arr = np.asarray(v, float)
        if arr.size:
            lo, hi = np.percentile(arr, [2.5, 97.5])
        else:
            lo = hi = nominal[key]
        lo, hi = min(lo, nominal[key]), max(hi, nominal[key])
        pad = float(extra.get(key, 0.0))
        ci[key] = [float(max(lo - pad, 0.0)), float(hi + pad)]
    return nominal, ci
