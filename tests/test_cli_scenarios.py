"""`granbreak scenarios`, `granbreak run --vtk` and `granbreak animate` through the CLI."""
import csv
import tomllib

import imageio.v2 as imageio
import pytest

from granbreak import cli
from granbreak.dem import scenario
from granbreak.dem.outputs.vtk import read_pvd
from tiny_run import TINY_TOML


def test_scenarios_lists_names_with_descriptions(capsys):
    assert cli.main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(scenario.packaged_names())
    for name, line in zip(scenario.packaged_names(), lines):
        assert line.split()[0] == name
        assert scenario.load(name).description in line


def test_scenarios_name_prints_its_toml(capsys):
    assert cli.main(["scenarios", "oedometer_small"]) == 0
    text = capsys.readouterr().out
    assert tomllib.loads(text)["packing"]["n_grains"] == scenario.load("oedometer_small").packing.n_grains
    assert cli.main(["scenarios", "no_such"]) == 2
    assert "no_such" in capsys.readouterr().err


def test_shipped_scenarios_write_no_vtk_by_default():
    for name in ("oedometer", "oedometer_small"):
        assert scenario.load(name).output.vtk is False
        assert scenario.load(name).output.movie is False


def test_run_vtk_then_animate(tmp_path, capsys, no_figures):
    toml = tmp_path / "tiny.toml"
    toml.write_text(TINY_TOML)
    out = tmp_path / "run"
    assert cli.main(["run", str(toml), "--out", str(out), "--vtk", "--quiet"]) == 0
    ncl = list(csv.DictReader(open(out / "ncl.csv")))
    times = [t for t, _ in read_pvd(out / "grains.pvd")]
    assert times == pytest.approx([float(r["sigma_v"]) for r in ncl], rel=1e-12)   # time = σ_v
    assert cli.main(["animate", str(out), "--gif", "--color", "strength"]) == 0
    assert len(imageio.mimread(out / "compression.gif")) == len(ncl)
    assert cli.main(["animate", str(tmp_path)]) == 2                 # no VTK files there
    assert "--vtk" in capsys.readouterr().err


def test_sweep_bad_key_is_one_line_before_any_run(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('scenario = "oedometer_small"\n[vary]\n"material.bee" = [0.3, 0.5]\n')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'material.bee' is unknown" in err
    assert not (tmp_path / "out").exists()
