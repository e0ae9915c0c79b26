"""2D elastostatic BEM for the sub-particle stress (Eq. 4–6).

Linear elements with collocation at the nodes; displacements continuous, tractions given per
element end (so they may jump at corners and contact edges). Pure-traction problems are solved
with a bordered system that removes the three rigid-body modes; loads are first projected onto
the equilibrated set. Fixed contacts are zero-displacement segments (mixed problem).
Stress is independent of the shear modulus, so μ = 1 throughout.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike
import scipy.linalg as sla
import shapely
from numba import njit
from threadpoolctl import ThreadpoolController

import warnings

from granbreak.bem import kernels
from granbreak.bem.mesh import Mesh, mesh_boundary
from granbreak.geometry import Boundary, area, as_polygon, equivalent_diameter, points_inside
from granbreak.psi import check_nu, check_plane
from granbreak.records import DEFAULT_CONTACT_WIDTH, MIN_WIDTH, Contact, ResidualWarning

DEFAULT_ELEMENTS = 128
MIN_ELEMENTS = 16              # diametric disc: load factor 15 % off at 16 elements, 28 % at 12, 1e14 at 3
CONTACT_TOL = 0.05             # contact points may lie this fraction of d_eq off the boundary
NEAR_BOUNDARY = 1e-7           # stress points closer than this × d_eq to the outline are evaluated there
RESIDUAL_TOL = 0.05            # above this relative load residual the loads are reported as unbalanced
ON_RESIDUAL = ("warn", "raise", "ignore")
_BLAS = None
_BLAS_DEPTH = 0


class one_blas_thread:
    """Context keeping BLAS to one thread: on small machines its threads fight numba's and each
    other (measured: a 556-element LU 26 ms with one thread, 232 ms with default threading).
    Nested uses cost nothing."""

    def __enter__(self):
        global _BLAS, _BLAS_DEPTH
        if _BLAS_DEPTH == 0:
            if _BLAS is None:
                _BLAS = ThreadpoolController()
            self._limit = _BLAS.limit(limits=1, user_api="blas")
        _BLAS_DEPTH += 1
        return self

    def __exit__(self, *exc):
        global _BLAS_DEPTH
        _BLAS_DEPTH -= 1
        if _BLAS_DEPTH == 0:
            self._limit.restore_original_limits()
        return False


def kernel_nu(nu: float, plane: str) -> float:
    """ν of the plane-strain kernels: ν itself, or ν/(1+ν) in plane stress."""
    nu, plane = check_nu(nu), check_plane(plane)
    return nu if plane == "strain" else nu / (1.0 + nu)


class Operator:
    """Everything of one particle shape: its boundary mesh and the collocation matrices.

    Built once per shape (a DEM grain keeps its shape) and reused for every load on it.
    `intervals` are arc-length intervals (a, b) that get mesh nodes at their ends (contacts).
    """

    G: np.ndarray

    def __init__(self, vertices, nu: float = 0.25, plane: str = "stress", elements: int | None = None,
                 intervals=(), eager_G: bool = True, validated: bool = False):
        # validated: the vertices are as_polygon's output already (its checks cost 0.4 ms a shape)
        self.vertices = np.asarray(vertices, dtype=float) if validated else as_polygon(vertices)
        self.boundary = Boundary(self.vertices)
        self.nu = kernel_nu(nu, plane)
        self.elements = check_elements(elements)
        self.mesh: Mesh = mesh_boundary(self.boundary, self.elements, intervals)
        self.H, G = kernels.assemble(self.mesh.nodes, self.nu, eager_G)
        if eager_G:
            self.__dict__["G"] = G
        c = self.centre = self.vertices.mean(axis=0)      # the moments' origin (mean of the vertices)
        ell = self.boundary.perimeter / (2 * np.pi)
        n = self.mesh.n
        R = np.zeros((2 * n, 3))
        R[0::2, 0] = 1.0
        R[1::2, 1] = 1.0
        R[0::2, 2] = -(self.mesh.nodes[:, 1] - c[1]) / ell
        R[1::2, 2] = (self.mesh.nodes[:, 0] - c[0]) / ell
        self.rigid = R

    @cached_property
    def G(self) -> np.ndarray:
        """(2N,4N) ∫U over the element ends at the nodes; built on first use if not at construction
        (`eager_G=False`: a cached shape, whose loads bring their own, needs it only for fixed
        contacts)."""
        return kernels.assemble(self.mesh.nodes, self.nu)[1]

    @cached_property
    def bordered(self) -> Bordered:
        """The bordered system [H R; Rᵀ 0] of the pure-traction problem, factored once."""
        return Bordered(self.H, self.rigid)

    def displacement(self, traction: np.ndarray, fixed: np.ndarray | None = None):
        """Nodal displacements (N,2) [per unit μ] and the full element-end tractions (N,2,2).

        traction: (N,2,2) prescribed element-end tractions [Pa]; fixed: boolean (N,) of elements with
        zero displacement (their tractions are unknowns). Without fixed elements the rigid-body
        modes are removed (the loads should be equilibrated).
        """
        n = self.mesh.n
        t = np.asarray(traction, dtype=float).reshape(n, 2, 2)
        if fixed is None or not np.any(fixed):
            tt = t.reshape(-1)
            loaded = np.flatnonzero(tt)                     # only the loaded elements' columns
            b = np.zeros(2 * n + 3)
            b[:2 * n] = self.G[:, loaded] @ tt[loaded]
            u = self.bordered.solve(b)[: 2 * n]
            return u.reshape(n, 2), t
        return self._mixed(t, np.asarray(fixed, dtype=bool))

    def _mixed(self, t, fixed):
        n = self.mesh.n
        t = t.copy()
        t[fixed] = 0.0
        fixed_node = np.zeros(n, dtype=bool)
        fixed_node[fixed] = True
        fixed_node[np.roll(fixed, 1)] = True       # end node of each fixed element
        A = self.H.copy()
        Gr = self.G.reshape(2 * n, n, 2, 2)
        for j in np.flatnonzero(fixed_node):
            col = np.zeros((2 * n, 2))
            for e, a in ((j, 0), ((j - 1) % n, 1)):
                if fixed[e]:
                    col += Gr[:, e, a, :]
            A[:, 2 * j: 2 * j + 2] = -col
        b = self.G @ t.reshape(-1)
        with one_blas_thread():
            x = np.linalg.solve(A, b).reshape(n, 2)
        u = np.where(fixed_node[:, None], 0.0, x)
        for j in np.flatnonzero(fixed_node):
            if fixed[j]:
                t[j, 0] = x[j]
            if fixed[(j - 1) % n]:
                t[(j - 1) % n, 1] = x[j]
        return u, t

    def interior_maps(self, points: np.ndarray, per_element: bool = False, direct: bool = True):
        """D (3M,4N) and S (3M,2N): σ at the points = D t − S u (D (3M,2N) on one constant
        traction per element if per_element, none unless direct)."""
        return kernels.interior(self.check_points(points), self.mesh.nodes, self.nu, per_element, direct)

    def check_points(self, points) -> np.ndarray:
        """Points (M,2) strictly inside; those within NEAR_BOUNDARY × d_eq of the outline are moved
        inward to that distance: the Somigliana integrals lose all digits closer than that (on a
        square under uniform tension: 0.5 % error at 5e-9 d, 1.6e4 instead of 1 at 5e-12 d), and the
        stress there equals the boundary stress to O(NEAR_BOUNDARY)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
        if not np.all(np.isfinite(pts)):
            raise ValueError("interior points contain NaN or infinite coordinates.")
        inside = points_inside(self.boundary, pts)
        if not np.all(inside):
            bad = pts[~inside][0]
            raise ValueError(f"{np.count_nonzero(~inside)} points are not strictly inside the particle "
                             f"(first: {bad.tolist()}); the stress is evaluated in the interior only.")
        return self.clear_of_outline(pts)

    def clear_of_outline(self, pts: np.ndarray) -> np.ndarray:
        """Points (M,2) inside, those within NEAR_BOUNDARY × d_eq of the outline moved inward to that
        distance (the rest as they are; see check_points)."""
        delta = NEAR_BOUNDARY * self.d_eq
        # only the points an edge passes within delta of are projected (a dense projection of 1000
        # points onto a 4096-vertex outline took 0.23 s, more than the whole solve)
        cand = np.unique(self._edges.query(shapely.points(pts), predicate="dwithin", distance=delta)[0])
        if len(cand):
            s, dist = self.boundary.project_many(pts[cand])
            near = dist < delta
            cand, s, dist = cand[near], s[near], dist[near]
        if len(cand):
            q = self.boundary.point(s)
            step = (pts[cand] - q) * (delta / np.maximum(dist, 1e-300))[:, None]
            on = dist < 1e-6 * delta      # on the outline to round-off: inward along the edge's normal
            if np.any(on):
                v, i = self.boundary.vertices, self.boundary.edge(s[on])
                t = v[(i + 1) % len(v)] - v[i]
                step[on] = delta * np.column_stack([-t[:, 1], t[:, 0]]) / np.hypot(t[:, 0], t[:, 1])[:, None]
            pts = pts.copy()
            pts[cand] = q + step
        return pts

    @cached_property
    def _edges(self):
        """STRtree of the outline's edges (for the near-boundary points)."""
        v = self.vertices
        return shapely.STRtree(shapely.linestrings(np.stack([v, np.roll(v, -1, axis=0)], axis=1)))

    def stress(self, points, traction, fixed=None) -> np.ndarray:
        """(M,3) [sxx, syy, sxy] at interior points for element-end tractions (N,2,2)."""
        u, t = self.displacement(traction, fixed)
        D, S = self.interior_maps(points)
        return (D @ t.reshape(-1) - S @ u.reshape(-1)).reshape(-1, 3)

    def traction_map(self, points) -> np.ndarray:
        """Matrix (3M, 4N) from element-end tractions to stress at the points (pure traction).

        Built once per shape and sample set; a check is then one product over loaded columns.
        """
        D, S = self.interior_maps(points)
        n2 = 2 * self.mesh.n
        rhs = np.vstack([self.G, np.zeros((3, self.G.shape[1]))])
        with one_blas_thread():
            X = self.bordered.solve(rhs)[:n2]
            return D - S @ X

    def element_traction_map(self, D_element: np.ndarray, S: np.ndarray) -> np.ndarray:
        """Matrix (3M, 2N) from one constant traction per element to stress at the points of the
        interior maps `interior_maps(points, per_element=True)`: `traction_map` for such loads."""
        rhs = np.vstack([per_element(self.G), np.zeros((3, 2 * self.mesh.n))])
        with one_blas_thread():
            X = self.bordered.solve(rhs)[:2 * self.mesh.n]
            return D_element - S @ X

    def default_width(self, fraction: float = DEFAULT_CONTACT_WIDTH) -> float:
        """Width of a contact without one [m]: `fraction` of the shape's d_eq (Material.contact_width)."""
        return fraction * self.d_eq

    @cached_property
    def d_eq(self) -> float:
        """Area-equivalent diameter of the shape [m]."""
        return equivalent_diameter(self.vertices)

    def outline_of(self, v: np.ndarray):
        """(Boundary, d_eq) when the operator's vertices are v, else (None, None): a caller's
        outline reuses what the operator already built."""
        if self.vertices is v or (self.vertices.shape == v.shape and np.array_equal(self.vertices, v)):
            return self.boundary, self.d_eq
        return None, None


