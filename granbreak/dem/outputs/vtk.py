"""ParaView output of an oedometer run: grains as polygons, the contact-force network as lines.

Files are VTK XML unstructured grids (.vtu) written with meshio, which is maintained, reads the
files back for the tests and the movie, and needs no VTK install; meshio does not write VTK
field data, so the stage, σ_v, step, void ratio and box size are added as a `<FieldData>` block
(ascii) that ParaView and meshio both read. Two ParaView time series index the files:

    DIR/grains.pvd     → DIR/vtk/grains_NNNN.vtu    one polygon cell per grain
    DIR/contacts.pvd   → DIR/vtk/contacts_NNNN.vtu  one line cell per touching contact

Grain cells are the exact grain polygons (`Grain.vertices` in the world frame, not the simplified
collision shapes), in metres, with cell data `grain` (gid), `parent` (-1: initial grain),
`generation`, `d` [m], `strength` (ε [Pa]; inf: unbreakable), `load_factor` (at the grain's last
breakage check; inf: never checked), `velocity` [m/s, 3 components, z = 0]. Contact lines join
two grain centroids, or a grain centroid and its contact point on a wall, the floor or the piston,
with cell data `force` and `normal_force` [N for the grain thickness] of the last DEM step and
`kind` (0 grain–grain, 1 wall or floor, 2 piston).

The pvd time is σ_v [Pa] when only stage ends are written, the DEM step count when `vtk_every`
also writes files during the stages (σ_v is then not increasing from file to file).
"""
from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np

from granbreak.dem import analysis
from granbreak.dem.engine import read_arbiters
from granbreak.geometry import rotation

KIND_GRAIN, KIND_WALL, KIND_PISTON = 0, 1, 2


def _xyz(points) -> np.ndarray:
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([points, np.zeros(len(points))])


def grain_cells(oed):
    """Grain polygons and cell data of an Oedometer's world, in SI units.

    Returns (points (n,3) [m], cells: list of (\"polygon\", (k, m) int) blocks grouped by vertex
    count, cell_data: name -> list of per-block arrays, solid area [m²])."""
    w, ell = oed.world, oed.units.length
    vel_scale = math.sqrt(oed.units.stress / oed.sc.packing.density)    # internal speed → m/s
    by_size: dict[int, list] = {}
    for g in w.grains.values():
        by_size.setdefault(len(g.vertices), []).append(g)
    points, cells, at = [], [], 0
    data = {k: [] for k in ("grain", "parent", "generation", "d", "strength", "load_factor",
                            "velocity")}
    area = []
    for size in sorted(by_size):
        gs = by_size[size]
        conn = np.arange(at, at + size * len(gs)).reshape(len(gs), size)
        at += size * len(gs)
        for g in gs:
            b = g.body
            points.append((g.vertices @ rotation(b.angle).T + np.array(b.position)) * ell)
            area.append(g.area * ell * ell)
        cells.append(("polygon", conn))
        data["grain"].append(np.array([g.gid for g in gs], dtype=np.int64))
        data["parent"].append(np.array([g.parent for g in gs], dtype=np.int64))
        data["generation"].append(np.array([g.generation for g in gs], dtype=np.int64))
        data["d"].append(np.array([g.d for g in gs]) * ell)
        data["strength"].append(np.array([g.eps for g in gs], dtype=float))
        data["load_factor"].append(np.array([math.inf if g.last_lf is None else g.last_lf
                                             for g in gs], dtype=float))
        data["velocity"].append(_xyz([tuple(g.body.velocity) for g in gs]) * vel_scale)
    pts = _xyz(np.concatenate(points)) if points else np.zeros((0, 3))
    return pts, cells, data, math.fsum(area)


def contact_lines(oed):
    """Contact-force network of the world's last step, in SI units.

    Returns (points (2n,3) [m], lines (n,2) int, cell_data: name -> (n,) array)."""
    w, ell = oed.world, oed.units.length
    arb = read_arbiters(w.space)                        # one pymunk.batch read (the engine's)
    centre = {g.body.id: np.array(g.body.position) for g in w.grains.values()}
    piston = w.piston.id if w.piston is not None else None
    ends, force, normal, kind = [], [], [], []
    for (a, b), impulse, n_vec, seg_a, seg_b in zip(arb.ids, arb.impulse, arb.normal, arb.point_a, arb.point_b):
        a, b = int(a), int(b)
        if a not in centre and b not in centre:
            continue                                    # piston on a wall: not a contact
        imp = impulse / w.dt
        mag = float(np.hypot(*imp))
        if mag == 0.0:
            continue
        pa, pb_ = seg_a.mean(axis=0), seg_b.mean(axis=0)   # the middle of the span (a line end only)
        if a in centre and b in centre:
            ends.append((centre[a], centre[b]))
            kind.append(KIND_GRAIN)
        else:
            grain_end, other = (centre[a], pb_) if a in centre else (centre[b], pa)
            ends.append((grain_end, other))
            kind.append(KIND_PISTON if piston in (a, b) else KIND_WALL)
        force.append(oed.units.force(mag))
        normal.append(oed.units.force(abs(float(np.dot(imp, n_vec)))))
    n = len(ends)
    pts = _xyz(np.array(ends).reshape(-1, 2) * ell) if n else np.zeros((0, 3))
    lines = np.arange(2 * n, dtype=np.int64).reshape(n, 2)
    return pts, lines, dict(force=np.array(force, dtype=float),
                            normal_force=np.array(normal, dtype=float),
                            kind=np.array(kind, dtype=np.int64))


