"""Polygons: checks, area and centroid, area-equivalent diameter, and the arc-length
parametrised outline (Boundary) that the mesh and the contacts are placed on."""
from __future__ import annotations

import math
from functools import cached_property

import numpy as np
import shapely
from numba import njit

CORNER_ANGLE = np.deg2rad(15.0)  # vertices turning less than this are samples of a smooth curve (or a
                                 # nearly straight cut): the mesh chords them instead of stopping there


def as_polygon(vertices, name: str = "vertices") -> np.ndarray:
    """Validated (n,2) float array of a simple polygon, counter-clockwise, without a closing repeat."""
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"{name} must be an (n, 2) array of polygon vertices, got shape {v.shape}.")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} contains NaN or infinite coordinates.")
    v = _drop_repeats(flush(v, np.abs(v).max()))
    if len(v) < 3:
        raise ValueError(f"{name} needs at least three distinct vertices, got {len(v)}.")
    poly = shapely.Polygon(v)
    if not poly.is_valid:
        raise ValueError(f"{name} is not a simple polygon ({shapely.is_valid_reason(poly)}).")
    a = signed_area(v)
    if abs(a) <= 1e-12 * np.ptp(v, axis=0).max() ** 2:
        raise ValueError(f"{name} encloses zero area.")
    touch = closest_approach(v, TOUCH * np.ptp(v, axis=0).max())
    if touch is not None:
        k, j, gap = touch
        raise ValueError(f"{name} is not a simple polygon: vertex {k} lies {gap:.3g} from edge {j} "
                         f"(a spike or a self-touching outline; GEOS rounds it to valid).")
    return v if a > 0 else v[::-1].copy()


def turns(v: np.ndarray) -> np.ndarray:
    """Cross products of consecutive edges of a closed polygon (n,)."""
    e = np.empty_like(v)                      # edges, without np.roll (its overhead dominated
    e[:-1] = v[1:] - v[:-1]                   # the convex decomposition of a 20 000-grain packing)
    e[-1] = v[0] - v[-1]
    f = np.empty_like(e)
    f[:-1], f[-1] = e[1:], e[0]
    return e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0]


def is_convex(v: np.ndarray, rtol: float = 1e-9) -> bool:
    """True when the polygon turns the same way at every vertex (collinear vertices allowed,
    within rtol of the squared size)."""
    v = np.asarray(v, dtype=float)
    t = turns(v) * math.copysign(1.0, signed_area(v))
    return bool(np.all(t >= -rtol * float(np.ptp(v, axis=0).max()) ** 2))


TOUCH = 1e-9     # a vertex closer than this × the extent to a non-adjacent edge: the outline touches itself


def closest_approach(v: np.ndarray, tol: float):
    """(vertex k, edge j, distance) of a vertex within tol of an edge not incident to it, or None."""
    n = len(v)
    if n < 4:
        return None
    edges = shapely.linestrings(np.stack([v, np.roll(v, -1, axis=0)], axis=1))   # edge j: v[j] → v[j+1]
    k, j = shapely.STRtree(edges).query(shapely.points(v), predicate="dwithin", distance=tol)
    other = (j != k) & (j != (k - 1) % n)
    if not np.any(other):
        return None
    k, j = int(k[other][0]), int(j[other][0])
    return k, j, float(shapely.distance(shapely.points(v[k]), edges[j]))


NECK_ARC = 0.1   # a neck's two sides lie at least this share of the perimeter apart along the outline


