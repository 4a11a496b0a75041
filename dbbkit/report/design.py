"""Controller design section: the coefficients in the paper's printed form (Sect. 4.1).

Each design added to the report (a :class:`~dbbkit.control.design.ControllerDesign`;
the loader reads a design JSON with :func:`dbbkit.control.design.design_from_json`) gets a
section; a machine profile without a design is designed with
:func:`dbbkit.control.design.design` (default options, as ``dbbkit design`` does). Either way the text is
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


def _name(path: Any, what: str) -> str:
    """The file name of ``path``, or what was passed in memory."""
    return path.name if path is not None else what


def design_sections(inp: Any) -> list[Section]:
    """The controller design sections of a report.

    Parameters
    ----------
    inp : Inputs
        ``inp.designs``: (file or None, ControllerDesign); ``inp.profiles``: (file or
        None, MachineProfile).

    Returns
    -------
    list of Section
        One per design; without designs, one per profile, designed with the default
        options of ``dbbkit design`` (a warning section when that fails).
    """
    from dbbkit.control.design import design
    out = []
    for path, d in inp.designs:
        out.append(_section(d, f"From {_name(path, 'the design passed in')}."))
    if out:
        return out
    for path, profile in inp.profiles:
        name = _name(path, "the profile passed in")
        try:
            d = design(profile)
        except DbbkitError as exc:
            sec = Section(f"Controller design · {profile.machine}")
            sec.blocks.append(Paragraph(f"No design from {name}: {exc}", kind="warning"))
            out.append(sec)
            continue
        out.append(_section(d, f"Designed from the profile {name} with the default "
                               "options of 'dbbkit design'."))
    return out
