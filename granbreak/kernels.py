"""numba kernels of the 2D elastostatic BEM (Kelvin solution, linear elements, μ = 1).

Plane strain kernels; plane stress uses ν' = ν/(1+ν). Column layouts:
element-end tractions: 4e + 2a + k (element e, end a ∈ {0,1}, component k);
nodal displacements: 2j + k.  The reference implementation in tests/ integrates the same
kernels with scipy.integrate.quad.
"""
from __future__ import annotations

import types

import numpy as np
from numba import njit, prange

_G8x, _G8w = np.polynomial.legendre.leggauss(8)
GAUSS8_T = 0.5 * (_G8x + 1.0)
GAUSS8_W = 0.5 * _G8w
_G6x, _G6w = np.polynomial.legendre.leggauss(6)
GAUSS6_T = 0.5 * (_G6x + 1.0)
GAUSS6_W = 0.5 * _G6w
_G4x, _G4w = np.polynomial.legendre.leggauss(4)
GAUSS4_T = 0.5 * (_G4x + 1.0)
GAUSS4_W = 0.5 * _G4w
VERY_FAR = 6.0   # element length below distance / VERY_FAR: one 4-point rule (error ~ (L/2r)^8 < 1e-8)
FAR = 2.5        # below distance / FAR: one 6-point rule (error < 1e-8)
NEAR = 0.5       # otherwise it is bisected until each piece is no longer than NEAR x its distance
MAX_INTERVALS = 256


@njit(cache=True)
def _seg_dist(px, py, ax, ay, bx, by):
    """Distance from p to segment ab."""
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / ll
    t = min(1.0, max(0.0, t))
    qx, qy = ax + t * dx - px, ay + t * dy - py
    return np.sqrt(qx * qx + qy * qy)


@njit(cache=True)
def _intervals(px, py, ax, ay, bx, by, out):
    """Split [0,1] of segment ab until each piece is no longer than NEAR × its distance to p.

    Writes (t0, t1) rows into out and returns how many. Returns 0 when the element is far
    (one 6-point rule suffices).
    """
    L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    cx, cy = 0.5 * (ax + bx) - px, 0.5 * (ay + by) - py
    if L * FAR <= np.sqrt(cx * cx + cy * cy):
        return 0
    stack = np.empty((2 * MAX_INTERVALS, 2))
    stack[0, 0], stack[0, 1] = 0.0, 1.0
    top = 1
    n = 0
    while top > 0:
        top -= 1
        t0, t1 = stack[top, 0], stack[top, 1]
        x0, y0 = ax + t0 * (bx - ax), ay + t0 * (by - ay)
        x1, y1 = ax + t1 * (bx - ax), ay + t1 * (by - ay)
        d = _seg_dist(px, py, x0, y0, x1, y1)
        if (t1 - t0) * L <= NEAR * d or n + top + 2 >= MAX_INTERVALS or (t1 - t0) < 1e-14:
            out[n, 0], out[n, 1] = t0, t1
            n += 1
        else:
            tm = 0.5 * (t0 + t1)
            stack[top, 0], stack[top, 1] = t0, tm
            stack[top + 1, 0], stack[top + 1, 1] = tm, t1
            top += 2
    return n


@njit(cache=True)
def _rule(px, py, ax, ay, bx, by, buf):
    """Quadrature points (t) and weights (in parameter) on [0,1] for segment ab seen from p."""
    L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    cx, cy = 0.5 * (ax + bx) - px, 0.5 * (ay + by) - py
    if L * VERY_FAR <= np.sqrt(cx * cx + cy * cy):
        return GAUSS4_T, GAUSS4_W
    n = _intervals(px, py, ax, ay, bx, by, buf)
    if n == 0:
        return GAUSS6_T, GAUSS6_W
    m = GAUSS8_T.size
    ts = np.empty(n * m)
    ws = np.empty(n * m)
    for q in range(n):
        t0, t1 = buf[q, 0], buf[q, 1]
        for g in range(m):
            ts[q * m + g] = t0 + (t1 - t0) * GAUSS8_T[g]
            ws[q * m + g] = (t1 - t0) * GAUSS8_W[g]
    return ts, ws


@njit(cache=True)
def _element(nodes, e):
    """End points (ax, ay, bx, by), length and outward normal (nx, ny) of element e (CCW)."""
    j1 = (e + 1) % nodes.shape[0]
    ax, ay, bx, by = nodes[e, 0], nodes[e, 1], nodes[j1, 0], nodes[j1, 1]
    L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    return ax, ay, bx, by, L, (by - ay) / L, -(bx - ax) / L


