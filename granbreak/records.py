"""Plain records shared by the core and the DEM adapter: Contact, Material, Verdict; the size law of
strength; granbreak's warning classes."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from granbreak.psi import brazilian_psi, check_nu, check_plane

DEFAULT_CONTACT_WIDTH = 0.1   # contact width without a given one, as a fraction of the grain's d_eq
MIN_WIDTH = 1e-3              # narrower contacts are spread over this × d_eq (a fixed support 1e-6 wide
                              # took 72 s to mesh, 1e-9 ran out of memory; the stress differs only
                              # within about that distance of the contact); closer ones act as one
REASONS = ("broken", "holds", "only_chips", "too_few_contacts", "unbreakable")


class GranbreakWarning(UserWarning):
    """Base class of granbreak's warnings (filter them with warnings.simplefilter)."""


class ResidualWarning(GranbreakWarning):
    """The input loads are far from equilibrium: the stress is that of their equilibrated projection."""


class FewContactsWarning(GranbreakWarning):
    """Fewer than two contacts carry load: a free grain under one force has no stress."""


class ContactDepthWarning(GranbreakWarning):
    """A contact point lies deep inside its grain (more than contacts.DEEP × d_eq): it is projected
    onto the outline as that grain's contact — is it in the grain's frame?"""


class PullingContactWarning(GranbreakWarning):
    """A contact force points out of the grain: a contact can only push (are the signs flipped,
    forces ON the neighbour instead of ON the grain?)."""


class ThicknessWarning(GranbreakWarning):
    """Material.thickness is the default 1 m while the grain is millimetres: forces are taken as
    newtons for a 1 m deep prism."""


class StressScaleWarning(GranbreakWarning):
    """The stress the contacts imply is outside what any grain carries: impulses passed as forces,
    or a unit slip."""


class ShapeCacheWarning(GranbreakWarning):
    """A model keeps building new shapes for what looks like one grain (world-frame vertices?)."""


def strength(d, eps: float, b: float = 0.0, d_ref: float | None = None, weibull_m: float | None = None,
             rng: np.random.Generator | None = None, d_min: float = 0.0, d_cap: float = 0.0) -> np.ndarray:
    """Damage thresholds ε(d) = eps (max(d, d_cap)/d_ref)^(−b) × Weibull factor [Pa] for diameters
    d [m] (array): the size law stops at d_cap (0: never), grains below it are as strong as one of
    d_cap.

    With weibull_m, each value is multiplied by an independent Weibull(m) factor scaled to mean 1,
    drawn from `rng` (a seeded numpy Generator, required then; one draw per diameter, all at once,
    also for grains below d_min). Grains with d < d_min are unbreakable: their threshold is +inf.
    """
    d = np.atleast_1d(np.asarray(d, dtype=float))
    if not (eps > 0):
        raise ValueError(f"eps must be a positive stress, got {eps!r}.")
    if np.any(~(d > 0)) or not np.all(np.isfinite(d)):
        raise ValueError("Diameters must be positive and finite.")
    e = np.full(d.shape, float(eps))
    if b > 0:
        if not (d_ref and d_ref > 0):
            raise ValueError("The size law with b > 0 needs a positive d_ref.")
        e = e * (np.maximum(d, d_cap) / d_ref) ** (-b)
    if weibull_m:
        if rng is None:
            raise ValueError("Weibull scatter needs a numpy Generator (rng).")
        e = e * rng.weibull(weibull_m, size=d.shape) / math.gamma(1 + 1 / weibull_m)
    e[d < d_min] = np.inf
    return e


_NUMBERS = (float, int, np.floating, np.integer)


def _pair(x):
    """x as a tuple of two floats when it is a pair of plain numbers (a contact's common case, checked
    in 1 µs instead of numpy's 10), else None."""
    if isinstance(x, np.ndarray):
        return (float(x[0]), float(x[1])) if x.shape == (2,) and x.dtype.kind in "fiu" else None
    if isinstance(x, (tuple, list)) and len(x) == 2 and isinstance(x[0], _NUMBERS) and isinstance(x[1], _NUMBERS):
        return float(x[0]), float(x[1])
    return None


@dataclass(frozen=True)
class Contact:
    """A contact on a particle boundary.

    point: (2,) position on the boundary [m]; force: (2,) force acting ON the particle [N]
    for the particle's thickness; width: boundary length [m] over which the force is spread as a
    uniform traction (None: the solver's default); fixed: a passive support (zero displacement
    over the width; `force` is then ignored and the reaction is computed).
    """

    point: tuple
    force: tuple = (0.0, 0.0)
    width: float | None = None
    fixed: bool = False

    def __post_init__(self):
        p, f = _pair(self.point), _pair(self.force)     # two plain numbers each: without numpy
        if p is None or f is None:
            p = np.asarray(self.point, dtype=float).reshape(-1)
            f = np.asarray(self.force, dtype=float).reshape(-1)
            if p.shape != (2,) or f.shape != (2,):
                raise ValueError(f"Contact point and force must be 2-vectors, got {self.point!r}, {self.force!r}.")
        if not all(math.isfinite(x) for x in (*p, *f)):
            raise ValueError(f"Contact point and force must be finite, got point={p}, force={f}.")
        if self.width is not None and not (math.isfinite(self.width) and self.width > 0):
            raise ValueError(f"Contact width must be a positive length or None, got {self.width!r}.")
        object.__setattr__(self, "point", (float(p[0]), float(p[1])))
        object.__setattr__(self, "force", (float(f[0]), float(f[1])))


