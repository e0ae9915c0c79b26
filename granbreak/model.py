"""The breakage hook: BreakageModel.check(vertices, contacts) -> Verdict."""
from __future__ import annotations

import logging
import math
import warnings
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from granbreak import bem, criterion, fragments, landscape
from granbreak.criterion import CRITERIA, averaged
from granbreak.bem import kernels
from granbreak.contacts import as_contacts, prepared
from granbreak.geometry import Boundary, area, as_polygon, equivalent_diameter, flush, points_inside
from granbreak.landscape import sample_grid
from granbreak.psi import psi
from granbreak.records import Contact, FewContactsWarning, Material, ShapeCacheWarning, Verdict



@dataclass(frozen=True)
class CacheInfo:
    """The shape cache of a BreakageModel: shapes held, held_bytes (now), budget_bytes (the most
    they will hold, what the limit counts), max_shapes and max_bytes (its limits)."""

    shapes: int
    held_bytes: int
    budget_bytes: int
    max_shapes: int
    max_bytes: int
SCREEN_MARGIN = 0.05    # refining a saddle moves its level far less than this
FAR = 4.0               # vertices farther than this × their extent from the origin are shifted to their centre
SAME_GRAIN = 20         # new shapes with one area and perimeter before the model warns of world-frame input
MIN_SAMPLES = 8         # a grain too thin for this many samples of its grid is refused
ON_ERROR = ("raise", "skip")
log = logging.getLogger("granbreak")
DEFAULT_ELEMENTS = 128  # resolution at which the load factor is within 2 % of the converged one
DEFAULT_GRID = 24       # (benchmarks/resolution.py; docs/method.md has the table)


class _Shape:
    """What depends only on a particle's shape: BEM operator, samples and their graph, and — from
    its first check on — the map S (3M, 2N, float32) from nodal displacements to stress at the samples.

    A check integrates its contact loads over their exact parts of the elements (the mesh ignores
    where the contacts are): σ = ∫D t − S u, the direct term by `kernels.load_stress` over the few
    loaded pieces, u from one solve with the cached LU.
    """

    def __init__(self, vertices, nu, plane, elements, grid):
        """vertices: validated (`_centred`)."""
        self.op = bem.Operator(vertices, nu, plane, elements, eager_G=False, validated=True)
        self.grid = sample_grid(self.op.vertices, grid)
        self._S = None

    def stress(self, analysis) -> np.ndarray:
        """(M,3) stress at the samples."""
        if self._S is None:
            # the samples lie at least h/10 inside (`sample_grid`), far beyond bem.NEAR_BOUNDARY:
            # Operator.check_points would return them as they are (0.3-1 ms a shape for nothing).
            # The map is kept in float32 (kernels.matvec32: half the memory and the time of its
            # product; the stress at the samples to 5e-8 of its largest value)
            pts = np.ascontiguousarray(self.grid.points, dtype=float)
            self._S = kernels.double_layer(pts, self.op.mesh.nodes, self.op.nu, np.float32)
        return analysis.direct(self.grid.points) - kernels.matvec32(self._S, analysis.u.reshape(-1)).reshape(-1, 3)

    @property
    def nbytes(self) -> int:
        """Most memory the shape will hold [bytes] (S after its first check), what the cache budgets
        for it."""
        return 4 * 3 * len(self.grid.points) * 2 * self.op.mesh.n + self.op.H.nbytes

    @property
    def held_bytes(self) -> int:
        """Memory the shape holds now [bytes]."""
        arrays = [self.op.H, self.op.__dict__.get("G"), self._S]
        return sum(a.nbytes for a in arrays if a is not None)


