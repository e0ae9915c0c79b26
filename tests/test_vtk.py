"""ParaView files of a DEM run, read back with meshio: grain polygons against ncl.csv and the
solid area, the contact network against the piston's force balance."""
import csv
import math
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from granbreak.dem.outputs.vtk import VtkWriter, read_pvd, write_pvd
from tiny_run import ALL_OUTPUTS, tiny_run


def polygon_area(xy: np.ndarray) -> np.ndarray:
    """Shoelace areas of a block of polygons (m, k, 2)."""
    x, y = xy[..., 0], xy[..., 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)


@pytest.fixture(scope="module")
def run_dir():
    return tiny_run(**ALL_OUTPUTS)


def _fields(mesh):
    return {k: float(np.ravel(v)[0]) for k, v in mesh.field_data.items()}


def test_stage_files_match_ncl_and_solid_area(run_dir):
    ncl = list(csv.DictReader(open(run_dir / "ncl.csv")))
    series = read_pvd(run_dir / "grains.pvd")
    ends = []
    for _, path in series:
        mesh = meshio.read(path)
        if _fields(mesh)["stage_end"] == 1:
            ends.append(mesh)
    assert len(ends) == len(ncl) == 3
    for mesh, row in zip(ends, ncl):
        f = _fields(mesh)
        assert all(b.type == "polygon" for b in mesh.cells)
        n = sum(len(b.data) for b in mesh.cells)
        assert n == int(row["n_grains"])
        area = math.fsum(polygon_area(mesh.points[b.data][..., :2]).sum() for b in mesh.cells)
        box = f["box_width"] * f["box_height"]
        solid = box / (1 + float(row["void_ratio"]))       # e = (A_box - A_s) / A_s
        assert abs(area - solid) <= 1e-9 * solid
        assert abs(area - f["solid_area"]) <= 1e-9 * solid
        assert f["sigma_v"] == pytest.approx(float(row["sigma_v"]), rel=1e-12)
        grains = np.concatenate(mesh.cell_data["grain"])
        assert len(np.unique(grains)) == n
        d = np.concatenate(mesh.cell_data["d"])
        assert np.all((d > 1e-4) & (d < 3e-3))              # metres, not units of d_large
        vel = np.concatenate(mesh.cell_data["velocity"])
        assert vel.shape == (n, 3) and np.all(vel[:, 2] == 0)


def test_broken_grains_carry_parent_and_generation(run_dir):
    last = meshio.read(read_pvd(run_dir / "grains.pvd")[-1][1])
    gen = np.concatenate(last.cell_data["generation"])
    parent = np.concatenate(last.cell_data["parent"])
    events = list(csv.DictReader(open(run_dir / "events.csv")))
    assert np.all((gen == 0) == (parent == -1))
    assert set(parent[gen > 0]) <= {int(e["parent"]) for e in events}
    lf = np.concatenate(last.cell_data["load_factor"])
    strength = np.concatenate(last.cell_data["strength"])
    assert np.all(lf > 0) and np.all(strength > 0)


def test_piston_contacts_carry_the_applied_stress(run_dir):
    """Sum of the piston's normal contact forces = σ_v · width · thickness (quasi-static)."""
    for (_, g), (_, c) in zip(read_pvd(run_dir / "grains.pvd"), read_pvd(run_dir / "contacts.pvd")):
        net = meshio.read(c)
        f = _fields(net)
        if f["stage_end"] != 1:
            continue
        kind = net.cell_data["kind"][0]
        fn, force = net.cell_data["normal_force"][0], net.cell_data["force"][0]
        assert np.all(fn <= force * (1 + 1e-12)) and np.all(force > 0)
        load = f["sigma_v"] * f["box_width"] * f["thickness"]
        assert fn[kind == 2].sum() == pytest.approx(load, rel=1e-3)
        assert net.cells[0].type == "line" and len(net.cells[0].data) == len(force)


def test_series_in_step_order_with_intermediate_files(run_dir):
    series = read_pvd(run_dir / "grains.pvd")
    times = [t for t, _ in series]
    assert times == sorted(times) and len(set(times)) == len(times)
    steps = [_fields(meshio.read(p))["step"] for _, p in series]
    assert times == steps                         # vtk_every > 0: time is the DEM step
    assert len(series) > 3                        # files between the stage ends too
    assert [t for t, _ in read_pvd(run_dir / "contacts.pvd")] == times


def test_pvd_round_trip_and_bad_every(tmp_path):
    write_pvd(tmp_path / "a.pvd", [(1e5, "vtk/a.vtu"), (1e6, "vtk/b.vtu")])
    assert ET.parse(tmp_path / "a.pvd").getroot().get("type") == "Collection"
    assert read_pvd(tmp_path / "a.pvd") == [(1e5, tmp_path / "vtk/a.vtu"),
                                           (1e6, tmp_path / "vtk/b.vtu")]
    with pytest.raises(ValueError, match="every"):
        VtkWriter(tmp_path, every=-1)
