"""MATLAB files as one neutral tree, and the paths a column map uses to reach into it.

Both MATLAB containers are read into the same nodes, in MATLAB's own shapes and
1-based, column-major element order:

* v4 to v7 files through :func:`scipy.io.loadmat`;
* v7.3 (HDF5) files through ``h5py``: numeric datasets are transposed back from
  HDF5's row-major storage, ``char`` datasets (UTF-16 code units) become text,
  ``cell`` datasets and the fields of struct arrays are followed through their
  object references (MATLAB's ``#refs#`` group).

A node is a numeric :class:`numpy.ndarray` (2-D or more, as MATLAB sees it), a
``str`` (a char array), a :class:`MatStruct`, a :class:`MatCell` or a
:class:`MatOther` (objects, sparse matrices, function handles: described, never read).

A *path* names one value: a variable (or ``*`` for the only variable of the file),
then any of ``.field``, ``(k)`` (1-based element of a struct array, as in MATLAB) and
``{k}`` (cell element), e.g. ``trace.Y(2).Data`` or ``*.X.Data``. :func:`resolve`
follows it and, when it fails, says which component did not resolve and what is
there (``'run.Y' is a 1x12 struct array ...``).
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbbkit.errors import LogParseError, excerpt


@dataclass(frozen=True)
class MatStruct:
    """A MATLAB struct or struct array.

    Attributes
    ----------
    shape : tuple of int
        MATLAB dimensions (``(1, 1)`` for a scalar struct, ``(1, 12)`` for a 1x12 array).
    fields : tuple of str
        Field names, in the file's order.
    elements : tuple of dict
        One ``{field: node}`` per element, in MATLAB's column-major (linear index) order.
    """

    shape: tuple[int, ...]
    fields: tuple[str, ...]
    elements: tuple[dict[str, Any], ...]


@dataclass(frozen=True)
class MatCell:
    """A MATLAB cell array: ``items`` in column-major order."""

    shape: tuple[int, ...]
    items: tuple[Any, ...]


@dataclass(frozen=True)
class MatOther:
    """A value dbbkit does not read (object, sparse matrix, function handle...)."""

    what: str


class PathError(LookupError):
    """A path into a MATLAB tree that does not resolve; the message says where and why."""


def dims(shape: tuple[int, ...]) -> str:
    """MATLAB's ``20000x7`` notation."""
    return "x".join(str(int(s)) for s in shape) if shape else "1x1"


def describe(node: Any) -> str:
    """What a node is, in MATLAB's words: ``a 20000x7 double matrix``,
    ``a 1x12 struct array (fields: Name, Data, ...)``, ``a char array 'Pos'``."""
    if isinstance(node, MatStruct):
        fields = ", ".join(node.fields[:12]) + (", ..." if len(node.fields) > 12 else "")
        if tuple(node.shape) == (1, 1):
            return f"a struct (fields: {fields})"
        return f"a {dims(node.shape)} struct array (fields: {fields})"
    if isinstance(node, MatCell):
        return f"a {dims(node.shape)} cell array"
    if isinstance(node, MatOther):
        return node.what
    if isinstance(node, str):
        return f"a char array {excerpt(node)}"
    arr = np.asarray(node)
    kind = arr.dtype.kind
    cls = {"f": "single" if arr.dtype == np.float32 else "double", "b": "logical",
           "c": "complex"}.get(kind, f"{'u' if kind == 'u' else ''}int{arr.dtype.itemsize * 8}")
    if kind not in "fbciu":
        cls = str(arr.dtype)
    if arr.size == 0:
        return f"an empty {dims(arr.shape)} {cls} array"
    nontrivial = sum(1 for s in arr.shape if s > 1)
    what = "scalar" if nontrivial == 0 else "vector" if nontrivial == 1 else "matrix"
    if arr.ndim > 2:
        what = "array"
    return f"a {dims(arr.shape)} {cls} {what}"


# ---- loading -----------------------------------------------------------------------
_CACHE: dict[tuple[str, int, int], dict[str, Any]] = {}


def is_hdf5(head: bytes) -> bool:
    """True if ``head`` is a MATLAB v7.3 file (HDF5 with MATLAB's 512-byte user block)."""
    return head[:19] == b"MATLAB 7.3 MAT-file" or head[512:520] == b"\x89HDF\r\n\x1a\n" \
        or head[:8] == b"\x89HDF\r\n\x1a\n"


