"""Arbiter arrays → per-body contact loads: averaged over steps, in each body's frame, and with
application points that keep each body in moment balance. Pure numpy: no pymunk here (the
arrays come from `arbiters.read_arbiters`, or from any engine that gives per-pair impulses and
contact-point spans).

**Why not the mean of an arbiter's two points.** pymunk solves one impulse per contact point but
gives one total impulse per arbiter (arbiters.py). Applied at the mean of the arbiter's two points,
the forces on a grain no longer balance its moments: on oedometer_small's packing, relaxed after its
first stage, 33 % of the grains had a relative residual above `bem.RESIDUAL_TOL` (0.05) that way
(`python benchmarks/contact_balance.py`), and averaging over steps does not remove it (the bias is
the same every step). The true point of each arbiter's resultant lies on the segment between its two
points, where the per-point impulses put it, and the solver leaves the grain balanced.

**What `balanced` does instead.** Every entry e (one arbiter in one step, on one side) puts its
impulse J_e somewhere on the segment of its two points, p_e + t_e d_e, t_e ∈ [0, 1]; a body's net
moment (about its centre) is then linear in the t of its entries, one equation per body. Of the t
that zero it, the one nearest the midpoints (min Σ (t_e − ½)²) with the box [0, 1] enforced:
t = clip(½ + λ a, 0, 1), a_e = d_e × J_e, λ the root of the monotone piecewise-linear Σ a_e t_e(λ)
(or the box corner nearest it when no t in the box balances). Entries, not pairs, get their own t:
a fragment of several convex pieces touches one neighbour through several arbiters at different
places (up to six seen on one pair), whose points no single segment represents. Each contact (a
body pair) then acts along the line with the moment its entries add up to, at the point where that
line enters the grain's outline (`onto_outline`, where the core's projection leaves it), with the
widest patch centred on its mean t inside its mean span, 2 min(t, 1 − t) |d|, so a load spread over
a face stays spread.

**Reproducibility.** pymunk lists its arbiters in memory-address order. Bodies are keyed by a
stable integer (a grain id, not `Body.id`), and the entries are summed in an order sorted on every
column: entries of one pair that tie in the columns sorted on but not in the others would otherwise
stay in address order (sorted on impulse and first point only, one grain's contact differed in the
last bit between two processes at 1e9 Pa, and from there the whole trajectory).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POINT_RULES = ("balanced", "mid")
MERGE = 0.02           # a pair's entries closer along the outline than this × perimeter are one contact
FORCE_FLOOR = 1e-4     # contacts below this × the largest contact force carry no load that matters


@dataclass(frozen=True)
class PairLoads:
    """Contact loads of body pairs averaged over steps. Per pair (m of them): keys (m,2) stable body
    keys, A < B; force (m,2) time-averaged force on body A (B gets −force); point (m,2,2) per side
    (A, B) the impulse-weighted mean of its entries' midpoints, world frame; width (m,2) per side the
    impulse-weighted mean of its entries' point spans. Per entry (E of them, one arbiter in one step,
    sorted): pair (E,) its pair; impulse (E,2) its impulse on A / (steps × dt), its share of the
    time-averaged force; point_a, point_b (E,2,2) its two contact points on A and on B, in the order
    of the impulse's tangent."""

    keys: np.ndarray
    force: np.ndarray
    point: np.ndarray
    width: np.ndarray
    pair: np.ndarray
    impulse: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray


def stable_keys(ids, key_of) -> np.ndarray:
    """ids (any shape) of pymunk bodies → the integer keys of the mapping key_of (id → key);
    ValueError naming an id without a key."""
    ids = np.asarray(ids, dtype=np.uintp)
    known = np.array(sorted(key_of), dtype=np.uintp)
    codes = np.array([key_of[int(i)] for i in known], dtype=np.int64)
    at = np.searchsorted(known, ids) if len(known) else np.zeros(ids.shape, dtype=int)
    at = np.minimum(at, max(len(known) - 1, 0))
    bad = (known[at] != ids) if len(known) else np.ones(ids.shape, dtype=bool)
    if np.any(bad):
        raise ValueError(f"body id {int(ids[bad].ravel()[0])} has no key: key_of must map every body "
                         f"that touches another (grains, walls, the static body) to an integer.")
    return codes[at]


