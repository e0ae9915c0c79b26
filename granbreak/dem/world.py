"""The pymunk world of an oedometer: box (floor, two walls), light force-controlled piston, grains.

Internal units: lengths in units of the largest grain diameter ℓ, stresses in units of a
reference stress s, grain density 1 (mass per area). Time follows (ℓ √(ρ/s)); quasi-static
results do not depend on it. Forces are per unit thickness: an internal force F is F·s·ℓ·t N for a
grain of thickness t.

Contact forces are arbiter impulses / dt read for all arbiters at once with `pymunk.batch`. An
arbiter's total impulse acts on its body A, the opposite on body B.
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
from granbreak.replacement import convex_cover, kinetic_energy, polygon_mass_properties

# pymunk.batch writes the float fields asked for in the order its enums declare them (7.4 declares
# ANGLE before POSITION, 7.3 after), so the columns are worked out from the enum, not assumed.
_FLOAT_WIDTH = {"POSITION": 2, "ANGLE": 1, "VELOCITY": 2, "ANGULAR_VELOCITY": 1, "FORCE": 2, "TORQUE": 1,
                "TOTAL_IMPULSE": 2, "TOTAL_KE": 1, "NORMAL": 2, "POINT_A_1": 2, "POINT_B_1": 2, "DISTANCE_1": 1,
                "POINT_A_2": 2, "POINT_B_2": 2, "DISTANCE_2": 1}


@dataclass(frozen=True)
class Units:
    """Internal units of a World in physical ones: length ℓ [m], stress s [Pa], grain thickness t [m]."""

    length: float
    stress: float
    thickness: float

    def force(self, f_int):
        """Internal force (per unit thickness) → N for the grain thickness."""
        return f_int * self.stress * self.length * self.thickness

    def energy(self, e_int):
        """Internal energy (per unit thickness) → J for the grain thickness."""
        return e_int * self.stress * self.length ** 2 * self.thickness


def _columns(enum, fields) -> dict:
    """name -> slice of the float columns pymunk.batch writes for `fields` (a flag of `enum`)."""
    out, at = {}, 0
    for member in enum:
        if member & fields and member.name in _FLOAT_WIDTH:
            out[member.name] = slice(at, at + _FLOAT_WIDTH[member.name])
            at += _FLOAT_WIDTH[member.name]
    return out


_AF = pb.ArbiterFields
ARBITER_FIELDS = (_AF.BODY_A_ID | _AF.BODY_B_ID | _AF.TOTAL_IMPULSE | _AF.CONTACT_COUNT
                  | _AF.POINT_A_1 | _AF.POINT_B_1 | _AF.POINT_A_2 | _AF.POINT_B_2)
_ACOL = _columns(_AF, ARBITER_FIELDS)
_N_FLOAT = sum(c.stop - c.start for c in _ACOL.values())
_BF = pb.BodyFields
BODY_FIELDS = _BF.BODY_ID | _BF.POSITION | _BF.ANGLE | _BF.VELOCITY | _BF.ANGULAR_VELOCITY
_BCOL = _columns(_BF, BODY_FIELDS)
BOX_GROUP = 1       # walls and piston do not collide with each other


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


@dataclass
class ArbiterData:
    """All touching arbiters of one step: ids (n,2) body A/B ids, impulse (n,2) on A,
    point_a (n,2,2) and point_b (n,2,2) the contact points on A and on B (second = first when the
    arbiter has one point), count (n,)."""

    ids: np.ndarray
    impulse: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    count: np.ndarray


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
    critical time step (∝ d √ρ) is that of a grain of diameter d_scale (internal length).
    """

    def __init__(self, width: float, wall_height: float, friction: float = 0.5,
                 wall_friction: float = 0.0, slop: float = 0.005, iterations: int = 20,
                 shape_tolerance: float = 0.0, hull_tolerance: float = 0.0, hash_cell: float = 0.0,
                 d_scale: float = 0.0):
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
        shapes = []
        for piece in convex_cover(self.collision_polygon(v), self.hull_tolerance) if pieces is None else pieces:
            s = pymunk.Poly(body, [tuple(p) for p in piece])
            s.friction = self.grain_friction
            s.elasticity = 0.0
            shapes.append(s)
        self.space.add(body, *shapes)
        self.n_shapes += len(shapes)
        self._size_hash()
        g = Grain(gid=self.next_gid, body=body, vertices=v, area=float(mass), generation=generation,
                  eps=float(eps), parent=parent, shapes=shapes)
        self.next_gid += 1
        self.grains[body.id] = g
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
        self.space.collision_bias = (1.0 - bias) ** (1.0 / dt)
        self.space.damping = (1.0 - damping) ** (1.0 / dt)

    def step(self, n: int = 1, stress: float | None = None):
        """n steps; stress: the piston's applied vertical stress (downward force / width)."""
        if stress is not None:
            self.piston_force = -float(stress) * self.width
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
        """Touching arbiters of the last step, read in one batch call."""
        buf = self._buf
        buf.clear()
        pb.get_space_arbiters(self.space, ARBITER_FIELDS, buf)
        ints = np.frombuffer(buf.int_buf(), dtype=np.uintp).reshape(-1, 3)
        fl = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, _N_FLOAT)
        keep = ints[:, 2] > 0
        ints, fl = ints[keep], fl[keep]
        count = ints[:, 2].astype(int)
        pa = np.stack([fl[:, _ACOL["POINT_A_1"]], fl[:, _ACOL["POINT_A_2"]]], axis=1)
        pb_ = np.stack([fl[:, _ACOL["POINT_B_1"]], fl[:, _ACOL["POINT_B_2"]]], axis=1)
        one = count == 1
        pa[one, 1] = pa[one, 0]
        pb_[one, 1] = pb_[one, 0]
        return ArbiterData(ids=ints[:, :2].copy(), impulse=fl[:, _ACOL["TOTAL_IMPULSE"]].copy(), point_a=pa,
                           point_b=pb_, count=count)

    def averaged_contacts(self, n: int, stress: float | None = None) -> dict:
        """Step n times and average each arbiter's force over those steps (impulse sum / (n dt)).

        One arbiter (one neighbour, wall or piston) is one contact: its resultant force, applied
        at the mean of its two contact points, with a width spanning them. Returns
        dict gid -> (points (k,2), forces (k,2), widths (k,)) in the grain's body frame
        (internal units); forces act ON the grain.
        """
        ids, imp, pa, pb_ = [], [], [], []
        for _ in range(n):
            self.step(1, stress)
            a = self.arbiters()
            ids.append(a.ids)
            imp.append(a.impulse)
            pa.append(a.point_a)
            pb_.append(a.point_b)
        ids = np.concatenate(ids)
        if len(ids) == 0:
            return {}
        imp, pa, pb_ = np.concatenate(imp), np.concatenate(pa), np.concatenate(pb_)
        # canonical pair keys from gids (piston −1, static −2), not memory addresses, so that
        # sums and orders are the same in every run; swap so that key A < key B
        grains, pos, ang, _, _ = self.grain_state()
        lookup = {g.body.id: g.gid for g in grains}
        if self.piston is not None:
            lookup[self.piston.id] = -1
        lookup[self.space.static_body.id] = -2
        known = np.array(sorted(lookup), dtype=np.uintp)
        codes = np.array([lookup[int(i)] for i in known], dtype=np.int64)
        keys = codes[np.searchsorted(known, ids)]
        swap = keys[:, 0] > keys[:, 1]
        keys[swap] = keys[swap][:, ::-1]
        imp[swap] = -imp[swap]
        pa[swap], pb_[swap] = pb_[swap], pa[swap].copy()
        # pymunk iterates its arbiter hash set in address order: sort the entries by value so
        # the sums below add in the same order in every run. By every column: entries of one pair
        # (several arbiters when a fragment's convex pieces touch one neighbour) that agree in the
        # columns sorted on but not in the others stay in address order; sorted on impulse and
        # first point only, one grain's contact differed in the last bit between two processes
        # at 1e9 Pa (and from there the whole trajectory).
        order = np.lexsort((pb_[:, 1, 1], pb_[:, 1, 0], pb_[:, 0, 1], pb_[:, 0, 0], pa[:, 1, 1],
                            pa[:, 1, 0], pa[:, 0, 1], pa[:, 0, 0], imp[:, 1], imp[:, 0],
                            keys[:, 1], keys[:, 0]))
        keys, imp, pa, pb_ = keys[order], imp[order], pa[order], pb_[order]
        pairs, inv, cnt = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inv = inv.ravel()
        force_a = np.zeros((len(pairs), 2))
        np.add.at(force_a, inv, imp)
        force_a /= n * self.dt                     # time-averaged force on body A

        def side(points):
            mid = np.zeros((len(pairs), 2))
            np.add.at(mid, inv, points.mean(axis=1))
            width = np.zeros(len(pairs))
            np.add.at(width, inv, np.hypot(*(points[:, 0] - points[:, 1]).T))
            return mid / cnt[:, None], width / cnt

        mid_a, wid_a = side(pa)
        mid_b, wid_b = side(pb_)
        body = np.concatenate([pairs[:, 0], pairs[:, 1]])
        force = np.concatenate([force_a, -force_a])
        point = np.concatenate([mid_a, mid_b])
        width = np.concatenate([wid_a, wid_b])
        index = {g.gid: k for k, g in enumerate(grains)}
        k = np.array([index.get(int(b), -1) for b in body], dtype=int)
        keep = (k >= 0) & np.any(force != 0, axis=1)
        k, force, point, width = k[keep], force[keep], point[keep], width[keep]
        c, s = np.cos(ang[k]), np.sin(ang[k])
        rel = point - pos[k]
        pt = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]])
        fb = np.column_stack([c * force[:, 0] + s * force[:, 1], -s * force[:, 0] + c * force[:, 1]])
        order = np.argsort(k, kind="stable")
        k, pt, fb, width = k[order], pt[order], fb[order], width[order]
        cuts = np.flatnonzero(np.diff(k)) + 1
        out = {}
        for ks, p_, f_, w_ in zip(np.split(k, cuts), np.split(pt, cuts), np.split(fb, cuts),
                                  np.split(width, cuts)):
            if len(ks):
                out[grains[ks[0]].gid] = (p_, f_, w_)
        return out

    def bodies(self):
        """(ids (n,), position (n,2), angle (n,), velocity (n,2), angular_velocity (n,)) of all
        dynamic bodies, piston included."""
        buf = self._bbuf
        buf.clear()
        pb.get_space_bodies(self.space, BODY_FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).copy()
        fl = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 6)
        col = lambda name: fl[:, _BCOL[name]].copy()
        return ids, col("POSITION"), col("ANGLE")[:, 0], col("VELOCITY"), col("ANGULAR_VELOCITY")[:, 0]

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
        """e = (A_box − A_solid) / A_solid of the sample below the piston."""
        solid = self.solid_area()
        return (self.box_area() - solid) / solid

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
