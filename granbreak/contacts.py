"""Raw DEM contacts → contacts the BEM accepts: on the boundary, with load intervals that do not overlap.

A DEM's contact point is seldom on the grain's outline: a penalty DEM's overlap centroid lies inside
the grain (0.12–0.22 d_eq deep under load), the mean of a pymunk arbiter's two points across a corner
0.13 d_eq inside, two neighbours may touch one corner, and a contact's width may reach into the next
one's. `prepare` is the one clean-up of all of them, used by `BreakageModel.check` on every input and
by the pymunk adapter; the prepared contacts come back on the Verdict.

Contacts are never merged into a point load: each keeps its force, and a contact whose load interval
would overlap its neighbour's gives up the overlap, shared by width over force (a large
grain bedded in fines keeps its tens of contacts, a distributed load). Single-linkage merging of
contacts closer than 2 % of the perimeter turned 15 supports over 29 % of a disc into one point load
(load factor 0.77 at 2.05 % spacing, 0.47 at 1.95 %) and 51 radial forces into one contact. Past the
62 contacts the criterion takes (`criterion.tree.MAX_CONTACTS`), neighbours become patches that carry
their summed force over the arcs they covered (`_patched`).
"""
from __future__ import annotations

import warnings

import numpy as np

from granbreak.criterion.tree import MAX_CONTACTS
from granbreak.geometry import Boundary, as_polygon, equivalent_diameter, points_inside
from granbreak.records import DEFAULT_CONTACT_WIDTH, MIN_WIDTH, Contact, ContactDepthWarning, FewContactsWarning

TOLERANCE = 0.1   # contact points outside the outline up to this × d_eq are projected onto it (a point
                  # farther out is in another frame); points inside are projected at any depth
DEEP = 0.1        # a point deeper inside than this × d_eq warns (ContactDepthWarning): is it this grain's?
COINCIDENT = 1e-9  # contacts closer than this × perimeter along the outline act at one point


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


def check_tolerance(tolerance) -> float:
    """The tolerance [× d_eq] as a float: a non-negative number (inf: any distance), else an error."""
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float, np.integer, np.floating)) \
            or not tolerance >= 0:
        raise ValueError(f"tolerance must be a non-negative multiple of d_eq (inf: any distance), got {tolerance!r}.")
    return float(tolerance)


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


def prepare(vertices, contacts, tolerance: float = TOLERANCE, default_width: float = DEFAULT_CONTACT_WIDTH,
            deep: float = DEEP, merge=None, fill=None) -> list[Contact]:
    """Contacts on the boundary of the polygon `vertices`, each with its load interval, none overlapping.

    vertices: (n,2) polygon [m] (either orientation); contacts: list of gb.Contact (or tuples).
    Each point is projected onto the nearest boundary point: a point inside the outline at any depth
    (deeper than `deep` × d_eq it warns, ContactDepthWarning), a point outside up to `tolerance` × d_eq
    (farther: an error naming the contact and its distance — a point in another frame). A contact
    without a width gets `default_width` × d_eq (Material.contact_width). Where two neighbours' load
    intervals would overlap along the outline, each gives up a part of the overlap in proportion to
    its width over its force (a fixed support's counted as the largest force; equal forces: the same
    share of each half-width); contacts closer than
    bem.MIN_WIDTH × d_eq act as one (forces summed, the widest interval). A contact's point is the
    middle of its interval. More than MAX_CONTACTS (62) acting contacts: the neighbours whose joint span
    is the narrowest become one patch over both intervals and the gap between them, with their summed
    force, until 62 are left (a fixed support only with fixed ones). Fixed supports take part like
    loaded contacts (a fixed support and a loaded contact at one point is an error); zero-force
    contacts keep their own interval (they load nothing).
    Contacts come back in boundary order (arc length from vertex 0), every width explicit. Forces, and
    so the resultant force, are unchanged; the moment changes by the forces times the projection
    distances and the shifts to the intervals' middles (the BEM equilibrates the loads).
    merge, fill: no longer used — contacts are never merged into one point load (DeprecationWarning).
    """
    v = as_polygon(vertices)
    if merge is not None or fill is not None:
        warnings.warn("prepare(merge=, fill=) are no longer used: close contacts are not merged, their load "
                      "intervals are shared instead (see granbreak.contacts).", DeprecationWarning, stacklevel=2)
    tolerance = check_tolerance(tolerance)
    if not (0 < default_width <= 0.5):
        raise ValueError(f"prepare needs 0 < default_width <= 0.5 (a fraction of d_eq), got {default_width!r}.")
    return prepared(Boundary(v), equivalent_diameter(v), as_contacts(contacts), tolerance, default_width,
                    deep, stacklevel=3)


