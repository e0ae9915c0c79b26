"""Names that moved keep a deprecated alias for one release: each warns (DeprecationWarning naming the
new place) and is the object now at that place."""
import importlib

import pytest

import granbreak as gb
from granbreak import geometry, records


@pytest.mark.parametrize("module, name, new, where", [
    ("granbreak", "disc", lambda: gb.lab.disc, r"granbreak\.lab\.disc"),
    ("granbreak.replacement", "equivalent_diameter", lambda: geometry.area_diameter, r"granbreak\.geometry\.area_diameter"),
    ("granbreak.replacement", "area_diameter", lambda: geometry.area_diameter, r"granbreak\.geometry\.area_diameter"),
    ("granbreak.replacement", "polygon_area", lambda: geometry.signed_area, r"granbreak\.geometry\.signed_area"),
    ("granbreak.replacement", "strength", lambda: records.strength, r"granbreak\.Material\.strength"),
])
def test_moved_name_warns_and_is_the_new_object(module, name, new, where):
    mod = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=where):
        obj = getattr(mod, name)
    assert obj is new()


def test_old_calls_still_compute():
    """What last month's scripts did: gb.disc.configuration, replacement.equivalent_diameter(area)."""
    import math
    from granbreak import replacement
    with pytest.warns(DeprecationWarning):
        assert len(gb.disc.configuration("2")) == 2
    with pytest.warns(DeprecationWarning):
        assert replacement.equivalent_diameter(math.pi) == pytest.approx(2.0, rel=1e-15)
    with pytest.warns(DeprecationWarning):
        assert replacement.strength([1e-3], 1e7, b=1.0, d_ref=2e-3)[0] == pytest.approx(2e7)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        gb.nothing