class BreakageModel:
    """Energy-landscape breakage (Sections 2.2–2.3), or an averaged-stress baseline (Eq. 1).

    material: gb.Material; criterion: "landscape", "hydrostatic", "von_mises" or "max_principal";
    elements: boundary elements per particle (default 128); grid: sample spacings across the
    equivalent diameter (default 24) — the load factor there is within 2 % of the converged one on
    packing grains (docs/method.md, "Resolution"); keep_landscape: attach the samples and ψ to each
    Verdict;
    screen: skip the chip tests and lines of particles that provably hold — the highest join level
    bounds ψ* from above, so ε > (1 + SCREEN_MARGIN)·level means unbroken; their load_factor is
    then that bound (a lower bound of the exact one) and `Verdict.screened` is True.
    An infinite eps (an unbreakable grain) gives an unbroken verdict without any work.
    Operators are cached per shape (vertices in the body frame), so a DEM grain reuses its own;
    the cache keeps the most recently used shapes, at most cache_size of them in cache_bytes.
    on_residual: "warn" (ResidualWarning), "raise" (ValueError) or "ignore" when the input loads'
    relative equilibrium residual exceeds bem.RESIDUAL_TOL (0.05). See docs/integration.md.
    """

    def __init__(self, material: Material, criterion: str = "landscape", elements: int = DEFAULT_ELEMENTS,
                 grid: int = DEFAULT_GRID, keep_landscape: bool = False, screen: bool = False,
                 cache_bytes: int = 2 << 30, cache_size: int = 100_000, on_residual: str = "warn"):
        if not isinstance(material, Material):
            raise TypeError("material must be a granbreak.Material.")
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}.")
        if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)):
            raise TypeError(f"grid must be an integer number of sample spacings, got {grid!r}.")
        if int(grid) < 8:
            raise ValueError(f"grid must be at least 8 sample spacings across a particle, got {grid}.")
        if elements is None:
            raise ValueError("elements must be a number of boundary elements (the model's default is 64).")
        bem.check_residual(0.0, on_residual)
        self.material = material
        self.criterion = criterion
        self.elements = bem.check_elements(elements)
        self.grid = int(grid)
        self.on_residual = on_residual
        self.errors: list[tuple[int, Exception]] = []      # (item index, error) of the last check_many
        self._signatures: dict = {}
        self.keep_landscape = keep_landscape
        self.screen = screen
        self.cache_bytes = int(cache_bytes)
        self.cache_size = int(cache_size)
        self._shapes: OrderedDict[bytes, _Shape] = OrderedDict()     # least recently used first
        self._cached_bytes = 0
        self._centred = None     # (key, v, origin) of the last new shape check() validated

    # -- public ---------------------------------------------------------------------------
    def check(self, vertices, contacts, eps: float | None = None, pose=None) -> Verdict:
        """Verdict for a particle (n,2) [m] under contacts (gb.Contact, forces ON the grain [N]).

        eps: the threshold ε [Pa] (None: material.strength(d_eq) — size law and d_min, no Weibull
        scatter; inf: unbreakable). pose: None — vertices, contacts and the verdict share one frame;
        or (position (2,), angle [rad]) — vertices in the grain's body frame (what the shape cache
        keys on), contacts and the returned fragments, lines, connection points and contacts in the
        world frame, x_world = R(angle) x_body + position. Raw contacts are prepared
        (granbreak.contacts.prepare: projected onto the outline, merged, widths capped).
        """
        rot, shift = _pose(pose)
        contacts = as_contacts(contacts)
        if rot is not None:                              # world → body: x_b = Rᵀ (x_w − p), f_b = Rᵀ f_w
            contacts = [Contact((np.asarray(c.point) - shift) @ rot, np.asarray(c.force) @ rot, c.width, c.fixed)
                        for c in contacts]
        key = _key(vertices)
        shape = self._shapes.get(key)                     # a cached shape was validated when it was built
        if shape is None:
            v, origin = _centred(vertices)
            self._centred = (key, v, origin)              # for _shape: validating twice cost 0.4 ms
            boundary, d_eq = Boundary(v), equivalent_diameter(v)
        else:
            v, origin, boundary, d_eq = shape.op.vertices, shape.origin, shape.op.boundary, shape.op.d_eq
        if origin is not None:
            contacts = [Contact(np.asarray(c.point) - origin, c.force, c.width, c.fixed) for c in contacts]
        contacts = prepared(boundary, d_eq, contacts)
        verdict = self._verdict(vertices, v, contacts, d_eq, eps)
        verdict.contacts = contacts
        return _to_frame(verdict, origin, rot, shift)

    def close(self) -> None:
        """Nothing to release (the BreakageHook protocol; a CheckPool closes its workers)."""

    @property
    def cache_info(self) -> CacheInfo:
        """How full the per-shape cache is: shapes held, bytes they hold now, bytes budgeted for
        them (their most), and the limits cache_size and cache_bytes."""
        return CacheInfo(len(self._shapes), sum(s.held_bytes for s in self._shapes.values()),
                         self._cached_bytes, self.cache_size, self.cache_bytes)

    def check_many(self, items, on_error: str = "raise") -> list:
        """Verdicts for a list of (vertices, contacts[, eps[, pose]]) — the checks of one DEM step.

        on_error="raise": the first failing item's error, its message starting "item k:";
        "skip": a failing item gives None, its (index, error) is kept in `self.errors` and logged
        (logger "granbreak"), the others get their verdicts.
        """
        if on_error not in ON_ERROR:
            raise ValueError(f"on_error must be one of {ON_ERROR}, got {on_error!r}.")
        self.errors = []
        out = []
        with bem.one_blas_thread():
            for k, item in enumerate(items):
                try:
                    out.append(self.check(*_item(item, k)))
                except Exception as e:                   # noqa: BLE001 — named, then raised or kept
                    err = with_index(e, k)
                    if on_error == "raise":
                        raise err from e
                    self.errors.append((k, err))
                    log.warning("breakage check skipped: %s: %s", type(err).__name__, err)
                    out.append(None)
        return out

    def _verdict(self, vertices, v, contacts, d_eq, eps) -> Verdict:
        if eps is None:
            eps = self.material.strength(d_eq)
        elif isinstance(eps, bool) or not isinstance(eps, (int, float, np.integer, np.floating)):
            raise TypeError(f"eps must be a number (a stress in Pa, inf: unbreakable) or None, got {eps!r}.")
        eps = float(eps)
        if not eps > 0:
            raise ValueError(f"eps must be a positive stress (inf: unbreakable), got {eps!r}.")
        if eps == np.inf:
            return Verdict(False, np.inf, reason="unbreakable")
        active = [c for c in contacts if c.fixed or c.force != (0.0, 0.0)]       # (forces are float pairs)
        loaded = sum(not c.fixed for c in active)
        if loaded == 0 or (loaded == 1 and not any(c.fixed for c in active)):
            if loaded == 1:
                warnings.warn("only one contact carries load: a free grain under one force has no stress "
                              "(is the other contact missing, or in another frame?).", FewContactsWarning,
                              stacklevel=3)
            return Verdict(False, np.inf, reason="too_few_contacts")
        if self.criterion != "landscape":
            return averaged.averaged_verdict(v, active, eps, self.criterion, self.material, self.elements, _cut)
        with bem.one_blas_thread():
            return self._landscape(vertices, v, active, eps)

    # -- landscape ------------------------------------------------------------------------
    def _shape(self, vertices) -> _Shape:
        """The cached shape of the vertices as the caller gives them (a DEM grain: its body frame)."""
        key = _key(vertices)
        s = self._shapes.get(key)
        if s is None:
            m = self.material
            known = self._centred
            v, origin = known[1:] if known is not None and known[0] == key else _centred(vertices)
            s = _Shape(v, m.nu, m.plane, self.elements, self.grid)
            s.origin = origin
            self._shapes[key] = s
            self._cached_bytes += s.nbytes
            self._count_shape(s)
            while len(self._shapes) > 1 and (len(self._shapes) > self.cache_size or
                                             self._cached_bytes > self.cache_bytes):
                self._cached_bytes -= self._shapes.popitem(last=False)[1].nbytes
        self._shapes.move_to_end(key)
        return s

    def _count_shape(self, s: _Shape):
        """Warn once when SAME_GRAIN new shapes share one area and perimeter: world-frame vertices of a
        moving grain miss the cache at every pose (6 ms a check instead of about 1.5, 1.8 MB each)."""
        sig = (float(f"{area(s.op.vertices):.9g}"), float(f"{s.op.boundary.perimeter:.9g}"))
        if len(self._signatures) > 10_000:
            self._signatures.clear()
        n = self._signatures[sig] = self._signatures.get(sig, 0) + 1
        if n == SAME_GRAIN:
            warnings.warn(f"{n} new shapes of one area and perimeter were built: the same grain given in "
                          f"moving coordinates? Give body-frame vertices with check(..., pose=(position, angle)) "
                          f"so its operator is reused.", ShapeCacheWarning, stacklevel=7)

    def _solve(self, vertices, v, contacts):
        """BEM analysis, sample grid and ψ at the samples of one loaded particle (vertices as given,
        v validated)."""
        m = self.material
        if any(c.fixed for c in contacts):      # mixed problem: mesh fitted to the supports
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, self.elements, contact_width=m.contact_width)
            grid = sample_grid(a.op.vertices, self.grid)
            _enough_samples(grid, self.grid)
            stress = a.stress(grid.points)
        else:                                   # cached shape: one product with its traction map
            shape = self._shape(vertices)
            _enough_samples(shape.grid, self.grid)
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, operator=shape.op,
                             contact_width=m.contact_width)
            grid = shape.grid
            stress = shape.stress(a)
        bem.check_residual(a.residual, self.on_residual, where="check: ", stacklevel=6)
        values = psi(stress, m.nu, m.plane)
        if not np.all(np.isfinite(values)):
            raise FloatingPointError("the energy landscape is not finite; check the contact forces.")
        return a, grid, values

    def _landscape(self, vertices, v, contacts, eps) -> Verdict:
        m = self.material
        a, grid, values = self._solve(vertices, v, contacts)
        forces = np.linalg.norm(a.forces, axis=1)
        loaded = forces > 1e-9 * forces.max()
        cpts = flush([c.point for c in contacts], np.abs(v).max())[loaded]
        radius = 0.5 * (a.intervals[:, 1] - a.intervals[:, 0])[loaded]
        pts, h = grid.points, grid.h
        mask = criterion.seed_masks(pts, h, cpts, radius)
        field = _landscape_at(a, v, m)
        joins, edges = criterion.joins(pts, values, grid.indptr, grid.indices, mask, h, field)
        top = max((j.level for j in joins), default=0.0)    # bounds ψ* from above
        if self.screen and not self.keep_landscape and eps > (1 + SCREEN_MARGIN) * top:
            return Verdict(broken=False, load_factor=eps / top if top > 0 else np.inf, residual=a.residual,
                           screened=True, reason="holds" if top > 0 else "only_chips")
        tree = criterion.forest(edges, len(pts))
        cut = _Cutter(v, grid, values, tree, mask, cpts, radius, m.min_fragment, *_outline(a.op, v))
        chosen, lines = [], []
        for j in joins:                          # decreasing level
            if chosen and j.level < m.lam * chosen[0].level:
                break
            line = cut(j, trace=self.keep_landscape or eps <= (chosen[0] if chosen else j).level)
            if line is not None:                 # None: a chip at a contact, not breakage
                chosen.append(j)
                lines.append(line)
        verdict = Verdict(broken=False, load_factor=np.inf, residual=a.residual, reason="only_chips")
        if chosen and chosen[0].level > 0:
            verdict.load_factor = eps / chosen[0].level
            verdict.broken = bool(verdict.load_factor <= 1.0)
            verdict.reason = "broken" if verdict.broken else "holds"
            verdict.connection_points = np.array([j.point for j in chosen])
            verdict.join_levels = np.array([j.level for j in chosen])
            verdict.lines = lines
            if verdict.broken:
                _cut(verdict, v, lines, m.min_fragment)
        if self.keep_landscape:
            verdict.landscape = {"points": pts, "psi": values, "eps": eps, "spacing": h}
        return verdict

