"""JUnit XML for CI systems.

One ``<testcase>`` per entry x checked metric: ``classname`` is the entry id
(the log's relative path, or ``pair:...``), ``name`` the metric. A regression is
a ``<failure>``; a file that cannot be read or analysed is one test case named
after the failing stage with an ``<error>``; a baseline entry no longer found is
a ``<skipped>`` case. Without a baseline, each metric is a passing case whose
``system-out`` holds the value. The document is deterministic (sorted, no
timestamps) and escaped by :mod:`xml.etree.ElementTree`.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from typing import Any

from dbbkit.batch.checks import Comparison


def _fmt(x: float | None) -> str:
    return "null" if x is None else f"{x:.6g}"


def junit_xml(entries: Sequence[Mapping[str, Any]], errors: Sequence[Mapping[str, Any]],
              comparisons: Sequence[Comparison], missing: Sequence[Mapping[str, Any]],
              *, suite: str = "dbbkit batch") -> str:
    """The JUnit XML text.

    Parameters
    ----------
    entries : sequence of BatchEntry or mapping
        Entries with ``id``, ``name`` and ``metrics`` (checked metric -> value).
    errors : sequence of mapping
        ``{"entry", "stage", "type", "message"}`` of bad inputs.
    comparisons : sequence of Comparison
        Every compared metric (:class:`~dbbkit.batch.checks.Comparison`).
    missing : sequence of mapping
        Baseline entries not found (``{"id", "name"}``).
    suite : str
        The test suite's name.

    Returns
    -------
    str
        The XML document: a test case per checked metric (a failure when regressed), an
        error per bad input, a skipped case per missing metric or entry.
    """
    by_key = {(c.entry, c.metric): c for c in comparisons}
    cases: list[ET.Element] = []
    n_fail = n_err = n_skip = 0
    for e in sorted(entries, key=lambda e: e["id"]):
        for metric, value in sorted(e["metrics"].items()):
            case = ET.Element("testcase", classname=e["id"], name=metric)
            comp = by_key.get((e["id"], metric))
            if comp is not None and comp.status == "regressed":
                n_fail += 1
                f = ET.SubElement(case, "failure", type="regression",
                                  message=f"{metric} regressed: {_fmt(comp.baseline)} -> "
                                          f"{_fmt(comp.value)} (+{_fmt(comp.delta)}, allowed "
                                          f"{_fmt(comp.allowed)})")
                f.text = f"{e['name']}"
            out = ET.SubElement(case, "system-out")
            if comp is None:
                out.text = f"value={_fmt(value)} (no baseline)"
            else:
                out.text = (f"value={_fmt(comp.value)} baseline={_fmt(comp.baseline)} "
                            f"delta={_fmt(comp.delta)} allowed={_fmt(comp.allowed)} "
                            f"status={comp.status}")
            cases.append(case)
        # baseline metrics no longer computed
        for comp in sorted((c for c in comparisons if c.entry == e["id"]
                            and c.status == "missing_metric"), key=lambda c: c.metric):
            case = ET.Element("testcase", classname=e["id"], name=comp.metric)
            ET.SubElement(case, "skipped", message="in the baseline but not computed now")
            n_skip += 1
            cases.append(case)
    for err in sorted(errors, key=lambda r: (r["entry"], r["stage"])):
        case = ET.Element("testcase", classname=err["entry"], name=err["stage"])
        el = ET.SubElement(case, "error", type=err["type"], message=err["message"])
        el.text = err["message"]
        n_err += 1
        cases.append(case)
    for m in sorted(missing, key=lambda m: m["id"]):
        case = ET.Element("testcase", classname=m["id"], name="present")
        ET.SubElement(case, "skipped", message=f"in the baseline but not found: {m['name']}")
        n_skip += 1
        cases.append(case)
    stats = {"tests": str(len(cases)), "failures": str(n_fail), "errors": str(n_err),
             "skipped": str(n_skip)}
    root = ET.Element("testsuites", name=suite, **stats)
    ts = ET.SubElement(root, "testsuite", name=suite, **stats)
    ts.extend(cases)
    ET.indent(root, space=" ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
