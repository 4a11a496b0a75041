"""The main job (dbbkit.pipeline): identify, design, replay and report a folder of logs."""
from __future__ import annotations

import builtins
import io
import json
import os
import shutil
from collections import Counter
from pathlib import Path

import pytest

from dbbkit import cli
from dbbkit.errors import DbbkitError, OutputError
from dbbkit.pipeline import discover_logs, is_recorded_test, run_pipeline
from dbbkit.log.registry import read_log

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"
SUBSET = ["sweep_X.pmc", "sweep_Y.pmc", "prbs_X.pmc", "prbs_Y.pmc",
          "circle_R50_F3000_CCW_P-VFF.pmc", "circle_R50_F3000_CCW_P-ZPETC-DDOB-CCC-NC.mcap",
          "README.md"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("logs")
    for name in SUBSET:
        shutil.copy(SAMPLE / name, d / name)
    return d


class _Opens:
    """Every opening of a file for reading, in this process and in the workers it forks
    (one appended line each, in a shared file)."""

    def __init__(self, log: Path):
        self.log = log
        self.fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        self.undo = []

    def __enter__(self):
        for owner in (builtins, io):
            orig = owner.open

            def wrapped(file, mode="r", *a, _orig=orig, **kw):
                if not isinstance(file, int) and not any(c in str(mode) for c in "wax+"):
                    os.write(self.fd, (str(Path(file).resolve()) + "\n").encode())
                return _orig(file, mode, *a, **kw)
            owner.open = wrapped
            self.undo.append((owner, orig))
        return self

    def __exit__(self, *exc):
        for owner, orig in self.undo:
            owner.open = orig
        os.close(self.fd)

    def counts(self) -> Counter:
        return Counter(self.log.read_text().splitlines())


@pytest.fixture(scope="module")
def opened(tmp_path_factory):
    return _Opens(tmp_path_factory.mktemp("opens") / "opens.txt")


@pytest.fixture(scope="module")
def result(folder, tmp_path_factory, opened):
    out = tmp_path_factory.mktemp("out")
    with opened:
        return run_pipeline(folder, out, jobs=1)


def test_pipeline_reads_each_input_once_and_none_of_its_outputs(folder, result, opened):
    counts = opened.counts()
    mine = {p: n for p, n in counts.items() if p.startswith(str(result.outdir.resolve()))}
    # the report is built from the logs, identification, design and replay in memory
    assert mine == {}
    for name in SUBSET:
        if name.endswith((".pmc", ".mcap")):
            # discovery's sniff, the read's head (streamed on into the SHA-256), the parse
            assert counts[str((folder / name).resolve())] <= 3, name


def test_discovery_reads_logs_and_skips_other_files(folder):
    logs, skipped = discover_logs(folder)
    assert len(logs) == 6
    assert [Path(p).name for p in skipped] == ["README.md"]


def test_only_existing_controller_path_tests_are_replayed(folder):
    logs, _ = discover_logs(folder)
    chosen = sorted(Path(lg.source_path).name for lg in logs if is_recorded_test(lg))
    assert chosen == ["circle_R50_F3000_CCW_P-VFF.pmc"]


def test_pipeline_writes_profile_design_replay_and_report(result):
    prof = json.loads(result.profile.read_text())
    assert prof["dbbkit_profile"] == 1 and set(prof["axes"]) == {"x", "y"}
    # the identified velocity model is the paper machine's (DC gain within 1 %)
    for axis, true_dc in (("x", 0.99585), ("y", 0.99695)):
        vm = prof["axes"][axis]["velocity_model"]
        assert sum(vm["num"]) / sum(vm["den"]) == pytest.approx(true_dc, rel=0.01)
    design = json.loads(result.design.read_text())
    assert set(design["axes"]) == {"x", "y"}
    comp = json.loads((result.replay / "comparison.json").read_text())
    assert len(comp["logs"]) == 1
    entry = comp["logs"][0]
    assert entry["validation"]["ok"] is True
    full = entry["configurations"]["P+ZPETC+DDOB+CCC+NC"]["metrics"]["contour_max_um"]
    assert full < entry["recorded"]["contour_max_um"] / 3  # the paper's direction
    html = result.report.read_text(encoding="utf-8")
    for heading in ("Summary by feed rate and controller", "Identification",
                    "Controller design", "Replay"):
        assert heading in html
    assert "<script" not in html


def test_pipeline_refuses_to_overwrite_without_force(folder, result):
    with pytest.raises(OutputError, match="already exists"):
        run_pipeline(folder, result.outdir)


def test_pipeline_without_identification_logs_says_what_to_record(tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    shutil.copy(SAMPLE / "circle_R50_F3000_CCW_P-VFF.pmc", d)
    with pytest.raises(DbbkitError, match="no identification logs.*friction sweep"):
        run_pipeline(d, tmp_path / "out")


def test_cli_pipeline_bad_folder_exits_2_with_one_line(tmp_path, capsys):
    rc = cli.main(["pipeline", str(tmp_path / "missing"), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "missing" in err[0] and "not a folder" in err[0]


def test_sample_folder_holds_every_kind_the_pipeline_needs():
    kinds = {read_log(SAMPLE / n).metadata.test for n in SUBSET if n.endswith((".pmc", ".mcap"))}
    assert {"sweep", "prbs", "circle"} <= kinds


def test_recorded_controller_choice(folder):
    logs, _ = discover_logs(folder)
    full = [lg for lg in logs if lg.metadata.controller == "P+ZPETC+DDOB+CCC+NC"]
    assert not is_recorded_test(full[0])
    assert is_recorded_test(full[0], recorded=["NC+CCC+DDOB+ZPETC+P"])  # order-free
    sweep = [lg for lg in logs if lg.metadata.test == "sweep"][0]
    assert not is_recorded_test(sweep, recorded=[sweep.metadata.controller or "P"])


def test_a_damaged_log_in_the_folder_is_named_not_skipped(tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    shutil.copy(SAMPLE / "sweep_X.pmc", d)
    (d / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 10)
    with pytest.raises(DbbkitError, match="broken.mcap"):
        run_pipeline(d, tmp_path / "out")


def test_cli_pipeline_passes_allow_partial_arc(tmp_path, monkeypatch):
    """``dbbkit pipeline --allow-partial-arc`` reaches run_pipeline and its report."""
    import dbbkit.pipeline as pipeline_mod
    seen = {}

    def fake_run_pipeline(folder, outdir, **kw):
        seen.update(kw)
        raise DbbkitError("stop here", path=folder)
    monkeypatch.setattr(pipeline_mod, "run_pipeline", fake_run_pipeline)
    assert cli.main(["pipeline", str(tmp_path), "-o", str(tmp_path / "o"),
                     "--allow-partial-arc"]) == 2
    assert seen["allow_partial_arc"] is True
    assert cli.main(["pipeline", str(tmp_path), "-o", str(tmp_path / "o")]) == 2
    assert seen["allow_partial_arc"] is False
    import inspect
    from dbbkit.report.html import render_report
    src = inspect.getsource(pipeline_mod)
    assert "allow_partial_arc=allow_partial_arc" in src
    assert "allow_partial_arc" in inspect.signature(render_report).parameters


def test_pipeline_tune_writes_a_tuned_design_and_a_tuning_section(folder, tmp_path,
                                                                 monkeypatch):
    import dbbkit.pipeline as pl
    monkeypatch.setattr(pl, "PIPELINE_TUNE_BUDGET", {"maxiter": 2, "popsize": 3,
                                                     "n_draws": 3})
    lines = []
    res = run_pipeline(folder, tmp_path / "out", jobs=1, tune=True, progress=lines.append,
                       controllers=["P+ZPETC+DDOB+CCC+NC"])
    data = json.loads(res.tuned_design.read_text())
    rec = data["tuning"]
    assert rec["objective"]["value_um"] <= rec["objective"]["paper_value_um"]
    assert [t["name"] for t in rec["tests"]] == ["circle_R50_F3000_CCW_P-VFF.pmc"]
    assert any("tuned on 1 recorded circles" in ln for ln in lines)
    html = res.report.read_text()
    assert "Tuning" in html and "paper vs tuned" in html and "robust peak" in html
