"""The fragmenting lines of a verdict (§2.3) and the cut: lines → polygon fragments (Shapely)."""
from __future__ import annotations

import heapq

import numpy as np
import shapely
from numba import njit
from shapely.geometry import LineString, Polygon

from granbreak.geometry import (TOUCH, Boundary, closest_approach, area, as_polygon, ccw_ring, centroid,
                                equivalent_diameter, flush, necks, signed_area)
from granbreak.criterion.tree import arc_distances, arc_segments, tree_path
from granbreak.landscape import trace_ridge
from granbreak.records import Verdict


def extend(line: np.ndarray, length: float) -> np.ndarray:
    """Polyline with both ends pushed outward by `length` along their end segments."""
    line = np.ascontiguousarray(line, dtype=float)
    return _extend(line, float(length)) if len(line) >= 2 else line


@njit(cache=True)
def _extend(line, length):
    m = line.shape[0]
    out = np.empty((m + 2, 2))
    out[1:-1] = line
    for end, at, inner in ((0, 0, 1), (m + 1, m - 1, m - 2)):
        dx, dy = line[at, 0] - line[inner, 0], line[at, 1] - line[inner, 1]
        n = np.hypot(dx, dy)
        s = length / n if n > 0 else 0.0
        out[end, 0], out[end, 1] = line[at, 0] + s * dx, line[at, 1] + s * dy
    return out


def smooth(line: np.ndarray, width: float) -> np.ndarray:
    """Polyline with its wiggles shorter than about `width` smoothed out, its ends kept.

    Resampled every width/4 along its length and filtered with a Gaussian of σ = width/2, the
    polyline continued past each end by its point reflection there (so the ends stay where they
    are and a straight line stays straight). A line shorter than 2 × width is returned as it is.
    """
    line = np.ascontiguousarray(line, dtype=float)
    if len(line) < 3 or not width > 0:
        return line
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    if s[-1] < 2.0 * width:
        return line
    n = int(np.ceil(4.0 * s[-1] / width))
    t = np.linspace(0.0, s[-1], n + 1)
    pts = np.column_stack([np.interp(t, s, line[:, 0]), np.interp(t, s, line[:, 1])])
    kernel = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2)          # σ = 2 samples = width/2, to 3σ
    kernel /= kernel.sum()
    ext = np.vstack([2.0 * pts[0] - pts[6:0:-1], pts, 2.0 * pts[-1] - pts[-2:-8:-1]])   # n ≥ 8 samples
    out = np.column_stack([np.convolve(ext[:, k], kernel, mode="valid") for k in range(2)])
    out[0], out[-1] = line[0], line[-1]
    return out


def simplify(line: np.ndarray, tolerance: float) -> np.ndarray:
    """Polyline (k,2) within `tolerance` of `line` (m,2), its ends kept (Douglas–Peucker)."""
    line = np.ascontiguousarray(line, dtype=float)
    return line[_douglas_peucker(line, float(tolerance))] if len(line) > 2 else line


@njit(cache=True)
def _douglas_peucker(line, tol):
    """Mask of the vertices Douglas–Peucker keeps (distance to the chord segment, as GEOS does)."""
    m = line.shape[0]
    keep = np.zeros(m, dtype=np.bool_)
    keep[0] = keep[m - 1] = True
    stack = np.empty((m, 2), dtype=np.int64)
    stack[0, 0], stack[0, 1] = 0, m - 1
    top = 1
    while top > 0:
        top -= 1
        i, j = stack[top, 0], stack[top, 1]
        ax, ay = line[i, 0], line[i, 1]
        dx, dy = line[j, 0] - ax, line[j, 1] - ay
        ll = dx * dx + dy * dy
        worst, at = -1.0, -1
        for k in range(i + 1, j):
            px, py = line[k, 0] - ax, line[k, 1] - ay
            t = 0.0 if ll == 0.0 else min(1.0, max(0.0, (px * dx + py * dy) / ll))
            d = np.hypot(px - t * dx, py - t * dy)
            if d > worst:
                worst, at = d, k
        if at >= 0 and worst > tol:
            keep[at] = True
            stack[top, 0], stack[top, 1] = i, at
            stack[top + 1, 0], stack[top + 1, 1] = at, j
            top += 2
    return keep


