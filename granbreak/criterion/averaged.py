"""Averaged-stress baselines (Eq. 1): what DEM codes use today, for comparison.

The particle's averaged stress σ̄ = (1/V) Σ x ⊗ F from its contact forces, a scalar of it (mean
stress, von Mises, largest principal magnitude) against ε calibrated on the Brazilian test, and on
breakage one straight split through the centroid along the most compressive direction.
"""
from __future__ import annotations

import numpy as np

from granbreak.bem import Analysis
from granbreak.geometry import area, centroid
from granbreak.psi import brazilian_psi
from granbreak.records import Verdict

AVERAGED = ("hydrostatic", "von_mises", "max_principal")


def averaged_stress(vertices, points, forces, thickness=1.0):
    """Eq. 1: σ̄ = (1/V) Σ sym((x_contact − x_centroid) ⊗ F) → (3,) [sxx, syy, sxy] in Pa."""
    c = centroid(vertices)
    V = area(vertices) * thickness
    arm = np.asarray(points, float).reshape(-1, 2) - c
    F = np.asarray(forces, float).reshape(-1, 2)
    s = np.einsum("ki,kj->ij", arm, F) / V
    s = 0.5 * (s + s.T)
    return np.array([s[0, 0], s[1, 1], s[0, 1]])


def averaged_measure(stress, name):
    """Scalar of an averaged stress for the named criterion (homogeneous of degree 1)."""
    sxx, syy, sxy = stress
    mean = 0.5 * (sxx + syy)
    rad = np.hypot(0.5 * (sxx - syy), sxy)
    s1, s2 = mean + rad, mean - rad
    if name == "hydrostatic":
        return abs(mean)
    if name == "von_mises":
        return float(np.sqrt(s1 * s1 - s1 * s2 + s2 * s2))
    if name == "max_principal":
        return float(max(abs(s1), abs(s2)))
    raise ValueError(f"unknown averaged-stress criterion {name!r}; use one of {AVERAGED}.")


def averaged_calibration(name: str, nu: float, plane: str) -> float:
    """Threshold of an averaged-stress criterion per unit ε, calibrated on the diametric test.

    At the Brazilian critical force the centre has ψ = ε (Michell: σ = F/(πRt)·(1, −3)); the
    averaged stress of the same test is σ̄_yy = −2F/(πRt). Both scale alike, so the ratio is exact.
    """
    sbar = np.array([0.0, -2.0, 0.0])
    return averaged_measure(sbar, name) / brazilian_psi(nu, plane)


def averaged_verdict(v, contacts, eps: float, name: str, material, elements: int, cut) -> Verdict:
    """Verdict of criterion `name` for validated vertices v (n,2) [m] under prepared contacts at
    threshold eps [Pa]; fixed supports get their reactions from a BEM solve with `elements`.
    cut(verdict, v, lines, min_fragment) fills a broken verdict's fragments."""
    m = material
    if any(c.fixed for c in contacts):
        a = Analysis(v, contacts, m.nu, m.plane, m.thickness, elements)
        forces, residual = a.forces, a.residual
    else:
        forces = np.array([c.force for c in contacts])
        residual = 0.0
    cpts = np.array([c.point for c in contacts])
    sbar = averaged_stress(v, cpts, forces, m.thickness)
    value = averaged_measure(sbar, name)
    threshold = eps * averaged_calibration(name, m.nu, m.plane)
    lf = threshold / value if value > 0 else np.inf
    verdict = Verdict(broken=bool(lf <= 1.0), load_factor=float(lf), residual=residual)
    verdict.reason = "broken" if verdict.broken else "holds"
    if verdict.broken:
        line = principal_split(v, sbar)
        verdict.lines = [line]
        cut(verdict, v, [line], m.min_fragment)
    return verdict


def principal_split(v, sbar) -> np.ndarray:
    """The straight split (2,2) through the centroid of the polygon v along the most compressive
    direction of the averaged stress sbar (3,), reaching past the outline: how a grain splits
    between two opposed loads."""
    w, V = np.linalg.eigh(np.array([[sbar[0], sbar[2]], [sbar[2], sbar[1]]]))
    u = V[:, 0]
    c = centroid(v)
    L = 2.0 * np.ptp(v, axis=0).max()
    return np.array([c - L * u, c + L * u])
