"""Plain-Python / numpy twins of the library's numba kernels, each held equal to its kernel by a test.

Slow and readable: they state what a kernel computes, and the tests and benchmarks compare against
them. The reference of `fragments.smallest_piece` is `fragments.smallest_piece_by_split`, which the
library itself uses for the lines its walk does not size.
"""
from __future__ import annotations

import numpy as np

from granbreak.criterion import tree
from granbreak.landscape import Grid


def merge_tree_reference(psi, indptr, indices, seed_mask):
    """Plain-Python twin of `criterion.merge_tree` (same tie order)."""
    order = np.argsort(-psi, kind="quicksort")
    parent = list(range(len(psi)))
    mask = [int(m) for m in seed_mask]

    def find(a):
        while parent[a] != a:
            a = parent[a]
        return a

    done = set()
    joins = []
    for v in order:
        done.add(v)
        for u in indices[indptr[v]:indptr[v + 1]]:
            if u in done and find(u) != find(v):
                ru, rv = find(u), find(v)
                if mask[ru] and mask[rv] and not (mask[ru] & mask[rv]):
                    joins.append((v, mask[ru], mask[rv]))
                parent[ru] = rv
                mask[rv] |= mask[ru]
    return joins


def tree_path_reference(tree, start, targets):
    """`criterion.tree_path` by scipy's breadth-first search."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order

    indptr, indices = tree
    n = len(indptr) - 1
    adj = csr_matrix((np.ones(len(indices)), indices, indptr), shape=(n, n))
    order, pred = breadth_first_order(adj, start, directed=False, return_predecessors=True)
    is_target = np.zeros(n, dtype=bool)
    is_target[np.asarray(targets, dtype=np.int64)] = True
    hits = order[is_target[order]]
    if hits.size == 0:
        return [start]
    path = [int(hits[0])]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    return path[::-1]


def derivatives_reference(grid: Grid, values):
    """Plain-numpy twin of `Grid.derivatives`: gradient (M,2) and Hessian (M,2,2) of the values."""
    values = np.asarray(values, dtype=float)[:grid.n_grid]
    nx, ny = grid.table.shape
    V = np.full((nx + 2, ny + 2), np.nan)
    I, J = grid.ij[:, 0] + 1, grid.ij[:, 1] + 1
    V[I, J] = values
    c, h = V[I, J], grid.h
    xp, xm, yp, ym = V[I + 1, J], V[I - 1, J], V[I, J + 1], V[I, J - 1]
    hxx = (xp - 2 * c + xm) / h**2
    hyy = (yp - 2 * c + ym) / h**2
    hxy = (V[I + 1, J + 1] - V[I + 1, J - 1] - V[I - 1, J + 1] + V[I - 1, J - 1]) / (4 * h * h)
    hess = np.stack([np.stack([hxx, hxy], -1), np.stack([hxy, hyy], -1)], -2)
    M = grid.n_grid
    nb = np.repeat(np.arange(M)[:, None], 8, axis=1)   # k-th listed neighbour, the sample itself if none
    counts = np.diff(grid.grid_indptr)
    nb[np.repeat(np.arange(M), counts), np.arange(len(grid.grid_indices)) - np.repeat(grid.grid_indptr[:-1], counts)] = \
        grid.grid_indices
    for _ in range(3):
        if not np.isnan(hess).any():
            break
        for src in nb.T:
            take = np.isnan(hess) & ~np.isnan(hess[src])
            hess[take] = hess[src][take]
    hess = np.nan_to_num(hess)

    def first(p, m, curvature):
        one_sided = np.where(np.isnan(p), (c - m) / h + 0.5 * h * curvature, (p - c) / h - 0.5 * h * curvature)
        return np.nan_to_num(np.where(np.isnan(p) | np.isnan(m), one_sided, 0.5 * (p - m) / h))

    grad = np.column_stack([first(xp, xm, hess[:, 0, 0]), first(yp, ym, hess[:, 1, 1])])
    return grad[grid.host], hess[grid.host]


def trace_ridge_reference(grid: Grid, grad, hess, start, target, stop: float, heading=None,
                          steer: float = np.cos(np.deg2rad(60))):
    """Plain-numpy twin of `landscape.trace_ridge`."""
    x = np.asarray(start, float)
    target = np.asarray(target, float)
    step = 0.5 * grid.h
    path = [x]
    heading = target - x if heading is None else np.asarray(heading, float)
    for _ in range(int(4 * np.linalg.norm(target - x) / step) + 4):
        to = target - x
        dist = np.linalg.norm(to)
        if dist <= max(stop, step):
            break
        to /= dist
        g, H = grid.interpolate(grad, x), grid.interpolate(hess, x)
        if g is None:
            t, c, u = to, 0.0, to
        else:
            w, V = np.linalg.eigh(H)
            u = V[:, np.argmax(np.abs(w))]
            t = np.array([-u[1], u[0]])
            if t @ heading < 0:
                t = -t
            uHu = u @ H @ u
            c = -(u @ g + step * (u @ H @ t)) / uHu if uHu < 0 else 0.0
            c = float(np.clip(c, -step, step))
            if t @ to < steer:
                t, c = to, 0.0
        x_new = x + step * t + c * u
        heading = x_new - x
        path.append(x_new)
        x = x_new
    path.append(target)
    return np.array(path)


def seed_masks_reference(points, h, contact_points, radius):
    """Plain-numpy twin of `criterion.seed_masks`."""
    mask = np.zeros(len(points), dtype=np.int64)
    if not len(contact_points):
        return mask
    c = np.asarray(contact_points, dtype=float).reshape(-1, 2)
    d2 = (points[:, 0, None] - c[:, 0]) ** 2 + (points[:, 1, None] - c[:, 1]) ** 2        # (M,K)
    near = d2 <= np.maximum(np.asarray(radius, dtype=float), tree.SEED_SPACINGS * h) ** 2
    empty = ~near.any(axis=0)
    near[:, empty] = d2[:, empty] == d2[:, empty].min(axis=0)             # at least the nearest sample(s)
    for k in range(len(c)):                                                 # a sample seeds its first contact
        mask[near[:, k] & (mask == 0)] |= np.int64(1) << k
    return mask


def project_many_reference(boundary, points) -> tuple[np.ndarray, np.ndarray]:
    """Plain-numpy twin of `geometry.Boundary.project_many`: arc lengths (K,) of the nearest
    boundary points and the distances (K,)."""
    closed = np.vstack([boundary.vertices, boundary.vertices[:1]])
    a, b = closed[:-1], closed[1:]
    ab = b - a
    ap = np.asarray(points, dtype=float)[:, None, :] - a[None]               # (K,n,2)
    t = np.clip(np.einsum("kij,ij->ki", ap, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    d = np.linalg.norm(ap - t[..., None] * ab[None], axis=2)
    k = np.argmin(d, axis=1)
    rows = np.arange(len(k))
    return boundary.s_vertex[k] + t[rows, k] * np.linalg.norm(ab[k], axis=1), d[rows, k]