def split(vertices: np.ndarray, lines, min_area: float = 0.0, neck: float = 0.0) -> list[np.ndarray]:
    """Cut a polygon along polylines; returns CCW (k,2) fragments whose areas sum to the parent's.

    Lines that do not reach the boundary on both sides cut nothing. Pieces smaller than
    `min_area` are merged into their largest neighbour so no sliver is produced. neck > 0: a piece
    is cut through its ligaments narrower than neck × its d_eq (`unnecked`).
    """
    scale = np.abs(vertices).max()
    poly = Polygon(flush(vertices, scale))
    if not lines:
        return [as_polygon(vertices)]
    cut = shapely.unary_union([poly.exterior] + [LineString(flush(l, scale)) for l in lines if len(l) >= 2])
    faces = shapely.get_parts(shapely.polygonize(shapely.get_parts(cut)))
    shapely.prepare(poly)
    faces = list(faces[(shapely.area(faces) > 1e-12 * poly.area)
                       & shapely.contains(poly, shapely.point_on_surface(faces))])
    faces = _merge_small(_fill_holes(faces), min_area, poly.area)
    faces = shapely.simplify(np.array(_fill_holes(faces), dtype=object), 0.0)   # merged pieces may ring another
    bad = ~shapely.is_valid(faces)
    faces[bad] = shapely.make_valid(faces[bad])          # a ring touching itself: its simple parts
    out = []
    for part in shapely.get_parts(faces):
        if part.geom_type == "Polygon" and part.area > 1e-12 * poly.area:
            for ring in unpinched(ccw_ring(shapely.get_coordinates(part.exterior))):
                if len(ring) >= 3:                        # (a needle whose short side is a repeat: no area)
                    out += unnecked(ring, neck, min_area) if neck > 0 else [ring]
    return out


def unpinched(ring: np.ndarray, most: int = 8) -> list[np.ndarray]:
    """A cut face's ring as simple rings: where a vertex k lies on a non-adjacent edge j (within
    TOUCH × the extent: a lobe GEOS left pinched to the rest at one point, refused as a fragment —
    "vertex 5 lies 1.1e-20 from edge 7", one breakage in about a thousand of a crushing run), the
    ring is cut there into the lobe v[k..j] and the rest v[k], v[j+1..k-1], which share the vertex
    and tile the ring's area exactly."""
    rings, done = [ring], []
    while rings:
        v = rings.pop()
        touch = closest_approach(v, TOUCH * np.ptp(v, axis=0).max()) if len(v) > 3 and most > 0 else None
        if touch is None:
            done.append(v)
            continue
        most -= 1
        rings += _ring_parts(v, *touch[:2])
    return done


CHORD_TOL = 1e-9   # a chord shorter than this × d_eq has no length: its ends are one point to round-off
NECK = 2e-2   # a ligament narrower than this × the piece's d_eq — about the sample spacing of a check near
              # breakage (grid 48) — is cut through (docs/method.md, "Necks")


def unnecked(ring: np.ndarray, neck: float = NECK, min_area: float = 0.0, most: int = 8) -> list[np.ndarray]:
    """A fragment cut through its necks (`geometry.necks` narrower than neck × its d_eq), narrowest
    first, where both parts keep at least min_area: a ligament that thin is a crack all but through
    — the load factor there converges only at elements and samples finer than the ligament (a grain
    of the default run held by one 2.6e-3 d_eq wide: 2.55 up to 512 elements, 0.094 from 768 on).
    The parts share the chord and tile the ring's area exactly."""
    rings, done = [ring], []
    while rings:
        v = rings.pop()
        parts = None
        for _, k, j, q in necks(v, neck * equivalent_diameter(v)) if most > 0 else ():
            parts = _ring_parts(v, k, j, q)
            if len(parts) == 2 and all(area(p) >= min_area and shapely.Polygon(p).is_valid for p in parts):
                break
            parts = None
        if parts is None:
            done.append(v)
        else:
            most -= 1
            rings += parts
    return done


