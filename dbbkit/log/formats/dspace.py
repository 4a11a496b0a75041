"""dSPACE ControlDesk captures (MATLAB ``.mat``, v5 to v7.3), format ``dspace``.

ControlDesk saves a measurement as one top-level struct whose name changes with every
capture (``run_0509``, ``test115``...)::

    run_0509.X        struct (or 1xM struct array, one per raster): Name, Type, Data, Unit
    run_0509.X.Data   1xN time [s]
    run_0509.Y        1xK struct array, one element per signal:
                      Name, Type, Data (1xN), Unit, XIndex (which X is its time base)
    run_0509.Y(1).Name = '"Model Root"/" EncoderX"/"Pos"'       (the block path)

Each signal is named by its block path with the quotes and the padding spaces of each
component removed: ``Model Root/EncoderX/Pos``. The file is recognised by this layout,
whatever the top-level name. It has no canonical signal names, so it is read through a
column map with ``format = "dspace"`` whose sources name signals by full path, by a
unique trailing part (``EncoderX/Pos``) or by a unique block name (``EncoderX``),
case-insensitively (:func:`find_signal`); time is ``X.Data`` unless ``[time]`` says
otherwise. ``dbbkit info capture.mat`` lists the signals (:func:`capture`).
"""
from __future__ import annotations

import re
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError, UsageError
from dbbkit.log.formats import _matfile as mf
from dbbkit.log.logformat import LogFormat


@dataclass(frozen=True)
class Signal:
    """One captured signal (one element of ``Y``).

    Attributes
    ----------
    name : str
        Cleaned block path, ``Model Root/EncoderX/Pos``.
    raw_name : str
        ``Y(k).Name`` as stored.
    unit : str
        ``Y(k).Unit`` (often empty in ControlDesk captures).
    data : ndarray
        The samples, float64, read-only.
    x_index : int
        1-based element of ``X`` that is this signal's time base.
    index : int
        1-based position in ``Y``.
    """

    name: str
    raw_name: str
    unit: str
    data: np.ndarray
    x_index: int
    index: int

    @property
    def parts(self) -> tuple[str, ...]:
        """The components of ``name``, e.g. ``("Model Root", "EncoderX", "Pos")``."""
        return tuple(self.name.split("/"))


@dataclass(frozen=True)
class Capture:
    """A ControlDesk capture: the top-level variable name, the time bases, the signals.

    Attributes
    ----------
    variable : str
        Name of the MATLAB variable holding the capture.
    times : tuple of numpy.ndarray
        The time bases ``X(k).Data`` (in their own units, usually s).
    time_units : tuple of str
        ``X(k).Unit`` of each time base (often empty).
    signals : tuple of Signal
        The signals ``Y(k)``.
    """

    variable: str
    times: tuple[np.ndarray, ...]
    time_units: tuple[str, ...]
    signals: tuple[Signal, ...]


def clean_name(raw: str) -> str:
    """``'"Model Root"/" EncoderX"/"Pos"'`` -> ``'Model Root/EncoderX/Pos'``.

    Quoted components may contain ``/``; unquoted paths are split at ``/``. Runs of
    white space (Simulink block names may hold line breaks) become one space.

    Parameters
    ----------
    raw : str
        ``Y(k).Name`` as stored.

    Returns
    -------
    str
        The block path, components joined by ``/``.
    """
    quoted = re.findall(r'"([^"]*)"', raw)
    parts = quoted if quoted else raw.split("/")
    parts = [re.sub(r"\s+", " ", p).strip() for p in parts]
    return "/".join(p for p in parts if p)


def _text(node: Any) -> str:
    if isinstance(node, str):
        return node
    if isinstance(node, np.ndarray) and node.size == 0:
        return ""
    return ""


def _layout(tree: dict[str, Any]) -> tuple[str, mf.MatStruct, mf.MatStruct, mf.MatStruct] | None:
    if len(tree) != 1:
        return None
    name, top = next(iter(tree.items()))
    if not isinstance(top, mf.MatStruct) or len(top.elements) != 1:
        return None
    if "X" not in top.fields or "Y" not in top.fields:
        return None
    x, y = top.elements[0]["X"], top.elements[0]["Y"]
    if not (isinstance(x, mf.MatStruct) and "Data" in x.fields and x.elements):
        return None
    if not (isinstance(y, mf.MatStruct) and {"Name", "Data"} <= set(y.fields) and y.elements):
        return None
    return name, top, x, y


