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


@pytest.mark.parametrize("module, name, new", [
    ("granbreak.dem.run", "summary", "granbreak.dem.outputs.summary"),
    ("granbreak.dem.run", "fractal_fit_of", "granbreak.dem.outputs.summary"),
    ("granbreak.dem.run", "write_result", "granbreak.dem.outputs.recorder"),
    ("granbreak.dem.run", "write_tables", "granbreak.dem.outputs.tables"),
    ("granbreak.dem.run", "NCL_COLUMNS", "granbreak.dem.outputs.tables"),
    ("granbreak.dem.run", "write_info", "granbreak.dem.outputs.info"),
    ("granbreak.dem.run", "STATUSES", "granbreak.dem.outputs.info"),
    ("granbreak.dem.run", "write_figures", "granbreak.dem.outputs.figures"),
    ("granbreak.dem.run", "OUTPUT_NAMES", "granbreak.dem.outputs.rundir"),
    ("granbreak.dem.run", "check_out", "granbreak.dem.outputs.rundir"),
    ("granbreak.dem.analysis", "plot_ncl", "granbreak.dem.outputs.figures"),
    ("granbreak.dem.analysis", "plot_packing", "granbreak.dem.outputs.figures"),
])
def test_moved_dem_name_warns_and_is_the_new_object(module, name, new):
    mod = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=re.escape(f"{new}.{name}")):
        obj = getattr(mod, name)
    assert obj is getattr(importlib.import_module(new), name)


def test_granbreak_dem_names_stay_without_a_warning():
    """What granbreak.dem hands on stays there, silent: the package's names and `scenario`."""
    import warnings
    import granbreak.dem as dem
    from granbreak.dem.outputs import recorder, summary
    from granbreak.dem.protocol import oedometer, results, scenario
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert dem.scenario is scenario and dem.Oedometer is oedometer.Oedometer
        assert dem.make_material is oedometer.make_material and dem.RunResult is results.RunResult
        assert dem.StageRecord is results.StageRecord and dem.summary is summary.summary
        assert dem.write_result is recorder.write_result
        assert dem.run_scenario is importlib.import_module("granbreak.dem.run").run_scenario


def test_run_summary_read_as_the_old_dict_warns_and_gives_the_old_values():
    """summary["final_void_ratio"] (the summary was a dict of string keys) still reads, warning;
    "rows" gives the rows as the dicts ncl.csv's columns name."""
    import numpy as np
    from granbreak.dem import summary, scenario
    from granbreak.dem.outputs.tables import NCL_COLUMNS
    from granbreak.dem.protocol.results import RunResult, StageRecord
    d = np.linspace(1e-3, 2e-3, 20)
    stages = [StageRecord(stage=k, sigma_v=1e6 * (k + 1), void_ratio=0.4 - 0.01 * k, n_grains=20, n_events=0,
                          d=d, area=d ** 2, steps=10) for k in range(3)]
    sm = summary(RunResult(stages=stages), scenario.load("oedometer_small"))
    with pytest.warns(DeprecationWarning, match=r"RunSummary\['final_void_ratio'\].*summary\.final_void_ratio"):
        assert sm["final_void_ratio"] == sm.final_void_ratio == stages[-1].void_ratio
    with pytest.warns(DeprecationWarning):
        rows = sm["rows"]
    assert [list(r) for r in rows] == [list(NCL_COLUMNS)] * 3 and rows[2]["void_ratio"] == stages[2].void_ratio
    with pytest.warns(DeprecationWarning):
        assert sm["fits"] == list(sm.fits) and sm["yield_stage"] == 3 == len(stages)
    with pytest.raises(KeyError):
        sm["nothing"]
