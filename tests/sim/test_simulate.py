"""paper-vmc against NOTES.md 3.2: neighbourhood of the table and the paper's directions."""
import functools

import numpy as np
import pytest

from dbbkit.errors import SimulationError
from dbbkit.sim.machine import paper_vmc
from dbbkit.sim.simulate import CONFIGURATIONS, FULL, design_for, parse_controller, simulate

CASES = [(50, 1000), (50, 3000), (50, 5000), (50, 8000), (150, 8000)]


def circle_metrics_um(log):
    """Max |tracking error| per axis and max |contour error| (|p| - R, NOTES.md 3.1 item 16)
    over the one revolution at constant feed named by the log's eval window."""
    md = log.metadata
    t = log.t
    m = (t >= float(md.extra["eval_start_s"])) & (t <= float(md.extra["eval_stop_s"]))
    x = log["x_fb"][m] - md.center_x_mm
    y = log["y_fb"][m] - md.center_y_mm
    contour = (np.hypot(x, y) - md.radius_mm) * 1e3
    tx = np.abs(log.tracking_error_mm("x")[m]).max() * 1e3
    ty = np.abs(log.tracking_error_mm("y")[m]).max() * 1e3
    return max(tx, ty), np.abs(contour).max()


@functools.lru_cache(maxsize=None)
def _table(name: str):
    plant = paper_vmc()
    des = design_for(plant.profile, name)
    out = {}
    for r, f in CASES:
        for c in CONFIGURATIONS:
            log = simulate(plant, feed_mm_min=f, radius_mm=r, controller=c, design=des)
            out[(r, f, c)] = circle_metrics_um(log)
    return name, out


@pytest.fixture(scope="module", params=["auto", "paper-printed"])
def table(request):
    return _table(request.param)


@pytest.fixture(scope="module")
def printed_table():
    return _table("paper-printed")


@pytest.mark.parametrize("case", CASES)
def test_paper_directions_hold_at_every_feed(table, case):
    _, res = table
    r, f = case
    track = {c: res[(r, f, c)][0] for c in CONFIGURATIONS}
    cont = {c: res[(r, f, c)][1] for c in CONFIGURATIONS}
    assert track["P"] >= 10 * track["P+ZPETC"]                  # ZPETC: >= 10x tracking
    assert cont["P+ZPETC+DDOB"] < cont["P+ZPETC"]               # DDOB cuts contouring error
    assert cont[FULL] < cont["P+VFF"]                           # full beats P+VFF
    if case in ((50, 3000), (150, 8000)):
        assert cont[FULL] == min(cont.values())                 # and is the best of all


def test_printed_design_lands_near_notes_table(printed_table):
    """NOTES.md 3.2 (printed ZPETC; its runs had no quantisation, ours have 1 um)."""
    _, res = printed_table
    notes = {(50, 3000, "P"): 57.49, (50, 3000, "P+ZPETC"): 45.62,
             (50, 3000, "P+ZPETC+DDOB"): 19.00, (50, 3000, "P+ZPETC+DDOB+CCC"): 16.07,
             (50, 3000, FULL): 4.18, (50, 3000, "P+VFF"): 44.39,
             (50, 1000, FULL): 10.42, (50, 8000, "P+ZPETC+DDOB+CCC"): 13.86,
             (150, 8000, FULL): 6.00, (150, 8000, "P+VFF"): 57.11}
    for key, expected in notes.items():
        got = res[key][1]
        assert abs(got - expected) <= max(1.0, 0.12 * expected), (key, got, expected)
    assert 25 < res[(50, 3000, "P")][0] / res[(50, 3000, "P+ZPETC")][0] < 40  # NOTES: 31


def test_friction_free_zpetc_tracks_below_one_micrometre():
    plant = paper_vmc(encoder_resolution_mm=0.0).without_friction()
    log = simulate(plant, feed_mm_min=3000, radius_mm=50, controller="P+ZPETC")
    assert circle_metrics_um(log)[0] < 1.0


def test_ccc_halves_friction_free_radial_error():
    """NOTES.md pitfall 7: friction-free P+ZPETC 4.2 um -> 1.8 um with CCC (printed ZPETC)."""
    plant = paper_vmc(encoder_resolution_mm=0.0).without_friction()
    b = circle_metrics_um(simulate(plant, controller="P+ZPETC", design="paper-printed"))[1]
    d = circle_metrics_um(simulate(plant, controller="P+ZPETC+CCC", design="paper-printed"))[1]
    assert b == pytest.approx(4.2, abs=0.4)
    assert d == pytest.approx(1.8, abs=0.3)
    assert d < 0.5 * b


def test_same_seed_same_log_and_noise_is_seeded():
    kw = dict(controller="P+VFF", feed_mm_min=8000, radius_mm=20,
              plant_options={"noise_fb_mm": 2e-4, "noise_vel_rpm": 0.5, "noise_cur": 0.01})
    a, b, c = (simulate(seed=s, **kw) for s in (7, 7, 8))
    for name in a.columns:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["x_fb"], c["x_fb"])
    assert a.metadata.extra["seed"] == "7"


def test_metadata_is_complete():
    log = simulate(radius_mm=20, feed_mm_min=6000, direction="cw", center_mm=(5.0, -3.0))
    md = log.metadata
    assert (md.machine, md.test, md.controller, md.direction, md.plane) == \
        ("paper-vmc", "circle", FULL, "cw", "xy")
    assert (md.feed_mm_min, md.radius_mm, md.center_x_mm, md.center_y_mm, md.lead_mm) == \
        (6000.0, 20.0, 5.0, -3.0, 10.0)
    assert (md.feedback, md.source, md.sample_period_s) == ("encoder", "dbbkit-sim", 0.001)
    assert set(log.columns) == {"t"} | {f"{a}_{s}" for a in "xy"
                                        for s in ("cmd", "fb", "vcmd", "vel", "cur")}
    # CW: the reference turns clockwise about the centre
    ang = np.unwrap(np.arctan2(log["y_cmd"] + 3.0, log["x_cmd"] - 5.0))
    assert ang[-1] - ang[0] < -2 * np.pi


def test_identification_runs_are_open_loop():
    log = simulate(test="prbs", axis="y", duration_s=1.0)
    assert log.metadata.test == "prbs" and log.metadata.controller == "open-loop"
    assert np.all(log["y_vel"][700:-700] > 0)          # never reverses
    assert np.all(log["x_vcmd"] == 0)


@pytest.mark.parametrize("kw, match", [
    (dict(controller="P+ZPETC+FOO"), "unknown controller"),
    (dict(controller="ZPETC"), "unknown controller"),
    (dict(test="spiral"), "unknown test"),
    (dict(machine="no-such-machine"), "unknown machine"),
    (dict(radius_mm=-1), "radius"),
    (dict(feed_mm_min=0), "feed"),
])
def test_bad_requests_raise_simulation_error(kw, match):
    with pytest.raises(SimulationError, match=match):
        simulate(**kw)


def test_parse_controller_canonicalises():
    assert parse_controller("p+ccc+zpetc+ddob")[0] == "P+ZPETC+DDOB+CCC"
    assert parse_controller("P+VFF")[1] == frozenset({"P", "VFF"})
