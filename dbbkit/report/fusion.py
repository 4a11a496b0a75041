"""Report pages of a ballbar test from its capture, fused with the encoder log(s).

One section per ballbar analysis (:class:`dbbkit.dbb.ballbar.BallbarAnalysis`): the
ballbar's own circle page (as for any circle test), and with encoder logs the fusion
page: per direction a polar plot overlaying the ballbar's trace, the encoder's trace and
their difference (outside the loop); the clock offset with its 95 % interval and the
agreement; and one table row per error source saying whether the loop saw it, where it
comes from and what fixes it (compensation table, controller tuning, mechanics).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dbbkit.report import plots
from dbbkit.report.records import Cell, FigureBlock, Paragraph, Section, Table, fmt_num

UNITS = {"um": "µm", "urad": "µrad"}
COLORS = {"ballbar": "#1d4ed8", "encoder": "#d97706", "difference": "#059669"}


def _value(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return " / ".join(fmt_num(x) for x in v)
    return fmt_num(v)


def fusion_section(fusion: Any) -> Section:
    """The fusion page of one ballbar capture with its encoder log(s).

    Parameters
    ----------
    fusion : FusionResult
        :class:`~dbbkit.dbb.fusion.FusionResult`.

    Returns
    -------
    Section
        Alignment, polar plots of ballbar, encoder and their difference per direction,
        and the error sources split by what the loop could see.
    """
    js = fusion.to_json()
    sec = Section("Ballbar and encoders: inside and outside the loop", level=3)
    bits = []
    for a in js["alignment"]:
        lo, hi = a["ci95"]
        bits.append(f"{a['path'] or 'encoder log ' + str(a['log'] + 1)} "
                    f"({', '.join(a['directions'])}): clock offset {a['time_offset_s']:.6f} s, "
                    f"95 % interval {lo:.6f} to {hi:.6f} s")
    sec.blocks.append(Paragraph("Alignment (ballbar capture time minus encoder log time): "
                                + "; ".join(bits) + f". Agreement (RMS of ballbar minus encoder "
                                f"radial deviation over the data arcs): "
                                f"{fmt_num(js['agreement'])} µm."))
    for tr in fusion.traces:
        ang = np.degrees(tr.angle_rad)
        traces = [plots.PolarTrace("ballbar (at the tool)", ang, tr.ballbar_um,
                                   COLORS["ballbar"]),
                  plots.PolarTrace("encoder (what the loop saw)", ang, tr.encoder_um,
                                   COLORS["encoder"]),
                  plots.PolarTrace("difference (outside the loop)", ang,
                                   tr.difference_um - (0.0 if fusion.zero_calibrated
                                                       else tr.difference_um.mean()),
                                   COLORS["difference"])]
        sec.blocks.append(FigureBlock(
            plots.dbb_polar(traces, radius_mm=fusion.radius_mm,
                            title=f"{tr.direction.upper()}: ballbar, encoder, difference"),
            caption=f"{tr.direction.upper()} data arc: radial deviation from the nominal "
                    f"circle at the encoder's angles, magnified (scale bar in µm).",
            width="half"))
    rows = []
    for row in js["sources"]:
        rows.append([Cell(row["source"]), Cell(row["loop"]),
                     Cell(_value(row["value"]) + " " + UNITS.get(row["unit"], row["unit"]),
                          numeric=True),
                     Cell(row["origin"]), Cell(row["fix"])])
    sec.blocks.append(Table(["source", "loop", "value", "where it comes from", "what fixes it"],
                            rows, caption="Error sources, split by what the servo loop could "
                                          "see (inside: the encoder log) and what it could not "
                                          "(outside: ballbar minus encoder)."))
    if js["notes"]:
        sec.blocks.append(Paragraph("Fusion notes: " + "; ".join(js["notes"]) + ".", kind="note"))
    return sec


def ballbar_sections(analyses: Sequence[Any]) -> list[Section]:
    """A "Ballbar tests" section: per analysis its circle page and, if fused, the fusion page.

    Parameters
    ----------
    analyses : sequence of BallbarAnalysis

    Returns
    -------
    list of Section
        Empty without analyses.
    """
    if not analyses:
        return []
    from dbbkit.report.circle import circle_section, circle_title
    from dbbkit.report.runs import Run
    top = Section("Ballbar tests", level=2)
    out = [top]
    for ba in analyses:
        run = Run(ba.details.result.to_json(), list(ba.logs), ba.details)
        out.append(circle_section(run, "Ballbar · " + circle_title(run)))
        if ba.fusion is not None:
            out.append(fusion_section(ba.fusion))
    return out