def necks(v: np.ndarray, width: float, arc_share: float = NECK_ARC) -> list[tuple[float, int, int, np.ndarray]]:
    """The necks of a simple polygon narrower than width, narrowest first: (gap, vertex k, edge j,
    point q on edge j nearest to v[k]) where the chord v[k]–q runs through the polygon's inside (a
    ligament of material, not a slot open to the outside) and q lies at least arc_share of the
    perimeter from v[k] along the outline both ways (a short edge or the tip of a wedge is no neck)."""
    v = np.asarray(v, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"vertices must be an (n, 2) array of polygon vertices, got shape {v.shape}.")
    n = len(v)
    if n < 4 or width <= 0:
        return []
    a, d = v, np.roll(v, -1, axis=0) - v
    length = np.hypot(d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(length)])
    edges = shapely.linestrings(np.stack([a, a + d], axis=1))
    k, j = shapely.STRtree(edges).query(shapely.points(v), predicate="dwithin", distance=width)
    other = (j != k) & (j != (k - 1) % n)
    k, j = k[other], j[other]
    t = np.clip(np.einsum("ij,ij->i", v[k] - a[j], d[j]) / np.maximum(length[j] ** 2, 1e-300), 0.0, 1.0)
    q = a[j] + t[:, None] * d[j]
    gap = np.hypot(*(v[k] - q).T)
    arc = np.abs(s[j] + t * length[j] - s[k])
    far = (np.minimum(arc, s[-1] - arc) >= arc_share * s[-1]) & (gap <= width)
    if not np.any(far):
        return []
    poly = shapely.Polygon(v)
    shapely.prepare(poly)
    out = []
    for i in np.flatnonzero(far)[np.argsort(gap[far], kind="stable")]:
        chord = shapely.LineString([v[k[i]] + 1e-6 * (q[i] - v[k[i]]), q[i] - 1e-6 * (q[i] - v[k[i]])])
        if gap[i] > 0 and poly.contains(chord):
            out.append((float(gap[i]), int(k[i]), int(j[i]), q[i].copy()))
    return out


def ccw_ring(ring) -> np.ndarray:
    """The exterior ring (k,2) of a polygon GEOS has made (a cut's face), as `as_polygon` returns it
    (small coordinates flushed, repeated vertices dropped, counter-clockwise) without validating it
    again. GEOS's noding also leaves micro-spikes — on a 1 mm fragment a vertex 1.6e-12 from the one
    before and 5.7e-13 from the edge before that, which the self-touch test of `as_polygon` refuses —
    so a vertex within SNAP × TOUCH × the extent of the one before is dropped too when that changes
    the area by less than 1e-10 of it (the fragments still tile their parent to 1e-9)."""
    v = _drop_repeats(flush(ring, np.abs(ring).max()))
    if len(v) > 3:
        v = _drop_spikes(v)
    return v if signed_area(v) > 0 else v[::-1].copy()


def _drop_spikes(v: np.ndarray) -> np.ndarray:
    """`ccw_ring`'s micro-spikes: of two vertices within SNAP × TOUCH × the extent, the second is
    dropped when that changes the area by less than 1e-10 of it, else the first (which of the two
    sits on the fold depends on the ring's direction: the default run's grain 1615 kept a fragment
    whose vertex 21 lay 8e-13 from edge 19 when GEOS gave the ring clockwise); and the tip of a
    needle of zero area, however long (the outline runs out and back along one line: a vertex whose
    neighbours lie on the same side of it, within the same area tolerance — three breakages of a
    crushing run were refused for a vertex 1e-20 from the edge after next), until none is left."""
    def tri(p, q, r):
        return np.abs(_triangles(p, q, r))

    while len(v) > 3:
        prev, nxt, prev2 = np.roll(v, 1, axis=0), np.roll(v, -1, axis=0), np.roll(v, 2, axis=0)
        near = np.hypot(*(v - prev).T) <= SNAP * TOUCH * np.ptp(v, axis=0).max()
        tol = 1e-10 * abs(signed_area(v))
        flat = tri(prev, v, nxt) <= tol
        fold = flat & (np.einsum("ij,ij->i", prev - v, nxt - v) > 0)          # a needle's tip
        drop = (near & flat) | fold                                           # the second of the pair
        first = near & ~drop & (tri(prev2, prev, v) <= tol)                  # else the first
        drop |= np.roll(first, -1) & ~np.roll(drop, -1) & ~drop
        drop &= ~np.roll(drop, 1)        # never two neighbours at once: each is a sliver, both a corner
        if not drop.any() or (~drop).sum() < 3:
            return v
        v = v[~drop]
    return v


