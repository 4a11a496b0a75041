"""One serialisation mechanism for dbbkit's result and model types.

A :class:`JsonRecord` is a dataclass whose fields are the keys of its JSON object, in
the order they are written. :meth:`JsonRecord.to_json` walks the fields (nested records,
tuples, numpy arrays and mappings included) and returns plain JSON values
(:func:`dbbkit._io.json_safe`: numpy scalars to Python numbers, NaN and infinity to
``None``, arrays to lists of floats, complex numbers to ``[re, im]``);
:meth:`JsonRecord.from_json` rebuilds the record from such a mapping, converting and
checking each value by the field's type annotation (``float`` accepts any JSON number,
``int`` an integer, ``str`` a string, ``bool`` true/false, ``numpy.ndarray`` a list of
numbers, ``complex`` a ``[re, im]`` pair, ``X | None`` also null, ``tuple[X, ...]`` a list,
``Mapping[str, X]`` an object); a value of the wrong type is a :class:`DbbkitError` that
names the key's dotted path (``axes.x.velocity_model.num[2]``).

How a field is written is said by its ``dataclasses.field(metadata=...)``:

``json``
    The JSON key (default: the field's name).
``omit_none``
    Leave the key out when the value is ``None``.
``group``
    Write the key inside the nested object of that name (``"extra"``, ``"lpf"`` ...),
    created where the group's first field stands; several fields share one group.
``missing``
    The value when the key is absent from the JSON (for a field without a default).
``null``
    The value that JSON ``null`` reads as (``math.inf`` for an unlimited margin, which
    :func:`~dbbkit._io.json_safe` writes as ``null``).

A field with ``init=False`` is a constant of the format: written, never read. Class
attributes shape the whole object: ``json_version = ("dbbkit_design", 1)`` writes that
key first and refuses a file of another version; ``json_order`` lists the top-level keys
in the order they are written (when it differs from the field order); ``json_error`` is
the :class:`DbbkitError` subclass raised for a malformed object (``ProfileError``...).
A record checks its own consistency after reading by returning ``(field, message)``
from ``_json_check()``.

Keys that :meth:`JsonRecord.from_json` does not know (written by a newer dbbkit) are kept
with the record and written back by :meth:`JsonRecord.to_json` after its own keys (inside
their group for a group's unknown keys), so reading and writing never loses a value.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from dbbkit._io import json_safe
from dbbkit.errors import DbbkitError, excerpt

__all__ = ["JsonRecord", "plain"]


def plain(value: Any) -> Any:
    """``value`` as JSON-ready Python values (records, tuples, arrays, mappings recursed).

    Parameters
    ----------
    value : any
        A :class:`JsonRecord`, mapping, sequence, numpy array or scalar, complex number or
        JSON scalar.

    Returns
    -------
    any
        Dicts, lists, str, int, float, bool or None: a float array becomes a list of
        floats, a complex number ``[re, im]``, NaN and infinity ``None``.
    """
    if isinstance(value, JsonRecord):
        return value.to_json()
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if np.iscomplexobj(value):
            return [plain(complex(v)) for v in value.ravel()]
        return json_safe(np.asarray(value, float).tolist())
    if isinstance(value, (list, tuple)):
        return [_plain_item(v) for v in value]
    if isinstance(value, (complex, np.complexfloating)):
        return [json_safe(float(value.real)), json_safe(float(value.imag))]
    return json_safe(value)


def _plain_item(v: Any) -> Any:
    """:func:`plain` of one element, with a fast path for JSON scalars (long matrices)."""
    t = type(v)
    if t is float:
        return v if v - v == 0.0 else None          # NaN and +-inf are null
    if t is int or t is str or t is bool or v is None:
        return v
    return plain(v)


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("json", f.name)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


class _Ctx(typing.NamedTuple):
    """Where a value is read from: the error class and the file, for messages."""

    error: type
    path: str | None

    def fail(self, message: str, where: str | None) -> DbbkitError:
        return self.error(message, path=self.path, field=where or None)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return f"the number {excerpt(value, 20, quote=False)}"
    if isinstance(value, str):
        return f"the string {excerpt(value, 30)}"
    if isinstance(value, Mapping):
        return "an object"
    if isinstance(value, (list, tuple)):
        return "a list"
    return type(value).__name__


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


#: element hints whose JSON values need no conversion, and the Python types they accept
_SCALAR_TYPES: dict[Any, frozenset] = {
    float: frozenset({float, int}), int: frozenset({int}), str: frozenset({str}),
    bool: frozenset({bool}), float | None: frozenset({float, int, type(None)}),
}


def _convert(hint: Any, value: Any, where: str, ctx: _Ctx) -> Any:
    """``value`` (plain JSON) as the annotated type ``hint``; checked."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _convert(args[0], value, where, ctx) if len(args) == 1 else value
    if hint is Any or hint is type(None) or hint is object:
        return value
    if isinstance(hint, type) and issubclass(hint, JsonRecord):
        if not isinstance(value, Mapping):
            raise ctx.fail(f"must be an object, not {_kind(value)}", where)
        return hint._read(value, where, ctx)
    if hint is float:
        if not _number(value):
            raise ctx.fail(f"must be a number, not {_kind(value)}", where)
        return value
    if hint is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ctx.fail(f"must be an integer, not {_kind(value)}", where)
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ctx.fail(f"must be true or false, not {_kind(value)}", where)
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ctx.fail(f"must be a string, not {_kind(value)}", where)
        return value
    if hint is complex:
        if (isinstance(value, (list, tuple)) and len(value) == 2
                and all(_number(v) for v in value)):
            return complex(value[0], value[1])
        if _number(value):
            return complex(value)
        raise ctx.fail(f"must be a [re, im] pair, not {_kind(value)}", where)
    if hint is np.ndarray:
        if not isinstance(value, (list, tuple)):
            raise ctx.fail(f"must be a list of numbers, not {_kind(value)}", where)
        try:
            return np.asarray([np.nan if v is None else v for v in value], dtype=float)
        except (TypeError, ValueError):
            raise ctx.fail(f"must be a list of numbers", where) from None
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ctx.fail(f"must be a list, not {_kind(value)}", where)
        if len(args) == 2 and args[1] is Ellipsis:
            ok = _SCALAR_TYPES.get(args[0])
            if ok is not None and all(type(v) in ok for v in value):
                return tuple(value)                 # every element already of its type
            return tuple(_convert(args[0], v, f"{where}[{i}]", ctx) for i, v in enumerate(value))
        if args and args != ((),):
            if len(value) != len(args):
                raise ctx.fail(f"must be a list of {len(args)} values, not "
                               f"{len(value)}", where)
            return tuple(_convert(a, v, f"{where}[{i}]", ctx)
                         for i, (a, v) in enumerate(zip(args, value)))
        return tuple(value)
    if origin in (dict, Mapping, typing.Mapping) or hint in (dict, Mapping):
        args = typing.get_args(hint)
        if value is None:
            return None
        if not isinstance(value, Mapping):
            raise ctx.fail(f"must be an object, not {_kind(value)}", where)
        if len(args) == 2:
            return {k: _convert(args[1], v, f"{where}.{k}", ctx) for k, v in value.items()}
        return dict(value)
    return value


