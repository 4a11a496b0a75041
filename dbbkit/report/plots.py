"""The report's figures: pure functions from arrays to inline SVG strings.

Each function takes plain numbers and arrays (no dbbkit objects), builds a
pyplot-free :class:`~matplotlib.figure.Figure` in the report style and returns
:func:`dbbkit.report.svg.figure_to_svg` of it. Long signals are decimated with
a per-bin min/max envelope (:mod:`dbbkit.report.decimate`) so that no peak is
hidden and the SVG stays small (at most ``MAX_POINTS`` vertices per line).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbbkit.report.decimate import angular_envelope, minmax_decimate
from dbbkit.report.svg import figure_to_svg, new_figure, style

#: Upper bound on vertices per plotted line (half of it is the number of bins): a bin
#: per 1.6 px of a full-width figure's axes.
MAX_POINTS = 1100
#: Angular bins of the polar plot and the contour-against-angle figure (0.75 degree).
ANGLE_BINS = 480

#: Fixed colours per controller configuration, so every figure agrees.
CONTROLLER_COLORS: dict[str, str] = {
    "P": "#9ca3af",
    "P+ZPETC": "#60a5fa",
    "P+ZPETC+DDOB": "#34d399",
    "P+ZPETC+DDOB+CCC": "#fbbf24",
    "P+ZPETC+DDOB+CCC+NC": "#1d4ed8",
    "P+VFF": "#dc2626",
}
_EXTRA_COLORS = ["#7c3aed", "#0891b2", "#be185d", "#65a30d", "#ea580c", "#475569"]
DIRECTION_COLORS = {"ccw": "#1d4ed8", "cw": "#dc2626"}


def controller_color(name: str, index: int = 0) -> str:
    """The colour of a controller configuration, the same in every figure.

    Parameters
    ----------
    name : str
        A configuration (``'P+ZPETC'``...); a measured ``'recorded ...'`` series is
        near-black.
    index : int
        Position of an unknown name among the series (picks a stable fallback colour).

    Returns
    -------
    str
        A ``#rrggbb`` colour.
    """
    if name.startswith("recorded"):
        return "#374151"
    return CONTROLLER_COLORS.get(name, _EXTRA_COLORS[index % len(_EXTRA_COLORS)])


def nice_step(span: float) -> float:
    """A 1-2-5 step giving about four divisions of ``span``.

    Parameters
    ----------
    span : float
        The range to divide (> 0; otherwise the step is 1).

    Returns
    -------
    float
        1, 2 or 5 times a power of ten.
    """
    if not np.isfinite(span) or span <= 0:
        return 1.0
    raw = span / 4.0
    mag = 10.0 ** np.floor(np.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)  # pragma: no cover


# ---- controller comparison ----------------------------------------------------------
def grouped_bars(groups: Sequence[str], series: Mapping[str, Sequence[float | None]], *,
                 ylabel: str, title: str, width_in: float = 7.2, height_in: float = 3.0,
                 intervals: Mapping[str, Sequence[Sequence[float] | None]] | None = None
                 ) -> str:
    """Grouped bar chart: one group per ``groups`` entry (e.g. feed), one bar per series.

    Values are printed above the bars (paper Figs. 15/16, 19/20). The title and the
    legend sit above the axes, each on its own rows, so nothing overlaps.

    Parameters
    ----------
    groups : sequence of str
        Group labels along x (e.g. ``'F3000'``).
    series : mapping of str to sequence of float or None
        Controller name -> one value per group, in the unit of ``ylabel`` (None = not
        measured).
    ylabel, title : str
        Axis label (with its unit) and title.
    width_in, height_in : float
        Figure size [inch].
    intervals : mapping of str to sequence, optional
        Name -> one ``[lo, hi]`` (or None) per group, drawn as error bars (the 95 %
        prediction intervals).

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        names = list(series)
        n = max(len(names), 1)
        longest = max((len(x) for x in names), default=1)
        ncols = max(1, min(n, int(width_in * 72 / (longest * 5.0 + 22))))
        rows = -(-n // ncols)
        top = 0.32 + 0.16 * rows + 0.08
        fig = new_figure(width_in, height_in + 0.16 * rows, top=top)
        h = height_in + 0.16 * rows
        ax = fig.add_subplot()
        w = min(0.8 / n, 0.22)  # a lone bar stays a bar, not a wall
        x = np.arange(len(groups))
        vmax = 0.0
        for i, name in enumerate(names):
            vals = np.array([np.nan if v is None else float(v) for v in series[name]])
            pos = x - w * n / 2 + w * (i + 0.5)
            ok = np.isfinite(vals)
            bars = ax.bar(pos[ok], vals[ok], width=w * 0.92, label=name,
                          color=controller_color(name, i), edgecolor="white", linewidth=0.4)
            if ok.any():
                vmax = max(vmax, float(np.nanmax(vals)))
                ax.bar_label(bars, fmt="%.3g", fontsize=6.5, padding=1.5, color="#374151")
            iv = (intervals or {}).get(name)
            if iv is not None:
                lo = np.array([np.nan if (c is None or v is None) else float(c[0])
                               for c, v in zip(iv, series[name])])
                hi = np.array([np.nan if (c is None or v is None) else float(c[1])
                               for c, v in zip(iv, series[name])])
                k = np.isfinite(lo) & np.isfinite(hi) & ok
                if k.any():
                    ax.errorbar(pos[k], vals[k], yerr=[np.maximum(vals[k] - lo[k], 0),
                                                      np.maximum(hi[k] - vals[k], 0)],
                                fmt="none", ecolor="#111827", elinewidth=0.8, capsize=2.0)
                    vmax = max(vmax, float(np.nanmax(hi[k])))
        ax.set_xticks(x, list(groups))
        ax.set_ylabel(ylabel)
        ax.grid(axis="x", visible=False)
        ax.set_ylim(0, vmax * 1.12 if vmax > 0 else 1)
        fig.text(0.62 / width_in, 1 - 0.08 / h, title, ha="left", va="top", fontsize=10,
                 fontweight="bold")
        fig.legend(loc="upper left", bbox_to_anchor=(0.55 / width_in, 1 - 0.3 / h),
                   ncols=ncols, fontsize=7.2, handlelength=1.0, columnspacing=1.0,
                   borderaxespad=0.0)
        return figure_to_svg(fig)


# ---- circle tests -------------------------------------------------------------------
@dataclass(frozen=True)
class PolarTrace:
    """One direction of a circle test for :func:`dbb_polar`.

    Attributes
    ----------
    label : str
        Legend text.
    angle_deg : ndarray
        Polar angle of each feedback sample about the nominal centre [deg].
    radial_um : ndarray
        Its radial deviation from the nominal radius [µm].
    color : str
        Line colour.
    """

    label: str
    angle_deg: np.ndarray
    radial_um: np.ndarray
    color: str = "#1d4ed8"


def dbb_polar(traces: Sequence[PolarTrace], *, radius_mm: float, title: str,
              legend_notes: Sequence[str] = (), size_in: float = 4.4) -> str:
    """DBB polar plot: radial deviation magnified about the nominal circle.

    The nominal circle is drawn at unit radius; a deviation ``d`` µm is drawn at
    ``1 + d / s`` with ``s`` chosen so the largest deviation takes 40 % of the
    radius. Dotted rings mark multiples of the scale step, and a scale bar
    states the step in µm (the magnification is the figure's only scale).

    Parameters
    ----------
    traces : sequence of PolarTrace
        One per direction.
    radius_mm : float
        Nominal radius [mm] (stated in the legend).
    title : str
        Figure title.
    legend_notes : sequence of str
        Extra legend lines (e.g. the ISO 230-4 numbers).
    size_in : float
        Width of the (square) plot [inch].

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        n_leg = 2 + len(traces) + len(legend_notes)
        leg_h = 0.16 * n_leg + 0.1
        fig = new_figure(size_in, size_in + leg_h - 0.3, left=0.05, right=0.05, top=0.3,
                         bottom=leg_h)
        ax = fig.add_subplot()
        ax.set_aspect("equal")
        ax.axis("off")
        peak = max((float(np.nanmax(np.abs(tr.radial_um))) for tr in traces
                    if np.size(tr.radial_um) and np.isfinite(tr.radial_um).any()), default=1.0)
        peak = max(peak, 1e-3)
        s_um = peak / 0.4  # µm per unit radius
        step = nice_step(2 * peak)
        th = np.linspace(0, 2 * np.pi, 361)
        # rings and spokes
        k_max = int(np.ceil(peak / step))
        for k in range(-k_max, k_max + 1):
            r = 1 + k * step / s_um
            if r <= 0.05:
                continue
            ax.plot(r * np.cos(th), r * np.sin(th), lw=0.5 if k else 1.0,
                    color="#9ca3af" if k else "#111827", ls=":" if k else "-", zorder=1)
        for ang in range(0, 360, 45):
            a = np.deg2rad(ang)
            r0, r1 = 1 - (k_max + 0.3) * step / s_um, 1 + (k_max + 0.3) * step / s_um
            ax.plot([r0 * np.cos(a), r1 * np.cos(a)], [r0 * np.sin(a), r1 * np.sin(a)],
                    lw=0.4, color="#d1d5db", zorder=0)
        lim = 1 + (k_max + 0.45) * step / s_um
        for ang, lab in ((0, "0°"), (90, "90°"), (180, "180°"), (270, "270°")):
            a = np.deg2rad(ang)
            ax.text(lim * 1.02 * np.cos(a), lim * 1.02 * np.sin(a), lab, ha="center",
                    va="center", fontsize=7.5, color="#6b7280")
        ax.plot([], [], color="#111827", lw=1.0, label=f"nominal R = {radius_mm:g} mm")
        for tr in traces:
            a, d = angular_envelope(tr.angle_deg, tr.radial_um, n_bins=ANGLE_BINS)
            if a.size == 0:
                continue
            a = np.r_[a, a[:1] + 360.0] if a[-1] - a[0] > 350 else a
            d = np.r_[d, d[:1]] if a.size > d.size else d
            r = 1 + d / s_um
            rad = np.deg2rad(a)
            ax.plot(r * np.cos(rad), r * np.sin(rad), color=tr.color, lw=1.0, label=tr.label,
                    zorder=3)
        # scale bar (bottom right): one ring step
        y0 = -lim * 1.08
        x1 = lim
        ax.plot([x1 - step / s_um, x1], [y0, y0], color="#111827", lw=2.0,
                solid_capstyle="butt")
        ax.text(x1 - step / (2 * s_um), y0 * 1.035, f"{step:g} µm", ha="center", va="top",
                fontsize=7.5)
        ax.text(-lim, y0, f"rings every {step:g} µm", ha="left", va="center", fontsize=7,
                color="#6b7280")
        ax.set_xlim(-lim * 1.12, lim * 1.12)
        ax.set_ylim(-lim * 1.2, lim * 1.12)
        handles, labels = ax.get_legend_handles_labels()
        for note in legend_notes:
            handles.append(ax.plot([], [], color="none")[0])
            labels.append(note)
        fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.0),
                   fontsize=7.2, ncols=1, handlelength=1.6)
        ax.set_title(title, loc="left")
        return figure_to_svg(fig)


@dataclass(frozen=True)
class Series:
    """A labelled signal ``y(x)`` for the line figures.

    Attributes
    ----------
    label : str
        Legend text.
    x, y : ndarray
        The samples (units as the figure's axis labels).
    color : str or None
        Line colour (None: matplotlib's cycle).
    linestyle : str
        matplotlib line style (``'-'``, ``'--'``...).
    """

    label: str
    x: np.ndarray
    y: np.ndarray
    color: str | None = None
    linestyle: str = "-"


def lines_xy(series: Sequence[Series], *, xlabel: str, ylabel: str, title: str,
             width_in: float = 4.8, height_in: float = 3.0,
             bands: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None) -> str:
    """Lines with markers ``y(x)`` (few points, e.g. one per feed).

    Parameters
    ----------
    series : sequence of Series
        The lines.
    xlabel, ylabel, title : str
        Axis labels (with units) and title.
    width_in, height_in : float
        Figure size [inch].
    bands : mapping of str to (ndarray, ndarray), optional
        Series label -> ``(lo, hi)`` shaded around it (e.g. a 95 % interval).

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        fig = new_figure(width_in, height_in)
        ax = fig.add_subplot()
        for s in series:
            x, y = np.asarray(s.x, float), np.asarray(s.y, float)
            ax.plot(x, y, s.linestyle, marker="o", ms=3.5, lw=1.2, color=s.color, label=s.label)
            b = (bands or {}).get(s.label)
            if b is not None:
                ax.fill_between(x, np.asarray(b[0], float), np.asarray(b[1], float),
                                color=s.color, alpha=0.18, lw=0)
        ax.axhline(0.0, color="#6b7280", lw=0.6)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title, loc="left")
        ax.legend(loc="best", fontsize=7)
        return figure_to_svg(fig)


def contour_vs_angle(series: Sequence[Series], *, title: str,
                     width_in: float = 4.6, height_in: float = 3.0) -> str:
    """Contour error [µm] against the polar angle [deg], one line per series.

    Parameters
    ----------
    series : sequence of Series
        ``x`` the angle [deg], ``y`` the contour error [µm]; long ones are drawn as
        their angular min/max envelope.
    title : str
        Figure title.
    width_in, height_in : float
        Figure size [inch].

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        fig = new_figure(width_in, height_in)
        ax = fig.add_subplot()
        for s in series:
            a, v = angular_envelope(s.x, s.y, n_bins=ANGLE_BINS)
            ax.plot(a, v, label=s.label, color=s.color, lw=0.9)
        ax.axhline(0.0, color="#111827", lw=0.7)
        ax.set_xlim(0, 360)
        ax.set_xticks(np.arange(0, 361, 45))
        ax.set_xlabel("angle [deg]")
        ax.set_ylabel("contour error [µm] (outward +)")
        ax.set_title(title, loc="left")
        if series:
            ax.legend(loc="best")
        return figure_to_svg(fig)


def signals_vs_time(panels: Mapping[str, Sequence[Series]], *, ylabel: str, title: str,
                    xlabel: str = "time [s]", width_in: float = 7.2,
                    panel_height_in: float = 1.3,
                    spans: Sequence[tuple[float, float]] = ()) -> str:
    """Stacked panels sharing the x axis (e.g. tracking error per axis against time).

    Signals longer than :data:`MAX_POINTS` are min/max decimated, and the panel
    says so, so the envelope of every excursion is kept.

    Parameters
    ----------
    panels : mapping of str to sequence of Series
        Panel name (prefixed to ``ylabel``, e.g. the axis) -> its lines.
    ylabel, title, xlabel : str
        The y label's unit part (``'[µm]'``), the title, and the x label.
    width_in : float
        Figure width [inch].
    panel_height_in : float
        Height of each panel [inch].
    spans : sequence of (float, float)
        x ranges shaded in every panel (e.g. the evaluation arc) [s].

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        n = max(len(panels), 1)
        multi = any(len(v) > 1 for v in panels.values())
        top = 0.52 if multi else 0.3
        h = top + 0.45 + panel_height_in * n
        fig = new_figure(width_in, h, left=0.75, top=top, bottom=0.45, hspace=0.12)
        axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
        decimated = False
        for ax, (name, series) in zip(axes, panels.items()):
            for lo, hi in spans:
                ax.axvspan(lo, hi, color="#dbeafe", alpha=0.35, lw=0, zorder=0)
            for s in series:
                x, y = minmax_decimate(s.x, s.y, MAX_POINTS // 2)
                decimated |= x.size < np.size(s.x)
                ax.plot(x, y, label=s.label, color=s.color, lw=0.8)
            ax.set_ylabel(f"{name} {ylabel}")
            if len(series) > 1 and ax is axes[0]:
                ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=len(series),
                          fontsize=7.5, borderaxespad=0.2)
        axes[-1].set_xlabel(xlabel)
        fig.text(0.75 / width_in, 1 - 0.08 / h, title, ha="left", va="top", fontsize=10,
                 fontweight="bold")
        if decimated:
            fig.text(1 - 0.15 / width_in, 1 - 0.1 / h, "long record: min/max envelope",
                     ha="right", va="top", fontsize=7, color="#6b7280")
        return figure_to_svg(fig)


# ---- identification -----------------------------------------------------------------
@dataclass(frozen=True)
class FrictionPanel:
    """One axis of :func:`friction_fit` (paper Fig. 8).

    Attributes
    ----------
    axis : str
        Axis name.
    plateau_rpm, plateau_torque : ndarray
        Mean motor velocity [rpm] and friction torque (``torque_unit``) of each steady
        plateau (empty: no measured data).
    plateau_spread : ndarray or None
        Standard deviation of the torque on each plateau.
    model_rpm, model_torque : ndarray
        The fitted model's curve.
    torque_unit : str
        Unit of the torque (motor current ``'A'``, or ``'Nm'``).
    other_models : mapping of str to (ndarray, ndarray), optional
        Alternative models' curves (velocity [rpm], torque) by name.
    """

    axis: str
    plateau_rpm: np.ndarray
    plateau_torque: np.ndarray
    plateau_spread: np.ndarray | None
    model_rpm: np.ndarray
    model_torque: np.ndarray
    torque_unit: str = "A"
    other_models: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None


def friction_fit(panels: Sequence[FrictionPanel], *, title: str, width_in: float = 7.2,
                 height_in: float = 3.0) -> str:
    """Steady-state plateaus (mean ± spread) and the fitted friction model per axis.

    Parameters
    ----------
    panels : sequence of FrictionPanel
        One per axis, side by side.
    title : str
        Figure title.
    width_in, height_in : float
        Figure size [inch].

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        fig = new_figure(width_in, height_in, top=0.55, wspace=0.28)
        axes = fig.subplots(1, max(len(panels), 1), squeeze=False)[0]
        for ax, p in zip(axes, panels):
            if np.size(p.plateau_rpm):
                ax.errorbar(p.plateau_rpm, p.plateau_torque,
                            yerr=None if p.plateau_spread is None else p.plateau_spread,
                            fmt="o", ms=3.2, color="#111827", ecolor="#9ca3af", elinewidth=0.8,
                            capsize=1.5, label="plateaus (mean ± sd)", zorder=3)
            ax.plot(p.model_rpm, p.model_torque, color="#2563eb", lw=1.3,
                    label="piecewise model", zorder=2)
            for i, (name, (v, tq)) in enumerate((p.other_models or {}).items()):
                ax.plot(v, tq, lw=1.0, ls="--", color=_EXTRA_COLORS[i % 6], label=name)
            ax.axhline(0, color="#6b7280", lw=0.6)
            ax.axvline(0, color="#6b7280", lw=0.6)
            ax.set_xlabel("motor velocity [rpm]")
            ax.set_ylabel(f"friction torque [{p.torque_unit}]")
            ax.set_title(f"{p.axis.upper()} axis", loc="left")
            ax.legend(loc="upper left", fontsize=7)
        fig.suptitle(title, x=0.62 / width_in, y=1 - 0.06 / height_in, ha="left", va="top",
                     fontsize=10, fontweight="bold")
        return figure_to_svg(fig)


def bode_with_h1(f_hz: np.ndarray, model: np.ndarray, *, title: str,
                 f_h1_hz: np.ndarray | None = None, h1: np.ndarray | None = None,
                 coherence: np.ndarray | None = None, width_in: float = 4.8,
                 height_in: float = 4.4, band: Any = None) -> str:
    """Bode magnitude and phase of a model beside the nonparametric H1 estimate (+ coherence).

    Parameters
    ----------
    f_hz : ndarray
        Frequencies of the model's response [Hz].
    model : ndarray of complex
        The model's frequency response at ``f_hz``.
    title : str
        Figure title.
    f_h1_hz, h1 : ndarray, optional
        The H1 estimate's frequencies [Hz] and complex values.
    coherence : ndarray, optional
        Coherence at ``f_h1_hz`` (a third panel).
    width_in, height_in : float
        Figure size [inch].
    band : object, optional
        With ``f_hz``, ``mag_db_lo/hi``, ``phase_deg_lo/hi`` (e.g.
        :class:`dbbkit.ident.arx.FrequencyBand`): shaded as the model's 95 % band.

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        rows = 3 if coherence is not None else 2
        ratios = [3, 2, 1.3][:rows]
        fig = new_figure(width_in, height_in, left=0.7, hspace=0.1)
        axes = fig.subplots(rows, 1, sharex=True, gridspec_kw={"height_ratios": ratios})
        ax_m, ax_p = axes[0], axes[1]
        ok = np.asarray(f_hz) > 0
        f = np.asarray(f_hz)[ok]
        m = np.asarray(model)[ok]
        if h1 is not None and f_h1_hz is not None:
            fh = np.asarray(f_h1_hz)
            hh = np.asarray(h1)
            k = fh > 0
            ax_m.semilogx(fh[k], 20 * np.log10(np.abs(hh[k])), "o", ms=2.0, mew=0,
                          color="#f59e0b", label="H1 estimate (Welch)", zorder=3)
            ax_p.semilogx(fh[k], np.degrees(np.unwrap(np.angle(hh[k]))), "o", ms=2.0, mew=0,
                          color="#f59e0b", zorder=3)
        if band is not None and getattr(band, "n_draws", 1):
            fb = np.asarray(band.f_hz)
            kb = fb > 0
            ax_m.fill_between(fb[kb], np.asarray(band.mag_db_lo)[kb],
                              np.asarray(band.mag_db_hi)[kb], color="#93c5fd", alpha=0.6,
                              lw=0, label="model 95 % band", zorder=2)
            ax_p.fill_between(fb[kb], np.asarray(band.phase_deg_lo)[kb],
                              np.asarray(band.phase_deg_hi)[kb], color="#93c5fd", alpha=0.6,
                              lw=0, zorder=2)
        ax_m.semilogx(f, 20 * np.log10(np.abs(m)), color="#2563eb", lw=1.3, label="ARX model")
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(m))), color="#2563eb", lw=1.3)
        ax_m.set_ylabel("magnitude [dB]")
        ax_p.set_ylabel("phase [deg]")
        ax_m.legend(loc="lower left", fontsize=7)
        if coherence is not None and f_h1_hz is not None:
            fh = np.asarray(f_h1_hz)
            k = fh > 0
            axes[2].semilogx(fh[k], np.asarray(coherence)[k], color="#059669", lw=0.9)
            axes[2].set_ylim(0, 1.05)
            axes[2].set_ylabel("coherence")
        axes[-1].set_xlabel("frequency [Hz]")
        ax_m.set_title(title, loc="left")
        return figure_to_svg(fig)


