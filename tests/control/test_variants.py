"""Design variants: designs with given position gains, and the caller-owned design cache."""
from __future__ import annotations

import pytest

from dbbkit.control.design import design
from dbbkit.control.variants import DesignCache, design_with_gains
from dbbkit.errors import DesignError
from dbbkit.ident.profile import MachineProfile, builtin_profile

PROFILE = builtin_profile()


def test_design_with_gains_uses_each_axis_gain():
    base = design(PROFILE)
    kp = {"x": base.axes["x"].kp_rpm_per_mm * 0.8, "y": base.axes["y"].kp_rpm_per_mm * 1.1}
    d = design_with_gains(PROFILE, kp)
    for a in ("x", "y"):
        assert d.axes[a].kp_rpm_per_mm == pytest.approx(kp[a], rel=1e-9)
        # Kv = kp V(1) lead / 60: the loop the ZPETC inverts has that gain
        vm = PROFILE.axes[a].velocity_model
        assert d.axes[a].kv_per_s == pytest.approx(
            kp[a] * vm.dc_gain * PROFILE.lead_mm / 60.0, rel=1e-9)
    kvs = [d.axes[a].kv_per_s for a in ("x", "y")]
    assert d.gains == "recorded"
    assert d.kv_mismatch_percent == pytest.approx(
        100 * (max(kvs) - min(kvs)) / (sum(kvs) / 2))
    assert d.ccc_margins.max_pole_radius < 1.0
    # an axis without a gain: the plain design
    plain = design_with_gains(PROFILE, {"x": kp["x"]})
    assert plain.axes["x"].kp_rpm_per_mm == pytest.approx(base.axes["x"].kp_rpm_per_mm)


def test_design_with_gains_refuses_a_ccc_gain_that_destabilises_the_pair():
    base = design(PROFILE)
    kp = {a: base.axes[a].kp_rpm_per_mm * 3.0 for a in ("x", "y")}
    with pytest.raises(DesignError, match="ccc_gain"):
        design_with_gains(PROFILE, kp, ccc_gain=40.0)


def test_cache_key_is_the_content_of_the_profile_and_the_rounded_gains():
    again = MachineProfile.from_json(PROFILE.to_json())       # another object, same content
    assert DesignCache.key(again) == DesignCache.key(PROFILE)
    data = PROFILE.to_json()
    data["lead_mm"] = PROFILE.lead_mm * 2
    assert DesignCache.key(MachineProfile.from_json(data)) != DesignCache.key(PROFILE)
    assert DesignCache.key(PROFILE, {"x": 12.34561, "y": 7.0}) == \
        DesignCache.key(PROFILE, {"y": 7.00001, "x": 12.34559})    # 4 significant digits
    assert DesignCache.key(PROFILE, {"x": 12.35, "y": 7.0}) != DesignCache.key(PROFILE)
    assert DesignCache.rounded_gains({"y": 7.00001, "x": 12.34561}) == {"x": 12.35, "y": 7.0}


def test_cache_designs_once_per_key_and_is_owned_by_its_caller():
    cache, other = DesignCache(), DesignCache()
    d1 = cache.design(PROFILE)
    assert cache.design(MachineProfile.from_json(PROFILE.to_json())) is d1
    assert len(cache) == 1 and len(other) == 0          # no state shared between caches
    assert other.design(PROFILE) is not d1
    base = design(PROFILE)
    kp = {a: base.axes[a].kp_rpm_per_mm for a in ("x", "y")}
    d2 = cache.design(PROFILE, kp)
    assert len(cache) == 2 and d2 is cache.design(PROFILE, {a: v * (1 + 1e-6)
                                                          for a, v in kp.items()})
    for a in ("x", "y"):     # designed with the rounded gains the key names
        assert d2.axes[a].kp_rpm_per_mm == pytest.approx(float(f"{kp[a]:.4g}"), rel=1e-9)


def test_cache_is_emptied_when_it_exceeds_its_size():
    cache = DesignCache(max_entries=1)
    base = design(PROFILE)
    for f in (1.0, 1.1, 1.2):
        cache.design(PROFILE, {a: base.axes[a].kp_rpm_per_mm * f for a in ("x", "y")})
    assert 1 <= len(cache) <= 2