_GETRS = sla.get_lapack_funcs("getrs", (np.zeros((1, 1), order="F"),))
_SGETRS = sla.get_lapack_funcs("getrs", (np.zeros((1, 1), dtype=np.float32, order="F"),))
SINGLE_LU = 600          # bordered systems of this many unknowns and more are factored in float32
REFINEMENTS = 30         # and refined in float64 at most this often before a float64 LU (LAPACK dsgesv's)
NOISE_FLOOR = 16         # a refinement that stalls within this × dsgesv's bound has reached float64's noise


def lu_solve(lu_and_piv, b: np.ndarray, getrs=_GETRS) -> np.ndarray:
    """x with A x = b from scipy's lu_factor of A: LAPACK's getrs called directly (scipy.linalg.lu_solve's
    checks and look-up: 36-42 µs, this 21-24 µs, for the bordered 259 × 259 system of a warm check,
    one BLAS thread)."""
    lu, piv = lu_and_piv
    x, info = getrs(lu, piv, b)
    if info != 0:
        raise ValueError(f"LAPACK getrs failed (info {info}).")
    return x


class Bordered:
    """A x = b for the bordered matrix A = [H R; Rᵀ 0] (H (n,n), R (n,3)), factored once, solved for
    each load.

    A system of SINGLE_LU unknowns or more is factored in float32 and each solution refined in
    float64 until its residual is float64's (LAPACK dsgesv's rule: ‖b − A x‖ ≤ √m ε ‖A‖ ‖x‖, m
    unknowns) or until it stalls (its residual not halved in a step) within NOISE_FLOOR times that
    bound — float64's own noise in the residual of a sliver's 2 307 unknowns lies at 1–3 times it —
    with a float64 LU where a float32 pivot is zero or subnormal, or where refinement stalls above
    that (float32 too coarse, or overflowed) or takes more than REFINEMENTS steps. An LU in float32
    takes 8.2 / 47 / 151 ms at 771 / 1 500 / 2 307 unknowns against 13.7 / 83 / 392 in float64 (one
    BLAS thread), and holds half the memory — the refined checks near breakage, a sliver's at up to
    3 × 384 elements, factor a new shape at nearly every check. Smaller systems (the default 176
    elements: 355 unknowns, 2 ms) are factored in float64 as they are.
    """

    def __init__(self, H: np.ndarray, R: np.ndarray):
        self.H, self.R = H, R
        self.fallbacks = 0                    # right-hand sides solved by the float64 LU
        m = len(H) + R.shape[1]
        self.single = m >= SINGLE_LU
        if self.single:
            lu = self._factor(np.float32)
            d = np.abs(np.diagonal(lu[0]))
            # a pivot float32 cannot hold (zero, subnormal, overflowed): the LU in float64 instead
            self.single = bool(np.all(np.isfinite(d)) and d.min() >= np.finfo(np.float32).tiny)
        self.lu = lu if self.single else self._double
        if self.single:                       # dsgesv's residual bound: √m ε ‖A‖∞
            self.bound = np.sqrt(m) * np.finfo(float).eps * (np.abs(H).sum(axis=1).max() + np.abs(R).sum(axis=1).max())

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x (as b: (m,) or (m, k)) with A x = b, to float64's accuracy. A function of A and b alone:
        the float64 LU a right-hand side falls back to is kept beside the float32 one, not instead
        of it, so a run resumed with an empty cache solves as the run did."""
        if not self.single:
            return lu_solve(self.lu, b)
        with one_blas_thread(), np.errstate(all="ignore"):
            x = lu_solve(self.lu, b.astype(np.float32), _SGETRS).astype(float)
            last, floor = np.inf, False
            for _ in range(REFINEMENTS):
                r = b - self._apply(x)
                residual, bound = np.abs(r).max(axis=0), self.bound * np.abs(x).max(axis=0)
                if np.all(residual <= bound):
                    return x
                if not residual.max() < 0.5 * last:      # stalled, or float32 overflowed (NaN)
                    break
                last, floor, best = residual.max(), np.all(residual <= NOISE_FLOOR * bound), x
                x = x + lu_solve(self.lu, r.astype(np.float32), _SGETRS)
            if floor:                # stalled at float64's own noise, a few times dsgesv's bound
                return best
        self.fallbacks += 1
        return lu_solve(self._double, b)

    @cached_property
    def _double(self):
        """The LU in float64."""
        return self._factor(float)

    @property
    def nbytes(self) -> int:
        """Memory its LUs hold [bytes] (the float64 one only once a load has fallen back to it)."""
        held = [self.lu] + ([self.__dict__["_double"]] if "_double" in self.__dict__ and self.single else [])
        return sum(a.nbytes for lu, piv in held for a in (lu, piv))

    @staticmethod
    def expected_nbytes(unknowns: int) -> int:
        """Memory the LU of a system of this many unknowns holds [bytes] (float32 from SINGLE_LU on)."""
        return (4 if unknowns >= SINGLE_LU else 8) * unknowns * unknowns + 4 * unknowns

    def _apply(self, x: np.ndarray) -> np.ndarray:
        """A x."""
        n = len(self.H)
        return np.concatenate([self.H @ x[:n] + self.R @ x[n:], self.R.T @ x[:n]])

    def _factor(self, dtype):
        """scipy's LU of A in dtype (float32: without its warning on a zero pivot, which __init__ sees)."""
        n = len(self.H)
        A = np.zeros((n + self.R.shape[1],) * 2, dtype=dtype)
        with np.errstate(all="ignore"):
            A[:n, :n], A[:n, n:], A[n:, :n] = self.H, self.R, self.R.T
        with one_blas_thread(), warnings.catch_warnings():
            if dtype == np.float32:
                warnings.simplefilter("ignore", sla.LinAlgWarning)
            return sla.lu_factor(A, check_finite=False)


