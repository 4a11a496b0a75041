"""Matplotlib figures as inline SVG, without touching pyplot or global rcParams.

Figures are built on :class:`matplotlib.figure.Figure` directly (no ``pyplot``
state machine, so nothing leaks between reports or into a user's notebook), the
Agg-free SVG canvas renders them, and the house style is applied through
:func:`matplotlib.rc_context`, which restores every parameter afterwards.

Text stays text (``svg.fonttype = 'none'``): smaller files, selectable labels,
and the page's fonts. Every ``id`` in an SVG is prefixed with a per-figure
token so that many SVGs can live in one HTML document without id clashes
(clip paths and markers are referenced by id).
"""
from __future__ import annotations

import contextlib
import io
import itertools
import re
from collections.abc import Iterator

import matplotlib
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

#: The report's plotting style (applied only inside :func:`style`).
STYLE: dict[str, object] = {
    "svg.fonttype": "none",
    "font.family": "sans-serif",
    "font.sans-serif": ["Inter", "Helvetica Neue", "Arial", "DejaVu Sans", "sans-serif"],
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.titleweight": "bold",
    "axes.labelsize": 9.0,
    "axes.edgecolor": "#6b7280",
    "axes.linewidth": 0.8,
    "axes.grid": True,
    "axes.axisbelow": True,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.prop_cycle": matplotlib.cycler(color=[
        "#2563eb", "#dc2626", "#059669", "#d97706", "#7c3aed", "#6b7280", "#0891b2"]),
    "grid.color": "#e5e7eb",
    "grid.linewidth": 0.6,
    "legend.fontsize": 8.0,
    "legend.frameon": False,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "xtick.color": "#374151",
    "ytick.color": "#374151",
    "lines.linewidth": 1.1,
    "path.simplify": True,
    "path.simplify_threshold": 0.2,
    "figure.dpi": 100,
}

_counter = itertools.count(1)
_ID_RE = re.compile(r'id="([^"]+)"')
_NUM_RE = re.compile(r"-?\d+\.\d{2,}")
_ML_ONLY = re.compile(r"^[ML0-9.\- ]*$")
_PATH_RE = re.compile(r'(\sd|\sx|\sy|\stransform)="([^"]*)"')
_REF_RE = re.compile(r'(?:url\(#|href="#)([^)"]+)')


def _round(m: re.Match) -> str:
    v = f"{float(m.group(0)):.1f}".rstrip("0").rstrip(".")
    return "0" if v in ("-0", "") else v


def _path_data(d: str) -> str:
    """Coordinates to 0.1 pt (0.14 px at the report's scale); in a path of only moveto
    and lineto commands, the repeated ``L`` is implicit (SVG 1.1, 8.3.2)."""
    d = _NUM_RE.sub(_round, " ".join(d.split()))
    if _ML_ONLY.match(d):
        d = d.replace(" L ", " ")
    return d


def _compact(svg: str) -> str:
    """Smaller SVG, same picture: coordinates to 0.1 pt, implicit lineto, no line breaks
    inside paths, no metadata, and no ids that nothing references."""
    svg = re.sub(r"<metadata>.*?</metadata>\s*", "", svg, flags=re.S)
    svg = _PATH_RE.sub(lambda m: f'{m.group(1)}="' + (
        _path_data(m.group(2)) if m.group(1) == " d" else
        _NUM_RE.sub(_round, " ".join(m.group(2).split()))) + '"', svg)
    used = set(_REF_RE.findall(svg))
    svg = _ID_RE.sub(lambda m: m.group(0) if m.group(1) in used else "", svg)
    svg = re.sub(r"<g\s*>", "<g>", svg)
    return re.sub(r">\s+<", "><", svg)


@contextlib.contextmanager
def style() -> Iterator[None]:
    """Apply :data:`STYLE` for the duration of the block (rcParams restored afterwards).

    Yields
    ------
    None
    """
    with matplotlib.rc_context(STYLE):
        yield


def new_figure(width_in: float = 7.2, height_in: float = 3.2, *, left: float = 0.62,
               right: float = 0.15, top: float = 0.32, bottom: float = 0.45,
               hspace: float = 0.25, wspace: float = 0.3) -> Figure:
    """A pyplot-free figure in the report style (call inside :func:`style`).

    Margins are fixed in inches (not a layout engine: constrained layout costs more
    than the drawing itself), so text has the same room whatever the figure size.

    Parameters
    ----------
    width_in, height_in : float
        Figure size [inch].
    left, right, top, bottom : float
        Margins [inch].
    hspace, wspace : float
        Space between subplots (fraction of the mean axes height, width).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(width_in, height_in))
    fig.subplots_adjust(left=left / width_in, right=1 - right / width_in,
                        top=1 - top / height_in, bottom=bottom / height_in,
                        hspace=hspace, wspace=wspace)
    return fig


def figure_to_svg(fig: Figure) -> str:
    """Render ``fig`` to an SVG element string for inline use.

    The XML declaration and DOCTYPE are dropped, ids are made unique, and the
    fixed width/height are removed so CSS can scale the figure by its viewBox.

    Parameters
    ----------
    fig : matplotlib.figure.Figure

    Returns
    -------
    str
        The ``<svg>`` element.
    """
    token = f"f{next(_counter)}"
    buf = io.StringIO()
    with style(), matplotlib.rc_context({"svg.hashsalt": "dbbkit"}):  # ids: see below
        FigureCanvasSVG(fig).print_svg(buf, metadata={"Date": None, "Creator": None})
    svg = buf.getvalue()
    start = svg.find("<svg")
    if start < 0:  # pragma: no cover - matplotlib always writes an <svg> root
        raise RuntimeError("matplotlib produced no <svg> element")
    svg = _compact(svg[start:])
    ids = set(_ID_RE.findall(svg))
    if ids:
        svg = _ID_RE.sub(lambda m: f'id="{token}-{m.group(1)}"', svg)
        svg = re.sub(r'(url\(#|href="#)([^)"]+)',
                     lambda m: m.group(1) + (f"{token}-{m.group(2)}" if m.group(2) in ids
                                             else m.group(2)), svg)
    # let CSS size the figure (the viewBox keeps the aspect ratio)
    svg = re.sub(r'^<svg([^>]*?) width="[^"]*" height="[^"]*"', r"<svg\1", svg, count=1)
    svg = svg.replace("<svg", '<svg role="img" class="fig"', 1)
    return svg.strip()
