"""Particle replacement without a physics engine: fragments → rigid bodies' mass properties.

A broken parent (polygon in its body frame, pose, velocity) is replaced by one rigid body per
fragment. Each fragment body sits at the fragment's centroid, keeps the parent's orientation and
angular velocity ω, and moves with the parent's velocity field v + ω × r. Mass is area × density
(areas sum to the parent's), so total mass and momentum are kept, and kinetic energy is kept
exactly (parallel-axis theorem): replacement never injects energy.

Also: the strength of a fragment (`strength`, the formula behind `Material.strength`: size law
ε(d) = ε (d/d_ref)^(−b) with optional Weibull scatter), and a convex decomposition for non-convex fragments (a physics engine collides convex
shapes only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from . import geometry
from .records import strength      # ε(d): size law, Weibull scatter, d_min (Material.strength calls it)

area_diameter = geometry.area_diameter           # d = sqrt(4A/π) [m] of an AREA A [m²], scalar or array
polygon_area = geometry.signed_area              # [m²] of a polygon, positive when counter-clockwise


def __getattr__(name):
    if name == "equivalent_diameter":            # the old name hid that it takes an area, not a polygon
        import warnings
        warnings.warn("granbreak.replacement.equivalent_diameter(area) is now area_diameter(area); "
                      "for a polygon use granbreak.geometry.equivalent_diameter(vertices).",
                      DeprecationWarning, stacklevel=2)
        return geometry.area_diameter
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def polygon_mass_properties(v: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Area A [m²], centroid c (2,) [m] and polar second moment of area about c, J = ∫|x−c|² dA [m⁴].

    Exact for a simple polygon (counter-clockwise or clockwise; the area returned is positive).
    Multiply J by the density (mass per area) to get the moment of inertia.
    """
    v = np.asarray(v, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        raise ValueError(f"A polygon must be an (n>=3, 2) array of vertices, got shape {v.shape}.")
    o = v.mean(axis=0)                   # shift for round-off
    x, y = (v - o).T
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * cross.sum()
    if not (abs(a) > 0):
        raise ValueError("Polygon has zero area.")
    cx = ((x + xn) * cross).sum() / (6 * a)
    cy = ((y + yn) * cross).sum() / (6 * a)
    ixx = ((y * y + y * yn + yn * yn) * cross).sum() / 12   # ∫ y² dA about o
    iyy = ((x * x + x * xn + xn * xn) * cross).sum() / 12   # ∫ x² dA about o
    j = (ixx + iyy) - a * (cx * cx + cy * cy)               # parallel axis to the centroid
    s = math.copysign(1.0, a)
    return abs(a), np.array([cx, cy]) + o, s * j


def rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


@dataclass
class FragmentBody:
    """Rigid-body state of one fragment.

    vertices: (k,2) polygon in the fragment's own body frame (origin at its centroid, same
    orientation as the parent); area [m²]; mass = area × density; moment = J × density (about the
    centroid); position (2,) world centroid; angle (parent's); velocity (2,); angular_velocity.
    """

    vertices: np.ndarray
    area: float
    mass: float
    moment: float
    position: np.ndarray
    angle: float
    velocity: np.ndarray
    angular_velocity: float


def fragment_bodies(fragments, density: float, position, angle: float, velocity,
                    angular_velocity: float, parent_centroid=(0.0, 0.0)) -> list[FragmentBody]:
    """Mass properties and inherited velocities of the fragments of a rigid parent.

    fragments: list of (k,2) polygons in the parent's body frame; density: mass per area;
    position, angle: the parent body's pose (world position of its body-frame origin);
    velocity, angular_velocity: the parent's velocity at `parent_centroid` (its centre of mass in
    the body frame) and its ω. Fragment i gets v + ω × (c_i − c) and ω.
    """
    if not (density > 0):
        raise ValueError(f"density must be positive, got {density!r}.")
    if len(fragments) == 0:
        raise ValueError("fragment_bodies needs at least one fragment.")
    rot = rotation(angle)
    pos = np.asarray(position, dtype=float)
    vel = np.asarray(velocity, dtype=float)
    c_parent = np.asarray(parent_centroid, dtype=float)
    out = []
    for frag in fragments:
        frag = np.asarray(frag, dtype=float)
        area, c, j = polygon_mass_properties(frag)
        r = rot @ (c - c_parent)                      # lever arm in the world frame
        v = vel + angular_velocity * np.array([-r[1], r[0]])   # v + ω × r
        out.append(FragmentBody(vertices=frag - c, area=area, mass=area * density,
                                moment=j * density, position=pos + rot @ c, angle=float(angle),
                                velocity=v, angular_velocity=float(angular_velocity)))
    return out


def momentum(bodies) -> np.ndarray:
    """Total linear momentum Σ m v (2,) of FragmentBody-like records."""
    return np.sum([b.mass * np.asarray(b.velocity) for b in bodies], axis=0)


def kinetic_energy(bodies) -> float:
    """Total kinetic energy Σ ½ m v² + ½ I ω² of FragmentBody-like records."""
    return float(sum(0.5 * b.mass * float(np.dot(b.velocity, b.velocity))
                     + 0.5 * b.moment * b.angular_velocity ** 2 for b in bodies))


def _turns(v: np.ndarray) -> np.ndarray:
    """Cross products of consecutive edges of a closed polygon (n,)."""
    e = np.roll(v, -1, axis=0) - v
    return e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)