def _ring_parts(v, k, j, q=None) -> list[np.ndarray]:
    """The two rings of v cut from vertex k to edge j (v[j] → v[j+1]): at the vertex itself (q None,
    the outline touches itself there) or along the chord to the point q of edge j; the parts that
    keep an area, counter-clockwise."""
    v = np.roll(v, -k, axis=0)                            # vertex k first; edge j is v[j'] -> v[j'+1]
    j = (j - k) % len(v)
    if q is None:
        parts = (v[: j + 1], np.vstack([v[:1], v[j + 1:]]))
    else:
        parts = (np.vstack([v[: j + 1], q]), np.vstack([q, v[j + 1:], v[:1]]))
    out = []
    for part in parts:
        part = ccw_ring(part) if len(part) >= 3 else part
        if len(part) >= 3 and abs(signed_area(part)) > 0:
            out.append(part)
    return out


def _fill_holes(faces):
    """A closed loop of lines inside a piece leaves it a hole: the loop's inside rejoins the piece.
    So does a piece that small pieces merged into it came to enclose (a DEM grain's cut: a piece of
    1.3 % of the area inside a ring of slivers merged into the largest, whose outline alone was kept
    — fragments summing to 1.0126 of the parent, which the DEM refused). Faces without a hole: as given."""
    if not any(len(f.interiors) for f in faces):
        return faces
    faces = np.array(faces, dtype=object)
    filled = shapely.polygons(shapely.get_exterior_ring(faces))
    points, inside = shapely.point_on_surface(faces), np.zeros(len(faces), bool)
    for j in np.flatnonzero(shapely.get_num_interior_rings(faces) > 0):   # only a holed piece holds one
        hit = shapely.contains(filled[j], points)
        hit[j] = False
        inside |= hit
    return list(filled[~inside])


def _merge_small(faces, min_area, whole_area):
    """Pieces below min_area merged, smallest first, into the neighbour they share the longest edge
    with (the next longest if that union is not one polygon: a merge never drops more than 1e-12 of
    the whole's area). Neighbours are found once and followed through the merges: a cut of a needle
    into 22 000 faces took tens of minutes when every piece was intersected with every other."""
    geom = list(faces)
    if len(geom) < 2:
        return geom
    arr = np.array(geom, dtype=object)
    near = [set() for _ in geom]
    for a, b in zip(*(ix.tolist() for ix in shapely.STRtree(arr).query(arr, predicate="intersects"))):
        if a != b:
            near[a].add(b)
    size = shapely.area(arr).tolist()
    alive, stuck, count = [True] * len(geom), [False] * len(geom), len(geom)
    small = [(a, k) for k, a in enumerate(size) if a < min_area]     # smallest first, ties in list order
    heapq.heapify(small)
    while count > 1 and small:
        a, k = heapq.heappop(small)
        if not alive[k] or stuck[k] or a != size[k]:
            continue                                  # merged, stuck, or grown since it was queued
        order = sorted(near[k])
        shared = shapely.length(shapely.intersection(geom[k], np.array([geom[j] for j in order], dtype=object)))
        stuck[k] = True
        for i in np.argsort(-shared, kind="stable"):
            if shared[i] <= 0:
                break
            j = order[i]
            union = shapely.union(geom[j], geom[k])
            if union.geom_type == "Polygon" and abs(union.area - size[j] - size[k]) <= 1e-12 * whole_area:
                geom[j], size[j], stuck[j], alive[k] = union, union.area, False, False
                count -= 1
                for m in near[k] - {j}:
                    near[m].discard(k)
                    near[m].add(j)
                near[j] |= near[k] - {j}
                near[j].discard(k)
                if size[j] < min_area:
                    heapq.heappush(small, (size[j], j))
                break
    return [g for g, keep in zip(geom, alive) if keep]


