"""A synthetic ballbar test seen by both instruments, with known injected truth.

One motion (machine clock ``tau``): the machine waits at ``R + feed_in_mm`` beside the
first lead-in, feeds radially in, runs each direction (lead-in, data, lead-out arcs at
constant feed, trapezoidal ramps of ``accel_s`` inside the lead arcs), pauses between
directions, feeds radially out and waits. The motion is evaluated on a 10 kHz grid.

* **Servo errors** (both instruments see them): each axis follows its command with a
  pure delay (``tau_x_s``, ``tau_y_s``: servo mismatch ``tau_x - tau_y``), a reversal spike
  of peak ``h``, ``(1 - exp(-u/(w/8))) exp(-u/w)`` with ``u = tau - tau_r``, outward along
  the axis after each of its reversals (friction: it rises over a few ms), and a
  small vibration of x (37 Hz). The encoder log holds command and this feedback.
* **Outside-loop errors** (only the ballbar sees them), as in :mod:`dbbkit.dbb.diagnosis`:
  ``x_t = (1 + kx) x + alpha y - bx/2 sign(xdot)``, ``y_t = (1 + ky) y - by/2 sign(ydot)``
  (scale of encoder against table, squareness, mechanical backlash; ``xdot`` the
  encoder's velocity, without the vibration, so the lost motion is taken up when the
  motor reverses; the signs held through standstill).
* **Instruments**: the ballbar samples ``|p_t| - R`` at 1 kHz on its own clock ``t_b =
  tau + capture_lead_s``, plus a reading offset and coloured noise (AR(1)); the encoder
  log(s) sample at ``encoder_rate_hz`` on their own clocks, quantised to 0.1 µm; the
  ballbar's clock may run ``clock_ppm`` fast (``t_b = (tau + capture_lead_s)(1 + ppm)``).

The truth of every clock offset (capture time minus log time) is returned.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dbbkit.log.formats.qc20 import write_capture
from dbbkit.log.model import Metadata, ServoLog

FINE_HZ = 10000.0


@dataclass(frozen=True)
class Truth:
    radius_mm: float = 50.0
    feed_mm_min: float = 3000.0
    directions: tuple[str, ...] = ("ccw", "cw")
    lead_deg: float = 20.0
    data_deg: float = 360.0
    start_deg: float = 0.0
    pause_s: float = 1.0
    accel_s: float = 0.05
    feed_in_mm: float = 1.0
    feed_in_s: float = 0.1
    still_s: float = 0.6
    # servo (inside the loop)
    tau_x_s: float = 0.0030
    tau_y_s: float = 0.0022
    spike_x_um: float = 8.0
    spike_y_um: float = 6.0
    spike_width_deg: float = 3.0
    vibration_um: float = 0.2
    # outside the loop
    kx: float = 30e-6
    ky: float = -10e-6
    alpha_rad: float = 60e-6
    backlash_x_um: float = 5.0
    backlash_y_um: float = 3.0
    # instruments
    capture_lead_s: float = 1.8373
    clock_ppm: float = 0.0  # the ballbar's clock runs this much fast
    reading_offset_um: float = 12.3
    ballbar_noise_um: float = 0.1
    encoder_quantum_um: float = 0.1
    encoder_rate_hz: float = 2000.0
    seed: int = 0

    @property
    def servo_mismatch_ms(self) -> float:
        return (self.tau_x_s - self.tau_y_s) * 1e3

    @property
    def scale_mismatch_ppm(self) -> float:
        return (self.kx - self.ky) * 1e6

    @property
    def squareness_urad(self) -> float:
        return self.alpha_rad * 1e6


@dataclass
class Motion:
    tau: np.ndarray
    x_cmd: np.ndarray
    y_cmd: np.ndarray
    x_fb: np.ndarray
    y_fb: np.ndarray
    x_true: np.ndarray
    y_true: np.ndarray
    runs: dict = field(default_factory=dict)  # direction -> (tau_start, tau_end)


def _trapezoid(tt: np.ndarray, length: float, v: float, ta: float) -> np.ndarray:
    """Arc length along a trapezoidal move of ``length`` at speed ``v``, ramps of ``ta``."""
    acc = v / ta
    total = length / v + ta
    tt = np.clip(tt, 0.0, total)
    s = np.where(tt < ta, 0.5 * acc * tt ** 2, 0.5 * v * ta + v * (tt - ta))
    t3 = tt - (total - ta)
    return np.where(t3 > 0, length - 0.5 * acc * (ta - t3) ** 2, s)


def motion(tr: Truth) -> Motion:
    r = tr.radius_mm
    v = tr.feed_mm_min / 60.0
    length = math.radians(2 * tr.lead_deg + tr.data_deg) * r
    t_dir = length / v + tr.accel_s
    tau_end = 2 * tr.still_s + 2 * tr.feed_in_s + len(tr.directions) * t_dir + \
        (len(tr.directions) - 1) * tr.pause_s
    tau = np.arange(int(tau_end * FINE_HZ) + 1) / FINE_HZ

    def command(tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rho = np.full(tq.size, r)
        phi = np.zeros(tq.size)
        t0 = tr.still_s
        first = tr.directions[0]
        s0 = 1.0 if first == "ccw" else -1.0
        phi_start = math.radians(tr.start_deg) - s0 * math.radians(tr.lead_deg)
        # before and during the feed-in
        u = np.clip((tq - t0) / tr.feed_in_s, 0, 1)
        m = tq < t0 + tr.feed_in_s
        rho[m] = r + tr.feed_in_mm * 0.5 * (1 + np.cos(np.pi * u[m]))
        phi[m] = phi_start
        t = t0 + tr.feed_in_s
        phi_end = phi_start
        for k, d in enumerate(tr.directions):
            s = 1.0 if d == "ccw" else -1.0
            p0 = math.radians(tr.start_deg) - s * math.radians(tr.lead_deg)
            m = tq >= t
            phi[m] = p0 + s * _trapezoid(tq[m] - t, length, v, tr.accel_s) / r
            phi_end = p0 + s * length / r
            t += t_dir + (tr.pause_s if k + 1 < len(tr.directions) else 0.0)
        m = tq >= t
        u = np.clip((tq - t) / tr.feed_in_s, 0, 1)
        rho[m] = r + tr.feed_in_mm * 0.5 * (1 - np.cos(np.pi * u[m]))
        phi[m] = phi_end
        return rho * np.cos(phi), rho * np.sin(phi)

    runs = {}
    t = tr.still_s + tr.feed_in_s
    for d in tr.directions:
        runs[d] = (t, t + t_dir)
        t += t_dir + tr.pause_s
    xc, yc = command(tau)
    xl, _ = command(tau - tr.tau_x_s)
    _, yl = command(tau - tr.tau_y_s)

    def held_sign(vel: np.ndarray) -> np.ndarray:
        sg = np.sign(np.where(np.abs(vel) > 1e-9, vel, 0.0))
        idx = np.where(sg != 0, np.arange(sg.size), 0)
        np.maximum.accumulate(idx, out=idx)
        out = sg[idx]
        first = np.flatnonzero(sg)
        if first.size:
            out[:first[0]] = sg[first[0]]
        return out
    sx = held_sign(np.gradient(xl))
    sy = held_sign(np.gradient(yl))
    x = xl.copy()
    y = yl.copy()
    w_s = math.radians(tr.spike_width_deg) * r / v
    rise_s = w_s / 8
    shape_t = np.arange(0, 10 * w_s, 1 / FINE_HZ)
    peak = float(np.max((1 - np.exp(-shape_t / rise_s)) * np.exp(-shape_t / w_s)))
    for amp, sg, arr, pos in ((tr.spike_x_um, sx, x, xl), (tr.spike_y_um, sy, y, yl)):
        rev = np.flatnonzero(np.diff(sg) != 0) + 1
        for i in rev:
            dt = tau[i:] - tau[i]
            bump = (1 - np.exp(-dt / rise_s)) * np.exp(-dt / w_s) / peak
            arr[i:] += amp * 1e-3 * bump * np.sign(pos[i])
    # the table's lost motion is taken up when the motor (the encoder) reverses
    mx, my = held_sign(np.gradient(x)), held_sign(np.gradient(y))
    x += tr.vibration_um * 1e-3 * np.sin(2 * np.pi * 37.0 * tau)
    xt = (1 + tr.kx) * x + tr.alpha_rad * y - 0.5 * tr.backlash_x_um * 1e-3 * mx
    yt = (1 + tr.ky) * y - 0.5 * tr.backlash_y_um * 1e-3 * my
    return Motion(tau, xc, yc, x, y, xt, yt, runs)


def write_ballbar(tr: Truth, mot: Motion, folder: Path, *, extra_s: float = 0.0,
                  cut_start_s: float = 0.0) -> Path:
    """The capture of ``mot`` in the QC20-W layout; ``cut_start_s`` drops its beginning."""
    rng = np.random.default_rng(tr.seed + 100)
    t_b = np.arange(int((mot.tau[-1] + tr.capture_lead_s + extra_s) * 1000)) / 1000.0
    tau = t_b / (1 + tr.clock_ppm * 1e-6) - tr.capture_lead_s
    tq = np.clip(tau, 0, mot.tau[-1])
    xt = np.interp(tq, mot.tau, mot.x_true)
    yt = np.interp(tq, mot.tau, mot.y_true)
    dl = (np.hypot(xt, yt) - tr.radius_mm) * 1e3 + tr.reading_offset_um
    e = rng.normal(0, tr.ballbar_noise_um, t_b.size)
    ar = np.empty_like(e)
    acc = 0.0
    for i, v in enumerate(e):  # AR(1), phi 0.8: coloured noise
        acc = 0.8 * acc + 0.6 * v
        ar[i] = acc
    dl = dl + ar
    first = int(round(cut_start_s * 1000))
    return write_capture(folder, dl[first:], first_index=first)


def encoder_logs(tr: Truth, mot: Motion, *, one_log: bool = True,
                 origins: tuple[float, ...] = (0.25, 0.0)) -> tuple[list[ServoLog], list[float]]:
    """The encoder log(s) and each log's true offset (capture time - log time)."""
    rng = np.random.default_rng(tr.seed + 200)
    q = tr.encoder_quantum_um * 1e-3
    if one_log:
        spans = [(origins[0], mot.tau[-1] - 0.2, None)]
    else:
        spans = [(mot.runs[d][0] - 0.3, mot.runs[d][1] + 0.3, d) for d in tr.directions]
    logs, offsets = [], []
    for k, (a, b, d) in enumerate(spans):
        t_log = np.arange(int((b - a) * tr.encoder_rate_hz)) / tr.encoder_rate_hz
        tau = t_log + a
        cols = {"t": t_log}
        for name, arr in (("x_cmd", mot.x_cmd), ("y_cmd", mot.y_cmd), ("x_fb", mot.x_fb),
                          ("y_fb", mot.y_fb)):
            val = np.interp(tau, mot.tau, arr)
            if name.endswith("_fb"):
                val = np.round((val + rng.normal(0, 0.03e-3, val.size)) / q) * q
            cols[name] = val
        md = {"sample_period_s": 1.0 / tr.encoder_rate_hz, "test": "circle",
              "feed_mm_min": tr.feed_mm_min, "radius_mm": tr.radius_mm, "center_x_mm": 0.0,
              "center_y_mm": 0.0, "feedback": "encoder", "machine": "synthetic",
              "controller": "P+VFF"}
        if d is not None:
            md["direction"] = d
        logs.append(ServoLog(columns=cols, metadata=Metadata.from_mapping(md),
                             source_path=f"encoder_{d or 'all'}.csv"))
        offsets.append(tr.capture_lead_s + a)
    return logs, offsets


