"""The metric registry: each reader gives the JSON's value, the tolerances are the batch's.

The analyses are real: a CCW/CW pair and one direction of a committed sample log, a
synthetic pair with injected errors, a line, and a one-axis log. Every reader is
checked against an independent walk of the JSON text (``json.loads`` of
``to_json()``), on the object and on its JSON; the checked metrics against the batch's
former rule (every numeric JSON leaf matching the glob patterns, pairs keeping the
bi-directional prefixes); the comparison metrics against their definitions computed
here from the JSON.
"""
from __future__ import annotations

import fnmatch
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dbbkit.dbb.analyze import analyze
from dbbkit.dbb.metric_registry import (METRICS, Tolerance, bidirectional_circle_metrics,
                                        checked, checked_values, circle_key,
                                        comparison_names, comparison_values, metric,
                                        per_direction_circle_metrics)
from dbbkit.log.model import Metadata, ServoLog
from dbbkit.log.registry import read_log

from .synth import Errors, circle_pair

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"

#: the batch's checked metrics and default tolerances before the registry held them
OLD_CHECKED = (
    ("tracking_um.*.max", Tolerance(abs=1.0, rel=0.10)),
    ("tracking_um.*.rms", Tolerance(abs=0.5, rel=0.10)),
    ("contour_um.max", Tolerance(abs=0.5, rel=0.10)),
    ("contour_um.rms", Tolerance(abs=0.2, rel=0.10)),
    ("circle.G_lsc_um.*", Tolerance(abs=0.5, rel=0.10)),
    ("circle.G_mz_um.*", Tolerance(abs=0.5, rel=0.10)),
    ("circle.G_b_um", Tolerance(abs=0.5, rel=0.10)),
    ("circle.H_um", Tolerance(abs=0.5, rel=0.10)),
    ("diagnosis.backlash_um.*", Tolerance(abs=0.3, rel=0.10)),
    ("diagnosis.reversal_spike_um.*", Tolerance(abs=0.5, rel=0.10)),
    ("diagnosis.servo_mismatch_ms", Tolerance(abs=0.05, rel=0.10)),
)
OLD_PAIR_PREFIXES = ("circle.G_b_um", "circle.H_um", "diagnosis.")


def _sample(name: str) -> ServoLog:
    path = SAMPLES / name
    assert path.is_file(), f"committed sample log missing: {path}"
    return read_log(path)


def _line_log(n: int = 2000) -> ServoLog:
    t = np.arange(n) * 1e-3
    s = np.clip(t * 50.0, 0, 80.0)
    x, y = s * 0.6, s * 0.8
    rng = np.random.default_rng(3)
    return ServoLog(columns={"t": t, "x_cmd": x, "y_cmd": y,
                             "x_fb": x + rng.normal(0, 1e-3, n),
                             "y_fb": y + rng.normal(0, 1e-3, n)},
                    metadata=Metadata.from_mapping({"test": "line", "sample_period_s": 1e-3}))


def _one_axis_log(n: int = 1500) -> ServoLog:
    t = np.arange(n) * 1e-3
    x = 10.0 * np.sin(2 * np.pi * t)
    rng = np.random.default_rng(4)
    return ServoLog(columns={"t": t, "x_cmd": x, "x_fb": x + rng.normal(0, 2e-3, n)},
                    metadata=Metadata.from_mapping({"sample_period_s": 1e-3}))


@pytest.fixture(scope="module")
def analyses():
    ccw = _sample("circle_R50_F3000_CCW_P-VFF.pmc")
    cw = _sample("circle_R50_F3000_CW_P-VFF.pmc")
    synth = circle_pair(50.0, 3000.0, Errors(ox_mm=0.002, backlash_x_mm=0.003,
                                               tau_x_s=0.0011, tau_y_s=0.001, noise_mm=2e-4))
    return {"sample pair": analyze([ccw, cw]), "sample ccw": analyze(ccw),
            "synthetic pair": analyze(synth), "line": analyze(_line_log()),
            "one axis": analyze(_one_axis_log())}


def _walk(doc, path: str):
    """The JSON leaves at ``path`` ('*' expands over a mapping's keys), independently."""
    out = {}

    def go(obj, segs, done):
        if not segs:
            out[".".join(done)] = obj
            return
        head, rest = segs[0], segs[1:]
        if head == "*":
            for k, v in (obj or {}).items():
                go(v, rest, done + [k])
        elif isinstance(obj, dict):
            go(obj.get(head), rest, done + [head])
        else:
            go(None, rest, done + [head])
    go(doc, path.split("."), [])
    return out


def test_each_reader_equals_the_json_value_on_object_and_json(analyses):
    for label, res in analyses.items():
        doc = json.loads(json.dumps(res.to_json()))
        for m in METRICS:
            if m.path is None:
                continue
            want = _walk(doc, m.glob)
            assert m.path_values(res) == want, (label, m.name)
            assert m.path_values(doc) == want, (label, m.name)
            assert list(m.values(res)) == [m.name_for(p.split(".")[m.path.split(".").index(
                m.placeholder)]) if m.placeholder else m.name for p in want], (label, m.name)


def test_readers_find_the_values_of_each_kind_of_result(analyses):
    pair = analyses["sample pair"]
    assert set(metric("circle.G_lsc_um.{direction}").path_values(pair)) == {
        "circle.G_lsc_um.ccw", "circle.G_lsc_um.cw"}
    assert metric("H_um").values(pair)["H_um"] == pair.circle.H_um is not None
    assert metric("H_um").values(analyses["sample ccw"]) == {"H_um": None}
    assert metric("backlash_{axis}_um").values(pair) == {
        f"backlash_{a}_um": v for a, v in pair.diagnosis["backlash_um"].items()}
    line = analyses["line"]
    assert metric("contour_max_um").values(line) == {"contour_max_um": line.contour_um.max}
    assert metric("G_lsc_{direction}_um").values(line) == {}
    one = analyses["one axis"]
    assert metric("contour_max_um").values(one) == {"contour_max_um": None}
    assert list(metric("tracking_{axis}_max_um").values(one)) == ["tracking_x_max_um"]