class JsonRecord:
    """Mix-in for dataclasses that are one JSON object (see the module docstring).

    Attributes
    ----------
    json_version : (str, int) or None
        Class attribute: the version key written first and checked on reading.
    json_order : tuple of str or None
        Class attribute: the order of the top-level JSON keys, when it is not the field
        order (keys it does not list follow in field order).
    json_error : type
        Class attribute: the :class:`DbbkitError` subclass raised on a malformed object.
    """

    json_version: ClassVar[tuple[str, int] | None] = None
    json_order: ClassVar[tuple[str, ...] | None] = None
    json_error: ClassVar[type] = DbbkitError

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict, keys in field order (or ``json_order``).

        Returns
        -------
        dict
            Plain JSON values only (no numpy, no NaN).
        """
        out: dict[str, Any] = {}
        if self.json_version is not None:
            out[self.json_version[0]] = self.json_version[1]
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            group = f.metadata.get("group")
            target = out if group is None else out.setdefault(group, {})
            if value is None and f.metadata.get("omit_none"):
                continue
            target[_key(f)] = plain(value)
        for group, keys in getattr(self, "_unknown_groups", {}).items():
            target = out.setdefault(group, {})
            for key, value in keys.items():
                target.setdefault(key, plain(value))
        if self.json_order is not None:
            head = () if self.json_version is None else (self.json_version[0],)
            first = [k for k in head + tuple(self.json_order) if k in out]
            out = {**{k: out[k] for k in first}, **{k: v for k, v in out.items()
                                                    if k not in first}}
        for key, value in getattr(self, "_unknown_json", {}).items():
            out.setdefault(key, plain(value))
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, path: str | None = None) -> Any:
        """Rebuild the record from :meth:`to_json`'s output (or a file holding it).

        Parameters
        ----------
        data : mapping
            The JSON object.
        path : str, optional
            The file it came from, named by the error messages.

        Returns
        -------
        JsonRecord
            An instance of ``cls``.

        Raises
        ------
        DbbkitError
            (``json_error``) A key without a default is missing, a value has the wrong
            type, the version is not this dbbkit's, or the record is inconsistent; the
            message names the key's dotted path.
        """
        return cls._read(data, "", _Ctx(cls.json_error, None if path is None else str(path)))

    @classmethod
    def _read(cls, data: Any, where: str, ctx: _Ctx) -> Any:
        what = f"'{where}'" if where else "the file"
        if not isinstance(data, Mapping):
            raise ctx.fail(f"{what} must be a JSON object ({cls.__name__}), not "
                           f"{_kind(data)}", where)

        def at(key: str) -> str:
            return f"{where}.{key}" if where else key

        known: set[str] = set()
        if cls.json_version is not None:
            vkey, version = cls.json_version
            known.add(vkey)
            if vkey not in data:
                raise ctx.fail(f"missing key '{at(vkey)}' ({cls.__name__})", at(vkey))
            if data[vkey] != version:
                shown = excerpt(data[vkey], 20, quote=isinstance(data[vkey], str))
                raise ctx.fail(f"unsupported {vkey} {shown} (this dbbkit "
                               f"reads {version})", at(vkey))
        hints = _hints(cls)
        kw: dict[str, Any] = {}
        group_known: dict[str, set[str]] = {}
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            group = f.metadata.get("group")
            key = _key(f)
            src: Any = data
            if group is not None:
                known.add(group)
                group_known.setdefault(group, set()).add(key)
                src = data.get(group)
                if src is None:
                    src = {}
                elif not isinstance(src, Mapping):
                    raise ctx.fail(f"must be an object, not {_kind(src)}",
                                   at(group))
                key_where = at(f"{group}.{key}")
            else:
                known.add(key)
                key_where = at(key)
            if not f.init:
                continue
            if key not in src:
                if "missing" in f.metadata:
                    kw[f.name] = f.metadata["missing"]
                elif (f.default is dataclasses.MISSING
                        and f.default_factory is dataclasses.MISSING):
                    raise ctx.fail(f"missing key '{key_where}' ({cls.__name__})", key_where)
                continue
            value = src[key]
            if value is None and "null" in f.metadata:
                kw[f.name] = f.metadata["null"]
            elif value is None and _required(hints[f.name]):
                raise ctx.fail("must not be null", key_where)
            else:
                kw[f.name] = _convert(hints[f.name], value, key_where, ctx)
        try:
            obj = cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ctx.fail(f"{what}: {exc}", where) from None
        problem = obj._json_check()
        if problem is not None:
            name, message = problem
            raise ctx.fail(message, at(name) if name else where)
        unknown = {k: v for k, v in data.items() if k not in known}
        if unknown:  # keys of a newer writer: kept, and written back after the known ones
            object.__setattr__(obj, "_unknown_json", unknown)
        groups = {}
        for group, keys in group_known.items():
            sub = data.get(group)
            extra = {k: v for k, v in (sub or {}).items() if k not in keys}
            if extra:
                groups[group] = extra
        if groups:
            object.__setattr__(obj, "_unknown_groups", groups)
        return obj

    def _json_check(self) -> tuple[str, str] | None:
        """The first inconsistency of a record just read, as ``(key, message)``; None."""
        return None


def _required(hint: Any) -> bool:
    """True when JSON null is not a value of ``hint`` (a number, string, list, record...)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return type(None) not in typing.get_args(hint)
    if hint in (float, int, str, bool, complex, np.ndarray):
        return True
    if typing.get_origin(hint) is tuple:
        return True
    return isinstance(hint, type) and issubclass(hint, JsonRecord)
