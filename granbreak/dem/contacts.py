"""DEM contacts → the breakage model's contacts: on the boundary, distinct, non-overlapping.

pymunk contact points (averaged over steps, merged per arbiter) sit near but not exactly on a
grain's boundary, two neighbours may touch the same corner, and an arbiter's width may reach into
the next contact's. The model wants contacts on the boundary whose load intervals do not overlap;
these helpers make that so without changing the resultant force or moment much.
"""
from __future__ import annotations

import numpy as np

from granbreak.geometry import Boundary


def project_to_boundary(vertices: np.ndarray, points: np.ndarray):
    """Nearest boundary points (k,2) to `points` (k,2), and their arc length s (k,) from vertex 0."""
    b = Boundary(np.asarray(vertices, dtype=float))
    s, _ = b.project_many(np.asarray(points, dtype=float).reshape(-1, 2))
    return b.point(s), s


def sanitize(vertices, points, forces, widths, merge: float = 0.02, fill: float = 0.9):
    """Contacts ready for the model, in the grain's body frame.

    points (k,2), forces (k,2), widths (k,) (0: the model's default). Points are projected on the
    boundary; contacts closer along the boundary than `merge` × perimeter become one (forces
    summed, at the force-weighted mean arc position); widths are then capped at `fill` × the gap
    to either neighbour so the load intervals do not overlap. Returns (points, forces, widths)
    with widths 0 meaning "the model's default".
    """
    forces = np.asarray(forces, dtype=float).reshape(-1, 2)
    widths = np.asarray(widths, dtype=float).reshape(-1)
    if len(forces) == 0:
        return np.zeros((0, 2)), forces, widths
    boundary = Boundary(np.asarray(vertices, dtype=float))
    perimeter = boundary.perimeter
    s, _ = boundary.project_many(np.asarray(points, dtype=float).reshape(-1, 2))
    order = np.argsort(s, kind="stable")
    s, forces, widths = s[order], forces[order], widths[order]
    mag = np.hypot(forces[:, 0], forces[:, 1])
    n = len(s)
    gaps = np.diff(np.append(s, s[0] + perimeter))          # gaps[i]: from i to i+1, cyclic
    big = np.flatnonzero(gaps >= merge * perimeter)
    if n == 1 or len(big) == 0:                             # one contact, or contacts all round
        idx, ss, groups = np.arange(n), s, [np.array([i]) for i in range(n)]
    else:
        idx = np.roll(np.arange(n), -((big[0] + 1) % n))    # start after a big gap
        ss = s[idx].copy()
        ss[ss < ss[0]] += perimeter                         # unwrapped, increasing
        groups = np.split(np.arange(n), np.flatnonzero(np.diff(ss) >= merge * perimeter) + 1)
    ps, fs, ws = [], [], []
    for g in groups:
        k = idx[g]
        w = mag[k] / mag[k].sum() if mag[k].sum() > 0 else np.full(len(k), 1 / len(k))
        ps.append(float(np.dot(w, ss[g])))
        fs.append(forces[k].sum(axis=0))
        lo = np.min(ss[g] - 0.5 * widths[k])
        hi = np.max(ss[g] + 0.5 * widths[k])
        ws.append(hi - lo if (len(k) > 1 or widths[k][0] > 0) else 0.0)
    s_new = np.mod(np.array(ps), perimeter)
    forces_new = np.array(fs)
    widths_new = np.array(ws)
    order = np.argsort(s_new, kind="stable")
    s_new, forces_new, widths_new = s_new[order], forces_new[order], widths_new[order]
    if len(s_new) > 1:
        gap_next = np.mod(np.roll(s_new, -1) - s_new, perimeter)
        gap_prev = np.roll(gap_next, 1)
        cap = fill * np.minimum(gap_next, gap_prev)
        widths_new = np.where(widths_new > 0, np.minimum(widths_new, cap), 0.0)
    else:
        widths_new = np.minimum(widths_new, 0.5 * perimeter)
    return boundary.point(s_new), forces_new, widths_new