@dataclass(frozen=True)
class Material:
    """Breakage material.

    nu: Poisson's ratio; eps: damage threshold ε of Eq. 2 [Pa] for a particle of area-equivalent
    diameter d_ref [m]; b: size-effect exponent, ε(d) = eps (d/d_ref)^(-b); lam: multi-stage factor λ
    (Section 2.2); plane: "stress" or "strain"; thickness [m]; weibull_m: Weibull modulus of the
    strength scatter (None: no scatter); seed: seed of that scatter; min_fragment: joins whose cut
    would leave a piece smaller than this fraction of the parent's area are local crushing
    (chipping), not breakage, and no fragment below this fraction leaves the hook (merged into a
    neighbour); d_min: fragments smaller than this diameter [m] are unbreakable; d_cap: the size law
    stops below this diameter [m] (0: never; grains finer are as strong as one of d_cap); contact_width: the
    load width of a Contact without one, as a fraction of the grain's area-equivalent diameter
    (a physical length, independent of the BEM resolution; shrunk to stay clear of neighbours).
    """

    nu: float
    eps: float
    b: float = 0.0
    d_ref: float | None = None
    lam: float = 0.75
    plane: str = "stress"
    thickness: float = 1.0
    weibull_m: float | None = None
    seed: int | None = None
    min_fragment: float = 0.03
    d_min: float = 0.0
    contact_width: float = DEFAULT_CONTACT_WIDTH
    d_cap: float = 0.0

    def __post_init__(self):
        for name in ("nu", "eps", "b", "lam", "thickness", "min_fragment", "d_min", "contact_width", "d_ref",
                     "weibull_m", "d_cap"):
            value = getattr(self, name)
            if value is None and name in ("d_ref", "weibull_m"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"Material {name} must be a number, got {type(value).__name__} {value!r}.")
            if not math.isfinite(value):
                raise ValueError(f"Material {name} must be finite, got {value!r}.")
        check_nu(self.nu)
        check_plane(self.plane)
        if not (self.eps > 0):
            raise ValueError(f"Material eps (damage threshold) must be a positive stress, got {self.eps!r}.")
        if not (0.0 < self.lam <= 1.0):
            raise ValueError(f"Material lam (multi-stage factor λ) must be in (0, 1], got {self.lam!r}.")
        if not (self.thickness > 0):
            raise ValueError(f"Material thickness must be positive, got {self.thickness!r}.")
        if self.b < 0:
            raise ValueError(f"Material b (size-effect exponent) must be >= 0, got {self.b!r}.")
        if self.d_ref is not None and not (self.d_ref > 0):
            raise ValueError(f"Material d_ref (reference diameter) must be positive or None, got {self.d_ref!r}.")
        if self.b > 0 and self.d_ref is None:
            raise ValueError("Material with b > 0 needs a positive reference diameter d_ref.")
        if self.weibull_m is not None and not (self.weibull_m > 0):
            raise ValueError(f"Material weibull_m must be positive or None, got {self.weibull_m!r}.")
        if not (0.0 <= self.min_fragment < 0.5):
            raise ValueError(f"Material min_fragment must be in [0, 0.5), got {self.min_fragment!r}.")
        if not (self.d_min >= 0):
            raise ValueError(f"Material d_min (smallest breakable diameter) must be >= 0 m, got {self.d_min!r}.")
        if not (self.d_cap >= 0):
            raise ValueError(f"Material d_cap (where the size law stops) must be >= 0 m, got {self.d_cap!r}.")
        if not (0.0 < self.contact_width <= 0.5):
            raise ValueError(f"Material contact_width (fraction of d_eq) must be in (0, 0.5], "
                             f"got {self.contact_width!r}.")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer))):
            raise TypeError(f"Material seed must be an integer or None, got {self.seed!r}.")

    @classmethod
    def from_brazilian(cls, nu: float, radius: float, thickness: float = 1.0, force: float | None = None,
                       tensile_strength: float | None = None, **kw) -> "Material":
        """ε calibrated on a diametric (Brazilian) test, as in the paper.

        Give the measured critical force [N] of a disc of `radius` and `thickness`, or the tensile
        strength σ_t = F/(π r L) [Pa]. At breakage the centre (σxx, σyy) = σ_t (1, −3) has ψ = ε.
        d_ref defaults to the disc's diameter.
        """
        if (force is None) == (tensile_strength is None):
            raise ValueError("give exactly one of force= or tensile_strength=.")
        st = tensile_strength if force is None else force / (np.pi * radius * thickness)
        if not (np.isfinite(st) and st > 0):
            raise ValueError(f"the Brazilian strength must be positive, got {st!r}.")
        plane = kw.get("plane", "stress")
        eps = float(st * brazilian_psi(nu, plane))
        kw.setdefault("d_ref", 2.0 * radius)
        return cls(nu=nu, eps=eps, thickness=thickness, **kw)

    def strength(self, d, rng: np.random.Generator | None = None):
        """Damage threshold ε(d) [Pa] of grains of area-equivalent diameter d [m] (scalar → float,
        array → array): the size law eps (max(d, d_cap)/d_ref)^(-b), times a Weibull(weibull_m) factor of mean 1
        drawn from rng when both are given (rng None: no scatter), +inf below d_min (unbreakable).

        The one strength formula of granbreak: BreakageModel.check uses it without rng (size law and
        d_min) when it is given no eps, and the DEM draws every grain's strength with its seeded rng.
        """
        e = strength(d, self.eps, self.b, self.d_ref, self.weibull_m if rng is not None else None, rng, self.d_min,
                     self.d_cap)
        return float(e[0]) if np.ndim(d) == 0 else e

    def threshold(self, eps, d: float) -> float:
        """The ε [Pa] of one check of a grain of diameter d: eps as given (a positive number; inf:
        unbreakable) or, for None, strength(d) — the size law and d_min, no scatter."""
        if eps is None:
            return self.strength(float(d))
        if isinstance(eps, bool) or not isinstance(eps, (int, float, np.integer, np.floating)):
            raise TypeError(f"eps must be a number (a stress in Pa, inf: unbreakable) or None, got {eps!r}.")
        if not float(eps) > 0:
            raise ValueError(f"eps must be a positive stress (inf: unbreakable), got {eps!r}.")
        return float(eps)

    def eps_at(self, d: float) -> float:
        """Threshold of the size law and d_min, without scatter: `strength(d)`."""
        return self.strength(float(d))


