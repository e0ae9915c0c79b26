"""The boundary mesh of a grain: linear elements, graded from each contact.

A contact's load is integrated over its exact part of the elements, so the mesh only needs nodes on
the corners and enough resolution near the contacts for the double-layer term (docs/method.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from granbreak.geometry import Boundary

CORNER_SHARE = 0.5               # at most this share of the elements end on corners (the sharpest kept)
GRADING = 0.01                   # growth of the element size per element away from a contact ...
GRADING_SHARE = 0.5              # ... or faster, so grading costs at most this share of the elements
CONTACT_ELEMENTS = 2             # at least this many elements across a contact


@dataclass(frozen=True)
class Mesh:
    """Boundary elements: element e runs from node e to node e+1 (cyclic); CCW, outward normals."""

    nodes: np.ndarray    # (N,2)
    s: np.ndarray        # (N,) arc length of each node on the input polygon, increasing
    period: float        # perimeter of the input polygon

    @property
    def n(self) -> int:
        return len(self.nodes)

    @cached_property
    def lengths(self) -> np.ndarray:
        return np.linalg.norm(np.roll(self.nodes, -1, axis=0) - self.nodes, axis=1)

    @cached_property
    def arcs(self) -> np.ndarray:
        """(N,) arc length of each element along the input polygon (> 0)."""
        ds = np.mod(np.roll(self.s, -1) - self.s, self.period)
        ds[ds == 0] = self.period
        return ds

    @cached_property
    def midpoints(self) -> np.ndarray:
        """(N,2) midpoint of each element."""
        return 0.5 * (self.nodes + np.roll(self.nodes, -1, axis=0))

    @property
    def s_mid(self) -> np.ndarray:
        """Arc length of each element's midpoint."""
        return self.s + 0.5 * np.mod(np.roll(self.s, -1) - self.s, self.period)


def _arc_distance(s: np.ndarray, a: float, b: float, period: float) -> np.ndarray:
    """Distance along the closed boundary from s to the interval [a, b] (b may exceed period)."""
    ds = np.mod(s - a, period)
    w = b - a
    return np.where(ds <= w, 0.0, np.minimum(ds - w, period - ds))


def mesh_boundary(boundary: Boundary, elements: int, intervals=()) -> Mesh:
    """Mesh of about `elements` linear elements, nodes on the corners and every contact edge.

    Corners are vertices turning by more than CORNER_ANGLE (at most CORNER_SHARE × elements of
    them, the sharpest); the vertices of smooth stretches (a finely sampled ellipse, a traced cut)
    are not nodes: those stretches are resampled at the element size, their elements chords of the
    polygon. (Every vertex turning by 1° as a node gave a 256-vertex ellipse of aspect 3 110
    elements for 64 asked, its flat sides single elements, and a cached check 100× off.)

    Collocation with linear elements is accurate where the mesh is locally symmetric about the
    nodes where the traction jumps (contact edges): a 13 % size jump there costs an order of
    magnitude at the particle centre. So each contact is cut into at least CONTACT_ELEMENTS uniform
    elements of the size width / round(width / h) closest to the far size h, and the size grows
    from there by GRADING per element on both sides (faster if the budget needs it), up to h;
    h is chosen so the total is close to `elements`.
    """
    period = boundary.perimeter
    intervals = np.asarray(intervals, dtype=float).reshape(-1, 2)
    hard = np.concatenate([boundary.corners(most=int(CORNER_SHARE * elements)), np.mod(intervals.ravel(), period)])
    hard = np.unique(hard) if hard.size else np.array([0.0])
    keep = np.concatenate([[True], np.diff(hard) > 1e-9 * period])
    hard = hard[keep]
    if hard.size > 1 and period - hard[-1] + hard[0] <= 1e-9 * period:
        hard = hard[:-1]

    seg_a = hard
    seg_b = np.append(hard[1:], hard[0] + period)
    if not len(intervals):                 # no contacts: each side cut uniformly
        lengths = seg_b - seg_a
        m = np.maximum(1, np.rint(lengths / _far_size(lambda h: np.maximum(1, np.rint(lengths / h)).sum(),
                                                      elements, period)).astype(int))
        s_nodes = np.concatenate([a + (b - a) * np.arange(k) / k for a, b, k in zip(seg_a, seg_b, m)])
        s_nodes = np.sort(np.mod(s_nodes, period))
        return Mesh(nodes=boundary.point(s_nodes), s=s_nodes, period=period)
    fine = 64
    t = np.linspace(0.0, 1.0, fine + 1)
    ss = seg_a[:, None] + (seg_b - seg_a)[:, None] * t[None, :]       # (S, fine+1)
    mid = 0.5 * (seg_a + seg_b)
    dist = [_arc_distance(ss, a, b, period) for a, b in intervals]
    inside = [np.mod(mid - a, period) < (b - a) for a, b in intervals]   # segment lies in contact k

    def contact_sizes(h_far):
        return np.array([(b - a) / max(CONTACT_ELEMENTS, round((b - a) / h_far)) for a, b in intervals])

    def grading(h_far):
        """GRADING, or the faster growth that keeps the graded zones' extra elements in budget."""
        r = np.maximum(h_far / contact_sizes(h_far), 1.0)
        extra = 2.0 * np.sum(np.log(r) - 1.0 + 1.0 / r)           # per unit of 1/g, both sides
        return max(GRADING, extra / (GRADING_SHARE * elements))

    def size(h_far):
        h = np.full(ss.shape, h_far)
        hk = contact_sizes(h_far)
        g = grading(h_far)
        for k in range(len(intervals)):
            h = np.minimum(h, hk[k] + g * dist[k])             # dh/ds = g: ×(1+g) per element
        for k in range(len(intervals)):
            h[inside[k]] = hk[k]
        return h

    def counts(h_far):
        dens = 1.0 / size(h_far)
        cum = np.concatenate([np.zeros((len(ss), 1)),
                              np.cumsum(0.5 * (dens[:, 1:] + dens[:, :-1]) * np.diff(ss, axis=1), axis=1)], axis=1)
        return np.maximum(1, np.rint(cum[:, -1]).astype(int)), cum

    m, cum = counts(_far_size(lambda h: counts(h)[0].sum(), elements, period))
    s_nodes = []
    for k in range(len(ss)):
        frac = np.arange(m[k]) / m[k] * cum[k, -1]
        s_nodes.append(np.interp(frac, cum[k], ss[k]))
    s_nodes = np.sort(np.mod(np.concatenate(s_nodes), period))
    return Mesh(nodes=boundary.point(s_nodes), s=s_nodes, period=period)


def _far_size(total, elements: int, period: float) -> float:
    """Smallest far element size h (to 1e-9 relative) whose mesh has total(h) ≤ elements elements."""
    lo, hi = period / (50.0 * elements), period
    while hi > lo * (1.0 + 1e-9):
        mid_h = np.sqrt(lo * hi)
        if total(mid_h) > elements:
            lo = mid_h
        else:
            hi = mid_h
    return hi