def smallest_piece(vertices: np.ndarray, line: np.ndarray) -> float:
    """Area fraction of the smallest piece a single line cuts off (0 if it cuts nothing).

    A line that crosses the boundary exactly twice, once in and once out, is sized by one signed-area
    walk (`_cut_area`); any other line (touching a vertex, weaving in and out, looping) by a full split.
    """
    return _cut_share(vertices, line, _smallest)


def chord_side_share(vertices, chord) -> float:
    """Area fraction of the polygon on the smaller side of a straight cut `chord` (2,2), extended
    past the boundary: the pieces it cuts summed by the side of the chord they lie on. On a convex
    outline, or wherever the chord crosses the boundary only twice, the smallest piece; where it
    weaves out and in across a serrated, non-convex outline, a tooth it clips off stays on its side
    — as the smallest piece alone, the share fell from 28 % to 0.08 % of a harvested fragment's area
    when a contact moved by 0.06 % of the perimeter, and its load factor from 1.18 to 29."""
    def smaller_side(parts, areas, chord):
        (x0, y0), (x1, y1) = chord[0], chord[-1]
        cen = np.array([centroid(q) for q in parts])
        left = (x1 - x0) * (cen[:, 1] - y0) - (y1 - y0) * (cen[:, 0] - x0) > 0
        return min(areas[left].sum(), areas[~left].sum()) / areas.sum()
    return _cut_share(vertices, chord, smaller_side)


def smallest_piece_by_split(vertices, line) -> float:
    """`smallest_piece` by cutting with Shapely (any line; the tests' reference for the walk)."""
    return _cut_share(vertices, line, _smallest, walk=False)


def _smallest(parts, areas, line) -> float:
    """The smallest piece's share of the area (for `_cut_share`)."""
    return areas.min() / areas.sum()


def _cut_share(vertices, line, of_parts, walk: bool = True) -> float:
    """A share of the area a line cuts: the signed-area walk's smallest piece where the line crosses
    the boundary twice (walk), else of_parts(pieces, their areas, line) of Shapely's split (0 when it
    leaves fewer than two pieces)."""
    v = np.ascontiguousarray(vertices, dtype=float)
    line = np.ascontiguousarray(line, dtype=float)
    if walk:
        a = _cut_area(v, line)
        if np.isfinite(a):
            return a
    parts = split(v, [line])
    if len(parts) < 2:
        return 0.0
    return float(of_parts(parts, np.array([area(q) for q in parts]), line))


@njit(cache=True)
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True)
def _inside(poly, x, y):
    """Crossing-number test of a point against a polygon (n,2)."""
    inside = False
    n = poly.shape[0]
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        yi, yj = poly[i, 1], poly[j, 1]
        if (yi > y) != (yj > y) and x < poly[i, 0] + (y - yi) * (poly[j, 0] - poly[i, 0]) / (yj - yi):
            inside = not inside
    return inside