def per_element(A: np.ndarray) -> np.ndarray:
    """Columns of element-end tractions (…, 4N) summed over the two ends: (…, 2N), the action of
    one constant traction per element."""
    ends = A.reshape(len(A), -1, 2, 2)
    return (ends[:, :, 0] + ends[:, :, 1]).reshape(len(A), -1)


ELONGATED = 2.5          # an outline longer than this × a disc's of its area gets elements in proportion,
MAX_SCALE = 3.0          # up to this many times the count asked (the default run 448 s; at 4, 559 s),
SCALED_BYTES = 1 << 30   # while its map from nodal displacements to stress at the samples fits in this


def outline_ratio(vertices) -> float:
    """q = P² / (4πA): how many times longer the outline is than a disc's of its area (1 for a disc,
    1.27 for a square, 2.5 for a 6:1 rectangle)."""
    v = np.asarray(vertices, dtype=float)
    return Boundary(v).perimeter ** 2 / (4.0 * np.pi * area(v))


def sliver_scale(vertices) -> float:
    """How many times a rounded grain's element count a sliver needs: q / ELONGATED for an outline
    ratio q (`outline_ratio`) above ELONGATED, at most MAX_SCALE; 1 for a rounded grain."""
    return min(max(outline_ratio(vertices) / ELONGATED, 1.0), MAX_SCALE)


