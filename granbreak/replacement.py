"""Particle replacement without a physics engine: fragments → rigid bodies' mass properties.

A broken parent (polygon in its body frame, pose, velocity) is replaced by one rigid body per
fragment. Each fragment body sits at the fragment's centroid, keeps the parent's orientation and
angular velocity ω, and moves with the parent's velocity field v + ω × r. Mass is area × density
(areas sum to the parent's), so total mass and momentum are kept, and kinetic energy is kept
exactly (parallel-axis theorem): replacement never injects energy.

Also: a convex decomposition for non-convex fragments (a physics engine collides convex shapes only): exact (`convex_pieces`) or a cover of fewer
convex pieces whose area exceeds the polygon's by at most a stated fraction (`convex_cover`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from granbreak import geometry
from granbreak.geometry import is_convex, turns

# names that lived here once: (where they are now, the object, why they moved)
_MOVED = {
    "equivalent_diameter": ("granbreak.geometry.area_diameter(area)", lambda: geometry.area_diameter,
                            "it took an area, not a polygon; for a polygon use granbreak.geometry.equivalent_diameter"),
    "area_diameter": ("granbreak.geometry.area_diameter", lambda: geometry.area_diameter, "one formula, one place"),
    "polygon_area": ("granbreak.geometry.signed_area", lambda: geometry.signed_area, "one formula, one place"),
    "strength": ("granbreak.Material.strength(d, rng) (the formula: granbreak.records.strength)",
                 lambda: __import__("granbreak.records", fromlist=["strength"]).strength,
                 "the size law lives with the Material"),
}


def __getattr__(name):
    if name in _MOVED:
        import warnings
        where, get, why = _MOVED[name]
        warnings.warn(f"granbreak.replacement.{name} is deprecated: use {where} ({why}).",
                      DeprecationWarning, stacklevel=2)
        return get()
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


FRAME_RTOL = 1e-6      # fragments lie on their parent: vertices within this × d_eq, areas to this share


def _misfit(fragments, parent) -> tuple[float, float]:
    """(largest distance of a fragment vertex outside the parent polygon / its d_eq, |Σ fragment
    areas / parent area − 1|)."""
    poly = Polygon(parent)
    pts = shapely.points(np.concatenate([np.asarray(f, dtype=float).reshape(-1, 2) for f in fragments]))
    far = float(np.max(shapely.distance(poly, pts))) / geometry.area_diameter(poly.area)
    area = math.fsum(abs(geometry.signed_area(np.asarray(f, dtype=float))) for f in fragments)
    return far, abs(area / poly.area - 1.0)


def body_frame_fragments(fragments, parent, position=(0.0, 0.0), angle: float = 0.0,
                         rtol: float = FRAME_RTOL) -> list[np.ndarray]:
    """The fragments of a check of `parent` in the parent's body frame, whichever frame they came in.

    fragments: a Verdict or its list of (k,2) polygons — in the body frame (check without pose) or
    in the world frame (check(..., pose=(position, angle)) returns them so); parent: (n,2) the
    outline the check was given (body frame); position, angle: the parent's pose. The fragments
    must lie on the parent (every vertex within rtol × d_eq of it, areas summing to its area within
    rtol) in one of the two frames; otherwise ValueError with both misfits — fragments of another
    grain, of another pose, or in other units (e.g. metres against a DEM's internal lengths).
    """
    frags = list(getattr(fragments, "fragments", fragments))
    if len(frags) == 0:
        raise ValueError("no fragments: the verdict did not break the grain.")
    parent = np.asarray(parent, dtype=float)
    body = _misfit(frags, parent)
    if max(body) <= rtol:
        return [np.asarray(f, dtype=float) for f in frags]
    rot = geometry.rotation(angle)
    pos = np.asarray(position, dtype=float).reshape(2)
    world = _misfit(frags, parent @ rot.T + pos)
    if max(world) <= rtol:
        return [(np.asarray(f, dtype=float) - pos) @ rot for f in frags]
    raise ValueError(f"the fragments do not lie on the parent: a vertex {body[0]:.3g} d_eq outside it and "
                     f"areas off by {body[1]:.3g} in its body frame, {world[0]:.3g} d_eq and {world[1]:.3g} "
                     f"in the world frame of its pose (tolerance {rtol:g}); pass the verdict of this grain's "
                     f"check, its outline as checked, its pose, and lengths in the units of the check.")


def _near_centroid(fragments, centroid):
    """ValueError when body-frame fragments cannot be: the fragments of a parent tile it, so their
    centroid is the parent's; one farther from `centroid` than the fragments reach is in another frame
    (world-frame fragments of check(..., pose=) passed as body-frame ones put the centroids at
    (4.3, 15.1) mm instead of (4.7, 6.7) mm, silently)."""
    props = [polygon_mass_properties(np.asarray(f, dtype=float)) for f in fragments]
    area = sum(a for a, _, _ in props)
    c = sum(a * ci for a, ci, _ in props) / area
    reach = max(float(np.max(np.hypot(*(np.asarray(f, dtype=float) - c).T))) for f in fragments)
    off = float(np.hypot(*(c - np.asarray(centroid, dtype=float))))
    if off > reach:
        raise ValueError(f"the fragments' centroid {c.tolist()} lies {off:.3g} from the parent's centre of mass "
                         f"{np.asarray(centroid, dtype=float).tolist()} in its body frame, farther than the fragments "
                         f"reach ({reach:.3g}): are they in the world frame (check(..., pose=) returns them so)? "
                         f"Pass parent=<the outline checked> and either frame is taken.")


def fragment_bodies(fragments, density: float, position, angle: float, velocity,
                    angular_velocity: float, parent_centroid=(0.0, 0.0), parent=None) -> list[FragmentBody]:
    """Mass properties and inherited velocities of the fragments of a rigid parent.

    fragments: list of (k,2) polygons in the parent's body frame, or a Verdict; density: mass per area;
    position, angle: the parent body's pose (world position of its body-frame origin);
    velocity, angular_velocity: the parent's velocity at `parent_centroid` (its centre of mass in
    the body frame) and its ω. Fragment i gets v + ω × (c_i − c) and ω.
    parent: the (n,2) body-frame outline that was checked. Given, the fragments may come in either
    frame (world-frame ones, from check(..., pose=), are moved to the body frame) and must lie on it
    (`body_frame_fragments`: a ValueError otherwise); without it, they are taken as body-frame, and
    a set whose centroid lies farther from parent_centroid than the fragments reach is a ValueError
    (they cannot tile a parent there: another frame).
    """
    if not (density > 0):
        raise ValueError(f"density must be positive, got {density!r}.")
    if parent is not None:
        fragments = body_frame_fragments(fragments, parent, position, angle)
    fragments = list(getattr(fragments, "fragments", fragments))
    if len(fragments) == 0:
        raise ValueError("fragment_bodies needs at least one fragment.")
    if parent is None:
        _near_centroid(fragments, parent_centroid)
    rot = geometry.rotation(angle)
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
    """Total kinetic energy Σ ½ m v² + ½ I ω² of bodies with mass, moment, velocity (2,) and
    angular_velocity (FragmentBody records, pymunk bodies)."""
    ke = 0.0
    for b in bodies:
        vx, vy = b.velocity
        ke += 0.5 * b.mass * (vx * vx + vy * vy) + 0.5 * b.moment * b.angular_velocity ** 2
    return float(ke)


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
        if geometry.signed_area(v[ids]) < 0:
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
                if np.all(turns(v[cand]) >= -tol):
                    pieces[p], alive[q] = cand, False
                    for c, d in zip(cand, cand[1:] + cand[:1]):
                        owner[(c, d)] = p
                    grown = True
                    break
    return [v[ids] for ids, ok in zip(pieces, alive) if ok]


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (k,2) of points (n,2), counter-clockwise, collinear points dropped (Andrew's
    monotone chain; plain Python, which beats numpy on the few dozen points of a grain)."""
    p = sorted(set(map(tuple, np.asarray(points, dtype=float).tolist())))
    if len(p) < 3:
        return np.array(p)

    def chain(pts):
        out = []
        for q in pts:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(chain(p) + chain(p[::-1]))


