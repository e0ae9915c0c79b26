"""The per-shape cache of a BreakageModel: what depends only on a grain's outline.

A DEM grain is checked many times under new loads but keeps its shape (in its body frame), so its
BEM operator (LU of H), its sample grid and the map S from nodal displacements to the stress at
the samples are built once (a cold check) and reused (a warm one: a solve and two products). The
shapes of a model's refined checks keep no S: on DEM contacts those checks are nearly all cold (their
maps, 15-500 MB a shape, cycled through the cache before a grain came back), and S u without the map
costs a fraction of building it (`kernels.double_layer_apply`).
"""
from __future__ import annotations

import warnings
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from granbreak import bem
from granbreak.bem import kernels
from granbreak.geometry import area
from granbreak.landscape import sample_grid
from granbreak.records import ShapeCacheWarning

SAME_GRAIN = 20         # new shapes with one area and perimeter before the cache warns of world-frame input


@dataclass(frozen=True)
class CacheInfo:
    """The shape cache of a BreakageModel: shapes held, held_bytes (now), budget_bytes (the most
    they will hold, what the limit counts), max_shapes and max_bytes (its limits)."""

    shapes: int
    held_bytes: int
    budget_bytes: int
    max_shapes: int
    max_bytes: int


class Shape:
    """What depends only on a particle's shape: BEM operator, samples and their graph, and — from
    its first check on, unless `keep_map` is False — the map S (3M, 2N, float32) from nodal
    displacements to stress at the samples.

    A check integrates its contact loads over their exact parts of the elements (the mesh ignores
    where the contacts are): σ = ∫D t − S u, the direct term by `kernels.load_stress` over the few
    loaded pieces, u from one solve with the cached LU.
    """

    def __init__(self, vertices, nu, plane, elements, grid, origin=None, keep_map: bool = True):
        """vertices: validated and shifted by origin (`frames.centred`); grid: its samples (`sample_grid`);
        keep_map: keep S for the next checks (False: each check computes S u without it)."""
        self.origin = origin
        self.grid = grid
        self.op = bem.Operator(vertices, nu, plane, elements, eager_G=False, validated=True)
        self.keep_map = keep_map
        self._S = None

    def stress(self, analysis) -> np.ndarray:
        """(M,3) stress at the samples."""
        if not self.keep_map:      # (the samples lie h/10 inside or more, as below)
            return analysis.direct(self.grid.points) - kernels.double_layer_apply(
                self.grid.points, self.op.mesh.nodes, self.op.nu, analysis.u)
        if self._S is None:
            # the samples lie at least h/10 inside (`sample_grid`), far beyond bem.NEAR_BOUNDARY:
            # Operator.check_points would return them as they are (0.3-1 ms a shape for nothing).
            # The map is kept in float32 (kernels.matvec32: half the memory and the time of its
            # product; the stress at the samples to 5e-8 of its largest value)
            pts = np.ascontiguousarray(self.grid.points, dtype=float)
            self._S = kernels.double_layer(pts, self.op.mesh.nodes, self.op.nu, np.float32)
        return analysis.direct(self.grid.points) - kernels.matvec32(self._S, analysis.u.reshape(-1)).reshape(-1, 3)

    @cached_property
    def sliver_scale(self) -> float:
        """`bem.sliver_scale` of the shape: how much finer a sliver's refined check meshes it."""
        return bem.sliver_scale(self.op.vertices)

    @property
    def nbytes(self) -> int:
        """Most memory the shape will hold [bytes] (S after its first check, if it keeps it; H and the
        LU of its bordered system), what the cache budgets for it."""
        n = self.op.mesh.n
        maps = 4 * 3 * len(self.grid.points) * 2 * n if self.keep_map else 0
        return maps + self.op.H.nbytes + bem.operator.Bordered.expected_nbytes(2 * n + 3)

    @property
    def held_bytes(self) -> int:
        """Memory the shape holds now [bytes]."""
        arrays = [self.op.H, self.op.__dict__.get("G"), self._S]
        bordered = self.op.__dict__.get("bordered")
        return sum(a.nbytes for a in arrays if a is not None) + (0 if bordered is None else bordered.nbytes)


class ShapeCache:
    """Shapes by key (`shape_key` of the vertices as the caller gives them), least recently used
    dropped first: at most `size` shapes in `max_bytes` (what they will hold once warm)."""

    def __init__(self, nu: float, plane: str, elements: int, grid: int, size: int, max_bytes: int,
                 slivers: bool = False, maps: bool = True):
        """slivers: mesh a sliver with more elements than `elements` (`bem.scaled_elements`); maps: the
        shapes keep their S maps (`Shape`'s keep_map)."""
        self.nu, self.plane, self.elements, self.grid, self.slivers = nu, plane, elements, grid, slivers
        self.maps = maps
        self.size, self.max_bytes = int(size), int(max_bytes)
        self.shapes: OrderedDict[bytes, Shape] = OrderedDict()     # least recently used first
        self.budget = 0                          # bytes the held shapes will hold (their nbytes)
        self._signatures: dict = {}

    def get(self, key) -> Shape | None:
        """The cached shape of a key, or None (does not count as a use)."""
        return self.shapes.get(key)

    def shape(self, key, v, origin) -> Shape:
        """The shape of `key`, built from validated vertices v (shifted by origin) when it is new."""
        s = self.shapes.get(key)
        if s is None:
            grid = sample_grid(v, self.grid)
            s = Shape(v, self.nu, self.plane, self.elements_of(v, len(grid.points)), grid, origin, self.maps)
            self.shapes[key] = s
            self.budget += s.nbytes
            self._count(s)
            while len(self.shapes) > 1 and (len(self.shapes) > self.size or self.budget > self.max_bytes):
                self.budget -= self.shapes.popitem(last=False)[1].nbytes
        self.shapes.move_to_end(key)
        return s

    def elements_of(self, v, samples: int) -> int:
        """The element count of a mesh of v sampled at `samples` points — the cached shape's, and a mesh
        fitted to its contacts alike: `elements`, or with slivers a sliver's more within the cache's
        budget (`bem.scaled_elements`)."""
        return bem.scaled_elements(v, self.elements, samples, self.max_bytes) if self.slivers else self.elements

    @property
    def info(self) -> CacheInfo:
        return CacheInfo(len(self.shapes), sum(s.held_bytes for s in self.shapes.values()),
                         self.budget, self.size, self.max_bytes)

    def _count(self, s: Shape):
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


def shape_key(vertices) -> bytes | None:
    """Cache key of a shape: its coordinates as given, float64 (None for what is not an array of numbers)."""
    try:
        return np.ascontiguousarray(vertices, dtype=float).tobytes()
    except (TypeError, ValueError):
        return None
