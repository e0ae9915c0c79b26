"""DEM at scale: granbreak's step against bare pymunk, and the wall time of a run against its size.

    python benchmarks/dem_scale.py [--grains 20000] [--steps 60] [--rounds 3] [--json FILE] [--tiny]

**overhead** — a packing as it is late in a crushing run, built without crushing: a Voronoi
tessellation of the box (cells of varied size, slightly swollen so neighbours press on each other)
whose cells are cut, generation after generation, by ridge-like polylines with a few kinks (so most
fragments are non-convex, as the model's fragments are) down to d_large/20, no piece below the
model's chip rule (3 % of its parent: a smaller one lay inside its sibling's convex cover, and the
run's fault detection stopped the first relaxation when pymunk pushed it out through a wall). The
packing goes
into granbreak's Oedometer (its World, its collision shapes, its relaxation loop with the balance
check every `check_every` steps: everything granbreak does per step) and, grain for grain, into a
bare pymunk space with one convex shape per grain (the fragment's convex hull: same sizes, same
places, same masses, same solver settings and box). Both are stepped in interleaved rounds; the
ratio of the median step times is the target row.

**exponent** — the same crushing scenario (oedometer_small's grains and material, 4 stages, no
control) at three packing sizes, run end to end; the slope of log(run time) against log(final
grain count), run time as CPU time of this process (wall time is printed beside it).

Ratios are measured side by side in one run (see benchmarks/README.md, "How it measures").
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pymunk
import shapely
from shapely.geometry import LineString, Polygon
from shapely.ops import split

from granbreak.dem import scenario
from granbreak.dem import Oedometer, run_scenario
from granbreak.dem.protocol.packing import Packing
from granbreak.geometry import area_diameter
from granbreak.replacement import polygon_mass_properties

_KEEP = []                  # worlds kept to the end: see main's note on exiting
TARGET_OVERHEAD = 1.5       # granbreak step / bare pymunk step at 20 000 grains (≤)
TARGET_EXPONENT = 1.2       # d log(wall) / d log(final grains) (≤)
D_MIN = 1 / 20              # smallest fragment / largest grain
MIN_FRAGMENT = 0.03        # the model's chip rule (Material.min_fragment): no piece below this share of its parent
KINKS, TURN = 3, 60.0       # a cut line's corners and their turn [degrees, standard deviation]


# --- a late-crushing packing, built geometrically ------------------------------------------------
def _ridge_cut(poly: Polygon, rng) -> list:
    """Cut a polygon in two by a ridge-like polyline: it crosses the polygon near its centroid and
    turns at KINKS points by about ±TURN degrees each (oedometer_small's fragments have 1.8 reflex
    corners each, turning 42° at the median)."""
    c = np.array(poly.centroid.coords[0])
    size = math.sqrt(poly.area)
    phi = rng.uniform(0, 2 * math.pi)
    u = np.array([math.cos(phi), math.sin(phi)])
    x = c - 0.5 * size * u + rng.uniform(-0.15, 0.15, 2) * size
    pts = [x - 2 * size * u, x]                        # in from outside, then the kinks inside
    for k in range(KINKS + 1):
        phi += math.radians(rng.normal(0.0, TURN))
        x = x + (size / KINKS if k < KINKS else 3 * size) * np.array([math.cos(phi), math.sin(phi)])
        pts.append(x)
    line = LineString(pts)
    if not line.is_simple:
        return [poly]                                   # a line that crosses itself: not a ridge
    pieces = [p for p in shapely.get_parts(split(poly, line))
              if p.geom_type == "Polygon" and p.area > 0]
    if (len(pieces) < 2 or any(p.area < max(math.pi / 4 * D_MIN ** 2, MIN_FRAGMENT * poly.area) for p in pieces)
            or any(len(p.interiors) for p in pieces)):
        return [poly]                                   # a miss, a chip (below d_min or the chip rule), or a hole
    return pieces


def late_packing(n_grains: int, seed: int = 0, swell: float = 1.003) -> tuple[Packing, list]:
    """(Packing in internal units — largest diameter about 1 — with about n_grains grains, the
    generation of each grain). Parents: Voronoi cells of a jittered grid, a sixth of n_grains;
    fragments: ridge-like cuts of grains larger than D_MIN, larger grains first, until n_grains."""
    rng = np.random.default_rng(seed)
    n_parents = max(4, n_grains // 6)
    cell = 0.7                                          # parent area-equivalent d ≈ 0.8
    ncol = max(2, int(math.sqrt(n_parents)))
    nrow = math.ceil(n_parents / ncol)
    width, height = ncol * cell, nrow * cell
    gx, gy = np.meshgrid(np.arange(ncol) + 0.5, np.arange(nrow) + 0.5)
    pts = np.column_stack([gx.ravel(), gy.ravel()]) * cell
    pts += rng.uniform(-0.35, 0.35, pts.shape) * cell
    box = shapely.box(0, 0, width, height)
    cells = shapely.get_parts(shapely.voronoi_polygons(shapely.MultiPoint(pts), extend_to=box))
    grains = [(shapely.intersection(c, box), 0) for c in cells]
    grains = [(g, k) for g, k in grains if g.area > 0]
    small = math.pi / 4 * (2.5 * D_MIN) ** 2            # cut only what leaves pieces ≥ D_MIN
    while len(grains) < n_grains:
        big = [i for i, (g, _) in enumerate(grains) if g.area > small]
        if not big:
            break
        areas = np.array([grains[i][0].area for i in big])
        take = rng.choice(big, size=min(len(big), n_grains - len(grains)), replace=False,
                          p=areas / areas.sum())
        out, cut = [], set(int(i) for i in take)
        for i, (g, gen) in enumerate(grains):
            pieces = _ridge_cut(g, rng) if i in cut else [g]
            out += [(p, gen + (len(pieces) > 1)) for p in pieces]
        grains = out
    polys, pos, gens = [], [], []
    for g, gen in grains:
        v = np.asarray(shapely.orient_polygons(g).exterior.coords)[:-1]
        _, c, _ = polygon_mass_properties(v)
        polys.append((v - c) * swell)
        pos.append(c)
        gens.append(gen)
    pk = Packing(width=width, polygons=polys, positions=np.array(pos), angles=np.zeros(len(polys)),
                 top=height)
    return pk, gens


def scale_scenario(n_grains: int):
    """oedometer_small's numerics and material, breakage off, relaxation that never meets its
    tolerance (so a timed relax runs exactly its max_steps)."""
    return scenario.load("oedometer_small").replace(
        packing={"n_grains": n_grains}, breakage={"enabled": False, "control": False},
        output={"progress": False})


def granbreak_world(pk: Packing, steps: int, numerics=None):
    sc = scale_scenario(len(pk.polygons)).replace(
        relax={"min_steps": 0, "max_steps": steps, "tolerance": 1e-300}, numerics=numerics or {})
    oed = Oedometer(sc, packing=pk, progress=False)
    oed.build()
    oed.set_stage_dt(1.0)
    return oed


def bare_space(oed) -> tuple[pymunk.Space, pymunk.Body]:
    """The oedometer's grains as bare pymunk: one convex-hull Poly per grain, same box, piston,
    masses, moments and solver settings."""
    w = oed.world
    s = pymunk.Space()
    for attr in ("gravity", "iterations", "collision_slop", "collision_bias", "damping",
                 "idle_speed_threshold", "sleep_time_threshold"):
        setattr(s, attr, getattr(w.space, attr))
    for shape in (w.floor, w.left, w.right):
        p = pymunk.Poly(s.static_body, shape.get_vertices())
        p.friction, p.filter = shape.friction, shape.filter
        s.add(p)
    pb = pymunk.Body(w.piston.mass, math.inf)
    pb.position = w.piston.position
    pp = pymunk.Poly(pb, w.piston_shape.get_vertices())
    pp.friction, pp.filter = w.piston_shape.friction, w.piston_shape.filter
    s.add(pb, pp, pymunk.GrooveJoint(s.static_body, pb, (w.width / 2, -10.0), (w.width / 2, 1e6), (0, 0)))
    for g in w.grains.values():
        b = pymunk.Body(g.body.mass, g.body.moment)
        b.position, b.angle = g.body.position, g.body.angle
        hull = shapely.convex_hull(shapely.MultiPoint(g.vertices))
        p = pymunk.Poly(b, [tuple(x) for x in np.asarray(hull.exterior.coords)[:-1]])
        p.friction = g.shapes[0].friction
        s.add(b, p)
    return s, pb


def restored(directory, steps: int):
    """The Oedometer of a run's checkpoint (its world as the run left it, relaxing `steps` steps at a
    time, as granbreak_world's) and its stress (internal)."""
    from granbreak.dem import Oedometer
    oed, state = Oedometer.from_checkpoint(directory, relax={"min_steps": 0, "max_steps": steps, "tolerance": 1e-300})
    return oed, state["sigma_prev"] / oed.units.stress


