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
# The hot kernels may fuse multiply-adds and reorder sums (round-off only: no assumption that values
# are finite, no approximate functions); their error model is numpy's (a division by zero would give
# inf instead of raising: the check kept the element loop from being vectorised). The S map at the
# samples took 3.0 ms with fused multiply-adds alone, 2.8 ms with reordering too, 3.8 ms with neither.
FASTMATH = {"contract", "arcp", "nsz", "reassoc"}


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

    Writes (t0, t1) rows into out[:MAX_INTERVALS] (its rows after those are the bisection's stack)
    and returns how many. Returns 0 when the element is far (one 6-point rule suffices).
    """
    L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    cx, cy = 0.5 * (ax + bx) - px, 0.5 * (ay + by) - py
    if L * FAR <= np.sqrt(cx * cx + cy * cy):
        return 0
    stack = out[MAX_INTERVALS:]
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
def _workspace():
    """Scratch arrays of `_rule`, one set per thread: the intervals and the bisection's stack
    (3 MAX_INTERVALS, 2), the points and weights (2, 8 MAX_INTERVALS) (allocating them at every
    near element cost more than integrating the pieces of the contact loads)."""
    return np.empty((3 * MAX_INTERVALS, 2)), np.empty((2, GAUSS8_T.size * MAX_INTERVALS))


@njit(cache=True)
def _rule(px, py, ax, ay, bx, by, work):
    """Quadrature points (t) and weights (in parameter) on [0,1] for segment ab seen from p
    (work: `_workspace()`, which the returned arrays may be views of)."""
    L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    cx, cy = 0.5 * (ax + bx) - px, 0.5 * (ay + by) - py
    if L * VERY_FAR <= np.sqrt(cx * cx + cy * cy):
        return GAUSS4_T, GAUSS4_W
    buf, tw = work
    n = _intervals(px, py, ax, ay, bx, by, buf)
    if n == 0:
        return GAUSS6_T, GAUSS6_W
    m = GAUSS8_T.size
    ts = tw[0, :n * m]
    ws = tw[1, :n * m]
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
        buf = _workspace()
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
            ex, ey = bx - ax, by - ay
            ox, oy = ax - px, ay - py
            h00 = h01 = h10 = h11 = k00 = k01 = k10 = k11 = 0.0      # ∫ T N0, ∫ T N1 (l, k)
            for q in range(ts.size):
                t = ts[q]
                w = ws[q] * L
                # T in r = y − x itself (no square root): −ct/|r|² (c12 r·n δ + 2 (r·n) r r/|r|²
                # − c12 (r n − n r))
                rx, ry = ox + t * ex, oy + t * ey
                rr = rx * rx + ry * ry
                iq = 1.0 / rr
                rn = rx * nx + ry * ny
                f = -ct * iq * w
                g = 2.0 * rn * iq
                skew = c12 * (rx * ny - ry * nx)
                v00 = c12 * rn + g * rx * rx
                v11 = c12 * rn + g * ry * ry
                v01 = g * rx * ry - skew
                v10 = g * rx * ry + skew
                f1 = f * t
                f0 = f - f1
                h00 += v00 * f0
                h01 += v01 * f0
                h10 += v10 * f0
                h11 += v11 * f0
                k00 += v00 * f1
                k01 += v01 * f1
                k10 += v10 * f1
                k11 += v11 * f1
                if with_G:
                    lnr = 0.5 * np.log(rr)
                    N0, N1 = 1.0 - t, t
                    dr = (rx, ry)
                    for l in range(2):
                        for k in range(2):
                            dlk = 1.0 if l == k else 0.0
                            u = cu * (-c34 * lnr * dlk + dr[l] * dr[k] * iq) * w
                            G[2 * i + l, 4 * e + k] += u * N0
                            G[2 * i + l, 4 * e + 2 + k] += u * N1
            H[2 * i, 2 * j0] += h00
            H[2 * i, 2 * j0 + 1] += h01
            H[2 * i + 1, 2 * j0] += h10
            H[2 * i + 1, 2 * j0 + 1] += h11
            H[2 * i, 2 * j1] += k00
            H[2 * i, 2 * j1 + 1] += k01
            H[2 * i + 1, 2 * j1] += k10
            H[2 * i + 1, 2 * j1 + 1] += k11
    for i in range(N):
        for l in range(2):
            for k in range(2):
                s = 0.0
                for j in range(N):
                    if j != i:
                        s += H[2 * i + l, 2 * j + k]
                H[2 * i + l, 2 * i + k] = -s
    return H, G


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _t_terms(rx, ry, a, b, c12):
    """The T kernel (Kelvin traction, without its factor −1/(4π(1−ν))) at r = y − x for the normal
    (a, b): 1/|r|² and |r|² T_lk, (l, k) ∈ (00, 01, 10, 11): c12 (r·n) δ + 2 (r·n) r r/|r|² − c12 (r n − n r)."""
    iq = 1.0 / (rx * rx + ry * ry)
    rn = rx * a + ry * b
    g = 2.0 * rn * iq
    skew = c12 * (rx * b - ry * a)
    return iq, c12 * rn + g * rx * rx, g * rx * ry - skew, g * rx * ry + skew, c12 * rn + g * ry * ry


def _collocation_H(nodes, nu):
    """H (2N,2N) of `_assemble` alone (a cached shape's, whose loads bring their own ∫U t): per
    node, every element by the 4-point far rule in a vectorised loop, then the near ones by
    `_rule` and the two adjacent ones analytically, as `_double_layer` (0.4 ms instead of 0.8 at
    128 elements; equal to 1e-13)."""
    N = nodes.shape[0]
    H = np.zeros((2 * N, 2 * N))
    ct = 1.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    G = GAUSS4_T.size
    geo = np.empty((N, 7))
    gx, gy, gw = np.empty((G, N)), np.empty((G, N)), np.empty((G, N))
    mx, my, near2 = np.empty(N), np.empty(N), np.empty(N)
    for e in range(N):
        geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6] = _element(nodes, e)
        ax, ay, bx, by, L = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4]
        for q in range(G):
            gx[q, e] = ax + GAUSS4_T[q] * (bx - ax)
            gy[q, e] = ay + GAUSS4_T[q] * (by - ay)
            gw[q, e] = -ct * GAUSS4_W[q] * L
        mx[e], my[e] = 0.5 * (ax + bx), 0.5 * (ay + by)
        near2[e] = (VERY_FAR * L) ** 2
    nx, ny = geo[:, 5].copy(), geo[:, 6].copy()
    for i in prange(N):
        work = _workspace()
        acc = np.zeros((8, N))                 # ∫ T N0 (l, k) in rows 2l + k, ∫ T N1 in rows 4 + 2l + k
        px, py = nodes[i, 0], nodes[i, 1]
        for q in range(G):
            tq = GAUSS4_T[q]
            for e in range(N):
                iq, v00, v01, v10, v11 = _t_terms(gx[q, e] - px, gy[q, e] - py, nx[e], ny[e], c12)
                f = gw[q, e] * iq
                f1 = f * tq
                f0 = f - f1
                _add_t(acc, e, f0, f1, v00, v01, v10, v11)
        for e in range(N):
            j0, j1 = e, (e + 1) % N
            ax, ay, bx, by, L, a, b = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6]
            if j0 == i or j1 == i:             # adjacent: only the tangential term, analytically
                acc[:, e] = 0.0
                sgn = 1.0 if j0 == i else -1.0
                tau = (-sgn * b, sgn * a)
                n_ = (a, b)
                row = 4 if j0 == i else 0      # the far node's shape function
                for l in range(2):
                    for k in range(2):
                        acc[row + 2 * l + k, e] = c12 * ct * (tau[l] * n_[k] - tau[k] * n_[l])
                continue
            cx, cy = mx[e] - px, my[e] - py
            if near2[e] <= cx * cx + cy * cy:
                continue
            ts, ws = _rule(px, py, ax, ay, bx, by, work)
            acc[:, e] = 0.0
            for q in range(ts.size):
                t = ts[q]
                iq, v00, v01, v10, v11 = _t_terms(ax + t * (bx - ax) - px, ay + t * (by - ay) - py, a, b, c12)
                f = -ct * ws[q] * L * iq
                f1 = f * t
                f0 = f - f1
                _add_t(acc, e, f0, f1, v00, v01, v10, v11)
        for e in range(N):
            j0, j1 = e, (e + 1) % N
            for l in range(2):
                for k in range(2):
                    H[2 * i + l, 2 * j0 + k] += acc[2 * l + k, e]
                    H[2 * i + l, 2 * j1 + k] += acc[4 + 2 * l + k, e]
    for i in range(N):
        for l in range(2):
            for k in range(2):
                s = 0.0
                for j in range(N):
                    if j != i:
                        s += H[2 * i + l, 2 * j + k]
                H[2 * i + l, 2 * i + k] = -s
    return H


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
        buf = _workspace()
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


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _add_t(acc, e, f0, f1, v00, v01, v10, v11):
    """Add one quadrature point's T terms to element e's sums: ∫ T N0 (weight f0) in rows 2l + k,
    ∫ T N1 (weight f1) in rows 4 + 2l + k."""
    acc[0, e] += v00 * f0
    acc[1, e] += v01 * f0
    acc[2, e] += v10 * f0
    acc[3, e] += v11 * f0
    acc[4, e] += v00 * f1
    acc[5, e] += v01 * f1
    acc[6, e] += v10 * f1
    acc[7, e] += v11 * f1


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _add_s(acc, e, f0, f1, v00, v01, v10, v11, v20, v21):
    """Add one quadrature point's S terms to element e's sums: ∫ S N0 (weight f0) in rows 2c + k,
    ∫ S N1 (weight f1) in rows 6 + 2c + k."""
    acc[0, e] += v00 * f0
    acc[1, e] += v01 * f0
    acc[2, e] += v10 * f0
    acc[3, e] += v11 * f0
    acc[4, e] += v20 * f0
    acc[5, e] += v21 * f0
    acc[6, e] += v00 * f1
    acc[7, e] += v01 * f1
    acc[8, e] += v10 * f1
    acc[9, e] += v11 * f1
    acc[10, e] += v20 * f1
    acc[11, e] += v21 * f1


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _s_terms(rx, ry, a, b, nu, c12, c14):
    """The S kernel (Eq. 6, μ = 1, without its factor 2/(4π(1−ν))) at r = y − x (rx, ry) for the
    normal (a, b): 1/|r|² and the six (c, k) components |r|² S_kc, c ∈ (xx, yy, xy), k ∈ (x, y).

    Written in r itself instead of r̂ and |r|: every term is even in r̂, so 1/|r|² is the only inverse
    and no square root is taken; with ν + (1 − 2ν)/2 = 1/2 and 2(1 − 2ν) − (1 − 4ν) = 1 the diagonal
    terms lose their ν.
    """
    iq = 1.0 / (rx * rx + ry * ry)
    rn = (rx * a + ry * b) * iq
    dnx, dny = rn * rx, rn * ry                              # (∂r/∂n) r̂x, (∂r/∂n) r̂y
    ux, uy, uxy = rx * rx * iq, ry * ry * iq, rx * ry * iq   # r̂x², r̂y², r̂x r̂y
    v00 = 2.0 * dnx - 8.0 * dnx * ux + 2.0 * a * ux + a
    v01 = 2.0 * c12 * dny - 8.0 * dny * ux + 4.0 * nu * a * uxy + 2.0 * c12 * b * ux - c14 * b
    v10 = 2.0 * c12 * dnx - 8.0 * dnx * uy + 4.0 * nu * b * uxy + 2.0 * c12 * a * uy - c14 * a
    v11 = 2.0 * dny - 8.0 * dny * uy + 2.0 * b * uy + b
    v20 = 2.0 * nu * dny - 8.0 * dny * ux + 2.0 * nu * (a * uxy + b * ux) + c12 * (2.0 * a * uxy + b)
    v21 = 2.0 * nu * dnx - 8.0 * dnx * uy + 2.0 * nu * (a * uy + b * uxy) + c12 * (2.0 * b * uxy + a)
    return iq, v00, v01, v10, v11, v20, v21


def _double_layer(points, nodes, nu, S):
    """S (3M, 2N) of `_interior` alone, written into S (zeros, float64 or float32: a cached shape
    keeps its samples' map in float32; each entry is rounded once): what a cached shape builds at
    its samples, and the saddle refinement at its stencil points; the same kernel on the same
    quadrature points.

    Per point, every element first by `_rule`'s far case (the 4-point rule) in a loop over the
    elements that the compiler vectorises, then the few near ones again by `_rule`; the kernel in
    r itself (`_s_terms`). At 413 samples × 128 elements: 1.3 ms, where the per-element loop with
    r̂ and |r| took 6.3 ms (equal to 1e-15).
    """
    M = points.shape[0]
    N = nodes.shape[0]
    cs = 2.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    c14 = 1.0 - 4.0 * nu
    G = GAUSS4_T.size
    geo = np.empty((N, 7))                     # ax, ay, bx, by, L, nx, ny of each element
    gx, gy, gw = np.empty((G, N)), np.empty((G, N)), np.empty((G, N))     # far rule: points, weights
    mx, my, near2 = np.empty(N), np.empty(N), np.empty(N)                  # midpoints, (VERY_FAR L)²
    for e in range(N):
        geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6] = _element(nodes, e)
        ax, ay, bx, by, L = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4]
        for q in range(G):
            gx[q, e] = ax + GAUSS4_T[q] * (bx - ax)
            gy[q, e] = ay + GAUSS4_T[q] * (by - ay)
            gw[q, e] = cs * GAUSS4_W[q] * L
        mx[e], my[e] = 0.5 * (ax + bx), 0.5 * (ay + by)
        near2[e] = (VERY_FAR * L) ** 2
    nx, ny = geo[:, 5].copy(), geo[:, 6].copy()
    for p in prange(M):
        work = _workspace()
        acc = np.zeros((12, N))                # ∫ S N0 (c, k) in rows 2c + k, ∫ S N1 in rows 6 + 2c + k
        px, py = points[p, 0], points[p, 1]
        for q in range(G):
            tq = GAUSS4_T[q]
            for e in range(N):
                iq, v00, v01, v10, v11, v20, v21 = _s_terms(gx[q, e] - px, gy[q, e] - py, nx[e], ny[e], nu, c12, c14)
                f = gw[q, e] * iq
                f1 = f * tq
                f0 = f - f1
                _add_s(acc, e, f0, f1, v00, v01, v10, v11, v20, v21)
        for e in range(N):                     # the near elements again, by their own rule
            cx, cy = mx[e] - px, my[e] - py
            if near2[e] <= cx * cx + cy * cy:
                continue
            ax, ay, bx, by, L, a, b = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6]
            ts, ws = _rule(px, py, ax, ay, bx, by, work)
            acc[:, e] = 0.0
            for q in range(ts.size):
                t = ts[q]
                iq, v00, v01, v10, v11, v20, v21 = _s_terms(ax + t * (bx - ax) - px, ay + t * (by - ay) - py,
                                                            a, b, nu, c12, c14)
                f = cs * ws[q] * L * iq
                f1 = f * t
                f0 = f - f1
                _add_s(acc, e, f0, f1, v00, v01, v10, v11, v20, v21)
        for j in range(N):                     # node j: N0 of element j, N1 of element j − 1
            e1 = (j - 1) % N
            for c in range(3):
                for k in range(2):
                    S[3 * p + c, 2 * j + k] = acc[6 + 2 * c + k, e1] + acc[2 * c + k, j]
    return S


def _double_layer_apply(points, nodes, nu, u, out):
    """S u (M,3) at interior points for nodal displacements u (2N,), without forming S: the same
    kernel on the same quadrature points as `_double_layer`, each point's terms summed at once.

    A check whose shape keeps no S map (BreakageModel's refined checks) needs S u once: the terms
    summed per point instead of twelve array updates per element and quadrature point, nothing
    written — at 1 890 samples × 384 elements 10-15 ms CPU instead of 16-26 for the float32 map and
    its product, at 7 153 × 1 152 (a sliver) 60-70 ms instead of 160-500 (the map's 200 MB written
    and read); and S u to 1e-15 of its largest value, where the float32 map gives 3e-8.
    """
    M = points.shape[0]
    N = nodes.shape[0]
    cs = 2.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    c14 = 1.0 - 4.0 * nu
    G = GAUSS4_T.size
    geo = np.empty((N, 7))                     # ax, ay, bx, by, L, nx, ny of each element
    gx, gy, gw = np.empty((G, N)), np.empty((G, N)), np.empty((G, N))     # far rule: points, weights
    wx, wy = np.empty((G, N)), np.empty((G, N))                            # u at the far rule's points
    mx, my, near2 = np.empty(N), np.empty(N), np.empty(N)                  # midpoints, (VERY_FAR L)²
    for e in range(N):
        geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6] = _element(nodes, e)
        ax, ay, bx, by, L = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4]
        j1 = (e + 1) % N
        for q in range(G):
            t = GAUSS4_T[q]
            gx[q, e] = ax + t * (bx - ax)
            gy[q, e] = ay + t * (by - ay)
            gw[q, e] = cs * GAUSS4_W[q] * L
            wx[q, e] = (1.0 - t) * u[2 * e] + t * u[2 * j1]
            wy[q, e] = (1.0 - t) * u[2 * e + 1] + t * u[2 * j1 + 1]
        mx[e], my[e] = 0.5 * (ax + bx), 0.5 * (ay + by)
        near2[e] = (VERY_FAR * L) ** 2
    nx, ny = geo[:, 5].copy(), geo[:, 6].copy()
    for p in range(M):
        work = _workspace()
        px, py = points[p, 0], points[p, 1]
        s0 = s1 = s2 = 0.0
        for q in range(G):                     # the far elements by the 4-point rule
            for e in range(N):
                cx, cy = mx[e] - px, my[e] - py
                far = 1.0 if near2[e] <= cx * cx + cy * cy else 0.0   # (points strictly inside: finite terms)
                iq, v00, v01, v10, v11, v20, v21 = _s_terms(gx[q, e] - px, gy[q, e] - py, nx[e], ny[e], nu, c12, c14)
                f = gw[q, e] * iq * far
                x, y = wx[q, e] * f, wy[q, e] * f
                s0 += v00 * x + v01 * y
                s1 += v10 * x + v11 * y
                s2 += v20 * x + v21 * y
        for e in range(N):                     # the near ones by their own rule
            cx, cy = mx[e] - px, my[e] - py
            if near2[e] <= cx * cx + cy * cy:
                continue
            ax, ay, bx, by, L, a, b = geo[e, 0], geo[e, 1], geo[e, 2], geo[e, 3], geo[e, 4], geo[e, 5], geo[e, 6]
            j1 = (e + 1) % N
            ts, ws = _rule(px, py, ax, ay, bx, by, work)
            for q in range(ts.size):
                t = ts[q]
                iq, v00, v01, v10, v11, v20, v21 = _s_terms(ax + t * (bx - ax) - px, ay + t * (by - ay) - py,
                                                            a, b, nu, c12, c14)
                f = cs * ws[q] * L * iq
                x = ((1.0 - t) * u[2 * e] + t * u[2 * j1]) * f
                y = ((1.0 - t) * u[2 * e + 1] + t * u[2 * j1 + 1]) * f
                s0 += v00 * x + v01 * y
                s1 += v10 * x + v11 * y
                s2 += v20 * x + v21 * y
        out[p, 0], out[p, 1], out[p, 2] = s0, s1, s2
    return out

# Serial and threaded builds of the same kernels: launching threads costs more than a small
# problem (a one-point interior evaluation took 20 ms threaded on a loaded machine, 20 µs serial).
PARALLEL_WORK = 200_000         # (rows × elements) above which the threaded build is used


def _twin(f, suffix):
    """A copy of f under another name: numba's on-disk cache is keyed by name, not by options,
    so a serial and a parallel build of one function would load each other's code."""
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + suffix, f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + suffix
    return g


_assemble_serial = njit(cache=True, fastmath=FASTMATH)(_twin(_assemble, "_serial"))
_assemble_parallel = njit(cache=True, parallel=True, fastmath=FASTMATH)(_twin(_assemble, "_parallel"))
_collocation_H_serial = njit(cache=True, fastmath=FASTMATH, error_model="numpy")(_twin(_collocation_H, "_serial"))
_collocation_H_parallel = njit(cache=True, parallel=True, fastmath=FASTMATH,
                               error_model="numpy")(_twin(_collocation_H, "_parallel"))
_interior_serial = njit(cache=True)(_twin(_interior, "_serial"))
_interior_parallel = njit(cache=True, parallel=True)(_twin(_interior, "_parallel"))
_double_layer_serial = njit(cache=True, fastmath=FASTMATH, error_model="numpy")(_twin(_double_layer, "_serial"))
_double_layer_parallel = njit(cache=True, parallel=True, fastmath=FASTMATH,
                              error_model="numpy")(_twin(_double_layer, "_parallel"))
# S u has no threaded build: its sums per point, threaded, came out in other last bits when the
# kernel was compiled in the process than when numba loaded it from its cache (a run killed and
# resumed with a cold cache then parted from the uninterrupted one: test_checkpoint.py)
_double_layer_apply_serial = njit(cache=True, fastmath=FASTMATH,
                                  error_model="numpy")(_twin(_double_layer_apply, "_serial"))


def assemble(nodes, nu, with_G: bool = True):
    """Collocation matrices H (2N,2N) and G (2N,4N) of c u + ∫T u = ∫U t at the nodes (G (2N,0)
    unless with_G: a cached shape's loads bring their own ∫U t, `load_rhs`).

    H's diagonal blocks come from the rigid-body condition; integrals on the two elements
    adjacent to a collocation node are analytic.
    """
    n = nodes.shape[0]
    if not with_G:
        kernel = _collocation_H_parallel if n * n > PARALLEL_WORK else _collocation_H_serial
        return kernel(nodes, nu), np.zeros((2 * n, 0))
    kernel = _assemble_parallel if n * n > PARALLEL_WORK else _assemble_serial
    return kernel(nodes, nu, True)


def interior(points, nodes, nu, per_element: bool = False, direct: bool = True):
    """Somigliana stress maps at interior points: σ = D t − S u.

    Returns D (3M, 4N) acting on element-end tractions — (3M, 2N) on one constant traction per
    element if per_element, (3M, 0) unless direct (a cached shape's loads have their own direct
    term, `load_stress`) — and S (3M, 2N) on nodal displacements, rows 3p + c for c ∈ (xx, yy, xy).
    """
    work = points.shape[0] * nodes.shape[0]
    if not direct:
        return np.zeros((3 * points.shape[0], 0)), double_layer(points, nodes, nu)
    kernel = _interior_parallel if work > PARALLEL_WORK else _interior_serial
    return kernel(points, nodes, nu, bool(per_element), True)


def double_layer(points, nodes, nu, dtype=np.float64):
    """S (3M, 2N) of `interior` alone, as float64 or float32 (dtype)."""
    S = np.zeros((3 * points.shape[0], 2 * nodes.shape[0]), dtype=dtype)
    kernel = _double_layer_parallel if points.shape[0] * nodes.shape[0] > PARALLEL_WORK else _double_layer_serial
    kernel(points, nodes, nu, S)
    return S


def double_layer_apply(points, nodes, nu, u) -> np.ndarray:
    """S u (M,3) [sxx, syy, sxy] at interior points for nodal displacements u (2N,): `double_layer`'s
    map times u, without forming the map."""
    return _double_layer_apply_serial(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(nodes, dtype=float),
                                      float(nu), np.ascontiguousarray(u, dtype=float).reshape(-1),
                                      np.empty((points.shape[0], 3)))


# ---- loads on parts of elements ----------------------------------------------------------
# A cached shape's mesh ignores where the contacts are; a contact narrower than an element, spread
# over the whole element, moved the load factor of packing grains by 3 % (median) at 32 elements.
# These kernels integrate a constant traction over each loaded piece (a contact's part of one
# element) exactly where it is: the right-hand side ∫U t at the collocation nodes and the direct
# term ∫D t of Somigliana's identity at interior points.


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def load_rhs(nodes, pieces, traction, nu):
    """∫U t over the pieces at the collocation nodes: (2N,), in closed form.

    pieces (P,4) straight segments (ax, ay, bx, by) on the boundary, traction (P,2) constant on
    each. With r = u τ + h ν as in `_load_stress`: ∫ ln|r| du = [½ u ln ρ]_{u0}^{u1} − L + h θ and
    ∫ r̂⊗r̂ du = (L − hθ) ττ + h ½ ln(ρ1/ρ0) (τν + ντ) + hθ νν; a node on a piece (h = 0, an end
    or inside) is the log singularity's own limit, u ln|u| → 0 (the quadrature this replaces
    split such a piece there and integrated each part analytically; elsewhere it agrees with it
    to its tolerance).
    """
    N, P = nodes.shape[0], pieces.shape[0]
    b = np.zeros(2 * N)
    cu = 1.0 / (8.0 * np.pi * (1.0 - nu))
    c34 = 3.0 - 4.0 * nu
    for e in range(P):
        ax, ay, bx, by = pieces[e, 0], pieces[e, 1], pieces[e, 2], pieces[e, 3]
        L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        if L == 0.0:
            continue
        tx, ty = (bx - ax) / L, (by - ay) / L
        nx, ny = -ty, tx
        t0, t1 = traction[e, 0], traction[e, 1]
        gt, gn = t0 * tx + t1 * ty, t0 * nx + t1 * ny          # t·τ, t·ν
        for i in range(N):
            dx, dy = ax - nodes[i, 0], ay - nodes[i, 1]
            u0 = dx * tx + dy * ty
            u1 = u0 + L
            h = dx * nx + dy * ny
            if abs(h) <= 1e-12 * L:                           # the node on the piece's line
                h = 0.0
            rho0, rho1 = u0 * u0 + h * h, u1 * u1 + h * h
            ht = h * np.arctan2(h * L, h * h + u0 * u1)       # h θ
            l0 = 0.5 * u0 * np.log(rho0) if rho0 > 0.0 else 0.0
            l1 = 0.5 * u1 * np.log(rho1) if rho1 > 0.0 else 0.0
            jln = l1 - l0 - L + ht                            # ∫ ln|r| du
            hA = 0.5 * h * np.log(rho1 / rho0) if h != 0.0 else 0.0
            c_tt, c_tn, c_nn = L - ht, hA, ht                 # ∫ r̂⊗r̂ du in (τ, ν)
            rt = c_tt * gt + c_tn * gn                        # (∫ r̂⊗r̂) t in (τ, ν)
            rn = c_tn * gt + c_nn * gn
            b[2 * i] += cu * (-c34 * jln * t0 + rt * tx + rn * nx)
            b[2 * i + 1] += cu * (-c34 * jln * t1 + rt * ty + rn * ny)
    return b


def _load_rhs_quadrature(nodes, pieces, traction, nu):
    """`load_rhs` by quadrature (the nodes on a piece: its parts analytically), for the tests: (2N,).

    pieces (P,4) straight segments (ax, ay, bx, by) on the boundary, traction (P,2) constant on
    each; a node on a piece (at an end or inside) splits it there and gets the analytic integral
    of the log singularity, ∫0^ℓ ln r dr = ℓ (ln ℓ − 1), on each part.
    """
    N, P = nodes.shape[0], pieces.shape[0]
    b = np.zeros(2 * N)
    cu = 1.0 / (8.0 * np.pi * (1.0 - nu))
    c34 = 3.0 - 4.0 * nu
    buf = _workspace()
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
    """∫D t over the pieces at interior points: (M,3) [sxx, syy, sxy] (the direct term of Eq. 4–6),
    integrated in closed form.

    A constant traction t on a straight piece from A, tangent τ, length L, seen from x: with
    r = u τ + h ν (u along the piece from u0 = (A − x)·τ to u0 + L, h = (A − x)·ν), D t integrates to
    c12 (t ⊗ I1 + I1 ⊗ t − (I1·t) I) + 2 I3·t over I1 = ∫ r/|r|² du = ½ ln(ρ1/ρ0) τ + θ ν and
    I3 = ∫ r⊗r⊗r/|r|⁴ du (its coefficients K30 … K03 below), θ the angle the piece subtends at x.
    One evaluation per piece and point, where the adaptive quadrature took up to 20 intervals of
    8 points for a sample near a long contact (0.2 ms a check instead of 0.05 ms); it agrees with
    that quadrature to its tolerance (1e-9).
    """
    M, P = points.shape[0], pieces.shape[0]
    out = np.zeros((M, 3))
    cd = 1.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    for p in prange(M):
        px, py = points[p, 0], points[p, 1]
        sxx = syy = sxy = 0.0
        for e in range(P):
            ax, ay, bx, by = pieces[e, 0], pieces[e, 1], pieces[e, 2], pieces[e, 3]
            L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            if L == 0.0:
                continue
            tx, ty = (bx - ax) / L, (by - ay) / L            # τ; ν = (−τy, τx)
            dx, dy = ax - px, ay - py
            u0 = dx * tx + dy * ty
            u1 = u0 + L
            h = -dx * ty + dy * tx
            rho0, rho1 = u0 * u0 + h * h, u1 * u1 + h * h
            theta = np.arctan2(h * L, h * h + u0 * u1)       # ∫ h/ρ du
            A1 = 0.5 * np.log(rho1 / rho0)                   # ∫ u/ρ du
            q = 0.5 * h * h * (1.0 / rho1 - 1.0 / rho0)
            w = 0.5 * h * (u1 / rho1 - u0 / rho0)
            K30, K21, K12, K03 = A1 + q, 0.5 * theta - w, -q, 0.5 * theta + w    # ∫ u^a h^b/ρ² du
            gt = traction[e, 0] * tx + traction[e, 1] * ty      # t·τ, t·ν
            gn = -traction[e, 0] * ty + traction[e, 1] * tx
            i1x, i1y = A1 * tx - theta * ty, A1 * ty + theta * tx
            i1t = A1 * gt + theta * gn
            c_tt, c_tn, c_nn = K30 * gt + K21 * gn, K21 * gt + K12 * gn, K12 * gt + K03 * gn
            nx, ny = -ty, tx
            sxx += c12 * (2.0 * traction[e, 0] * i1x - i1t) + 2.0 * (c_tt * tx * tx + 2.0 * c_tn * tx * nx + c_nn * nx * nx)
            syy += c12 * (2.0 * traction[e, 1] * i1y - i1t) + 2.0 * (c_tt * ty * ty + 2.0 * c_tn * ty * ny + c_nn * ny * ny)
            sxy += (c12 * (traction[e, 0] * i1y + traction[e, 1] * i1x)
                    + 2.0 * (c_tt * tx * ty + c_tn * (tx * ny + nx * ty) + c_nn * nx * ny))
        out[p, 0], out[p, 1], out[p, 2] = cd * sxx, cd * syy, cd * sxy
    return out


def _load_stress_quadrature(points, pieces, traction, nu):
    """`_load_stress` by the adaptive quadrature of the element kernels (`_rule`), for the tests."""
    M, P = points.shape[0], pieces.shape[0]
    out = np.zeros((M, 3))
    cd = 1.0 / (4.0 * np.pi * (1.0 - nu))
    c12 = 1.0 - 2.0 * nu
    work = _workspace()
    for p in range(M):
        px, py = points[p, 0], points[p, 1]
        for e in range(P):
            ax, ay, bx, by = pieces[e, 0], pieces[e, 1], pieces[e, 2], pieces[e, 3]
            L = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            if L == 0.0:
                continue
            ts, ws = _rule(px, py, ax, ay, bx, by, work)
            t0, t1 = traction[e, 0], traction[e, 1]
            for q in range(ts.size):
                rx, ry = ax + ts[q] * (bx - ax) - px, ay + ts[q] * (by - ay) - py
                iq = 1.0 / (rx * rx + ry * ry)
                ux, uy = 2.0 * rx * rx * iq, 2.0 * ry * ry * iq
                f = cd * L * ws[q] * iq
                out[p, 0] += ((c12 + ux) * rx * t0 + (ux - c12) * ry * t1) * f
                out[p, 1] += ((uy - c12) * rx * t0 + (c12 + uy) * ry * t1) * f
                out[p, 2] += ((c12 + ux) * ry * t0 + (c12 + uy) * rx * t1) * f
    return out


_load_stress_serial = njit(cache=True, fastmath=FASTMATH, error_model="numpy")(_twin(_load_stress, "_serial"))
load_stress_quadrature = njit(cache=True)(_load_stress_quadrature)
load_rhs_quadrature = njit(cache=True)(_load_rhs_quadrature)
_load_stress_parallel = njit(cache=True, parallel=True, fastmath=FASTMATH,
                             error_model="numpy")(_twin(_load_stress, "_parallel"))


def load_stress(points, pieces, traction, nu):
    """∫D t over the pieces at interior points: (M,3) [sxx, syy, sxy] (the direct term of Eq. 4–6);
    pieces (P,4) segments (ax, ay, bx, by), traction (P,2) constant on each."""
    kernel = _load_stress_parallel if points.shape[0] * pieces.shape[0] * 8 > PARALLEL_WORK else _load_stress_serial
    return kernel(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(pieces, dtype=float),
                  np.ascontiguousarray(traction, dtype=float), float(nu))


@njit(cache=True, fastmath={"contract", "reassoc"})
def matvec32(A, x):
    """A @ x for A (m,n) float32 stored, x (n,) float64, summed in float64: (m,).

    A cached shape keeps its samples' S map in float32 (entries to 6e-8; the stress at the samples
    to 5e-8 of its largest value on the suite grains): half the memory a shape holds, and a warm
    check reads 1.2 MB instead of 2.5 (0.11 ms instead of 0.24 for 413 samples × 128 elements).
    """
    m, n = A.shape
    out = np.empty(m)
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out
