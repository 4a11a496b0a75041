"""The plain-text summaries of :mod:`dbbkit.report.text`, against known values."""
import numpy as np
import pytest

from dbbkit.control.design import paper_design
from dbbkit.dbb.analyze import analyze
from dbbkit.log.info import log_info
from dbbkit.report.text import format_design, format_info, format_poly, format_summary
from dbbkit.sim.simulate import simulate


@pytest.mark.parametrize("coef, kw, text", [
    ([1.0, -0.5, 0.0, 0.25], {}, "1 - 0.5 z^-1 + 0.25 z^-3"),
    ([0.0, 2.0], {"start_power": 3}, "2 z^2"),
    ([0.0, 0.0], {}, "0"),
    ([-1.0, 1.0, 3.5e-12], {"var": "v", "step": 1, "sig": 3}, "-1 + v + 3.5e-12 v^2"),
])
def test_format_poly_prints_as_the_paper(coef, kw, text):
    assert format_poly(coef, **kw) == text


def test_format_design_has_the_papers_lines():
    text = format_design(paper_design())
    assert "Zx(z^-1) = 382.87771 z^3 - 652.10966 z^2 + 68.492993 z + 187.73834" in text
    assert "Zy(z^-1) = 392.07998 z^3 - 679.50088 z^2" in text
    assert "LPF(z^-1) = [0.00069934965 + 0.0020980489 z^-1" in text
    assert "Qx(z^-1) = (1/0.174324) LPF(z^-1) / [1 + 0.3172" in text
    assert "Qy(z^-1) = (1/0.186132) LPF(z^-1) / [1 + 0.15182" in text
    assert "C = 1.3" in text
    assert "3.95e-12 v^5" in text
    assert "Px(z^-1) = [0.0026118 z^-3] / [1 - 1.70318 z^-1" in text


def test_format_design_of_the_printed_coefficients():
    """The paper's printed controller has no design figures (no Kv, no b0): it prints."""
    from dbbkit.sim.simulate import paper_printed_design
    text = format_design(paper_printed_design())
    assert "b0 unknown" in text and "Kpx = 182.136 rpm/mm" in text
    assert "Zx(z^-1) = 382.87771 z^3" in text


def test_format_summary_shows_the_analysis_numbers():
    log = simulate(radius_mm=20.0, feed_mm_min=2000.0, direction="ccw", seed=3)
    res = analyze(log).to_json()
    text = format_summary(res)
    c = res["contour_um"]
    assert f"{c['max']:.3f}" in text and f"{c['rms']:.3f}" in text
    for a, v in res["tracking_um"].items():
        assert f"tracking error {a}" in text and f"{v['max']:.3f}" in text
    assert "circle R 20 mm" in text
    assert format_summary([res, res]) == text + "\n\n" + text


def test_format_info_lists_every_signal_with_its_range():
    log = simulate(radius_mm=20.0, feed_mm_min=2000.0, direction="cw", seed=1)
    info = log_info(log)
    text = format_info(info)
    for name in log.columns:
        if name == "t":
            continue
        arr = np.asarray(log[name])
        assert f"{name:<7} [{log.units[name]}]  {arr.min():.6g} .. {arr.max():.6g}" in text
    assert f"samples      {log.n_samples}" in text
