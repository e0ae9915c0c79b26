"""The breakage hook: BreakageModel.check(vertices, contacts) -> Verdict."""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from . import bem, criterion, fragments, landscape
from .geometry import Boundary, area, as_polygon, centroid, equivalent_diameter, flush, points_inside
from .landscape import psi, sample_grid
from .records import BRAZILIAN_CENTRE, Contact, Material, Verdict

CRITERIA = ("landscape",) + criterion.AVERAGED
SCREEN_MARGIN = 0.05    # refining a saddle moves its level far less than this
DEFAULT_ELEMENTS = 128  # resolution at which the load factor is within 2 % of the converged one
DEFAULT_GRID = 24       # (benchmarks/resolution.py; docs/method.md has the table)


class _Shape:
    """What depends only on a particle's shape: BEM operator, samples and their graph, and — from
    its first check on — the map S (3M, 2N) from nodal displacements to stress at the samples.

    A check integrates its contact loads over their exact parts of the elements (the mesh ignores
    where the contacts are): σ = ∫D t − S u, the direct term by `kernels.load_stress` over the few
    loaded pieces, u from one solve with the cached LU.
    """

    def __init__(self, vertices, nu, plane, elements, grid):
        self.op = bem.Operator(vertices, nu, plane, elements, eager_G=False)
        self.grid = sample_grid(self.op.vertices, grid)
        self._S = None

    def stress(self, analysis) -> np.ndarray:
        """(M,3) stress at the samples."""
        if self._S is None:
            self._S = self.op.interior_maps(self.grid.points, direct=False)[1]
        return analysis.direct(self.grid.points) - (self._S @ analysis.u.reshape(-1)).reshape(-1, 3)

    @property
    def nbytes(self) -> int:
        """Most memory the shape will hold [bytes] (S after its first check), what the cache budgets
        for it."""
        return 8 * 3 * len(self.grid.points) * 2 * self.op.mesh.n + self.op.H.nbytes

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
    """

    def __init__(self, material: Material, criterion: str = "landscape", elements: int = DEFAULT_ELEMENTS,
                 grid: int = DEFAULT_GRID, keep_landscape: bool = False, screen: bool = False, cache_bytes: int = 2 << 30,
                 cache_size: int = 100_000):
        if not isinstance(material, Material):
            raise TypeError("material must be a granbreak.Material.")
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}.")
        if int(grid) < 8:
            raise ValueError(f"grid must be at least 8 sample spacings across a particle, got {grid}.")
        self.material = material
        self.criterion = criterion
        self.elements = int(elements)
        self.grid = int(grid)
        self.keep_landscape = keep_landscape
        self.screen = screen
        self.cache_bytes = int(cache_bytes)
        self.cache_size = int(cache_size)
        self._shapes: OrderedDict[bytes, _Shape] = OrderedDict()     # least recently used first
        self._cached_bytes = 0

    # -- public ---------------------------------------------------------------------------
    def check(self, vertices, contacts, eps: float | None = None) -> Verdict:
        """Verdict for a particle (n,2) under contacts; eps overrides the threshold ε(d)."""
        shape = self._shapes.get(_key(vertices))         # a cached shape was validated when it was built
        v = as_polygon(vertices) if shape is None else shape.op.vertices
        contacts = [c if isinstance(c, Contact) else Contact(*c) for c in contacts]
        d_eq = equivalent_diameter(v) if shape is None else shape.op.d_eq
        eps = self.material.eps_at(d_eq) if eps is None else float(eps)
        if not eps > 0:
            raise ValueError(f"eps must be a positive stress (inf: unbreakable), got {eps!r}.")
        if eps == np.inf:
            return Verdict(False, np.inf)
        active = [c for c in contacts if c.fixed or c.force != (0.0, 0.0)]       # (forces are float pairs)
        if not any(not c.fixed for c in active):
            return Verdict(False, np.inf)
        if self.criterion != "landscape":
            return self._averaged(v, active, eps)
        with bem.one_blas_thread():
            return self._landscape(vertices, v, active, eps)

    def check_many(self, items) -> list[Verdict]:
        """Verdicts for a list of (vertices, contacts, eps) — the checks of one DEM step."""
        with bem.one_blas_thread():
            return [self.check(*item) for item in items]

    # -- landscape ------------------------------------------------------------------------
    def _shape(self, vertices) -> _Shape:
        """The cached shape of the vertices as the caller gives them (a DEM grain: its body frame)."""
        key = _key(vertices)
        s = self._shapes.get(key)
        if s is None:
            m = self.material
            s = self._shapes[key] = _Shape(vertices, m.nu, m.plane, self.elements, self.grid)
            self._cached_bytes += s.nbytes
            while len(self._shapes) > 1 and (len(self._shapes) > self.cache_size or
                                             self._cached_bytes > self.cache_bytes):
                self._cached_bytes -= self._shapes.popitem(last=False)[1].nbytes
        self._shapes.move_to_end(key)
        return s

    def _solve(self, vertices, v, contacts):
        """BEM analysis, sample grid and ψ at the samples of one loaded particle (vertices as given,
        v validated)."""
        m = self.material
        if any(c.fixed for c in contacts):      # mixed problem: mesh fitted to the supports
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, self.elements)
            grid = sample_grid(a.op.vertices, self.grid)
            stress = a.stress(grid.points)
        else:                                   # cached shape: one product with its traction map
            shape = self._shape(vertices)
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, operator=shape.op)
            grid = shape.grid
            stress = shape.stress(a)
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
        radius = 0.5 * np.array([c.width or a.op.default_width() for c in contacts])[loaded]
        pts, h = grid.points, grid.h
        mask = criterion.seed_masks(pts, h, cpts, radius)
        field = _landscape_at(a, v, m)
        joins, edges = criterion.joins(pts, values, grid.indptr, grid.indices, mask, h, field)
        top = max((j.level for j in joins), default=0.0)    # bounds ψ* from above
        if self.screen and not self.keep_landscape and eps > (1 + SCREEN_MARGIN) * top:
            return Verdict(broken=False, load_factor=eps / top if top > 0 else np.inf, residual=a.residual,
                           screened=True)
        tree = criterion.forest(edges, len(pts))
        cut = _Cutter(v, grid, values, tree, mask, cpts, radius, m.min_fragment)
        chosen, lines = [], []
        for j in joins:                          # decreasing level
            if chosen and j.level < m.lam * chosen[0].level:
                break
            line = cut(j, trace=self.keep_landscape or eps <= (chosen[0] if chosen else j).level)
            if line is not None:                 # None: a chip at a contact, not breakage
                chosen.append(j)
                lines.append(line)
        verdict = Verdict(broken=False, load_factor=np.inf, residual=a.residual)
        if chosen and chosen[0].level > 0:
            verdict.load_factor = eps / chosen[0].level
            verdict.broken = bool(verdict.load_factor <= 1.0)
            verdict.connection_points = np.array([j.point for j in chosen])
            verdict.join_levels = np.array([j.level for j in chosen])
            verdict.lines = lines
            if verdict.broken:
                verdict.fragments = fragments.split(v, lines, min_area=1e-3 * area(v))
        if self.keep_landscape:
            verdict.landscape = {"points": pts, "psi": values, "eps": eps, "spacing": h}
        return verdict

    # -- averaged-stress baselines ---------------------------------------------------------
    def _averaged(self, v, contacts, eps) -> Verdict:
        m = self.material
        if any(c.fixed for c in contacts):
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, self.elements)
            forces, residual = a.forces, a.residual
        else:
            forces = np.array([c.force for c in contacts])
            residual = 0.0
        cpts = np.array([c.point for c in contacts])
        sbar = criterion.averaged_stress(v, cpts, forces, m.thickness)
        value = criterion.averaged_measure(sbar, self.criterion)
        threshold = eps * averaged_calibration(self.criterion, m.nu, m.plane)
        lf = threshold / value if value > 0 else np.inf
        verdict = Verdict(broken=bool(lf <= 1.0), load_factor=float(lf), residual=residual)
        if verdict.broken:              # split through the centroid along the most compressive direction
            w, V = np.linalg.eigh(np.array([[sbar[0], sbar[2]], [sbar[2], sbar[1]]]))
            u = V[:, 0]
            c = centroid(v)
            L = 2.0 * np.ptp(v, axis=0).max()
            line = np.array([c - L * u, c + L * u])
            verdict.lines = [line]
            verdict.fragments = fragments.split(v, [line], min_area=1e-3 * area(v))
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

    def __init__(self, v, grid, values, tree, mask, cpts, radius, min_fragment):
        self.v, self.grid, self.values, self.tree, self.mask = v, grid, values, tree, mask
        self.cpts, self.radius = cpts, radius
        self.min_piece = max(min_fragment, 1e-6)
        self.reach = 0.05 * equivalent_diameter(v)      # lines are extended this far past the boundary
        self._slopes = None
        bd = Boundary(v)
        e_in, e_out = v - np.roll(v, 1, axis=0), np.roll(v, -1, axis=0) - v
        turn = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
        self._convex = bd if np.all(turn >= -1e-12 * np.abs(turn).max()) else None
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
        # cuts a sliver (it left the ridge): keep the tree path
        traced = self._cut(fragments.simplify(self._trace(join, ends), 0.5 * self.grid.h))
        return rough if traced is None else traced

    def chips(self, join, a: int, b: int) -> bool:
        """Whether the cut of a join between contacts a and b only chips a piece below min_fragment."""
        if self._convex is not None:             # the chord stays inside: the arc it closes
            return self._convex.chord_share(self._s[a], self._s[b]) < self.min_piece
        chord = fragments.extend(np.vstack([self.cpts[a], self.cpts[b]]), self.reach)
        return fragments.smallest_piece(self.v, chord) < self.min_piece

    def _cut(self, line):
        """The line extended past the boundary, or None if its cut only chips a sliver."""
        line = fragments.extend(line, self.reach)
        return line if fragments.smallest_piece(self.v, line) >= self.min_piece else None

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


def _landscape_at(analysis, v, material):
    """ψ at points (k,2) of a solved particle, NaN at those not strictly inside it (predict: 0 at
    those inside, without evaluating ψ)."""
    def field(x, predict=False):
        x = np.ascontiguousarray(x, dtype=float).reshape(-1, 2)
        out = np.full(len(x), np.nan)
        inside = points_inside(v, x) & np.all(np.isfinite(x), axis=1)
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


def averaged_calibration(name: str, nu: float, plane: str) -> float:
    """Threshold of an averaged-stress criterion per unit ε, calibrated on the diametric test.

    At the Brazilian critical force the centre has ψ = ε (Michell: σ = F/(πRt)·(1, −3)); the
    averaged stress of the same test is σ̄_yy = −2F/(πRt). Both scale alike, so the ratio is exact.
    """
    sbar = np.array([0.0, -2.0, 0.0])
    return criterion.averaged_measure(sbar, name) / float(psi(np.array([BRAZILIAN_CENTRE]), nu, plane)[0])