@njit(cache=True)
def _seen_from(px, py, ax, ay, bx, by, nx, ny, t):
    """Distance r from p to the point at t on segment ab, the unit vector ∂r/∂x and ∂r/∂n there."""
    rx, ry = ax + t * (bx - ax) - px, ay + t * (by - ay) - py
    r = np.sqrt(rx * rx + ry * ry)
    drx, dry = rx / r, ry / r
    return r, drx, dry, drx * nx + dry * ny


def _assemble(nodes, nu, with_G):
    """Collocation matrices H (2N,2N) and G (2N,4N) ((2N,0) unless with_G) of c u + ∫T u = ∫U t
    at the nodes.

    H's diagonal blocks come from the rigid-body condition; integrals on the two elements
    adjacent to a collocation node are analytic.
    """
    N = nodes.shape[0]
    H = np.zeros((2 * N, 2 * N))
    G = np.zeros((2 * N, 4 * N if with_G else 0))
    cu = 1.0 / (8.0 * np.pi * (1.0 - nu))
    ct = 1.0 / (4.0 * np.pi * (1.0 - nu))
    c34 = 3.0 - 4.0 * nu
    c12 = 1.0 - 2.0 * nu
    for i in prange(N):
        buf = np.empty((MAX_INTERVALS, 2))
        px, py = nodes[i, 0], nodes[i, 1]
        for e in range(N):
            j0, j1 = e, (e + 1) % N
            ax, ay, bx, by, L, nx, ny = _element(nodes, e)
            tx, ty = -ny, nx
            n_ = (nx, ny)
            if j0 == i or j1 == i:
                a0 = 0 if j0 == i else 1
                a1 = 1 - a0
                sgn = 1.0 if a0 == 0 else -1.0
                tau = (sgn * tx, sgn * ty)
                lnL = np.log(L)
                jfar = j1 if a0 == 0 else j0
                for l in range(2):
                    for k in range(2):
                        dlk = 1.0 if l == k else 0.0
                        if with_G:
                            G[2 * i + l, 4 * e + 2 * a0 + k] += cu * L * (-c34 * dlk * (0.5 * lnL - 0.75) + 0.5 * tau[l] * tau[k])
                            G[2 * i + l, 4 * e + 2 * a1 + k] += cu * L * (-c34 * dlk * (0.5 * lnL - 0.25) + 0.5 * tau[l] * tau[k])
                        H[2 * i + l, 2 * jfar + k] += c12 * ct * (tau[l] * n_[k] - tau[k] * n_[l])
                continue
            ts, ws = _rule(px, py, ax, ay, bx, by, buf)
            for q in range(ts.size):
                t = ts[q]
                w = ws[q] * L
                r, drx, dry, drdn = _seen_from(px, py, ax, ay, bx, by, nx, ny, t)
                dr = (drx, dry)
                lnr = np.log(r)
                N0, N1 = 1.0 - t, t
                for l in range(2):
                    for k in range(2):
                        dlk = 1.0 if l == k else 0.0
                        tt = -ct / r * (drdn * (c12 * dlk + 2.0 * dr[l] * dr[k]) - c12 * (dr[l] * n_[k] - dr[k] * n_[l])) * w
                        if with_G:
                            u = cu * (-c34 * lnr * dlk + dr[l] * dr[k]) * w
                            G[2 * i + l, 4 * e + k] += u * N0
                            G[2 * i + l, 4 * e + 2 + k] += u * N1
                        H[2 * i + l, 2 * j0 + k] += tt * N0
                        H[2 * i + l, 2 * j1 + k] += tt * N1
    for i in range(N):
        for l in range(2):
            for k in range(2):
                s = 0.0
                for j in range(N):
                    if j != i:
                        s += H[2 * i + l, 2 * j + k]
                H[2 * i + l, 2 * i + k] = -s
    return H, G


_IJ = np.array([[0, 0], [1, 1], [0, 1]])