@njit(cache=True)
def _cut_area(poly, line):
    """Smallest area fraction cut off a CCW polygon (n,2) by a polyline (m,2) that starts outside,
    enters once and leaves once (touching the boundary elsewhere only outside); NaN for any other
    line.

    Crossings are found segment against edge, merged where they are one point (a line vertex on the
    boundary, a boundary vertex on the line), and kept where the line changes sides. The piece left
    of the line is the ring entry → inside run → exit → boundary (CCW) → entry.
    """
    n, m = poly.shape[0], line.shape[0]
    tol = 1e-9                         # crossings closer than this along a segment are one point
    cap = 32
    hits = np.empty((cap, 5))          # (position along the line, boundary edge, u along it, x, y)
    count = 0
    for a in range(m - 1):
        px, py = line[a, 0], line[a, 1]
        rx, ry = line[a + 1, 0] - px, line[a + 1, 1] - py
        for i in range(n):
            qx, qy = poly[i, 0], poly[i, 1]
            j = i + 1 if i + 1 < n else 0
            sx, sy = poly[j, 0] - qx, poly[j, 1] - qy
            den = _cross(rx, ry, sx, sy)
            wx, wy = qx - px, qy - py
            if den == 0.0:
                if _cross(wx, wy, rx, ry) == 0.0 and (rx != 0.0 or ry != 0.0):
                    return np.nan       # collinear with an edge
                continue
            t = _cross(wx, wy, sx, sy) / den
            u = _cross(wx, wy, rx, ry) / den
            if t < -tol or t > 1.0 + tol or u < -tol or u > 1.0 + tol:
                continue
            if count == cap:
                return np.nan
            e = i
            if u > 1.0 - tol:           # at a boundary vertex: (edge of that vertex, 0)
                e, u = j, 0.0
            elif u < tol:
                u = 0.0
            hits[count, 0], hits[count, 1], hits[count, 2] = a + min(max(t, 0.0), 1.0), e, u
            hits[count, 3], hits[count, 4] = px + t * rx, py + t * ry
            count += 1
    if count < 2:
        return np.nan
    hits = hits[:count][np.argsort(hits[:count, 0])]
    keep = np.ones(count, dtype=np.bool_)      # one point found from several segments or edges
    for k in range(1, count):
        if hits[k, 0] - hits[k - 1, 0] < tol:
            keep[k] = False
    hits = hits[keep]
    count = hits.shape[0]
    side = np.empty(count + 1, dtype=np.bool_)  # inside before, between and after the crossings
    side[0] = _inside(poly, line[0, 0], line[0, 1])
    side[count] = _inside(poly, line[m - 1, 0], line[m - 1, 1])
    for k in range(1, count):
        x, y = _along(line, 0.5 * (hits[k - 1, 0] + hits[k, 0]))
        side[k] = _inside(poly, x, y)
    if side[0] or side[count]:
        return np.nan
    enter, leave, changes = -1, -1, 0
    for k in range(count):
        if side[k] != side[k + 1]:
            changes += 1
            if side[k + 1]:
                enter = k
            else:
                leave = k
        elif side[k]:
            return np.nan               # touches the boundary from inside: more than two pieces
    if changes != 2:
        return np.nan
    # the inside run: entry, the line's vertices strictly between, exit
    first = int(np.floor(hits[enter, 0] + tol)) + 1
    last = int(np.ceil(hits[leave, 0] - tol)) - 1
    run = np.empty((max(last - first + 1, 0) + 2, 2))
    run[0] = hits[enter, 3:]
    run[1:-1] = line[first:last + 1]
    run[-1] = hits[leave, 3:]
    r = run.shape[0]
    for a in range(r - 1):             # a run that crosses itself encloses more than one piece
        for b in range(a + 2, r - 1):
            ax, ay = run[a, 0], run[a, 1]
            dx, dy = run[a + 1, 0] - ax, run[a + 1, 1] - ay
            ex, ey = run[b + 1, 0] - run[b, 0], run[b + 1, 1] - run[b, 1]
            den = _cross(dx, dy, ex, ey)
            if den == 0.0:
                continue
            wx, wy = run[b, 0] - ax, run[b, 1] - ay
            t = _cross(wx, wy, ex, ey) / den
            u = _cross(wx, wy, dx, dy) / den
            if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
                return np.nan
    # boundary from the exit (edge e1) on to the entry (edge e0), counter-clockwise
    e0, e1 = int(hits[enter, 1]), int(hits[leave, 1])
    walk = (e0 - e1) % n
    if walk == 0 and hits[enter, 2] < hits[leave, 2]:
        walk = n
    twice = 0.0
    xs, ys = run[0, 0], run[0, 1]
    px, py = xs, ys
    for a in range(1, r):
        twice += px * run[a, 1] - run[a, 0] * py
        px, py = run[a, 0], run[a, 1]
    for w in range(walk):
        q = (e1 + 1 + w) % n
        twice += px * poly[q, 1] - poly[q, 0] * py
        px, py = poly[q, 0], poly[q, 1]
    twice += px * ys - xs * py
    total = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        total += poly[i, 0] * poly[j, 1] - poly[j, 0] * poly[i, 1]
    f = twice / total
    if not (0.0 < f < 1.0):
        return np.nan
    return min(f, 1.0 - f)


