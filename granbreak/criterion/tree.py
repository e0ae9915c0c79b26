"""Breakage criterion: damaged domain {ψ ≥ ε} (Eq. 2), connection points (Eq. 7), load factor.

The damaged domain grows from every loaded contact as ψ's level falls. A merge tree over the
sample graph (union-find in decreasing ψ, i.e. Kruskal's maximum spanning tree) gives every
level at which two contacts' domains first join and the sample where they join (a saddle of ψ),
and the tree path from that saddle to each contact: the discrete ridge (Eq. 8) a crack follows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


MAX_CONTACTS = 62
SEED_SPACINGS = 1.5      # a contact's zone reaches at least this many sample spacings from its arc


@njit(cache=True)
def _find(parent, a):
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def merge_tree(psi, indptr, indices, seed_mask):
    """Union-find over samples in decreasing ψ.

    Returns joins (J,3) int64 rows (sample, mask_a, mask_b) in decreasing level, and the tree
    edges (E,2) of the maximum spanning forest.
    """
    M = psi.size
    order = np.argsort(-psi)
    parent = np.arange(M)
    mask = seed_mask.copy()
    done = np.zeros(M, dtype=np.bool_)
    joins = np.zeros((M, 3), dtype=np.int64)
    edges = np.zeros((M, 2), dtype=np.int64)
    nj = 0
    ne = 0
    for v in order:
        done[v] = True
        for q in range(indptr[v], indptr[v + 1]):
            u = indices[q]
            if not done[u]:
                continue
            ru = _find(parent, u)
            rv = _find(parent, v)
            if ru == rv:
                continue
            ma, mb = mask[ru], mask[rv]
            if ma != 0 and mb != 0 and (ma & mb) == 0:
                joins[nj, 0], joins[nj, 1], joins[nj, 2] = v, ma, mb
                nj += 1
            parent[ru] = rv
            mask[rv] = ma | mb
            edges[ne, 0], edges[ne, 1] = u, v
            ne += 1
    return joins[:nj], edges[:ne]


@dataclass
class Join:
    """Two groups of contacts whose damaged domains join at `level` (ψ of the connection point)."""

    sample: int
    point: np.ndarray
    level: float
    side_a: list
    side_b: list




def arc_segments(boundary, intervals) -> tuple[np.ndarray, np.ndarray]:
    """The loaded arcs of contacts as straight pieces of the outline: segments (S,4) (ax, ay, bx, by)
    and the contact of each (S,); contact k's arc is the outline between its interval's ends
    intervals[k] = (a, b) in arc length (b − a ≤ perimeter; a zero-length arc is its point)."""
    iv = np.asarray(intervals, dtype=float).reshape(-1, 2)
    P, sv = boundary.perimeter, boundary.s_vertex
    a = np.mod(iv[:, 0], P)
    b = a + np.maximum(iv[:, 1] - iv[:, 0], 0.0)
    ext = np.concatenate([sv[:-1], sv[:-1] + P, [2 * P]])                  # vertices over two turns
    first = np.searchsorted(ext, a, side="right") - 1
    last = np.maximum(np.searchsorted(ext, b, side="left") - 1, first)
    count = last - first + 1
    k = np.repeat(np.arange(len(iv)), count)
    e = first[k] + np.arange(len(k)) - np.repeat(np.cumsum(count) - count, count)
    lo, hi = np.maximum(ext[e], a[k]), np.minimum(ext[e + 1], b[k])
    pts = boundary.point(np.concatenate([lo, hi]))
    return np.column_stack([pts[:len(k)], pts[len(k):]]), k


def contact_zones(points, h, arcs, depth) -> np.ndarray:
    """Bit mask per sample of the contact whose zone it lies in (Eq. 2: where its damaged domain
    starts): the samples within max(depth, SEED_SPACINGS × h) of contact k's loaded arc (the outline
    over its load interval; arcs: (segments, contact of each) of `arc_segments`) — a physical depth,
    so that the singular structure of ψ at a contact's edges and at a corner under it stays inside
    its zone at every resolution; a sample in several zones belongs to the nearest arc, so the masks
    do not depend on the contacts' order; a contact whose zone holds no sample gets its nearest one.
    depth [m]: scalar or (K,)."""
    seg, owner = arcs
    K = int(owner.max()) + 1 if len(owner) else 0
    if K > MAX_CONTACTS:
        raise ValueError(f"at most {MAX_CONTACTS} contacts per particle are supported, got {K}.")
    if not K:
        return np.zeros(len(points), dtype=np.int64)
    reach = np.maximum(np.asarray(depth, dtype=float) * np.ones(K), SEED_SPACINGS * h)
    return _zone_masks(np.ascontiguousarray(points, dtype=float), seg, owner, reach)


@njit(cache=True)
def arc_distances(points, seg, owner, K):
    """Distances (M, K) in the plane from points (M,2) to each of K contacts' loaded arcs, given as
    segments (S,4) of contacts owner (S,) (`arc_segments`): continuous in the points and the arcs."""
    M = points.shape[0]
    dist = np.full((M, K), np.inf)
    for q in range(seg.shape[0]):
        k = owner[q]
        ax, ay = seg[q, 0], seg[q, 1]
        dx, dy = seg[q, 2] - ax, seg[q, 3] - ay
        ll = dx * dx + dy * dy
        for m in range(M):
            px, py = points[m, 0] - ax, points[m, 1] - ay
            t = 0.0 if ll == 0.0 else min(1.0, max(0.0, (px * dx + py * dy) / ll))
            d = np.hypot(px - t * dx, py - t * dy)
            if d < dist[m, k]:
                dist[m, k] = d
    return dist


@njit(cache=True)
def _zone_masks(points, seg, owner, reach):
    """`contact_zones` on validated arrays: segments (S,4) of contacts owner (S,), reach (K,)."""
    M, K = points.shape[0], reach.shape[0]
    dist = arc_distances(points, seg, owner, K)
    mask = np.zeros(M, dtype=np.int64)
    held = np.zeros(K, dtype=np.bool_)
    for m in range(M):
        best, arg = np.inf, -1
        for k in range(K):
            if dist[m, k] <= reach[k] and dist[m, k] < best:
                best, arg = dist[m, k], k
        if arg >= 0:
            mask[m] = np.int64(1) << arg
            held[arg] = True
    for k in range(K):                                   # none within reach: the nearest sample
        if not held[k]:
            best, arg = np.inf, 0
            for m in range(M):
                if dist[m, k] < best:
                    best, arg = dist[m, k], m
            mask[arg] = np.int64(1) << k
    return mask


def seed_masks(points, h, contact_points, radius):
    """Bit mask per sample of the contacts whose damaged domain it seeds (samples within `radius`)."""
    if len(contact_points) > MAX_CONTACTS:
        raise ValueError(f"at most {MAX_CONTACTS} contacts per particle are supported, got {len(contact_points)}.")
    mask = np.zeros(len(points), dtype=np.int64)
    if not len(contact_points):
        return mask
    c = np.ascontiguousarray(contact_points, dtype=float).reshape(-1, 2)
    reach = np.maximum(np.asarray(radius, dtype=float).reshape(-1), SEED_SPACINGS * h) * np.ones(len(c))
    return _seed_masks(np.ascontiguousarray(points, dtype=float), c, reach)


@njit(cache=True)
def _seed_masks(points, c, reach):
    """`seed_masks` on validated arrays: samples within reach[k] of contact k (at least the nearest
    ones) seed it; a sample seeds only its first contact."""
    M, K = points.shape[0], c.shape[0]
    mask = np.zeros(M, dtype=np.int64)
    for k in range(K):
        r2 = reach[k] * reach[k]
        best, hit = np.inf, False
        for m in range(M):
            d2 = (points[m, 0] - c[k, 0]) ** 2 + (points[m, 1] - c[k, 1]) ** 2
            best = min(best, d2)
            if d2 <= r2:
                hit = True
                if mask[m] == 0:
                    mask[m] = np.int64(1) << k
        if not hit:                                         # none near: the nearest sample(s)
            for m in range(M):
                d2 = (points[m, 0] - c[k, 0]) ** 2 + (points[m, 1] - c[k, 1]) ** 2
                if d2 == best and mask[m] == 0:
                    mask[m] = np.int64(1) << k
    return mask


def joins(points, psi, indptr, indices, mask, h, field=None):
    """All joins in decreasing level, with connection points refined to ∇ψ = 0 (Eq. 7).

    field(points) -> ψ evaluates the landscape at new points (NaN outside the particle;
    field(points, predict=True) only marks them: NaN outside); without it levels stay at samples.
    """
    raw, edges = merge_tree(psi, indptr, indices, mask)
    bits = lambda m: [k for k in range(int(m).bit_length()) if (int(m) >> k) & 1]
    found = points[raw[:, 0]], psi[raw[:, 0]]
    if field is not None and len(raw):
        found = refine_saddles(points, psi, raw[:, 0], h, field)
    joined = [Join(int(v), p, float(level), bits(ma), bits(mb)) for (v, ma, mb), p, level in zip(raw, *found)]
    return (in_level_order(joined, points, mask) if field is not None else joined), edges


def in_level_order(found, points, mask):
    """Joins in decreasing refined level, each side the contacts joined above that level.

    The merge tree orders joins by their samples' ψ; refining a saddle moves its level by a fraction
    of a spacing's change of ψ, and two saddles of nearly equal level can swap. The tree's sides then
    belong to the samples' order: a harvested DEM grain joined contact 3 with 0 and then {0, 3}
    with 1 by the samples, where the refined saddle of 0 and 1 lies higher — the chip test saw the
    pair (3, 0), which chips, not (3, 1), which cuts, and held at load factor 1.105 where the
    converged one is 0.669 breaking (a 0.1 % move of the contacts swapped the order and broke it at
    0.655). Each join is the edge between the contacts of its two sides whose zones come nearest to
    its connection point; taken in the refined levels' order (Kruskal over the contacts), each join's
    sides are the groups of contacts its level sees. A join of two groups already joined above it (a
    contact's zone in two parts, which meet the other contact twice) stays as the tree gave it.
    Where the two orders agree and every zone is in one part, the joins are as the tree gave them
    (a zone in two parts counts as its contact: a later part's join gets the contact's whole group;
    4 of 659 harvested load factors changed in all)."""
    if len(found) < 2:
        return found
    K = int(max(max(j.side_a + j.side_b) for j in found)) + 1
    owner, sample = np.nonzero(((mask[None, :] >> np.arange(K)[:, None]) & 1).astype(bool))
    at = np.array([j.point for j in found])
    d = np.full((len(found), K), np.inf)
    if len(sample):
        gap = np.hypot(points[sample, 0][None, :] - at[:, :1], points[sample, 1][None, :] - at[:, 1:2])
        np.minimum.at(d.T, owner, gap.T)              # (K, J): each zone's nearest sample to each join

    def nearest(i, side):
        return side[0] if len(side) == 1 else side[int(d[i, side].argmin())]

    edges = [(nearest(i, j.side_a), nearest(i, j.side_b)) for i, j in enumerate(found)]
    group = {k: [k] for k in range(K)}
    root = np.arange(K)                               # union-find over the contacts (merge_tree's `_find`)
    ordered = []
    for i in sorted(range(len(found)), key=lambda i: -found[i].level):
        a, b = int(_find(root, edges[i][0])), int(_find(root, edges[i][1]))
        j = found[i]
        if a == b:              # two parts of the same contacts' zones meet again: as the tree gave it
            ordered.append(j)
            continue
        ordered.append(Join(j.sample, j.point, j.level, sorted(group[a]), sorted(group[b])))
        root[a] = b
        group[b] = group[b] + group.pop(a)
    return ordered


STENCIL = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1], [1, 1]], dtype=float)   # (spacings)
POLISH_STEPS = 1         # Newton iterations on the exact ψ after the fit to the samples


def refine_saddles(points, psi, samples, h, field, iterations: int = POLISH_STEPS):
    """Connection points (J,2) near the samples where ∇ψ = 0, and ψ there (J,).

    First the stationary point of a least-squares quadratic of the sampled ψ within 2.5 h, then
    Newton iterations with ψ evaluated exactly (`field`, NaN outside the particle) on a 6-point
    stencil of spacing h/4; the last step takes the level of the stencil's quadratic, ψ0 + ½ g·s,
    without an evaluation (`field(x, predict=True)` only says which points are inside: NaN
    outside). The fit is only as good as a quadratic over 2.5 spacings: on 12 packing grains at grid
    24 it left the load factor up to 0.8 % off, the stencil step 0.35 %. A point keeps its last
    accepted estimate where the fit is singular or steps more than 1.5 h, the stencil is not a
    saddle (det H ≥ 0) or steps more than h, the point leaves the particle, or the level would
    change by more than 25 % from the sample's (a saddle moves its level little).
    """
    samples = np.asarray(samples, dtype=np.int64)
    start = psi[samples].astype(float)
    best, level = points[samples].copy(), start.copy()     # the last point whose ψ was accepted
    step = saddle_steps(points, psi, samples, 2.5 * h)
    fit = np.all(np.isfinite(step), axis=1) & (np.hypot(*step.T) <= 1.5 * h)
    x = best.copy()
    x[fit] += step[fit]
    d = 0.25 * h
    for it in range(iterations):
        v = _values(field, (x[:, None, :] + d * STENCIL[None]).reshape(-1, 2)).reshape(-1, len(STENCIL))
        seen, go, step, half = _stencil_step(np.ascontiguousarray(v), start, d, h)
        best[seen], level[seen] = x[seen], v[seen, 0]
        x = best.copy()
        x[go] += step[go]
        if it == iterations - 1:             # the last step's level from the stencil's quadratic,
            ahead = level + half                                      # ψ0 + ½ g·s, no evaluation,
            go &= np.abs(ahead - start) <= 0.25 * start
            go[go] = np.isfinite(field(x[go], predict=True)) if go.any() else go[go]
            best[go], level[go] = x[go], ahead[go]
    return best, level


@njit(cache=True, error_model="numpy")
def _stencil_step(v, start, d, h):
    """Newton step of each stencil (J,6) of spacing d (STENCIL): whether its centre value was seen
    (all finite, within 25 % of start), whether to take the step (seen, a saddle: det H < 0, and no
    longer than h), the step −H⁻¹g (J,2) and ½ g·step (J,)."""
    J = v.shape[0]
    seen = np.zeros(J, dtype=np.bool_)
    go = np.zeros(J, dtype=np.bool_)
    step = np.empty((J, 2))
    half = np.empty(J)
    for j in range(J):
        v0, v1, v2, v3, v4, v5 = v[j, 0], v[j, 1], v[j, 2], v[j, 3], v[j, 4], v[j, 5]
        finite = True
        for c in range(6):
            finite &= np.isfinite(v[j, c])
        seen[j] = finite and abs(v0 - start[j]) <= 0.25 * start[j]
        gx, gy = (v1 - v2) / (2 * d), (v3 - v4) / (2 * d)
        hxx = (v1 - 2 * v0 + v2) / d**2
        hyy = (v3 - 2 * v0 + v4) / d**2
        hxy = (v5 - v1 - v3 + v0) / d**2                   # one-sided: O(d) is enough for a step
        det = hxx * hyy - hxy**2
        sx, sy = -(hyy * gx - hxy * gy) / det, -(hxx * gy - hxy * gx) / det
        step[j, 0], step[j, 1] = sx, sy
        half[j] = 0.5 * (gx * sx + gy * sy)
        go[j] = seen[j] and det < 0 and np.hypot(sx, sy) <= h
    return seen, go, step, half


def _values(field, points):
    """field at points (k,2) → (k,), NaN where it rejects a point (outside the particle)."""
    try:
        return np.asarray(field(points), dtype=float)
    except ValueError:
        return np.array([_value_or_nan(field, p) for p in points])


@njit(cache=True)
def saddle_steps(points, psi, samples, radius):
    """Newton steps −H⁻¹g (J,2) to the stationary points of least-squares quadratics of ψ fitted to the
    samples within `radius` of each of samples (J,); NaN where the fit or H is singular."""
    J, M = samples.size, points.shape[0]
    steps = np.full((J, 2), np.nan)
    a = np.empty(6)
    for q in range(J):
        cx, cy = points[samples[q], 0], points[samples[q], 1]
        N = np.zeros((6, 7))                      # normal equations, right-hand side in column 6
        n = 0
        for m in range(M):
            x, y = (points[m, 0] - cx) / radius, (points[m, 1] - cy) / radius
            if x * x + y * y > 1.0:
                continue
            a[0], a[1], a[2], a[3], a[4], a[5] = 1.0, x, y, 0.5 * x * x, x * y, 0.5 * y * y
            for i in range(6):
                for k in range(6):
                    N[i, k] += a[i] * a[k]
                N[i, 6] += a[i] * psi[m]
            n += 1
        if n < 6:
            continue
        coef = _solve6(N)
        if coef[0] != coef[0]:
            continue
        gx, gy = coef[1] / radius, coef[2] / radius
        hxx, hxy, hyy = coef[3] / radius**2, coef[4] / radius**2, coef[5] / radius**2
        det = hxx * hyy - hxy * hxy
        if det == 0.0:
            continue
        steps[q, 0] = -(hyy * gx - hxy * gy) / det
        steps[q, 1] = -(hxx * gy - hxy * gx) / det
    return steps


@njit(cache=True)
def _solve6(N):
    """Gaussian elimination with partial pivoting of a (6,7) augmented system; NaN if singular."""
    A = N.copy()
    scale = 0.0
    for i in range(6):
        scale = max(scale, abs(A[i, i]))
    for c in range(6):
        p = c
        for r in range(c + 1, 6):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if abs(A[p, c]) <= 1e-12 * scale:
            return np.full(6, np.nan)
        for k in range(7):
            A[c, k], A[p, k] = A[p, k], A[c, k]
        for r in range(c + 1, 6):
            f = A[r, c] / A[c, c]
            for k in range(c, 7):
                A[r, k] -= f * A[c, k]
    x = np.empty(6)
    for c in range(5, -1, -1):
        s = A[c, 6]
        for k in range(c + 1, 6):
            s -= A[c, k] * x[k]
        x[c] = s / A[c, c]
    return x


def _value_or_nan(field, p):
    try:
        return float(field(p[None])[0])
    except ValueError:
        return np.nan


def forest(edges, n):
    """The spanning forest's edges (E,2) over n samples as a symmetric CSR adjacency (indptr, indices)."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    order = np.argsort(src, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
    return indptr, dst[order]


def tree_path(tree, start, targets):
    """Path (samples) in the spanning forest `tree` = (indptr, indices) from `start` to the nearest
    (by hops) of `targets` (sample numbers, or a boolean mask over the samples); [start] when no
    target is connected to it."""
    indptr, indices = tree
    targets = np.asarray(targets)
    if targets.dtype != np.bool_:
        is_target = np.zeros(len(indptr) - 1, dtype=np.bool_)
        is_target[targets.astype(np.int64)] = True
        targets = is_target
    return _bfs_path(indptr, indices, int(start), targets)


@njit(cache=True)
def _bfs_path(indptr, indices, start, is_target):
    n = indptr.size - 1
    pred = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    queue[0] = start
    pred[start] = start
    head, tail, hit = 0, 1, -1
    while head < tail:
        v = queue[head]
        head += 1
        if is_target[v]:
            hit = v
            break
        for q in range(indptr[v], indptr[v + 1]):
            u = indices[q]
            if pred[u] < 0:
                pred[u] = v
                queue[tail] = u
                tail += 1
    if hit < 0:
        return np.array([start], dtype=np.int64)
    length = 1
    v = hit
    while v != start:
        v = pred[v]
        length += 1
    path = np.empty(length, dtype=np.int64)
    v = hit
    for k in range(length - 1, -1, -1):
        path[k] = v
        v = pred[v]
    return path
