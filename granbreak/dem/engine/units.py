"""A unit system for pymunk: a mm-scale physical problem as numbers of order one, and back.

pymunk cannot step in SI at grain scales: its collision bias and damping are rates per unit time,
(1 − fraction per step)^(1/dt), which underflow to 0 at dt = 2 µs (0.8^(5·10⁵)), so overlaps are
never corrected. In internal units — lengths in ℓ, stresses in s, densities in ρ — a grain is about
one long, a stress about one, a time step about 0.03, and pymunk works as designed.

Internal units: length ℓ [m], stress s [Pa], density ρ [kg/m³] (mass per volume), thickness t [m]
(the grains are prisms of that depth; a 2D force is for that thickness). What follows from them:

    time T = ℓ √(ρ/s)          velocity ℓ/T = √(s/ρ)        angular velocity 1/T
    force s ℓ t [N]            impulse s ℓ t T [N s]          mass ρ ℓ² t [kg]
    moment of inertia ρ ℓ⁴ t   energy s ℓ² t [J]              area ℓ² [m²]

so an internal mass is an internal area times an internal density (1 for the grains' own), as
World uses it.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

QUANTITIES = ("length", "area", "time", "velocity", "acceleration", "angular_velocity", "force",
              "impulse", "mass", "moment", "energy", "stress", "density")
_NEEDS_DENSITY = {"time", "velocity", "acceleration", "angular_velocity", "impulse", "mass", "moment",
                  "density"}


@dataclass(frozen=True)
class Units:
    """Internal units in physical ones: length ℓ [m], stress s [Pa], grain thickness t [m], and
    density ρ [kg/m³] (None: only the quantities without time or mass convert — length, area,
    force, energy, stress).

    `si(quantity, x)` turns an internal value into SI, `internal(quantity, x)` an SI value into
    internal units; `scale(quantity)` is the SI value of one internal unit. quantity is one of
    QUANTITIES. `force(f)` and `energy(e)` are `si("force", f)` and `si("energy", e)`.
    """

    length: float
    stress: float
    thickness: float
    density: float | None = None

    def __post_init__(self):
        for name in ("length", "stress", "thickness", "density"):
            value = getattr(self, name)
            if value is None and name == "density":
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
                    math.isfinite(value) and value > 0):
                raise ValueError(f"Units {name} must be a positive finite number, got {value!r}.")

    @classmethod
    def from_force(cls, length: float, force: float, thickness: float, density: float | None = None) -> "Units":
        """Units whose force unit is `force` [N] for grains of size `length` [m] and `thickness` [m]:
        the stress unit is force / (length × thickness)."""
        return cls(length=length, stress=force / (length * thickness), thickness=thickness, density=density)

    def scale(self, quantity: str) -> float:
        """SI value of one internal unit of `quantity` (one of QUANTITIES)."""
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {QUANTITIES}, got {quantity!r}.")
        if quantity in _NEEDS_DENSITY and self.density is None:
            raise ValueError(f"Units without a density convert no {quantity}: give density= [kg/m³].")
        L, s, t, rho = self.length, self.stress, self.thickness, self.density
        T = L * math.sqrt(rho / s) if rho is not None else math.nan
        return {"length": L, "area": L * L, "time": T, "velocity": L / T, "acceleration": L / T ** 2,
                "angular_velocity": 1.0 / T, "force": s * L * t, "impulse": s * L * t * T,
                "mass": rho * L * L * t if rho is not None else math.nan,
                "moment": rho * L ** 4 * t if rho is not None else math.nan, "energy": s * L * L * t,
                "stress": s, "density": rho}[quantity]

    def si(self, quantity: str, value):
        """An internal value (scalar or array) in SI units."""
        return value * self.scale(quantity)

    def internal(self, quantity: str, value):
        """An SI value (scalar or array) in internal units."""
        return value / self.scale(quantity)

    def force(self, f_int):
        """Internal force (per unit thickness) → N for the grain thickness."""
        return f_int * self.stress * self.length * self.thickness

    def energy(self, e_int):
        """Internal energy (per unit thickness) → J for the grain thickness."""
        return e_int * self.stress * self.length ** 2 * self.thickness


def step_rates(dt: float, bias: float, damping: float, strict: bool = True) -> tuple[float, float]:
    """pymunk's (collision_bias, damping) for a time step dt when a fraction `bias` of the overlap is
    corrected and a fraction `damping` of the velocity is lost per step: (1 − bias)^(1/dt),
    (1 − damping)^(1/dt), pymunk's fractions left after one unit of time.

    strict: a ValueError where a rate underflows to 0 — pymunk would then correct the whole overlap,
    or drop the whole velocity, in every step (in SI at dt = 2 µs both underflow and the grains
    barely move): step in internal units. (At 1e9 Pa the oedometer's own step, 2.2e-4 internal
    in the 1e9 Pa test case, underflows the bias 0.8^(1/dt); World.set_timestep lets that pass.)"""
    for name, value in (("dt", dt), ("bias", bias), ("damping", damping)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}.")
    if not dt > 0 or not 0 <= bias < 1 or not 0 <= damping < 1:
        raise ValueError(f"step_rates needs dt > 0 and bias, damping in [0, 1), got dt={dt!r}, "
                         f"bias={bias!r}, damping={damping!r}.")
    rates = (1.0 - bias) ** (1.0 / dt), (1.0 - damping) ** (1.0 / dt)
    for name, fraction, rate in (("bias", bias, rates[0]), ("damping", damping, rates[1])):
        if strict and fraction > 0 and rate == 0.0:
            raise ValueError(f"the time step {dt!r} is too small for pymunk's {name} rate "
                             f"(1 - {fraction})^(1/dt) underflows to 0: step in internal units "
                             f"(granbreak.dem.engine.Units), where a time step is about 0.01-0.1.")
    return rates
