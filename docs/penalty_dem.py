"""A penalty DEM without pymunk that calls the breakage hook: three grains squeezed between two plates.

Run:  python docs/penalty_dem.py      (a few seconds; only public granbreak names)

The "DEM": rigid polygon grains, contact force = KN × overlap area (Shapely), acting at the overlap's
centroid — a point INSIDE the grain, which the hook projects onto the outline (gb.contacts.prepare).
Positions relax overdamped (each iteration moves a grain along its net force) while the top plate
comes down in stages. After each stage every loaded grain is handed to the hook in its body frame
with its pose, contacts in the world frame; broken grains are replaced by their fragments, each with
its own strength from Material.strength(d, rng). See docs/integration.md.
"""
from __future__ import annotations

import math

import numpy as np
import shapely

import granbreak as gb

T = 1e-3                       # grain thickness [m]: the Material's, so forces are N for this thickness
KN = 1e9                       # penalty: normal force per overlap area [N/m²] (for thickness T)
material = gb.Material.from_brazilian(nu=0.2, radius=1e-3, thickness=T, tensile_strength=5e6,
                                      b=0.3, weibull_m=5.0, d_min=2e-4, seed=1)
model = gb.BreakageModel(material, elements=48, grid=24)
rng = np.random.default_rng(material.seed)


def rotation(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def new_grain(world):
    """A grain from world-frame vertices: body frame about its centroid, angle 0."""
    c = np.asarray(shapely.Polygon(world).centroid.coords[0])
    body = np.asarray(world, dtype=float) - c
    d = gb.geometry.equivalent_diameter(body)
    return dict(body=body, pos=c, angle=0.0, eps=material.strength(d, rng), d=d)


def outline(g):
    return g["body"] @ rotation(g["angle"]).T + g["pos"]


def contacts_of(grains, top, width):
    """World-frame contacts of every grain: (point, force ON the grain) per overlap."""
    polys = [shapely.Polygon(outline(g)) for g in grains]
    out = [[] for _ in grains]
    big = 10 * width
    plates = [(shapely.box(-big, -big, big, 0.0), (0.0, 1.0)),                  # bottom plate, pushes up
              (shapely.box(-big, top, big, big), (0.0, -1.0)),                  # top plate, pushes down
              (shapely.box(-big, -big, 0.0, big), (1.0, 0.0)),                  # side walls
              (shapely.box(width, -big, big, big), (-1.0, 0.0))]
    for i, p in enumerate(polys):
        for plate, n in plates:
            o = p.intersection(plate)
            if o.area > 0:
                out[i].append((np.asarray(o.centroid.coords[0]), KN * o.area * np.asarray(n)))
        for j in range(i + 1, len(polys)):
            o = p.intersection(polys[j])
            if o.area > 0:
                n = grains[i]["pos"] - grains[j]["pos"]
                f = KN * o.area * n / np.linalg.norm(n)
                c = np.asarray(o.centroid.coords[0])
                out[i].append((c, f))
                out[j].append((c, -f))
    return out


def relax(grains, top, width, iterations=200, mobility=4e-7):
    """Overdamped steps: each grain moves by mobility × its net force [m/N] and turns with its moment."""
    for _ in range(iterations):
        for g, cs in zip(grains, contacts_of(grains, top, width)):
            if not cs:
                continue
            F = sum(f for _, f in cs)
            M = sum((p - g["pos"])[0] * f[1] - (p - g["pos"])[1] * f[0] for p, f in cs)
            g["pos"] = g["pos"] + mobility * F
            g["angle"] += 4.0 * mobility * M / (0.25 * g["d"] ** 2)


base = gb.geometry.disc_polygon(1e-3, 9)
grains = [new_grain(base @ rotation(0.3 * k).T * (1 + 0.05 * k) + (1.2e-3 + 0.2e-3 * k, 1.05e-3 + 2.05e-3 * k))
          for k in range(3)]
width = 2.8e-3                                                   # between the side walls [m]
top = max(outline(g)[:, 1].max() for g in grains) - 1.5e-4        # the top plate, already pressing
area0 = sum(gb.geometry.area(g["body"]) for g in grains)
first_break = None
for stage in range(40):
    top -= 1.5e-5                                               # the plate comes down 1.5 % of d
    relax(grains, top, width)
    contacts = contacts_of(grains, top, width)
    items, checked = [], []
    for g, cs in zip(grains, contacts):
        if len(cs) >= 2 and math.isfinite(g["eps"]):
            items.append((g["body"], [gb.Contact(p, f) for p, f in cs], g["eps"], (g["pos"], g["angle"])))
            checked.append(g)
    verdicts = model.check_many(items, on_error="skip")          # a failing grain: None, in model.errors
    born, broken = [], []
    for g, vd in zip(checked, verdicts):
        if vd is not None and vd.broken:
            broken.append(g)
            born += [new_grain(f) for f in vd.fragments]         # fragments come back in the world frame
    grains = [g for g in grains if not any(g is b for b in broken)] + born
    plate_force = sum(-f[1] for cs in contacts for p, f in cs if p[1] > top - 1e-4)
    residual = max((vd.residual for vd in verdicts if vd is not None), default=0.0)
    area_error = abs(sum(gb.geometry.area(g["body"]) for g in grains) - area0) / area0
    print(f"stage {stage:2d}  plate force {plate_force:6.2f} N  max residual {residual:.3f}  "
          f"broken {len(broken)}  grains {len(grains):2d}  area error {area_error:.1e}")
    if broken and first_break is None:
        first_break = stage
    if first_break is not None and stage >= first_break + 2:
        break