def overhead(n_grains: int, steps: int, rounds: int, numerics=None, log=print, checkpoint_dir=None) -> dict:
    """granbreak's step against bare pymunk's: on a built late packing of n_grains, or on the state
    a run left in checkpoint_dir (its grains, shapes and stress)."""
    t0 = time.perf_counter()
    if checkpoint_dir is None:
        pk, gens = late_packing(n_grains)
        oed, stress = granbreak_world(pk, steps, numerics), 1.0
    else:
        oed, stress = restored(checkpoint_dir, steps)
        gens = [g.generation for g in oed.world.grains.values()]
    log(f"  {len(oed.world.grains)} grains and their world built in {time.perf_counter() - t0:.0f} s")
    space, piston = bare_space(oed)
    w = oed.world
    n_shapes = sum(len(g.shapes) for g in w.grains.values())
    d = area_diameter(np.array([g.area for g in w.grains.values()]))
    force = -stress * w.width
    dt = w.dt
    t_gb, t_bare = [], []
    for r in range(rounds):                  # interleaved rounds, median per step; CPU time of
        t0 = time.process_time()             # this process (both are single-threaded), which
        done = oed.relax(stress)             # the other load on a shared machine disturbs less
        t_gb.append((time.process_time() - t0) / done)
        t0 = time.process_time()
        for _ in range(done):                # relax steps in whole check_every blocks
            piston.force = (0.0, force)
            space.step(dt)
        t_bare.append((time.process_time() - t0) / done)
        log(f"  round {r}: granbreak {1e3 * t_gb[-1]:.1f} ms/step, bare {1e3 * t_bare[-1]:.1f} ms/step")
    _KEEP.append((oed, space))
    gb_ms, bare_ms = 1e3 * statistics.median(t_gb), 1e3 * statistics.median(t_bare)
    return dict(n=len(w.grains), shapes_per_grain=n_shapes / len(w.grains), d_ratio=float(d.max() / d.min()),
                generations=int(max(gens)), granbreak_ms=gb_ms, bare_ms=bare_ms, ratio=gb_ms / bare_ms)