def load(path: str | os.PathLike) -> dict[str, Any]:
    """The variables of a MATLAB file as nodes, by name, in file order.

    The last file loaded is cached (keyed by path, size and modification time), so
    sniffing a file and then reading it parses it once.

    Raises
    ------
    LogParseError
        Not a MATLAB file, or a damaged one.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise LogParseError(f"cannot read: {exc.strerror}", path=p) from None
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key in _CACHE:
        return _CACHE[key]
    with open(p, "rb") as fh:
        head = fh.read(1024)
    try:
        tree = _load_h5(p) if is_hdf5(head) else _load_scipy(p)
    except LogParseError:
        raise
    except MemoryError:
        raise
    except Exception as exc:
        raise LogParseError(f"not a readable MATLAB .mat file ({type(exc).__name__}: "
                            f"{excerpt(str(exc), 120, quote=False)})", path=p) from None
    _CACHE.clear()
    _CACHE[key] = tree
    return tree


def forget() -> None:
    """Drop the cached tree (a reader calls it once the log is built)."""
    _CACHE.clear()


def _load_scipy(p: Path) -> dict[str, Any]:
    import scipy.io
    with open(p, "rb") as fh:
        head = fh.read(128)
    if len(head) == 128 and head[:6] == b"MATLAB" and head[126:128] in (b"IM", b"MI"):
        try:
            check_v5(p.read_bytes())
        except LogParseError as exc:
            exc.path = str(p)
            raise
    try:
        raw = scipy.io.loadmat(p, squeeze_me=False, struct_as_record=True,
                               chars_as_strings=True)
    except NotImplementedError:  # v7.3 without the usual header text
        return _load_h5(p)
    return {k: _from_scipy(v) for k, v in raw.items() if not k.startswith("__")}


def _from_scipy(obj: Any) -> Any:
    import scipy.io.matlab as sm
    import scipy.sparse
    if isinstance(obj, np.ndarray):
        if obj.dtype.names:
            names = tuple(obj.dtype.names)
            flat = obj.ravel(order="F")
            elements = tuple({f: _from_scipy(el[f]) for f in names} for el in flat)
            return MatStruct(tuple(obj.shape), names, elements)
        if obj.dtype.kind == "U":
            return "\n".join(str(s) for s in obj.ravel(order="F"))
        if obj.dtype == object:
            if isinstance(obj, sm.MatlabOpaque) or (obj.dtype.names is None and obj.shape == ()):
                return MatOther("a MATLAB object (not readable)")
            return MatCell(tuple(obj.shape), tuple(_from_scipy(x) for x in obj.ravel(order="F")))
        obj.setflags(write=False)
        return obj
    if scipy.sparse.issparse(obj):
        return MatOther(f"a {dims(obj.shape)} sparse matrix (not readable; save it full)")
    return MatOther(f"a MATLAB {type(obj).__name__} (not readable)")


def _attr(obj: Any, name: str) -> Any:
    v = obj.attrs.get(name)
    if isinstance(v, bytes):
        return v.decode("ascii", "replace")
    if isinstance(v, np.ndarray) and v.dtype.kind == "S" and v.size == 1:
        return v.item().decode("ascii", "replace")
    return v


def _load_h5(p: Path) -> dict[str, Any]:
    import h5py
    with h5py.File(p, "r") as f:
        return {k: _from_h5(f, f[k], 0) for k in f.keys() if not k.startswith("#")}


def _struct_field_names(g: Any) -> list[str]:
    names = g.attrs.get("MATLAB_fields")
    if names is None:
        return list(g.keys())
    out = []
    for n in names:
        arr = np.asarray(n)
        out.append(b"".join(arr.astype("S1").tolist()).decode("ascii", "replace")
                   if arr.ndim else arr.astype(str).item())
    return [n for n in out if n in g] + [k for k in g.keys() if k not in out]


def _from_h5(f: Any, obj: Any, depth: int) -> Any:
    import h5py
    if depth > 64:
        return MatOther("a value nested too deeply")
    cls = _attr(obj, "MATLAB_class")
    if isinstance(obj, h5py.Group):
        if cls not in (None, "struct"):
            return MatOther(f"a MATLAB object of class '{cls}' (not readable)")
        fields = _struct_field_names(obj)
        members = {k: obj[k] for k in fields}
        is_array = members and all(
            isinstance(m, h5py.Dataset) and m.dtype == h5py.ref_dtype
            and _attr(m, "MATLAB_class") is None for m in members.values())
        if not is_array:
            return MatStruct((1, 1), tuple(fields),
                             ({k: _from_h5(f, m, depth + 1) for k, m in members.items()},))
        shapes = {m.shape for m in members.values()}
        if len(shapes) != 1:
            raise LogParseError(f"struct array '{obj.name}' has fields of different sizes")
        shape = tuple(reversed(next(iter(shapes))))
        refs = {k: m[()].ravel() for k, m in members.items()}
        n = int(np.prod(shape))
        elements = tuple({k: _from_h5(f, f[refs[k][i]], depth + 1) for k in fields}
                         for i in range(n))
        return MatStruct(shape, tuple(fields), elements)
    # a dataset
    if _attr(obj, "MATLAB_empty"):
        shape = tuple(int(s) for s in np.asarray(obj[()]).ravel()[::-1]) or (0, 0)
        if cls == "char":
            return ""
        if cls == "struct":
            return MatStruct(shape, (), ())
        if cls == "cell":
            return MatCell(shape, ())
        return np.zeros(shape)
    data = obj[()]
    if obj.dtype == h5py.ref_dtype:
        arr = np.asarray(data)
        shape = tuple(reversed(arr.shape))
        return MatCell(shape, tuple(_from_h5(f, f[r], depth + 1) for r in arr.ravel()))
    arr = np.asarray(data)
    if cls == "char":
        codes = arr.T.reshape(arr.T.shape[0], -1) if arr.ndim else arr.reshape(1, 1)
        return "\n".join("".join(chr(int(c)) for c in row) for row in codes)
    if arr.dtype.names and set(arr.dtype.names) >= {"real", "imag"}:
        arr = arr["real"] + 1j * arr["imag"]
    if arr.dtype.kind not in "fiub c":
        return MatOther(f"a MATLAB '{cls or arr.dtype}' value (not readable)")
    if cls == "logical":
        arr = arr.astype(bool)
    out = np.ascontiguousarray(arr.T) if arr.ndim >= 2 else arr.reshape(1, -1)
    out.setflags(write=False)
    return out


# ---- paths -------------------------------------------------------------------------
_TOKEN = re.compile(r"\.([A-Za-z_]\w*)|\((\d+)\)|\{(\d+)\}")
_FIRST = re.compile(r"\*|[A-Za-z_][\w-]*")


def parse_path(path: str) -> list[tuple[str, Any]]:
    """Split a path into ``[("var", name), ("field", f), ("index", k), ("cell", k)]``.

    Raises
    ------
    PathError
        Malformed path; the message points at the offending part.
    """
    m = _FIRST.match(path)
    if not m:
        raise PathError(f"malformed path {excerpt(path)}: it must start with a variable "
                        f"name or '*'")
    parts: list[tuple[str, Any]] = [("var", m.group(0))]
    pos = m.end()
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if not m:
            rest = path[pos:]
            hint = ""
            if rest[:1] == "[" or re.match(r"\.\d", rest):
                hint = "; index struct and cell arrays 1-based as in MATLAB: Y(2).Data, C{2}"
            raise PathError(f"malformed path {excerpt(path)} at {excerpt(rest, 20)}{hint}")
        if m.group(1) is not None:
            parts.append(("field", m.group(1)))
        else:
            k = int(m.group(2) or m.group(3))
            if k < 1:
                raise PathError(f"malformed path {excerpt(path)}: indexes are 1-based")
            parts.append(("index" if m.group(2) else "cell", k))
        pos = m.end()
    return parts


def _show(names: list[str]) -> str:
    return ", ".join(names[:12]) + (" ..." if len(names) > 12 else "")


def resolve(tree: dict[str, Any], path: str, file_name: str) -> Any:
    """The node at ``path`` in ``tree`` (see the module docstring).

    Raises
    ------
    PathError
        The message names the first component that does not resolve and what is there.
    """
    parts = parse_path(path)
    name = parts[0][1]
    if name == "*":
        if len(tree) != 1:
            raise PathError(f"'*' stands for the only variable of the file, but {file_name} "
                            f"holds {len(tree)}: {_show(list(tree))}")
        name = next(iter(tree))
    if name not in tree:
        raise PathError(f"no variable '{name}' in {file_name} (it has: {_show(list(tree))})")
    node = tree[name]
    where = name
    for kind, arg in parts[1:]:
        if kind == "field":
            if not isinstance(node, MatStruct):
                raise PathError(f"'{where}' is {describe(node)}, not a struct; it has no "
                                f"field '{arg}'")
            if arg not in node.fields:
                raise PathError(f"'{where}' has no field '{arg}'; it is {describe(node)}")
            if len(node.elements) != 1:
                raise PathError(f"'{where}' is {describe(node)}; pick one element, e.g. "
                                f"{where}(1).{arg}")
            node = node.elements[0][arg]
            where = f"{where}.{arg}"
        elif kind == "index":
            if isinstance(node, MatStruct):
                if arg > len(node.elements):
                    raise PathError(f"'{where}' is {describe(node)}; element {arg} is out of "
                                    f"range (1..{len(node.elements)})")
                node = MatStruct((1, 1), node.fields, (node.elements[arg - 1],))
            elif isinstance(node, MatCell):
                raise PathError(f"'{where}' is {describe(node)}; index cells with braces: "
                                f"{where}{{{arg}}}")
            else:
                raise PathError(f"'{where}' is {describe(node)}; a column of a matrix is "
                                f"{{ source = \"{where}\", column = N }}")
            where = f"{where}({arg})"
        else:  # cell
            if not isinstance(node, MatCell):
                raise PathError(f"'{where}' is {describe(node)}, not a cell array")
            if arg > len(node.items):
                raise PathError(f"'{where}' is {describe(node)}; element {arg} is out of "
                                f"range (1..{len(node.items)})")
            node = node.items[arg - 1]
            where = f"{where}{{{arg}}}"
    return node


def vector(node: Any, where: str, column: int | None = None) -> np.ndarray:
    """A numeric node as a float64 vector: a row or column vector, or column ``column``
    (1-based) of a matrix. A matrix with more columns than rows is taken as stored
    transposed (one signal per row), so ``column = k`` is then its row ``k``.

    Raises
    ------
    PathError
        Not numeric, not real, a matrix without ``column``, or ``column`` out of range.
    """
    if isinstance(node, (MatStruct, MatCell, MatOther, str)):
        raise PathError(f"'{where}' is {describe(node)}, not numeric")
    arr = np.asarray(node)
    if arr.dtype.kind == "c":
        raise PathError(f"'{where}' is {describe(node)}; dbbkit reads real values only")
    if arr.dtype.kind not in "fiub":
        raise PathError(f"'{where}' is {describe(node)}, not numeric")
    if arr.ndim > 2:
        squeezed = arr.reshape([s for s in arr.shape if s != 1] or [1])
        if squeezed.ndim > 2:
            raise PathError(f"'{where}' is {describe(node)}; dbbkit reads vectors and "
                            f"matrix columns")
        arr = squeezed if squeezed.ndim == 2 else squeezed.reshape(-1, 1)
    if arr.ndim < 2:
        arr = arr.reshape(-1, 1)
    rows, cols = arr.shape
    if column is None:
        if rows > 1 and cols > 1:
            raise PathError(f"'{where}' is {describe(node)}; pick a column: "
                            f"{{ source = \"{where}\", column = N }} (1-based)")
        return np.asarray(arr, dtype=np.float64).reshape(-1)
    if min(rows, cols) == 1:
        if column != 1:
            raise PathError(f"'{where}' is {describe(node)}; it has only column 1")
        return np.asarray(arr, dtype=np.float64).reshape(-1)
    if cols > rows:  # one signal per row: stored transposed
        arr = arr.T
        rows, cols = cols, rows
    if column > cols:
        raise PathError(f"'{where}' is {describe(node)}; column {column} is out of range "
                        f"(1..{cols})")
    return np.asarray(arr[:, column - 1], dtype=np.float64)


def walk(tree: dict[str, Any], *, max_items: int = 400) -> list[tuple[str, Any]]:
    """Every reachable value as ``(path, node)``, depth first, struct arrays and cells
    expanded element by element (at most ``max_items`` entries)."""
    out: list[tuple[str, Any]] = []

    def visit(where: str, node: Any, depth: int) -> None:
        if len(out) >= max_items or depth > 8:
            return
        out.append((where, node))
        if isinstance(node, MatStruct):
            for i, el in enumerate(node.elements):
                base = where if len(node.elements) == 1 else f"{where}({i + 1})"
                for f in node.fields:
                    visit(f"{base}.{f}", el[f], depth + 1)
        elif isinstance(node, MatCell):
            for i, item in enumerate(node.items):
                visit(f"{where}{{{i + 1}}}", item, depth + 1)

    for name, node in tree.items():
        visit(name, node, 0)
    return out


# ---- MAT v5 structure check ------------------------------------------------------------
#: MAT v5 data types: itemsize in bytes
_MI_SIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2,
            18: 4}
#: mx array classes holding numbers (double, single, int8..uint64)
_MX_NUMERIC = set(range(6, 16))


class _Damaged(ValueError):
    pass


def check_v5(data: bytes) -> None:
    """Check the element structure of a MAT v5 file before it is parsed.

    Every data element must fit inside its parent (and the file), compressed elements
    must inflate, and numeric arrays must hold as many bytes as their dimensions say.
    ``scipy.io.loadmat`` trusts these sizes; on a damaged file it can read out of
    bounds (a crash, not an exception), so dbbkit checks first.

    Raises
    ------
    LogParseError
        The structure is damaged (truncated, a size that does not fit, bad compression).
    """
    import struct
    import zlib
    e = {b"IM": "<", b"MI": ">"}.get(data[126:128])
    if e is None:
        raise LogParseError("damaged MAT v5 header (no endian mark)")

    def tag(buf: bytes, pos: int, end: int) -> tuple[int, int, int, int]:
        if pos + 8 > end:
            raise _Damaged(f"element tag at byte {pos} runs past its end")
        word, nbytes = struct.unpack_from(e + "II", buf, pos)
        if word >> 16:  # small element: 4 bytes of data inside the tag
            n = word >> 16
            if n > 4:
                raise _Damaged(f"small element at byte {pos} claims {n} bytes")
            return word & 0xFFFF, pos + 4, n, pos + 8
        if pos + 8 + nbytes > end:
            raise _Damaged(f"element at byte {pos} claims {nbytes} bytes, {end - pos - 8} left")
        return word, pos + 8, nbytes, pos + 8 + nbytes + (-nbytes % 8 if word != 15 else 0)

    def matrix(buf: bytes, start: int, end: int, depth: int) -> None:
        if depth > 64:
            raise _Damaged("elements nested too deeply")
        if start == end:
            return  # an empty matrix
        kind, dpos, n, pos = tag(buf, start, end)
        if kind != 6 or n < 8:
            raise _Damaged(f"array flags missing at byte {start}")
        cls = struct.unpack_from(e + "I", buf, dpos)[0] & 0xFF
        complex_ = bool(struct.unpack_from(e + "I", buf, dpos)[0] & 0x800)
        kind, dpos, n, pos = tag(buf, pos, end)
        if kind != 5 or n < 8 or n % 4:
            raise _Damaged(f"dimensions missing at byte {pos}")
        shape = struct.unpack_from(e + f"{n // 4}i", buf, dpos)
        if min(shape) < 0:
            raise _Damaged("negative dimension")
        count = 1
        for s in shape:
            count *= s
        kind, dpos, n, pos = tag(buf, pos, end)  # array name
        if cls in _MX_NUMERIC or cls == 4:  # numbers or char
            for _ in range(2 if complex_ else 1):
                kind, dpos, n, pos = tag(buf, pos, end)
                size = _MI_SIZE.get(kind)
                if size is None or n != count * size and not (cls == 4 and kind == 16):
                    raise _Damaged(f"array data at byte {dpos} has {n} bytes for "
                                   f"{'x'.join(map(str, shape))} values")
        elif cls in (1, 2, 3):  # cell, struct, object
            nfields = 1
            if cls == 3:
                kind, dpos, n, pos = tag(buf, pos, end)  # class name
            if cls in (2, 3):
                kind, dpos, n, pos = tag(buf, pos, end)
                if n < 4:
                    raise _Damaged("field name length missing")
                flen = struct.unpack_from(e + "i", buf, dpos)[0]
                kind, dpos, n, pos = tag(buf, pos, end)
                if flen <= 0 and n:
                    raise _Damaged("bad field name length")
                nfields = n // flen if flen > 0 else 0
            for _ in range(count * nfields):
                kind, dpos, n, pos = tag(buf, pos, end)
                if kind != 14:
                    raise _Damaged(f"element at byte {dpos - 8} is not an array")
                matrix(buf, dpos, dpos + n, depth + 1)
        # sparse, function handles and opaque objects: bounded by their tag only

    pos = 128
    while pos < len(data):
        if len(data) - pos < 8:
            break  # trailing padding
        try:
            kind, dpos, n, nxt = tag(data, pos, len(data))
            if kind == 15:
                try:
                    inner = zlib.decompress(data[dpos:dpos + n])
                except zlib.error as exc:
                    raise _Damaged(f"compressed element at byte {pos}: {exc}") from None
                k2, d2, n2, _ = tag(inner, 0, len(inner))
                if k2 == 14:
                    matrix(inner, d2, d2 + n2, 0)
            elif kind == 14:
                matrix(data, dpos, dpos + n, 0)
        except (_Damaged, struct.error) as exc:
            raise LogParseError(f"damaged MAT file: {exc}") from None
        pos = nxt
