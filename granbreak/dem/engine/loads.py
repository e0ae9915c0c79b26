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

**What `balanced` does instead.** For each body, the point of its contact k is
p_k = a_k + t_k (b_k − a_k), t_k ∈ [0, 1] on the segment of its two points; the body's net moment
Σ p_k × F_k (about its centre) is linear in t, one equation per body. Of the t that zero it, the one
nearest the midpoints (min Σ (t_k − ½)²) with the box [0, 1] enforced:
t = clip(½ + λ a, 0, 1), a_k = (b_k − a_k) × F_k, λ the root of the monotone piecewise-linear
Σ a_k t_k(λ) = −Σ a_k × F_k (or the box corner nearest it when no t in the box balances). The
width is the largest patch centred at p_k inside the span, 2 min(t, 1 − t) |b_k − a_k|, so a load
spread over a face stays spread. With the points on the collision outline, `onto_outline` then
moves each point along its force's line of action onto the grain's own outline (moment unchanged),
where the core's projection leaves it.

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


@dataclass(frozen=True)
class PairLoads:
    """Contact loads of body pairs averaged over steps: keys (m,2) stable body keys, A < B;
    force (m,2) time-averaged force on body A (B gets −force); seg_a, seg_b (m,2,2) the
    impulse-weighted mean of the first and second contact points on A's and on B's surface,
    world frame."""

    keys: np.ndarray
    force: np.ndarray
    seg_a: np.ndarray
    seg_b: np.ndarray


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
        empty = np.zeros((0, 2, 2))
        return PairLoads(np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2)), empty, empty.copy())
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
    pairs, inv, cnt = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    force = np.zeros((len(pairs), 2))
    np.add.at(force, inv, imp)
    force /= n * dt
    w = np.hypot(imp[:, 0], imp[:, 1])
    wsum = np.zeros(len(pairs))
    np.add.at(wsum, inv, w)
    plain = wsum[inv] == 0                                   # never pushed: the plain mean
    w = np.where(plain, 1.0, w)
    wsum = np.where(wsum == 0, cnt, wsum)

    def mean(points):
        out = np.zeros((len(pairs), 2, 2))
        np.add.at(out, inv, points * w[:, None, None])
        return out / wsum[:, None, None]

    return PairLoads(pairs, force, mean(pa), mean(pb))


def _cross(p, f):
    return p[..., 0] * f[..., 1] - p[..., 1] * f[..., 0]


def _root(a: np.ndarray, target: float) -> np.ndarray:
    """t = clip(½ + λ a, 0, 1) with Σ a t = target (exact, on the breakpoints of the piecewise-linear
    sum), or the box corner nearest it when the target is out of reach."""
    half = np.full(len(a), 0.5)
    nz = a != 0
    if not np.any(nz):
        return half
    lo, hi = np.minimum(a, 0).sum(), np.maximum(a, 0).sum()
    if target >= hi:
        return np.where(a > 0, 1.0, np.where(a < 0, 0.0, 0.5))
    if target <= lo:
        return np.where(a < 0, 1.0, np.where(a > 0, 0.0, 0.5))
    lam = np.unique(np.concatenate([0.5 / a[nz], -0.5 / a[nz]]))

    def g(x):
        return float(np.dot(a, np.clip(0.5 + x * a, 0.0, 1.0)))

    values = np.array([g(x) for x in lam])
    j = int(np.searchsorted(values, target))                 # g is non-decreasing in λ
    j = min(max(j, 1), len(lam) - 1)
    x0, x1, g0, g1 = lam[j - 1], lam[j], values[j - 1], values[j]
    x = x0 if g1 == g0 else x0 + (target - g0) * (x1 - x0) / (g1 - g0)
    return np.clip(0.5 + x * a, 0.0, 1.0)