def scaled_elements(vertices, elements: int, samples: int = 0, max_bytes: float | None = None) -> int:
    """The element count a sliver is meshed with where its verdict is decided (BreakageModel's refined
    checks): `elements` × `sliver_scale` — as far as the float32 map (3·samples, 2·elements) would
    stay within SCALED_BYTES and max_bytes (a shape cache's budget), and never below `elements`. (The
    refined checks' shapes keep no map; the bound still caps their cost, which grows as samples ×
    elements, and keeps their element counts as they were.)
    The grid follows the hydraulic diameter 4A/P, so a sliver gets samples across its width, but a
    fixed count of elements over its long outline is a few across it: on harvested DEM slivers
    (q 6–42) near breakage 176 elements left the load factor 1.6–13 times the one at 2048 elements
    / grid 96 (a sliver of q 14.6: 3.82 against 0.29); q ≤ 2.5 (a 6:1 rectangle) keeps its count.
    (Meshing every check so took the default run past its 10 minutes: docs/method.md "Slivers".)"""
    n = elements * sliver_scale(vertices)
    if samples:
        budget = SCALED_BYTES if max_bytes is None else min(SCALED_BYTES, max_bytes)
        n = min(n, max(elements, budget / (24.0 * samples)))
    return int(round(n))


def check_elements(elements) -> int:
    """The element count as an int, None → DEFAULT_ELEMENTS; anything below MIN_ELEMENTS is an error
    (3 elements silently never broke anything; 0 silently meant the default)."""
    if elements is None:
        return DEFAULT_ELEMENTS
    if isinstance(elements, bool) or not isinstance(elements, (int, np.integer)):
        raise TypeError(f"elements must be an integer number of boundary elements, got {elements!r}.")
    if elements < MIN_ELEMENTS:
        raise ValueError(f"elements must be at least {MIN_ELEMENTS} boundary elements, got {elements}.")
    return int(elements)


def default_width(d_eq: float, fraction: float = DEFAULT_CONTACT_WIDTH) -> float:
    """Contact width when a Contact gives none [m]: `fraction` × the grain's area-equivalent diameter,
    a physical length (Material.contact_width), the same at every BEM resolution."""
    return fraction * d_eq


@dataclass
class Loading:
    """Contacts turned into boundary data on one mesh."""

    traction: np.ndarray        # (N,2,2) element-end tractions [Pa], projected onto equilibrium
    fixed: np.ndarray           # (N,) bool, zero-displacement elements
    forces: np.ndarray          # (K,2) contact forces used (after projection; reactions for fixed)
    residual: float             # relative equilibrium residual of the input loads
    element_contact: np.ndarray  # (N,) index of the contact of each element, −1 if none