def convex_cover(v: np.ndarray, tolerance: float) -> list[np.ndarray]:
    """Few convex CCW pieces whose union contains the simple polygon v and whose areas add up to
    at most (1 + tolerance) × its area.

    Starts from the exact `convex_pieces` and greedily replaces two pieces by the convex hull of
    both, cheapest first, while the area added over all merges stays within tolerance × area. The
    added area is counted as hull area − polygon area the hull covers, which also counts where
    hulls overlap each other: the union exceeds the polygon by at most that. tolerance = 0: the
    exact decomposition; a polygon whose own hull is within tolerance: its hull alone.

    Why: a physics engine pays per shape (oedometer fragments average 2.9 exact pieces; a step
    on them costs 1.8× a step on one shape per grain), while what the collision outline adds
    to a grain is bounded here. Mass, moment and area stay those of the exact polygon.
    """
    if not (tolerance >= 0):
        raise ValueError(f"tolerance must be a non-negative area fraction, got {tolerance!r}.")
    pieces = convex_pieces(v)
    if tolerance == 0 or len(pieces) == 1:
        return pieces
    v = _ccw(np.asarray(v, dtype=float))
    budget = tolerance * geometry.signed_area(v)
    hull = convex_hull(v)
    extra = geometry.signed_area(hull) - geometry.signed_area(v)
    if extra <= budget:
        return [hull]
    ps = [(p, geometry.signed_area(p)) for p in pieces]           # (vertices, hull area)
    pair = {}                                             # (i, j) -> (cost, hull, hull area)

    def merge_cost(i, j):
        h = convex_hull(np.vstack([ps[i][0], ps[j][0]]))
        ha = geometry.signed_area(h)
        return ha - ps[i][1] - ps[j][1], h, ha            # new excess minus the two old ones

    alive = set(range(len(ps)))
    for i in alive:
        for j in alive:
            if i < j:
                pair[i, j] = merge_cost(i, j)
    used = 0.0
    while len(alive) > 2:
        (i, j), (cost, h, ha) = min(pair.items(), key=lambda kv: (kv[1][0], kv[0]))
        if used + cost > budget:
            break
        used += cost
        alive -= {i, j}
        pair = {k: v for k, v in pair.items() if i not in k and j not in k}
        ps.append((h, ha))
        n = len(ps) - 1
        for k in alive:
            pair[k, n] = merge_cost(k, n)
        alive.add(n)
    ps = [ps[k] for k in sorted(alive)]
    return [p for p, _ in ps]


def _ccw(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if len(v) > 1 and np.allclose(v[0], v[-1]):
        v = v[:-1]
    return v if geometry.signed_area(v) > 0 else v[::-1].copy()
