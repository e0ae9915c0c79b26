"""The energy landscape ψ (Eq. 3), its samples inside a particle, gradient and Hessian."""
from __future__ import annotations

import numpy as np

from .records import check_nu, check_plane


def psi(stress, nu, plane: str = "stress") -> np.ndarray:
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