def _interior(points, nodes, nu, per_element, direct):
    """Somigliana stress maps at interior points: σ = D t − S u.

    Returns D (3M, 4N) acting on element-end tractions — (3M, 2N) on one constant traction per
    element if per_element, (3M, 0) unless direct — and S (3M, 2N) on nodal displacements, rows
    3p + c for c ∈ (xx, yy, xy).
    """
    M = points.shape[0]
    N = nodes.shape[0]
    D = np.zeros((3 * M, (2 * N if per_element else 4 * N) if direct else 0))
    S = np.zeros((3 * M, 2 * N))
    cd = 1.0 / (4.0 * np.pi * (1.0 - nu))
    cs = 2.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    c14 = 1.0 - 4.0 * nu
    ii = (0, 1, 0)
    jj = (0, 1, 1)
    for p in prange(M):
        buf = np.empty((MAX_INTERVALS, 2))
        px, py = points[p, 0], points[p, 1]
        for e in range(N):
            j0, j1 = e, (e + 1) % N
            ax, ay, bx, by, L, nx, ny = _element(nodes, e)
            n_ = (nx, ny)
            ts, ws = _rule(px, py, ax, ay, bx, by, buf)
            for q in range(ts.size):
                t = ts[q]
                w = ws[q] * L
                r, drx, dry, drdn = _seen_from(px, py, ax, ay, bx, by, nx, ny, t)
                dr = (drx, dry)
                N0, N1 = 1.0 - t, t
                for c in range(3):
                    i, j = ii[c], jj[c]
                    dij = 1.0 if i == j else 0.0
                    for k in range(2):
                        dki = 1.0 if k == i else 0.0
                        dkj = 1.0 if k == j else 0.0
                        sval = cs / (r * r) * (
                            2.0 * drdn * (c12 * dij * dr[k] + nu * (dki * dr[j] + dkj * dr[i]) - 4.0 * dr[i] * dr[j] * dr[k])
                            + 2.0 * nu * (n_[i] * dr[j] * dr[k] + n_[j] * dr[i] * dr[k])
                            + c12 * (2.0 * n_[k] * dr[i] * dr[j] + n_[j] * dki + n_[i] * dkj)
                            - c14 * n_[k] * dij) * w
                        if direct:
                            dval = cd / r * (c12 * (dki * dr[j] + dkj * dr[i] - dij * dr[k])
                                             + 2.0 * dr[i] * dr[j] * dr[k]) * w
                            if per_element:
                                D[3 * p + c, 2 * e + k] += dval
                            else:
                                D[3 * p + c, 4 * e + k] += dval * N0
                                D[3 * p + c, 4 * e + 2 + k] += dval * N1
                        S[3 * p + c, 2 * j0 + k] += sval * N0
                        S[3 * p + c, 2 * j1 + k] += sval * N1
    return D, S


def _double_layer(points, nodes, nu):
    """S (3M, 2N) of `_interior` alone, the (c, k) components written out (the same S kernel with
    its common factors taken once: what a cached shape builds at its samples, half the time)."""
    M = points.shape[0]
    N = nodes.shape[0]
    S = np.zeros((3 * M, 2 * N))
    cs = 2.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    c14 = 1.0 - 4.0 * nu
    geo = np.empty((N, 7))                     # ax, ay, bx, by, L, nx, ny of each element
    for e in range(N):
        geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6] = _element(nodes, e)
    far2 = VERY_FAR * VERY_FAR
    for p in prange(M):
        buf = np.empty((MAX_INTERVALS, 2))
        px, py = points[p, 0], points[p, 1]
        for e in range(N):
            j0, j1 = e, (e + 1) % N
            ax, ay, bx, by, L, a, b = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6]
            cx, cy = 0.5 * (ax + bx) - px, 0.5 * (ay + by) - py
            if L * L * far2 <= cx * cx + cy * cy:       # `_rule`'s far case, without its square roots
                ts, ws = GAUSS4_T, GAUSS4_W
            else:
                ts, ws = _rule(px, py, ax, ay, bx, by, buf)
            s00 = s01 = s10 = s11 = s20 = s21 = 0.0          # ∫ S N0 (component c, k)
            t00 = t01 = t10 = t11 = t20 = t21 = 0.0          # ∫ S N1
            for q in range(ts.size):
                t = ts[q]
                r, X, Y, dn = _seen_from(px, py, ax, ay, bx, by, a, b, t)
                f = cs / (r * r) * ws[q] * L
                XX, YY, XY = X * X, Y * Y, X * Y
                v00 = 2.0 * dn * (c12 * X + 2.0 * nu * X - 4.0 * XX * X) + 4.0 * nu * a * XX + c12 * (2.0 * a * XX + 2.0 * a) - c14 * a
                v01 = 2.0 * dn * (c12 * Y - 4.0 * XX * Y) + 4.0 * nu * a * XY + 2.0 * c12 * b * XX - c14 * b
                v10 = 2.0 * dn * (c12 * X - 4.0 * YY * X) + 4.0 * nu * b * XY + 2.0 * c12 * a * YY - c14 * a
                v11 = 2.0 * dn * (c12 * Y + 2.0 * nu * Y - 4.0 * YY * Y) + 4.0 * nu * b * YY + c12 * (2.0 * b * YY + 2.0 * b) - c14 * b
                v20 = 2.0 * dn * (nu * Y - 4.0 * XX * Y) + 2.0 * nu * (a * XY + b * XX) + c12 * (2.0 * a * XY + b)
                v21 = 2.0 * dn * (nu * X - 4.0 * X * YY) + 2.0 * nu * (a * YY + b * XY) + c12 * (2.0 * b * XY + a)
                f0, f1 = f * (1.0 - t), f * t
                s00 += v00 * f0
                s01 += v01 * f0
                s10 += v10 * f0
                s11 += v11 * f0
                s20 += v20 * f0
                s21 += v21 * f0
                t00 += v00 * f1
                t01 += v01 * f1
                t10 += v10 * f1
                t11 += v11 * f1
                t20 += v20 * f1
                t21 += v21 * f1
            S[3 * p, 2 * j0] += s00
            S[3 * p, 2 * j0 + 1] += s01
            S[3 * p + 1, 2 * j0] += s10
            S[3 * p + 1, 2 * j0 + 1] += s11
            S[3 * p + 2, 2 * j0] += s20
            S[3 * p + 2, 2 * j0 + 1] += s21
            S[3 * p, 2 * j1] += t00
            S[3 * p, 2 * j1 + 1] += t01
            S[3 * p + 1, 2 * j1] += t10
            S[3 * p + 1, 2 * j1 + 1] += t11
            S[3 * p + 2, 2 * j1] += t20
            S[3 * p + 2, 2 * j1 + 1] += t21
    return S


