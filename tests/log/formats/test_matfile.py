"""MATLAB files through maps: matrix columns, struct-array elements, ``*``, v7.3 (HDF5)
written in MATLAB's layout, and path errors that say which component failed."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dbbkit import read_log
from dbbkit.cli import main
from dbbkit.errors import LogParseError, MapError
from dbbkit.log.formats import _matfile as mf
from ..matlab_fixtures import Cell, Struct, dspace_signals, dspace_struct, write_v73


def _matrix(n=20000, seed=1) -> np.ndarray:
    """t, ref, pos, vel, torque, torque, current (the 20000x7 layout of a lab's capture)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    ref = 10 * np.cos(2 * np.pi * t / t[-1])
    pos = ref + rng.normal(0, 1e-3, n)
    return np.column_stack([t, ref, pos, rng.normal(0, 100, n), rng.normal(0, 1, n),
                            rng.normal(0, 1, n), rng.normal(0, 2, n)])


MATRIX_MAP = """format = "mat"
[time]
column = { source = "data", column = 1 }
[columns]
x_cmd = { source = "data", column = 2 }
x_fb = { source = "data", column = 3 }
x_vel = { source = "data", column = 4, scale = 2.0 }
x_cur = { source = "data", column = 7 }
"""


@pytest.mark.parametrize("stored", ["rows", "transposed", "v7.3", "v7.3-transposed"])
def test_matrix_columns(tmp_path, stored):
    data = _matrix()
    p = tmp_path / "m.mat"
    value = data.T if "transposed" in stored else data
    if stored.startswith("v7.3"):
        write_v73(p, {"data": value})
    else:
        scipy.io.savemat(p, {"data": value})
    m = tmp_path / "m.toml"
    m.write_text(MATRIX_MAP)
    log = read_log(p, map=m)
    assert log.n_samples == 20000
    assert np.array_equal(log.t, data[:, 0])
    assert np.array_equal(log["x_cmd"], data[:, 1]) and np.array_equal(log["x_fb"], data[:, 2])
    assert np.array_equal(log["x_vel"], data[:, 3] * 2.0)
    assert np.array_equal(log["x_cur"], data[:, 6])
    # '*' and a bare column name the only variable
    m.write_text(MATRIX_MAP.replace('source = "data", ', 'source = "*", ', 2)
                 .replace('{ source = "data", column = 4, scale = 2.0 }', "{ column = 4 }")
                 .replace('{ source = "data", column = 7 }', "7"))
    log = read_log(p, map=m)
    assert np.array_equal(log["x_cmd"], data[:, 1]) and np.array_equal(log["x_cur"], data[:, 6])
    assert np.array_equal(log["x_vel"], data[:, 3])


def _dspace_tree():
    t, sigs = dspace_signals(200)
    return t, sigs, dspace_struct(t, sigs)


def test_struct_array_elements_and_star(tmp_path):
    t, sigs, s = _dspace_tree()
    p = tmp_path / "run.mat"
    scipy.io.savemat(p, {"run_0509": s})
    m = tmp_path / "m.toml"
    m.write_text('format = "mat"\n[time]\ncolumn = "*.X.Data"\n[columns]\n'
                 'x_cmd = "run_0509.Y(1).Data"\nx_fb = "*.Y(3).Data"\n')
    log = read_log(p, map=m)
    names = list(sigs)
    assert np.array_equal(log.t, t)
    assert np.array_equal(log["x_cmd"], sigs[names[0]])
    assert np.array_equal(log["x_fb"], sigs[names[2]])


def _tree_v5(p: Path, s) -> None:
    scipy.io.savemat(p, {"run": s, "other": np.eye(2)})


def _tree_v73(p: Path, t, sigs) -> None:
    els = [{"Name": name, "Type": "Signal", "Data": d, "Unit": "", "XIndex": 1.0}
           for name, d in sigs.items()]
    write_v73(p, {"run": {"X": {"Name": "Time", "Data": t, "Unit": "s"}, "Y": Struct(els),
                          "Notes": Cell(["a", np.arange(3.0)])},
                  "other": np.eye(2)})


@pytest.mark.parametrize("version", ["v5", "v7.3"])
@pytest.mark.parametrize("path,match", [
    ("run.Y.Data", "'run.Y' is a 1x12 struct array .*pick one element, e.g. run.Y\\(1\\).Data"),
    ("run.Y(13).Data", "'run.Y' is a 1x12 struct array .*element 13 is out of range \\(1..12\\)"),
    ("run.Z", "'run' has no field 'Z'; it is a struct \\(fields: .*X, Y"),
    ("nope.X.Data", "no variable 'nope' in r.mat \\(it has: (run, other|other, run)\\)"),
    ("run.Y[1].Data", "malformed path .* index struct and cell arrays 1-based"),
    ("run.Y.1.Data", "malformed path"),
    ("*.X.Data", "'\\*' stands for the only variable of the file, but r.mat holds 2"),
    ("other", "'other' is a 2x2 double matrix; pick a column"),
    ("run.Y(2).Name", "'run.Y\\(2\\).Name' is a char array .*not numeric"),
    ("run.X.Data.Foo", "'run.X.Data' is a 1x200 double vector, not a struct"),
    ("run.X(1)(2)", "'run.X\\(1\\)' is a struct.*element 2 is out of range"),
])
def test_failing_paths_name_the_component_and_what_is_there(tmp_path, version, path, match):
    t, sigs, s = _dspace_tree()
    p = tmp_path / "r.mat"
    _tree_v5(p, s) if version == "v5" else _tree_v73(p, t, sigs)
    m = tmp_path / "m.toml"
    m.write_text(f'format = "mat"\n[time]\nperiod_s = 0.001\n[columns]\n'
                 f'x_cmd = "run.X.Data"\nx_fb = "{path}"\n')
    with pytest.raises(MapError, match=match) as info:
        read_log(p, map=m)
    assert info.value.path == str(m) and info.value.field == "columns.x_fb"


def test_column_errors(tmp_path):
    p = tmp_path / "m.mat"
    scipy.io.savemat(p, {"data": _matrix(50), "v": np.arange(50.0)})
    m = tmp_path / "m.toml"
    for spec, match in [('{ source = "data", column = 8 }', "column 8 is out of range \\(1..7\\)"),
                        ('{ source = "v", column = 2 }', "only column 1"),
                        ('{ source = "data", column = 0 }', "column number >= 1")]:
        m.write_text(f'format = "mat"\n[time]\nperiod_s = 0.001\n[columns]\n'
                     f'x_cmd = "v"\nx_fb = {spec}\n')
        with pytest.raises(MapError, match=match):
            read_log(p, map=m)


def test_v73_cells_chars_logical_and_empty(tmp_path):
    p = tmp_path / "c.mat"
    write_v73(p, {"c": Cell([np.arange(4.0), "héllo", Cell([np.ones((2, 3))])]),
                  "flag": np.array([[True, False, True]]), "name": "", "s": {"a": 1.0}})
    tree = mf.load(p)
    assert list(tree) == ["c", "flag", "name", "s"]
    assert np.array_equal(mf.vector(mf.resolve(tree, "c{1}", "c.mat"), "c{1}"), np.arange(4.0))
    assert mf.resolve(tree, "c{2}", "c.mat") == "héllo"
    inner = mf.resolve(tree, "c{3}{1}", "c.mat")
    assert inner.shape == (2, 3)
    assert mf.resolve(tree, "flag", "c.mat").dtype == bool
    assert mf.resolve(tree, "name", "c.mat") == ""
    assert mf.resolve(tree, "s(1).a", "c.mat").item() == 1.0
    with pytest.raises(mf.PathError, match="index cells with braces"):
        mf.resolve(tree, "c(1)", "c.mat")


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arr=hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, max_side=6),
                      elements=st.floats(allow_nan=False, allow_infinity=False)),
       n=st.integers(1, 4))