def contact_intervals(boundary: Boundary, contacts, default_width: float, d_eq: float) -> np.ndarray:
    """Arc-length intervals (a, b) (K,2) of the contacts, validated.

    A contact without width gets `default_width` [m], shrunk so it stays clear of its neighbours;
    no width is below MIN_WIDTH × d_eq where its neighbours leave room for that.
    Errors name the contact(s); `granbreak.contacts.prepare` projects raw contacts and shares the
    boundary between overlapping ones.
    """
    for k, c in enumerate(contacts):
        if not isinstance(c, Contact):
            raise TypeError(f"contacts must be granbreak.Contact records, got {type(c).__name__} at index {k}.")
    K = len(contacts)
    if K == 0:
        return np.zeros((0, 2))
    P = boundary.perimeter
    s, dist = boundary.project_many(np.array([c.point for c in contacts], dtype=float))
    for k in np.flatnonzero(dist > CONTACT_TOL * d_eq)[:1]:
        raise ValueError(f"contact {k} at {list(contacts[k].point)} lies {dist[k] / d_eq:.3g} d_eq ({dist[k]:.3g} m) "
                         f"from the boundary, farther than the tolerance {CONTACT_TOL} x d_eq = {CONTACT_TOL * d_eq:.3g} m "
                         f"(granbreak.contacts.prepare projects raw DEM contact points).")
    order = np.argsort(s)
    nxt, prev = order[np.arange(1, K + 1) % K], order[np.arange(-1, K - 1)]
    gap, gap_prev = np.full(K, P), np.full(K, P)          # gaps to the next and previous contact along s
    if K > 1:
        gap[order] = np.mod(s[nxt] - s[order], P)
        if gap.min() <= 1e-9 * P:
            i = int(order[np.argmin(gap[order])])
            j = int(nxt[np.argmin(gap[order])])
            raise ValueError(f"contacts {min(i, j)} and {max(i, j)} sit at the same boundary point; merge them into "
                             f"one contact (granbreak.contacts.prepare does).")
        gap_prev[order] = gap[prev]
    w = np.array([min(default_width, 0.5 * gap[k], 0.5 * gap_prev[k]) if c.width is None else c.width
                  for k, c in enumerate(contacts)])
    if K > 1:          # the floor, where the neighbours leave room for it: up to a neighbour's
        floor = MIN_WIDTH * d_eq       # interval, or half way to a neighbour that is widened too
        side = lambda g, wn: np.where(wn < floor, 0.5 * g, g - 0.5 * wn)
        room = np.empty(K)             # per contact (nxt, prev: the neighbours of order's entries)
        room[order] = 2.0 * np.minimum(side(gap[order], w[nxt]), side(gap_prev[order], w[prev]))
        w = np.maximum(w, np.minimum(floor, room))
    else:
        w = np.maximum(w, MIN_WIDTH * d_eq)
    if w.sum() > P * (1 + 1e-9):
        raise ValueError(f"contact widths add up to {w.sum():.3g} m, more than the perimeter {P:.3g} m.")
    if K > 1:
        clear = gap[order] - 0.5 * (w[order] + w[nxt])
        if clear.min() < -1e-9 * P:
            k = int(order[np.argmin(clear)])
            j = int(nxt[np.argmin(clear)])
            raise ValueError(f"contact {k} overlaps contact {j} along the boundary: reduce their widths "
                             f"(granbreak.contacts.prepare shares the boundary between them).")
    return np.column_stack([s - 0.5 * w, s + 0.5 * w])


NARROW = 1.0            # a contact narrower than this × its element of a cached mesh is solved on a fitted one


def narrow(mesh: Mesh, intervals: np.ndarray) -> bool:
    """Whether a contact's interval (K,2) is narrower than NARROW × the element of `mesh` it is centred
    on: the linear elements of a mesh that ignores the contacts do not follow the displacement under
    it (a disc under two forces over 0.005 R: the load factor 3.7 % off at 128 elements; on a mesh
    fitted to the contacts, 0.1 %)."""
    if not len(intervals):
        return False
    centre = np.mod(intervals.mean(axis=1), mesh.period)
    e = np.searchsorted(mesh.s, centre, side="right") - 1          # −1: before node 0, the last element
    return bool(np.any(intervals[:, 1] - intervals[:, 0] < NARROW * mesh.arcs[e]))


def overlap_shares(mesh: Mesh, intervals: np.ndarray) -> np.ndarray:
    """(K,N) fraction of each contact's interval that falls on each element (rows sum to 1)."""
    P, s0, ds = mesh.period, mesh.s, mesh.arcs
    a, b = intervals[:, :1], intervals[:, 1:]
    out = np.zeros((len(intervals), mesh.n))
    for shift in (-P, 0.0, P):               # the interval may wrap around s = 0
        out += np.clip(np.minimum(s0 + shift + ds, b) - np.maximum(s0 + shift, a), 0.0, None)
    return out / (b - a)


def load(op: Operator, contacts, thickness: float, intervals: np.ndarray) -> Loading:
    """Each contact's force spread uniformly over its interval, as element tractions, equilibrated.

    An element gets the share of the force that its arc overlaps, as a constant traction; on a mesh
    with nodes at the interval ends this is the uniform traction force/(width·thickness).
    Elements mostly inside a fixed contact become zero-displacement elements.
    """
    n = op.mesh.n
    K = len(contacts)
    share = overlap_shares(op.mesh, intervals)                 # (K,N)
    fixed_c = np.array([c.fixed for c in contacts], dtype=bool)
    forces = np.array([c.force for c in contacts], dtype=float).reshape(-1, 2)
    forces[fixed_c] = 0.0
    width = intervals[:, 1] - intervals[:, 0]
    covered = share * width[:, None] / op.mesh.arcs[None, :]             # fraction of each element covered
    owner = np.where(covered.max(axis=0, initial=0) > 0.5, covered.argmax(axis=0) if K else -1, -1)
    for k in np.flatnonzero(~np.any(share > 0, axis=1))[:1]:
        raise ValueError(f"contact {k} covers no boundary element; give it a larger width.")
    fixed = (owner >= 0) & fixed_c[np.maximum(owner, 0)] if K else np.zeros(n, dtype=bool)
    residual = 0.0
    if K and not np.any(fixed):
        forces, residual = _equilibrate(op, forces, share)
    t = np.zeros((n, 2, 2))
    if K:
        t[:] = ((share.T @ forces) / (op.mesh.lengths * thickness)[:, None])[:, None, :]
    return Loading(traction=t, fixed=fixed, forces=forces, residual=residual, element_contact=owner)


