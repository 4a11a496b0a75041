"""The one serialisation mechanism: groups, order, versions, constants, conversions,
unknown keys, errors naming the dotted field."""
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbbkit._record import JsonRecord, plain
from dbbkit.errors import DbbkitError, ProfileError


@dataclass(frozen=True)
class Leaf(JsonRecord):
    a: float
    tag: str = "t"


@dataclass(frozen=True)
class Box(JsonRecord):
    json_version = ("box_format", 2)
    json_order = ("name", "filt", "leaves", "extra", "const")
    json_error = ProfileError

    num: np.ndarray = field(metadata={"group": "filt"})
    name: str = field(metadata={"missing": "anon"})
    leaves: Mapping[str, Leaf] = field(default_factory=dict)
    pair: tuple[float, int] = (0.0, 0)
    zeros: tuple[complex, ...] = ()
    limit: float = field(default=math.inf, metadata={"null": math.inf})
    kv: float | None = field(default=None, metadata={"group": "extra", "omit_none": True})
    rule: str | None = field(default=None, metadata={"group": "extra", "omit_none": True,
                                                      "json": "kp_rule"})
    const: str = field(default="fixed", init=False, compare=False)

    def _json_check(self):
        return ("pair", "pair[1] must be >= 0") if self.pair[1] < 0 else None


def _box(**kw):
    kw.setdefault("name", "b")
    return Box(np.array([1.0, 2.5]), **kw)


def test_layout_order_groups_version_constants():
    j = _box(name="b", leaves={"x": Leaf(1.5)}, kv=30.5, zeros=(1 + 2j,)).to_json()
    assert list(j) == ["box_format", "name", "filt", "leaves", "extra", "const", "pair",
                       "zeros", "limit"]
    assert j["filt"] == {"num": [1.0, 2.5]} and j["extra"] == {"kv": 30.5}
    assert j["zeros"] == [[1.0, 2.0]] and j["limit"] is None and j["const"] == "fixed"
    assert _box().to_json()["extra"] == {}       # an empty group is still written


@given(st.floats(allow_nan=False, allow_infinity=False), st.integers(0, 9),
       st.none() | st.floats(-1e9, 1e9), st.none() | st.text(max_size=6),
       st.floats(0, 1e3) | st.just(math.inf))
def test_round_trip_is_exact(x, n, kv, rule, limit):
    b = _box(pair=(x, n), kv=kv, rule=rule, limit=limit, zeros=(complex(x, 1.0),),
             leaves={"y": Leaf(x, "q")})
    text = json.dumps(b.to_json(), allow_nan=False)
    back = Box.from_json(json.loads(text))
    assert json.dumps(back.to_json(), allow_nan=False) == text
    assert back.pair == (x, n) and back.kv == kv and back.rule == rule and back.limit == limit
    assert back.leaves == {"y": Leaf(x, "q")} and isinstance(back.num, np.ndarray)


def test_missing_and_unknown_keys():
    j = _box().to_json()
    del j["name"]
    j["extra"]["later"] = 1
    j["newer"] = {"k": [1]}
    back = Box.from_json(j)
    assert back.name == "anon"
    out = back.to_json()
    assert out["extra"]["later"] == 1 and out["newer"] == {"k": [1]}
    assert list(out)[-1] == "newer"


@pytest.mark.parametrize("change,match,where", [
    (lambda j: j.pop("box_format"), "missing key 'box_format'", "box_format"),
    (lambda j: j.update(box_format=1), "unsupported box_format 1", "box_format"),
    (lambda j: j["filt"].pop("num"), "missing key 'filt.num'", "filt.num"),
    (lambda j: j["filt"].update(num="12"), "field 'filt.num': must be a list of numbers", "filt.num"),
    (lambda j: j.update(filt=[1]), "field 'filt': must be an object", "filt"),
    (lambda j: j.update(pair=[1.0]), "field 'pair': must be a list of 2 values", "pair"),
    (lambda j: j.update(pair=[1.0, 2.0]), r"field 'pair\[1\]': must be an integer", "pair[1]"),
    (lambda j: j.update(pair=[True, 2]), r"field 'pair\[0\]': must be a number", "pair[0]"),
    (lambda j: j.update(pair=[1.0, -2]), "pair\\[1\\] must be >= 0", "pair"),
    (lambda j: j.update(leaves={"x": {"tag": "t"}}), "missing key 'leaves.x.a'", "leaves.x.a"),
    (lambda j: j.update(leaves={"x": {"a": 1, "tag": 3}}), "field 'leaves.x.tag': must be a string",
     "leaves.x.tag"),
    (lambda j: j["extra"].update(kv="fast"), "field 'extra.kv': must be a number", "extra.kv"),
    (lambda j: j.update(zeros=[[1, 2, 3]]), r"field 'zeros\[0\]': must be a \[re, im\] pair",
     "zeros[0]"),
])
def test_errors_name_the_dotted_field(change, match, where):
    j = _box().to_json()
    change(j)
    with pytest.raises(ProfileError, match=match) as exc:
        Box.from_json(j, path="box.json")
    assert exc.value.field == where and exc.value.path == "box.json"
    assert isinstance(exc.value, DbbkitError)


def test_not_an_object():
    with pytest.raises(ProfileError, match="must be a JSON object"):
        Box.from_json([1, 2])


def test_plain_values():
    assert plain(np.array([1, 2])) == [1.0, 2.0]
    assert plain(np.array([np.nan, 1.0])) == [None, 1.0]
    assert plain(np.float64(np.inf)) is None
    assert plain((1 + 0.5j, np.complex128(2j))) == [[1.0, 0.5], [0.0, 2.0]]
    assert plain({"a": (Leaf(1.0),)}) == {"a": [{"a": 1.0, "tag": "t"}]}