def capture(path: str | Path) -> Capture:
    """Read a ControlDesk capture's signals.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.mat`` file (v5 or v7.3).

    Returns
    -------
    Capture
        The time bases and signals.

    Raises
    ------
    LogParseError
        Not a MATLAB file, or not the ControlDesk layout (the message says what is there).
    """
    p = Path(path)
    tree = mf.load(p)
    found = _layout(tree)
    if found is None:
        shown = "; ".join(f"'{k}' is {mf.describe(v)}" for k, v in list(tree.items())[:4])
        raise LogParseError("not a dSPACE ControlDesk capture (one struct with fields X and "
                            f"Y(k).Name/Data expected): {shown or 'no variables'}", path=p)
    name, _, x, y = found
    times, units = [], []
    for k, el in enumerate(x.elements):
        where = f"{name}.X({k + 1}).Data" if len(x.elements) > 1 else f"{name}.X.Data"
        try:
            times.append(mf.vector(el["Data"], where))
        except mf.PathError as exc:
            raise LogParseError(str(exc), path=p, field=where) from None
        units.append(_text(el.get("Unit", "")))
    signals = []
    for k, el in enumerate(y.elements):
        where = f"{name}.Y({k + 1})"
        raw = _text(el["Name"])
        try:
            data = mf.vector(el["Data"], f"{where}.Data")
        except mf.PathError as exc:
            raise LogParseError(str(exc), path=p, field=f"{where}.Data") from None
        xi = 1
        if "XIndex" in y.fields and isinstance(el["XIndex"], np.ndarray) and el["XIndex"].size:
            xi = int(np.asarray(el["XIndex"]).ravel()[0])
        if not 1 <= xi <= len(times):
            raise LogParseError(f"XIndex {xi} is out of range (X has {len(times)} "
                                f"element(s))", path=p, field=f"{where}.XIndex")
        data.setflags(write=False)
        signals.append(Signal(clean_name(raw) or f"Y({k + 1})", raw, _text(el.get("Unit", "")),
                              data, xi, k + 1))
    return Capture(name, tuple(times), tuple(units), tuple(signals))


def find_signal(cap: Capture, query: str) -> Signal:
    """The signal a map names by ``query``.

    ``query`` is its full path, a unique trailing part of the path (``EncoderX/Pos``,
    ``Pos``) or a unique block name (``EncoderX``: the component before the port name),
    compared case-insensitively, quotes and padding ignored.

    Parameters
    ----------
    cap : Capture
        The capture.
    query : str
        The name the map gives.

    Returns
    -------
    Signal
        The one signal that matches.

    Raises
    ------
    LookupError
        No signal or several match; the message lists the candidates.
    """
    want = tuple(p.lower() for p in clean_name(query).split("/") if p)
    if not want:
        raise LookupError(f"empty signal name; the capture has: {_names(cap.signals)}")
    sigs = cap.signals
    lowered = [tuple(p.lower() for p in s.parts) for s in sigs]
    for test in (lambda parts: parts == want,
                 lambda parts: parts[-len(want):] == want,
                 lambda parts: len(want) == 1 and len(parts) >= 2 and parts[-2] == want[0]):
        hits = [s for s, parts in zip(sigs, lowered) if len(parts) >= len(want) and test(parts)]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise LookupError(f"'{query}' is ambiguous: it matches {_names(hits)}; "
                              f"name one of them by a longer path")
    raise LookupError(f"no signal '{query}' in the capture (it has: {_names(sigs)})")


def _names(sigs: Any) -> str:
    names = [s.name for s in sigs]
    return ", ".join(names[:16]) + (f", ... ({len(names)} signals)" if len(names) > 16 else "")


# ---- sniffing ----------------------------------------------------------------------
def _element(buf: bytes, pos: int, e: str) -> tuple[int, bytes, int]:
    """One MAT v5 data element at ``pos``: (type, data, next position)."""
    word = struct.unpack_from(e + "I", buf, pos)[0]
    if word >> 16:  # small data element: size in the upper half, data in the next 4 bytes
        return word & 0xFFFF, buf[pos + 4: pos + 4 + (word >> 16)], pos + 8
    nbytes = struct.unpack_from(e + "I", buf, pos + 4)[0]
    data = buf[pos + 8: pos + 8 + nbytes]
    return word, data, pos + 8 + nbytes + (-nbytes % 8)