@njit(cache=True)
def _along(line, pos):
    """Point of a polyline at position pos = segment index + fraction."""
    a = min(int(pos), line.shape[0] - 2)
    t = pos - a
    return line[a, 0] + t * (line[a + 1, 0] - line[a, 0]), line[a, 1] + t * (line[a + 1, 1] - line[a, 1])


def piece_weight(share: float, min_piece: float) -> float:
    """The weight of a join's level whose cut leaves a smallest piece of `share` of the area: 0 below
    min_piece (a chip: local crushing, not breakage), rising linearly to 1 at twice min_piece. A hard
    threshold made the load factor jump where a contact's move carried a chip across it (on harvested
    DEM grains near breakage, 0.1 % of the perimeter took one from 1.83 to 0.29); with the ramp a
    piece about min_fragment breaks off at a load that rises smoothly as it shrinks to nothing."""
    if share <= min_piece:
        return 0.0
    return min(1.0, (share - min_piece) / min_piece)


SOFT_SIDE = 1.5   # a side's contacts share its chip test out to this many times the nearest one's distance
SMOOTH = 2.0       # a fragmenting line's wiggles shorter than this many sample spacings are smoothed out
SIDE_FORCE = 0.02  # a join weighs in full when each side's contacts carry this share of the grain's largest force