def _field_block(fields: dict) -> str:
    rows = []
    for name, value in fields.items():
        typ = "Int64" if isinstance(value, (int, np.integer)) else "Float64"
        rows.append(f'<DataArray type="{typ}" Name="{name}" NumberOfTuples="1" '
                    f'format="ascii">{value!r}</DataArray>')
    return "<FieldData>\n" + "\n".join(rows) + "\n</FieldData>\n"


def write_vtu(path: Path, points, cells, cell_data, fields: dict):
    """One .vtu file (zlib-compressed; ascii when it has no cells, which meshio cannot read back
    compressed) with `fields` (name -> scalar) as VTK field data."""
    mesh = meshio.Mesh(points, cells, cell_data=cell_data)
    empty = sum(len(c[1]) for c in cells) == 0
    meshio.write(path, mesh, file_format="vtu", binary=not empty)
    text = Path(path).read_text()
    text = re.sub(r"(<UnstructuredGrid>\n?)", lambda m: m.group(1) + _field_block(fields), text,
                  count=1)
    Path(path).write_text(text)


def write_pvd(path: Path, entries):
    """A ParaView time series: entries of (time, file relative to the pvd's folder)."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, f in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=str(f))
    ET.indent(root)
    tmp = Path(path).with_suffix(".pvd.tmp")
    tmp.write_text('<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n")
    tmp.replace(path)


def read_pvd(path: Path) -> list[tuple[float, Path]]:
    """(time, absolute file path) of each data set of a .pvd file, in file order."""
    path = Path(path)
    root = ET.parse(path).getroot()
    return [(float(ds.get("timestep")), path.parent / ds.get("file"))
            for ds in root.iter("DataSet")]


class VtkWriter:
    """Writes the grain and contact files of an Oedometer at each stage end (`stage_end`, an
    Oedometer stage hook) and, with every > 0, from a World step hook at the first step past
    each multiple of `every` steps. The .pvd files are rewritten after each file, so a run that
    stops early leaves a readable series."""

    def __init__(self, out: str | Path, every: int = 0):
        if isinstance(every, bool) or not isinstance(every, int) or every < 0:
            raise ValueError(f"every must be an integer >= 0 (0: stage ends only), got {every!r}.")
        self.out = Path(out)
        self.every = every
        self.entries: list[tuple[float, str, str]] = []
        self.stage = 0                       # stages finished so far
        self._next = every
        self._oed = None

    def attach(self, oed):
        """Register on an Oedometer (and its World once built): called by run_scenario."""
        self._oed = oed
        oed.build_hooks.append(self._continue)
        oed.stage_hooks.append(self.stage_end)
        if self.every > 0:
            oed.build_hooks.append(lambda o: o.world.step_hooks.append(self.step))
        return self

    def _continue(self, oed):
        """A resumed run (its world has stepped already) keeps the series of its completed stages:
        the files up to the checkpoint's step (or stress), whose numbering it continues."""
        pvd = self.out / "grains.pvd"
        if oed.world.steps == 0 or not pvd.exists() or not oed.result.stages:
            return
        limit = oed.world.steps if self.every > 0 else oed.result.stages[-1].sigma_v * (1 + 1e-12)
        grains, contacts = read_pvd(pvd), read_pvd(self.out / "contacts.pvd")
        self.entries = [(t, str(g.relative_to(self.out)), str(c.relative_to(self.out)))
                        for (t, g), (_, c) in zip(grains, contacts) if t <= limit]
        self.stage = len(oed.result.stages)
        self._next = (oed.world.steps // self.every + 1) * self.every if self.every > 0 else 0

    def step(self, world):
        if world.steps >= self._next and self._oed is not None:
            self._next = (world.steps // self.every + 1) * self.every
            sigma = -world.piston_force / world.width * self._oed.units.stress
            self.write(self._oed, self.stage, sigma, final=False)

    def stage_end(self, oed, record):
        self.write(oed, record.stage, record.sigma_v, final=True, void_ratio=record.void_ratio)
        self.stage = record.stage + 1

    def write(self, oed, stage: int, sigma_v: float, final: bool, void_ratio: float | None = None):
        """One grain and one contact file; a stage end at the step of the last file written (a
        relaxation that stopped on a multiple of `every`) replaces that file instead of adding a
        second one with the same time."""
        w = oed.world
        t = float(sigma_v) if self.every == 0 else float(w.steps)
        if self.entries and self.entries[-1][0] == t:
            self.entries.pop()
        k = len(self.entries)
        folder = self.out / "vtk"
        folder.mkdir(parents=True, exist_ok=True)
        pts, cells, data, solid = grain_cells(oed)
        box = w.width * w.piston_y * oed.units.length ** 2
        e = analysis.void_ratio(box, solid) if void_ratio is None else void_ratio
        fields = dict(stage=int(stage), stage_end=int(final), step=int(w.steps),
                      sigma_v=float(sigma_v), void_ratio=float(e), solid_area=float(solid),
                      box_width=float(w.width * oed.units.length),
                      box_height=float(w.piston_y * oed.units.length),
                      thickness=float(oed.units.thickness))
        g_name, c_name = f"vtk/grains_{k:04d}.vtu", f"vtk/contacts_{k:04d}.vtu"
        write_vtu(self.out / g_name, pts, cells, data, fields)
        cp, lines, cdata = contact_lines(oed)
        write_vtu(self.out / c_name, cp, [("line", lines)], {n: [v] for n, v in cdata.items()},
                  fields)
        self.entries.append((t, g_name, c_name))
        write_pvd(self.out / "grains.pvd", [(t, g) for t, g, _ in self.entries])
        write_pvd(self.out / "contacts.pvd", [(t, c) for t, _, c in self.entries])
