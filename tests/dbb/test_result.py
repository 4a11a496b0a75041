"""The analysis result objects: JSON round trip, class choice, DataFrame view."""
import json

import numpy as np
import pytest

from dbbkit._record import JsonRecord
from dbbkit.dbb.analyze import analyze
from dbbkit.dbb.result import (CircleAnalysis, PathAnalysis, analysis_from_json)
from dbbkit.errors import DbbkitError

from .synth import Errors, circle_pair
from .test_analyze import line_log

E = Errors(ox_mm=0.002, backlash_x_mm=0.003, tau_x_s=0.0011, tau_y_s=0.001, noise_mm=2e-4)


@pytest.fixture(scope="module")
def circle():
    return analyze(circle_pair(50.0, 3000.0, E))


@pytest.fixture(scope="module")
def line():
    return analyze(line_log())


def test_types(circle, line):
    assert isinstance(circle, CircleAnalysis) and circle.is_circle and circle.plane == "xy"
    assert isinstance(line, PathAnalysis) and not line.is_circle and line.plane == "xy"


@pytest.mark.parametrize("name", ["circle", "line"])
def test_json_round_trip_is_exact(request, name):
    res = request.getfixturevalue(name)
    text = json.dumps(res.to_json(), allow_nan=False)
    back = analysis_from_json(json.loads(text))
    assert type(back) is type(res)
    assert json.dumps(back.to_json(), allow_nan=False) == text
    assert back == res


def test_typed_fields_agree_with_json(circle):
    j = circle.to_json()
    assert circle.circle.G_b_um == j["circle"]["G_b_um"]
    assert circle.circle.G_lsc_um["cw"] == j["circle"]["G_lsc_um"]["cw"]
    assert circle.tracking_um["x"].max == j["tracking_um"]["x"]["max"]
    assert circle.contour_um.path == "circle" == j["contour_um"]["path"]
    assert circle.logs[1].samples == j["logs"][1]["samples"]
    assert list(j)[:6] == ["dbbkit_version", "logs", "tracking_um", "contour_um", "circle",
                           "diagnosis"]


def test_dataframe_rows(circle, line):
    df = circle.to_dataframe()
    assert list(df.index) == ["ccw", "cw"]
    assert df.loc["cw", "G_lsc_um"] == circle.circle.G_lsc_um["cw"]
    assert np.all(df["H_um"] == circle.circle.H_um)
    assert df.loc["ccw", "contour_max_um"] == circle.contour_um.max
    ldf = line.to_dataframe()
    assert len(ldf) == 1 and ldf["contour_max_um"].iloc[0] == line.contour_um.max
    assert ldf["path"].iloc[0] == "line"


def test_missing_key_names_it(circle):
    j = circle.to_json()
    del j["circle"]["radius_mm"]
    with pytest.raises(DbbkitError, match="circle.radius_mm"):
        CircleAnalysis.from_json(j)


def test_record_omits_none_only_where_marked():
    from dataclasses import dataclass, field

    @dataclass(frozen=True)
    class R(JsonRecord):
        a: float | None
        b: float | None = field(default=None, metadata={"omit_none": True, "json": "B"})

    assert R(None).to_json() == {"a": None}
    assert R(1.0, float("nan")).to_json() == {"a": 1.0, "B": None}
    assert R.from_json({"a": 2, "B": 3}) == R(2, 3)