def prepared(boundary: Boundary, d_eq: float, contacts: list[Contact], tolerance: float = TOLERANCE,
             default_width: float = DEFAULT_CONTACT_WIDTH, deep: float = DEEP, stacklevel: int = 2) -> list[Contact]:
    """`prepare` on a validated outline (its Boundary and d_eq) and a list of gb.Contact."""
    if not contacts:
        return []
    P = boundary.perimeter
    pts = np.array([c.point for c in contacts])
    s, dist = boundary.project_many(pts)
    inside = points_inside(boundary, pts)
    far = np.flatnonzero(~inside & (dist > tolerance * d_eq))
    if len(far):
        k = int(far[0])
        raise ValueError(f"contact {k} at {list(contacts[k].point)} lies {dist[k] / d_eq:.3g} d_eq "
                         f"({dist[k]:.3g} m) outside the grain's outline, farther than the tolerance {tolerance} d_eq "
                         f"(d_eq = {d_eq:.3g} m); is it in the grain's frame (see pose=)?")
    far_in = np.flatnonzero(inside & (dist > deep * d_eq))
    if len(far_in):
        k = int(far_in[np.argmax(dist[far_in])])
        warnings.warn(f"a contact point lies {dist[k] / d_eq:.2g} d_eq inside the grain (more than {deep} d_eq): it "
                      f"is projected onto the outline as this grain's contact; is it this grain's, in its frame?",
                      ContactDepthWarning, stacklevel=stacklevel + 1)
    width = np.minimum([default_width * d_eq if c.width is None else c.width for c in contacts], 0.5 * P)
    force = np.array([c.force for c in contacts], dtype=float)
    fixed = np.array([c.fixed for c in contacts], dtype=bool)
    acts = fixed | np.any(force != 0.0, axis=1)
    rest = np.flatnonzero(~acts)
    mid, f, w, fx = _patched(*_shared(s[acts], width[acts], force[acts], fixed[acts], P, MIN_WIDTH * d_eq), P)
    mid, f, w, fx = (np.concatenate([x, y[rest]]) for x, y in ((mid, s), (f, force), (w, width), (fx, fixed)))
    order = np.argsort(mid, kind="stable")
    points = boundary.point(mid[order])
    return [Contact(point=(float(x), float(y)), force=(float(fa), float(fb)), width=float(ww), fixed=bool(xx))
            for (x, y), (fa, fb), ww, xx in zip(points, f[order], w[order], fx[order])]


def _patched(mid, force, width, fixed, P, most: int = MAX_CONTACTS):
    """Acting contacts (middle arc length, force (J,2), width, fixed of their load intervals, as
    `_shared` gives them) as at most `most` (the criterion's limit): while there are more, the two
    neighbours along the outline whose joint span (both intervals and the gap between them) is the
    narrowest become one patch over that span, carrying their summed force (a fixed support only with
    a fixed one). A large grain bedded in fines keeps its load distributed over the arcs its contacts
    covered; 63 contacts or more were an error of the criterion."""
    if len(mid) <= most:
        return mid, force, width, fixed
    order = np.argsort(mid, kind="stable")
    lo, hi = mid[order] - 0.5 * width[order], mid[order] + 0.5 * width[order]
    f, fx = force[order], fixed[order]
    while len(lo) > most:
        span = np.append(hi[1:], hi[0] + P) - lo          # contact i with the next (the last: the first)
        span[fx != np.roll(fx, -1)] = np.inf
        if not np.isfinite(span).any():
            raise ValueError(f"more than {most} contacts alternate between fixed supports and loads; "
                             f"give at most {most}.")
        i = int(np.argmin(span))
        j = (i + 1) % len(lo)                       # i takes j in (the last takes the first: past s = P)
        hi[i] = hi[j] + (P if j == 0 else 0.0)
        f[i] = f[i] + f[j]
        lo, hi, f, fx = (np.delete(x, j, axis=0) for x in (lo, hi, f, fx))
    return np.mod(0.5 * (lo + hi), P), f, hi - lo, fx