def pair_loads(steps, dt: float, key_of) -> PairLoads:
    """The arbiters of several steps (a sequence of ArbiterData-like records with ids, impulse,
    point_a, point_b) → loads per body pair averaged over them: force = Σ impulse / (len(steps) dt);
    contact points weighted by the impulse magnitude of their step. key_of: pymunk body id → stable
    integer key (pairs are ordered and summed by these, never by ids).

    Each entry's two points are put in one order first — along the tangent of its impulse — so an
    arbiter whose pymunk point order flips between steps still averages to its span."""
    n = len(steps)
    if n == 0 or not dt > 0:
        raise ValueError(f"pair_loads needs at least one step and dt > 0, got {n} steps, dt={dt!r}.")
    ids = np.concatenate([np.asarray(s.ids).reshape(-1, 2) for s in steps])
    if len(ids) == 0:
        return PairLoads(np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)),
                         np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2, 2)))
    imp = np.concatenate([np.asarray(s.impulse, dtype=float).reshape(-1, 2) for s in steps])
    pa = np.concatenate([np.asarray(s.point_a, dtype=float).reshape(-1, 2, 2) for s in steps])
    pb = np.concatenate([np.asarray(s.point_b, dtype=float).reshape(-1, 2, 2) for s in steps])
    keys = stable_keys(ids, key_of)
    swap = keys[:, 0] > keys[:, 1]                           # key A < key B
    keys[swap] = keys[swap][:, ::-1]
    imp[swap] = -imp[swap]
    pa[swap], pb[swap] = pb[swap], pa[swap].copy()
    tangent = np.column_stack([-imp[:, 1], imp[:, 0]])
    flip = np.einsum("ij,ij->i", pa[:, 1] - pa[:, 0], tangent) < 0
    pa[flip], pb[flip] = pa[flip][:, ::-1], pb[flip][:, ::-1]
    order = np.lexsort((pb[:, 1, 1], pb[:, 1, 0], pb[:, 0, 1], pb[:, 0, 0], pa[:, 1, 1], pa[:, 1, 0],
                        pa[:, 0, 1], pa[:, 0, 0], imp[:, 1], imp[:, 0], keys[:, 1], keys[:, 0]))
    keys, imp, pa, pb = keys[order], imp[order], pa[order], pb[order]
    new = np.ones(len(keys), dtype=bool)                     # sorted: a pair's entries are consecutive
    new[1:] = np.any(keys[1:] != keys[:-1], axis=1)
    inv = np.cumsum(new) - 1
    pairs = keys[new]
    m = len(pairs)
    cnt = np.bincount(inv, minlength=m)
    force = np.zeros((m, 2))
    np.add.at(force, inv, imp)
    force /= n * dt
    w = np.hypot(imp[:, 0], imp[:, 1])
    wsum = np.zeros(m)
    np.add.at(wsum, inv, w)
    ww = np.where(wsum[inv] == 0, 1.0, w)                    # a pair never pushed: plain means
    wsum = np.where(wsum == 0, cnt, wsum)
    point, width = np.zeros((m, 2, 2)), np.zeros((m, 2))
    for side, pts in enumerate((pa, pb)):
        mid = np.zeros((m, 2))
        np.add.at(mid, inv, 0.5 * (pts[:, 0] + pts[:, 1]) * ww[:, None])
        point[:, side] = mid / wsum[:, None]
        d = pts[:, 1] - pts[:, 0]
        wide = np.zeros(m)
        np.add.at(wide, inv, np.hypot(d[:, 0], d[:, 1]) * ww)
        width[:, side] = wide / wsum
    return PairLoads(pairs, force, point, width, inv, imp / (n * dt), pa, pb)


def _cross(p, f):
    return p[..., 0] * f[..., 1] - p[..., 1] * f[..., 0]


def _root(a: np.ndarray, target: float) -> np.ndarray:
    """t = clip(½ + λ a, 0, 1) with Σ a t = target (exact, on the breakpoints of the piecewise-linear
    sum), or the box corner nearest it when the target is out of reach."""
    lo, hi = np.minimum(a, 0).sum(), np.maximum(a, 0).sum()
    if target >= hi:
        return np.where(a > 0, 1.0, np.where(a < 0, 0.0, 0.5))
    if target <= lo:
        return np.where(a < 0, 1.0, np.where(a > 0, 0.0, 0.5))
    nz = a[a != 0]
    lam = np.unique(np.concatenate([0.5 / nz, -0.5 / nz]))
    values = (a[None, :] * np.clip(0.5 + lam[:, None] * a[None, :], 0.0, 1.0)).sum(axis=1)
    j = int(np.searchsorted(values, target))                 # g is non-decreasing in λ
    j = min(max(j, 1), len(lam) - 1)
    x0, x1, g0, g1 = lam[j - 1], lam[j], values[j - 1], values[j]
    x = x0 if g1 == g0 else x0 + (target - g0) * (x1 - x0) / (g1 - g0)
    return np.clip(0.5 + x * a, 0.0, 1.0)


