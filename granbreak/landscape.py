"""The energy landscape ψ (Eq. 3), its samples inside a particle, gradient and Hessian."""
from __future__ import annotations

import numpy as np

from .records import check_nu, check_plane


def psi(stress, nu, plane: str = "stress") -> np.ndarray:
    """Energy landscape ψ (Eq. 3) of in-plane stresses (M,3) [sxx, syy, sxy] → (M,) [Pa].

    ψ = σv [2/3 (1+ν) + 3 (1−2ν) (σm/σv)²]^½ with the full 3D tensor (σzz = 0 in plane stress,
    ν (σxx+σyy) in plane strain); equivalently ψ² = (1+ν) σ:σ − ν (tr σ)² = 2 E W.
    """
    nu, plane = check_nu(nu), check_plane(plane)
    s = np.asarray(stress, dtype=float)
    if s.shape[-1] != 3:
        raise ValueError(f"stress must have shape (..., 3) [sxx, syy, sxy], got {s.shape}.")
    sxx, syy, sxy = s[..., 0], s[..., 1], s[..., 2]
    szz = nu * (sxx + syy) if plane == "strain" else 0.0
    contracted = sxx**2 + syy**2 + szz**2 + 2.0 * sxy**2
    trace = sxx + syy + szz
    return np.sqrt(np.maximum((1.0 + nu) * contracted - nu * trace**2, 0.0))


def sample_grid(vertices: np.ndarray, n: int = 32):
    """Structured sample points inside a polygon, kept half a spacing clear of the boundary.

    Returns points (M,2), spacing h [m], and the 8-neighbour graph as CSR (indptr, indices).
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
    ix = np.arange(np.floor((x0 - c[0]) / h), np.ceil((x1 - c[0]) / h) + 1)
    iy = np.arange(np.floor((y0 - c[1]) / h), np.ceil((y1 - c[1]) / h) + 1)
    X, Y = np.meshgrid(c[0] + ix * h, c[1] + iy * h, indexing="ij")
    inside = shapely.contains_xy(inner, X, Y)
    ids = -np.ones(X.shape, dtype=np.int64)
    ids[inside] = np.arange(np.count_nonzero(inside))
    pts = np.column_stack([X[inside], Y[inside]])
    I, J = np.nonzero(inside)
    nbr = []
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)):
        a, b = I + di, J + dj
        ok = (a >= 0) & (a < X.shape[0]) & (b >= 0) & (b < X.shape[1])
        k = np.full(len(I), -1)
        k[ok] = ids[a[ok], b[ok]]
        nbr.append(k)
    nbr = np.column_stack(nbr)
    counts = (nbr >= 0).sum(axis=1)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    indices = nbr[nbr >= 0]
    return pts, h, indptr, indices.astype(np.int64)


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
    w, V = np.linalg.eigh(hessian)
    return V[:, int(np.argmax(np.abs(w)))]
