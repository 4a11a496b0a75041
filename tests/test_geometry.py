"""Commanded paths and contour error against independent dense nearest-point computations."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit.errors import AnalysisError
from dbbkit.geometry import (CirclePath, LinePath, PolylinePath, contour_error_mm,
                             fit_circle_lsq, polyline_from_commands)


def brute_distance(px, py, vx, vy):
    """Independent O(n m) exact distance from each point to the polyline (vx, vy)."""
    ax, ay, bx, by = vx[:-1], vy[:-1], vx[1:], vy[1:]
    dx, dy = bx - ax, by - ay
    l2 = dx * dx + dy * dy
    out = np.empty(px.size)
    for i, (x, y) in enumerate(zip(px, py)):
        t = np.clip(((x - ax) * dx + (y - ay) * dy) / l2, 0, 1)
        out[i] = np.min(np.hypot(x - ax - t * dx, y - ay - t * dy))
    return out


def rounded_rectangle(w, h, rc, step):
    """Dense CCW rounded rectangle centred on 0 (chord sag <= step^2 / (8 rc))."""
    pts = []
    corners = [(w / 2 - rc, h / 2 - rc, 0.0), (-w / 2 + rc, h / 2 - rc, np.pi / 2),
               (-w / 2 + rc, -h / 2 + rc, np.pi), (w / 2 - rc, -h / 2 + rc, 1.5 * np.pi)]
    for k, (cx, cy, a0) in enumerate(corners):
        n_arc = max(2, int(np.ceil(rc * np.pi / 2 / step)))
        a = a0 + np.linspace(0, np.pi / 2, n_arc)
        pts.append(np.column_stack([cx + rc * np.cos(a), cy + rc * np.sin(a)]))
        nx, ny = corners[(k + 1) % 4][:2]
        ex, ey = cx + rc * np.cos(a0 + np.pi / 2), cy + rc * np.sin(a0 + np.pi / 2)
        sx, sy = nx + rc * np.cos(a0 + np.pi / 2), ny + rc * np.sin(a0 + np.pi / 2)
        n_line = max(2, int(np.ceil(np.hypot(sx - ex, sy - ey) / step)))
        s = np.linspace(0, 1, n_line)[1:-1]
        pts.append(np.column_stack([ex + s * (sx - ex), ey + s * (sy - ey)]))
    p = np.vstack(pts)
    return np.vstack([p, p[:1]])


def rounded_rectangle_distance(px, py, w, h, rc):
    """Analytic signed distance to a rounded rectangle (outward positive)."""
    qx = np.abs(px) - (w / 2 - rc)
    qy = np.abs(py) - (h / 2 - rc)
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    inside = np.minimum(np.maximum(qx, qy), 0)
    return outside + inside - rc


def test_circle_exact_against_dense_polyline():
    rng = np.random.default_rng(1)
    c = CirclePath(3.0, -2.0, 20.0)
    a = np.linspace(0, 2 * np.pi, 200001)  # sag 20*(1-cos(pi/2e5)) ~ 2.5e-9 mm
    vx, vy = 3.0 + 20 * np.cos(a), -2.0 + 20 * np.sin(a)
    th = rng.uniform(0, 2 * np.pi, 150)
    rr = 20 + rng.normal(0, 0.05, 150)
    px, py = 3.0 + rr * np.cos(th), -2.0 + rr * np.sin(th)
    ce = c.contour_error_mm(px, py)
    dense = brute_distance(px, py, vx, vy)
    assert np.max(np.abs(np.abs(ce) - dense)) < 1e-6
    assert np.all(np.sign(ce) == np.sign(rr - 20))  # outward positive


def test_line_exact_and_signed():
    line = LinePath(0.0, 0.0, 10.0, 10.0)
    px = np.array([0.0, 10.0, 5.0, -1.0, 12.0])
    py = np.array([1.0, 9.0, 5.0, -1.0, 12.0])
    ce = line.contour_error_mm(px, py)
    s2 = np.sqrt(2)
    # (0, 1) is left of travel -> negative; (10, 9) right -> positive; beyond the ends:
    # distance to the end point
    np.testing.assert_allclose(ce, [-1 / s2, 1 / s2, 0.0, s2, 2 * s2], atol=1e-15)
    vx, vy = np.linspace(0, 10, 3), np.linspace(0, 10, 3)
    np.testing.assert_allclose(np.abs(ce), brute_distance(px, py, vx, vy), atol=1e-12)


def test_rounded_rectangle_polyline_matches_brute_force_and_analytic():
    w, h, rc = 40.0, 20.0, 5.0
    v = rounded_rectangle(w, h, rc, step=0.002)  # sag <= 1e-7 mm
    path = polyline_from_commands(v[:, 0], v[:, 1])
    assert path.closed and path.signed_area_mm2 > 0
    rng = np.random.default_rng(2)
    idx = rng.integers(0, v.shape[0], 200)
    # points near the path, and some far from it (exercise the certified fallback)
    off = np.concatenate([rng.normal(0, 0.02, 150), rng.uniform(-4, 4, 50)])
    ang = rng.uniform(0, 2 * np.pi, 200)
    px = v[idx, 0] + off * np.cos(ang)
    py = v[idx, 1] + off * np.sin(ang)
    ce = path.contour_error_mm(px, py)
    brute = brute_distance(px, py, path.x_mm, path.y_mm)
    np.testing.assert_allclose(np.abs(ce), brute, atol=1e-12)
    exact = rounded_rectangle_distance(px, py, w, h, rc)
    assert np.max(np.abs(ce - exact)) < 1e-6
    # the same path traversed clockwise still reports outward positive
    cw = polyline_from_commands(v[::-1, 0], v[::-1, 1])
    np.testing.assert_allclose(cw.contour_error_mm(px, py), ce, atol=1e-12)


def test_polyline_sign_at_a_convex_vertex():
    path = PolylinePath(np.array([0.0, 10.0, 10.0]), np.array([0.0, 0.0, 10.0]))
    # travelling +x then +y (a left turn): the outer corner region is to the right
    ce = path.contour_error_mm(np.array([11.0, 5.0]), np.array([-1.0, 1.0]))
    np.testing.assert_allclose(ce, [np.sqrt(2), -1.0])


@settings(max_examples=30, deadline=None)
@given(st.integers(min_value=0, max_value=10_000), st.integers(min_value=3, max_value=60))
def test_polyline_equals_brute_force_on_random_paths(seed, m):
    rng = np.random.default_rng(seed)
    steps = rng.normal(0, 1, (m, 2)) * rng.uniform(0.01, 3, (m, 1))
    v = np.cumsum(steps, axis=0)
    path = PolylinePath(v[:, 0], v[:, 1])
    p = v[rng.integers(0, m, 40)] + rng.normal(0, rng.uniform(0.01, 5), (40, 2))
    ce = path.contour_error_mm(p[:, 0], p[:, 1])
    np.testing.assert_allclose(np.abs(ce), brute_distance(p[:, 0], p[:, 1], path.x_mm,
                                                          path.y_mm), atol=1e-12)


def test_contour_error_is_not_the_tracking_error_norm():
    # a point displaced purely along the path has zero contour error but a tracking error
    c = CirclePath(0.0, 0.0, 50.0)
    a = 0.01
    ce = contour_error_mm(c, np.array([50 * np.cos(a)]), np.array([50 * np.sin(a)]))
    assert abs(ce[0]) < 1e-12


def test_fit_circle_lsq_against_numerical_minimum():
    from scipy.optimize import minimize
    rng = np.random.default_rng(3)
    th = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    r = 30 + 0.01 * np.cos(2 * th) + rng.normal(0, 0.002, th.size)
    x, y = 1.5 + r * np.cos(th), -0.7 + r * np.sin(th)
    cx, cy, rad = fit_circle_lsq(x, y)

    def sse(c):
        d = np.hypot(x - c[0], y - c[1])
        return float(np.sum((d - d.mean()) ** 2))
    ref = minimize(sse, [1.0, -1.0], method="Nelder-Mead",
                   options={"xatol": 1e-12, "fatol": 1e-18, "maxiter": 4000}).x
    assert np.hypot(cx - ref[0], cy - ref[1]) < 1e-8
    assert abs(rad - np.hypot(x - cx, y - cy).mean()) < 1e-12


def test_degenerate_inputs_raise_analysis_error():
    with pytest.raises(AnalysisError, match="at least 3"):
        fit_circle_lsq([0.0, 1.0], [0.0, 1.0])
    with pytest.raises(AnalysisError, match="does not move"):
        PolylinePath(np.zeros(5), np.zeros(5))


def test_far_points_on_a_dense_path_use_the_exact_fallback():
    a = np.linspace(0, np.pi, 20001)
    path = PolylinePath(30 * np.cos(a), 30 * np.sin(a))  # 4.7 um segments
    rng = np.random.default_rng(4)
    th = rng.uniform(0.2, np.pi - 0.2, 20)
    rr = 30 + rng.uniform(-3, 3, 20)  # millimetres away: far beyond k nearest pieces
    px, py = rr * np.cos(th), rr * np.sin(th)
    ce = path.contour_error_mm(px, py)
    np.testing.assert_allclose(np.abs(ce), brute_distance(px, py, path.x_mm, path.y_mm),
                               atol=1e-12)
    # path runs counter-clockwise (open): right of travel is outward
    assert np.all(np.sign(ce) == np.sign(rr - 30))


# ---- path inference from commands and metadata --------------------------------------------
from dbbkit.geometry import (MIN_CIRCLE_COVERAGE_DEG, ON_CIRCLE_FRACTION,  # noqa: E402
                             angular_coverage_deg, non_circle_path, nominal_circle,
                             on_circle_tolerance_mm, path_length_mm, plane_axes,
                             requested_path_kind, robust_circle_fit)
from dbbkit.log.model import Metadata, ServoLog  # noqa: E402


def _log(cols, **md):
    n = next(iter(cols.values())).size
    return ServoLog(columns={"t": np.arange(n) * 1e-3, **cols},
                    metadata=Metadata.from_mapping({"sample_period_s": 1e-3, **md}))


def _circle_cmds(cx, cy, r, *, sweep_deg=360.0, n=4000, lead_in=0, noise_mm=0.0, seed=0):
    """Commands on a circle (uniform angle over ``sweep_deg``) after ``lead_in`` points of
    a straight approach from the centre; quantisation-like uniform noise."""
    rng = np.random.default_rng(seed)
    a = np.radians(np.linspace(0.0, sweep_deg, n, endpoint=sweep_deg < 360.0))
    x, y = cx + r * np.cos(a), cy + r * np.sin(a)
    if lead_in:
        s = np.linspace(0.0, 1.0, lead_in, endpoint=False)
        x = np.concatenate([cx + s * r, x])
        y = np.concatenate([np.full(lead_in, cy), y])
    return (x + rng.uniform(-noise_mm, noise_mm, x.size),
            y + rng.uniform(-noise_mm, noise_mm, x.size))


def test_on_circle_tolerance_is_two_counts_plus_10_ppm():
    assert on_circle_tolerance_mm(0.0) == pytest.approx(2e-3)
    assert on_circle_tolerance_mm(150.0) == pytest.approx(2e-3 + 1.5e-3)


def test_robust_circle_fit_ignores_a_lead_in_line():
    # a radial approach of a tenth of the samples, +-0.5 um uniform noise
    x, y = _circle_cmds(12.0, -7.0, 50.0, lead_in=400, noise_mm=5e-4)
    cx, cy, r, frac = robust_circle_fit(x, y)
    assert (cx, cy, r) == pytest.approx((12.0, -7.0, 50.0), abs=2e-5)
    # the lead-in points are off the circle, but for its last few
    assert frac == pytest.approx(4000 / 4400, abs=0.002)
    plain = fit_circle_lsq(x, y)  # the plain least-squares fit is pulled by the lead-in
    assert abs(plain[2] - 50.0) > 1.0
    # a longer approach (a sixth of the samples): still within the on-circle tolerance
    x, y = _circle_cmds(12.0, -7.0, 50.0, lead_in=800, noise_mm=5e-4)
    cx, cy, r, _ = robust_circle_fit(x, y)
    assert max(abs(cx - 12.0), abs(cy + 7.0), abs(r - 50.0)) < on_circle_tolerance_mm(50.0)


def test_angular_coverage_of_arcs_to_one_degree():
    for sweep in (30.0, 90.0, 200.0, 359.0):
        x, y = _circle_cmds(0.0, 0.0, 20.0, sweep_deg=sweep, n=20000)
        assert angular_coverage_deg(x, y, 0.0, 0.0) == pytest.approx(sweep, abs=1.0)
    x, y = _circle_cmds(0.0, 0.0, 20.0, n=1000)
    assert angular_coverage_deg(x, y, 0.0, 0.0) == 360.0
    on = np.zeros(x.size, dtype=bool)
    on[:250] = True  # the first quarter only
    assert angular_coverage_deg(x, y, 0.0, 0.0, on) == pytest.approx(90.0, abs=1.0)
    assert angular_coverage_deg(x[:1], y[:1], 0.0, 0.0) == 0.0


def test_plane_axes_from_metadata_or_signals():
    z = np.zeros(100)
    assert plane_axes(_log({"x_cmd": z, "x_fb": z, "y_cmd": z, "y_fb": z})) == ("x", "y")
    lg = _log({"x_cmd": z, "x_fb": z, "z_cmd": z, "z_fb": z}, plane="zx")
    assert plane_axes(lg) == ("z", "x")
    assert plane_axes(_log({"x_cmd": z, "x_fb": z})) == ("x",)
    with pytest.raises(AnalysisError, match="plane 'yz' needs 'y' and 'z'"):
        plane_axes(_log({"x_cmd": z, "x_fb": z, "y_cmd": z, "y_fb": z}, plane="yz"))


def test_requested_path_kind():
    assert requested_path_kind("circle") == "circle"
    assert requested_path_kind("path") == "polyline"
    assert requested_path_kind("line", "polyline") == "polyline"
    assert requested_path_kind("sweep") is None and requested_path_kind(None) is None


def _circle_log(cx, cy, r, **kw):
    md = kw.pop("md", {})
    x, y = _circle_cmds(cx, cy, r, **kw)
    return _log({"x_cmd": x, "y_cmd": y, "x_fb": x, "y_fb": y}, **md)


def test_nominal_circle_prefers_matching_metadata_else_the_commands():
    md = {"radius_mm": 50.0, "center_x_mm": 3.0, "center_y_mm": 4.0}
    c, notes = nominal_circle(_circle_log(3.0, 4.0, 50.0, noise_mm=5e-4, md=md), ("x", "y"))
    assert (c.center_x_mm, c.center_y_mm, c.radius_mm) == (3.0, 4.0, 50.0) and notes == ()
    # no centre in the metadata: the fitted centre, the programmed radius
    c, notes = nominal_circle(_circle_log(3.0, 4.0, 50.0, noise_mm=5e-4,
                                          md={"radius_mm": 50.0}), ("x", "y"))
    assert (c.center_x_mm, c.center_y_mm) == pytest.approx((3.0, 4.0), abs=5e-5)
    assert c.radius_mm == 50.0 and notes == ()
    # metadata that contradicts the commands: the commanded circle, with a note
    c, notes = nominal_circle(_circle_log(3.0, 4.0, 50.0, md={**md, "radius_mm": 49.0}),
                              ("x", "y"), name="run7")
    assert c.radius_mm == pytest.approx(50.0, abs=1e-9)
    assert len(notes) == 1 and notes[0].startswith("run7: metadata circle (R 49 mm")


def test_nominal_circle_needs_enough_of_a_circle():
    assert ON_CIRCLE_FRACTION == 0.5 and MIN_CIRCLE_COVERAGE_DEG == 90.0
    short = _circle_log(0.0, 0.0, 30.0, sweep_deg=60.0)      # on a circle, but 60 deg only
    assert nominal_circle(short, ("x", "y")) == (None, ())
    with pytest.raises(AnalysisError, match="not a circle"):
        nominal_circle(short, ("x", "y"), required=True)
    # mostly a lead-in: fewer than half the samples on the circle
    lead = _circle_log(0.0, 0.0, 30.0, n=1000, lead_in=1500)
    assert nominal_circle(lead, ("x", "y"))[0] is None
    assert nominal_circle(_circle_log(0.0, 0.0, 30.0, sweep_deg=120.0), ("x", "y"))[0] \
        is not None


def test_non_circle_path_line_or_polyline():
    rng = np.random.default_rng(5)
    s = np.linspace(0.0, 80.0, 3000)
    x, y = 5.0 + 0.6 * s, -2.0 + 0.8 * s
    lg = _log({"x_cmd": x + rng.uniform(-2e-5, 2e-5, s.size), "y_cmd": y, "x_fb": x,
               "y_fb": y})
    p = non_circle_path(lg, ("x", "y"))
    assert isinstance(p, LinePath)
    assert (p.x0_mm, p.y0_mm, p.x1_mm, p.y1_mm) == pytest.approx((5.0, -2.0, 53.0, 62.0),
                                                                 abs=1e-4)
    back = _log({"x_cmd": x[::-1], "y_cmd": y[::-1], "x_fb": x, "y_fb": y})
    q = non_circle_path(back, ("x", "y"))   # the line runs in the order of travel
    assert (q.x0_mm, q.y0_mm) == pytest.approx((53.0, 62.0))
    bent = _log({"x_cmd": x, "y_cmd": y + 0.01 * np.sin(s), "x_fb": x, "y_fb": y})
    assert isinstance(non_circle_path(bent, ("x", "y")), PolylinePath)
    with pytest.raises(AnalysisError, match="not a line: commands deviate"):
        non_circle_path(bent, ("x", "y"), "line")
    still = _log({"x_cmd": np.ones(50), "y_cmd": np.ones(50), "x_fb": np.ones(50),
                  "y_fb": np.ones(50)})
    with pytest.raises(AnalysisError, match="never moves"):
        non_circle_path(still, ("x", "y"))


def test_path_length_of_a_known_polyline():
    x = np.array([0.0, 3.0, 3.0, 0.0])
    y = np.array([0.0, 4.0, 0.0, 0.0])
    assert path_length_mm(x, y) == pytest.approx([0.0, 5.0, 9.0, 12.0])
    a = np.linspace(0, 2 * np.pi, 100001)
    assert path_length_mm(10 * np.cos(a), 10 * np.sin(a))[-1] == pytest.approx(
        20 * np.pi, rel=1e-8)


@pytest.mark.parametrize("sweep_deg", [30.0, 89.0, 91.0, 180.0, 359.0])
def test_coverage_decision_on_a_subset_is_the_full_ones(sweep_deg):
    """The strided first look never changes the >= MIN_CIRCLE_COVERAGE_DEG decision (a
    subset covers no more), whether the arc is short, just below, just above or full;
    scattered on-points included."""
    from dbbkit.geometry import _covers, angular_coverage_deg
    rng = np.random.default_rng(int(sweep_deg))
    n = 20000
    th = np.radians(sweep_deg) * np.arange(n) / n
    u, v = 50 * np.cos(th), 50 * np.sin(th)
    for on in (np.ones(n, bool), rng.random(n) < 0.3, rng.random(n) < 0.001):
        want = angular_coverage_deg(u, v, 0.0, 0.0, on) >= MIN_CIRCLE_COVERAGE_DEG
        assert _covers(u, v, 0.0, 0.0, on) == want