class Cutter:
    """Fragmenting line of a join (Section 2.3), or None when its cut would only chip a sliver.

    Whether a join chips is decided on the chord between the two contacts it joins — from the point
    of each one's loaded arc nearest to the connection point (a narrow contact's point itself; the
    foot on a whole face under load) — which does not depend on the resolution: not on the
    fragmenting line, whose path through the samples wanders by a spacing (a grain whose chip sat
    near `min_fragment` flipped its verdict with the grid: piece 3.2 % of the area at grid 32, 1.7 %
    at grid 64, threshold 3 %), nor on sampled areas (on harvested DEM grains a test on the parts'
    sample counts left 24 of 56 grains near breakage more than 2 % off at the default resolution,
    the chord 7).

    tree: the spanning forest of the merge tree (`criterion.tree.forest`), mask: the contact zones
    (`criterion.tree.contact_zones`); intervals (K,2): the contacts' load intervals in arc length;
    reach (K,): the zones' depths [m], where a traced line ends; forces (K,): the contacts' force
    magnitudes (None: equal), by which a side's contacts share its chip test and which a side must
    carry for its join to weigh in full (`side_force`).
    """

    def __init__(self, v, grid, values, tree, mask, intervals, reach, min_fragment, boundary=None, d_eq=None,
                 forces=None):
        self.v, self.grid, self.values, self.tree, self.mask = v, grid, values, tree, mask
        self.intervals = np.asarray(intervals, dtype=float).reshape(-1, 2)
        self.reach_k = np.asarray(reach, dtype=float)
        self.forces = np.ones(len(self.intervals)) if forces is None else np.asarray(forces, dtype=float)
        self.min_piece = max(min_fragment, 1e-6)
        self.d_eq = equivalent_diameter(v) if d_eq is None else d_eq
        self.reach = 0.05 * self.d_eq            # lines reach this past the boundary
        self._slopes = None
        self._arcs = None                        # `arc_segments` of the intervals, when a side needs them
        self._pairs = {}                         # (a, b) -> `_pair`
        self._full = SIDE_FORCE * self.forces.max()     # a side carrying this weighs in full
        self.bd = Boundary(v) if boundary is None else boundary     # (a cached shape's, with v its vertices)
        self._convex = self.bd if self.bd.convex else None

    def __call__(self, join, trace: bool | None):
        """(line, weight) of a join — the fragmenting line (traced along the ridge when `trace`; None:
        the weight alone, no line) and the weight of its level, `piece_weight` of the piece its chord
        cuts off times the weaker side's `side_force` — or None for a chip."""
        pairs = sorted(((ta * tb, a, b) for ta, a in self._side_contacts(join, join.side_a)
                        for tb, b in self._side_contacts(join, join.side_b)), key=lambda p: -p[0])
        tested = [(t, *self._pair(a, b), a, b) for t, a, b in pairs]   # (share, weight, ends, a, b), nearest first
        weight = sum(t * w for t, w, *_ in tested) * min(self.side_force(join.side_a), self.side_force(join.side_b))
        _, _, (ea, eb), ka, kb = next((x for x in tested if x[1] > 0), tested[0])  # nearest that cuts
        if weight == 0.0:
            return None
        if trace is None:
            return None, weight
        pa, pb = self._path(join, ka), self._path(join, kb)
        tree_line = np.vstack([ea, pa[::-1], join.point, pb, eb])
        h = self.grid.h
        if not trace:
            return extend(simplify(tree_line, 0.75 * h), self.reach), weight
        # follow the ridge of ψ (Eq. 8), to within h/2 (finer than the samples), smoothed at SMOOTH
        # spacings (`smooth`); a traced ridge that cuts a sliver (it left the ridge) falls back to
        # the tree path, and that to the chord, which the chip test passed: the line that cuts never
        # leaves a piece below min_fragment
        for line in (self._trace(join, ((ka, pa, ea), (kb, pb, eb))), tree_line):
            cutting = extend(simplify(smooth(line, SMOOTH * h), 0.5 * h), self.reach)
            if self._whole(cutting):
                return cutting, weight
        return self.chord(ea, eb), weight

    def _pair(self, a: int, b: int):
        """(piece_weight, chord ends) of the chord between contacts a and b (`toward` each other):
        it depends on the two contacts alone, so each pair is sized once per grain, whichever joins
        test it."""
        got = self._pairs.get((a, b))
        if got is None:
            ends = self.toward(a, b), self.toward(b, a)
            got = self._pairs[(a, b)] = (piece_weight(self.share(*ends), self.min_piece), ends)
        return got

    def distances(self, ks, x) -> np.ndarray:
        """The distances (len(ks),) in the plane from x to contacts ks' loaded arcs (the outline over
        each load interval). A distance to a set is continuous in x and in the set; the point of the
        interval nearest along the outline to x's own nearest outline point was not: where x lay
        about as far from two faces its outline point jumped between them, and with it the contact a
        side's chip test took as the nearest (on a harvested grain a 0.1 % move of the contacts took
        a join's weight from 1 to 0.06, its load factor from 0.55 to 9.0:
        tests/data/side_distance_jump.json)."""
        if self._arcs is None:
            self._arcs = arc_segments(self.bd, self.intervals)
        point = np.asarray(x, dtype=float).reshape(1, 2)
        return arc_distances(point, *self._arcs, len(self.intervals))[0, list(ks)]

    def toward(self, k: int, j: int) -> np.ndarray:
        """Where a cut from contact j enters contact k: the point of k's load interval nearest along
        the outline to j's middle — a narrow contact's own point, the near end of a whole face under
        load. It depends on the contacts alone: measured from the connection point (the foot under
        it on a wide face), a chip's share moved with the grid (5.7 % at 512/64 against 6.0 %)."""
        a, b = self.intervals[j]
        return self._clamp(k, 0.5 * (a + b))

    def _clamp(self, k: int, s: float) -> np.ndarray:
        """The point of contact k's load interval nearest along the outline to arc length s: s itself
        inside it, else its nearer end. (The point of the arc nearest in the plane jumped between the
        legs of an arc round a corner: a move of 0.1 % of the perimeter took a chip's chord from
        0.9 % to 6.5 % of the area.)"""
        P = self.bd.perimeter
        a, b = self.intervals[k]
        off = (s - a) % P
        if off > b - a:                                  # outside: the nearer end round the outline
            s = b if off - (b - a) < P - off else a
        s %= P
        i = int(self.bd.edge(s))
        return np.array(self.bd._at(s, i))

    def share(self, ea, eb) -> float:
        """Area share of the smaller piece the chord between boundary points ea and eb (2,) cuts off.
        A chord of no length — two contacts whose load intervals touch, so that each enters the other
        at their common end — cuts off nothing: extended past the boundary along the round-off between
        its ends, it cut a chip of 5.4 % off a harvested sliver at one start vertex of 21 and nothing
        at the others (tests/data/touching_intervals.json)."""
        if np.hypot(*np.subtract(eb, ea)) <= CHORD_TOL * self.d_eq:
            return 0.0
        if self._convex is not None:             # the chord stays inside: the arc it closes
            s = self._convex.project_many(np.array([ea, eb]))[0]
            return self._convex.chord_share(s[0], s[1])
        return chord_side_share(self.v, self.chord(ea, eb))

    def chord(self, ea, eb) -> np.ndarray:
        """The straight cut between boundary points ea and eb, extended past the boundary."""
        return extend(np.vstack([ea, eb]), self.reach)

    def _whole(self, line) -> bool:
        """Whether an (extended) line's cut leaves no piece below min_fragment."""
        return smallest_piece(self.v, line) >= self.min_piece

    def side_force(self, side) -> float:
        """The weight a join gets from one side's load: the force its contacts carry, as a share of
        the grain's largest contact force over SIDE_FORCE, at most 1. A contact's damaged domain
        needs a load behind it: on a harvested grain (tests/data/weak_neighbour.json) a contact
        carrying 0.3 % of the largest force held a join that set the load factor to 0.52 down to
        1e-6 of its force, and 0.30 once it was too small to count; now the load factor goes to the
        one without it as its force goes to zero."""
        return min(1.0, float(self.forces[list(side)].sum()) / self._full)

    def _side_contacts(self, join, side) -> list[tuple[float, int]]:
        """(share, contact) of a side's contacts in the join's chip test: the one whose load interval
        is nearest to the connection point (the first the spanning tree reached changed with the grid
        and, with it, whether the join chipped), blended with those almost as near: each weighs
        1 − (d/d_nearest − 1)/(SOFT_SIDE − 1) (none from SOFT_SIDE × the nearest distance on), the
        shares normalised — continuous in every distance. A hard switch made the load factor jump
        where it swapped a contact whose chord cut the grain for one whose chord ran along the
        outline (0.76 to 6.7 on a harvested grain, a contact moved by 0.1 % of the perimeter). A
        contact carrying less than SIDE_FORCE of the largest force counts as farther, d over its
        `side_force`, so that one whose force goes to zero leaves the blend continuously."""
        if len(side) == 1:
            return [(1.0, side[0])]
        d = self.distances(side, join.point) / np.array([self.side_force([k]) for k in side])
        near = d.min()
        if near <= 0:
            return [(1.0, side[int(np.argmin(d))])]
        t = np.clip(1.0 - (d / near - 1.0) / (SOFT_SIDE - 1.0), 0.0, 1.0)
        return [(float(x) / t.sum(), k) for x, k in zip(t, side) if x > 0]

    def _path(self, join, k: int) -> np.ndarray:
        """The spanning-tree path (points) from the connection point to contact k's zone."""
        return self.grid.points[tree_path(self.tree, join.sample, (self.mask & (1 << k)) != 0)[1:]]

    def _trace(self, join, ends):
        if self._slopes is None:
            self._slopes = self.grid.derivatives(self.values)
        halves = []
        for k, path, end in ends:
            heading = (path[min(2, len(path) - 1)] if len(path) else end) - join.point
            halves.append(trace_ridge(self.grid, *self._slopes, join.point, end,
                                      max(1.5 * self.grid.h, self.reach_k[k]), heading=heading))
        return np.vstack([halves[0][::-1], halves[1][1:]])


def cut(verdict: Verdict, v, lines, min_fragment: float):
    """The fragments of a broken verdict: none below min_fragment (at least 1e-3) × the parent's area —
    such slivers merge into the neighbour they share the longest edge with; a cut that leaves fewer
    than two pieces only chips."""
    verdict.fragments = split(v, lines, min_area=max(min_fragment, 1e-3) * area(v), neck=NECK)
    if len(verdict.fragments) < 2:
        verdict.broken, verdict.reason, verdict.load_factor, verdict.fragments = False, "only_chips", np.inf, []