SNAP = 10        # a cut face's micro-spike: a vertex within SNAP × TOUCH × the extent of the one before


def _drop_repeats(v: np.ndarray) -> np.ndarray:
    """Vertices without repeated consecutive ones (nor a closing repeat): a vertex within TOUCH × the
    extent of the one before it is the same vertex (two 7e-15 m apart on a 1 mm fragment made
    the next edge pass within a rounding error of the first, which the self-touch test refuses).
    Of such a pair the second is dropped — unless that moves more than 1e-10 of the area: then the
    pair becomes the one point near it that keeps the area (`_merged`). In an elongated grain the
    edges beside a pair are long against its width: in the DEM's needle (870 × 4 µm) dropping the
    second of a pair 3.5e-11 × the extent apart moved 3.4e-9 of the area, in a grain of aspect 8 a
    pair 7e-13 m apart moved 1.4e-9 whichever went — cut fragments that did not tile their parent
    to 1e-9, which the DEM refuses."""
    if len(v) < 3:
        return v
    step = np.hypot(*(v - np.concatenate([v[-1:], v[:-1]])).T)
    if not np.any(step > 0):
        return v[:1]
    v = v[step > 0]                                 # exact repeats first (a ring's closing vertex)
    if len(v) < 3:
        return v
    prev = np.concatenate([v[-1:], v[:-1]])
    extent = max(np.ptp(v, axis=0).max(), 1e-300)
    near = np.hypot(*(v - prev).T) <= TOUCH * extent
    if near.all():
        return v[:1]
    if not near.any():
        return v
    moves = np.abs(_triangles(prev, v, np.roll(v, -1, axis=0))) > 1e-10 * abs(signed_area(v))
    lone = near & ~np.roll(near, 1) & ~np.roll(near, -1)          # neither neighbour's pair is near
    v, n = v.copy(), len(v)
    for k in np.flatnonzero(near & moves & lone):
        x = _merged(v[k - 2], v[k - 1], v[k], v[(k + 1) % n], SNAP * TOUCH * extent)
        if x is not None:
            v[k - 1] = x
    return v[~near]


def _merged(a, p, q, b, reach: float):
    """The point x within reach of the middle of p and q for which a, x, b encloses the area
    a, p, q, b does (on the line parallel to a→b that keeps it), or None when it lies farther."""
    m = 0.5 * (p + q)
    a, p, q, b = a - m, p - m, q - m, b - m                     # about the pair: no cancellation
    cross = lambda u, w: u[0] * w[1] - u[1] * w[0]
    d = b - a
    length = math.hypot(d[0], d[1])
    if length == 0.0:
        return None
    x = (cross(a, p) + cross(p, q) + cross(q, b)) / length * np.array([d[1], -d[0]]) / length
    return m + x if math.hypot(x[0], x[1]) <= reach else None


def _triangles(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Signed areas of the triangles (p, q, r), row by row."""
    a, b = q - p, r - p
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


def flush(a, scale: float) -> np.ndarray:
    """Coordinates with magnitudes below 1e-12·scale set to 0. GEOS mis-orients rings whose
    coordinates span too many decades (a contact at y = 7.6e-45 put a fragment outside its parent)."""
    a = np.asarray(a, dtype=float)
    return np.where(np.abs(a) < 1e-12 * scale, 0.0, a)


def rotation(angle: float) -> np.ndarray:
    """The rotation matrix R(angle) (2,2): x_world = R x_body for a body turned by angle [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def signed_area(v: np.ndarray) -> float:
    """Shoelace area [m²] (positive counter-clockwise), in coordinates relative to the first vertex:
    about the origin a 1 mm grain 10 m away loses 8 digits (3.7e-8 relative error)."""
    v = np.asarray(v, dtype=float)
    x, y = v[:, 0] - v[0, 0], v[:, 1] - v[0, 1]
    return 0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]) + x[-1] * y[0] - x[0] * y[-1])


def area(v) -> float:
    return abs(signed_area(np.asarray(v, dtype=float)))