class _Cutter:
    """Fragmenting line of a join (Section 2.3), or None when its cut would only chip a sliver.

    Whether a join chips is decided on the chord between the two contacts it joins (extended past
    the boundary), which does not depend on the resolution — not on the fragmenting line, whose
    path through the samples wanders by a spacing (a grain whose chip sits near `min_fragment`
    flipped its verdict with the grid: piece 3.2 % of the area at grid 32, 1.7 % at grid 64,
    threshold 3 %), nor on the connection point, which a coarse grid can place at another saddle
    (on 28 test grains, 2 of them broke at grid 24 through a join that at grid 32 chips).
    """

    def __init__(self, v, grid, values, tree, mask, cpts, radius, min_fragment, boundary=None, d_eq=None):
        self.v, self.grid, self.values, self.tree, self.mask = v, grid, values, tree, mask
        self.cpts, self.radius = cpts, radius
        self.min_piece = max(min_fragment, 1e-6)
        self.reach = 0.05 * (equivalent_diameter(v) if d_eq is None else d_eq)   # lines reach this past the boundary
        self._slopes = None
        bd = Boundary(v) if boundary is None else boundary          # (a cached shape's, with v its vertices)
        self._convex = bd if bd.convex else None
        self._s = bd.project_many(cpts)[0] if self._convex is not None and len(cpts) else None

    def __call__(self, join, trace: bool):
        ends = [self._tree_end(join, side) for side in (join.side_a, join.side_b)]
        if self.chips(join, ends[0][0], ends[1][0]):
            return None
        rough = np.vstack([self.cpts[ends[0][0]], ends[0][1][::-1], join.point, ends[1][1], self.cpts[ends[1][0]]])
        rough = fragments.extend(fragments.simplify(rough, 0.75 * self.grid.h), self.reach)
        if not trace:
            return rough
        # follow the ridge of ψ (Eq. 8), to within h/2 (finer than the samples); a traced ridge that
        # cuts a sliver (it left the ridge) falls back to the tree path, and that to the chord, which
        # the chip test passed: the line that cuts never leaves a piece below min_fragment
        traced = self._cut(fragments.simplify(self._trace(join, ends), 0.5 * self.grid.h))
        if traced is not None:
            return traced
        return rough if self._whole(rough) else self.chord(ends[0][0], ends[1][0])

    def chips(self, join, a: int, b: int) -> bool:
        """Whether the cut of a join between contacts a and b only chips a piece below min_fragment."""
        if self._convex is not None:             # the chord stays inside: the arc it closes
            return self._convex.chord_share(self._s[a], self._s[b]) < self.min_piece
        return not self._whole(self.chord(a, b))

    def chord(self, a: int, b: int) -> np.ndarray:
        """The straight cut between contacts a and b, extended past the boundary."""
        return fragments.extend(np.vstack([self.cpts[a], self.cpts[b]]), self.reach)

    def _whole(self, line) -> bool:
        """Whether an (extended) line's cut leaves no piece below min_fragment."""
        return fragments.smallest_piece(self.v, line) >= self.min_piece

    def _cut(self, line):
        """The line extended past the boundary, or None if its cut only chips a sliver."""
        line = fragments.extend(line, self.reach)
        return line if self._whole(line) else None

    def _tree_end(self, join, side):
        """The contact a join reaches on one side — of that side's contacts the nearest to the
        connection point (the first the spanning tree reaches changed with the grid and, with it,
        whether the join chips) — and the spanning-tree path (samples) to it."""
        k = side[int(np.argmin(np.hypot(*(self.cpts[side] - join.point).T)))] if len(side) > 1 else side[0]
        path = criterion.tree_path(self.tree, join.sample, (self.mask & (1 << k)) != 0)
        return k, self.grid.points[path[1:]]

    def _trace(self, join, ends):
        if self._slopes is None:
            self._slopes = self.grid.derivatives(self.values)
        halves = []
        for k, path in ends:
            heading = (path[min(2, len(path) - 1)] if len(path) else self.cpts[k]) - join.point
            halves.append(landscape.trace_ridge(self.grid, *self._slopes, join.point, self.cpts[k],
                                                max(1.5 * self.grid.h, self.radius[k]), heading=heading))
        return np.vstack([halves[0][::-1], halves[1][1:]])


