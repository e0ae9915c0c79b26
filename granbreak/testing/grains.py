"""Seeded packing-like test grains with equilibrated contacts, shared by the tests and benchmarks.

A packing grain: 5–10 vertices on an ellipse of aspect ≤ 1.5, area-equivalent diameter ~1.5 mm,
loaded by contacts with widths of 2–25 % of d (what pymunk's corner and edge contacts give),
forces mostly compressive with tangential parts, projected onto force and moment equilibrium.
Variants: non-convex pieces (a wedge cut out of a grain), slivers of aspect 3, and finely sampled
smooth outlines (ellipses and discs of hundreds of vertices).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from granbreak.bem import resultant_matrix
from granbreak.geometry import Boundary, as_polygon, centroid, equivalent_diameter
from granbreak.records import Contact

D_GRAIN = 1.5e-3     # area-equivalent diameter of a packing grain [m]
KINDS = ("packing", "nonconvex", "sliver", "smooth")


@dataclass
class Case:
    """One test grain: vertices (n,2) CCW [m], contacts (equilibrated, explicit widths), a name."""

    name: str
    vertices: np.ndarray
    contacts: list


def ellipse_polygon(n: int, aspect: float, d: float = D_GRAIN, rng=None, jitter: float = 0.0,
                    rotation: float = 0.0) -> np.ndarray:
    """n vertices on an ellipse of axis ratio `aspect` (≥ 1) and area-equivalent diameter d (of the
    ellipse); vertex angles spread uniformly, each moved by up to `jitter` of the spacing."""
    t = 2 * np.pi * np.arange(n) / n
    if jitter:
        t = t + jitter * (2 * np.pi / n) * rng.uniform(-0.5, 0.5, n)
    a = 0.5 * d * np.sqrt(aspect)
    b = 0.5 * d / np.sqrt(aspect)
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = np.cos(rotation), np.sin(rotation)
    return np.column_stack([c * x - s * y, s * x + c * y])


def equilibrate(vertices, points, forces) -> np.ndarray:
    """Nearest (least-squares) forces (K,2) at points (K,2) in force and moment equilibrium."""
    ell = Boundary(np.asarray(vertices, float)).perimeter / (2 * np.pi)
    C = resultant_matrix((np.asarray(points, float) - centroid(vertices)) / ell)
    f = np.asarray(forces, float).reshape(-1)
    return (f - C.T @ np.linalg.lstsq(C @ C.T, C @ f, rcond=None)[0]).reshape(-1, 2)


def random_contacts(vertices, k: int, rng, width=(0.02, 0.25), friction: float = 0.4,
                    corner_share: float = 0.3, force: float = 1.0, tries: int = 200) -> list:
    """k contacts at random boundary points (a share of them on vertices, as pymunk corner contacts),
    widths uniform in `width` × d, widths clear of each other, forces pressing inward with a
    tangential part up to `friction` of the normal one, projected onto equilibrium; after the
    projection every force still presses (normal part ≥ 20 % of its size)."""
    v = as_polygon(vertices)
    bd = Boundary(v)
    d = equivalent_diameter(v)
    P = bd.perimeter
    for _ in range(tries):
        w = rng.uniform(*width, k) * d
        s = rng.uniform(0, P, k)
        on_vertex = rng.uniform(size=k) < corner_share
        s[on_vertex] = bd.s_vertex[rng.integers(0, len(v), np.count_nonzero(on_vertex))]
        order = np.argsort(s)
        gaps = np.mod(np.diff(np.append(s[order], s[order[0]] + P)), P)
        if k > 1 and np.any(gaps < 0.5 * (w[order] + np.roll(w[order], -1)) + 0.02 * d):
            continue
        pts = bd.point(s)
        normals = _outward_normals(bd, s, 0.25 * w)
        tangents = np.column_stack([-normals[:, 1], normals[:, 0]])
        mag = force * rng.uniform(0.5, 1.5, k)
        f = -mag[:, None] * normals + (friction * mag * rng.uniform(-1, 1, k))[:, None] * tangents
        f = equilibrate(v, pts, f)
        fn = -np.einsum("ij,ij->i", f, normals)
        if np.all(fn >= 0.2 * np.linalg.norm(f, axis=1)) and np.all(np.linalg.norm(f, axis=1) > 0.05 * force):
            return [Contact(tuple(p), tuple(fk), width=float(wk)) for p, fk, wk in zip(pts, f, w)]
    raise RuntimeError(f"no admissible set of {k} contacts found in {tries} tries.")


def _outward_normals(bd: Boundary, s, half: np.ndarray) -> np.ndarray:
    """Outward unit normals of the boundary chord over [s − half, s + half] (a corner's bisector)."""
    a, b = bd.point(s - half), bd.point(s + half)
    t = b - a
    n = np.column_stack([t[:, 1], -t[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def grain(kind: str, rng) -> np.ndarray:
    """Vertices of one random grain of the given kind (see KINDS)."""
    if kind == "packing":
        return ellipse_polygon(int(rng.integers(5, 11)), rng.uniform(1.0, 1.5), rng=rng, jitter=0.6,
                               rotation=rng.uniform(0, np.pi))
    if kind == "sliver":
        return ellipse_polygon(int(rng.integers(6, 11)), 3.0, rng=rng, jitter=0.4, rotation=rng.uniform(0, np.pi))
    if kind == "smooth":
        n = int(rng.choice([128, 256, 400]))
        return ellipse_polygon(n, rng.choice([1.0, rng.uniform(1.0, 3.0)]), rotation=rng.uniform(0, np.pi))
    if kind == "nonconvex":               # a grain with a wedge cut out of it: one reflex vertex
        v = ellipse_polygon(int(rng.integers(7, 11)), rng.uniform(1.0, 1.5), rng=rng, jitter=0.4,
                            rotation=rng.uniform(0, np.pi))
        c = centroid(v)
        phi = rng.uniform(0, 2 * np.pi)
        half = rng.uniform(0.3, 0.6)
        tip = c + 0.15 * D_GRAIN * np.array([np.cos(phi), np.sin(phi)])
        far = 2 * D_GRAIN
        wedge = shapely.Polygon([tip, tip + far * np.array([np.cos(phi - half), np.sin(phi - half)]),
                                 tip + far * np.array([np.cos(phi + half), np.sin(phi + half)])])
        piece = shapely.Polygon(v).difference(wedge)
        piece = max(shapely.get_parts(piece), key=lambda p: p.area)
        return as_polygon(np.asarray(piece.exterior.coords)[:-1])
    raise ValueError(f"kind must be one of {KINDS}, got {kind!r}.")


def cases(n: int, seed: int = 0, kinds=("packing",), contacts=(3, 4, 5)) -> list[Case]:
    """n seeded cases cycling through `kinds` and contact counts `contacts`."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        k = contacts[(i // len(kinds)) % len(contacts)]
        for _ in range(50):
            v = grain(kind, rng)
            try:
                out.append(Case(f"{kind}{i}-k{k}", v, random_contacts(v, k, rng)))
                break
            except RuntimeError:
                continue
    return out


SUITE = (("packing", (3, 4, 5), 12), ("packing", (2, 6), 4), ("nonconvex", (2, 3, 4, 5), 4),
         ("sliver", (2, 3, 4, 5), 4), ("smooth", (2, 3, 4, 5), 4))


def suite(seed: int = 0, scale: float = 1.0) -> list[Case]:
    """The resolution suite: SUITE's groups (kind, contact counts, how many), each seeded from
    `seed`; `scale` < 1 takes that share of each group (at least one case)."""
    out = []
    for g, (kind, ks, n) in enumerate(SUITE):
        out += cases(max(1, round(scale * n)), seed=1000 * seed + g, kinds=(kind,), contacts=ks)
    return out
