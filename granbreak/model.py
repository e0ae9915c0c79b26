"""The breakage hook: BreakageModel.check(vertices, contacts) -> Verdict.

The wiring of the method, each stage a plain function on arrays: the shape cache (granbreak.shapes)
→ the BEM stress at the samples (granbreak.bem) → ψ (granbreak.psi) → the merge tree and its
connection points (granbreak.criterion.tree) → the §2.2 decision (granbreak.criterion.select) →
the fragmenting lines and the cut (granbreak.fragments).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from granbreak import bem, fragments
from granbreak.contacts import TOLERANCE, as_contacts, check_tolerance, loaded, prepared
from granbreak.criterion import CRITERIA, averaged, select, tree
from granbreak.frames import centred, rotation_of, to_frame
from granbreak.geometry import Boundary, centroid, equivalent_diameter
from granbreak.items import check_each
from granbreak.plausibility import input_warnings
from granbreak.landscape import check_grid, enough_samples, psi_field, sample_grid
from granbreak.psi import psi
from granbreak.records import Contact, Landscape, Material, Verdict
from granbreak.shapes import CacheInfo, ShapeCache, shape_key

DEFAULT_ELEMENTS = 176   # every grain is checked at 176 elements / grid 32 (synthetic grains within 1.24 %
DEFAULT_GRID = 32        # of 1024/96), and one whose load factor lies in REFINE_BAND again at REFINE:
REFINE = (384, 48)       # of 659 harvested DEM grains, those near breakage (157) off 1024/96 by more
REFINE_BAND = (0.25, 2.5)  # than 2 %: 14 at 176/32 alone, 3 refined (max 11.9 %); verdict flips 6 and 1
                           # (benchmarks/resolution.py; docs/method.md "Resolution")
CONFIRM = (768, 64)        # a refined load factor in CONFIRM_BAND more than AGREE from the coarse one is
AGREE = 0.02               # checked a third time at CONFIRM: on two re-harvested packings, of 331 grains
CONFIRM_BAND = (0.5, 2.0)  # near breakage 38 -> 24 over 2 % of 1024/96 (docs/method.md "Resolution")
CACHE_BYTES = 2 << 30      # a model's shape-cache budget by default
REFINED_CACHE = 0.5        # its refined shapes' budget, as a share of its own
CONFIRMED_CACHE = 0.25     # its confirmed shapes' (an eighth of the refined checks, 3.6x the bytes a shape)


class BreakageModel:
    """Energy-landscape breakage (Sections 2.2–2.3), or an averaged-stress baseline (Eq. 1).

    material: gb.Material; criterion: "landscape", "hydrostatic", "von_mises" or "max_principal";
    elements: boundary elements per particle (default 176); grid: sample spacings across the grain's
    hydraulic diameter 4A/P (default 32) — the load factor there is within 2 % of the converged one
    on packing grains and on contact sets harvested from DEM runs (docs/method.md, "Resolution");
    keep_landscape: attach the samples and ψ to each Verdict;
    screen: skip the chip tests and lines of particles that provably hold (criterion.select.screened);
    their load_factor is then a lower bound of the exact one and `Verdict.screened` is True.
    An infinite eps (an unbreakable grain) gives an unbroken verdict without any work.
    Operators are cached per shape (vertices in the body frame), so a DEM grain reuses its own;
    the cache keeps the most recently used shapes, at most cache_size of them in cache_bytes.
    on_residual: "warn" (ResidualWarning), "raise" (ValueError) or "ignore" when the input loads'
    relative equilibrium residual exceeds bem.RESIDUAL_TOL (0.05); tolerance: how far outside the
    outline a contact point may lie [× d_eq] before it is an error (points inside are projected at any
    depth; granbreak.contacts.prepare), the default of every check; plausibility: warn of inputs that
    pass every check and still mislead (granbreak.plausibility: pulling contacts, the default 1 m
    thickness on a millimetre grain, forces off by orders of magnitude). See docs/integration.md.
    refine: (elements, grid) at which a landscape check whose load factor lies within refine_band
    (the grains near breakage, where the verdict is decided) is made again, and whose verdict it
    returns (`Verdict.refined`); None: never. A resolution finer than refine is kept as it is.
    A sliver (an outline more than 2.5 times as long as a disc's of its area) is refined up to
    `bem.sliver_scale` times the band's top — its coarse load factor is the least converged — and
    meshed there with that many times refine's elements (`bem.scaled_elements`).
    confirm: (elements, grid) at which a refined check whose load factor lies within confirm_band is
    made a third time when that load factor differs from the first one's by more than `agree`
    (relative) — the two resolutions disagree, so neither is converged — and whose verdict it then
    returns (not for a sliver refined with as many elements as confirm's); None: never.
    """

    def __init__(self, material: Material, criterion: str = "landscape", elements: int = DEFAULT_ELEMENTS,
                 grid: int = DEFAULT_GRID, keep_landscape: bool = False, screen: bool = False,
                 cache_bytes: int = CACHE_BYTES, cache_size: int = 100_000, on_residual: str = "warn",
                 tolerance: float = TOLERANCE, plausibility: bool = True,
                 refine: tuple[int, int] | None = REFINE, refine_band: tuple[float, float] = REFINE_BAND,
                 confirm: tuple[int, int] | None = CONFIRM, agree: float = AGREE,
                 confirm_band: tuple[float, float] = CONFIRM_BAND):
        if not isinstance(material, Material):
            raise TypeError("material must be a granbreak.Material.")
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}.")
        if elements is None:
            raise ValueError(f"elements must be a number of boundary elements (the model's default is "
                             f"{DEFAULT_ELEMENTS}).")
        bem.check_residual(0.0, on_residual)
        self.tolerance = check_tolerance(tolerance)
        self.plausibility = bool(plausibility)
        self.material = material
        self.criterion = criterion
        self.elements = bem.check_elements(elements)
        self.grid = check_grid(grid)
        self.on_residual = on_residual
        self.errors: list[tuple[int, Exception]] = []      # (item index, error) of the last check_many
        self.keep_landscape = keep_landscape
        self.screen = screen
        self.shapes = ShapeCache(material.nu, material.plane, self.elements, self.grid, cache_size, cache_bytes)
        self.refine, self.refine_band = _refinement(refine, refine_band, self.elements, self.grid)
        confirmed, self.confirm_band = _refinement(confirm, confirm_band, *(self.refine or (self.elements, self.grid)),
                                                   "confirm")
        self.confirm = None if self.refine is None else confirmed
        self.agree = _agreement(agree)
        self._fine = self._confirm = None
        self._cache_bytes = cache_bytes
        self._fine_kw = dict(criterion=criterion, keep_landscape=keep_landscape, screen=screen,
                             cache_size=cache_size, tolerance=tolerance,
                             on_residual="ignore", plausibility=False, refine=None)  # said once, coarse

    # -- public ---------------------------------------------------------------------------
    def check(self, vertices: ArrayLike, contacts: Iterable[Contact], eps: float | None = None,
              pose: tuple[ArrayLike, float] | None = None, tolerance: float | None = None) -> Verdict:
        """Verdict for a particle (n,2) [m] under contacts (gb.Contact, forces ON the grain [N]).

        eps: the threshold ε [Pa] (None: material.strength(d_eq) — size law and d_min, no Weibull
        scatter; inf: unbreakable). pose: None — vertices, contacts and the verdict share one frame;
        or (position (2,), angle [rad]) — vertices in the grain's body frame (what the shape cache
        keys on), contacts and the returned fragments, lines, connection points and contacts in the
        world frame, x_world = R(angle) x_body + position. Raw contacts are prepared
        (granbreak.contacts.prepare: projected onto the outline, the boundary shared between contacts
        whose load intervals would overlap); tolerance: how far outside the outline a point may lie
        [× d_eq] (None: the model's).
        """
        rot, shift = rotation_of(pose)
        contacts = as_contacts(contacts)
        if rot is not None:                              # world → body: x_b = Rᵀ (x_w − p), f_b = Rᵀ f_w
            contacts = [Contact((np.asarray(c.point) - shift) @ rot, np.asarray(c.force) @ rot, c.width, c.fixed)
                        for c in contacts]
        key = shape_key(vertices)
        shape = self.shapes.get(key)                     # a cached shape was validated when it was built
        if shape is None:
            v, origin = centred(vertices)                # (validates: a clear error for a bad outline)
            boundary, d_eq = Boundary(v), equivalent_diameter(v)
        else:
            v, origin, boundary, d_eq = shape.op.vertices, shape.origin, shape.op.boundary, shape.op.d_eq
        if self.plausibility:
            input_warnings(vertices, contacts, self.material, eps, stacklevel=3)
        if origin is not None:
            contacts = [Contact(np.asarray(c.point) - origin, c.force, c.width, c.fixed) for c in contacts]
        tol = self.tolerance if tolerance is None else check_tolerance(tolerance)
        contacts = prepared(boundary, d_eq, contacts, tol, self.material.contact_width, stacklevel=3)
        verdict = self._verdict(key, v, origin, contacts, d_eq, eps)
        verdict.contacts = contacts
        return to_frame(verdict, origin, rot, shift)

    def close(self) -> None:
        """Nothing to release (the BreakageHook protocol; a CheckPool closes its workers)."""

    @property
    def cache_info(self) -> CacheInfo:
        """How full the per-shape cache is: shapes held, bytes they hold now, bytes budgeted for
        them (their most), and the limits cache_size and cache_bytes."""
        return self.shapes.info

    def check_many(self, items: Sequence[tuple], on_error: str = "raise",
                   tolerance: float | None = None) -> list[Verdict | None]:
        """Verdicts for a list of (vertices, contacts[, eps[, pose]]) — the checks of one DEM step.

        on_error="raise": the first failing item's error, its message starting "item k:";
        "skip": a failing item gives None, its (index, error) is kept in `self.errors` and logged
        (logger "granbreak"), the others get their verdicts. tolerance: as in check, for every item.
        """
        self.errors = []
        tol = self.tolerance if tolerance is None else check_tolerance(tolerance)
        check = lambda v, c, eps=None, pose=None: self.check(v, c, eps, pose, tol)
        with bem.one_blas_thread():
            out, self.errors = check_each(check, items, on_error)
        return out

    # -- the method -----------------------------------------------------------------------
    def _verdict(self, key, v, origin, contacts, d_eq, eps) -> Verdict:
        eps = self.material.threshold(eps, d_eq)
        if eps == np.inf:
            return Verdict(False, np.inf, reason="unbreakable")
        active = loaded(contacts, stacklevel=3)
        if active is None:
            return Verdict(False, np.inf, reason="too_few_contacts")
        # ψ is homogeneous of degree one in the loads: checked at forces of order one (a power of
        # two, so every product scales exactly) and scaled back, any force from 1e-300 to 1e300 N is
        # checked alike (1e-200 N stopped on an empty array, 1e200 N overflowed ψ²)
        scale = _load_scale(active)
        active = [Contact(c.point, (c.force[0] / scale, c.force[1] / scale), c.width, c.fixed) for c in active]
        verdict = self._scaled_verdict(key, v, origin, active, eps / scale)
        verdict.join_levels = verdict.join_levels * scale
        if verdict.landscape is not None:
            verdict.landscape = Landscape(verdict.landscape.points, verdict.landscape.psi * scale, eps,
                                          verdict.landscape.spacing)
        return verdict

    def _scaled_verdict(self, key, v, origin, active, eps) -> Verdict:
        """The verdict of active contacts under forces of order one and eps in their scale."""
        if self.criterion != "landscape":
            return averaged.averaged_verdict(v, active, eps, self.criterion, self.material, self.elements,
                                             fragments.cut)
        with bem.one_blas_thread():
            verdict = self._landscape(key, v, origin, active, eps)
            if self.refine is not None and self._near_breakage(verdict.load_factor, key, v):
                coarse = verdict.load_factor
                self._fine = self._fine or self._finer(self.refine, REFINED_CACHE)
                verdict = self._fine._landscape(key, v, origin, active, eps)
                lo, hi = self.confirm_band
                if self.confirm is not None and lo <= verdict.load_factor <= hi and not abs(
                        verdict.load_factor / coarse - 1.0) <= self.agree and verdict.resolution[0] < self.confirm[0]:
                    self._confirm = self._confirm or self._finer(self.confirm, CONFIRMED_CACHE)
                    verdict = self._confirm._landscape(key, v, origin, active, eps)
                verdict.refined = True
            return verdict

    def _near_breakage(self, load_factor: float, key, v) -> bool:
        """The coarse load factor lies in refine_band — for a sliver, whose coarse load factor is the
        least converged (up to 7 times the refined one on harvested DEM slivers), in the band with its
        top widened by `bem.sliver_scale` (the cached shape's)."""
        lo, hi = self.refine_band
        if load_factor < lo:
            return False
        if load_factor <= hi:
            return True
        shape = self.shapes.get(key)
        return load_factor <= hi * (bem.sliver_scale(v) if shape is None else shape.sliver_scale)

    def _finer(self, resolution, cache_share: float) -> BreakageModel:
        """The model at a finer resolution that checks this one's grains again (refine, confirm), a
        sliver meshed with elements in proportion to its outline (`bem.scaled_elements`)."""
        fine = BreakageModel(self.material, elements=resolution[0], grid=resolution[1],
                             cache_bytes=int(self._cache_bytes * cache_share), **self._fine_kw)
        fine.shapes.slivers = True
        fine.shapes.maps = False        # its checks are cold on DEM contacts: S u without the map
        return fine

    def _stress(self, key, v, origin, contacts):
        """BEM analysis, sample grid and stress (M,3) at the samples of a loaded particle: on the cached
        shape, or — for fixed supports (a mixed problem) and for contacts narrower than the cached
        mesh's element where they sit (bem.narrow) — on a mesh fitted to the contacts."""
        m = self.material
        if any(c.fixed for c in contacts):
            grid = enough_samples(sample_grid(v, self.grid), self.grid)
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, self.shapes.elements_of(v, len(grid.points)),
                             contact_width=m.contact_width)
            return a, grid, a.stress(grid.points)
        shape = self.shapes.shape(key, v, origin)   # cached shape: one product with its traction map
        enough_samples(shape.grid, self.grid)
        a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, operator=shape.op, contact_width=m.contact_width)
        if bem.narrow(shape.op.mesh, a.intervals):
            a = bem.Analysis(v, contacts, m.nu, m.plane, m.thickness, shape.op.elements,
                             contact_width=m.contact_width)
            return a, shape.grid, a.stress(np.ascontiguousarray(shape.grid.points), checked=True)
        return a, shape.grid, shape.stress(a)

    def _landscape(self, key, v, origin, contacts, eps) -> Verdict:
        m = self.material
        a, grid, stress = self._stress(key, v, origin, contacts)          # Eq. 4–6
        bem.check_residual(a.residual, self.on_residual, where="check: ", stacklevel=5)
        values = psi(stress, m.nu, m.plane)                                 # Eq. 3
        if not np.all(np.isfinite(values)):
            raise FloatingPointError("the energy landscape is not finite; check the contact forces.")
        forces = np.linalg.norm(a.forces, axis=1)
        acting = forces > 1e-9 * forces.max()
        intervals, forces = a.intervals[acting], forces[acting]
        pts, h = grid.points, grid.h
        depth = 0.5 * m.contact_width * a.op.d_eq            # the contact zone: a regularisation length
        arcs = tree.arc_segments(a.op.boundary, intervals)
        mask = tree.contact_zones(pts, h, arcs, depth)                                     # Eq. 2
        joins, edges = tree.joins(pts, values, grid.indptr, grid.indices, mask, h, psi_field(a, v, m.nu, m.plane))
        crush = select.crush_level(values, m.min_fragment)                                # Eq. 2, 7
        if self.screen and not self.keep_landscape:
            verdict = select.screened(joins, eps, a.residual, crush)
            if verdict is not None:
                verdict.resolution = (a.op.elements, self.grid)
                return verdict
        reach = np.maximum(depth, tree.SEED_SPACINGS * h) * np.ones(len(intervals))
        cutter = fragments.Cutter(v, grid, values, tree.forest(edges, len(pts)), mask, intervals, reach,
                                  m.min_fragment, *a.op.outline_of(v), forces=forces)
        verdict = select.decide(joins, eps, m.lam, cutter, a.residual, trace_all=self.keep_landscape,
                                crush=(crush, lambda: averaged.principal_split(v, averaged.averaged_stress(
                                    v, a.op.boundary.point(a.intervals.mean(axis=1)), a.forces, m.thickness)),
                                       centroid(v)))
        if verdict.broken:
            fragments.cut(verdict, v, verdict.lines, m.min_fragment)        # §2.3
        if self.keep_landscape:
            verdict.landscape = Landscape(pts, values, eps, h)
        verdict.resolution = (a.op.elements, self.grid)
        return verdict


def _load_scale(contacts) -> float:
    """The power of two nearest the largest force of contacts (1 when none carries one)."""
    largest = max(float(np.hypot(*c.force)) for c in contacts)
    return 1.0 if largest == 0.0 else float(2.0 ** np.round(np.log2(largest)))


def _refinement(refine, band, elements: int, grid: int, name: str = "refine"):
    """(refine resolution or None, band) of BreakageModel: the resolution at least the model's own
    (None when that is already as fine), the band 0 <= low <= high. (Its confirm, at least the
    refine resolution, likewise.)"""
    try:
        lo, hi = map(float, band)
    except (TypeError, ValueError):
        raise TypeError(f"{name}_band must be (low, high) load factors, got {band!r}.") from None
    if not 0.0 <= lo <= hi:
        raise ValueError(f"{name}_band must be 0 <= low <= high, got {band!r}.")
    if refine is None:
        return None, (lo, hi)
    try:
        e, g = refine
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be (elements, grid) or None, got {refine!r}.") from None
    return refined_resolution(elements, grid, (bem.check_elements(e), check_grid(g))), (lo, hi)


def _agreement(agree) -> float:
    """BreakageModel's agree: a relative difference, at least 0."""
    try:
        agree = float(agree)
    except (TypeError, ValueError):
        raise TypeError(f"agree must be a relative difference of load factors, got {agree!r}.") from None
    if not agree >= 0.0:
        raise ValueError(f"agree must be at least 0, got {agree!r}.")
    return agree


def refined_resolution(elements: int, grid: int, refine: tuple[int, int] = REFINE) -> tuple[int, int] | None:
    """The resolution a model at (elements, grid) checks grains near breakage at: refine, each at
    least the model's own; None when that is the model's own (nothing finer to refine to)."""
    fine = max(refine[0], elements), max(refine[1], grid)
    return None if fine == (elements, grid) else fine
