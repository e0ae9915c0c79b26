"""A DEM run small enough for output tests (12 grains, 3 stages, ~4 s), shared by the test
modules of the outputs (VTK, movie, CLI) so that it runs once per test session."""
from __future__ import annotations

import functools
import tempfile
from pathlib import Path

from granbreak.dem import scenario

# oedometer_small, cut down: a dozen grains, short ramps and relaxations, one break cycle
TINY = {"packing": {"n_grains": 12, "deposit_steps": 600},
        "loading": {"n_stages": 3, "sigma_min": 3.0e5, "ramp_steps": 100},
        "relax": {"max_steps": 400, "min_steps": 50},
        "breakage": {"control": False, "max_cycles": 1},
        "output": {"progress": False, "snapshots": 0}}

TINY_TOML = """\
name = "tiny"
description = "12 grains, 3 stages: output tests"
[packing]
n_grains = 12
deposit_steps = 600
[loading]
n_stages = 3
sigma_min = 3.0e5
ramp_steps = 100
[relax]
max_steps = 400
min_steps = 50
[material]
eps = 2.0e7
b = 0.5
weibull_m = 5.0
[model]
elements = 32
grid = 16
workers = 1
[breakage]
control = false
max_cycles = 1
[output]
snapshots = 0
progress = false
"""


def skip_figures(*args, **kwargs):
    """Stand-in for granbreak.dem.outputs.figures.write_figures: the ncl/psd/packing PNGs take most of a small
    run's time (3.5 of 7.4 s of this tiny run); tests that read only CSVs, run.json or VTK skip
    them (the `no_figures` fixture). test_dem's output contract and test_analysis check figures."""


# the one tiny run with every output on, shared by test_vtk, test_animate and test_sweep
ALL_OUTPUTS = dict(vtk=True, vtk_every=150, movie=True)


def tiny_scenario(**output):
    """oedometer_small cut down to TINY, with extra [output] keys."""
    sc = scenario.load("oedometer_small")
    tables = {k: dict(v) for k, v in TINY.items()}
    tables["output"].update(output)
    return sc.replace(**tables)


@functools.cache
def tiny_run(**output) -> Path:
    """Run the tiny scenario once per session (per set of [output] keys); its output folder. No
    figures: its readers take the CSVs, VTK files and movie (test_dem checks a run's figures)."""
    import pytest
    from granbreak.dem import run_scenario
    from granbreak.dem.outputs import figures
    out = Path(tempfile.mkdtemp(prefix="granbreak-tiny-"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "write_figures", skip_figures)
        run_scenario(tiny_scenario(**output), out)
    return out
