"""Single-particle tests: the paper's lab configurations of a Brazilian disc (Fig. 5, 6).

A name "N-a1-a2-..." reads: N contacts; one active force at the top; N−1 fixed supports
(zero-displacement segments) whose neighbour-to-neighbour angles are a1, a2, ... degrees, the
last angle repeated as needed, the whole set centred on the bottom of the disc. "2" is the
diametric test (one support opposite the force).
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np

from granbreak.geometry import disc_polygon
from granbreak.model import BreakageModel
from granbreak.records import Contact, Material

ACTIVE_WIDTH = 0.02     # of the radius: the loading platen
SUPPORT_WIDTH = 0.05    # of the radius: a clamping bar
PAPER = ("2", "3-120", "4-90", "4-45", "4-90-60", "5-90-60", "6-60")


def support_angles(name: str) -> np.ndarray:
    """Angles [rad] of the fixed supports of a configuration name."""
    if not re.fullmatch(r"\d+(-\d+(\.\d+)?)*", str(name)):
        raise ValueError(f"configuration {name!r} is not of the form 'N' or 'N-a1-a2-...' (angles in degrees).")
    parts = str(name).split("-")
    N = int(parts[0])
    if N < 2:
        raise ValueError(f"configuration {name!r}: a test needs at least 2 contacts.")
    gaps = [float(a) for a in parts[1:]]
    if N == 2:
        if gaps:
            raise ValueError(f"configuration {name!r}: the diametric test takes no angles.")
        return np.array([1.5 * np.pi])
    if not gaps:
        gaps = [360.0 / N]
    gaps = (gaps + [gaps[-1]] * N)[: N - 2]
    if sum(gaps) >= 360.0 or any(g <= 0 for g in gaps):
        raise ValueError(f"configuration {name!r}: the support angles must be positive and add up to less than 360.")
    pos = np.concatenate([[0.0], np.cumsum(gaps)])
    pos = 270.0 - 0.5 * pos[-1] + pos
    if np.any(np.abs(((pos - 90.0 + 180.0) % 360.0) - 180.0) < 10.0):
        raise ValueError(f"configuration {name!r}: a support would sit under the loading platen.")
    return np.deg2rad(pos)


def configuration(name: str, radius: float = 1.0, force: float = 1.0, active_width: float = ACTIVE_WIDTH,
                  support_width: float = SUPPORT_WIDTH) -> list[Contact]:
    """Contacts of a named configuration on a disc centred at the origin (force [N] downward at the top)."""
    top = Contact((0.0, radius), (0.0, -force), width=active_width * radius)
    sup = [Contact((radius * np.cos(a), radius * np.sin(a)), fixed=True, width=support_width * radius)
           for a in support_angles(name)]
    return [top] + sup


def _material(material: Material, thickness):
    return material if thickness is None else dataclasses.replace(material, thickness=float(thickness))


def analyse(name: str, material: Material, radius: float = 1.0, thickness: float | None = None,
            elements: int = 256, grid: int = 48, vertices: int = 2048):
    """Verdict of a configuration at unit force, with the landscape kept (for figures).

    thickness [m] overrides the material's."""
    model = BreakageModel(_material(material, thickness), elements=elements, grid=grid, keep_landscape=True)
    return model.check(disc_polygon(radius, vertices), configuration(name, radius))


def critical_force(name: str, material: Material, radius: float = 1.0, thickness: float | None = None,
                   criterion: str = "landscape", elements: int = 256, grid: int = 48) -> float:
    """Force [N] on the top platen at which a disc of `radius` [m] breaks (the load factor of 1 N).

    thickness [m] overrides the material's; criterion: "landscape" or an averaged-stress baseline."""
    model = BreakageModel(_material(material, thickness), criterion=criterion, elements=elements, grid=grid)
    return float(model.check(disc_polygon(radius, 2048), configuration(name, radius)).load_factor)
