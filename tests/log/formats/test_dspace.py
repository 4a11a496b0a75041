"""dSPACE ControlDesk captures: layout sniffing (v5, compressed v5, v7.3), signal names,
lookup by path / trailing part / block name, the docs' example map, info, errors."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbbkit import read_log
from dbbkit.cli import main
from dbbkit.errors import LogParseError, MapError, UsageError
from dbbkit.log.formats import dspace
from dbbkit.log.registry import SNIFF_BYTES, sniff_format
from ..matlab_fixtures import write_dspace, write_dspace_v73

ROOT = Path(__file__).resolve().parents[3]
DOCS = ROOT / "docs" / "formats.md"


def docs_example() -> str:
    """The dSPACE map printed in docs/formats.md (the block after its marker)."""
    text = DOCS.read_text()
    m = re.search(r"<!-- dspace-example[^>]*-->\s*```toml\n(.*?)```", text, re.S)
    assert m, "docs/formats.md lost its dSPACE example"
    return m.group(1)


WRITERS = {
    "v5": lambda p: write_dspace(p, "run_0509"),
    "v5-compressed": lambda p: write_dspace(p, "test115", compress=True),
    "v7.3": lambda p: write_dspace_v73(p, "cap_7"),
}


@pytest.mark.parametrize("kind", list(WRITERS))
def test_docs_example_map_reads_every_container(tmp_path, kind):
    p = tmp_path / "capture.mat"
    t, sigs = WRITERS[kind](p)
    cmap = tmp_path / "dspace.toml"
    cmap.write_text(docs_example())
    assert sniff_format(p).name == "dspace"
    log = read_log(p, map=cmap)
    assert np.array_equal(log.t, t)
    assert np.array_equal(log["x_cmd"], sigs["Model Root/xposr/Out1"])
    assert np.array_equal(log["y_cmd"], sigs["Model Root/yposr/Out1"])
    assert np.array_equal(log["x_fb"], sigs["Model Root/EncoderX/Pos"])
    assert np.array_equal(log["y_fb"], sigs["Model Root/EncoderY/Pos"])
    assert log.metadata.test == "circle" and log.metadata.direction == "ccw"
    assert log.sample_period_s == pytest.approx(1e-3)
    assert log.source_format == "mapped-dspace"
    assert log.header["dspace.x_fb"] == "Model Root/EncoderX/Pos"


def test_names_have_quotes_and_padding_removed(tmp_path):
    p = tmp_path / "c.mat"
    write_dspace(p)
    cap = dspace.capture(p)
    assert cap.variable == "run_0509" and len(cap.signals) == 12
    enc = cap.signals[2]
    assert enc.raw_name == '"Model Root"/" EncoderX"/"Pos"'
    assert enc.name == "Model Root/EncoderX/Pos"
    assert cap.signals[6].name == "Model Root/CurX/Iq"   # trailing pad ("CurX ")


component = st.text(st.characters(blacklist_categories=("Cs", "Cc"), blacklist_characters='"/'),
                    min_size=1, max_size=8).filter(lambda s: s.strip())


@settings(max_examples=80, deadline=None)
@given(parts=st.lists(component, min_size=1, max_size=4),
       pads=st.lists(st.sampled_from(["", " ", "  ", "\n"]), min_size=8, max_size=8))
def test_clean_name_strips_each_component(parts, pads):
    raw = "/".join(f'"{pads[i % 8]}{p}{pads[(i + 3) % 8]}"' for i, p in enumerate(parts))
    expected = "/".join(" ".join(p.split()) for p in parts)
    assert dspace.clean_name(raw) == expected


@pytest.mark.parametrize("query,expected", [
    ("Model Root/EncoderX/Pos", "Model Root/EncoderX/Pos"),       # full path
    ('"Model Root"/" EncoderX"/"Pos"', "Model Root/EncoderX/Pos"),  # as stored
    ("encoderx/pos", "Model Root/EncoderX/Pos"),                    # trailing, any case
    ("EncoderX", "Model Root/EncoderX/Pos"),                        # block name
    ("XPOSR", "Model Root/xposr/Out1"),
    ("ctrl/UX", "Model Root/Ctrl/ux"),
    ("iq", None), ("Pos", None), ("Ctrl", None), ("EncoderZ", None), ("Root", None),
])
def test_find_signal(tmp_path, query, expected):
    p = tmp_path / "c.mat"
    write_dspace(p)
    cap = dspace.capture(p)
    if expected is not None:
        assert dspace.find_signal(cap, query).name == expected
        return
    with pytest.raises(LookupError) as info:
        dspace.find_signal(cap, query)
    msg = str(info.value)
    if query in ("iq", "Pos", "Ctrl"):
        assert "ambiguous" in msg and msg.count("Model Root/") >= 2
    else:
        assert "no signal" in msg and "Model Root/EncoderX/Pos" in msg


def test_any_top_level_name_and_extra_fields_are_recognised(tmp_path):
    for name in ("run_0509", "test115", "a"):
        p = tmp_path / f"{name}.mat"
        write_dspace(p, name, n=50)
        assert dspace.sniff(p.read_bytes()[:SNIFF_BYTES], p)


def test_other_mat_files_are_not_claimed(tmp_path):
    import scipy.io
    cases = {
        "plain": {"t": np.arange(5.0), "x": np.arange(5.0)},
        "xy-numbers": {"s": {"X": np.arange(5.0), "Y": np.arange(5.0)}},
        "y-without-name": {"s": {"X": {"Data": np.arange(5.0)}, "Y": {"Data": np.arange(5.0)}}},
    }
    for label, content in cases.items():
        p = tmp_path / f"{label}.mat"
        scipy.io.savemat(p, content)
        assert not dspace.sniff(p.read_bytes()[:SNIFF_BYTES], p), label
    two = tmp_path / "two.mat"
    write_dspace(two, n=20)
    extra = scipy.io.loadmat(two)
    extra["other"] = np.ones(3)
    scipy.io.savemat(two, {k: v for k, v in extra.items() if not k.startswith("__")})
    assert not dspace.sniff(two.read_bytes()[:SNIFF_BYTES], two)


def test_reading_without_a_map_says_how(tmp_path):
    p = tmp_path / "c.mat"
    write_dspace(p, n=30)
    with pytest.raises(UsageError, match='format = "dspace"') as info:
        read_log(p)
    assert info.value.field == "map" and info.value.path == str(p)


def _map(tmp_path, columns: str, extra: str = "") -> Path:
    m = tmp_path / "m.toml"
    m.write_text(f'format = "dspace"\n{extra}[columns]\n{columns}')
    return m


@pytest.mark.parametrize("columns,field,match", [
    ('x_cmd = "xposr"\nx_fb = "Pos"\n', "columns.x_fb", "ambiguous: it matches"),
    ('x_cmd = "xposr"\nx_fb = "EncoderQ"\n', "columns.x_fb", "no signal 'EncoderQ'"),
    ('x_cmd = "nothing"\nx_fb = "EncoderX"\n', "columns.x_cmd", "it has: Model Root/xposr"),
])
def test_map_errors_name_the_map_and_field(tmp_path, columns, field, match):
    p = tmp_path / "c.mat"
    write_dspace(p, n=30)
    m = _map(tmp_path, columns)
    with pytest.raises(MapError, match=match) as info:
        read_log(p, map=m)
    assert info.value.path == str(m) and info.value.field == field


def test_scale_offset_and_explicit_time(tmp_path):
    p = tmp_path / "c.mat"
    t, sigs = write_dspace(p, n=40)
    m = _map(tmp_path, 'x_cmd = { source = "xposr", scale = 1e3 }\n'
             'x_fb = { source = "EncoderX/Pos", scale = 1e3, offset = 1.0 }\n',
             '[time]\nperiod_s = 0.002\n')
    log = read_log(p, map=m)
    assert np.allclose(log["x_cmd"], sigs["Model Root/xposr/Out1"] * 1e3)
    assert np.allclose(log["x_fb"], sigs["Model Root/EncoderX/Pos"] * 1e3 + 1.0)
    assert np.allclose(log.t, np.arange(40) * 0.002)


def test_damaged_layout_is_a_parse_error(tmp_path):
    import scipy.io
    from ..matlab_fixtures import dspace_signals, dspace_struct
    t, sigs = dspace_signals(30)
    sigs["Model Root/xposr/Out1"] = sigs["Model Root/xposr/Out1"][:20]
    p = tmp_path / "short.mat"
    scipy.io.savemat(p, {"run": dspace_struct(t, sigs)})
    with pytest.raises(LogParseError, match="20 samples, its time base X.Data 30"):
        read_log(p, map=_map(tmp_path, 'x_cmd = "xposr"\nx_fb = "EncoderX"\n'))


# ---- the CLI ------------------------------------------------------------------------
def test_cli_info_lists_every_signal(tmp_path, capsys):
    p = tmp_path / "run.mat"
    t, sigs = write_dspace(p, n=500)
    assert main(["info", str(p)]) == 0
    out = capsys.readouterr().out
    for name, data in sigs.items():
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(name + " "))
        cells = line.split()
        assert cells[-3] == "500"
        assert float(cells[-2]) == pytest.approx(data.min(), rel=1e-5, abs=1e-12)
        assert float(cells[-1]) == pytest.approx(data.max(), rel=1e-5, abs=1e-12)
    assert main(["info", str(p), "--json"]) == 0
    import json
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "dspace" and info["variable"] == "run_0509"
    assert [s["name"] for s in info["signals"]] == list(sigs)
    assert info["signals"][2]["max"] == sigs["Model Root/EncoderX/Pos"].max()


@pytest.mark.parametrize("args,field", [
    ([], "map"),
    (["--map", "BAD"], "columns.x_fb"),
])
def test_cli_errors_are_one_line_exit_2(tmp_path, capsys, args, field):
    p = tmp_path / "run.mat"
    write_dspace(p, n=50)
    if args:
        args = ["--map", str(_map(tmp_path, 'x_cmd = "xposr"\nx_fb = "Pos"\n'))]
    out = tmp_path / "out.parquet"
    assert main(["convert", str(p), str(out)] + args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"field '{field}'" in err and "Traceback" not in err
    assert not out.exists()


def _two_rasters(tmp_path) -> tuple[Path, np.ndarray, np.ndarray, dict]:
    """A capture with two time bases: X is a 1x2 struct array, Y(k).XIndex picks one."""
    import scipy.io
    from ..matlab_fixtures import dspace_signals, dspace_struct
    t, sigs = dspace_signals(100)
    s = dspace_struct(t, sigs)
    t2 = np.arange(50) * 2e-3
    x = np.zeros((1, 2), dtype=[("Name", "O"), ("Data", "O"), ("Unit", "O")])
    x[0, 0] = ("Time", t.reshape(1, -1), "s")
    x[0, 1] = ("Time2", t2.reshape(1, -1), "s")
    s["X"] = x
    y = s["Y"]
    y[0, 10]["Data"] = np.ones((1, 50))
    y[0, 10]["XIndex"] = np.array([[2.0]])
    y[0, 11]["XIndex"] = np.array([[3.0]])
    p = tmp_path / "two.mat"
    scipy.io.savemat(p, {"cap": s})
    return p, t, t2, sigs


def test_rasters_and_x_index(tmp_path, capsys):
    p, t, t2, sigs = _two_rasters(tmp_path)
    with pytest.raises(LogParseError, match="XIndex 3 is out of range") as info:
        dspace.capture(p)
    assert info.value.field == "cap.Y(12).XIndex"
    import scipy.io
    raw = scipy.io.loadmat(p)
    raw["cap"][0, 0]["Y"][0, 11]["XIndex"] = np.array([[1.0]])
    scipy.io.savemat(p, {"cap": raw["cap"]})
    cap = dspace.capture(p)
    assert [s.x_index for s in cap.signals][10:] == [2, 1] and len(cap.times) == 2
    m = _map(tmp_path, 'x_cmd = "Watch"\nx_fb = "Watch/Pos"\n')
    log = read_log(p, map=m, validate=False)
    assert np.array_equal(log.t, t2)                       # the signal's own raster
    m = _map(tmp_path, 'x_cmd = "xposr"\nx_fb = "Watch"\n')
    assert main(["convert", str(p), str(tmp_path / "o.parquet"), "--map", str(m)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "field 'columns.x_fb'" in err[0] and "time base X(2)" in err[0]
    assert not (tmp_path / "o.parquet").exists()


def test_sniff_rejects_a_v73_header_without_an_hdf5_body(tmp_path):
    """A 'MATLAB 7.3 MAT-file' text followed by junk is not a capture, and sniffing says so
    instead of raising h5py's OSError (found by the arbitrary-bytes test of info)."""
    from dbbkit.log.formats import dspace
    p = tmp_path / "junk.mat"
    p.write_bytes(b"MATLAB 7.3 MAT-file" * 8)
    assert dspace.sniff(p.read_bytes()[:1024], p) is False