def _carried(force, fixed):
    """The force magnitude each contact carries (J,), a fixed support's taken as the largest one's."""
    mag = np.hypot(force[:, 0], force[:, 1])
    return np.where(fixed, mag.max(initial=0.0), mag)


def _shared(s, width, force, fixed, P, near):
    """Acting contacts at arc lengths s (K,) as (middle arc length, force (J,2), width, fixed) of their
    load intervals: those closer than `near` along the outline as one (forces summed, the widest
    width), then each pair of overlapping neighbours gives up their overlap, each a part in
    proportion to its width over its force (equal forces: the same share of each half-width; a
    contact without force gives up all of it), each keeping at least half of `near` (a contact
    shrunk to nothing got a fitted mesh that ran out of memory). Intervals that do not overlap are
    left as they are, so prepared contacts prepare to themselves. (By width alone, a contact that
    carried nothing kept half of an overlap, and its loaded neighbour's traction rose as if it
    pressed: three forces on a disc with an empty contact between two of them, the load factor
    0.3 % off the one without it; now 0.06 %.)"""
    order = np.argsort(s, kind="stable")
    s, w, f, fx = s[order], width[order], force[order], fixed[order]
    n = len(s)
    nxt = (np.arange(n) + 1) % n
    if n > 1:
        cut = (s[nxt] - s) % P >= near                         # a new run starts after contact i
        if not cut.all():                                      # (the common case: none closer)
            if cut.any():
                first = (int(np.flatnonzero(cut)[-1]) + 1) % n     # a run's first contact
                turn = (np.arange(n) + first) % n
                s, w, f, fx, cut = s[turn], w[turn], f[turn], fx[turn], cut[turn]
                s = np.where(np.arange(n) > 0, s + P * (s < s[0]), s)     # unwrapped round the outline
                starts = np.concatenate([[0], np.flatnonzero(cut[:-1]) + 1])
            else:
                starts = np.zeros(1, dtype=np.int64)
            mixed = np.maximum.reduceat(fx, starts) != np.minimum.reduceat(fx, starts)
            if mixed.any():
                raise ValueError(f"a fixed support and a loaded contact meet at boundary arc length "
                                 f"{np.mod(s[starts[np.argmax(mixed)]], P):.3g} m; give one of them only.")
            s, w, f, fx = s[starts], np.maximum.reduceat(w, starts), np.add.reduceat(f, starts), fx[starts]
            n = len(s)
            nxt = (np.arange(n) + 1) % n
    half = 0.5 * w
    if n > 1:
        gap = (s[nxt] - s) % P
        c = _carried(f, fx)
        yields = w * c[nxt]                                    # this one's part of the overlap it gives up,
        both = yields + w[nxt] * c                             # against the next one's
        give = np.where(both > 0, yields / np.where(both > 0, both, 1.0), w / (w + w[nxt]))
        over = np.maximum(half + half[nxt] - gap, 0.0)
        floor = np.minimum(0.5 * near, 0.5 * gap)              # each keeps this much (a fitted mesh resolves it)
        split = np.where(over > 0, np.clip(half - over * give, floor, gap - floor), half)   # where the gap divides
        right = np.minimum(half, split)
        prev = (np.arange(n) - 1) % n
        left = np.minimum(half, (gap - split)[prev])
    else:
        right = left = half
    return (s + 0.5 * (right - left)) % P, f, left + right, fx
