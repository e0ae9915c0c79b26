"""Samples of the energy landscape inside a particle (ψ itself, Eq. 3, is granbreak.psi), its
gradient and Hessian, and the ridge direction (Eq. 8)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from granbreak.geometry import points_inside
from granbreak.psi import psi

MIN_SAMPLES = 8         # a grain too thin for this many samples of its grid is refused
MIN_GRID = 8            # sample spacings across a particle, at least


@dataclass
class Grid:
    """Structured samples inside a particle: points (M,2) on a square grid of spacing h [m].

    ij (M,2) are their grid indices, table maps grid indices to sample numbers (−1: none), and
    (indptr, indices) is the 8-neighbour graph as CSR.
    """

    points: np.ndarray
    h: float
    origin: np.ndarray
    ij: np.ndarray
    table: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray

    def derivatives(self, values):
        """Gradient (M,2) and Hessian (M,2,2) of sampled values by finite differences.

        Central where both neighbours exist; at the edge of the samples the Hessian is taken from
        the nearest sample that has it and the one-sided gradient is corrected with it (both exact
        for a quadratic).
        """
        return _derivatives(np.ascontiguousarray(values, dtype=float), self.ij, self.table, self.indptr,
                            self.indices, self.h)

    def interpolate(self, field, x):
        """Bilinear interpolation of a per-sample field at x (2,); None outside the samples."""
        f = (np.asarray(x) - self.origin) / self.h
        i0, j0 = int(np.floor(f[0])), int(np.floor(f[1]))
        a, b = f[0] - i0, f[1] - j0
        acc, wsum = 0.0, 0.0
        for di, dj, w in ((0, 0, (1 - a) * (1 - b)), (1, 0, a * (1 - b)), (0, 1, (1 - a) * b), (1, 1, a * b)):
            i, j = i0 + di, j0 + dj
            if 0 <= i < self.table.shape[0] and 0 <= j < self.table.shape[1] and self.table[i, j] >= 0:
                acc = acc + w * field[self.table[i, j]]
                wsum += w
        return acc / wsum if wsum > 0.25 else None


@njit(cache=True)
def _at(values, table, i, j):
    """Value at grid index (i, j); NaN where there is no sample."""
    if 0 <= i < table.shape[0] and 0 <= j < table.shape[1] and table[i, j] >= 0:
        return values[table[i, j]]
    return np.nan


@njit(cache=True)
def _incomplete(hess, k):
    """Whether sample k's Hessian still has a NaN entry (hess[k, 1, 0] is hess[k, 0, 1])."""
    return np.isnan(hess[k, 0, 0]) or np.isnan(hess[k, 1, 1]) or np.isnan(hess[k, 0, 1])


@njit(cache=True)
def _derivatives(values, ij, table, indptr, indices, h):
    M = values.size
    hess = np.empty((M, 2, 2))
    side = np.empty((M, 4))                       # values at +x, −x, +y, −y (NaN: none)
    for k in range(M):
        i, j = ij[k, 0], ij[k, 1]
        c = values[k]
        xp, xm = _at(values, table, i + 1, j), _at(values, table, i - 1, j)
        yp, ym = _at(values, table, i, j + 1), _at(values, table, i, j - 1)
        side[k, 0], side[k, 1], side[k, 2], side[k, 3] = xp, xm, yp, ym
        hess[k, 0, 0] = (xp - 2.0 * c + xm) / (h * h)
        hess[k, 1, 1] = (yp - 2.0 * c + ym) / (h * h)
        hxy = (_at(values, table, i + 1, j + 1) - _at(values, table, i + 1, j - 1)
               - _at(values, table, i - 1, j + 1) + _at(values, table, i - 1, j - 1)) / (4.0 * h * h)
        hess[k, 0, 1] = hxy
        hess[k, 1, 0] = hxy
    missing = np.zeros(M, dtype=np.bool_)
    for k in range(M):
        missing[k] = _incomplete(hess, k)
    edge = np.flatnonzero(missing)
    taken = np.empty((edge.size, 2, 2))
    for _ in range(3):                            # edge samples take a neighbour's Hessian
        left = False
        for n in range(edge.size):
            left |= _incomplete(hess, edge[n])
        if not left:
            break
        for slot in range(8):                     # (each pass reads the Hessians before it)
            for n in range(edge.size):
                k = edge[n]
                src = indices[indptr[k] + slot] if slot < indptr[k + 1] - indptr[k] else k
                for a in range(2):
                    for b in range(2):
                        v = hess[k, a, b]
                        taken[n, a, b] = hess[src, a, b] if v != v else v
            for n in range(edge.size):
                hess[edge[n]] = taken[n]
    for n in range(edge.size):
        for a in range(2):
            for b in range(2):
                if hess[edge[n], a, b] != hess[edge[n], a, b]:
                    hess[edge[n], a, b] = 0.0
    grad = np.zeros((M, 2))
    for k in range(M):
        c = values[k]
        for d in range(2):
            p, m, curv = side[k, 2 * d], side[k, 2 * d + 1], hess[k, d, d]
            if np.isnan(p) and np.isnan(m):
                g = 0.0
            elif np.isnan(p):
                g = (c - m) / h + 0.5 * h * curv
            elif np.isnan(m):
                g = (p - c) / h - 0.5 * h * curv
            else:
                g = 0.5 * (p - m) / h
            grad[k, d] = g
    return grad, hess