@dataclass
class Landscape:
    """The energy landscape a check saw (BreakageModel(keep_landscape=True)): sample points (M,2) [m]
    in the verdict's frame, ψ there (M,) [Pa], the threshold eps [Pa] and the sample spacing [m]."""

    points: np.ndarray
    psi: np.ndarray
    eps: float
    spacing: float


@dataclass
class Verdict:
    """Outcome of a breakage check.

    broken: True when the present loads break the particle (load_factor <= 1);
    load_factor: factor by which the loads must be scaled for breakage (inf: never);
    connection_points (K,2) and join_levels (K,) of the joins that cut (primary first), the levels
    weighted by join_weights (K,) — the piece each cut leaves and the load behind its sides
    (`fragments.Cutter`): ψ at a connection point is join_levels / join_weights;
    lines: fragmenting polylines (list of (k,2)); fragments: CCW polygons (list of (k,2)), empty if
    not broken; residual: relative equilibrium residual of the input loads; landscape: the Landscape
    (samples and ψ) when the model keeps it, for plotting; screened: the check stopped at the cheap bound
    (load_factor is then a lower bound); reason: why, one of REASONS — "broken", "holds" (a join
    exists above the present loads), "only_chips" (every join only chips: load_factor inf),
    "too_few_contacts" (fewer than two loaded contacts: inf), "unbreakable" (ε = inf: inf);
    contacts: the prepared contacts the check used (on the boundary, merged, widths capped; in the
    frame of the returned fragments); refined: the verdict is that of the model's finer resolution
    (BreakageModel's refine: the load factor was near breakage at its own; or its confirm, where the
    two disagreed); resolution: (elements, grid) of the landscape check that gave the verdict — a
    sliver's refined check meshes it with more elements than the model's refine (`bem.scaled_elements`)
    — (None for the averaged criteria and for verdicts without a check).
    """

    broken: bool
    load_factor: float
    connection_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    join_levels: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lines: list = field(default_factory=list)
    fragments: list = field(default_factory=list)
    residual: float = 0.0
    landscape: Landscape | None = None
    screened: bool = False
    reason: str = "holds"
    contacts: list = field(default_factory=list)
    refined: bool = False
    join_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    resolution: tuple[int, int] | None = None


@runtime_checkable
class BreakageHook(Protocol):
    """What a DEM loop calls, and what granbreak's own DEM calls: `BreakageModel` and `CheckPool`
    both satisfy it (a stand-in for tests or another criterion only needs these three methods).

    check(vertices, contacts, eps=None, pose=None) -> Verdict — one grain (docs/integration.md);
    check_many(items, on_error="raise") -> list[Verdict | None] — the checks of one DEM step, items
    (vertices, contacts[, eps[, pose]]); close() — release workers (a no-op without any).
    """

    def check(self, vertices, contacts, eps: float | None = None, pose=None) -> Verdict: ...

    def check_many(self, items, on_error: str = "raise") -> list: ...

    def close(self) -> None: ...