def _v5_first_struct_fields(head: bytes) -> list[str] | None:
    """Field names of the first variable of a MAT v5 file if it is a 1x1 struct."""
    if len(head) < 136 or not head.startswith(b"MATLAB 5.0 MAT-file"):
        return None
    e = {b"IM": "<", b"MI": ">"}.get(head[126:128])
    if e is None:
        return None
    kind, nbytes = struct.unpack_from(e + "II", head, 128)
    if kind == 15:  # miCOMPRESSED: inflate only the start
        buf = zlib.decompressobj().decompress(head[136:136 + nbytes], 65536)
    elif kind == 14:
        buf = head[128:]
    else:
        return None
    kind, _ = struct.unpack_from(e + "II", buf, 0)
    if kind != 14:
        return None
    _, flags, pos = _element(buf, 8, e)
    if len(flags) < 4 or struct.unpack_from(e + "I", flags, 0)[0] & 0xFF != 2:  # mxSTRUCT
        return None
    _, dimdata, pos = _element(buf, pos, e)
    shape = struct.unpack_from(e + f"{len(dimdata) // 4}i", dimdata, 0)
    if int(np.prod(shape)) != 1:
        return None
    _, _, pos = _element(buf, pos, e)  # name
    _, lendata, pos = _element(buf, pos, e)
    flen = struct.unpack_from(e + "i", lendata, 0)[0]
    _, names, pos = _element(buf, pos, e)
    if flen <= 0:
        return None
    return [names[i:i + flen].split(b"\0", 1)[0].decode("latin-1")
            for i in range(0, len(names), flen)]


def _h5_candidate(path: Path) -> bool:
    import h5py
    try:
        with h5py.File(path, "r") as f:
            names = [k for k in f.keys() if not k.startswith("#")]
            if len(names) != 1 or not isinstance(f[names[0]], h5py.Group):
                return False
            g = f[names[0]]
            return "X" in g and "Y" in g and isinstance(g["X"], h5py.Group) \
                and isinstance(g["Y"], h5py.Group) and "Data" in g["Y"] and "Name" in g["Y"]
    except (OSError, KeyError, ValueError, RuntimeError):
        return False  # a MATLAB 7.3 header without a readable HDF5 body: not a capture


def sniff(head: bytes, path: Path) -> bool:
    """True for a ControlDesk capture.

    A cheap check of the head (the first variable is a struct with fields X and Y, or
    the v7.3 equivalent), then the full layout. Never raises.

    Parameters
    ----------
    head : bytes
        The first bytes of the file.
    path : pathlib.Path
        The file (not read again).

    Returns
    -------
    bool
        Whether this is a ControlDesk capture.
    """
    try:
        if mf.is_hdf5(head):
            if not _h5_candidate(path):
                return False
        else:
            fields = _v5_first_struct_fields(head)
            if fields is None or "X" not in fields or "Y" not in fields:
                return False
        return _layout(mf.load(path)) is not None
    except Exception:  # a sniffer never raises: damaged or foreign files are simply not ours
        return False


def read(path: Path, **_: Any) -> Any:
    """A capture has no canonical names: reading it needs a map (the error says how).

    Parameters
    ----------
    path : pathlib.Path
        The capture.
    **_ : Any
        Reader options, ignored.

    Returns
    -------
    NoReturn
        Never returns.

    Raises
    ------
    UsageError
        Always: read it with ``--map MAP.toml`` (``format = "dspace"``).
    LogParseError
        The file is not a ControlDesk capture.
    """
    cap = capture(path)
    raise UsageError(f"a dSPACE ControlDesk capture ({len(cap.signals)} signals) is read "
                     f"through a column map with format = \"dspace\" (--map MAP.toml); "
                     f"'dbbkit info {path.name}' lists the signals",
                     path=path, field="map")


FORMAT = LogFormat("dspace", (".mat",), sniff, read, None,
                   "dSPACE ControlDesk capture (.mat v5/v7.3: struct with X and Y(k) "
                   "signals), read through a map with format = \"dspace\"")