def sample_grid(vertices: np.ndarray, n: int = 32) -> Grid:
    """Structured sample points inside a polygon, kept half a spacing clear of the boundary.

    `n` is the number of spacings across the area-equivalent diameter.
    """
    import shapely

    poly = shapely.Polygon(vertices)
    h = np.sqrt(4.0 * poly.area / np.pi) / n
    inner = poly.buffer(-0.5 * h)
    if inner.is_empty:
        inner = poly.buffer(-0.1 * h)
    x0, y0, x1, y1 = poly.bounds
    c = np.asarray(poly.centroid.coords[0])
    i_lo, j_lo = np.floor((x0 - c[0]) / h), np.floor((y0 - c[1]) / h)
    ix = np.arange(i_lo, np.ceil((x1 - c[0]) / h) + 1)
    iy = np.arange(j_lo, np.ceil((y1 - c[1]) / h) + 1)
    X, Y = np.meshgrid(c[0] + ix * h, c[1] + iy * h, indexing="ij")
    inside = shapely.contains_xy(inner, X, Y)
    table = -np.ones(X.shape, dtype=np.int64)
    table[inside] = np.arange(np.count_nonzero(inside))
    pts = np.column_stack([X[inside], Y[inside]])
    I, J = np.nonzero(inside)
    nbr = []
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)):
        a, b = I + di, J + dj
        ok = (a >= 0) & (a < X.shape[0]) & (b >= 0) & (b < X.shape[1])
        k = np.full(len(I), -1)
        k[ok] = table[a[ok], b[ok]]
        nbr.append(k)
    nbr = np.column_stack(nbr)
    indptr = np.concatenate([[0], np.cumsum((nbr >= 0).sum(axis=1))])
    origin = np.array([c[0] + ix[0] * h, c[1] + iy[0] * h])
    return Grid(pts, h, origin, np.column_stack([I, J]), table, indptr, nbr[nbr >= 0].astype(np.int64))


def check_grid(grid) -> int:
    """The sample spacings across a particle as an int (at least MIN_GRID)."""
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)):
        raise TypeError(f"grid must be an integer number of sample spacings, got {grid!r}.")
    if int(grid) < MIN_GRID:
        raise ValueError(f"grid must be at least {MIN_GRID} sample spacings across a particle, got {grid}.")
    return int(grid)


def enough_samples(grid: Grid, n: int) -> Grid:
    """The grid, when it has MIN_SAMPLES samples or more (n: the spacings it was built with)."""
    if len(grid.points) < MIN_SAMPLES:
        raise ValueError(f"vertices: the grain is too thin for its sample grid ({len(grid.points)} samples inside "
                         f"at grid={n}; at least {MIN_SAMPLES}): a degenerate sliver, or raise grid.")
    return grid


def psi_field(analysis, v: np.ndarray, nu: float, plane: str):
    """ψ at points (k,2) of a solved particle (a bem.Analysis of outline v), NaN at those not
    strictly inside it (predict=True: 0 at those inside, without evaluating ψ)."""
    outline = analysis.op.outline_of(v)[0] or v

    def field(x, predict=False):
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 2)
        out = np.full(len(x), np.nan)
        inside = points_inside(outline, x) & np.all(np.isfinite(x), axis=1)
        if predict:
            out[inside] = 0.0
        elif inside.any():
            out[inside] = psi(analysis.stress(np.ascontiguousarray(x[inside]), checked=True), nu, plane)
        return out
    return field


def local_quadratic(points, values, centre, radius):
    """Least-squares quadratic ψ ≈ a + g·x + ½ xᵀHx around `centre`: (value, gradient (2,), Hessian (2,2))."""
    d = points - centre
    sel = np.einsum("ij,ij->i", d, d) <= radius**2
    x, y = d[sel, 0], d[sel, 1]
    A = np.column_stack([np.ones_like(x), x, y, 0.5 * x * x, x * y, 0.5 * y * y])
    if len(x) < 6:
        raise ValueError("too few samples for a local quadratic fit")
    coef = np.linalg.lstsq(A, values[sel], rcond=None)[0]
    return coef[0], coef[1:3], np.array([[coef[3], coef[4]], [coef[4], coef[5]]])