def centroid(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    o = v[0]
    x, y = v[:, 0] - o[0], v[:, 1] - o[1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * cross.sum()
    return o + np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * a)


def elongation(v) -> float:
    """Elongation of the polygon v (n,2): sqrt(I_max / I_min) of its area's principal second moments
    about the centroid — the aspect a of the a × 1 rectangle (and the axis ratio of the ellipse) of
    the same moments; 1 for a disc or a square. It does not depend on the outline's detail, as a
    perimeter does: a jagged cut line leaves it where the piece's extent puts it. A vertex list that
    is not a simple polygon of nonzero area is an error (`as_polygon`)."""
    v = as_polygon(v)
    x, y = (v - centroid(v)).T
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    ixx = ((y * y + y * yn + yn * yn) * cross).sum() / 12.0
    iyy = ((x * x + x * xn + xn * xn) * cross).sum() / 12.0
    ixy = ((x * yn + 2.0 * x * y + 2.0 * xn * yn + xn * y) * cross).sum() / 24.0
    lo, hi = np.linalg.eigvalsh(np.array([[ixx, ixy], [ixy, iyy]]))
    return float(np.sqrt(hi / lo))


def area_diameter(a):
    """Diameter [m] of the disc of AREA a [m²] (scalar or array): d = sqrt(4a/π).
    For a polygon's, `equivalent_diameter(vertices)`."""
    return np.sqrt(4.0 * np.asarray(a, dtype=float) / np.pi) if np.ndim(a) else float(np.sqrt(4.0 * a / np.pi))


def equivalent_diameter(v) -> float:
    """Area-equivalent diameter d_eq [m] of the POLYGON v (n,2): the disc of the same area.
    For an area, `area_diameter(a)`."""
    return area_diameter(area(v))


def disc_polygon(radius: float, n: int = 2048, centre: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Regular n-gon inscribed in a circle: a disc for the BEM (its vertices are smooth samples)."""
    t = 2 * np.pi * np.arange(n) / n
    return np.column_stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)])


def points_inside(v, points: np.ndarray) -> np.ndarray:
    """Which of points (K,2) lie strictly inside the polygon v (n,2), or a Boundary (its polygon is
    built once: 20 µs a call otherwise)."""
    poly = v.polygon if isinstance(v, Boundary) else shapely.Polygon(v)
    return shapely.contains_xy(poly, points[:, 0], points[:, 1])


class Boundary:
    """A closed polygon parametrised by arc length s ∈ [0, perimeter), s = 0 at vertex 0."""

    def __init__(self, vertices: np.ndarray):
        self.vertices = vertices
        closed = np.vstack([vertices, vertices[:1]])
        self.s_vertex = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
        self.perimeter = float(self.s_vertex[-1])
        self._closed = closed

    def point(self, s) -> np.ndarray:
        s = np.mod(s, self.perimeter)
        return np.column_stack([np.interp(s, self.s_vertex, self._closed[:, 0]),
                                np.interp(s, self.s_vertex, self._closed[:, 1])])

    def project(self, p) -> tuple[float, float]:
        """Arc length of the boundary point nearest to p, and the distance to it."""
        s, d = self.project_many(np.reshape(p, (1, 2)))
        return float(s[0]), float(d[0])

    def project_many(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Arc lengths (K,) of the boundary points nearest to points (K,2), and the distances (K,)."""
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        return _project(pts, self._closed, self.s_vertex)

    def edge(self, s):
        """The edge (index i: vertex i to i + 1) that arc length s in [0, perimeter) lies on, for a
        scalar or an array of s."""
        return np.minimum(np.searchsorted(self.s_vertex, s, side="right") - 1, len(self.vertices) - 1)

    def chord_share(self, sa: float, sb: float) -> float:
        """Area share of the smaller of the two parts the chord between boundary points sa and sb
        (arc lengths) cuts a convex polygon into: the boundary from sa to sb closed by the chord
        (shoelace, the vertices' part from prefix sums)."""
        P, n = self.perimeter, len(self.vertices)
        sa, sb = float(np.mod(sa, P)), float(np.mod(sb, P))
        if sb < sa:
            sa, sb = sb, sa                      # the share is symmetric: walk from the smaller
        v, cum = self._closed, self._cross_sums
        ia, ib = int(self.edge(sa)), int(self.edge(sb))
        pa, pb = self._at(sa, ia), self._at(sb, ib)
        cross = lambda p, q: p[0] * q[1] - p[1] * q[0]
        if ia == ib:
            twice = 0.0
        else:
            twice = cross(pa, v[ia + 1]) + (cum[ib] - cum[ia + 1]) + cross(v[ib], pb) + cross(pb, pa)
        part, whole = 0.5 * abs(twice), 0.5 * abs(cum[n])
        return min(part, whole - part) / whole

    def _at(self, s: float, i: int):
        """The point at arc length s (in [0, P)) on edge i (s_vertex[i] ≤ s): `point` for one s,
        with np.interp's formula, without its array round trips."""
        s0, s1 = self.s_vertex[i], self.s_vertex[i + 1]
        a, b = self._closed[i], self._closed[i + 1]
        if s1 == s0:
            return float(a[0]), float(a[1])
        return (float((b[0] - a[0]) / (s1 - s0) * (s - s0) + a[0]), float((b[1] - a[1]) / (s1 - s0) * (s - s0) + a[1]))

    @cached_property
    def _cross_sums(self) -> np.ndarray:
        """(n+1,) prefix sums of the shoelace terms x_i y_{i+1} − x_{i+1} y_i."""
        a, b = self._closed[:-1], self._closed[1:]
        return np.concatenate([[0.0], np.cumsum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])])

    @cached_property
    def polygon(self) -> shapely.Polygon:
        """The outline as a shapely Polygon."""
        return shapely.Polygon(self.vertices)

    @cached_property
    def convex(self) -> bool:
        """Whether the polygon is convex (`is_convex` within 1e-12 of its squared size: the rule
        the sample graph's notch check uses too)."""
        return is_convex(self.vertices, rtol=1e-12)

    def turning(self) -> np.ndarray:
        """(n,) angle [rad] by which the tangent turns at each vertex (either way)."""
        v = self.vertices
        e_in = v - np.roll(v, 1, axis=0)
        e_out = np.roll(v, -1, axis=0) - v
        return np.abs(np.arctan2(e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0], np.einsum("ij,ij->i", e_in, e_out)))

    def corners(self, angle: float = CORNER_ANGLE, most: int | None = None) -> np.ndarray:
        """Arc lengths (increasing) of the vertices whose tangent turns by more than `angle`; of
        them only the `most` sharpest if there are more."""
        turn = self.turning()
        k = np.flatnonzero(turn > angle)
        if most is not None and len(k) > most:
            k = np.sort(k[np.argsort(-turn[k], kind="stable")[:max(int(most), 0)]])
        return self.s_vertex[:-1][k]


@njit(cache=True)
def _project(points, closed, s_vertex):
    """`Boundary.project_many` in one pass over the edges per point (the numpy version built
    (K, n, 2) arrays: 50 µs for 4 contacts on a 400-vertex outline, three times a check)."""
    K, n = points.shape[0], closed.shape[0] - 1
    s = np.empty(K)
    dist = np.empty(K)
    for p in range(K):
        px, py = points[p, 0], points[p, 1]
        best, arg, t_best = np.inf, 0, 0.0
        for i in range(n):
            ax, ay = closed[i, 0], closed[i, 1]
            abx, aby = closed[i + 1, 0] - ax, closed[i + 1, 1] - ay
            apx, apy = px - ax, py - ay
            t = min(max((apx * abx + apy * aby) / (abx * abx + aby * aby), 0.0), 1.0)
            dx, dy = apx - t * abx, apy - t * aby
            d = np.sqrt(dx * dx + dy * dy)
            if d < best:
                best, arg, t_best = d, i, t
        abx, aby = closed[arg + 1, 0] - closed[arg, 0], closed[arg + 1, 1] - closed[arg, 1]
        s[p] = s_vertex[arg] + t_best * np.sqrt(abx * abx + aby * aby)
        dist[p] = best
    return s, dist
