"""DEM contacts → the breakage model's contacts: on the boundary, distinct, non-overlapping.

pymunk contact points (averaged over steps, merged per arbiter) sit near but not exactly on a
grain's boundary, two neighbours may touch the same corner, and an arbiter's width may reach into
the next contact's. The model wants contacts on the boundary whose load intervals do not overlap;
these helpers make that so without changing the resultant force or moment much, with the core's
`granbreak.contacts.prepare` (the same clean-up BreakageModel.check applies to any input).
"""
from __future__ import annotations

import numpy as np

from granbreak.contacts import prepare
from granbreak.geometry import Boundary
from granbreak.records import Contact


def project_to_boundary(vertices: np.ndarray, points: np.ndarray):
    """Nearest boundary points (k,2) to `points` (k,2), and their arc length s (k,) from vertex 0."""
    b = Boundary(np.asarray(vertices, dtype=float))
    s, _ = b.project_many(np.asarray(points, dtype=float).reshape(-1, 2))
    return b.point(s), s


def sanitize(vertices, points, forces, widths):
    """Contacts ready for the model, in the grain's body frame: `granbreak.contacts.prepare` on arrays
    (every point projected, however far).

    points (k,2), forces (k,2), widths (k,) (0: the model's default). Points are projected on the
    boundary; where two load intervals would overlap, the boundary between them is shared
    (granbreak.contacts.prepare). Returns (points, forces, widths), every width explicit.
    """
    forces = np.asarray(forces, dtype=float).reshape(-1, 2)
    widths = np.asarray(widths, dtype=float).reshape(-1)
    if len(forces) == 0:
        return np.zeros((0, 2)), forces, widths
    raw = [Contact(p, f, float(w) if w > 0 else None)
           for p, f, w in zip(np.asarray(points, dtype=float).reshape(-1, 2), forces, widths)]
    # no distance limit: a point averaged over several steps and over an arbiter's contact points can
    # lie well inside a grain (0.19 d_eq seen in oedometer_small); it is still that contact
    ready = prepare(vertices, raw, tolerance=np.inf, deep=np.inf)
    return (np.array([c.point for c in ready]), np.array([c.force for c in ready]),
            np.array([c.width or 0.0 for c in ready]))