def exponent(sizes=(40, 80, 160), log=print, stages: int = 4) -> dict:
    base = scenario.load("oedometer_small").replace(breakage={"control": False}, output={"progress": False},
                                                    loading={"n_stages": stages})
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        run_scenario(base.replace(packing={"n_grains": 8, "deposit_steps": 300}), Path(tmp) / "warm",
                     progress=False)
        for n in sizes:
            t0, c0 = time.perf_counter(), time.process_time()
            res, _, _, _ = run_scenario(base.replace(packing={"n_grains": n}), Path(tmp) / f"n{n}",
                                        progress=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            steps = sum(s.steps for s in res.stages)
            rows.append(dict(n_initial=n, n_final=res.stages[-1].n_grains, wall=wall, cpu=cpu, steps=steps))
            log(f"  {n} grains -> {rows[-1]['n_final']} final, {wall:.1f} s wall, {cpu:.1f} s CPU, {steps} steps")
    # the slope of CPU time (all threads of this process): the wall time of a run on a shared
    # machine moves with the other load far more than the run's own work does
    x = np.log([r["n_final"] for r in rows])
    y = np.log([r["cpu"] for r in rows])
    slope = float(np.polyfit(x, y, 1)[0])
    return dict(rows=rows, exponent=slope)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=20000)
    ap.add_argument("--steps", type=int, default=60, help="steps per timed round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sizes", default="40,80,160", help="initial grain counts of the exponent runs")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: overhead, exponent")
    ap.add_argument("--numerics", action="append", default=[], metavar="KEY=VALUE",
                    help="a [numerics] key of granbreak's side, e.g. hull_tolerance=0 (the exact pieces)")
    ap.add_argument("--checkpoint", metavar="DIR",
                    help="overhead on the state a run left in DIR (e.g. out/comminution) instead of a built packing")
    ap.add_argument("--json", help="write the target rows here")
    ap.add_argument("--tiny", action="store_true",
                    help="400 grains, 20 steps, one round, exponent over 6/8/10 grains and 2 stages (the smoke "
                         "test; its numbers mean nothing)")
    ns = ap.parse_args(argv)
    stages = 4
    if ns.tiny:
        ns.grains, ns.steps, ns.rounds, ns.sizes, stages = 400, 20, 1, "6,8,10", 2
    skip = set(filter(None, ns.skip.split(",")))
    targets = []
    if "overhead" not in skip:
        where = f"the state in {ns.checkpoint}" if ns.checkpoint else f"{ns.grains} grains"
        print(f"overhead at {where}{' ' + ' '.join(ns.numerics) if ns.numerics else ''}:")
        numerics = {k: float(v) for k, v in (kv.split("=", 1) for kv in ns.numerics)}
        o = overhead(ns.grains, ns.steps, ns.rounds, numerics, checkpoint_dir=ns.checkpoint)
        print("| grains | shapes/grain | d_max/d_min | generations | granbreak [ms/step] | bare pymunk [ms/step] | ratio |")
        print("|---|---|---|---|---|---|---|")
        print(f"| {o['n']} | {o['shapes_per_grain']:.2f} | {o['d_ratio']:.1f} | {o['generations']} "
              f"| {o['granbreak_ms']:.1f} | {o['bare_ms']:.1f} | {o['ratio']:.2f} |")
        targets.append(dict(name=f"DEM step overhead at {o['n']} grains (granbreak / bare pymunk)",
                            measured=o["ratio"], target=TARGET_OVERHEAD, unit="ratio",
                            met=bool(o["ratio"] <= TARGET_OVERHEAD)))
    if "exponent" not in skip:
        sizes = tuple(int(s) for s in ns.sizes.split(","))
        print(f"exponent over initial sizes {sizes}:")
        e = exponent(sizes, stages=stages)
        print("| initial grains | final grains | DEM steps | wall [s] | CPU [s] |")
        print("|---|---|---|---|---|")
        for r in e["rows"]:
            print(f"| {r['n_initial']} | {r['n_final']} | {r['steps']} | {r['wall']:.1f} | {r['cpu']:.1f} |")
        print(f"run-time exponent vs final grains (CPU time): {e['exponent']:.2f}")
        targets.append(dict(name="DEM run time exponent vs final grain count (CPU time)", measured=e["exponent"],
                            target=TARGET_EXPONENT, unit="", met=bool(e["exponent"] <= TARGET_EXPONENT)))
    print("| target | measured | target | met |")
    print("|---|---|---|---|")
    for t in targets:
        print(f"| {t['name']} | {t['measured']:.3g} | ≤ {t['target']:g} | {'yes' if t['met'] else 'no'} |")
    if ns.json:
        Path(ns.json).write_text(json.dumps(targets, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    # Exit without tearing the spaces down: pymunk removes shapes one by one, each removal
    # filtering every cached arbiter, which at 20 000 grains takes longer than the benchmark.
    code = main()
    sys.stdout.flush()
    os._exit(code)
