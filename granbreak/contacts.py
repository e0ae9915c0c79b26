"""Raw DEM contacts → contacts the BEM accepts: on the boundary, distinct, with widths that do not overlap.

A DEM's contact point is seldom on the grain's outline: a penalty DEM's overlap centroid lies inside
the grain (by about half the overlap depth, which reaches several % of d under load), pymunk's
contact points sit within its slop of it, two neighbours may touch one corner, and a contact's width
may reach into the next one's. `prepare` is the one clean-up of all of them, used by
`BreakageModel.check` on every input and by the pymunk adapter; the prepared contacts come back on
the Verdict.
"""
from __future__ import annotations

import warnings

import numpy as np

from granbreak.geometry import Boundary, as_polygon, equivalent_diameter
from granbreak.records import Contact, FewContactsWarning

TOLERANCE = 0.1   # contact points up to this × d_eq inside or outside the outline are projected onto it
MERGE = 0.02      # contacts closer along the boundary than this × perimeter become one
FILL = 0.9        # given widths are capped at this × the gap to either neighbour


def as_contacts(contacts, name: str = "contacts") -> list[Contact]:
    """A list of gb.Contact from Contacts or (point, force[, width[, fixed]]) tuples; errors name the index."""
    if isinstance(contacts, (str, bytes)) or not hasattr(contacts, "__iter__"):
        raise TypeError(f"{name} must be a list of granbreak.Contact, got {type(contacts).__name__}.")
    out = []
    for k, c in enumerate(contacts):
        if isinstance(c, Contact):
            out.append(c)
            continue
        try:
            out.append(Contact(*c))
        except (TypeError, ValueError) as e:
            raise type(e)(f"{name}[{k}]: {e} (a Contact or a (point, force[, width[, fixed]]) tuple)") from None
    return out


def loaded(contacts: list[Contact], stacklevel: int = 2) -> list[Contact] | None:
    """The contacts that act (fixed supports, non-zero forces), or None when they cannot stress the
    grain: no force, or one free force alone (FewContactsWarning: is its partner missing?)."""
    active = [c for c in contacts if c.fixed or c.force != (0.0, 0.0)]       # (forces are float pairs)
    forces = sum(not c.fixed for c in active)
    if forces == 0 or (forces == 1 and not any(c.fixed for c in active)):
        if forces == 1:
            warnings.warn("only one contact carries load: a free grain under one force has no stress "
                          "(is the other contact missing, or in another frame?).", FewContactsWarning,
                          stacklevel=stacklevel + 1)
        return None
    return active


def prepare(vertices, contacts, tolerance: float = TOLERANCE, merge: float = MERGE,
            fill: float = FILL) -> list[Contact]:
    """Contacts on the boundary of the polygon `vertices`, merged where close, widths capped.

    vertices: (n,2) polygon [m] (either orientation); contacts: list of gb.Contact (or tuples).
    Each point is projected onto the nearest boundary point; a point farther than
    `tolerance` × d_eq from the outline (inside or outside) is an error naming the contact and its
    distance in units of d_eq. Contacts closer along the boundary than `merge` × perimeter become one
    (forces summed, at the force-weighted mean position; a width spanning the members' widths, or
    None when none has one); fixed supports merge only with fixed supports (a fixed and a loaded
    contact in one place is an error). Given widths are then capped at `fill` × the gap to either
    neighbour so load intervals do not overlap. Contacts come back in boundary order (arc length
    from vertex 0), zero-force ones included. Forces, and so the resultant force, are unchanged; the
    moment changes by the force times the projection distance (the BEM equilibrates the loads).
    """
    v = as_polygon(vertices)
    if not (0 < merge < 0.5 and 0 < fill <= 1 and tolerance >= 0):
        raise ValueError(f"prepare needs 0 < merge < 0.5, 0 < fill <= 1 and tolerance >= 0, "
                         f"got merge={merge!r}, fill={fill!r}, tolerance={tolerance!r}.")
    return prepared(Boundary(v), equivalent_diameter(v), as_contacts(contacts), tolerance, merge, fill)


