"""Plain records shared by the core and the DEM adapter: Contact, Material, Verdict."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PLANES = ("stress", "strain")
BRAZILIAN_CENTRE = (1.0, -3.0, 0.0)   # [sxx, syy, sxy] at a diametric test's centre, per F/(π r t)


def check_nu(nu: float) -> float:
    """Return ν as a float, or raise if it is outside (−1, 0.5)."""
    nu = float(nu)
    if not (-1.0 < nu < 0.5):
        raise ValueError(f"Poisson's ratio nu={nu} is outside the admissible range (-1, 0.5).")
    return nu


def check_plane(plane: str) -> str:
    if plane not in PLANES:
        raise ValueError(f"plane={plane!r} is not one of {PLANES}.")
    return plane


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
        p = np.asarray(self.point, dtype=float).reshape(-1)
        f = np.asarray(self.force, dtype=float).reshape(-1)
        if p.shape != (2,) or f.shape != (2,):
            raise ValueError(f"Contact point and force must be 2-vectors, got {self.point!r}, {self.force!r}.")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(f))):
            raise ValueError(f"Contact point and force must be finite, got point={p}, force={f}.")
        if self.width is not None and not (np.isfinite(self.width) and self.width > 0):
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
    (chipping), not breakage; d_min: fragments smaller than this diameter [m] are unbreakable.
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

    def __post_init__(self):
        check_nu(self.nu)
        check_plane(self.plane)
        if not (np.isfinite(self.eps) and self.eps > 0):
            raise ValueError(f"Material eps (damage threshold) must be a positive stress, got {self.eps!r}.")
        if not (0.0 < self.lam <= 1.0):
            raise ValueError(f"Material lam (multi-stage factor λ) must be in (0, 1], got {self.lam!r}.")
        if not (self.thickness > 0):
            raise ValueError(f"Material thickness must be positive, got {self.thickness!r}.")
        if self.b < 0:
            raise ValueError(f"Material b (size-effect exponent) must be >= 0, got {self.b!r}.")
        if self.b > 0 and not (self.d_ref and self.d_ref > 0):
            raise ValueError("Material with b > 0 needs a positive reference diameter d_ref.")
        if self.weibull_m is not None and not (self.weibull_m > 0):
            raise ValueError(f"Material weibull_m must be positive or None, got {self.weibull_m!r}.")
        if not (0.0 <= self.min_fragment < 0.5):
            raise ValueError(f"Material min_fragment must be in [0, 0.5), got {self.min_fragment!r}.")

    @classmethod
    def from_brazilian(cls, nu: float, radius: float, thickness: float = 1.0, force: float | None = None,
                       tensile_strength: float | None = None, **kw) -> "Material":
        """ε calibrated on a diametric (Brazilian) test, as in the paper.

        Give the measured critical force [N] of a disc of `radius` and `thickness`, or the tensile
        strength σ_t = F/(π r L) [Pa]. At breakage the centre (σxx, σyy) = σ_t (1, −3) has ψ = ε.
        d_ref defaults to the disc's diameter.
        """
        from .landscape import psi

        if (force is None) == (tensile_strength is None):
            raise ValueError("give exactly one of force= or tensile_strength=.")
        st = tensile_strength if force is None else force / (np.pi * radius * thickness)
        if not (np.isfinite(st) and st > 0):
            raise ValueError(f"the Brazilian strength must be positive, got {st!r}.")
        plane = kw.get("plane", "stress")
        eps = float(st * psi(np.array([BRAZILIAN_CENTRE]), nu, plane)[0])
        kw.setdefault("d_ref", 2.0 * radius)
        return cls(nu=nu, eps=eps, thickness=thickness, **kw)

    def eps_at(self, d: float) -> float:
        """Threshold ε(d) = eps (d/d_ref)^(-b) of a particle of area-equivalent diameter d [m]."""
        if self.b == 0.0:
            return float(self.eps)
        return float(self.eps * (d / self.d_ref) ** (-self.b))


@dataclass
class Verdict:
    """Outcome of a breakage check.

    broken: True when the present loads break the particle (load_factor <= 1);
    load_factor: factor by which the loads must be scaled for breakage (inf: never);
    connection_points (K,2) and join_levels (K,) of the joins that cut (primary first);
    lines: fragmenting polylines (list of (k,2)); fragments: CCW polygons (list of (k,2)), empty if
    not broken; residual: relative equilibrium residual of the input loads; landscape: optional
    dict with the sample points and ψ for plotting; screened: the check stopped at the cheap bound
    (load_factor is then a lower bound).
    """

    broken: bool
    load_factor: float
    connection_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    join_levels: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lines: list = field(default_factory=list)
    fragments: list = field(default_factory=list)
    residual: float = 0.0
    landscape: dict | None = None
    screened: bool = False
