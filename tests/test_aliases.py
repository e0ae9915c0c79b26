"""Names that moved keep a deprecated alias for one release: each warns (DeprecationWarning naming the
new place) and is the object now at that place."""
import importlib
import re
import sys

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


# --- granbreak.dem in three rooms: the old module paths -------------------------------------------
MOVED_MODULES = [
    ("oedometer", "protocol", "Oedometer"), ("crushing", "protocol", "Crusher"),
    ("faults", "protocol", "DEMFault"), ("packing", "protocol", "random_grain"),
    ("results", "protocol", "RunResult"), ("scenario", "protocol", "load"),
    ("checkpoint", "protocol", "capture"), ("vtk", "outputs", "VtkWriter"),
    ("animate", "outputs", "animate"),
]


@pytest.mark.parametrize("old, room, name", MOVED_MODULES)
def test_moved_dem_module_warns_and_hands_on_the_new_object(old, room, name, monkeypatch):
    """granbreak.dem.<old>.<name> warns, naming granbreak.dem.<room>.<old>, and is its object."""
    import granbreak.dem
    monkeypatch.setattr(granbreak.dem, old, getattr(granbreak.dem, old, None), raising=False)
    monkeypatch.delitem(sys.modules, f"granbreak.dem.{old}", raising=False)
    mod = importlib.import_module(f"granbreak.dem.{old}")
    new = importlib.import_module(f"granbreak.dem.{room}.{old}")
    assert mod is not new
    with pytest.warns(DeprecationWarning, match=rf"granbreak\.dem\.{room}\.{old}\.{name}"):
        obj = getattr(mod, name)
    assert obj is getattr(new, name) and name in dir(mod)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        mod.nothing


def test_granbreak_dem_names_stay_without_a_warning():
    """What granbreak.dem hands on stays there, silent: the package's names and `scenario`."""
    import warnings
    import granbreak.dem as dem
    from granbreak.dem.protocol import oedometer, results, scenario
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert dem.scenario is scenario and dem.Oedometer is oedometer.Oedometer
        assert dem.make_material is oedometer.make_material and dem.RunResult is results.RunResult
        assert dem.StageRecord is results.StageRecord
        assert dem.run_scenario is importlib.import_module("granbreak.dem.run").run_scenario
