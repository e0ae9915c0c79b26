"""The pymunk world of an oedometer: box (floor, two walls), light force-controlled piston, grains.

Internal units (`Units`): lengths in units of the largest grain diameter ℓ, stresses in units of a
reference stress s, grain density 1 (mass per area). Time follows (ℓ √(ρ/s)); quasi-static
results do not depend on it. Forces are per unit thickness: an internal force F is F·s·ℓ·t N for a
grain of thickness t.

Contact forces are arbiter impulses / dt read for all arbiters at once with `pymunk.batch`
(`arbiters.read_arbiters`). An arbiter's total impulse acts on its body A, the opposite on body B;
`averaged_contacts` turns them into each grain's contacts (`loads`: moment-balanced points).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np
import pymunk
import pymunk.batch as pb

import shapely
from shapely.geometry import Polygon

from granbreak.geometry import area_diameter, rotation, signed_area
from granbreak.replacement import kinetic_energy, polygon_mass_properties
from granbreak.dem.analysis import void_ratio
from granbreak.dem.engine.arbiters import ARBITER_FIELDS, BODY_FIELDS, ArbiterData, read_arbiters, read_bodies
from granbreak.dem.engine.bodies import convex_shapes
from granbreak.dem.engine.loads import body_loads, pair_loads
from granbreak.dem.engine.units import Units, step_rates

__all__ = ["World", "Grain", "Units", "ArbiterData", "ARBITER_FIELDS", "BODY_FIELDS", "BOX_GROUP"]

BOX_GROUP = 1       # walls and piston do not collide with each other
PISTON_KEY, STATIC_KEY = -1, -2     # contact keys of the piston and the box (grains: their gid)


@dataclass
class Grain:
    """One grain: gid (unique, never reused), its pymunk body, vertices (k,2) in the body frame
    (origin at the centroid, internal units), area (internal; mass = area), generation (0: initial),
    eps (damage threshold, Pa; inf: unbreakable), parent gid (-1: initial)."""

    gid: int
    body: pymunk.Body
    vertices: np.ndarray
    area: float
    generation: int = 0
    eps: float = math.inf
    parent: int = -1
    model_vertices: np.ndarray | None = None      # physical-unit copy handed to the model
    last_lf: float | None = None                  # load factor at the last check
    last_load: float = 0.0                        # largest contact force then [N]
    shapes: list = field(default_factory=list)

    @property
    def d(self) -> float:
        return area_diameter(self.area)


class World:
    """pymunk space holding the box, the piston and the grains.

    width: box inner width; wall_height: height of the side walls; friction: grain–grain
    coefficient; wall_friction: grain–wall/piston coefficient (pymunk multiplies the two shapes'
    frictions, so grains carry √friction); slop: collision_slop (internal length);
    iterations: solver iterations; shape_tolerance: collision outlines simplified within this
    distance (internal length); hull_tolerance: a non-convex grain collides as a few convex pieces
    whose areas exceed its own by at most this fraction (`replacement.convex_cover`; 0: exact
    pieces); hash_cell: > 0, pymunk's spatial hash with this cell size (internal length) as broad
    phase instead of its bounding-box tree; d_scale: > 0, density scaling — a grain of
    area-equivalent diameter d < d_scale gets the inertia density (d_scale/d)², so that its
    critical time step (∝ d √ρ) is that of a grain of diameter d_scale (internal length);
    units: the World's `Units` in physical ones (kept for the caller: the World itself steps in
    internal units).

    A convex cover never swallows a neighbour: before the first step after grains were added, a
    grain whose merged hull overlaps another body deeper than the slop collides as its exact
    convex pieces instead (`uncover`; on a 20 000-grain packing of ridge-cut fragments 0.3-1 % of
    the grains lay more than half inside a neighbour's cover, and pymunk pushed such a grain out
    through a wall within 20 steps).
    """

    def __init__(self, width: float, wall_height: float, friction: float = 0.5,
                 wall_friction: float = 0.0, slop: float = 0.005, iterations: int = 20,
                 shape_tolerance: float = 0.0, hull_tolerance: float = 0.0, hash_cell: float = 0.0,
                 d_scale: float = 0.0, units: Units | None = None):
        for name, val in (("width", width), ("wall_height", wall_height), ("slop", slop)):
            if not (isinstance(val, numbers.Real) and val > 0):
                raise ValueError(f"World {name} must be a positive length, got {val!r}.")
        for name, val in (("shape_tolerance", shape_tolerance), ("hull_tolerance", hull_tolerance),
                          ("hash_cell", hash_cell), ("d_scale", d_scale)):
            if not (isinstance(val, numbers.Real) and val >= 0):
                raise ValueError(f"World {name} must be a non-negative number, got {val!r}.")
        self.width = float(width)
        self.shape_tolerance = float(shape_tolerance)
        self.hull_tolerance = float(hull_tolerance)
        self.hash_cell = float(hash_cell)
        self.d_scale = float(d_scale)
        self.units = units
        self._fresh: list = []                              # grains whose cover is not yet checked
        self._hash_count = 0
        self.n_shapes = 0
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.sleep_time_threshold = math.inf          # no sleeping
        self.space.idle_speed_threshold = 0.0
        self.space.collision_slop = float(slop)
        self.space.iterations = int(iterations)
        self.grain_friction = math.sqrt(friction)
        self.grains: dict[int, Grain] = {}                  # body id -> grain
        self.next_gid = 0
        self.steps = 0
        self.step_hooks: list = []                          # f(world) after each step() call
        self.dt = 0.01
        self.piston_force = 0.0
        self._buf = pb.Buffer()
        self._bbuf = pb.Buffer()
        t = 2.0
        sb = self.space.static_body
        w, h = self.width, float(wall_height)
        wf = 0.0 if self.grain_friction == 0 else wall_friction / self.grain_friction
        self.floor = pymunk.Poly(sb, [(-t, -t), (w + t, -t), (w + t, 0), (-t, 0)])
        self.floor.friction = self.grain_friction
        self.left = pymunk.Poly(sb, [(-t, 0), (0, 0), (0, h), (-t, h)])
        self.right = pymunk.Poly(sb, [(w, 0), (w + t, 0), (w + t, h), (w, h)])
        for s in (self.left, self.right):
            s.friction = wf
            s.filter = pymunk.ShapeFilter(group=BOX_GROUP)
        for s in (self.floor, self.left, self.right):
            s.elasticity = 0.0
        self.space.add(self.floor, self.left, self.right)
        self.piston = None
        self._wall_friction = wf

    # --- piston -------------------------------------------------------------------------------
    def add_piston(self, y: float, mass: float, thickness: float = 1.0):
        """A rigid lid spanning the box at height y (its lower face), moving vertically only."""
        body = pymunk.Body(mass, math.inf)
        body.position = (self.width / 2, y + thickness / 2)
        w2, t2 = self.width / 2, thickness / 2
        shape = pymunk.Poly(body, [(-w2, -t2), (w2, -t2), (w2, t2), (-w2, t2)])
        shape.friction = self._wall_friction
        shape.elasticity = 0.0
        shape.filter = pymunk.ShapeFilter(group=BOX_GROUP)
        groove = pymunk.GrooveJoint(self.space.static_body, body, (self.width / 2, -10.0),
                                    (self.width / 2, 1e6), (0.0, 0.0))
        self.space.add(body, shape, groove)
        self.piston, self.piston_shape, self.piston_half = body, shape, t2

    @property
    def piston_y(self) -> float:
        """Height of the piston's lower face (the top of the sample)."""
        return self.piston.position.y - self.piston_half

    # --- grains -------------------------------------------------------------------------------
    def add_grain(self, vertices, position, angle=0.0, velocity=(0.0, 0.0), angular_velocity=0.0,
                  mass=None, moment=None, generation=0, eps=math.inf, parent=-1,
                  pieces=None) -> Grain:
        """Add a grain whose polygon `vertices` is given in its body frame (origin: centroid).

        Non-convex polygons become a few convex shapes on the one body (`convex_cover` within
        hull_tolerance). mass defaults to the area (density 1), moment to the polygon's polar
        moment × density; the grain's area is its mass (density 1). Below d_scale the body's
        mass and moment are these times `inertia_density` (the grain's area stays its mass).
        pieces: the convex collision shapes (body frame) when already known, e.g. from a checkpoint.
        """
        v = np.asarray(vertices, dtype=float)
        area, c, j = polygon_mass_properties(v)
        if mass is None:
            mass = area
        if moment is None:
            moment = j * mass / area
        rho = self.inertia_density(mass)
        body = pymunk.Body(float(mass) * rho, float(moment) * rho)
        body.position = (float(position[0]), float(position[1]))
        body.angle = float(angle)
        body.velocity = (float(velocity[0]), float(velocity[1]))
        body.angular_velocity = float(angular_velocity)
        shapes = convex_shapes(body, self.collision_polygon(v), self.hull_tolerance, pieces)
        for s in shapes:
            s.friction = self.grain_friction
        self.space.add(body, *shapes)
        self.n_shapes += len(shapes)
        self._size_hash()
        g = Grain(gid=self.next_gid, body=body, vertices=v, area=float(mass), generation=generation,
                  eps=float(eps), parent=parent, shapes=shapes)
        self.next_gid += 1
        self.grains[body.id] = g
        if pieces is None and self.hull_tolerance > 0 and (
                math.fsum(s.area for s in shapes) > area * (1 + 1e-9)):
            self._fresh.append(g)                           # a merged hull: checked before the next step
        return g

    def inertia_density(self, area: float) -> float:
        """Density scaling factor of a grain of this area: (d_scale/d)² below d_scale, else 1."""
        if self.d_scale <= 0:
            return 1.0
        d = area_diameter(area)
        return 1.0 if d >= self.d_scale else (self.d_scale / d) ** 2

    def collision_polygon(self, v: np.ndarray) -> np.ndarray:
        """The polygon simplified within shape_tolerance (Douglas–Peucker, topology kept)."""
        if self.shape_tolerance <= 0 or len(v) <= 4:
            return v
        p = shapely.simplify(Polygon(v), self.shape_tolerance, preserve_topology=True)
        if p.geom_type != "Polygon" or p.is_empty or p.area < 0.9 * abs(signed_area(v)):
            return v
        w = np.asarray(p.exterior.coords)[:-1]
        return w if len(w) >= 3 else v

    def uncover(self) -> int:
        """Grains added since the last step whose convex cover overlaps another body deeper than the
        slop get their exact convex pieces instead (pymunk would push the overlapped body out,
        through a wall if it lies at one). Returns how many changed. `step` calls it."""
        fresh, self._fresh = self._fresh, []
        slop = self.space.collision_slop
        changed = 0
        for g in fresh:
            if self.grains.get(g.body.id) is not g:
                continue                                    # removed since
            deep = any(info.shape.body is not g.body and any(-p.distance > slop for p in
                                                              info.contact_point_set.points)
                       for s in g.shapes for info in self.space.shape_query(s))
            if not deep:
                continue
            like = g.shapes[0]
            self.space.remove(*g.shapes)
            self.n_shapes -= len(g.shapes)
            g.shapes = convex_shapes(g.body, self.collision_polygon(g.vertices), 0.0, like=like)
            self.space.add(*g.shapes)
            self.n_shapes += len(g.shapes)
            changed += 1
        return changed

    def remove_grain(self, g: Grain):
        self.space.remove(g.body, *g.shapes)
        self.n_shapes -= len(g.shapes)
        del self.grains[g.body.id]

    def _size_hash(self):
        """With a spatial hash: keep its table at 10-20 cells per shape (pymunk's advice is about
        10), resized by doubling as fragments are added."""
        if self.hash_cell > 0 and self.n_shapes * 10 > self._hash_count:
            self._hash_count = max(1000, 20 * self.n_shapes)
            self.space.use_spatial_hash(self.hash_cell, self._hash_count)

    # --- stepping -----------------------------------------------------------------------------
    def set_timestep(self, dt: float, bias: float, damping: float):
        """Time step, overlap fraction corrected per step, velocity fraction lost per step."""
        self.dt = float(dt)
        self.space.collision_bias, self.space.damping = step_rates(self.dt, bias, damping, strict=False)

    @property
    def gravity(self) -> tuple:
        """The space's gravity (internal acceleration, (gx, gy))."""
        return tuple(self.space.gravity)

    @gravity.setter
    def gravity(self, g):
        self.space.gravity = (float(g[0]), float(g[1]))

    def step(self, n: int = 1, stress: float | None = None):
        """n steps; stress: the piston's applied vertical stress (downward force / width)."""
        if stress is not None:
            self.piston_force = -float(stress) * self.width
        if self._fresh:
            self.uncover()
        piston, f, space, dt = self.piston, self.piston_force, self.space, self.dt
        for _ in range(n):
            if piston is not None:
                piston.force = (0.0, f)
            space.step(dt)
        self.steps += n
        for hook in self.step_hooks:
            hook(self)

    # --- batch reads --------------------------------------------------------------------------
    def arbiters(self) -> ArbiterData:
        """Touching arbiters of the last step, read in one batch call (`arbiters.read_arbiters`)."""
        return read_arbiters(self.space, self._buf)

    def contact_keys(self) -> dict:
        """pymunk body id → the stable key contacts are ordered and summed by: a grain's gid, the
        piston PISTON_KEY, the box STATIC_KEY."""
        keys = {g.body.id: g.gid for g in self.grains.values()}
        if self.piston is not None:
            keys[self.piston.id] = PISTON_KEY
        keys[self.space.static_body.id] = STATIC_KEY
        return keys

    def averaged_contacts(self, n: int, stress: float | None = None, points: str = "balanced") -> dict:
        """Step n times and average each pair's force over those steps (impulse sum / (n dt)).

        One pair (a neighbour, the box or the piston) is one contact: its resultant force, applied
        at the point of its contact-point span that keeps the grain in moment balance, on the
        grain's outline, with the widest patch centred there inside the span (`loads.body_loads`;
        points="mid": the mean of the span, the read before). Returns dict gid -> (points (k,2),
        forces (k,2), widths (k,)) in the grain's body frame (internal units); forces act ON the
        grain.
        """
        steps = []
        for _ in range(n):
            self.step(1, stress)
            steps.append(self.arbiters())
        if not any(len(a.ids) for a in steps):
            return {}
        grains, pos, ang, _, _ = self.grain_state()
        return body_loads(pair_loads(steps, self.dt, self.contact_keys()), [g.gid for g in grains], pos, ang,
                          outlines={g.gid: g.vertices for g in grains}, points=points)

    def bodies(self):
        """(ids (n,), position (n,2), angle (n,), velocity (n,2), angular_velocity (n,)) of all
        dynamic bodies, piston included."""
        return read_bodies(self.space, self._bbuf)

    def grain_state(self):
        """Grains in a fixed order with their batch state: (grains list, pos, angle, vel, omega)."""
        ids, pos, ang, vel, om = self.bodies()
        index = {int(i): k for k, i in enumerate(ids)}
        grains = list(self.grains.values())
        sel = np.array([index[g.body.id] for g in grains], dtype=int)
        return grains, pos[sel], ang[sel], vel[sel], om[sel]

    def kinetic_energy(self, include_piston: bool = True) -> float:
        """Σ ½ m v² + ½ I ω² of the grains (and the piston's ½ m v²), internal units."""
        ke = kinetic_energy(g.body for g in self.grains.values())
        if include_piston and self.piston is not None:
            ke += 0.5 * self.piston.mass * self.piston.velocity.dot(self.piston.velocity)
        return ke

    def solid_area(self) -> float:
        return math.fsum(g.area for g in self.grains.values())

    def box_area(self) -> float:
        return self.width * self.piston_y

    def void_ratio(self) -> float:
        """e = (A_box − A_solid) / A_solid of the sample below the piston (analysis.void_ratio)."""
        return void_ratio(self.box_area(), self.solid_area())

    def kinetic_ratio(self, stress: float) -> float:
        """2 KE / (M σ/ρ): the mean squared speed over the squared stress-wave-speed scale (ρ = 1,
        mass = area), the quasi-static measure of the relaxation."""
        return 2 * self.kinetic_energy() / (self.solid_area() * stress)

    def unbalanced_ratio(self) -> float:
        """Mean |net contact force| on the grains / mean |contact force| (inf without contacts)."""
        arb = self.arbiters()
        if len(arb.ids) == 0:
            return math.inf
        ids = np.concatenate([arb.ids[:, 0], arb.ids[:, 1]])
        f = np.concatenate([arb.impulse, -arb.impulse]) / self.dt
        order = np.lexsort((f[:, 1], f[:, 0], ids))       # address-independent summation order
        ids, f = ids[order], f[order]
        uniq, inv = np.unique(ids, return_inverse=True)
        net = np.zeros((len(uniq), 2))
        np.add.at(net, inv, f)
        grain_ids = np.array(list(self.grains.keys()), dtype=np.uintp)
        is_grain = np.isin(uniq, grain_ids)
        mean_contact = np.mean(np.sort(np.hypot(arb.impulse[:, 0], arb.impulse[:, 1]))) / self.dt
        if mean_contact <= 0:
            return math.inf
        # grains with no contact at all are unbalanced by definition only if they move; ignore
        return float(np.mean(np.hypot(net[is_grain, 0], net[is_grain, 1])) / mean_contact)

    def world_polygons(self):
        """Grains' polygons in world coordinates (list of (k,2)) and their generations."""
        polys, gens = [], []
        for g in self.grains.values():
            b = g.body
            polys.append(g.vertices @ rotation(b.angle).T + np.array(b.position))
            gens.append(g.generation)
        return polys, gens
