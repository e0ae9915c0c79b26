"""Eq. 3: the energy landscape ψ of a stress state, and the checks of its elastic constants.

The bottom layer with `records`: it imports nothing of granbreak.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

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


def psi(stress: ArrayLike, nu: float, plane: str = "stress") -> np.ndarray:
    """Energy landscape ψ (Eq. 3) of in-plane stresses (M,3) [sxx, syy, sxy] → (M,) [Pa].

    ψ = σv [2/3 (1+ν) + 3 (1−2ν) (σm/σv)²]^½ with the full 3D tensor (σzz = 0 in plane stress,
    ν (σxx+σyy) in plane strain); equivalently ψ² = (1+ν) σ:σ − ν (tr σ)² = 2 E W.
    """
    nu, plane = check_nu(nu), check_plane(plane)
    s = np.asarray(stress, dtype=float)
    if s.shape[-1] != 3:
        raise ValueError(f"stress must have shape (..., 3) [sxx, syy, sxy], got {s.shape}.")
    sxx, syy, sxy = s[..., 0], s[..., 1], s[..., 2]
    szz = nu * (sxx + syy) if plane == "strain" else 0.0
    contracted = sxx**2 + syy**2 + szz**2 + 2.0 * sxy**2
    trace = sxx + syy + szz
    return np.sqrt(np.maximum((1.0 + nu) * contracted - nu * trace**2, 0.0))


def brazilian_psi(nu: float, plane: str = "stress") -> float:
    """ψ at the centre of a diametric (Brazilian) test per unit tensile strength σ_t = F/(π r t):
    the threshold ε that makes a disc break at σ_t, ε = σ_t · brazilian_psi(ν)."""
    return float(psi(np.array([BRAZILIAN_CENTRE]), nu, plane)[0])
