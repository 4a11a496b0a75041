"""TestKey and pair_directions: one pairing rule for analyze, the report, batch and the CLI."""
import pytest

from dbbkit.log.model import Metadata
from dbbkit.log.testkey import PLANE_AXES, TestKey, pair_directions

BASE = {"machine": "m", "test": "circle", "controller": "P", "radius_mm": 50.0,
        "feed_mm_min": 1000.0, "center_x_mm": 0.0, "center_y_mm": 0.0}


def md(**kw):
    return Metadata.from_mapping({**BASE, **kw})


def test_plane_defaults_to_xy_in_the_key():
    assert TestKey.from_metadata(md(plane="xy")) == TestKey.from_metadata(md())
    assert TestKey.from_metadata(md(plane="yz")) != TestKey.from_metadata(md())
    assert TestKey.from_metadata(dict(BASE)).plane == "xy"  # a plain mapping works too
    assert PLANE_AXES["zx"] == ("z", "x")


def test_xy_and_no_plane_pair_everywhere():
    from dbbkit.batch.run import find_pairs
    a, b = md(direction="ccw", plane="xy"), md(direction="cw")
    assert pair_directions([a, b]).groups == [[0, 1]]
    recs = [{"id": f"d/{n}", "kind": "log", "error": None, "analysis": None,
             "metadata": [m.to_mapping()]} for n, m in (("a", a), ("b", b))]
    assert find_pairs(recs) == ([("d/a", "d/b")], [])


@pytest.mark.parametrize("change", [{"feed_mm_min": 2000.0}, {"radius_mm": 25.0},
                                    {"controller": "P+VFF"}, {"machine": "other"},
                                    {"feedback": "ballbar"}, {"center_x_mm": 1.0}])
def test_a_different_test_does_not_pair(change):
    p = pair_directions([md(direction="ccw"), md(direction="cw", **change)])
    assert p.groups == [[0], [1]] and p.warnings == []


def test_order_scopes_and_singles():
    mds = [md(direction="cw"), md(test="line"), md(direction="ccw"), md(direction="ccw", feed_mm_min=5.0)]
    assert pair_directions(mds).groups == [[0, 2], [1], [3]]
    assert pair_directions(mds[::2], scopes=["a", "b"]).groups == [[0], [1]]


def test_ambiguous_sets_stay_single_with_a_warning():
    p = pair_directions([md(direction="ccw"), md(direction="ccw"), md(direction="cw")],
                        names=["a", "b", "c"])
    assert p.groups == [[0], [1], [2]]
    assert p.warnings == ["not paired (ambiguous: 2 ccw and 1 cw logs of one circle): a, b, c"]


def test_explicit_pair_of_two_named_logs_pairs_despite_a_mismatch():
    two = [md(direction="ccw"), md(direction="cw", radius_mm=25.0)]
    assert pair_directions(two).groups == [[0], [1]]
    assert pair_directions(two, explicit=True).groups == [[0, 1]]
