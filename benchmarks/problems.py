"""The loaded particles the benchmark sections time: the Brazilian disc with its exact solution, and
DEM-like grains (random convex hexagons with 3–4 equilibrated contacts)."""
from __future__ import annotations

import numpy as np

import granbreak as gb
from granbreak.testing import michell_spread

R = 1.0                                     # disc radius
NU = 0.25
SCENARIO_ELEMENTS, SCENARIO_GRID = 128, 24  # the [model] the scenarios use (BreakageModel's default)


def brazilian(w=0.01):
    """Two opposite unit forces on the disc of radius R, spread over contacts of width w."""
    return [gb.Contact((0, R), (0, -1.0), width=w), gb.Contact((0, -R), (0, 1.0), width=w)]


def michell(pts, w):
    """Exact stress (M,3) of `brazilian(w)` at pts, and (1,3) at the centre."""
    angles, forces = [np.pi / 2, -np.pi / 2], [(0, -1.0), (0, 1.0)]
    return (michell_spread(pts, angles, forces, R, w),
            michell_spread(np.zeros((1, 2)), angles, forces, R, w))


def rel_error(sigma, exact, centre):
    """Per point: max component error relative to the largest centre stress component."""
    return np.abs(sigma - exact).max(axis=1) / np.abs(centre).max()


def hexagon(rng):
    """Random convex hexagon of size ~1 (vertex radii 0.42–0.58, jittered angles)."""
    while True:
        th = (np.arange(6) + rng.uniform(-0.3, 0.3, 6)) * (np.pi / 3) + rng.uniform(0, 2 * np.pi)
        r = rng.uniform(0.42, 0.58, 6)
        v = np.column_stack([r * np.cos(th), r * np.sin(th)])
        e = np.roll(v, -1, axis=0) - v
        en = np.roll(e, -1, axis=0)
        if np.all(e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0] > 0):
            return v


def dem_grain(rng):
    """A DEM-like grain: hexagon with 3–4 contacts on distinct edges, compressive forces of
    magnitude 0.5–1.5 with some friction, projected onto force and moment equilibrium (as point
    forces; the library re-projects for the spread loads)."""
    v = hexagon(rng)
    K = int(rng.integers(3, 5))
    P, F = [], []
    for k in rng.choice(6, K, replace=False):
        a, b = v[k], v[(k + 1) % 6]
        t = (b - a) / np.linalg.norm(b - a)
        n = np.array([t[1], -t[0]])                      # outward normal of a CCW polygon
        P.append(a + rng.uniform(0.3, 0.7) * (b - a))
        F.append(-rng.uniform(0.5, 1.5) * n + rng.uniform(-0.2, 0.2) * t)
    P, F = np.array(P), np.array(F)
    C = gb.bem.resultant_matrix(P - v.mean(axis=0))
    f = F.reshape(-1)
    f = (f - C.T @ np.linalg.solve(C @ C.T, C @ f)).reshape(K, 2)
    return v, [gb.Contact(P[k], f[k]) for k in range(K)]


def good_grain(rng, material, failures):
    """A DEM grain whose landscape check runs; grains on which the library raises are skipped and
    their errors appended to `failures` (the sections report them)."""
    while True:
        v, c = dem_grain(rng)
        try:
            gb.BreakageModel(material, elements=64).check(v, c)
            return v, c
        except Exception as e:              # noqa: BLE001 — recorded and reported
            failures.append(f"{type(e).__name__}: {e}")
