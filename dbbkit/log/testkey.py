"""Which test a log records, and which logs are the two directions of one circle.

:class:`TestKey` is the identity of a test read from a log's metadata (machine, test,
plane -- ``xy`` when not stated --, radius, centre, feed, feedback, controller).
:func:`pair_directions` is the one rule that ``analyze``, the report, ``batch`` and the
CLI use to put a counter-clockwise and a clockwise circle of the same test together, so
that the bi-directional ISO 230-4 figures (G(b), H, D) are defined.
"""
from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dbbkit.log.configuration import canonical_controller
from dbbkit.log.model import Metadata

__all__ = ["PLANE_AXES", "DEFAULT_PLANE", "TestKey", "Pairing", "pair_directions"]

#: the two axes of each contouring plane, in the order of its (u, v) coordinates
PLANE_AXES: dict[str, tuple[str, str]] = {"xy": ("x", "y"), "yz": ("y", "z"),
                                          "zx": ("z", "x")}
#: the plane of a log whose metadata names none
DEFAULT_PLANE = "xy"


def _md(metadata: Metadata | Mapping[str, Any]) -> Metadata:
    return metadata if isinstance(metadata, Metadata) else Metadata.from_mapping(metadata)


@dataclass(frozen=True)
class TestKey:
    """The identity of a test, from metadata; equal keys = the same test.

    Attributes
    ----------
    machine, test, feedback : str or None
        The metadata keys of those names.
    controller : str or None
        Canonical configuration name (:func:`dbbkit.log.configuration.canonical_controller`:
        ``p+vff``, ``P-VFF`` and ``P+VFF`` are one controller); a name that is not a
        configuration as written.
    plane : str
        ``'xy'``, ``'yz'`` or ``'zx'``; :data:`DEFAULT_PLANE` when not stated.
    radius_mm, center_x_mm, center_y_mm : float or None
        Nominal circle [mm].
    feed_mm_min : float or None
        Programmed feed [mm/min].
    """

    __test__ = False  # not a pytest test class despite its name

    machine: str | None
    test: str | None
    plane: str
    radius_mm: float | None
    center_x_mm: float | None
    center_y_mm: float | None
    feed_mm_min: float | None
    feedback: str | None
    controller: str | None

    @classmethod
    def from_metadata(cls, metadata: Metadata | Mapping[str, Any]) -> "TestKey":
        """The key of a log's metadata.

        Parameters
        ----------
        metadata : Metadata or mapping
            A log's metadata (DESIGN.md keys).

        Returns
        -------
        TestKey
        """
        md = _md(metadata)
        return cls(md.machine, md.test, md.plane or DEFAULT_PLANE, md.radius_mm,
                   md.center_x_mm, md.center_y_mm, md.feed_mm_min, md.feedback,
                   canonical_controller(md.controller))


@dataclass(frozen=True)
class Pairing:
    """The analyses a list of logs makes.

    Attributes
    ----------
    groups : list of list of int
        Indices into the input, one list per analysis (a pair as ``[ccw, cw]`` in input
        order of the first member, or one log), ordered by the first index.
    warnings : list of str
        Circles that could have paired but were left alone (ambiguous sets).
    """

    groups: list[list[int]]
    warnings: list[str]


def pair_directions(metadatas: Sequence[Metadata | Mapping[str, Any]], *,
                    scopes: Sequence[Hashable] | None = None,
                    names: Sequence[str] | None = None,
                    explicit: bool = False) -> Pairing:
    """Pair counter-clockwise and clockwise circles of the same test.

    Two logs pair when both are circles (metadata ``test: circle`` with a ``radius_mm``)
    of opposite directions whose :class:`TestKey` is equal (and whose ``scopes`` are
    equal, e.g. the folder in a batch). A key with more than one log of a direction is
    ambiguous: none of its logs pair, and a warning names them. Every other log is an
    analysis on its own.

    Parameters
    ----------
    metadatas : sequence of Metadata or mapping
        One per log.
    scopes : sequence of hashable, optional
        Logs pair only within the same scope (default: one scope).
    names : sequence of str, optional
        Names for the warnings (default ``log <k>``).
    explicit : bool
        The caller named exactly these logs as one test (``dbbkit analyze A B``): two
        circles of opposite directions pair whatever their keys, so that a mismatch
        (radius, feed) is reported by the analysis instead of silently splitting them.

    Returns
    -------
    Pairing
        The groups (pairs and single logs) and the warnings.
    """
    mds = [_md(m) for m in metadatas]
    n = len(mds)
    names = list(names) if names is not None else [f"log {k + 1}" for k in range(n)]
    circle = [m.test == "circle" and m.direction in ("ccw", "cw") and m.radius_mm is not None
              for m in mds]
    if explicit and n == 2 and all(m.test == "circle" for m in mds) \
            and {m.direction for m in mds} == {"ccw", "cw"}:
        return Pairing([[0, 1]], [])
    buckets: dict[tuple, dict[str, list[int]]] = {}
    for k, m in enumerate(mds):
        if circle[k]:
            key = (scopes[k] if scopes is not None else None, TestKey.from_metadata(m))
            buckets.setdefault(key, {"ccw": [], "cw": []})[m.direction].append(k)
    partner: dict[int, int] = {}
    warnings = []
    for key, b in buckets.items():
        if len(b["ccw"]) == 1 and len(b["cw"]) == 1:
            partner[b["ccw"][0]] = b["cw"][0]
            partner[b["cw"][0]] = b["ccw"][0]
        elif b["ccw"] and b["cw"]:
            where = f" in '{key[0]}'" if scopes is not None else ""
            members = sorted(names[k] for k in b["ccw"] + b["cw"])
            warnings.append(f"not paired (ambiguous: {len(b['ccw'])} ccw and {len(b['cw'])} "
                            f"cw logs of one circle{where}): {', '.join(members)}")
    groups, used = [], set()
    for k in range(n):
        if k in used:
            continue
        grp = sorted([k, partner[k]]) if k in partner else [k]
        used.update(grp)
        groups.append(grp)
    return Pairing(groups, warnings)