def true_offset_s(tr: Truth, mot: Motion, direction: str, log_origin_s: float) -> float:
    """Capture time minus log time at the middle of ``direction``'s run (clock drift in)."""
    a, b = mot.runs[direction]
    tau = 0.5 * (a + b)
    return (tau + tr.capture_lead_s) * (1 + tr.clock_ppm * 1e-6) - (tau - log_origin_s)


def description_toml(tr: Truth, path: Path, **override) -> Path:
    vals = {"radius_mm": tr.radius_mm, "feed_mm_min": tr.feed_mm_min,
            "directions": list(tr.directions), "lead_in_deg": tr.lead_deg,
            "data_deg": tr.data_deg, "lead_out_deg": tr.lead_deg, "start_deg": tr.start_deg,
            "pause_s": tr.pause_s}
    vals.update(override)
    lines = []
    for k, v in vals.items():
        if isinstance(v, list):
            lines.append(f"{k} = [{', '.join(repr(x).replace(chr(39), chr(34)) for x in v)}]")
        elif isinstance(v, str):
            lines.append(f'{k} = "{v}"')
        else:
            lines.append(f"{k} = {float(v)!r}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def main() -> None:
    """Print truth against what fusion recovers, for a few scenarios (a few seconds each):
    ``PYTHONPATH=. python tests/dbb/fusion_synth.py``."""
    import tempfile
    import time

    from dbbkit.dbb.fusion import fuse
    from dbbkit.log.ballbar import load_ballbar_test
    from dbbkit.log.ballbar_capture import read_capture
    cases = [("2 dir, one log 0.5 kHz", Truth(encoder_rate_hz=500.0), True),
             ("2 dir, one log 2 kHz", Truth(encoder_rate_hz=2000.0), True),
             ("2 dir, a log per dir 2 kHz", Truth(encoder_rate_hz=2000.0), False),
             ("1 dir (cw), 0.5 kHz", Truth(directions=("cw",), encoder_rate_hz=500.0), True),
             ("2 dir, clock +150 ppm", Truth(clock_ppm=150.0, encoder_rate_hz=500.0), True)]
    print(f"{'case':<28}{'offset err ms':>14}{'sq urad':>9}{'scale ppm':>10}{'bx um':>7}"
          f"{'by um':>7}{'servo ms':>9}{'out servo':>10}{'fuse s':>8}")
    for name, tr, one in cases:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            mot = motion(tr)
            write_ballbar(tr, mot, folder)
            test = load_ballbar_test(description_toml(tr, folder / "test.toml"))
            logs, _ = encoder_logs(tr, mot, one_log=one)
            t0 = time.perf_counter()
            res = fuse(read_capture(folder / "ballbar.csv"), test, logs)
            dt = time.perf_counter() - t0
        origins = [0.25] if one else [mot.runs[d][0] - 0.3 for d in tr.directions]
        errs = []
        for a, origin in zip(res.alignments, origins):
            for d in a.directions:
                errs.append(abs(a.offset_for(d) - true_offset_s(tr, mot, d, origin)) * 1e3)
        o, i = res.outside_loop, res.inside_loop
        osv = o["servo_mismatch_ms"]
        print(f"{name:<28}{max(errs):>14.3f}{o['squareness_urad']:>9.2f}"
              f"{o['scale_mismatch_ppm']:>10.2f}{o['backlash_um']['x']:>7.3f}"
              f"{o['backlash_um']['y']:>7.3f}{i['servo_mismatch_ms']:>9.4f}"
              f"{'-' if osv is None else format(osv, '.4f'):>10}{dt:>8.2f}")
    t = Truth()
    print(f"{'truth':<28}{'':>14}{t.squareness_urad:>9.2f}{t.scale_mismatch_ppm:>10.2f}"
          f"{t.backlash_x_um:>7.3f}{t.backlash_y_um:>7.3f}{t.servo_mismatch_ms:>9.4f}"
          f"{0.0:>10.4f}")


if __name__ == "__main__":
    main()
