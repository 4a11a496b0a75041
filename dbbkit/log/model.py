"""The one in-memory recording model: :class:`ServoLog` and its :class:`Metadata`.

Every reader returns a :class:`ServoLog`; every writer, metric and simulator
consumes or produces one. Signals are float64 numpy arrays keyed by canonical
column name (DESIGN.md, "Canonical signals and metadata"):

``t`` [s]; per axis ``a`` in ``x, y, z``: ``a_cmd``, ``a_fb`` [mm], ``a_vcmd``,
``a_vel`` [rpm], ``a_cur`` [A, or the drive's torque unit stated in metadata].
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from dbbkit.errors import LogValidationError, excerpt

AXES: tuple[str, ...] = ("x", "y", "z")
SUFFIXES: tuple[str, ...] = ("cmd", "fb", "vcmd", "vel", "cur")
SUFFIX_UNITS: Mapping[str, str] = MappingProxyType(
    {"cmd": "mm", "fb": "mm", "vcmd": "rpm", "vel": "rpm", "cur": "A"})
CANONICAL_COLUMNS: tuple[str, ...] = ("t",) + tuple(
    f"{a}_{s}" for a in AXES for s in SUFFIXES)

TESTS = ("circle", "line", "path", "sweep", "prbs", "chirp", "other")
DIRECTIONS = ("ccw", "cw")
PLANES = ("xy", "yz", "zx")
FEEDBACKS = ("encoder", "linear_scale", "ballbar")

#: metadata key -> (type, allowed values or None, positive-only)
_META_SPEC: Mapping[str, tuple[type, tuple[str, ...] | None, bool]] = {
    "sample_period_s": (float, None, True),
    "machine": (str, None, False),
    "test": (str, TESTS, False),
    "controller": (str, None, False),
    "feed_mm_min": (float, None, True),
    "radius_mm": (float, None, True),
    "center_x_mm": (float, None, False),
    "center_y_mm": (float, None, False),
    "direction": (str, DIRECTIONS, False),
    "plane": (str, PLANES, False),
    "lead_mm": (float, None, True),
    "feedback": (str, FEEDBACKS, False),
    "source": (str, None, False),
    "notes": (str, None, False),
}
METADATA_KEYS: tuple[str, ...] = tuple(_META_SPEC)


def unit_of(column: str) -> str:
    """Canonical unit of a canonical column name (``'t'`` -> ``'s'``, ``'x_fb'`` -> ``'mm'``).

    Parameters
    ----------
    column : str
        A canonical column name.

    Returns
    -------
    str
        Its unit (DESIGN.md, "Canonical signals and metadata").

    Raises
    ------
    LogValidationError
        ``column`` is not canonical.
    """
    if column == "t":
        return "s"
    axis, _, suffix = column.partition("_")
    if axis not in AXES or suffix not in SUFFIX_UNITS:
        raise LogValidationError(f"'{column}' is not a canonical column; expected one of "
                                 f"{', '.join(CANONICAL_COLUMNS)}", field=column)
    return SUFFIX_UNITS[suffix]


@dataclass(frozen=True)
class Metadata:
    """Test metadata of a log (DESIGN.md keys). Every field is optional.

    Unknown keys are kept verbatim, as strings, in :attr:`extra`, so that a
    read -> write round trip loses nothing.

    Attributes
    ----------
    sample_period_s, machine, test, controller, feed_mm_min, radius_mm, center_x_mm, \
