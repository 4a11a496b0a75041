"""Automatic evaluation arc: ramps and overshoot arcs dropped, 360 deg at constant feed."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit.dbb.arc import find_evaluation_arcs
from dbbkit.errors import AnalysisError

from .synth import CircleCommand, Errors, circle_log


def arcs_of(log, **kw):
    return find_evaluation_arcs(log.t, np.asarray(log["x_cmd"]), np.asarray(log["y_cmd"]),
                                (0.0, 0.0), log.metadata.radius_mm,
                                feed_mm_min=log.metadata.feed_mm_min, **kw)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([-np.pi, np.pi, 0.0, np.pi / 2, -np.pi / 2, 3.0, -3.0, 1e-3]),
                min_size=0, max_size=60),
       st.integers(0, 2 ** 32 - 1))
def test_unwrap_rad_is_numpy_unwrap_bit_for_bit(steps, seed):
    """The fast unwrap equals numpy.unwrap exactly, boundary steps of +-pi included."""
    from dbbkit.dbb.arc import unwrap_rad
    rng = np.random.default_rng(seed)
    p = np.concatenate([np.cumsum(steps), rng.uniform(-np.pi, np.pi, int(rng.integers(0, 50))),
                        np.angle(np.exp(1j * np.cumsum(rng.normal(0, 2.0, 50))))])
    for arr in (p, p[: len(steps)], np.mod(np.cumsum(np.abs(p)), 2 * np.pi) - np.pi):
        a, b = np.unwrap(arr), unwrap_rad(arr)
        assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("direction,start_deg,feed", [("ccw", 0.0, 3000.0), ("cw", 37.0, 3000.0),
                                                      ("ccw", 200.0, 8000.0)])
def test_window_is_one_revolution_at_constant_feed(direction, start_deg, feed):
    log = circle_log(50.0, feed, direction, Errors(), start_deg=start_deg, overshoot_deg=30.0)
    (arc,) = arcs_of(log)
    assert arc.direction == direction and not arc.partial
    step_deg = np.degrees(feed / 60 * 1e-3 / 50.0)
    assert arc.sweep_deg == pytest.approx(360.0, abs=step_deg)
    # centred in the constant-feed run: ramps take half of each 30 deg overshoot arc
    assert arc.start_angle_deg == pytest.approx(start_deg % 360, abs=2 * step_deg + 0.2)
    assert arc.dropped_deg[0] == pytest.approx(arc.dropped_deg[1], abs=2 * step_deg)
    assert arc.feed_mm_min == pytest.approx(feed, rel=1e-3)
    # every sample of the window is at the programmed feed (no ramp inside)
    cmd = CircleCommand(50.0, feed, direction, start_deg=start_deg, overshoot_deg=30.0)
    t = log.t[arc.start:arc.stop]
    speed = np.gradient(cmd.arc_mm(t), t) * 60
    assert np.all(np.abs(speed - feed) < 1e-6 * feed)


def test_less_than_one_revolution_is_an_error_unless_allowed():
    log = circle_log(50.0, 3000.0, "ccw", Errors(), overshoot_deg=20.0)
    n = log.n_samples
    part = log.slice(0, int(n * 0.7))
    with pytest.raises(AnalysisError, match="less than one revolution"):
        arcs_of(part)
    (arc,) = arcs_of(part, allow_partial=True)
    assert arc.partial and 200 < arc.sweep_deg < 360
    assert any("partial arc" in note for note in arc.notes)


def test_too_few_samples():
    log = circle_log(50.0, 3000.0, "ccw", Errors(), sample_period_s=0.18, overshoot_deg=90.0)
    with pytest.raises(AnalysisError, match="too few samples"):
        arcs_of(log)


def test_metadata_feed_not_reached_is_noted():
    log = circle_log(50.0, 3000.0, "ccw", Errors(), metadata={"feed_mm_min": 5000.0})
    (arc,) = arcs_of(log)
    assert arc.feed_mm_min == pytest.approx(3000.0, rel=1e-3)
    assert any("not reached" in note for note in arc.notes)


# ---- real-capture layout: one revolution with the feed ramps inside it -------------------
from dbbkit.dbb.analyze import analyze  # noqa: E402
from dbbkit.dbb.arc import plateau_speed  # noqa: E402

from .synth import ramped_revolution_log  # noqa: E402

REPEATS = (2100, 4000, 5200)
SKIPS = (2101, 4350, 5600)  # a held sample at 2100, a one-sample slip over 4000..4349, ...


def constant_feed_truth_deg(log, cmd, tol=0.01):
    """Angle swept by the exact command over the samples within ``tol`` of the plateau."""
    at = np.abs(cmd.speed_mm_min(log.t) - cmd.v * 60) <= tol * cmd.v * 60
    idx = np.nonzero(at)[0]
    return float(np.degrees(abs(cmd.angle(log.t[idx[-1]]) - cmd.angle(log.t[idx[0]]))))


@pytest.mark.parametrize("radius,feed", [(60.0, 2886.0), (310.0, 14610.0)])
def test_one_revolution_capture_with_ramps_and_glitches(radius, feed):
    """2 s ramps inside one revolution, 6 command glitches, coloured noise, known errors."""
    kw = dict(radius_error_mm=0.005, backlash_x_mm=0.004, noise_mm=0.0003)
    log, cmd = ramped_revolution_log(radius, feed, repeats=REPEATS, skips=SKIPS, **kw)
    clean, _ = ramped_revolution_log(radius, feed, **kw)
    assert log.metadata.feed_mm_min is None  # the nominal feed comes from the commands
    with pytest.raises(AnalysisError, match="less than one revolution"):
        analyze(log)
    r = analyze(log, allow_partial_arc=True).to_json()
    ev = r["iso230_4"]["evaluation"]["ccw"]
    truth = constant_feed_truth_deg(log, cmd)
    assert 265 < cmd.plateau_deg < 272 and truth > cmd.plateau_deg
    assert ev["partial"] and ev["sweep_deg"] == pytest.approx(truth, abs=2.0)
    # the whole constant-feed run is evaluated, not a piece between two glitches
    assert ev["constant_feed_run_deg"] == pytest.approx(ev["sweep_deg"], abs=0.5)
    assert r["circle"]["feed_mm_min"] == pytest.approx(feed, rel=0.01)
    # glitches: count and sample indexes in the notes and in the JSON
    (g,) = r["command_glitches"]
    assert g["repeated"] == list(REPEATS) and g["skipped"] == list(SKIPS) and g["count"] == 6
    note = next(n for n in r["notes"] if "glitch" in n)
    assert "6 recorder glitches" in note and all(str(i) in note for i in REPEATS + SKIPS)
    # the partial-arc note names the window of every figure
    part = next(n for n in r["notes"] if n.startswith("partial arc: every figure"))
    assert all(w in part for w in ("tracking", "contour", "ISO 230-4", "diagnosis",
                                   f"samples {ev['start']}-{ev['stop'] - 1}"))
    # no spike and no number moved by the glitches: same as the glitch-free capture
    rc = analyze(clean, allow_partial_arc=True).to_json()
    assert rc["iso230_4"]["evaluation"]["ccw"]["start"] == ev["start"]
    assert r["contour_um"]["max"] == pytest.approx(rc["contour_um"]["max"], abs=1e-9)
    for axis in ("x", "y"):
        assert r["tracking_um"][axis]["max"] == pytest.approx(rc["tracking_um"][axis]["max"],
                                                              abs=0.01)
    sp, spc = r["diagnosis"]["reversal_spikes"], rc["diagnosis"]["reversal_spikes"]
    assert [(s["angle_deg"], s["significant"]) for s in sp] == \
        [(s["angle_deg"], s["significant"]) for s in spc]
    assert [s["height_um"] for s in sp] == pytest.approx([s["height_um"] for s in spc],
                                                         abs=0.01)
    # the known injected errors are recovered on the partial arc
    d = r["diagnosis"]
    assert d["radius_change_um"]["ccw"] == pytest.approx(5.0, abs=0.7)
    assert d["backlash_um"]["x"] == pytest.approx(4.0, abs=0.7)
    assert abs(d["backlash_um"]["y"]) < 0.5


def test_nominal_feed_is_the_plateau_when_ramps_dominate():
    """Ramps longer than the plateau: the median of the fast samples reads low, the plateau
    does not (the commands are the only feed information: no metadata)."""
    log, cmd = ramped_revolution_log(60.0, 2886.0, ramp_s=6.0, start_deg=0.0)  # 84 deg plateau
    v = np.abs(np.gradient(cmd.arc_mm(log.t), log.t)) * 60.0
    fast = v[v > 0]
    old = float(np.median(fast[fast > 0.5 * np.percentile(fast, 95)]))
    assert old < 0.93 * 2886.0  # the estimator this replaces (7 % low)
    assert plateau_speed(fast) == pytest.approx(2886.0, rel=1e-3)
    r = analyze(log, allow_partial_arc=True).to_json()
    ev = r["iso230_4"]["evaluation"]["ccw"]
    assert r["circle"]["feed_mm_min"] == pytest.approx(2886.0, rel=0.01)
    assert ev["sweep_deg"] == pytest.approx(constant_feed_truth_deg(log, cmd), abs=2.0)


def test_plateau_speed_of_a_ramp_heavy_series():
    v = 14610.0
    speeds = np.concatenate([np.linspace(0.3 * v, 0.985 * v, 6000), np.full(3000, v),
                             np.linspace(0.985 * v, 0.3 * v, 6000)])
    speeds = speeds * (1 + 1e-4 * np.sin(np.arange(speeds.size)))
    assert plateau_speed(speeds) == pytest.approx(v, rel=2e-4)
    with pytest.raises(AnalysisError, match="no commanded motion"):
        plateau_speed(np.zeros(10))


# ---- irregular time stamps: the log's own times, never an assumed period ----------------
def test_jittered_time_stamps_against_truth(tmp_path):
    """Irregular sample instants (random jitter +-15 % and a period drifting 0.9 -> 1.1 ms):
    the log's time stamps are right, the samples are not on a uniform grid. The arc, the
    feed and the vibration frequency must come out as on a regular log; the reader's
    jitter warning reaches the notes."""
    from dbbkit.log.registry import read_log, write_log

    from .synth import ramped_revolution_log
    f_vib, a_vib = 37.0, 0.0015
    log, cmd = ramped_revolution_log(60.0, 2886.0, radius_error_mm=0.005, noise_mm=0.0001,
                                     jitter_s=0.00015, drift=0.1, vibration=(a_vib, f_vib),
                                     metadata={"feed_mm_min": 2886.0})
    steps = np.diff(log.t)
    assert steps.min() < 0.8e-3 and steps.max() > 1.2e-3  # far from uniform
    path = tmp_path / "jitter.csv"
    write_log(log, path)
    back = read_log(path)
    assert any("jitter" in w for w in back.warnings)
    r = analyze(back, allow_partial_arc=True).to_json()
    assert any("jitter" in n for n in r["notes"])
    ev = r["iso230_4"]["evaluation"]["ccw"]
    at = np.abs(cmd.speed_mm_min(log.t) - 2886.0) <= 0.01 * 2886.0
    idx = np.nonzero(at)[0]
    truth = np.degrees(cmd.angle(log.t[idx[-1]]) - cmd.angle(log.t[idx[0]]))
    assert ev["sweep_deg"] == pytest.approx(truth, abs=2.0)
    assert ev["feed_mm_min"] == pytest.approx(2886.0, rel=2e-3)
    vib = r["diagnosis"]["vibration"]
    assert vib["frequency_hz"] == pytest.approx(f_vib, abs=0.3)
    assert vib["amplitude_um"] == pytest.approx(a_vib * 1e3, rel=0.15)
    assert r["diagnosis"]["radius_change_um"]["ccw"] == pytest.approx(5.0, abs=0.3)
    assert any("own time stamps" in n for n in r["notes"])
    # built in memory (no reader, so no reader warning): the analysis warns itself
    r2 = analyze(log, allow_partial_arc=True).to_json()
    assert any("sample-time jitter up to" in n and "own time stamps" in n for n in r2["notes"])
    ev2 = r2["iso230_4"]["evaluation"]["ccw"]
    assert (ev2["start"], ev2["stop"]) == (ev["start"], ev["stop"])


@pytest.mark.parametrize("kind", ["normal", "ties", "constant", "sorted", "half", "nan"])
@pytest.mark.parametrize("n", [16384, 20001, 300000])
def test_median_is_numpy_median_exactly(kind, n):
    """The bracketed selection gives numpy's median bit for bit (even and odd sizes, ties,
    a constant, a sorted input, half the values equal; NaN propagates)."""
    from dbbkit.dbb.arc import _median
    rng = np.random.default_rng(n)
    x = {"normal": lambda: rng.normal(size=n),
         "ties": lambda: np.round(rng.normal(size=n), 2),
         "constant": lambda: np.full(n, 0.3),
         "sorted": lambda: np.sort(rng.random(n)),
         "half": lambda: np.concatenate([np.full(n // 2, 1.0), rng.random(n - n // 2)]),
         "nan": lambda: np.where(np.arange(n) == 7, np.nan, rng.random(n))}[kind]()
    want = float(np.median(x))
    got = _median(x)
    assert got == want or (np.isnan(got) and np.isnan(want))


def test_runs_are_the_true_runs():
    """Start and stop of every True run, against a direct scan (empty, all, none, edges)."""
    from dbbkit.dbb.arc import _runs
    rng = np.random.default_rng(3)
    for n in list(range(0, 6)) + [50] * 200:
        mask = rng.random(n) < rng.random()
        want, start = [], None
        for i, m in enumerate(list(mask) + [False]):
            if m and start is None:
                start = i
            elif not m and start is not None:
                want.append((start, i))
                start = None
        assert _runs(mask) == want
