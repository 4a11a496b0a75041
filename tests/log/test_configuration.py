"""Controller configurations: parsing every form users and file names use, names, order."""
from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbbkit.errors import ConfigurationError, DbbkitError, SimulationError
from dbbkit.log.configuration import (BLOCKS, CONFIGURATIONS, FULL, Configuration,
                                      canonical_controller, controller_rank,
                                      order_controllers)
from dbbkit.log.model import Metadata
from dbbkit.log.testkey import TestKey


@pytest.mark.parametrize("text", ["P+ZPETC+DDOB+CCC+NC", "p+zpetc+ddob+ccc+nc",
                                  " P + ZPETC + DDOB + CCC + NC ", "NC+CCC+DDOB+ZPETC+P",
                                  "P-ZPETC-DDOB-CCC-NC", "p-Zpetc+ddob-CCC+nc"])
def test_every_spelling_is_one_configuration(text):
    c = Configuration.parse(text)
    assert c == FULL and hash(c) == hash(FULL)
    assert c.name == "P+ZPETC+DDOB+CCC+NC" and c.slug == "P-ZPETC-DDOB-CCC-NC"
    assert str(c) == c.name and c.blocks == frozenset({"P", "ZPETC", "DDOB", "CCC", "NC"})
    assert Configuration.parse(c) is c


def test_the_six_of_design_md():
    assert [c.name for c in CONFIGURATIONS] == ["P", "P+ZPETC", "P+ZPETC+DDOB",
                                                "P+ZPETC+DDOB+CCC", "P+ZPETC+DDOB+CCC+NC",
                                                "P+VFF"]
    assert Configuration.parse("vff+p").name == "P+VFF"          # canonical block order
    assert Configuration.parse("P+ZPETC+CCC").name == "P+ZPETC+CCC"  # any combination


@pytest.mark.parametrize("text, match", [
    ("P+FOO", r"unknown controller 'P\+FOO': block 'FOO' is not one of P, VFF"),
    ("ZPETC+DDOB", "no P block"),
    ("P+ZPETC+P", "block 'P' is repeated"),
    ("P++ZPETC", "an empty block"),
    ("", "controller must be a configuration"),
    ("   ", "controller must be a configuration"),
    ("P+" + "X" * 500, r"\(502 characters\)"),                   # a short excerpt only
])
def test_bad_names_raise_naming_the_block(text, match):
    with pytest.raises(ConfigurationError, match=match) as err:
        Configuration.parse(text)
    assert isinstance(err.value, SimulationError) and isinstance(err.value, ValueError)
    assert err.value.field == "controller" and len(str(err.value)) < 340
    assert Configuration.parse_or_none(text) is None


def test_the_type_refuses_bad_blocks_too():
    with pytest.raises(ConfigurationError, match="unknown controller block 'FOO'"):
        Configuration(frozenset({"P", "FOO"}))
    with pytest.raises(ConfigurationError, match="has no P"):
        Configuration(frozenset({"ZPETC"}))
    with pytest.raises(ConfigurationError):
        Configuration.parse(None)  # type: ignore[arg-type]
    assert Configuration.parse_or_none(None) is None


def test_table_order():
    shuffled = [CONFIGURATIONS[i] for i in (5, 2, 0, 4, 1, 3)]
    assert sorted(shuffled) == list(CONFIGURATIONS)
    other = Configuration.parse("P+ZPETC+CCC")
    assert sorted([other, FULL, CONFIGURATIONS[0]]) == [CONFIGURATIONS[0], FULL, other]
    assert order_controllers(["recorded", "P+VFF", "P+ZPETC+CCC", "P", FULL, "P+VFF",
                              "Fanuc 31i"]) == ["P", "P+ZPETC+DDOB+CCC+NC", "P+VFF",
                                                "Fanuc 31i", "P+ZPETC+CCC", "recorded"]
    assert [controller_rank(c.name) for c in CONFIGURATIONS] == list(range(6))
    assert controller_rank(FULL) == 4 and controller_rank("p+vff") == 6   # not canonical
    assert controller_rank("P+ZPETC+CCC") == controller_rank("Fanuc 31i") == 6


def test_canonical_controller_and_the_test_key():
    assert canonical_controller("p-vff") == "P+VFF"
    assert canonical_controller(" Fanuc 31i ") == "Fanuc 31i"
    assert canonical_controller(None) is None
    a = TestKey.from_metadata(Metadata(test="circle", radius_mm=50.0, controller="p+vff"))
    b = TestKey.from_metadata(Metadata(test="circle", radius_mm=50.0, controller="P+VFF"))
    assert a == b and a.controller == "P+VFF"


@given(st.sets(st.sampled_from(BLOCKS[1:])), st.randoms(use_true_random=False),
       st.sampled_from(["+", "-", " + "]), st.booleans())
def test_any_spelling_of_any_configuration_round_trips(blocks, rnd, sep, lower):
    parts = ["P", *blocks]
    rnd.shuffle(parts)
    text = sep.join(p.lower() if lower else p for p in parts)
    c = Configuration.parse(text)
    assert c.blocks == frozenset(parts)
    assert Configuration.parse(c.name) == c == Configuration.parse(c.slug)
    assert c.name.split("+") == [b for b in BLOCKS if b in c.blocks]


@given(st.text(max_size=30))
def test_arbitrary_text_parses_or_raises_a_dbbkit_error(text):
    try:
        c = Configuration.parse(text)
    except DbbkitError:
        return
    assert "P" in c.blocks and c.blocks <= set(BLOCKS)