def resultant_matrix(arms) -> np.ndarray:
    """C (3, 2K): C @ forces.ravel() = (ΣFx, ΣFy, Σ arm × F) for forces (K,2) acting at arms (K,2)."""
    arms = np.asarray(arms, dtype=float).reshape(-1, 2)
    C = np.zeros((3, 2 * len(arms)))
    C[0, 0::2] = 1.0
    C[1, 1::2] = 1.0
    C[2, 0::2] = -arms[:, 1]
    C[2, 1::2] = arms[:, 0]
    return C


def _equilibrate(op: Operator, forces, share):
    """Nearest contact forces in force and moment equilibrium — least squares weighted by each
    force's magnitude, so that each contact takes up the imbalance in proportion to the force it
    carries — and the relative residual of the input: |(ΣF, ΣM/ℓ)| / Σ|F|. (Unweighted, a harvested
    contact of 0.13 N beside ones of 25–47 N took 1.9 N of a 10 % imbalance: a contact that
    carried nothing became a load, and the load factor was not continuous as its force went to
    zero; tests/test_model.py.)"""
    return _equilibrate_at(op, forces, share @ op.mesh.midpoints)


def _equilibrate_at(op: Operator, forces, points):
    """`_equilibrate` for forces (K,2) acting at points (K,2)."""
    K = len(forces)
    ell = op.boundary.perimeter / (2 * np.pi)
    arms = (points - op.centre) / ell
    magnitude = np.hypot(forces[:, 0], forces[:, 1])
    total = float(magnitude.sum())
    if total == 0.0:
        return forces, 0.0
    weight = magnitude / magnitude.max()
    f_eq, r, ok = _equilibrated(np.ascontiguousarray(forces, dtype=float), np.ascontiguousarray(arms), weight)
    if not ok:                       # one loaded contact, or all at one point: C W Cᵀ is singular
        C = resultant_matrix(arms)
        f = forces.reshape(-1)
        f_eq = (f - C.T @ np.linalg.lstsq(C @ C.T, C @ f, rcond=None)[0]).reshape(K, 2)
    return f_eq, float(np.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2) / total)


@njit(cache=True)
def _equilibrated(forces, arms, weight):
    """Forces (K,2) minus W Cᵀ (C W Cᵀ)⁻¹ C f (C = resultant_matrix(arms), W the weights (K,) on
    both components: the least-squares projection in the metric W⁻¹), the resultant r = C f (3,),
    and whether C W Cᵀ was well enough conditioned (smallest pivot above 1e-8 of the largest) for
    this elimination; else the caller takes the unweighted least-squares solution
    (np.linalg.lstsq took 40 µs of the 130 of a warm check's piece loads)."""
    K = forces.shape[0]
    r = np.zeros(3)
    A = np.zeros((3, 3))
    for k in range(K):
        x, y, w = arms[k, 0], arms[k, 1], weight[k]
        r[0] += forces[k, 0]
        r[1] += forces[k, 1]
        r[2] += x * forces[k, 1] - y * forces[k, 0]
        A[0, 0] += w
        A[1, 1] += w
        A[0, 2] -= w * y
        A[1, 2] += w * x
        A[2, 2] += w * (x * x + y * y)
    A[2, 0], A[2, 1] = A[0, 2], A[1, 2]
    # Cholesky of the symmetric positive semi-definite 3 x 3 C Cᵀ
    scale = max(A[0, 0], A[2, 2])
    L = np.zeros((3, 3))
    for i in range(3):
        for j in range(i + 1):
            v = A[i, j]
            for m in range(j):
                v -= L[i, m] * L[j, m]
            if i == j:
                if v <= 1e-8 * scale:
                    return forces.copy(), r, False
                L[i, i] = np.sqrt(v)
            else:
                L[i, j] = v / L[j, j]
    z = np.zeros(3)
    for i in range(3):
        v = r[i]
        for m in range(i):
            v -= L[i, m] * z[m]
        z[i] = v / L[i, i]
    lam = np.zeros(3)
    for i in range(2, -1, -1):
        v = z[i]
        for m in range(i + 1, 3):
            v -= L[m, i] * lam[m]
        lam[i] = v / L[i, i]
    out = np.empty((K, 2))
    for k in range(K):
        x, y, w = arms[k, 0], arms[k, 1], weight[k]
        out[k, 0] = forces[k, 0] - w * (lam[0] - y * lam[2])
        out[k, 1] = forces[k, 1] - w * (lam[1] + x * lam[2])
    return out, r, True


@dataclass
class PieceLoading:
    """Contacts as constant tractions on their exact parts of the mesh (a mesh that ignores the
    contact edges): piece p is the straight segment pieces[p] = (ax, ay, bx, by) of contact
    contact[p] (a contact's parts of consecutive collinear elements are one piece)."""

    pieces: np.ndarray          # (P,4) segments on the mesh [m]
    traction: np.ndarray        # (P,2) constant traction on each [Pa], projected onto equilibrium
    contact: np.ndarray         # (P,) contact of each piece
    forces: np.ndarray          # (K,2) contact forces used (after projection)
    residual: float             # relative equilibrium residual of the input loads


