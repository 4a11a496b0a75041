"""Replays written to a folder (``dbbkit replay``): layout, no overwrite, workers, CLI errors."""
from __future__ import annotations

import json

import pytest
from _replay_logs import (  # noqa: F401 (fixtures)
    DDOB_UNREALISABLE, UNSTABLE, circle_log, quantised, recorded, truth)

from dbbkit.cli import main
from dbbkit.dbb.metric_registry import comparison_names
from dbbkit.errors import OutputError
from dbbkit.ident.profile import builtin_profile
from dbbkit.log.registry import read_log, write_log
from dbbkit.sim.replay_folder import replay_to_folder

METRICS = comparison_names(("x", "y"))


def test_replay_to_folder_layout_and_no_overwrite(truth, recorded, tmp_path):
    _, prof, des = truth
    src = write_log(recorded, tmp_path / "rec.mcap")
    log = read_log(src)
    out = tmp_path / "out"
    comp = replay_to_folder([log], prof, out, controllers=["P", "P+ZPETC+DDOB+CCC+NC"],
                            design=des)
    on_disk = json.loads((out / "comparison.json").read_text())
    assert on_disk == json.loads(json.dumps(comp))
    assert on_disk["controllers"] == ["P", "P+ZPETC+DDOB+CCC+NC"]
    assert on_disk["baseline"] == "recorded"
    assert set(on_disk["conventions"]) == {"pct_of_before", "pct_of_after"}
    assert set(METRICS) <= set(on_disk["metrics"])
    entry = on_disk["logs"][0]
    assert entry["recorded_controller"] == "P+VFF" and entry["validation"]["ok"]
    for c, d in entry["configurations"].items():
        assert set(METRICS) <= set(d["metrics"])
        imp = d["improvement_percent"]["contour_max_um"]
        b, a = entry["recorded"]["contour_max_um"], d["metrics"]["contour_max_um"]
        assert imp["pct_of_before"] == pytest.approx(100 * (b - a) / b)
        assert imp["pct_of_after"] == pytest.approx(100 * (b - a) / a)
        sim = read_log(out / d["files"]["log"])
        assert sim.metadata.controller == c and sim.metadata.source == "dbbkit-replay"
        res = json.loads((out / d["files"]["analysis"]).read_text())
        for key in ("dbbkit_version", "logs", "tracking_um", "contour_um", "circle",
                    "diagnosis"):
            assert key in res
        assert res["contour_um"]["max"] == pytest.approx(d["metrics"]["contour_max_um"])
    assert (out / entry["validation"]["files"]["log"]).exists()
    assert "table1" in on_disk["tables"] and on_disk["tables"]["contour_by_feed"]
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    with pytest.raises(OutputError, match="already exists"):
        replay_to_folder([log], prof, out, controllers=["P"], design=des)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    replay_to_folder([log], prof, out, controllers=["P"], design=des, force=True)


def test_worker_processes_give_the_same_outputs(truth, recorded, tmp_path):
    _, prof, _ = truth
    logs = [read_log(write_log(recorded, tmp_path / "a.mcap")),
            read_log(write_log(quantised(recorded), tmp_path / "b.csv"))]
    one = replay_to_folder(logs, prof, tmp_path / "one", controllers=["P+ZPETC"], jobs=1,
                           n_draws=0)
    two = replay_to_folder(logs, prof, tmp_path / "two", controllers=["P+ZPETC"], jobs=2,
                           n_draws=0)
    assert one == two and one["design"] == "design(profile)"
    assert (tmp_path / "one/comparison.json").read_bytes() == \
        (tmp_path / "two/comparison.json").read_bytes()
    for name in ("a/P-ZPETC.mcap", "b/P-ZPETC.mcap", "b/recorded-P-VFF.mcap"):  # simulations
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    # the analyses agree to rounding: the workers run BLAS single-threaded, and the
    # diagnosis' cyclic error (a matrix product) differs in its last digit between thread
    # counts
    for name in ("a/P-ZPETC.json", "b/P-ZPETC.json", "b/recorded-P-VFF.json"):
        _close(json.loads((tmp_path / "one" / name).read_text()),
               json.loads((tmp_path / "two" / name).read_text()), name)


def _close(a, b, where):
    """Equal JSON values, floats to 1e-12 relative."""
    if isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (u, v) in enumerate(zip(a, b)):
            _close(u, v, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), where
    else:
        assert a == b, where


def _cli(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("case", ["no-commands", "period", "unstable", "ddob"])
def test_cli_bad_input_exit_2(case, tmp_path, capsys):
    log, prof = {"no-commands": (circle_log(cmd=False), builtin_profile()),
                 "period": (circle_log(ts=2e-3), builtin_profile()),
                 "unstable": (circle_log(), UNSTABLE),
                 "ddob": (circle_log(), DDOB_UNREALISABLE)}[case]
    lp = write_log(log, tmp_path / "log.csv")
    pp = prof.save(tmp_path / "profile.json")
    rc, out, err = _cli(["replay", str(lp), "--profile", str(pp), "-o",
                         str(tmp_path / "out")], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dbbkit: error:")
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "comparison.json").exists()


def test_cli_replay_writes_comparison(truth, recorded, tmp_path, capsys):
    _, prof, _ = truth
    lp = write_log(quantised(recorded), tmp_path / "rec.csv")
    pp = prof.save(tmp_path / "profile.json")
    out = tmp_path / "out"
    argv = ["replay", str(lp), "--profile", str(pp), "--controllers", "p+zpetc+ddob",
            "-o", str(out)]
    rc, text, _ = _cli(argv, capsys)
    assert rc == 0 and "validation (P+VFF" in text and "comparison.json" in text
    comp = json.loads((out / "comparison.json").read_text())
    assert comp["controllers"] == ["P+ZPETC+DDOB"]
    assert comp["logs"][0]["reference"]["smoothed"] is True
    rc, _, err = _cli(argv, capsys)
    assert rc == 2 and "already exists" in err
    rc, _, _ = _cli(argv + ["--force"], capsys)
    assert rc == 0