# Serial and threaded builds of the same kernels: launching threads costs more than a small
# problem (a one-point interior evaluation took 20 ms threaded on a loaded machine, 20 µs serial).
PARALLEL_WORK = 200_000         # (rows × elements) above which the threaded build is used


def _twin(f, suffix):
    """A copy of f under another name: numba's on-disk cache is keyed by name, not by options,
    so a serial and a parallel build of one function would load each other's code."""
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + suffix, f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + suffix
    return g


_assemble_serial = njit(cache=True)(_twin(_assemble, "_serial"))
_assemble_parallel = njit(cache=True, parallel=True)(_twin(_assemble, "_parallel"))
_interior_serial = njit(cache=True)(_twin(_interior, "_serial"))
_interior_parallel = njit(cache=True, parallel=True)(_twin(_interior, "_parallel"))
_double_layer_serial = njit(cache=True)(_twin(_double_layer, "_serial"))
_double_layer_parallel = njit(cache=True, parallel=True)(_twin(_double_layer, "_parallel"))


def assemble(nodes, nu, with_G: bool = True):
    """Collocation matrices H (2N,2N) and G (2N,4N) of c u + ∫T u = ∫U t at the nodes (G (2N,0)
    unless with_G: a cached shape's loads bring their own ∫U t, `load_rhs`).

    H's diagonal blocks come from the rigid-body condition; integrals on the two elements
    adjacent to a collocation node are analytic.
    """
    n = nodes.shape[0]
    kernel = _assemble_parallel if n * n > PARALLEL_WORK else _assemble_serial
    return kernel(nodes, nu, bool(with_G))


def interior(points, nodes, nu, per_element: bool = False, direct: bool = True):
    """Somigliana stress maps at interior points: σ = D t − S u.

    Returns D (3M, 4N) acting on element-end tractions — (3M, 2N) on one constant traction per
    element if per_element, (3M, 0) unless direct (a cached shape's loads have their own direct
    term, `load_stress`) — and S (3M, 2N) on nodal displacements, rows 3p + c for c ∈ (xx, yy, xy).
    """
    work = points.shape[0] * nodes.shape[0]
    if not direct:
        kernel = _double_layer_parallel if work > PARALLEL_WORK else _double_layer_serial
        return np.zeros((3 * points.shape[0], 0)), kernel(points, nodes, nu)
    kernel = _interior_parallel if work > PARALLEL_WORK else _interior_serial
    return kernel(points, nodes, nu, bool(per_element), True)


# ---- loads on parts of elements ----------------------------------------------------------
# A cached shape's mesh ignores where the contacts are; a contact narrower than an element, spread
# over the whole element, moved the load factor of packing grains by 3 % (median) at 32 elements.
# These kernels integrate a constant traction over each loaded piece (a contact's part of one
# element) exactly where it is: the right-hand side ∫U t at the collocation nodes and the direct
# term ∫D t of Somigliana's identity at interior points.