def load_pieces(op: Operator, contacts, thickness: float, intervals: np.ndarray) -> PieceLoading:
    """Each contact's force spread uniformly over its interval, cut at the mesh nodes into pieces
    that each carry a constant traction, equilibrated; a contact narrower than an element stays as
    narrow as it is (`load` would spread it over the whole element)."""
    mesh = op.mesh
    P, n = mesh.period, mesh.n
    s_ext = np.concatenate([mesh.s, mesh.s + P, [mesh.s[0] + 2 * P]])      # element starts over two turns
    start = mesh.s[0] + np.mod(intervals[:, 0] - mesh.s[0], P)   # from node 0 on (it need not sit at s = 0)
    end = start + (intervals[:, 1] - intervals[:, 0])
    first_e = np.searchsorted(s_ext, start, side="right") - 1
    last_e = np.searchsorted(s_ext, end, side="left") - 1
    count = last_e - first_e + 1
    k = np.repeat(np.arange(len(intervals)), count)
    e = first_e[k] + np.arange(len(k)) - np.repeat(np.cumsum(count) - count, count)   # along s, per contact
    lo, hi = np.maximum(s_ext[e], start[k]), np.minimum(s_ext[e + 1], end[k])
    # a contact edge within 1e-9 P of a node ends on it: the kernels decide "node on the piece"
    # relative to the piece's length, and a 1e-10 m piece whose end missed a node by a rounding
    # error put a quadrature point on that node (division by zero in load_rhs)
    tol = 1e-9 * P
    raw = hi - lo
    lo = np.where(lo - s_ext[e] < tol, s_ext[e], lo)
    hi = np.where(s_ext[e + 1] - hi < tol, s_ext[e + 1], hi)
    keep = hi - lo > tol
    # a contact none of whose pieces is longer than tol keeps its longest one as it was
    for c in np.flatnonzero(np.bincount(k[keep], minlength=len(intervals)) == 0):
        mine = np.flatnonzero((k == c) & (raw > 0))
        if len(mine):
            j = mine[np.argmax(raw[mine])]
            lo[j], hi[j], keep[j] = np.maximum(s_ext[e[j]], start[c]), np.minimum(s_ext[e[j] + 1], end[c]), True
    k, e, lo, hi = k[keep], e[keep], lo[keep], hi[keep]
    for c in np.flatnonzero(np.bincount(k, minlength=len(intervals)) == 0)[:1]:
        raise ValueError(f"contact {c} covers no boundary element; give it a larger width.")
    arc = s_ext[e + 1] - s_ext[e]
    A, B = mesh.nodes[e % n], mesh.nodes[(e + 1) % n]
    pa = np.where((lo == s_ext[e])[:, None], A, A + ((lo - s_ext[e]) / arc)[:, None] * (B - A))
    pb = np.where((hi == s_ext[e + 1])[:, None], B, A + ((hi - s_ext[e]) / arc)[:, None] * (B - A))
    # share of its contact's force: over the pieces kept (snapped), so the shares add up to one
    frac = (hi - lo) / np.bincount(k, weights=hi - lo, minlength=len(intervals))[k]
    forces = np.array([c.force for c in contacts], dtype=float).reshape(-1, 2)
    mid = frac[:, None] * 0.5 * (pa + pb)
    where = np.column_stack([np.bincount(k, mid[:, 0], len(intervals)), np.bincount(k, mid[:, 1], len(intervals))])
    forces, residual = _equilibrate_at(op, forces, where)
    length = np.hypot(*(pb - pa).T)
    traction = forces[k] * (frac / (length * thickness))[:, None]
    seg = pb - pa
    cross = seg[:-1, 0] * seg[1:, 1] - seg[:-1, 1] * seg[1:, 0]
    joined = (k[1:] == k[:-1]) & (np.abs(cross) <= 1e-9 * length[:-1] * length[1:])   # collinear neighbours
    first = np.flatnonzero(np.concatenate([[True], ~joined]))    # a piece starts where one does not join
    last = np.append(first[1:], len(k)) - 1
    return PieceLoading(np.column_stack([pa[first], pb[last]]), traction[first], k[first], forces, residual)


@dataclass
class Solution:
    """Sub-particle stress of one loading: stress (M,3) [Pa], forces (K,2) [N] used (reactions at fixed
    contacts), residual (relative equilibrium residual of the input)."""

    stress: np.ndarray
    forces: np.ndarray
    residual: float