def is_convex(v: np.ndarray, rtol: float = 1e-9) -> bool:
    """True when the polygon turns the same way at every vertex (collinear vertices allowed,
    within rtol of the squared size)."""
    v = np.asarray(v, dtype=float)
    t = _turns(v) * math.copysign(1.0, polygon_area(v))
    return bool(np.all(t >= -rtol * float(np.ptp(v, axis=0).max()) ** 2))


def convex_pieces(v: np.ndarray, rtol: float = 1e-9) -> list[np.ndarray]:
    """Split a simple polygon into convex CCW pieces whose areas sum to its area.

    Constrained Delaunay triangulation (shapely, no added points), then Hertel–Mehlhorn:
    remove a diagonal whenever the two pieces it separates form a convex polygon. At most four
    times the optimal number of pieces. A convex polygon is returned as itself.
    """
    v = _ccw(np.asarray(v, dtype=float))
    poly = Polygon(v)
    if not poly.is_valid:
        raise ValueError(f"convex_pieces needs a simple polygon, got an invalid one: "
                         f"{shapely.is_valid_reason(poly)}.")
    if is_convex(v, rtol):
        return [v]
    index = {(float(x), float(y)): k for k, (x, y) in enumerate(v)}
    pieces = []
    for tri in shapely.get_parts(shapely.constrained_delaunay_triangles(poly)):
        ids = [index[(float(x), float(y))] for x, y in np.asarray(tri.exterior.coords)[:-1]]
        if polygon_area(v[ids]) < 0:
            ids = ids[::-1]
        pieces.append(ids)
    tol = rtol * float(np.ptp(v, axis=0).max()) ** 2
    alive = [True] * len(pieces)
    owner = {}                                           # directed edge -> piece
    for p, ids in enumerate(pieces):
        for a, b in zip(ids, ids[1:] + ids[:1]):
            owner[(a, b)] = p
    # one pass suffices: a diagonal that cannot be removed now never can (pieces only grow)
    for p in range(len(pieces)):
        grown = alive[p]
        while grown:
            grown = False
            ids = pieces[p]
            for a, b in zip(ids, ids[1:] + ids[:1]):
                q = owner.get((b, a))
                if q is None or q == p or not alive[q]:
                    continue                             # a boundary edge
                P, Q = pieces[p], pieces[q]
                i, j = P.index(b), Q.index(a)
                cand = P[i:] + P[:i]                      # b ... a
                cand = cand + (Q[j:] + Q[:j])[1:-1]       # then Q's vertices after a, before b
                if np.all(_turns(v[cand]) >= -tol):
                    pieces[p], alive[q] = cand, False
                    for c, d in zip(cand, cand[1:] + cand[:1]):
                        owner[(c, d)] = p
                    grown = True
                    break
    return [v[ids] for ids, ok in zip(pieces, alive) if ok]


def _ccw(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if len(v) > 1 and np.allclose(v[0], v[-1]):
        v = v[:-1]
    return v if polygon_area(v) > 0 else v[::-1].copy()
