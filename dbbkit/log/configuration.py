"""Controller configurations: which blocks of the integrated controller run.

A configuration (DESIGN.md "Controller configurations") is a set of blocks: ``P``
(DC-gain-matched P position loops), ``ZPETC``, ``DDOB``, ``CCC``, ``NC`` (nonlinear friction
compensation) and ``VFF`` (velocity feedforward, standing in for an existing commercial
controller), always with ``P``. :class:`Configuration` holds the set and gives its
canonical name (the blocks joined with ``+`` in :data:`BLOCKS` order,
``P+ZPETC+DDOB+CCC+NC``), its file slug (``P-ZPETC-DDOB-CCC-NC``, the form in sample and
replay file names) and its place in tables (:data:`CONFIGURATIONS` order, the paper's
stack of Sect. 4, then any other combination by name).

:meth:`Configuration.parse` reads every form users and file names use: any case, blocks in
any order, ``+`` or ``-`` between them, spaces around them (``'p + zpetc'``, ``'ZPETC+P'``,
``'P-ZPETC'``). Text is parsed once, where it enters (metadata, a command line, a function
argument); code passes the object on. The type lives with the recording model because a
log's metadata names the configuration it was recorded with
(:class:`dbbkit.log.testkey.TestKey` compares canonical names).
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from dbbkit.errors import ConfigurationError, excerpt

__all__ = ["BLOCKS", "Configuration", "CONFIGURATIONS", "FULL", "canonical_controller",
           "controller_rank", "order_controllers"]

#: the blocks, in the order of a canonical name
BLOCKS = ("P", "VFF", "ZPETC", "DDOB", "CCC", "NC")

_EXAMPLES = "P, P+ZPETC, P+ZPETC+DDOB, P+ZPETC+DDOB+CCC, P+ZPETC+DDOB+CCC+NC, P+VFF"


@dataclass(frozen=True)
class Configuration:
    """A controller configuration: a set of blocks that includes ``P``.

    Equal block sets are equal configurations (``Configuration.parse('ZPETC+P') ==
    Configuration.parse('P+ZPETC')``); the object is hashable. ``sorted()`` orders
    configurations as tables show them (:attr:`sort_key`).

    Attributes
    ----------
    blocks : frozenset of str
        Blocks of :data:`BLOCKS`, with ``'P'``.

    Raises
    ------
    ConfigurationError
        A block that is not one of :data:`BLOCKS` (named in the message), or no ``P``.
    """

    blocks: frozenset[str]

    def __post_init__(self) -> None:
        blocks = frozenset(self.blocks)
        object.__setattr__(self, "blocks", blocks)
        bad = sorted(b for b in blocks if b not in BLOCKS)
        if bad:
            raise ConfigurationError(f"unknown controller block {excerpt(bad[0])}: "
                                     f"blocks are {', '.join(BLOCKS)} (e.g. {_EXAMPLES})",
                                     field="controller")
        if "P" not in blocks:
            raise ConfigurationError(f"controller {excerpt('+'.join(sorted(blocks)))} has no P "
                                     f"block: every configuration has the P position loops "
                                     f"(e.g. {_EXAMPLES})", field="controller")

    @classmethod
    def parse(cls, text: str | Configuration) -> Configuration:
        """The configuration a text names (a :class:`Configuration` is returned as is).

        Parameters
        ----------
        text : str or Configuration
            Blocks joined by ``+`` or ``-``, any case, any order, spaces allowed
            (``'P+ZPETC'``, ``'p + zpetc'``, ``'ZPETC+P'``, ``'P-ZPETC'``).

        Returns
        -------
        Configuration
            The configuration of the blocks named (the object itself for one).

        Raises
        ------
        ConfigurationError
            Not a string, empty, an empty, unknown or repeated block (the message names
            it and the text), or no ``P``.
        """
        if isinstance(text, Configuration):
            return text
        if not isinstance(text, str) or not text.strip():
            raise ConfigurationError(f"controller must be a configuration such as {_EXAMPLES}"
                                     f", got {excerpt(text)}", field="controller")
        parts = [p.strip().upper() for p in text.replace("-", "+").split("+")]
        shown = excerpt(text.strip())
        if "" in parts:
            raise ConfigurationError(f"unknown controller {shown}: an empty block; blocks "
                                     f"are {', '.join(BLOCKS)} joined by '+' (e.g. "
                                     f"{_EXAMPLES})", field="controller")
        bad = [p for p in parts if p not in BLOCKS]
        if bad:
            raise ConfigurationError(f"unknown controller {shown}: block "
                                     f"{excerpt(bad[0], 20)} is not one of "
                                     f"{', '.join(BLOCKS)}; blocks are joined by '+', with P "
                                     f"(e.g. {_EXAMPLES})", field="controller")
        repeated = sorted({p for p in parts if parts.count(p) > 1}, key=BLOCKS.index)
        if repeated:
            raise ConfigurationError(f"unknown controller {shown}: block {repeated[0]!r} is "
                                     f"repeated (e.g. {_EXAMPLES})", field="controller")
        if "P" not in parts:
            raise ConfigurationError(f"unknown controller {shown}: no P block; every "
                                     f"configuration has the P position loops (e.g. "
                                     f"{_EXAMPLES})", field="controller")
        return cls(frozenset(parts))

    @classmethod
    def parse_or_none(cls, text: str | Configuration | None) -> Configuration | None:
        """:meth:`parse`, or None when the text is not a configuration dbbkit knows.

        Parameters
        ----------
        text : str, Configuration or None
            E.g. a log's metadata ``controller``, which may name a commercial controller.

        Returns
        -------
        Configuration or None
            None when ``text`` is None or not a configuration.
        """
        if text is None:
            return None
        try:
            return cls.parse(text)
        except ConfigurationError:
            return None

    @property
    def name(self) -> str:
        """Canonical name: the blocks joined with ``+`` in :data:`BLOCKS` order."""
        return "+".join(b for b in BLOCKS if b in self.blocks)

    @property
    def slug(self) -> str:
        """File-name form: the blocks joined with ``-`` (``P-ZPETC-DDOB-CCC-NC``)."""
        return self.name.replace("+", "-")

    @property
    def sort_key(self) -> tuple[int, str]:
        """``(rank, name)``: rank in :data:`CONFIGURATIONS`, others after (by name)."""
        try:
            rank = CONFIGURATIONS.index(self)
        except ValueError:
            rank = len(CONFIGURATIONS)
        return rank, self.name

    def __lt__(self, other: object) -> bool:
        if not isinstance(other, Configuration):
            return NotImplemented
        return self.sort_key < other.sort_key

    def __str__(self) -> str:
        return self.name


#: the configurations of DESIGN.md, in the paper's order (then the stand-in P+VFF)
CONFIGURATIONS: tuple[Configuration, ...] = tuple(
    Configuration.parse(n) for n in _EXAMPLES.split(", "))
#: the full integrated controller of the paper (Fig. 21)
FULL = Configuration.parse("P+ZPETC+DDOB+CCC+NC")


def canonical_controller(text: str | None) -> str | None:
    """The canonical name of a controller text, or the text itself when it is not one.

    Parameters
    ----------
    text : str or None
        A metadata ``controller`` value (``'p+vff'``, ``'P-VFF'``, ``'Fanuc 31i'``...).

    Returns
    -------
    str or None
        ``Configuration.parse(text).name`` when it parses; otherwise the text stripped
        (None stays None).
    """
    conf = Configuration.parse_or_none(text)
    if conf is not None:
        return conf.name
    return text.strip() if isinstance(text, str) else text


def controller_rank(name: str | Configuration) -> int:
    """The place of a controller in tables: its index in :data:`CONFIGURATIONS`.

    Parameters
    ----------
    name : str or Configuration
        A canonical configuration name (as results carry it) or a configuration.

    Returns
    -------
    int
        0 to 5 for the configurations of DESIGN.md; ``len(CONFIGURATIONS)`` for any
        other configuration or text (a name that is not canonical included).
    """
    if isinstance(name, Configuration):
        return name.sort_key[0]
    conf = Configuration.parse_or_none(name)
    if conf is None or conf.name != name:
        return len(CONFIGURATIONS)
    return conf.sort_key[0]


def order_controllers(names: Iterable[str | Configuration]) -> list[str]:
    """Controller names deduplicated, in table order.

    Parameters
    ----------
    names : iterable of str or Configuration
        Names as they appear (texts that are not configurations are kept as they are).

    Returns
    -------
    list of str
        Configurations of :data:`CONFIGURATIONS` first in that order, then any other
        configuration and any other text, sorted by name.
    """
    uniq = list(dict.fromkeys(n.name if isinstance(n, Configuration) else n for n in names))
    return sorted(uniq, key=lambda n: (controller_rank(n), n))