center_y_mm, direction, plane, lead_mm, feedback, source, notes
        The keys of DESIGN.md "Canonical signals and metadata" (units in the names).
    extra : mapping of str to str
        Every other key.
    """

    sample_period_s: float | None = None
    machine: str | None = None
    test: str | None = None
    controller: str | None = None
    feed_mm_min: float | None = None
    radius_mm: float | None = None
    center_x_mm: float | None = None
    center_y_mm: float | None = None
    direction: str | None = None
    plane: str | None = None
    lead_mm: float | None = None
    feedback: str | None = None
    source: str | None = None
    notes: str | None = None
    extra: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], *, path: str | None = None) -> "Metadata":
        """Parse and check a ``{key: value}`` mapping (values may be strings).

        Parameters
        ----------
        values : mapping of str to object
            Metadata keys and values; unknown keys go to :attr:`extra` as strings.
        path : str, optional
            The file the values came from, for error messages.

        Returns
        -------
        Metadata

        Raises
        ------
        LogValidationError
            A value of the wrong type or out of range; the message names the key.
        """
        kwargs: dict[str, Any] = {}
        extra: dict[str, str] = {}
        for key, raw in values.items():
            key = str(key).strip()
            if key not in _META_SPEC:
                extra[key] = str(raw)
                continue
            if raw is None or (isinstance(raw, str) and raw.strip() == ""):
                continue
            typ, allowed, positive = _META_SPEC[key]
            if typ is float:
                try:
                    val: Any = float(raw)
                except (TypeError, ValueError):
                    raise LogValidationError(f"metadata '{key}' must be a number, got {excerpt(raw)}",
                                             path=path, field=key) from None
                if not np.isfinite(val):
                    raise LogValidationError(f"metadata '{key}' must be finite, got {excerpt(raw)}",
                                             path=path, field=key)
                if positive and val <= 0:
                    raise LogValidationError(f"metadata '{key}' must be > 0, got {excerpt(raw)}",
                                             path=path, field=key)
            else:
                val = str(raw).strip()
                if allowed is not None:
                    val = val.lower()
                    if val not in allowed:
                        raise LogValidationError(
                            f"metadata '{key}' must be one of {', '.join(allowed)}, got {excerpt(raw)}",
                            path=path, field=key)
            kwargs[key] = val
        return cls(**kwargs, extra=extra)

    def to_mapping(self) -> dict[str, Any]:
        """Set keys only, canonical keys first (in DESIGN.md order), then :attr:`extra`.

        Returns
        -------
        dict of str to object
        """
        out: dict[str, Any] = {}
        for key in METADATA_KEYS:
            val = getattr(self, key)
            if val is not None:
                out[key] = val
        out.update(self.extra)
        return out

    def replace(self, **changes: Any) -> "Metadata":
        """A copy with ``changes`` applied (validated like :meth:`from_mapping`).

        Parameters
        ----------
        **changes
            Keys and new values; a value of None removes the key.

        Returns
        -------
        Metadata
        """
        merged = {**self.to_mapping(), **changes}
        merged = {k: v for k, v in merged.items() if v is not None}
        return Metadata.from_mapping(merged)


class _SealedMemory:
    """Owner of the memory behind a sealed signal array (see :func:`seal_array`).

    It keeps the writable original private and shows it to numpy through an
    ``__array_interface__`` flagged read-only, so numpy refuses
    ``setflags(write=True)`` on every array that views this memory (views, slices and
    reshapes included), and no public attribute leads back to a writable alias.
    """

    __slots__ = ("_keep", "__array_interface__")

    def __init__(self, arr: np.ndarray) -> None:
        self._keep = arr
        self.__array_interface__ = {"shape": arr.shape, "typestr": arr.dtype.str,
                                    "data": (arr.ctypes.data, True), "strides": arr.strides,
                                    "version": 3}


def is_sealed(arr: Any) -> bool:
    """True when ``arr`` views memory sealed by :func:`seal_array` (numpy can never make
    it writeable again).

    Parameters
    ----------
    arr : object
        Anything; only a read-only numpy array can be sealed.

    Returns
    -------
    bool
    """
    if not isinstance(arr, np.ndarray) or arr.flags.writeable:
        return False
    base: Any = arr
    while isinstance(base, np.ndarray):
        base = base.base
    return isinstance(base, _SealedMemory)


def seal_array(arr: np.ndarray, name: str = "signal") -> np.ndarray:
    """Hand a 1-D float64 array over to a :class:`ServoLog` without copying it.

    Returns a read-only view of the same memory that numpy refuses to make writeable
    (``setflags(write=True)`` raises on it and on every view of it). The caller gives the
    array up: it must keep no other reference through which the memory could be written
    (a reader's private buffer, the Arrow buffer of a table it drops). Arrays that are
    not float64 or not contiguous are converted (one copy).

    Parameters
    ----------
    arr : numpy.ndarray
        The array given up.
    name : str
        Signal name, for the error message.

    Returns
    -------
    numpy.ndarray
        A sealed read-only float64 view.

    Raises
    ------
    LogValidationError
        ``arr`` is not one-dimensional.
    """
    if is_sealed(arr) and arr.dtype == np.float64 and arr.ndim == 1:
        return arr
    a = np.asarray(arr)
    if a.ndim != 1:
        raise LogValidationError(f"signal '{name}' must be one-dimensional, got shape {a.shape}",
                                 field=name)
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        a = np.ascontiguousarray(a, dtype=np.float64)
    return np.asarray(_SealedMemory(a))


def _freeze(arr: Any, name: str) -> np.ndarray:
    """A sealed float64 array of ``arr``: sealed input as is, anything else copied first
    (the caller may still hold and write its array)."""
    if is_sealed(arr) and arr.dtype == np.float64 and arr.ndim == 1:
        return arr  # a reader handed over its own buffer (seal_array): no copy
    a = np.array(arr, dtype=np.float64, copy=True)
    if a.ndim != 1:
        raise LogValidationError(f"signal '{name}' must be one-dimensional, got shape {a.shape}",
                                 field=name)
    return seal_array(a, name)


@dataclass(frozen=True, eq=False)
class ServoLog:
    """A servo recording: canonical signals, metadata and provenance.

    Every signal is read-only for good: numpy refuses ``setflags(write=True)`` on it
    and on any view of it, and no public path leads to a writable alias of its memory.
    Arrays passed in are copied and sealed, except arrays a reader handed over with
    :func:`seal_array`, which are held as they are (no copy).

    Attributes
    ----------
    columns : mapping of str to array
        Canonical column name -> 1-D float64 array, all of the same length,
        ``'t'`` included, in canonical order.
    metadata : Metadata
        The test metadata.
    units : mapping of str to str
        Unit per column; defaults to the canonical units. ``a_cur`` may carry
        the drive's torque-command unit instead of A.
    source_format : str
        Registry name of the format it was read from (``'memory'`` if built).
    source_path : str, optional
        The file it was read from.
    header : mapping of str to str
        The raw vendor header, verbatim (like ObsPy's ``stats.sac``).
    warnings : tuple of str
        Validation warnings (jitter, dropped samples...), set by the reader.
    sha256 : str, optional
        Hex SHA-256 of the file's bytes, computed once by :func:`dbbkit.read_log` while
        it reads the file; None for a log that was never read from a file.
    """

    columns: Mapping[str, np.ndarray]
    metadata: Metadata = field(default_factory=Metadata)
    units: Mapping[str, str] = field(default_factory=dict)
    source_format: str = "memory"
    source_path: str | None = None
    header: Mapping[str, str] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    sha256: str | None = None

    def __post_init__(self) -> None:
        cols = {}
        for name in CANONICAL_COLUMNS:  # canonical order
            if name in self.columns:
                cols[name] = _freeze(self.columns[name], name)
        for name in self.columns:
            if name not in cols:
                unit_of(name)  # raises for non-canonical names
        object.__setattr__(self, "columns", MappingProxyType(cols))
        units = {name: unit_of(name) for name in cols}
        units.update({k: v for k, v in dict(self.units).items() if k in cols})
        object.__setattr__(self, "units", MappingProxyType(units))
        object.__setattr__(self, "header", MappingProxyType(dict(self.header)))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    def __reduce__(self):  # mapping proxies don't pickle; rebuild from plain dicts
        return (_rebuild, (dict(self.columns), self.metadata, dict(self.units),
                           self.source_format, self.source_path, dict(self.header),
                           self.warnings, self.sha256))

    # ---- basic views -------------------------------------------------------------
    @property
    def t(self) -> np.ndarray:
        """Time [s]."""
        return self.columns["t"]

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return 0 if "t" not in self.columns else int(self.columns["t"].size)

    def __len__(self) -> int:
        return self.n_samples

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise LogValidationError(f"log has no signal '{name}'; it has "
                                     f"{', '.join(self.columns)}", path=self.source_path,
                                     field=name) from None

    def get(self, name: str, default: Any = None) -> Any:
        """The signal ``name`` or ``default`` when absent.

        Parameters
        ----------
        name : str
            Canonical column name.
        default : object
            Returned when the log has no such signal.

        Returns
        -------
        numpy.ndarray or object
        """
        return self.columns.get(name, default)

    @property
    def sample_period_s(self) -> float:
        """Sample period [s]: the metadata value, else the median step of ``t``."""
        if self.metadata.sample_period_s is not None:
            return float(self.metadata.sample_period_s)
        t = self.columns.get("t")
        if t is None or t.size < 2:
            raise LogValidationError("sample period unknown: no metadata 'sample_period_s' and "
                                     "fewer than two samples", path=self.source_path,
                                     field="sample_period_s")
        return float(np.median(np.diff(t)))

    @property
    def duration_s(self) -> float:
        """Time from first to last sample plus one period [s]."""
        if self.n_samples == 0:
            return 0.0
        return float(self.t[-1] - self.t[0]) + self.sample_period_s

    @property
    def axes(self) -> tuple[str, ...]:
        """Axes that have both ``a_cmd`` and ``a_fb``, in x, y, z order."""
        return tuple(a for a in AXES if f"{a}_cmd" in self.columns and f"{a}_fb" in self.columns)

    # ---- derived signals ---------------------------------------------------------
    def tracking_error_mm(self, axis: str) -> np.ndarray:
        """Tracking error ``a_cmd - a_fb`` [mm] (DESIGN.md sign convention).

        Parameters
        ----------
        axis : str
            ``'x'``, ``'y'`` or ``'z'``.

        Returns
        -------
        numpy.ndarray
            Per sample [mm].
        """
        return self[f"{axis}_cmd"] - self[f"{axis}_fb"]

    def velocity_rpm(self, axis: str, *, lead_mm: float | None = None) -> np.ndarray:
        """Motor velocity [rpm]: ``a_vel`` if recorded, else the backward difference of ``a_fb``.

        The difference is scaled by the lead (table travel per motor revolution,
        metadata ``lead_mm`` unless given): ``rpm = dx/dt [mm/s] * 60 / lead``.
        The first sample repeats the second.

        Parameters
        ----------
        axis : str
            ``'x'``, ``'y'`` or ``'z'``.
        lead_mm : float, optional
            Lead [mm per revolution]; default the metadata ``lead_mm``.

        Returns
        -------
        numpy.ndarray
            Per sample [rpm].

        Raises
        ------
        LogValidationError
            No ``a_vel`` signal and no lead to derive it.
        """
        name = f"{axis}_vel"
        if name in self.columns:
            return self.columns[name]
        lead = lead_mm if lead_mm is not None else self.metadata.lead_mm
        if lead is None:
            raise LogValidationError(f"no '{name}' signal and no 'lead_mm' metadata to derive it "
                                     f"from '{axis}_fb'", path=self.source_path, field="lead_mm")
        fb = self[f"{axis}_fb"]
        if fb.size < 2:
            return np.zeros_like(fb)
        v = np.empty_like(fb)
        v[1:] = np.diff(fb) / np.diff(self.t) * 60.0 / lead
        v[0] = v[1]
        return v

    # ---- conversion --------------------------------------------------------------
    def to_dataframe(self):
        """The signals as a pandas DataFrame indexed by time.

        Returns
        -------
        pandas.DataFrame
            One column per signal except ``t`` (copies, canonical names and units), the
            index named ``t`` [s]; ``df.attrs`` holds ``metadata`` (DESIGN.md keys),
            ``units`` (signal -> unit), ``source_format`` and ``source_path``.
        """
        import pandas as pd
        index = pd.Index(np.array(self.t), name="t")
        df = pd.DataFrame({k: np.array(v) for k, v in self.columns.items() if k != "t"},
                          index=index)
        df.attrs["metadata"] = self.metadata.to_mapping()
        df.attrs["units"] = dict(self.units)
        df.attrs["source_format"] = self.source_format
        df.attrs["source_path"] = self.source_path
        return df

    @classmethod
    def from_dataframe(cls, df, metadata: Metadata | Mapping[str, Any] | None = None,
                       **kwargs: Any) -> "ServoLog":
        """Build from a DataFrame with canonical column names.

        Parameters
        ----------
        df : pandas.DataFrame
            Canonical columns; the time [s] is the column ``t`` or, as
            :meth:`to_dataframe` writes it, the index named ``t``.
        metadata : Metadata or mapping, optional
            Default: ``df.attrs['metadata']``.
        **kwargs
            Other :class:`ServoLog` fields (``source_format``...).

        Returns
        -------
        ServoLog
        """
        if metadata is None:
            metadata = Metadata.from_mapping(df.attrs.get("metadata", {}))
        elif not isinstance(metadata, Metadata):
            metadata = Metadata.from_mapping(metadata)
        cols = {}
        if "t" not in df.columns and df.index.name == "t":
            cols["t"] = df.index.to_numpy(dtype=np.float64)
        cols.update({str(c): df[c].to_numpy(dtype=np.float64) for c in df.columns})
        return cls(columns=cols, metadata=metadata, **kwargs)

    def replace(self, **changes: Any) -> "ServoLog":
        """A copy with dataclass fields replaced (``columns=``, ``metadata=``...).

        Parameters
        ----------
        **changes
            :class:`ServoLog` fields and their new values.

        Returns
        -------
        ServoLog
        """
        return dataclasses.replace(self, **changes)

    def slice(self, start: int | None = None, stop: int | None = None) -> "ServoLog":
        """The samples ``start:stop`` as a new log (same metadata).

        Parameters
        ----------
        start, stop : int, optional
            Python slice bounds (0-based sample indices).

        Returns
        -------
        ServoLog
            Its signals are views of this log's (no copy; still sealed).
        """
        return self.replace(columns={k: v[start:stop] for k, v in self.columns.items()})

    def __repr__(self) -> str:
        md = self.metadata
        bits = [f"{self.n_samples} samples", f"signals={list(self.columns)}"]
        for key in ("machine", "test", "controller", "feed_mm_min", "direction"):
            val = getattr(md, key)
            if val is not None:
                bits.append(f"{key}={val!r}")
        return f"ServoLog({', '.join(bits)})"


def _rebuild(columns, metadata, units, source_format, source_path, header, warnings,
             sha256=None):
    # the unpickled arrays belong to nobody else: sealed without a copy
    columns = {k: seal_array(v, k) for k, v in columns.items()}
    return ServoLog(columns, metadata, units, source_format, source_path, header, warnings,
                    sha256)