def ridge_direction(hessian: np.ndarray) -> np.ndarray:
    """Eq. 8: direction u of the Hessian eigenvector with the largest |eigenvalue| (across the ridge)."""
    return np.array(_ridge_direction(hessian[0, 0], hessian[0, 1], hessian[1, 1]))


@njit(cache=True)
def _ridge_direction(a, b, d):
    if b == 0.0:
        return (1.0, 0.0) if abs(a) >= abs(d) else (0.0, 1.0)
    mean, rad = 0.5 * (a + d), np.hypot(0.5 * (a - d), b)
    lam = mean + rad if abs(mean + rad) >= abs(mean - rad) else mean - rad
    norm = np.hypot(b, lam - a)
    return b / norm, (lam - a) / norm


def trace_ridge(grid: Grid, grad, hess, start, target, stop: float, heading=None,
                steer: float = np.cos(np.deg2rad(60))):
    """Polyline from `start` along the ridge of ψ (Eq. 8) until within `stop` of `target`.

    Each step of h/2 goes along the ridge (perpendicular to u), corrected onto ∂ψ/∂u = 0 with the
    local quadratic model; where the ridge turns more than 60° away from the target, or leaves
    the samples, the step heads for the target. Ends at `target`.
    """
    start, target = np.asarray(start, float), np.asarray(target, float)
    heading = target - start if heading is None else np.asarray(heading, float)
    return _trace_ridge(grid.table, grid.origin, grid.h, np.ascontiguousarray(grad, dtype=float),
                        np.ascontiguousarray(hess, dtype=float), start, target, float(stop), heading, float(steer))


@njit(cache=True)
def _interpolate(table, origin, h, grad, hess, x, y):
    """Bilinear gradient and Hessian at (x, y), as `Grid.interpolate`; ok False outside the samples."""
    fx, fy = (x - origin[0]) / h, (y - origin[1]) / h
    i0, j0 = int(np.floor(fx)), int(np.floor(fy))
    a, b = fx - i0, fy - j0
    g = np.zeros(2)
    H = np.zeros((2, 2))
    wsum = 0.0
    for di in range(2):
        for dj in range(2):
            i, j = i0 + di, j0 + dj
            if 0 <= i < table.shape[0] and 0 <= j < table.shape[1] and table[i, j] >= 0:
                w = (a if di else 1.0 - a) * (b if dj else 1.0 - b)
                k = table[i, j]
                g += w * grad[k]
                H += w * hess[k]
                wsum += w
    if wsum <= 0.25:
        return False, g, H
    return True, g / wsum, H / wsum


@njit(cache=True)
def _trace_ridge(table, origin, h, grad, hess, start, target, stop, heading, steer):
    step = 0.5 * h
    n_max = int(4.0 * np.hypot(target[0] - start[0], target[1] - start[1]) / step) + 4
    path = np.empty((n_max + 2, 2))
    path[0] = start
    n = 1
    x, y = start[0], start[1]
    hx, hy = heading[0], heading[1]
    for _ in range(n_max):
        tox, toy = target[0] - x, target[1] - y
        dist = np.hypot(tox, toy)
        if dist <= max(stop, step):
            break
        tox, toy = tox / dist, toy / dist
        ok, g, H = _interpolate(table, origin, h, grad, hess, x, y)
        tx, ty, ux, uy, c = tox, toy, tox, toy, 0.0
        if ok:
            ux, uy = _ridge_direction(H[0, 0], H[0, 1], H[1, 1])
            tx, ty = -uy, ux
            if tx * hx + ty * hy < 0.0:
                tx, ty = -tx, -ty
            uHu = ux * (H[0, 0] * ux + H[0, 1] * uy) + uy * (H[1, 0] * ux + H[1, 1] * uy)
            if uHu < 0.0:
                uHt = ux * (H[0, 0] * tx + H[0, 1] * ty) + uy * (H[1, 0] * tx + H[1, 1] * ty)
                c = min(max(-(ux * g[0] + uy * g[1] + step * uHt) / uHu, -step), step)
            if tx * tox + ty * toy < steer:
                tx, ty, c = tox, toy, 0.0
        nx, ny = x + step * tx + c * ux, y + step * ty + c * uy
        hx, hy = nx - x, ny - y
        path[n, 0], path[n, 1] = nx, ny
        n += 1
        x, y = nx, ny
    path[n] = target
    return path[:n + 1]