class Analysis:
    """One particle under one set of contacts: boundary solved once, stress anywhere inside.

    Without an operator the mesh is fitted to the contacts (nodes on their edges). With a cached
    operator (a mesh that ignores them) the loads are integrated over their exact pieces of the
    elements (`load_pieces`): `u` is then the nodal displacement and `direct(points)` the direct
    term of Somigliana's identity, σ = direct − S u.
    contact_width: width of a contact without one, as a fraction of d_eq (Material.contact_width).
    """

    def __init__(self, vertices, contacts, nu, plane="stress", thickness=1.0, elements=None, operator=None,
                 contact_width: float = DEFAULT_CONTACT_WIDTH):
        if not (np.isfinite(thickness) and thickness > 0):
            raise ValueError(f"thickness must be a positive length, got {thickness!r}.")
        self.contacts = list(contacts)
        cached = operator is not None
        if not cached:
            v = as_polygon(vertices)
            n_el = check_elements(elements)
            boundary = Boundary(v)
            d_eq = equivalent_diameter(v)
            iv = contact_intervals(boundary, self.contacts, default_width(d_eq, contact_width), d_eq)
            operator = Operator(v, nu, plane, n_el, intervals=iv)
        else:                                   # a cached shape: its mesh ignores the contact edges
            iv = contact_intervals(operator.boundary, self.contacts, operator.default_width(contact_width),
                                   operator.d_eq)
        self.intervals = iv                     # (K,2) arc-length load intervals of the contacts
        self.op = operator
        self.thickness = thickness
        self.pieces = self.loading = None
        self.u = self.t = None
        if not self.contacts:
            return
        if cached and not any(c.fixed for c in self.contacts):
            self.pieces = load_pieces(operator, self.contacts, thickness, iv)
            rhs = np.zeros(2 * operator.mesh.n + 3)
            rhs[:-3] = kernels.load_rhs(operator.mesh.nodes, self.pieces.pieces, self.pieces.traction, operator.nu)
            self.u = operator.bordered.solve(rhs)[:-3].reshape(-1, 2)
            return
        self.loading = load(operator, self.contacts, thickness, iv)
        self.u, self.t = operator.displacement(self.loading.traction, self.loading.fixed)

    @property
    def residual(self) -> float:
        record = self.pieces or self.loading
        return 0.0 if record is None else record.residual

    @cached_property
    def forces(self) -> np.ndarray:
        """(K,2) forces on the particle: the equilibrated inputs, reactions at fixed contacts."""
        if self.pieces is not None:
            return self.pieces.forces
        if self.loading is None:
            return np.zeros((0, 2))
        f = self.loading.forces.copy()
        Lh = 0.5 * self.op.mesh.lengths
        for k in np.flatnonzero([c.fixed for c in self.contacts]):
            sel = self.loading.element_contact == k
            f[k] = self.thickness * (Lh[sel, None] * (self.t[sel, 0] + self.t[sel, 1])).sum(axis=0)
        return f

    def direct(self, points) -> np.ndarray:
        """(M,3) direct term ∫D t of the piece loads at interior points (checked by the caller)."""
        return kernels.load_stress(points, self.pieces.pieces, self.pieces.traction, self.op.nu)

    def stress(self, points, checked: bool = False) -> np.ndarray:
        """(M,3) stress at interior points (M,2); checked: the caller has made sure they are
        finite, contiguous float and strictly inside."""
        pts = points if checked else self.op.check_points(points)
        if self.u is None:
            return np.zeros((len(pts), 3))
        nodes = self.op.mesh.nodes
        if self.pieces is not None:
            S = kernels.interior(pts, nodes, self.op.nu, False, False)[1]
            return self.direct(pts) - (S @ self.u.reshape(-1)).reshape(-1, 3)
        if not np.any(self.loading.fixed):
            # pure traction on a fitted mesh: a constant traction on each loaded element (`load`), so
            # the direct term is `load_stress` over those elements alone and S the vectorised
            # `double_layer` (the narrow-contact checks of a DEM run: 6 ms instead of 60 for the D and
            # S maps of every element; the same integrals, to round-off)
            tc = self.t[:, 0]
            e = np.flatnonzero(np.any(tc != 0.0, axis=1))
            seg = np.hstack([nodes[e], nodes[(e + 1) % len(nodes)]])
            S = kernels.double_layer(pts, nodes, self.op.nu)
            return kernels.load_stress(pts, seg, tc[e], self.op.nu) - (S @ self.u.reshape(-1)).reshape(-1, 3)
        D, S = kernels.interior(pts, nodes, self.op.nu, False, True)
        return (D @ self.t.reshape(-1) - S @ self.u.reshape(-1)).reshape(-1, 3)


def check_residual(residual: float, on_residual: str = "warn", tol: float = RESIDUAL_TOL, where: str = "",
                   stacklevel: int = 3) -> None:
    """Warn (ResidualWarning) or raise (ValueError) when the relative load residual exceeds tol.

    The warning's text is the same for every grain (so Python shows it once per place, not once per
    grain of a DEM step); the ValueError gives the value. Each Verdict/Solution has its residual.
    """
    if on_residual not in ON_RESIDUAL:
        raise ValueError(f"on_residual must be one of {ON_RESIDUAL}, got {on_residual!r}.")
    if on_residual == "ignore" or not residual > tol:
        return
    what = (f"the contact forces are out of equilibrium by more than {tol} of their total (|net force, net "
            f"moment/ℓ| / Σ|F|); the stress is that of the nearest equilibrated loads (one lone contact: zero "
            f"stress)")
    if on_residual == "raise":
        raise ValueError(f"{where}{what}: residual {residual:.3g}.")
    warnings.warn(f"{where}{what}; .residual has the value.", ResidualWarning, stacklevel=stacklevel)


def solve(vertices: ArrayLike, contacts: Iterable[Contact], points: ArrayLike, nu: float, plane: str = "stress",
          thickness: float = 1.0, elements: int | None = None, contact_width: float = DEFAULT_CONTACT_WIDTH,
          on_residual: str = "warn") -> Solution:
    """Sub-particle stress at interior points, with the forces used and the equilibrium residual
    (see sub_particle_stress; `gb.solve`)."""
    a = Analysis(vertices, contacts, nu, plane, thickness, elements, contact_width=contact_width)
    check_residual(a.residual, on_residual, stacklevel=4)
    return Solution(a.stress(points), a.forces, a.residual)


def sub_particle_stress(vertices: ArrayLike, contacts: Iterable[Contact], points: ArrayLike, nu: float,
                        plane: str = "stress", thickness: float = 1.0, elements: int | None = None,
                        contact_width: float = DEFAULT_CONTACT_WIDTH, on_residual: str = "warn") -> np.ndarray:
    """Stress (M,3) [sxx, syy, sxy] in Pa at interior points (M,2) of a polygon particle.

    vertices: (n,2) simple polygon [m] (either orientation); contacts: list of gb.Contact, forces in N
    acting on the particle of the given thickness [m]; elements: about how many boundary elements
    (default 128, at least 16), graded toward the contacts; contact_width: width of a contact without
    one, as a fraction of d_eq. Tension positive. Points within 1e-7 d_eq of the outline are evaluated
    at that distance. Loads are projected onto equilibrium first: a relative residual above
    RESIDUAL_TOL (0.05) warns (ResidualWarning), raises with on_residual="raise"; `gb.solve` returns
    the stress with the forces used and the residual.
    """
    return solve(vertices, contacts, points, nu, plane, thickness, elements, contact_width, on_residual).stress
