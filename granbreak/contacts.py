"""Raw DEM contacts → contacts the BEM accepts: on the boundary, distinct, with widths that do not overlap.

A DEM's contact point is seldom on the grain's outline: a penalty DEM's overlap centroid lies inside
the grain (by about half the overlap depth, which reaches several % of d under load), pymunk's
contact points sit within its slop of it, two neighbours may touch one corner, and a contact's width
may reach into the next one's. `prepare` is the one clean-up of all of them, used by
`BreakageModel.check` on every input and by the pymunk adapter; the prepared contacts come back on
the Verdict.
"""
from __future__ import annotations

import numpy as np

from .geometry import Boundary, as_polygon, equivalent_diameter
from .records import Contact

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
    out = []
    for fixed in (False, True):
        idx = np.flatnonzero([c.fixed == fixed for c in contacts])
        for group in _groups(s[idx], merge * P, P):
            out.append(_merged([contacts[i] for i in idx[group]], s[idx[group]], P, boundary))
    out.sort(key=lambda c: c[1])
    if any(c.fixed for c, _ in out) and any(not c.fixed for c, _ in out):
        ss = np.array([x for _, x in out])
        fx = np.array([c.fixed for c, _ in out])
        gap = np.mod(np.roll(ss, -1) - ss, P)
        clash = np.flatnonzero((gap < merge * P) & (fx != np.roll(fx, -1)))
        if len(clash):
            raise ValueError(f"a fixed support and a loaded contact meet at boundary arc length {ss[clash[0]]:.3g} m "
                             f"(closer than {merge} x perimeter); give one of them only.")
    return _capped(out, P, fill)


def _groups(s: np.ndarray, gap: float, P: float) -> list[np.ndarray]:
    """Indices into s grouped into runs closer than `gap` along the closed boundary of length P."""
    n = len(s)
    if n == 0:
        return []
    order = np.argsort(s, kind="stable")
    ss = s[order]
    gaps = np.diff(np.append(ss, ss[0] + P))            # gaps[i]: from i to i+1, cyclic
    big = np.flatnonzero(gaps >= gap)
    if n == 1:
        return [order]
    if len(big) == 0:                                   # all within `gap` of each other round the outline
        return [order]
    start = (big[0] + 1) % n
    rolled = np.roll(np.arange(n), -start)
    unwrapped = ss[rolled].copy()
    unwrapped[unwrapped < unwrapped[0]] += P
    cuts = np.flatnonzero(np.diff(unwrapped) >= gap) + 1
    return [order[rolled[g]] for g in np.split(np.arange(n), cuts)]


def _merged(members: list[Contact], s: np.ndarray, P: float, boundary: Boundary):
    """One contact from a group (on the boundary) and its arc length."""
    s = s.copy()
    s[s < s[0] - 0.5 * P] += P                          # a group across s = 0: unwrapped about its first
    s[s > s[0] + 0.5 * P] -= P
    f = np.array([c.force for c in members])
    mag = np.hypot(f[:, 0], f[:, 1])
    w = mag / mag.sum() if mag.sum() > 0 else np.full(len(members), 1.0 / len(members))
    at = float(np.dot(w, s)) if len(members) > 1 else float(s[0])
    widths = [c.width for c in members]
    if all(x is None for x in widths):
        width = None
    else:
        half = np.array([0.5 * (x or 0.0) for x in widths])
        width = float(np.max(s + half) - np.min(s - half))
    at = float(np.mod(at, P))
    point = boundary.point(at)[0]
    return Contact(point=point, force=tuple(f.sum(axis=0)), width=width, fixed=members[0].fixed), at


def _capped(out, P: float, fill: float) -> list[Contact]:
    """Given widths capped at fill × the gap to either neighbour (and below the perimeter)."""
    if len(out) == 1:
        c = out[0][0]
        if c.width is not None and c.width > 0.5 * P:
            return [Contact(c.point, c.force, 0.5 * P, c.fixed)]
        return [c]
    ss = np.array([x for _, x in out])
    gap_next = np.mod(np.roll(ss, -1) - ss, P)
    cap = fill * np.minimum(gap_next, np.roll(gap_next, 1))
    res = []
    for (c, _), limit in zip(out, cap):
        if c.width is not None and c.width > limit:
            c = Contact(c.point, c.force, float(limit), c.fixed)
        res.append(c)
    return res