def test_tolerances_and_order_are_the_batch_defaults():
    assert tuple((m.glob, m.tolerance) for m in checked()) == OLD_CHECKED
    assert {m.glob for m in checked(pair=True)} == {
        g for g, _ in OLD_CHECKED if g.startswith(OLD_PAIR_PREFIXES)}
    assert all(m.lower_is_better for m in checked())
    units = {m.glob: m.unit for m in checked()}
    assert units["diagnosis.servo_mismatch_ms"] == "ms"
    assert {u for g, u in units.items() if g != "diagnosis.servo_mismatch_ms"} == {"µm"}


def _old_checked(doc) -> dict[str, float]:
    """The batch's former rule: every finite numeric leaf matching a checked pattern."""
    flat = {}

    def go(obj, prefix):
        for k, v in obj.items():
            name = f"{prefix}{k}"
            if isinstance(v, dict):
                go(v, name + ".")
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and \
                    math.isfinite(float(v)):
                flat[name] = float(v)
    go(doc, "")
    return dict(sorted((n, v) for n, v in flat.items()
                       if any(fnmatch.fnmatchcase(n, p) for p, _ in OLD_CHECKED)))


def test_checked_values_equal_the_former_batch_rule(analyses):
    for label, res in analyses.items():
        doc = json.loads(json.dumps(res.to_json()))
        old = _old_checked(doc)
        assert checked_values(res) == old, label
        assert checked_values(doc) == old, label
        assert list(checked_values(res)) == sorted(old)
        pair = {k: v for k, v in old.items() if k.startswith(OLD_PAIR_PREFIXES)}
        assert checked_values(res, pair=True) == pair, label
    # 4 tracking, 2 contour, 2 x 2 G per direction, G(b), H, 2 backlash, 2 reversal
    # spikes, servo mismatch
    assert len(checked_values(analyses["sample pair"])) == 17


def test_comparison_values_follow_their_definitions(analyses):
    assert comparison_names(("x", "y")) == [
        "tracking_x_max_um", "tracking_x_rms_um", "tracking_y_max_um", "tracking_y_rms_um",
        "contour_max_um", "contour_rms_um", "G_um", "reversal_um"]
    for label, res in analyses.items():
        doc = res.to_json()
        want = {}
        for a, v in doc["tracking_um"].items():
            want[f"tracking_{a}_max_um"] = v["max"]
            want[f"tracking_{a}_rms_um"] = v["rms"]
        want["contour_max_um"] = doc["contour_um"]["max"]
        want["contour_rms_um"] = doc["contour_um"]["rms"]
        g = [v for v in ((doc["circle"] or {}).get("G_lsc_um") or {}).values()
             if v is not None]
        want["G_um"] = max(g) if g else None
        diag = doc["diagnosis"] or {}
        rev = [abs(b or 0.0) + abs((diag.get("reversal_spike_um") or {}).get(a) or 0.0)
               for a, b in (diag.get("backlash_um") or {}).items()
               if b is not None or (diag.get("reversal_spike_um") or {}).get(a) is not None]
        want["reversal_um"] = max(rev) if rev else None
        got = comparison_values(res)
        assert got == want and list(got) == list(want), label
        assert comparison_values(doc) == want, label
        axes = tuple(doc["tracking_um"])
        assert list(got) == comparison_names(axes), label
    pair = comparison_values(analyses["synthetic pair"])
    assert pair["G_um"] == max(analyses["synthetic pair"].circle.G_lsc_um.values())
    assert pair["reversal_um"] > 0.0


def test_per_direction_figures_and_lookup():
    assert [m.path for m in per_direction_circle_metrics()] == [
        f"circle.{k}.{{direction}}" for k in ("G_lsc_um", "G_mz_um", "F_max_um", "F_min_um")]
    assert [circle_key(m) for m in bidirectional_circle_metrics()] == ["G_b_um", "H_um", "D_um"]
    with pytest.raises(ValueError):
        circle_key(metric("contour_max_um"))
    assert metric("tracking_x_max_um") is metric("tracking_um.y.max") is metric(
        "tracking_{axis}_max_um")
    assert metric("circle.G_mz_um.cw").name == "G_mz_{direction}_um"
    assert metric("diagnosis.servo_mismatch_ms").unit == "ms"
    assert metric("G_um").path is None and metric("G_um").glob is None
    m = metric("reversal_spike_y_um")
    assert (m.name_for("y"), m.path_for("y"), m.label_for("y")) == (
        "reversal_spike_y_um", "diagnosis.reversal_spike_um.y", "reversal spike Y")
    with pytest.raises(KeyError):
        metric("contour_um.peak")
    with pytest.raises(ValueError):
        metric("G_um").path_for()
    names = [m.name for m in METRICS]
    assert len(set(names)) == len(names)
    paths = [m.path for m in METRICS if m.path]
    assert len(set(paths)) == len(paths)


def test_label_of_names_the_axis_or_direction():
    from dbbkit.dbb.metric_registry import label_of
    assert label_of("tracking_y_max_um") == "max tracking Y"
    assert label_of("tracking_um.x.rms") == "RMS tracking X"
    assert label_of("contour_max_um") == "max contour"
    with pytest.raises(KeyError):
        label_of("no_such_metric_um")
