"""Your own pymunk loop calling the breakage hook: grains in a box pressed by a plate, checked after
each relaxation, broken grains replaced by their fragments.

Run:  python docs/custom_loop.py          (about a minute; the tests run it with 14 grains)

The physics is yours: a pymunk space, a box, a plate on a groove, convex polygon grains. granbreak
brings the glue (between the two marks below, under sixty lines): `engine.Units` (pymunk cannot step
in SI at millimetre scales: its rates per unit time underflow at dt = 2 µs), `engine.read_arbiters`
and `engine.body_contacts` (the arbiters of a few steps → each grain's contacts in its body frame,
in newtons, at points that keep it in moment balance), `BreakageModel.check_many`, and
`engine.replace` (the broken body out, its fragments in: mass, momentum and kinetic energy kept,
whichever frame the verdict is in). See docs/integration.md.
"""
from __future__ import annotations

import math

import numpy as np
import pymunk

import granbreak as gb
from granbreak.dem import engine
from granbreak.dem.protocol.packing import random_grain

SIZE = dict(grains=40, stages=5, relax_steps=3000)

# --- your physics, in internal units: lengths in mm, stresses in MPa, the grains' density 1 -------------
units = engine.Units(length=1e-3, stress=1e6, thickness=1e-3, density=2650.0)
rng = np.random.default_rng(1)
space = pymunk.Space()
space.iterations, space.collision_slop = 30, 0.005
width = 7.0
for a, b in (((-2, -2), (width + 2, 0)), ((-2, 0), (0, 40)), ((width, 0), (width + 2, 40))):
    space.add(pymunk.Poly(space.static_body, [a, (b[0], a[1]), b, (a[0], b[1])]))
plate = pymunk.Body(50.0, math.inf)
plate.position = (width / 2, 30.0)
space.add(plate, pymunk.Poly.create_box(plate, (width, 2.0)),
          pymunk.GrooveJoint(space.static_body, plate, (width / 2, 0.0), (width / 2, 100.0), (0.0, 0.0)))
outlines = {}                                         # body -> vertices (body frame, mm), strength [Pa]
for k in range(SIZE["grains"]):
    v = random_grain(rng, rng.uniform(1.0, 2.0), int(rng.integers(5, 9)), 1.3)
    body = engine.polygon_body(v, position=(1.0 + 1.7 * (k % 4), 1.2 + 1.9 * (k // 4)))
    shapes = engine.convex_shapes(body, v)
    for s in shapes:
        s.friction = 0.7
    space.add(body, *shapes)
    outlines[body] = v
dt = 0.015                                            # σ dt² / (ρ d²) < 0.03 for d ≥ 0.5 mm at 30 MPa
space.collision_bias, space.damping = engine.step_rates(dt, 0.2, 0.02)


def relax(stress, steps, tolerance=1e-11):
    """Step at the plate stress until the grains' kinetic energy is below tolerance × M σ (or steps)."""
    for k in range(steps):
        plate.force = (0.0, -stress * width)          # internal stress × width: the plate's force
        space.step(dt)
        if k % 50 == 49 and stress > 0:
            ke = sum(b.kinetic_energy for b in outlines)
            if ke < tolerance * sum(b.mass for b in outlines) * stress:
                break


space.gravity = (0.0, -5.0)                           # settle, then press
relax(0.0, 2000)
space.gravity = (0.0, 0.0)

# --- the hook glue: collect, check, replace -------------------------------------------------------------
material = gb.Material.from_brazilian(nu=0.2, radius=1e-3, thickness=units.thickness, tensile_strength=5e6,
                                      b=0.5, weibull_m=5.0, d_min=3e-4, seed=1)
model = gb.BreakageModel(material, elements=48, grid=16)
strength = {b: material.strength(gb.geometry.equivalent_diameter(v) * units.length, rng) for b, v in outlines.items()}
area0, mass0 = sum(gb.geometry.area(v) for v in outlines.values()), sum(b.mass for b in outlines)
worst_dp, n_broken, residuals = 0.0, 0, []        # residuals: (any grain broken before?, residual)
for stage, sigma in enumerate(np.geomspace(2.0, 20.0, SIZE["stages"])):   # MPa: internal stresses
    relax(sigma, SIZE["relax_steps"])
    for cycle in range(3):
        steps = []                                    # collect: 20 steps of arbiters, averaged
        for _ in range(20):
            relax(sigma, 1)
            steps.append(engine.read_arbiters(space))
        contacts = engine.body_contacts(space, steps, dt, outlines, units)    # {body: [gb.Contact]} N, m
        bodies = [b for b, cs in contacts.items() if len(cs) >= 2 and math.isfinite(strength[b])]
        verdicts = model.check_many([(outlines[b] * units.length, contacts[b], strength[b]) for b in bodies],
                                    on_error="skip")  # check: body frame, metres, newtons
        broken = [(b, v) for b, v in zip(bodies, verdicts) if v is not None and v.broken]
        residuals += [(n_broken > 0, v.residual) for v in verdicts if v is not None]
        for body, verdict in broken:                  # replace: fragments keep mass and momentum
            p0 = body.mass * np.array(body.velocity)
            scale = body.mass * (np.hypot(*body.velocity) + abs(body.angular_velocity) * 2.0) + 1e-300
            new = engine.replace(space, body, verdict, outlines.pop(body), units)
            strength.pop(body)
            for b, v in new:
                outlines[b] = v
                strength[b] = material.strength(gb.geometry.equivalent_diameter(v) * units.length, rng)
            worst_dp = max(worst_dp, np.hypot(*(sum(b.mass * np.array(b.velocity) for b, _ in new) - p0)) / scale)
        n_broken += len(broken)
        if not broken:
            break
        relax(sigma, SIZE["relax_steps"])
    area_err = abs(sum(gb.geometry.area(v) for v in outlines.values()) - area0) / area0
    mass_err = abs(sum(b.mass for b in outlines) - mass0) / mass0
    intact = max([r for crushed, r in residuals if not crushed], default=0.0)
    over = sum(r > gb.bem.RESIDUAL_TOL for _, r in residuals)
    print(f"stage {stage}  sigma {sigma * units.stress:9.3e} Pa  broken {n_broken:3d}  grains {len(outlines):3d}  "
          f"residual: max {intact:.4f} before any breakage, > {gb.bem.RESIDUAL_TOL} in {over} of {len(residuals)} "
          f"checks  area error {area_err:.1e}  mass error {mass_err:.1e}  momentum change {worst_dp:.1e}")
# --- end of the hook glue ---------------------------------------------------------------------------------