def _cut(verdict: Verdict, v, lines, min_fragment: float):
    """The fragments of a broken verdict: none below min_fragment (at least 1e-3) × the parent's area —
    such slivers merge into the neighbour they share the longest edge with; a cut that leaves fewer
    than two pieces only chips."""
    verdict.fragments = fragments.split(v, lines, min_area=max(min_fragment, 1e-3) * area(v))
    if len(verdict.fragments) < 2:
        verdict.broken, verdict.reason, verdict.load_factor, verdict.fragments = False, "only_chips", np.inf, []


def _outline(op, v):
    """(Boundary, d_eq) of an operator whose vertices are v, else (None, None)."""
    if op.vertices is v or (op.vertices.shape == v.shape and np.array_equal(op.vertices, v)):
        return op.boundary, op.d_eq
    return None, None


def _enough_samples(grid, n: int):
    if len(grid.points) < MIN_SAMPLES:
        raise ValueError(f"vertices: the grain is too thin for its sample grid ({len(grid.points)} samples inside "
                         f"at grid={n}; at least {MIN_SAMPLES}): a degenerate sliver, or raise grid.")


def _centred(vertices):
    """Validated vertices and the origin they were shifted by (None when near the origin already):
    a grain far from the origin (FAR × its extent) is worked on about its bounding-box centre, where
    its coordinates keep their digits (at an offset of 1e12 a 2 m disc lost 2.6e-5 of its area)."""
    v = as_polygon(vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = 0.5 * (lo + hi)
    if np.abs(centre).max() <= FAR * np.ptp(v, axis=0).max():
        return v, None
    return as_polygon(np.asarray(vertices, dtype=float) - centre), centre


def _pose(pose):
    """(rotation (2,2), position (2,)) of a pose (position, angle), or (None, None)."""
    if pose is None:
        return None, None
    try:
        position, angle = pose
        p = np.asarray(position, dtype=float).reshape(2)
        angle = float(angle)
    except (TypeError, ValueError):
        raise TypeError(f"pose must be (position (2,), angle [rad]), got {pose!r}.") from None
    if not (np.all(np.isfinite(p)) and math.isfinite(angle)):
        raise ValueError(f"pose must be finite, got position={p.tolist()}, angle={angle!r}.")
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]]), p