def correlation_test(lags: np.ndarray, panels: Mapping[str, tuple[np.ndarray, float]], *,
                     title: str, width_in: float = 4.8, height_in: float = 3.2) -> str:
    """Residual tests: stems of correlation against lag with the confidence band.

    Parameters
    ----------
    lags : ndarray
        Lags [samples].
    panels : mapping of str to (ndarray, float)
        Label (e.g. "residual autocorrelation") -> (values per lag, confidence bound).
    title : str
        Figure title.
    width_in, height_in : float
        Figure size [inch].

    Returns
    -------
    str
        The figure as inline SVG (:func:`dbbkit.report.svg.figure_to_svg`).
    """
    with style():
        n = max(len(panels), 1)
        fig = new_figure(width_in, height_in, left=0.75, hspace=0.35)
        axes = fig.subplots(n, 1, squeeze=False)[:, 0]
        lag = np.asarray(lags)
        for ax, (name, (vals, bound)) in zip(axes, panels.items()):
            vals = np.asarray(vals, dtype=float)
            lg = lag[: vals.size] if lag.size >= vals.size else np.arange(vals.size)
            ax.vlines(lg, 0, vals, color="#2563eb", lw=0.9)
            ax.plot(lg, vals, "o", ms=1.8, color="#2563eb")
            ax.axhspan(-bound, bound, color="#fde68a", alpha=0.45, lw=0, label="99 % bound")
            ax.axhline(0, color="#6b7280", lw=0.6)
            ax.set_ylabel(name, fontsize=7.5)
            ax.legend(loc="upper right", fontsize=6.5)
        axes[-1].set_xlabel("lag [samples]")
        axes[0].set_title(title, loc="left")
        return figure_to_svg(fig)