def test_v5_and_v73_give_the_same_tree(tmp_path, arr, n):
    """The same values written by scipy (v5) and in MATLAB's HDF5 layout read alike."""
    els = [{"Data": arr + k, "Name": f"s{k}"} for k in range(n)]
    dt = [("Data", "O"), ("Name", "O")]
    sa = np.zeros((1, n), dtype=dt)
    for k, el in enumerate(els):
        sa[0, k] = (el["Data"], el["Name"])
    a, b = tmp_path / "a.mat", tmp_path / "b.mat"
    scipy.io.savemat(a, {"m": arr, "s": sa})
    write_v73(b, {"m": arr, "s": Struct(els)})
    ta, tb = mf.load(a), mf.load(b)
    assert np.array_equal(ta["m"], tb["m"]) and ta["m"].shape == arr.shape
    for k in range(n):
        pa = mf.resolve(ta, f"s({k + 1}).Data", "a")
        pb = mf.resolve(tb, f"s({k + 1}).Data", "b")
        assert np.array_equal(pa, arr + k) and np.array_equal(pb, arr + k)
        assert mf.resolve(tb, f"s({k + 1}).Name", "b") == f"s{k}"
    for c in range(1, min(arr.shape) + 1 if min(arr.shape) > 1 else 2):
        va = mf.vector(ta["m"], "m", c if min(arr.shape) > 1 else None)
        vb = mf.vector(tb["m"], "m", c if min(arr.shape) > 1 else None)
        assert np.array_equal(va, vb)


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=30))
def test_parse_path_raises_only_path_errors(text):
    try:
        parts = mf.parse_path(text)
    except mf.PathError as exc:
        assert len(str(exc)) < 300
    else:
        assert parts[0][0] == "var"


