"""Random convex polygon grains and their deposition under gravity into the box."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granbreak.geometry import rotation
from granbreak.replacement import polygon_mass_properties


def random_grain(rng: np.random.Generator, d: float, n_vertices: int, aspect: float) -> np.ndarray:
    """A convex CCW polygon with n_vertices on an ellipse of axis ratio `aspect`, randomly
    rotated, centroid at the origin, area exactly π d²/4 (d the area-equivalent diameter)."""
    n = int(n_vertices)
    theta = 2 * np.pi * (np.arange(n) + 0.7 * rng.random(n)) / n     # sorted, gaps > 0.3·2π/n
    a, b = math.sqrt(aspect), 1 / math.sqrt(aspect)
    v = np.column_stack([a * np.cos(theta), b * np.sin(theta)])
    phi = rng.random() * 2 * np.pi
    v = v @ rotation(phi).T
    area, cen, _ = polygon_mass_properties(v)
    v = (v - cen) * math.sqrt(math.pi * d * d / 4 / area)
    return v


@dataclass
class Packing:
    """A settled packing in internal units: width, polygons (body frame, centroid origin),
    positions (n,2), angles (n,), top (highest grain point)."""

    width: float
    polygons: list
    positions: np.ndarray
    angles: np.ndarray
    top: float


def grain_shapes(rng, n: int, d_small: float, d_large: float, nv_min: int, nv_max: int,
                 aspect_max: float) -> list[np.ndarray]:
    """n random grains, d uniform in [d_small, d_large] (same units as the d's)."""
    ds = rng.uniform(d_small, d_large, n)
    nvs = rng.integers(nv_min, nv_max + 1, n)
    aspects = rng.uniform(1.0, aspect_max, n)
    return [random_grain(rng, d, k, a) for d, k, a in zip(ds, nvs, aspects)]


def auto_width(polygons, void_ratio: float = 0.35) -> float:
    """Width of a square sample holding these polygons at the given void ratio."""
    solid = sum(polygon_mass_properties(p)[0] for p in polygons)
    return math.sqrt(solid * (1 + void_ratio))


def deposit(world_factory, polygons, width: float, rng, steps: int, dt: float, bias: float,
            damping: float, tol: float = 1e-6) -> Packing:
    """Drop the polygons from a loose grid into the box under gravity and let them settle.

    world_factory(wall_height) -> World. Gravity is chosen so that the self-weight stress at the
    bottom is about one internal stress unit. Returns the settled Packing.
    """
    cell = 1.1 * max(np.max(np.hypot(p[:, 0], p[:, 1])) for p in polygons)   # circumradius
    ncol = max(1, int(width // (2 * cell)))
    nrow = math.ceil(len(polygons) / ncol)
    height = nrow * 2 * cell + 1.0
    world = world_factory(2 * height + 10)
    order = rng.permutation(len(polygons))
    for k, i in enumerate(order):
        r, c = divmod(k, ncol)
        x = (c + 0.5) * width / ncol + rng.uniform(-0.1, 0.1) * cell
        y = (r + 0.5) * 2 * cell
        world.add_grain(polygons[i], (x, y), angle=0.0)
    solid = world.solid_area()
    world.gravity = (0.0, -width / solid)               # ρ g H ≈ 1 at the bottom
    world.set_timestep(dt, bias, damping)
    mass = solid
    for _ in range(steps // 50):
        world.step(50)
        ke = world.kinetic_energy(include_piston=False)
        if ke / mass < tol:
            break
    world.gravity = (0.0, 0.0)
    grains, pos, ang, _, _ = world.grain_state()
    polys = [g.vertices for g in grains]
    top = max(pos[k, 1] + float(np.max(_rotated_y(g.vertices, a)))
              for k, (g, a) in enumerate(zip(grains, ang)))
    return Packing(width=width, polygons=polys, positions=pos, angles=ang, top=top)


def _rotated_y(v: np.ndarray, angle: float) -> np.ndarray:
    return v[:, 0] * math.sin(angle) + v[:, 1] * math.cos(angle)