@njit(cache=True)
def load_rhs(nodes, pieces, traction, nu):
    """∫U t over the pieces at the collocation nodes: (2N,).

    pieces (P,4) straight segments (ax, ay, bx, by) on the boundary, traction (P,2) constant on
    each; a node on a piece (at an end or inside) splits it there and gets the analytic integral
    of the log singularity, ∫0^ℓ ln r dr = ℓ (ln ℓ − 1), on each part.
    """
    N, P = nodes.shape[0], pieces.shape[0]
    b = np.zeros(2 * N)
    cu = 1.0 / (8.0 * np.pi * (1.0 - nu))
    c34 = 3.0 - 4.0 * nu
    buf = np.empty((MAX_INTERVALS, 2))
    for i in range(N):
        px, py = nodes[i, 0], nodes[i, 1]
        for e in range(P):
            ax, ay, bx, by = pieces[e, 0], pieces[e, 1], pieces[e, 2], pieces[e, 3]
            L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            if L == 0.0:
                continue
            tx, ty = (bx - ax) / L, (by - ay) / L
            tau = (tx, ty)
            along = ((px - ax) * tx + (py - ay) * ty) / L
            off = abs((px - ax) * ty - (py - ay) * tx)
            if off <= 1e-12 * L and -1e-12 <= along <= 1.0 + 1e-12:     # the node is on the piece
                for part in (min(max(along, 0.0), 1.0) * L, (1.0 - min(max(along, 0.0), 1.0)) * L):
                    if part <= 1e-12 * L:
                        continue
                    lnl = np.log(part)
                    for l in range(2):
                        for k in range(2):
                            dlk = 1.0 if l == k else 0.0
                            b[2 * i + l] += cu * part * (-c34 * dlk * (lnl - 1.0) + tau[l] * tau[k]) * traction[e, k]
                continue
            ts, ws = _rule(px, py, ax, ay, bx, by, buf)
            for q in range(ts.size):
                t = ts[q]
                w = ws[q] * L
                r, drx, dry, _ = _seen_from(px, py, ax, ay, bx, by, 0.0, 0.0, t)
                dr = (drx, dry)
                lnr = np.log(r)
                for l in range(2):
                    for k in range(2):
                        dlk = 1.0 if l == k else 0.0
                        b[2 * i + l] += cu * (-c34 * lnr * dlk + dr[l] * dr[k]) * w * traction[e, k]
    return b


def _load_stress(points, pieces, traction, nu):
    """∫D t over the pieces at interior points: (M,3) [sxx, syy, sxy] (the direct term of Eq. 4–6)."""
    M, P = points.shape[0], pieces.shape[0]
    out = np.zeros((M, 3))
    cd = 1.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    ii = (0, 1, 0)
    jj = (0, 1, 1)
    for p in prange(M):
        buf = np.empty((MAX_INTERVALS, 2))
        px, py = points[p, 0], points[p, 1]
        for e in range(P):
            ax, ay, bx, by = pieces[e, 0], pieces[e, 1], pieces[e, 2], pieces[e, 3]
            L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            if L == 0.0:
                continue
            ts, ws = _rule(px, py, ax, ay, bx, by, buf)
            for q in range(ts.size):
                t = ts[q]
                w = ws[q] * L
                r, drx, dry, _ = _seen_from(px, py, ax, ay, bx, by, 0.0, 0.0, t)
                dr = (drx, dry)
                for c in range(3):
                    i, j = ii[c], jj[c]
                    dij = 1.0 if i == j else 0.0
                    acc = 0.0
                    for k in range(2):
                        dki = 1.0 if k == i else 0.0
                        dkj = 1.0 if k == j else 0.0
                        acc += cd / r * (c12 * (dki * dr[j] + dkj * dr[i] - dij * dr[k])
                                         + 2.0 * dr[i] * dr[j] * dr[k]) * traction[e, k]
                    out[p, c] += acc * w
    return out


_load_stress_serial = njit(cache=True)(_twin(_load_stress, "_serial"))
_load_stress_parallel = njit(cache=True, parallel=True)(_twin(_load_stress, "_parallel"))


def load_stress(points, pieces, traction, nu):
    """∫D t over the pieces at interior points: (M,3) [sxx, syy, sxy] (the direct term of Eq. 4–6);
    pieces (P,4) segments (ax, ay, bx, by), traction (P,2) constant on each."""
    kernel = _load_stress_parallel if points.shape[0] * pieces.shape[0] * 8 > PARALLEL_WORK else _load_stress_serial
    return kernel(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(pieces, dtype=float),
                  np.ascontiguousarray(traction, dtype=float), float(nu))
