"""Writers of MATLAB files in the layouts dbbkit reads, for the tests (no real captures
are committed): a dSPACE ControlDesk capture through ``scipy.io.savemat`` (v5, struct
arrays) and any tree of values as MATLAB v7.3 through ``h5py`` (MATLAB's HDF5 layout:
``MATLAB_class`` attributes, column-major data stored transposed, cells and the fields
of struct arrays as object references into ``#refs#``)."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

BLOCKS = [("xposr", "Out1"), ("yposr", "Out1"), (" EncoderX", "Pos"), (" EncoderY", "Pos"),
          ("SpeedX", "Out1"), ("SpeedY", "Out1"), ("CurX ", "Iq"), ("CurY", "Iq"),
          ("Ctrl", "ux"), ("Ctrl", "uy"), ("Watch", "Pos"), ("spare", "Out1")]


def dspace_signals(n: int = 3000, period: float = 1e-3, radius: float = 10.0,
                   seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time and 12 signals of a circle capture, keyed by clean block path."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * period
    th = 2 * np.pi * t / (n * period)
    xc, yc = radius * np.cos(th), radius * np.sin(th)
    vals = [xc, yc, xc + rng.normal(0, 1e-3, n), yc + rng.normal(0, 1e-3, n),
            rng.normal(0, 1, n), rng.normal(0, 1, n), rng.normal(0, 0.1, n),
            rng.normal(0, 0.1, n), rng.normal(0, 1, n), rng.normal(0, 1, n),
            np.full(n, 7.0), np.zeros(n)]
    return t, {f"Model Root/{b.strip()}/{port}": v for (b, port), v in zip(BLOCKS, vals)}


def dspace_struct(t: np.ndarray, signals: dict[str, np.ndarray]) -> dict:
    """The ControlDesk struct (X, Y 1xK struct array) as scipy.io.savemat input."""
    dt = [("Name", "O"), ("Type", "O"), ("Data", "O"), ("Unit", "O"), ("XIndex", "O")]
    y = np.zeros((1, len(signals)), dtype=dt)
    for k, ((name, data), (block, port)) in enumerate(zip(signals.items(),
                                                          itertools.cycle(BLOCKS))):
        parts = name.split("/")
        raw = "/".join(f'"{p}"' for p in parts)
        if k < len(BLOCKS) and block != block.strip():
            raw = f'"{parts[0]}"/"{block}"/"{parts[-1]}"'  # padding spaces, as captured
        y[0, k] = (raw, "Signal", data.reshape(1, -1), "", np.array([[1.0]]))
    x = {"Name": "Time", "Type": "Time", "Data": t.reshape(1, -1), "Unit": "s"}
    return {"Description": "capture", "Capture": {"Length": float(t.size)}, "X": x, "Y": y}


def write_dspace(path: Path, name: str = "run_0509", n: int = 3000, *,
                 compress: bool = False, **kw) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    import scipy.io
    t, sigs = dspace_signals(n, **kw)
    scipy.io.savemat(path, {name: dspace_struct(t, sigs)}, do_compression=compress)
    return t, sigs


# ---- MATLAB v7.3 through h5py --------------------------------------------------------
class Struct:
    """A struct array for :func:`write_v73`: ``shape`` and a list of field dicts."""

    def __init__(self, elements: list[dict], shape: tuple[int, int] | None = None):
        self.elements = elements
        self.shape = shape or (1, len(elements))


class Cell:
    def __init__(self, items: list, shape: tuple[int, int] | None = None):
        self.items = items
        self.shape = shape or (1, len(items))


def _cls(arr: np.ndarray) -> bytes:
    return {"f8": b"double", "f4": b"single", "b1": b"logical", "i4": b"int32",
            "i2": b"int16", "u1": b"uint8", "i8": b"int64"}[arr.dtype.str[1:]]


def _field_names(names: list[str]):
    import h5py
    out = np.empty(len(names), dtype=h5py.vlen_dtype(np.dtype("S1")))
    for i, k in enumerate(names):
        out[i] = np.frombuffer(k.encode(), dtype="S1")
    return out


def _put(f, parent, name: str, value, counter) -> None:
    import h5py
    if isinstance(value, dict):
        g = parent.create_group(name)
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        g.attrs["MATLAB_fields"] = _field_names(list(value))
        for k, v in value.items():
            _put(f, g, k, v, counter)
    elif isinstance(value, Struct):
        g = parent.create_group(name)
        g.attrs["MATLAB_class"] = np.bytes_("struct")
        fields = list(value.elements[0])
        g.attrs["MATLAB_fields"] = _field_names(fields)
        for k in fields:
            refs = [_ref(f, el[k], counter) for el in value.elements]
            rows, cols = value.shape
            arr = np.array(refs, dtype=h5py.ref_dtype).reshape(cols, rows)
            parent_ds = g.create_dataset(k, data=arr, dtype=h5py.ref_dtype)
            assert parent_ds is not None
    elif isinstance(value, Cell):
        refs = [_ref(f, v, counter) for v in value.items]
        rows, cols = value.shape
        ds = parent.create_dataset(name, data=np.array(refs, dtype=h5py.ref_dtype)
                                   .reshape(cols, rows), dtype=h5py.ref_dtype)
        ds.attrs["MATLAB_class"] = np.bytes_("cell")
    elif isinstance(value, str):
        codes = np.array([[ord(c)] for c in value] or [[0]], dtype=np.uint16)
        if not value:
            ds = parent.create_dataset(name, data=np.array([1, 0], dtype=np.uint64))
            ds.attrs["MATLAB_empty"] = np.uint8(1)
        else:
            ds = parent.create_dataset(name, data=codes)  # MATLAB 1xn stored as (n, 1)
            ds.attrs["MATLAB_int_decode"] = np.int32(2)
        ds.attrs["MATLAB_class"] = np.bytes_("char")
    else:
        arr = np.asarray(value)
        if arr.ndim == 0:
            arr = arr.reshape(1, 1)
        elif arr.ndim == 1:
            arr = arr.reshape(1, -1)   # MATLAB vectors from numpy 1-D: rows
        ds = parent.create_dataset(name, data=arr.T)  # column-major: stored transposed
        ds.attrs["MATLAB_class"] = np.bytes_(_cls(arr))


def _ref(f, value, counter):
    refs = f.require_group("#refs#")
    name = f"r{next(counter)}"
    _put(f, refs, name, value, counter)
    return refs[name].ref


def write_v73(path: Path, variables: dict) -> None:
    """Write ``variables`` as MATLAB v7.3 does (512-byte user block with MATLAB's text)."""
    import h5py
    with h5py.File(path, "w", userblock_size=512) as f:
        counter = itertools.count()
        for name, value in variables.items():
            _put(f, f, name, value, counter)
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 16 05:00:00 2026 " \
           b"HDF5 schema 1.00 ."
    with open(path, "r+b") as fh:
        fh.write(text.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02IM")


def write_dspace_v73(path: Path, name: str = "test115", n: int = 2000, **kw
                     ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    t, sigs = dspace_signals(n, **kw)
    els = []
    for k, (sname, data) in enumerate(sigs.items()):
        block, port = BLOCKS[k]
        els.append({"Name": f'"Model Root"/"{block}"/"{port}"', "Type": "Signal",
                    "Data": data, "Unit": "", "XIndex": 1.0})
    write_v73(path, {name: {"X": {"Name": "Time", "Type": "Time", "Data": t, "Unit": "s"},
                            "Y": Struct(els), "Description": "capture"}})
    return t, sigs
