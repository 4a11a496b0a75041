"""Open a report in headless Chromium (Debian's /usr/bin/chromium via Playwright).

Checks: no console errors or failed requests, every figure visible with a
non-empty drawing, and a full-page screenshot saved to ``test-artifacts/``.
Skipped only when the system Chromium is absent (CI installs it); Playwright's
own browser download is never used.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import dbbkit.report.analysis as report_analysis
from dbbkit.log.registry import write_log
from dbbkit.report.html import render_report

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists()
                                        else None)
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(CHROMIUM is None, reason="system chromium not installed "
                                 "(apt-get install chromium; .ci/run does this)")]


def test_report_renders_in_chromium(tmp_path, make_circle, ref_analysis, monkeypatch):
    sync_api = pytest.importorskip("playwright.sync_api")
    monkeypatch.setattr(report_analysis, "_analyze",
                        lambda logs, *_: (ref_analysis(logs, [lg.source_path for lg in logs]), None))
    for feed in (1000, 5000):
        for ctrl, rerr in (("P+VFF", 4.0), ("P+ZPETC+DDOB+CCC+NC", 1.0)):
            for d in ("ccw", "cw"):
                write_log(make_circle(feed=feed, controller=ctrl, direction=d,
                                      radius_err_um=rerr, n=4000, seed=feed),
                          tmp_path / f"c{feed}_{ctrl.replace('+', '_')}_{d}.csv")
    import json
    from conftest import replay_comparison
    from dbbkit.ident.profile import builtin_profile
    extra = tmp_path / "extra"
    (extra / "replay").mkdir(parents=True)
    (extra / "replay" / "comparison.json").write_text(json.dumps(replay_comparison()))
    builtin_profile("paper-vmc").save(extra / "profile.json")
    logs = tmp_path / "logs"
    logs.mkdir()
    for p in tmp_path.glob("*.csv"):
        p.rename(logs / p.name)
    out = render_report([logs, extra / "profile.json", extra / "replay"],
                        tmp_path / "report.html", command_line="dbbkit report logs ...")
    n_svg = out.read_text(encoding="utf-8").count("<svg")
    errors: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
            page.goto(out.as_uri(), wait_until="load")
            figs = page.eval_on_selector_all("figure svg.fig", """els => els.map(e => {
                const r = e.getBoundingClientRect();
                const s = getComputedStyle(e);
                return {w: r.width, h: r.height, vis: s.visibility, disp: s.display,
                        paths: e.querySelectorAll('path, use, text').length};
            })""")
            ARTIFACTS.mkdir(exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "report_browser_test.png"), full_page=True)
        finally:
            browser.close()
    assert not errors, errors
    # circle pages (3 each), bars, replay bars, profile friction and Bode figures
    assert len(figs) == n_svg >= 4 * 3 + 4 + 2 + 3
    for f in figs:
        assert f["w"] > 100 and f["h"] > 80, f
        assert f["vis"] == "visible" and f["disp"] != "none", f
        assert f["paths"] > 10, f
    assert (ARTIFACTS / "report_browser_test.png").stat().st_size > 10_000
