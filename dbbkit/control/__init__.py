"""Controller design: ZPETC, DDOB, CCC, friction compensation and their assembly.

Public entry points (see :mod:`dbbkit.control.design` for the signal-flow contract):
:func:`~dbbkit.control.design.design`, :func:`~dbbkit.control.design.paper_design`,
:func:`~dbbkit.control.design.design_to_json`, :func:`~dbbkit.control.design.design_from_json`,
:func:`~dbbkit.report.text.format_design` (its printed form),
:func:`~dbbkit.control.ccc.ccc_correction`,
:func:`~dbbkit.control.friction_comp.compensation_torque`.
"""
