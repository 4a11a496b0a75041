"""Controller design section: the coefficients in the paper's printed form (Sect. 4.1).

A design JSON among the inputs (``dbbkit design -o``) is read back with
:func:`dbbkit.control.design.design_from_json`; a machine profile without a
design JSON is designed with :func:`dbbkit.control.design.design` (default
options, as ``dbbkit design`` does). Either way the text is
:func:`dbbkit.report.text.format_design`, so it reads line by line like the
paper, after a table of the main gains.
"""
from __future__ import annotations

from typing import Any

from dbbkit.errors import DbbkitError
from dbbkit.report.records import Cell, Paragraph, Preformatted, Section, Table, fmt_num


def _gains_table(d: Any) -> Table:
    rows = []
    for name, ax in d.axes.items():
        rows.append([Cell(name.upper()), Cell(fmt_num(ax.kp_rpm_per_mm, 6), numeric=True),
                     Cell(fmt_num(ax.kv_per_s, 4), numeric=True),
                     Cell(str(ax.zpetc.preview), numeric=True),
                     Cell(str(ax.zpetc.n_unacceptable_zeros), numeric=True),
                     Cell(fmt_num(ax.ddob.cutoff_hz), numeric=True),
                     Cell(fmt_num(ax.ddob.b0, 6), numeric=True),
                     Cell(fmt_num(ax.vff_gain, 4), numeric=True),
                     Cell("yes" if ax.friction_comp is not None else "no")])
    return Table(["axis", "Kp [rpm/mm]", "Kv [1/s]", "ZPETC preview [samples]",
                  "unacceptable zeros", "DDOB cut-off [Hz]", "b0", "VFF gain [rpm per mm/s]",
                  "friction comp."], rows,
                 caption=f"Controller gains · {d.machine} · CCC gain C = {d.ccc_gain:g}")


def _section(d: Any, source: str) -> Section:
    from dbbkit.report.text import format_design
    sec = Section(f"Controller design · {d.machine}")
    sec.blocks.append(Paragraph(source, kind="note"))
    sec.blocks.append(_gains_table(d))
    sec.blocks.append(Preformatted(format_design(d),
                                   caption="Coefficients in the paper's printed form "
                                           "(Sect. 4.1; polynomials in powers of z)."))
    return sec


def design_sections(inp: Any) -> list[Section]:
    """One section per design JSON input, else one per profile input."""
    from dbbkit.control.design import ControllerDesign, design, design_from_json
    out = []
    for path, d in inp.designs:  # a design object, or the JSON of a design file
        if not isinstance(d, ControllerDesign):
            d = design_from_json(d, path=str(path))
        out.append(_section(d, f"From {path.name}."))
    if out:
        return out
    for path, profile in inp.profiles:
        try:
            d = design(profile)
        except DbbkitError as exc:
            sec = Section(f"Controller design · {profile.machine}")
            sec.blocks.append(Paragraph(f"No design from {path.name}: {exc}", kind="warning"))
            out.append(sec)
            continue
        out.append(_section(d, f"Designed from the profile {path.name} with the default "
                               "options of 'dbbkit design'."))
    return out