def test_non_finite_and_length_mismatch_are_parse_errors(tmp_path):
    p = tmp_path / "m.mat"
    a = np.arange(10.0)
    b = a.copy()
    b[4] = np.nan
    scipy.io.savemat(p, {"a": a, "b": b, "c": np.arange(9.0)})
    m = tmp_path / "m.toml"
    m.write_text('format = "mat"\n[time]\nperiod_s = 0.001\n[columns]\nx_cmd = "a"\nx_fb = "b"\n')
    with pytest.raises(LogParseError, match="non-finite value at sample 5"):
        read_log(p, map=m)
    m.write_text('format = "mat"\n[time]\nperiod_s = 0.001\n[columns]\nx_cmd = "a"\nx_fb = "c"\n')
    with pytest.raises(LogParseError, match="'c' has 9 samples, 'a' 10"):
        read_log(p, map=m)


def test_not_a_mat_file(tmp_path):
    p = tmp_path / "x.mat"
    p.write_bytes(b"MATLAB 5.0 MAT-file" + b"\0" * 200)
    m = tmp_path / "m.toml"
    m.write_text('format = "mat"\n[time]\nperiod_s = 0.001\n[columns]\nx_cmd = "a"\nx_fb = "b"\n')
    with pytest.raises(LogParseError):
        read_log(p, map=m)


@pytest.mark.parametrize("spec,field", [
    ('"run.Y.Data"', "columns.x_fb"),
    ('{ source = "data", column = 9 }', "columns.x_fb"),
])
def test_cli_path_errors_one_line_exit_2_nothing_written(tmp_path, capsys, spec, field):
    t, sigs, s = _dspace_tree()
    p = tmp_path / "r.mat"
    scipy.io.savemat(p, {"run": s, "data": _matrix(200)})
    m = tmp_path / "m.toml"
    m.write_text(f'format = "mat"\n[time]\ncolumn = "run.X.Data"\n[columns]\n'
                 f'x_cmd = "run.Y(1).Data"\nx_fb = {spec}\n')
    out = tmp_path / "o.parquet"
    assert main(["convert", str(p), str(out), "--map", str(m)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(m) in err[0] and f"field '{field}'" in err[0]
    assert not out.exists()


def test_damaged_v5_structure_is_refused_before_scipy_parses_it(tmp_path):
    """scipy.io.loadmat trusts element sizes (a damaged file can crash it): every size is
    checked first, and a damaged file is a parse error."""
    import struct
    from ..matlab_fixtures import write_dspace
    p = tmp_path / "c.mat"
    write_dspace(p, n=300)
    data = p.read_bytes()
    mf.check_v5(data)                                        # intact: no complaint
    cut = tmp_path / "cut.mat"
    cut.write_bytes(data[:7255])
    with pytest.raises(LogParseError, match="damaged MAT file: element at byte 128 claims"):
        mf.load(cut)
    # a numeric array whose data element claims more bytes than its dimensions hold
    arr = tmp_path / "a.mat"
    scipy.io.savemat(arr, {"v": np.arange(4.0)})
    raw = bytearray(arr.read_bytes())
    k = raw.rfind(struct.pack("<II", 9, 32))                 # miDOUBLE, 4 values
    raw[k + 4:k + 8] = struct.pack("<I", 24)
    arr.write_bytes(bytes(raw))
    with pytest.raises(LogParseError, match="has 24 bytes for 1x4 values"):
        mf.load(arr)