def prepared(boundary: Boundary, d_eq: float, contacts: list[Contact], tolerance: float = TOLERANCE,
             merge: float = MERGE, fill: float = FILL) -> list[Contact]:
    """`prepare` on a validated outline (its Boundary and d_eq) and a list of gb.Contact."""
    if not contacts:
        return []
    P = boundary.perimeter
    pts = np.array([c.point for c in contacts])
    s, dist = boundary.project_many(pts)
    far = np.flatnonzero(dist > tolerance * d_eq)
    if len(far):
        k = int(far[0])
        raise ValueError(f"contact {k} at {list(contacts[k].point)} lies {dist[k] / d_eq:.3g} d_eq "
                         f"({dist[k]:.3g} m) from the grain's outline, farther than the tolerance {tolerance} d_eq "
                         f"(d_eq = {d_eq:.3g} m); is it in the grain's frame (see pose=)?")
    merged = []                                          # (force, width, fixed, arc length) per contact
    fixed_of = np.array([c.fixed for c in contacts], dtype=bool)
    for fixed in (False, True):
        idx = np.flatnonzero(fixed_of == fixed)
        for group in _groups(s[idx], merge * P, P):
            merged.append(_merged([contacts[i] for i in idx[group]], s[idx[group]], P))
    merged.sort(key=lambda m: m[3])
    ss = np.array([m[3] for m in merged])
    fx = np.array([m[2] for m in merged])
    if fx.any() and not fx.all():
        gap = np.mod(np.roll(ss, -1) - ss, P)
        clash = np.flatnonzero((gap < merge * P) & (fx != np.roll(fx, -1)))
        if len(clash):
            raise ValueError(f"a fixed support and a loaded contact meet at boundary arc length {ss[clash[0]]:.3g} m "
                             f"(closer than {merge} x perimeter); give one of them only.")
    points = boundary.point(ss)
    return [Contact(point=(float(x), float(y)), force=f, width=w, fixed=fixed)
            for (x, y), (f, _, fixed, _), w in zip(points, merged, _capped([m[1] for m in merged], ss, P, fill))]


def _groups(s: np.ndarray, gap: float, P: float) -> list[np.ndarray]:
    """Indices into s grouped into runs closer than `gap` along the closed boundary of length P."""
    n = len(s)
    if n == 0:
        return []
    if n == 1:
        return [np.zeros(1, dtype=np.int64)]
    order = np.argsort(s, kind="stable")
    ss = s[order]
    gaps = np.diff(np.append(ss, ss[0] + P))            # gaps[i]: from i to i+1, cyclic
    big = np.flatnonzero(gaps >= gap)
    if len(big) == 0:                                   # all within `gap` of each other round the outline
        return [order]
    if len(big) == n:                                   # no two close (the common case): one each
        return [order[i:i + 1] for i in range(n)]
    start = (big[0] + 1) % n
    rolled = (np.arange(n) + start) % n                 # np.roll(arange(n), −start)
    unwrapped = ss[rolled].copy()
    unwrapped[unwrapped < unwrapped[0]] += P
    cuts = np.flatnonzero(np.diff(unwrapped) >= gap) + 1
    return [order[rolled[g]] for g in np.split(np.arange(n), cuts)]


def _merged(members: list[Contact], s: np.ndarray, P: float):
    """One contact from a group (on the boundary): (force, width, fixed, arc length)."""
    if len(members) == 1:
        c = members[0]
        width = None if c.width is None else (float(s[0]) + 0.5 * c.width) - (float(s[0]) - 0.5 * c.width)
        return c.force, width, c.fixed, float(s[0]) % P
    s = s.copy()
    s[s < s[0] - 0.5 * P] += P                          # a group across s = 0: unwrapped about its first
    s[s > s[0] + 0.5 * P] -= P
    f = np.array([c.force for c in members])
    mag = np.hypot(f[:, 0], f[:, 1])
    w = mag / mag.sum() if mag.sum() > 0 else np.full(len(members), 1.0 / len(members))
    at = float(np.dot(w, s))
    widths = [c.width for c in members]
    if all(x is None for x in widths):
        width = None
    else:
        half = np.array([0.5 * (x or 0.0) for x in widths])
        width = float(np.max(s + half) - np.min(s - half))
    force = f.sum(axis=0)
    return (float(force[0]), float(force[1])), width, members[0].fixed, float(np.mod(at, P))


def _capped(widths: list, ss: np.ndarray, P: float, fill: float) -> list:
    """Given widths capped at fill × the gap to either neighbour along the boundary (arc lengths ss,
    sorted), and below half the perimeter."""
    if len(widths) == 1:
        w = widths[0]
        return [0.5 * P if w is not None and w > 0.5 * P else w]
    gap_next = np.mod(np.append(ss[1:], ss[0]) - ss, P)
    cap = fill * np.minimum(gap_next, np.append(gap_next[-1], gap_next[:-1]))
    return [float(limit) if w is not None and w > limit else w for w, limit in zip(widths, cap)]
