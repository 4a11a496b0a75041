"""Bad input through ``dbbkit.cli.main`` (DESIGN.md, exit codes):
each case exits 2 with exactly one stderr line naming the file and the line or field,
and no traceback. Plus ``info`` and ``convert`` on good input."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dbbkit import read_log, write_log
from dbbkit.cli import main
from dbbkit.log.model import Metadata, ServoLog

ROOT = Path(__file__).resolve().parents[1]
UMICH = ROOT / "tests" / "data" / "umich_experiment_01.csv"
UMICH_MAP = ROOT / "dbbkit" / "maps" / "umich_mill.toml"
HEAD = "# dbbkit-log: 1\n# sample_period_s: 0.001\nt,x_cmd,x_fb\n"   # data start on line 4


def _log(n=200) -> ServoLog:
    t = np.arange(n) * 1e-3
    return ServoLog(columns={"t": t, "x_cmd": np.sin(t), "x_fb": np.sin(t) - 1e-4,
                             "y_cmd": np.cos(t), "y_fb": np.cos(t)},
                    metadata=Metadata.from_mapping({"sample_period_s": 1e-3, "test": "circle"}))


def _rows(n=5, bad=None):
    rows = [f"{i / 1000!r},1.0,1.0" for i in range(n)]
    if bad is not None:
        rows[bad[0]] = bad[1]
    return HEAD + "".join(r + "\n" for r in rows)


def _case_empty(tmp):
    p = tmp / "empty.csv"
    p.write_bytes(b"")
    return ["info", str(p)], p, "file is empty"


def _case_header_only(tmp):
    p = tmp / "header.csv"
    p.write_text(HEAD)
    return ["info", str(p)], p, ":4: header only"


def _case_truncated_mcap(tmp):
    p = tmp / "cut.mcap"
    write_log(_log(3000), p)
    p.write_bytes(p.read_bytes()[:-100])
    return ["info", str(p)], p, "truncated MCAP"


def _case_column_count(tmp):
    p = tmp / "count.csv"
    p.write_text(_rows(bad=(2, "0.002,1.0,1.0,9")))
    return ["info", str(p)], p, ":6: expected 3 fields"


def _case_text(tmp):
    p = tmp / "text.csv"
    p.write_text(_rows(bad=(3, "0.003,1.0,abc")))
    return ["info", str(p)], p, ":7, field 'x_fb': not a number: 'abc'"


def _case_nan(tmp):
    p = tmp / "nan.csv"
    p.write_text(_rows(bad=(1, "0.001,NaN,1.0")))
    return ["info", str(p)], p, ":5, field 'x_cmd': non-finite value 'NaN'"


def _case_duplicate_t(tmp):
    p = tmp / "dup.csv"
    p.write_text(_rows(bad=(2, "0.001,1.0,1.0")))
    return ["info", str(p)], p, "field 't': duplicate timestamp at sample 3"


def _case_decreasing_t(tmp):
    p = tmp / "dec.csv"
    p.write_text(_rows(bad=(3, "0.0015,1.0,1.0")))
    return ["info", str(p)], p, "field 't': decreasing timestamp at sample 4"


def _case_time_jump(tmp):
    p = tmp / "jump.csv"
    p.write_text(_rows(bad=(4, "0.009,1.0,1.0")))
    return ["info", str(p)], p, "field 't': time base jumps"


def _case_unknown_format(tmp):
    p = tmp / "what.dat"
    p.write_text("hello,world\n1,2\n")
    return ["info", str(p)], p, "unknown log format"


def _case_missing_column(tmp):
    p = tmp / "nofb.csv"
    p.write_text("# dbbkit-log: 1\nt,x_cmd\n0,1\n0.001,1\n")
    return ["info", str(p)], p, "field 'x_fb': required column 'x_fb' is missing"


def _case_map_absent_column(tmp):
    m = tmp / "bad_map.toml"
    m.write_text(UMICH_MAP.read_text().replace('"Y1_ActualPosition"', '"Y9_Position"'))
    return ["info", str(UMICH), "--map", str(m)], m, \
        "field 'columns.y_fb': source 'Y9_Position' is not in umich_experiment_01.csv"


def _case_malformed_map(tmp):
    m = tmp / "broken.toml"
    m.write_text("[time\n")
    return ["info", str(UMICH), "--map", str(m)], m, "malformed TOML"


def _case_pmc_bad_line(tmp):
    p = tmp / "card.pmc"
    p.write_text("[PMC6000 TRACE]\nTs_us=1000\nCountsPerMM=1000\n[DATA]\nN X.CMD X.FB\n"
                 "0 1 1\n1 1 1.5\n")
    return ["info", str(p)], p, ":7, field 'X.FB': not an integer"


def _case_unwritable(tmp):
    src = tmp / "good.csv"
    write_log(_log(), src)
    out = tmp / "no_such_dir" / "out.mcap"
    return ["convert", str(src), str(out)], out, "does not exist"


def _case_exists(tmp):
    src = tmp / "good.csv"
    write_log(_log(), src)
    out = tmp / "out.parquet"
    out.write_bytes(b"precious")
    return ["convert", str(src), str(out)], out, "output already exists; pass --force"


def _case_bad_metadata(tmp):
    p = tmp / "feed.csv"
    p.write_text(_rows().replace("# sample_period_s", "# feed_mm_min: -5\n# sample_period_s"))
    return ["info", str(p)], p, "field 'feed_mm_min': metadata 'feed_mm_min' must be > 0"


CASES = [_case_empty, _case_header_only, _case_truncated_mcap, _case_column_count, _case_text,
         _case_nan, _case_duplicate_t, _case_decreasing_t, _case_time_jump, _case_unknown_format,
         _case_missing_column, _case_map_absent_column, _case_malformed_map, _case_pmc_bad_line,
         _case_unwritable, _case_exists, _case_bad_metadata]


@pytest.mark.parametrize("case", CASES, ids=[c.__name__[6:] for c in CASES])
def test_bad_input_exit_2_one_line(tmp_path, capsys, case):
    argv, named, expect = case(tmp_path)
    before = named.read_bytes() if named.is_file() else None
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert err.startswith(f"dbbkit: error: {named}"), err
    assert expect in err, err
    if before is not None and argv[0] == "convert":
        assert named.read_bytes() == before  # nothing overwritten


def test_allow_time_jumps_turns_error_into_warning(tmp_path, capsys):
    p = tmp_path / "jump.csv"
    p.write_text(_rows(bad=(4, "0.009,1.0,1.0")))
    assert main(["info", str(p), "--allow-time-jumps", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["timing"]["jumps"] == 1 and info["timing"]["dropped_samples"] == 5  # 0.003 -> 0.009 s
    assert any("jumps" in w for w in info["warnings"])


def test_info_json_keys(tmp_path, capsys):
    p = tmp_path / "c.mcap"
    write_log(_log(), p)
    assert main(["info", str(p), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["samples"] == 200 and info["format"] == "mcap"
    assert info["sample_period_s"] == 1e-3 and info["duration_s"] == pytest.approx(0.2)
    assert info["axes"] == ["x", "y"] and info["signals"]["x_fb"]["unit"] == "mm"
    assert info["metadata"]["test"] == "circle" and info["warnings"] == []


def test_info_text_on_umich(capsys):
    assert main(["info", str(UMICH), "--map", str(UMICH_MAP)]) == 0
    out = capsys.readouterr().out
    assert "samples      1055" in out and "period       100 ms" in out


@pytest.mark.parametrize("suffix", [".csv", ".mcap", ".parquet", ".pmc"])
def test_convert_between_formats(tmp_path, capsys, suffix):
    src = tmp_path / "src.mcap"
    write_log(_log(), src)
    out = tmp_path / f"out{suffix}"
    assert main(["convert", str(src), str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    back = read_log(out)
    if suffix == ".pmc":
        assert np.allclose(back["x_fb"], read_log(src)["x_fb"], atol=5e-4)
    else:
        assert np.array_equal(back["x_fb"], read_log(src)["x_fb"])
    assert main(["convert", str(src), str(out), "--force"]) == 0


@pytest.mark.parametrize("where", ["before", "after"])
def test_force_before_or_after_the_command(tmp_path, capsys, where):
    src = tmp_path / "src.mcap"
    write_log(_log(), src)
    out = tmp_path / "out.parquet"
    assert main(["convert", str(src), str(out)]) == 0
    assert main(["convert", str(src), str(out)]) == 2      # exists, no --force
    assert "exists" in capsys.readouterr().err
    args = (["--force", "convert", str(src), str(out)] if where == "before"
            else ["convert", str(src), str(out), "--force"])
    assert main(args) == 0


def test_convert_umich_with_map(tmp_path):
    out = tmp_path / "umich.parquet"
    assert main(["convert", str(UMICH), str(out), "--map", str(UMICH_MAP)]) == 0
    assert read_log(out).metadata.machine == "umich-smart-mill"


def test_convert_to_polar_needs_format_flag(tmp_path):
    src = tmp_path / "c.parquet"
    t = np.arange(400) * 1e-3
    th = 2 * np.pi * t / 0.4
    log = ServoLog(columns={"t": t, "x_cmd": 50 * np.cos(th), "y_cmd": 50 * np.sin(th),
                            "x_fb": 50.001 * np.cos(th), "y_fb": 50.001 * np.sin(th)},
                   metadata=Metadata.from_mapping({"sample_period_s": 1e-3, "radius_mm": 50,
                                                   "test": "circle"}))
    write_log(log, src)
    out = tmp_path / "ballbar.csv"
    assert main(["convert", str(src), str(out), "--format", "polar"]) == 0
    back = read_log(out)
    assert back.source_format == "polar" and back.metadata.feedback == "ballbar"
    r = np.hypot(back["x_fb"], back["y_fb"])
    assert np.allclose(r, 50.001, atol=1e-9)
