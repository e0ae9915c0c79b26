"""A custom DEM loop calling the breakage hook — no pymunk needed.

Run:  python docs/custom_loop.py

A toy "DEM": square grains under a growing vertical pressure p, each squeezed between its top
and bottom neighbours by equal and opposite forces F = p · d · t (d its size, t the thickness). Each step, every grain is handed to the
breakage model in its body frame; a broken grain is replaced by its fragments with
`granbreak.replacement.fragment_bodies` (mass, momentum and kinetic energy kept), and the
fragments get their size-dependent strength from `Material.strength(d, rng)`.

The hook is `granbreak.BreakageModel` (BEM stress → energy landscape → cut).
"""
from __future__ import annotations

import math

import numpy as np
from shapely.geometry import LineString, Polygon

import granbreak
from granbreak import replacement as rp
from granbreak.geometry import area_diameter, signed_area
from granbreak.records import Contact, Material

material = Material(nu=0.2, eps=5e6, b=0.3, d_ref=2e-3, thickness=1e-3, weibull_m=5.0, seed=0,
                    d_min=2e-4)
model = granbreak.BreakageModel(material)

rng = np.random.default_rng(material.seed)
density = 2650.0 * material.thickness        # mass per area [kg/m²]


def vertical_ends(vertices, up):
    """Boundary points where the line through the centroid along `up` leaves the polygon."""
    reach = 2 * np.ptp(vertices, axis=0).max()
    hits = Polygon(vertices).exterior.intersection(LineString([-reach * up, reach * up]))
    pts = np.array([g.coords[0] for g in getattr(hits, "geoms", [hits])])
    along = pts @ up
    return pts[np.argmax(along)], pts[np.argmin(along)]


def square(a):
    return np.array([[-a / 2, -a / 2], [a / 2, -a / 2], [a / 2, a / 2], [-a / 2, a / 2]])


# grains: body-frame polygon (centroid at the origin), pose, velocity, strength
grains = []
for k in range(4):
    v = square(2e-3)
    grains.append(dict(vertices=v, position=np.array([0.0, (k + 0.5) * 2e-3]), angle=0.1 * k,
                       velocity=np.array([0.0, -1e-3]), omega=0.0,
                       eps=material.strength(2e-3, rng)))
mass0 = sum(rp.polygon_mass_properties(g["vertices"])[0] for g in grains) * density

for step, p in enumerate(np.geomspace(1e6, 1e8, 11)):
    # contacts in each grain's body frame: top and bottom faces pressed by ±F (world y)
    items, checked = [], [g for g in grains if math.isfinite(g["eps"])]   # inf: unbreakable
    for g in checked:
        force = p * area_diameter(abs(signed_area(g["vertices"]))) * material.thickness
        c, s = math.cos(g["angle"]), math.sin(g["angle"])
        to_body = np.array([[c, s], [-s, c]])            # world → body rotation
        up = to_body @ np.array([0.0, 1.0])              # world vertical in the body frame
        top, bottom = vertical_ends(g["vertices"], up)
        items.append((g["vertices"], [Contact(point=top, force=to_body @ [0.0, -force]),
                                      Contact(point=bottom, force=to_body @ [0.0, force])], g["eps"]))
    verdicts = model.check_many(items)
    survivors, born = [g for g in grains if not math.isfinite(g["eps"])], []
    for g, vd in zip(checked, verdicts):
        if not (vd.broken and vd.fragments):
            survivors.append(g)
            continue
        bodies = rp.fragment_bodies(vd.fragments, density, g["position"], g["angle"],
                                    g["velocity"], g["omega"])
        d = np.array([area_diameter(b.area) for b in bodies])
        eps = material.strength(d, rng)
        for b, e in zip(bodies, eps):
            born.append(dict(vertices=b.vertices, position=b.position, angle=b.angle,
                             velocity=b.velocity, omega=b.angular_velocity, eps=float(e)))
    n_broken = len(grains) - len(survivors)
    grains = survivors + born
    mass = sum(rp.polygon_mass_properties(g["vertices"])[0] for g in grains) * density
    print(f"step {step:2d}  p = {p:9.3e} Pa  broken {n_broken:3d}  grains {len(grains):4d}  "
          f"mass change {abs(mass - mass0) / mass0:.1e}")