def min_norm(a: np.ndarray, group: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per entry t ∈ [0, 1] with Σ_{e in g} a_e t_e = target[g] for each group g and the least
    Σ (t_e − ½)²: t = clip(½ + λ_g a, 0, 1) (module docstring); a group whose target is out of reach
    gets the box corner nearest it. a (E,), group (E,) integers in [0, len(target))."""
    a = np.asarray(a, dtype=float)
    group = np.asarray(group, dtype=np.int64)
    target = np.asarray(target, dtype=float)
    n = len(target)
    sum_a, sum_a2 = np.bincount(group, a, n), np.bincount(group, a * a, n)
    lam = np.where(sum_a2 > 0, (target - 0.5 * sum_a) / np.where(sum_a2 > 0, sum_a2, 1.0), 0.0)
    t = 0.5 + lam[group] * a
    for g in np.unique(group[(t < 0) | (t > 1)]):            # the box binds: the exact root
        sel = group == g
        t[sel] = _root(a[sel], target[g])
    return t


def balance(first: np.ndarray, second: np.ndarray, forces: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Per contact the parameter t ∈ [0, 1] of its point on the segment first → second (k,2 each,
    about each body's centre) that zeroes its body's net moment Σ (first + t (second − first)) × F
    with the least Σ (t − ½)² (`min_norm`). body (k,): the body index of each contact."""
    uniq, inv = np.unique(body, return_inverse=True)
    inv = inv.ravel()
    target = -np.bincount(inv, _cross(first, forces), len(uniq))
    return min_norm(_cross(second - first, forces), inv, target)


def onto_outline(vertices, points, forces) -> np.ndarray:
    """Each point (k,2) moved along its force's line of action (k,2) to where that line enters the
    polygon `vertices` (n,2) nearest to the point — the moment of the force is unchanged; a point
    whose line misses the polygon (a pulling or zero force) goes to the nearest boundary point."""
    v = np.asarray(vertices, dtype=float)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    f = np.asarray(forces, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return p.copy()
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    e0 = v
    e = np.roll(v, -1, axis=0) - v                          # edges (n,2)
    outward = np.column_stack([e[:, 1], -e[:, 0]]) * np.sign(area2)
    mag = np.hypot(f[:, 0], f[:, 1])
    u = f / np.where(mag > 0, mag, 1.0)[:, None]
    # p + s u = e0 + r e  →  s, r by Cramer's rule, per (point, edge)
    den = _cross(u[:, None, :], e[None, :, :])             # u × e
    w = e0[None, :, :] - p[:, None, :]
    ok = den != 0
    den_safe = np.where(ok, den, 1.0)
    s = _cross(w, e[None, :, :]) / den_safe
    r = _cross(w, u[:, None, :]) / den_safe
    enters = ok & (r >= 0) & (r <= 1) & (np.einsum("kj,nj->kn", u, outward) < 0) & (mag[:, None] > 0)
    s = np.where(enters, s, np.inf)
    best = np.argmin(np.abs(s), axis=1)
    s_best = s[np.arange(len(p)), best]
    out = p + np.where(np.isfinite(s_best), s_best, 0.0)[:, None] * u
    miss = ~np.isfinite(s_best)
    if np.any(miss):
        from granbreak.geometry import Boundary
        b = Boundary(v)
        arc, _ = b.project_many(p[miss])
        out[miss] = b.point(arc)
    return out


def _arc_groups(s: np.ndarray, gap: float, perimeter: float) -> np.ndarray:
    """Group labels (0, 1, ...) of arc lengths s on a closed boundary: runs closer than gap."""
    order = np.argsort(s, kind="stable")
    ss = s[order]
    gaps = np.diff(np.append(ss, ss[0] + perimeter))          # from each to the next, cyclic
    cut = gaps >= gap
    label = np.zeros(len(s), dtype=np.int64)
    if not cut.any():
        return label
    start = int(np.flatnonzero(cut)[0]) + 1                 # a run starts after a big gap
    rolled = np.roll(np.arange(len(s)), -start)
    run = np.concatenate([[0], np.cumsum(cut[rolled][:-1])])
    label[order[rolled]] = run
    return label


def body_loads(pairs: PairLoads, keys, position, angle, centres=None, outlines=None,
               points: str = "balanced", floor: float = FORCE_FLOOR, merge: float = MERGE) -> dict:
    """Per-body contacts in each body's frame: dict key -> (points (k,2), forces (k,2) ON the body,
    widths (k,), 0: no span), for the bodies `keys` (B,) at poses position (B,2), angle (B,) (the
    pose a body frame is defined by: x_world = R(angle) x_body + position).

    centres (B,2): the points moments are balanced about, body frame (None: the origins);
    outlines: key -> (n,2) body-frame polygon. With an outline, a pair's entries whose midpoints lie
    closer along it than merge × its perimeter make one contact, entries farther apart separate
    ones (a non-convex fragment touches one neighbour through several of its convex pieces: 2-6
    arbiters seen on one pair, whose resultant's line of action can miss the grain), and each point
    is moved onto the outline along its line of action; without, a pair is one contact.
    points: "balanced" (module docstring) or "mid" — each pair's impulse-weighted mean point, the
    full span as width, no balancing (the read granbreak used before, kept for comparison);
    floor: contacts whose force is below floor × the largest one are dropped. A rattler beside a
    loaded packing keeps contacts of 1e-24 N (pymunk's round-off) to 1e-5 N beside 10-50 N while it
    still creeps: their residuals (0.05-1.0 seen) are noise or motion, and at 1e-4 of the largest
    force a grain is no breakage candidate (ψ is homogeneous in the loads)."""
    if points not in POINT_RULES:
        raise ValueError(f"points must be one of {POINT_RULES}, got {points!r}.")
    keys = np.asarray(keys, dtype=np.int64)
    position = np.asarray(position, dtype=float).reshape(-1, 2)
    angle = np.asarray(angle, dtype=float).reshape(-1)
    index = {int(k): i for i, k in enumerate(keys)}
    m = len(pairs.keys)
    body = np.array([[index.get(int(x), -1) for x in row] for row in pairs.keys], dtype=int).reshape(m, 2)
    if points == "mid":
        return _mid(pairs, keys, body, position, angle, floor)
    # rows: (entry, side) on a body of `keys`
    e_idx, e_side = np.nonzero(body[pairs.pair] >= 0)
    pair = pairs.pair[e_idx]
    k = body[pair, e_side]
    c, s = np.cos(angle[k]), np.sin(angle[k])

    def to_body(x):                                          # Rᵀ x, row by row
        return np.column_stack([c * x[:, 0] + s * x[:, 1], -s * x[:, 0] + c * x[:, 1]])

    pts = np.where((e_side == 0)[:, None, None], pairs.point_a[e_idx], pairs.point_b[e_idx])
    first, second = to_body(pts[:, 0] - position[k]), to_body(pts[:, 1] - position[k])
    j = to_body(pairs.impulse[e_idx] * np.where(e_side == 0, 1.0, -1.0)[:, None])
    mid = 0.5 * (first + second)
    # contacts: rows of one (body, pair) that lie together along the outline
    group = np.zeros(len(k), dtype=np.int64)
    if outlines is not None:
        from granbreak.geometry import Boundary
        by = np.lexsort((pair, k))                           # rows of one body, then of one pair, together
        cuts = np.flatnonzero(np.diff(k[by])) + 1
        for rows in np.split(by, cuts):
            key = int(keys[k[rows[0]]]) if len(rows) else None
            if key not in outlines:
                continue
            bound = Boundary(np.asarray(outlines[key], dtype=float))
            arc, _ = bound.project_many(mid[rows])
            starts = np.flatnonzero(np.diff(pair[rows])) + 1
            gap = merge * bound.perimeter
            for sel, a in zip(np.split(rows, starts), np.split(arc, starts)):
                if len(sel) > 1 and a.max() - a.min() >= gap:     # else one stretch (most pairs)
                    group[sel] = _arc_groups(a, gap, bound.perimeter)
    order = np.lexsort((group, e_side, pair, k))             # contacts in body, pair, side, group order
    k, pair, e_side, group = k[order], pair[order], e_side[order], group[order]
    first, second, j, mid = first[order], second[order], j[order], mid[order]
    new = np.ones(len(k), dtype=bool)
    new[1:] = (np.diff(k) != 0) | (np.diff(pair) != 0) | (np.diff(e_side) != 0) | (np.diff(group) != 0)
    cid = np.cumsum(new) - 1                                 # the contact of each row
    n_c = int(cid[-1]) + 1 if len(cid) else 0
    ck = k[new]
    force = np.column_stack([np.bincount(cid, j[:, 0], n_c), np.bincount(cid, j[:, 1], n_c)])
    mag = np.hypot(force[:, 0], force[:, 1])
    keep_c = (mag > 0) & (mag > floor * (mag.max() if n_c else 0.0))
    rows = keep_c[cid]
    remap = np.cumsum(keep_c) - 1
    cid, first, second, j, mid = remap[cid[rows]], first[rows], second[rows], j[rows], mid[rows]
    ck, force, mag = ck[keep_c], force[keep_c], mag[keep_c]
    n_c = len(ck)
    w = np.hypot(j[:, 0], j[:, 1])
    wsum = np.bincount(cid, w, n_c)
    ww = np.where(wsum[cid] > 0, w, 1.0)
    wsum = np.bincount(cid, ww, n_c)
    ref = np.column_stack([np.bincount(cid, ww * mid[:, 0], n_c), np.bincount(cid, ww * mid[:, 1], n_c)]) / wsum[:, None]
    span_len = np.bincount(cid, ww * np.hypot(*(second - first).T), n_c) / wsum
    centre = np.zeros((n_c, 2)) if centres is None else np.asarray(centres, dtype=float)[ck]
    base = _cross(first - ref[cid], j)
    span = _cross(second - first, j)
    own = _cross(ref - centre, force) + np.bincount(cid, base, n_c)        # moment about the centre at t = 0
    t = min_norm(span, ck[cid], -np.bincount(ck, own, len(keys)))
    moment = own + np.bincount(cid, span * t, n_c)
    shift = (_cross(ref - centre, force) - moment) / mag
    pt = ref + shift[:, None] * np.column_stack([-force[:, 1], force[:, 0]]) / mag[:, None]
    t_mean = np.bincount(cid, ww * t, n_c) / wsum
    width = 2 * np.minimum(t_mean, 1 - t_mean) * span_len
    width[width <= 1e-6 * span_len] = 0.0                   # t at an end of its span: a point
    return _by_body(keys, ck, pt, force, width, outlines)


def _by_body(keys, ck, pt, force, width, outlines) -> dict:
    """dict key -> (points, forces, widths) from contacts sorted by body index ck; points moved onto
    the body's outline along their lines of action where it has one."""
    cuts = np.flatnonzero(np.diff(ck)) + 1
    out = {}
    for ks, p_, f_, w_ in zip(np.split(ck, cuts), np.split(pt, cuts), np.split(force, cuts), np.split(width, cuts)):
        if len(ks):
            key = int(keys[ks[0]])
            if outlines is not None and key in outlines:
                p_ = onto_outline(outlines[key], p_, f_)
            out[key] = (p_, f_, w_)
    return out


def _mid(pairs: PairLoads, keys, body, position, angle, floor) -> dict:
    """The "mid" read: one contact per pair and side at its impulse-weighted mean point."""
    mag = np.hypot(pairs.force[:, 0], pairs.force[:, 1])
    pushed = (mag > 0) & (mag > floor * (mag.max() if len(mag) else 0.0))
    pair_of, side_of = np.nonzero((body >= 0) & pushed[:, None])
    k = body[pair_of, side_of]
    order = np.argsort(k, kind="stable")
    pair_of, side_of, k = pair_of[order], side_of[order], k[order]
    c, s = np.cos(angle[k]), np.sin(angle[k])

    def to_body(x):
        return np.column_stack([c * x[:, 0] + s * x[:, 1], -s * x[:, 0] + c * x[:, 1]])

    f = to_body(pairs.force[pair_of] * np.where(side_of == 0, 1.0, -1.0)[:, None])
    pt = to_body(pairs.point[pair_of, side_of] - position[k])
    return _by_body(keys, k, pt, f, pairs.width[pair_of, side_of], None)
