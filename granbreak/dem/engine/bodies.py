"""Polygons → pymunk bodies and shapes; a broken body → its fragments in the space.

pymunk collides convex shapes only: a non-convex grain is a few convex `pymunk.Poly` on one body
(`replacement.convex_cover`, within hull_tolerance of its area). Mass and moment are always the exact
polygon's. A fragment body sits at its centroid with the parent's angle, moves with the parent's
velocity field v + ω × r and its ω, and has the parent's density: mass and momentum are kept
exactly, kinetic energy is kept (parallel-axis theorem), so a replacement injects no energy.

The fragments of `BreakageModel.check` come in the frame the check was given: the body frame
(`check(vertices, contacts)`), or the world frame (`check(vertices, contacts, pose=...)`).
`fragment_states` and `replace` take the verdict and the parent body and find out which, and raise a
ValueError when the fragments lie on the parent in neither (`replacement.body_frame_fragments`).
"""
from __future__ import annotations

import math

import numpy as np
import pymunk

from granbreak import replacement
from granbreak.replacement import FragmentBody, convex_cover, polygon_mass_properties

SHAPE_PROPERTIES = ("friction", "elasticity", "filter", "collision_type", "surface_velocity")


def convex_shapes(body, vertices, hull_tolerance: float = 0.0, pieces=None, like=None) -> list:
    """The collision shapes of the polygon `vertices` (n,2, body frame) on `body`: one pymunk.Poly
    per piece of `convex_cover(vertices, hull_tolerance)` (or of `pieces` when given), not yet in
    a space. like: a pymunk shape whose friction, elasticity, filter, collision type and surface
    velocity the new shapes copy (None: pymunk's defaults, elasticity 0)."""
    parts = convex_cover(np.asarray(vertices, dtype=float), hull_tolerance) if pieces is None else pieces
    out = []
    for piece in parts:
        s = pymunk.Poly(body, [tuple(map(float, p)) for p in piece])
        s.elasticity = 0.0
        if like is not None:
            for name in SHAPE_PROPERTIES:
                setattr(s, name, getattr(like, name))
        out.append(s)
    return out


def polygon_body(vertices, density: float = 1.0, position=(0.0, 0.0), angle: float = 0.0,
                 velocity=(0.0, 0.0), angular_velocity: float = 0.0, mass: float | None = None,
                 moment: float | None = None) -> pymunk.Body:
    """A dynamic pymunk.Body for the polygon `vertices` (n,2) given about its centroid: mass = area ×
    density (mass per area) and moment = J × density unless given, at the pose and velocities given.
    ValueError when the vertices are not about their centroid (pymunk's centre of gravity is the
    body origin here)."""
    v = np.asarray(vertices, dtype=float)
    area, c, j = polygon_mass_properties(v)
    size = math.sqrt(area)
    if np.hypot(*c) > 1e-9 * size + 1e-300:
        raise ValueError(f"polygon_body wants vertices about their centroid; the centroid is at "
                         f"{c.tolist()} (subtract it, and add it to the position).")
    m = area * density if mass is None else float(mass)
    body = pymunk.Body(m, j * m / area if moment is None else float(moment))
    body.position = (float(position[0]), float(position[1]))
    body.angle = float(angle)
    body.velocity = (float(velocity[0]), float(velocity[1]))
    body.angular_velocity = float(angular_velocity)
    return body


def fragment_states(verdict, body, vertices, scale: float = 1.0, mass: float | None = None) -> list[FragmentBody]:
    """Rigid-body states of the fragments of a broken `body` (the space's units).

    verdict: the Verdict of the check of this body (or its fragments), in either frame (module
    docstring); vertices: (n,2) the body-frame outline the space holds for it, which the fragments
    must lie on; scale: space length per verdict length (1 / Units.length when the check was in
    metres); mass: the mass split over the fragments by area (default body.mass — exactly kept).
    Each FragmentBody has its vertices about its own centroid (body frame, parent's orientation),
    mass, moment (the parent's density × its J), world position, angle, v + ω × r and ω."""
    frags = [np.asarray(f, dtype=float) * scale for f in getattr(verdict, "fragments", verdict)]
    pos, ang = np.array(body.position), float(body.angle)
    frags = replacement.body_frame_fragments(frags, vertices, pos, ang)
    area = math.fsum(polygon_mass_properties(f)[0] for f in frags)
    m = float(body.mass if mass is None else mass)
    return replacement.fragment_bodies(frags, m / area, pos, ang, np.array(body.velocity),
                                       float(body.angular_velocity), np.array(body.center_of_gravity))


def replace(space, body, verdict, vertices, units=None, hull_tolerance: float = 0.02) -> list:
    """Replace `body` in `space` by the fragments of its verdict: the body and its shapes removed,
    one body per fragment added with convex shapes like the parent's first one (friction, filter,
    ...). Returns [(fragment body, its vertices (k,2) about its centroid, the space's units)].

    verdict: from `check` of this body's outline, in its body frame or with pose= (either works;
    fragments that lie on it in neither frame are a ValueError); vertices: the body-frame outline
    in the space's units; units: the Units the check's lengths were in (None: the space's own)."""
    states = fragment_states(verdict, body, vertices, 1.0 if units is None else 1.0 / units.length)
    like = next(iter(body.shapes), None)
    space.remove(body, *body.shapes)
    out = []
    for st in states:
        b = polygon_body(st.vertices, position=st.position, angle=st.angle, velocity=st.velocity,
                         angular_velocity=st.angular_velocity, mass=st.mass, moment=st.moment)
        space.add(b, *convex_shapes(b, st.vertices, hull_tolerance, like=like))
        out.append((b, st.vertices))
    return out
