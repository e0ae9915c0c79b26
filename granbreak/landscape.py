"""Samples of the energy landscape inside a particle (ψ itself, Eq. 3, is granbreak.psi), its
gradient and Hessian, and the ridge direction (Eq. 8)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from granbreak.geometry import is_convex, points_inside
from granbreak.psi import psi

MIN_SAMPLES = 8         # a grain too thin for this many samples of its grid is refused
MIN_GRID = 8            # sample spacings across a particle, at least


@dataclass
class Grid:
    """Samples inside a particle: points (M,2), the first n_grid on a square grid of spacing h [m],
    the rest a row along the outline (`sample_grid`).

    ij (n_grid,2) are the grid samples' indices, table maps grid indices to sample numbers (−1:
    none); (indptr, indices) is the graph of all samples as CSR (8 neighbours on the grid, the row's
    neighbours along the outline and on the grid); (grid_indptr, grid_indices) the 8-neighbour
    graph of the grid samples alone; host (M,) the grid sample nearest to each sample (itself on
    the grid).
    """

    points: np.ndarray
    h: float
    origin: np.ndarray
    ij: np.ndarray
    table: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    grid_indptr: np.ndarray = None
    grid_indices: np.ndarray = None
    host: np.ndarray = None

    def __post_init__(self):
        if self.grid_indptr is None:                 # the grid alone
            self.grid_indptr, self.grid_indices = self.indptr, self.indices
        if self.host is None:
            self.host = np.arange(len(self.points))

    @property
    def n_grid(self) -> int:
        return len(self.ij)

    def derivatives(self, values):
        """Gradient (M,2) and Hessian (M,2,2) of sampled values by finite differences on the grid.

        Central where both neighbours exist; at the edge of the grid the Hessian is taken from the
        nearest sample that has it and the one-sided gradient is corrected with it (both exact for a
        quadratic); a sample of the row along the outline takes its host's.
        """
        values = np.ascontiguousarray(values, dtype=float)
        grad, hess = _derivatives(values[:self.n_grid], self.ij, self.table, self.grid_indptr,
                                  self.grid_indices, self.h)
        return grad[self.host], hess[self.host]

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


SKIN = 0.25            # the outline's own samples lie this many spacings inside it (0.1: the same errors, a 50 % dearer S map)
SKIN_GRID = 32         # a grid finer than this keeps its skin: SKIN of this grid's spacing deep
THIN = 3.0             # the spacing follows a sliver's thickness down to 1/THIN of the disc's (aspect ~10)


def sample_grid(vertices: np.ndarray, n: int = 32) -> Grid:
    """Samples inside a polygon: a square grid kept half a spacing clear of the boundary, and a row
    along the outline SKIN spacings inside it — on a grid finer than SKIN_GRID, SKIN spacings of
    SKIN_GRID's, the grid's samples no nearer: the skin is a length of the grain (the joins in the
    surface layer between contacts rose with the grid as its row neared the outline: a harvested
    grain's load factor 0.74 / 0.86 / 1.13 at grids 48 / 64 / 96, 0.74–0.75 with the skin fixed).

    `n` is the number of spacings across the grain's hydraulic diameter 4A/P (the disc's diameter;
    about twice the thickness of a sliver, whose damaged domains the spacing must resolve across
    it: on a harvested sliver of aspect ~6, the load factor 9 % off at n = 32 across d_eq), but not
    below d_eq/THIN (a needle is refused as too thin, not sampled by the million). The row along the outline
    (one sample per spacing of each stretch between corners, none within half a spacing of a
    corner) joins the graph with its neighbours along the outline and the grid samples within 1.5
    spacings (no edge of the graph leaves the grain, `_crosses`): where two contacts' damaged domains
    meet in the surface layer between them, the join's level is ψ at the surface, which the grid
    alone reaches only as h/2 → 0 (on harvested DEM grains the load factor of such joins was 10 %
    off at grid 32 and 1-3 % at grid 128)."""
    import shapely
    from scipy.spatial import cKDTree

    poly = shapely.Polygon(vertices)
    d_eq, hydraulic = np.sqrt(4.0 * poly.area / np.pi), 4.0 * poly.area / poly.length
    h = max(hydraulic, d_eq / THIN) / n
    if hydraulic < 2.0 * h:                           # a needle: not two spacings thick anywhere
        return Grid(np.zeros((0, 2)), h, np.zeros(2), np.zeros((0, 2), dtype=np.int64), -np.ones((1, 1), np.int64),
                    np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64))
    depth = SKIN * h * max(n / SKIN_GRID, 1.0)        # the row's: SKIN h, SKIN_GRID's on finer grids
    inner = poly.buffer(-max(0.5 * h, depth))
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
    ring = np.asarray(vertices, dtype=float)
    convex = is_convex(ring, rtol=1e-12)   # no edge between two inside points leaves a convex grain
    if not convex:
        for col in range(nbr.shape[1]):
            k = np.flatnonzero(nbr[:, col] >= 0)
            nbr[k[_crosses(ring, pts[k], pts[nbr[k, col]])], col] = -1
    n_grid = len(pts)
    g_indptr = np.concatenate([[0], np.cumsum((nbr >= 0).sum(axis=1))]).astype(np.int64)
    g_indices = nbr[nbr >= 0].astype(np.int64)
    ij = np.column_stack([I, J]).astype(np.int64)
    origin = np.array([c[0] + ix[0] * h, c[1] + iy[0] * h])
    skin = _skin(np.asarray(vertices, dtype=float), h, poly, depth)
    if not len(skin) or not n_grid:
        return Grid(pts, h, origin, ij, table, g_indptr, g_indices)
    idx = np.arange(n_grid, n_grid + len(skin))
    tree = cKDTree(pts)
    dist, near = tree.query(skin, k=min(9, n_grid), distance_upper_bound=1.5 * h)   # (≤ 8 lie that near)
    dist, near = dist.reshape(len(skin), -1), near.reshape(len(skin), -1)
    hit = np.isfinite(dist)
    step = np.hypot(*(np.roll(skin, -1, axis=0) - skin).T) <= 1.6 * h               # along the outline
    if not convex:
        hit[hit] = ~_crosses(ring, np.repeat(skin, hit.sum(axis=1), axis=0), pts[near[hit]])
        step &= ~_crosses(ring, skin, np.roll(skin, -1, axis=0))
    a, b = np.repeat(idx, hit.sum(axis=1)), near[hit].astype(np.int64)
    nxt = np.roll(idx, -1)
    # rows: a grid sample's 8 neighbours (as on the grid alone), then its row neighbours; a row sample's
    src = np.concatenate([np.repeat(np.arange(n_grid), np.diff(g_indptr)), b, a, idx[step], nxt[step]])
    dst = np.concatenate([g_indices, a, b, nxt[step], idx[step]])
    order = np.argsort(src, kind="stable")
    indptr = np.zeros(n_grid + len(skin) + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n_grid + len(skin)), out=indptr[1:])
    host = np.concatenate([np.arange(n_grid), np.where(hit[:, 0], near[:, 0], tree.query(skin)[1])]).astype(np.int64)
    return Grid(np.vstack([pts, skin]), h, origin, ij, table, indptr, dst[order].astype(np.int64),
                g_indptr, g_indices, host)


@njit(cache=True)
def _crosses(v, a, b):
    """Whether each segment a[i]–b[i] (both ends inside) meets an edge of the polygon v (n,2): an edge
    of the sample graph that leaves the grain short-circuits the landscape across a notch (a
    harvested grain's two contacts joined at 23× the level of their real saddle through the edge
    between the outline samples either side of a re-entrant corner, at grid 32 only: load factor
    0.10 against 2.55 at 256/48 and 512/64)."""
    n, m = v.shape[0], a.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        ax, ay, bx, by = a[i, 0], a[i, 1], b[i, 0], b[i, 1]
        lox, hix, loy, hiy = min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)
        for j in range(n):
            px, py = v[j, 0], v[j, 1]
            qx, qy = v[(j + 1) % n, 0], v[(j + 1) % n, 1]
            if max(px, qx) < lox or min(px, qx) > hix or max(py, qy) < loy or min(py, qy) > hiy:
                continue
            d1 = (qx - px) * (ay - py) - (qy - py) * (ax - px)
            d2 = (qx - px) * (by - py) - (qy - py) * (bx - px)
            d3 = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
            d4 = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
            if d1 * d2 <= 0.0 and d3 * d4 <= 0.0:
                out[i] = True
                break
    return out


def _skin(v: np.ndarray, h: float, poly, depth: float) -> np.ndarray:
    """The outline's own samples: each stretch between corners cut into pieces of at most a spacing,
    their middles moved `depth` inward; none within half a spacing of a corner, none that do not lie
    half that far inside (a thin part). Placed on the stretches from their corners, so that the
    numbering of the vertices does not move them."""
    import shapely

    from granbreak.geometry import Boundary
    b = Boundary(v if _ccw(v) else v[::-1].copy())
    P = b.perimeter
    corners = b.corners()
    if len(corners) == 0:                               # a smooth outline: from its rightmost point
        corners = b.s_vertex[[int(np.argmax(v[:, 0] if _ccw(v) else v[::-1, 0]))]]
    ends = np.append(corners, corners[0] + P)
    s = np.concatenate([a + (e - a) * (np.arange(k) + 0.5) / k
                        for a, e in zip(ends[:-1], ends[1:]) for k in [max(int(np.ceil((e - a) / h)), 1)]])
    dist_corner = np.min(np.abs(np.mod(s[:, None] - corners[None, :] + 0.5 * P, P) - 0.5 * P), axis=1)
    s = s[dist_corner >= 0.5 * h]
    if not len(s):
        return np.zeros((0, 2))
    eps = 1e-6 * h
    p, q = b.point(s - eps), b.point(s + eps)
    t = (q - p) / np.maximum(np.hypot(*(q - p).T), 1e-300)[:, None]
    x = 0.5 * (p + q) + depth * np.column_stack([-t[:, 1], t[:, 0]])    # inward: left of a CCW outline
    ok = shapely.contains_xy(poly.buffer(-0.5 * depth), x[:, 0], x[:, 1])
    return x[ok]


def _ccw(v: np.ndarray) -> bool:
    x, y = v[:, 0] - v[0, 0], v[:, 1] - v[0, 1]
    return float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]) + x[-1] * y[0] - x[0] * y[-1]) > 0


def check_grid(grid) -> int:
    """The sample spacings across a particle as an int (at least MIN_GRID)."""
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)):
        raise TypeError(f"grid must be an integer number of sample spacings, got {grid!r}.")
    if int(grid) < MIN_GRID:
        raise ValueError(f"grid must be at least {MIN_GRID} sample spacings across a particle, got {grid}.")
    return int(grid)


def enough_samples(grid: Grid, n: int) -> Grid:
    """The grid, when it has MIN_SAMPLES samples or more on its grid (n: the spacings it was built with)."""
    if grid.n_grid < MIN_SAMPLES:
        raise ValueError(f"vertices: the grain is too thin for its sample grid ({grid.n_grid} samples inside "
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
            # a point on the outline (a refinement stencil of a join at the surface) is taken at
            # NEAR_BOUNDARY inside, as every stress evaluation is: on it the kernels divide by zero
            pts = analysis.op.clear_of_outline(np.ascontiguousarray(x[inside]))
            out[inside] = psi(analysis.stress(pts, checked=True), nu, plane)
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