def _to_frame(verdict: Verdict, origin, rot, shift) -> Verdict:
    """The verdict's geometry moved back by origin, then to the world frame of a pose."""
    if origin is None and rot is None:
        return verdict

    def move(x):
        x = np.asarray(x, dtype=float)
        if origin is not None:
            x = x + origin
        return x @ rot.T + shift if rot is not None else x

    verdict.fragments = [move(f) for f in verdict.fragments]
    verdict.lines = [move(line) for line in verdict.lines]
    if len(verdict.connection_points):
        verdict.connection_points = move(verdict.connection_points)
    verdict.contacts = [Contact(move(c.point), np.asarray(c.force) @ rot.T if rot is not None else c.force,
                                c.width, c.fixed) for c in verdict.contacts]
    if verdict.landscape is not None:
        verdict.landscape["points"] = move(verdict.landscape["points"])
    return verdict


def _item(item, k: int):
    try:
        n = len(item)
    except TypeError:
        n = -1
    if not 2 <= n <= 4:
        raise TypeError(f"an item must be (vertices, contacts[, eps[, pose]]), got {type(item).__name__}.")
    return item


def with_index(e: Exception, k: int) -> Exception:
    """The error e with its message starting "item k: " (same type when it can be rebuilt from a message)."""
    msg = f"item {k}: {e}"
    try:
        err = type(e)(msg)
    except Exception:                                  # noqa: BLE001 — an exception that needs other arguments
        err = RuntimeError(f"{type(e).__name__}: {msg}")
    return err
def _landscape_at(analysis, v, material):
    """ψ at points (k,2) of a solved particle, NaN at those not strictly inside it (predict: 0 at
    those inside, without evaluating ψ)."""
    outline = _outline(analysis.op, v)[0] or v

    def field(x, predict=False):
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 2)
        out = np.full(len(x), np.nan)
        inside = points_inside(outline, x) & np.all(np.isfinite(x), axis=1)
        if predict:
            out[inside] = 0.0
        elif inside.any():
            out[inside] = psi(analysis.stress(np.ascontiguousarray(x[inside]), checked=True), material.nu,
                              material.plane)
        return out
    return field


def _key(vertices) -> bytes | None:
    """Cache key of a shape: its coordinates as given, float64 (None for what is not an array of numbers)."""
    try:
        return np.ascontiguousarray(vertices, dtype=float).tobytes()
    except (TypeError, ValueError):
        return None
