"""Ballbar test description, locating the test in a capture, circle logs per direction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dbbkit import read_log
from dbbkit.errors import DbbkitError, LogValidationError
from dbbkit.log.ballbar import ballbar_logs, load_ballbar_test, locate_test, whole_test_log
from dbbkit.log.formats.qc20 import read_capture, write_capture

TOML = """radius_mm = 50.0
feed_mm_min = 3000.0
directions = ["ccw", "cw"]
lead_in_deg = 20.0
data_deg = 360.0
lead_out_deg = 20.0
start_deg = 0.0
pause_s = 1.0
"""


def _toml(tmp_path, text=TOML, name="test.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _capture(tmp_path, test, *, start=2.0, before_um=1000.0, extra_s=0.0, cut_s=0.0):
    """Bar at +before_um, radial move in (30 ms), the test (a 2 um cos 2t ellipse and a
    4 um dwell offset during the pause), radial move out, bar at +before_um."""
    rate = 1000.0
    total = test.total_s + extra_s
    n = int((start + total + 2.0) * rate)
    t = np.arange(n) / rate
    L = np.full(n, before_um)
    ramp = 0.03
    inn = (t >= start - ramp) & (t < start)
    L[inn] = before_um * (start - t[inn]) / ramp
    on = (t >= start) & (t <= start + total)
    L[on] = 2.0 * np.cos(2 * test.omega_rad_s * (t[on] - start)) + 7.0
    out = (t > start + total) & (t <= start + total + ramp)
    L[out] = before_um * (t[out] - start - total) / ramp
    L += np.random.default_rng(0).normal(0, 0.1, n)
    first = int(cut_s * rate)
    return read_capture(write_capture(tmp_path, L[first:], first_index=first))


def test_load_valid(tmp_path):
    t = load_ballbar_test(_toml(tmp_path, TOML + "start_s = 1.5\nmachine = \"m1\"\n"))
    assert t.directions == ("ccw", "cw") and t.start_s == 1.5 and t.machine == "m1"
    assert t.omega_rad_s == pytest.approx(1.0)
    assert t.direction_s == pytest.approx(math.radians(400))
    assert t.total_s == pytest.approx(2 * math.radians(400) + 1.0)
    s = t.schedule(1.5)
    assert s[0].data_start_s == pytest.approx(1.5 + math.radians(20))
    assert s[1].lead_in_s == pytest.approx(s[0].lead_out_stop_s + 1.0)


@pytest.mark.parametrize("change, field", [
    (("radius_mm = 50.0", ""), "radius_mm"),
    (("radius_mm = 50.0", "radius_mm = -50.0"), "radius_mm"),
    (("radius_mm = 50.0", "radius_mm = \"fifty\""), "radius_mm"),
    (('["ccw", "cw"]', '["ccw", "up"]'), "directions"),
    (('["ccw", "cw"]', '["ccw", "ccw"]'), "directions"),
    (("pause_s = 1.0", "pause_s = 1.0\nfeedrate = 3"), "feedrate"),
    (("data_deg = 360.0", "data_deg = 0.0"), "data_deg"),
])
def test_bad_description_names_the_key(tmp_path, change, field):
    with pytest.raises(LogValidationError) as info:
        load_ballbar_test(_toml(tmp_path, TOML.replace(*change)))
    assert info.value.field == field and "test.toml" in str(info.value)


def test_not_toml(tmp_path):
    with pytest.raises(DbbkitError, match="not valid TOML"):
        load_ballbar_test(_toml(tmp_path, "radius_mm = = 3"))


def test_locate_from_the_radial_moves(tmp_path):
    test = load_ballbar_test(_toml(tmp_path))
    cap = _capture(tmp_path, test, start=2.0)
    loc = locate_test(cap, test)
    assert loc.how == "radial moves"
    assert loc.schedule[0].lead_in_s == pytest.approx(2.0, abs=0.01)
    assert len(loc.stretches) == 3  # before, the test, after


def test_logs_per_direction_cover_the_data_arc(tmp_path):
    test = load_ballbar_test(_toml(tmp_path))
    cap = _capture(tmp_path, test, start=2.0)
    logs = ballbar_logs(cap, test)
    assert [lg.metadata.direction for lg in logs] == ["ccw", "cw"]
    for lg, sign in zip(logs, (1, -1)):
        md = lg.metadata
        assert (md.feedback, md.test, md.radius_mm) == ("ballbar", "circle", 50.0)
        th = np.unwrap(np.arctan2(lg["y_cmd"], lg["x_cmd"]))
        sweep = sign * (th[-1] - th[0])
        assert 2 * np.pi <= sweep <= 2 * np.pi + 3 * test.omega_rad_s / 1000
        assert abs(th[0]) <= 2 * test.omega_rad_s / 1000  # starts at start_deg = 0
        dr = (np.hypot(lg["x_fb"], lg["y_fb"]) - 50.0) * 1e3
        cmd = np.hypot(lg["x_cmd"], lg["y_cmd"])
        assert np.allclose(cmd, 50.0, atol=1e-12)
        assert abs(dr.mean()) < 0.2  # the mean over the data arcs is the zero
        assert np.ptp(dr) == pytest.approx(4.0, abs=1.0)


def test_registry_reads_the_whole_test_with_the_description_beside(tmp_path):
    test = load_ballbar_test(_toml(tmp_path, name="ballbar_test.toml"))
    _capture(tmp_path, test, start=2.0)
    log = read_log(tmp_path / "ballbar.csv")
    assert log.source_format == "qc20" and log.metadata.feedback == "ballbar"
    assert log.duration_s == pytest.approx(test.total_s, abs=0.01)
    whole = whole_test_log(read_capture(tmp_path / "ballbar.csv"), test)
    assert whole.n_samples == log.n_samples


def test_given_start_s_outside_the_capture(tmp_path):
    test = load_ballbar_test(_toml(tmp_path, TOML + "start_s = 30.0\n"))
    cap = _capture(tmp_path, test, start=2.0)
    with pytest.raises(LogValidationError, match="arcs cut off") as info:
        locate_test(cap, test)
    assert info.value.field == "start_s"


def test_cut_off_capture_says_what_was_found(tmp_path):
    test = load_ballbar_test(_toml(tmp_path))
    cap = _capture(tmp_path, test, start=2.0, cut_s=4.0)  # capture starts inside the test
    with pytest.raises(LogValidationError) as info:
        locate_test(cap, test)
    msg = str(info.value)
    assert "found 2 stretch(es)" in msg and "not bounded by radial moves" in msg
    assert f"{test.total_s:.2f} s" in msg


def test_wrong_radius_says_what_was_expected(tmp_path):
    test = load_ballbar_test(_toml(tmp_path))
    cap = _capture(tmp_path, test, start=2.0)
    wrong = load_ballbar_test(_toml(tmp_path, TOML.replace("50.0", "100.0"), "wrong.toml"))
    with pytest.raises(LogValidationError, match="cannot locate the ballbar arcs") as info:
        locate_test(cap, wrong)
    assert f"{test.total_s:.2f} s" in str(info.value)  # the stretch found
    assert f"{wrong.total_s:.2f} s" in str(info.value)  # what was expected


def test_one_stretch_per_direction(tmp_path):
    """The bar fed in and out for each direction: two stretches of one direction each."""
    one = load_ballbar_test(_toml(tmp_path, TOML.replace('["ccw", "cw"]', '["ccw"]'), "o.toml"))
    a = _capture(tmp_path / "a", one, start=2.0)
    b = _capture(tmp_path / "b", one, start=1.0)
    L = np.concatenate([a.length_delta_um, b.length_delta_um])
    cap = read_capture(write_capture(tmp_path / "c", L))
    both = load_ballbar_test(_toml(tmp_path))
    loc = locate_test(cap, both)
    assert loc.schedule[0].lead_in_s == pytest.approx(2.0, abs=0.01)
    assert loc.schedule[1].lead_in_s == pytest.approx(a.n_samples / 1000 + 1.0, abs=0.01)