def balance(first: np.ndarray, second: np.ndarray, forces: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Per contact the parameter t ∈ [0, 1] of its point on the segment first → second (k,2 each,
    about each body's centre) that zeroes its body's net moment Σ (first + t (second − first)) × F
    with the least Σ (t − ½)² (module docstring). body (k,): the body index of each contact."""
    d = second - first
    a = _cross(d, forces)
    c = _cross(first, forces)
    uniq, inv = np.unique(body, return_inverse=True)
    inv = inv.ravel()
    sum_a, sum_a2, sum_c = (np.bincount(inv, x, len(uniq)) for x in (a, a * a, c))
    lam = np.where(sum_a2 > 0, (-sum_c - 0.5 * sum_a) / np.where(sum_a2 > 0, sum_a2, 1.0), 0.0)
    t = 0.5 + lam[inv] * a
    out = (t < 0) | (t > 1)
    for b in np.unique(inv[out]):                            # the box binds: the exact root
        sel = inv == b
        t[sel] = _root(a[sel], -sum_c[b])
    return t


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


def body_loads(pairs: PairLoads, keys, position, angle, centres=None, outlines=None,
               points: str = "balanced") -> dict:
    """Per-body contacts in each body's frame: dict key -> (points (k,2), forces (k,2) ON the body,
    widths (k,), 0: no span), for the bodies `keys` (B,) at poses position (B,2), angle (B,) (the
    pose a body frame is defined by: x_world = R(angle) x_body + position).

    centres (B,2): the points moments are balanced about, body frame (None: the origins);
    outlines: key -> (n,2) body-frame polygon, the outline the points are moved onto along their
    lines of action (bodies without one keep the balanced point); points: "balanced" (module
    docstring) or "mid" — the mean of each arbiter's points, the full span as width, no
    balancing (the read granbreak used before, kept for comparison)."""
    if points not in POINT_RULES:
        raise ValueError(f"points must be one of {POINT_RULES}, got {points!r}.")
    keys = np.asarray(keys, dtype=np.int64)
    position = np.asarray(position, dtype=float).reshape(-1, 2)
    angle = np.asarray(angle, dtype=float).reshape(-1)
    body = np.concatenate([pairs.keys[:, 0], pairs.keys[:, 1]])
    force = np.concatenate([pairs.force, -pairs.force])
    seg = np.concatenate([pairs.seg_a, pairs.seg_b])
    index = {int(k): i for i, k in enumerate(keys)}
    k = np.array([index.get(int(b), -1) for b in body], dtype=int)
    keep = (k >= 0) & np.any(force != 0, axis=1)
    k, force, seg = k[keep], force[keep], seg[keep]
    order = np.argsort(k, kind="stable")
    k, force, seg = k[order], force[order], seg[order]
    c, s = np.cos(angle[k]), np.sin(angle[k])

    def to_body(x):                                          # Rᵀ x, row by row
        return np.column_stack([c * x[:, 0] + s * x[:, 1], -s * x[:, 0] + c * x[:, 1]])

    fb = to_body(force)
    first, second = to_body(seg[:, 0] - position[k]), to_body(seg[:, 1] - position[k])
    span = np.hypot(*(second - first).T)
    if points == "mid":
        t = np.full(len(k), 0.5)
    else:
        centre = np.zeros((len(k), 2)) if centres is None else np.asarray(centres, dtype=float)[k]
        t = balance(first - centre, second - centre, fb, k)
    pt = first + t[:, None] * (second - first)
    width = (2 * np.minimum(t, 1 - t) if points == "balanced" else np.ones(len(k))) * span
    cuts = np.flatnonzero(np.diff(k)) + 1
    out = {}
    for ks, p_, f_, w_ in zip(np.split(k, cuts), np.split(pt, cuts), np.split(fb, cuts), np.split(width, cuts)):
        if len(ks):
            key = int(keys[ks[0]])
            if points == "balanced" and outlines is not None and key in outlines:
                p_ = onto_outline(outlines[key], p_, f_)
            out[key] = (p_, f_, w_)
    return out
