"""One serialisation mechanism for dbbkit's result and model types.

A :class:`JsonRecord` is a dataclass whose fields are the keys of its JSON object, in
the order they are written. :meth:`JsonRecord.to_json` walks the fields (nested records,
tuples and mappings included) and returns plain JSON values (:func:`dbbkit._io.json_safe`:
numpy scalars to Python numbers, NaN and infinity to ``None``);
:meth:`JsonRecord.from_json` rebuilds the record from such a mapping, converting nested
values by the field's type annotation. A field's JSON key is its name unless its
``metadata`` names another (``field(metadata={"json": "key"})``); a field with
``metadata={"omit_none": True}`` is left out of the JSON when it is ``None``. Keys that
:meth:`JsonRecord.from_json` does not know (written by a newer dbbkit) are kept with the
record and written back by :meth:`JsonRecord.to_json` after its own keys, so reading and
writing a result never loses a value.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any

from dbbkit._io import json_safe
from dbbkit.errors import DbbkitError

__all__ = ["JsonRecord", "plain"]


def plain(value: Any) -> Any:
    """``value`` as JSON-ready Python values (records, tuples, mappings recursed).

    Parameters
    ----------
    value : any
        A :class:`JsonRecord`, mapping, sequence, numpy value or JSON scalar.

    Returns
    -------
    any
        Dicts, lists, str, int, float, bool or None.
    """
    if isinstance(value, JsonRecord):
        return value.to_json()
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return json_safe(value)


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("json", f.name)


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _convert(hint: Any, value: Any, where: str) -> Any:
    """``value`` (plain JSON) as the annotated type ``hint``."""
    if value is None:
        return None
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _convert(args[0], value, where) if len(args) == 1 else value
    if isinstance(hint, type) and issubclass(hint, JsonRecord):
        if not isinstance(value, Mapping):
            raise DbbkitError(f"{where}: expected an object, got {type(value).__name__}",
                              field=where)
        return hint.from_json(value, _where=where)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise DbbkitError(f"{where}: expected a list, got {type(value).__name__}",
                              field=where)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        return tuple(value)
    if origin in (dict, Mapping, typing.Mapping) or hint in (dict, Mapping):
        args = typing.get_args(hint)
        if not isinstance(value, Mapping):
            raise DbbkitError(f"{where}: expected an object, got {type(value).__name__}",
                              field=where)
        if len(args) == 2:
            return {k: _convert(args[1], v, f"{where}.{k}") for k, v in value.items()}
        return dict(value)
    return value


class JsonRecord:
    """Mix-in for dataclasses that are one JSON object (see the module docstring)."""

    def to_json(self) -> dict[str, Any]:
        """The record as a JSON-ready dict, keys in field order.

        Returns
        -------
        dict
            Plain JSON values only (no numpy, no NaN).
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if value is None and f.metadata.get("omit_none"):
                continue
            out[_key(f)] = plain(value)
        for key, value in getattr(self, "_unknown_json", {}).items():
            out.setdefault(key, plain(value))
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], *, _where: str = "") -> Any:
        """Rebuild the record from :meth:`to_json`'s output (or a file holding it).

        Parameters
        ----------
        data : mapping
            The JSON object.

        Returns
        -------
        JsonRecord
            An instance of ``cls``.

        Raises
        ------
        DbbkitError
            A key without a default is missing, or a value has the wrong shape; the
            message names the key.
        """
        if not isinstance(data, Mapping):
            raise DbbkitError(f"expected a JSON object for {cls.__name__}, got "
                              f"{type(data).__name__}", field=_where or None)
        hints = _hints(cls)
        kw: dict[str, Any] = {}
        known = {_key(f) for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            key = _key(f)
            where = f"{_where}.{key}" if _where else key
            if key not in data:
                if (f.default is dataclasses.MISSING
                        and f.default_factory is dataclasses.MISSING):
                    raise DbbkitError(f"missing key '{where}' ({cls.__name__})", field=where)
                continue
            kw[f.name] = _convert(hints[f.name], data[key], where)
        obj = cls(**kw)
        unknown = {k: v for k, v in data.items() if k not in known}
        if unknown:  # keys of a newer writer: kept, and written back after the known ones
            object.__setattr__(obj, "_unknown_json", unknown)
        return obj
