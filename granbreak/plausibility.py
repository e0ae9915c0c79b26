"""Mistakes in a check's input that give a verdict without an error: forces that pull, a thickness
left at its default, forces off by orders of magnitude. Pure arrays, no engine.

Each of these passes every validation and changes the answer silently:

- **a pulling contact.** A contact can only push (plus friction). Forces with flipped signs — every
  contact pulling — give the same stress up to sign, and ψ (Eq. 3) an almost identical load factor;
- **the default thickness.** `Material.thickness` defaults to 1 m. A 2D DEM's forces are for its own
  out-of-plane depth: a 1 mm deep grain checked with the default is 1000× too strong (load factor
  1008 instead of 1.008 for a 1 mm disc at 10 N);
- **forces far off scale.** The stress the contacts imply, σ_c = max|F| / (d_eq × thickness), is
  about the grain's mean stress. Impulses passed as forces (× dt, ~1e-6 s in SI: 10 Pa where a
  grain carries 10 MPa), forces off by many orders of magnitude: σ_c lands far from any stress a
  grain of any material carries. (Slips of one or two orders — kN for N, mm lengths read as metres
  — stay inside that range: those only the thickness and frame checks can catch.)
"""
from __future__ import annotations

import warnings

import numpy as np

from granbreak.contacts import as_contacts
from granbreak.geometry import area_diameter, signed_area
from granbreak.records import Material, PullingContactWarning, StressScaleWarning, ThicknessWarning

PULL = 0.1                  # a force pulls when its outward normal component exceeds this × |F|
MM_GRAIN = 0.01             # m: a grain smaller than this with a 1 m thickness is a millimetre grain
STRESS_RANGE = (10.0, 1e11)  # Pa: σ_c outside this range is no grain's load (module docstring)
RANGE_WHY = ("10 Pa is below the load of any grain that matters (a 1 mm sand grain at the bottom of a "
             "1 cm layer already carries ~260 Pa); 1e11 Pa is above the theoretical strength of the "
             "stiffest solids (diamond, ~E/10)")


def _normals(v: np.ndarray, points: np.ndarray):
    """For each point: the outward normals (2, 2) of the edge(s) its nearest boundary point lies on
    (one edge: the same normal twice; a vertex: its two edges')."""
    e = np.roll(v, -1, axis=0) - v
    length = np.hypot(e[:, 0], e[:, 1])
    n = np.column_stack([e[:, 1], -e[:, 0]]) / length[:, None]        # outward for CCW vertices
    w = points[:, None, :] - v[None, :, :]
    r = np.clip(np.einsum("kij,ij->ki", w, e) / length ** 2, 0.0, 1.0)
    gap = w - r[..., None] * e[None]
    edge = np.argmin(np.einsum("kij,kij->ki", gap, gap), axis=1)
    at = r[np.arange(len(points)), edge]
    other = np.where(at >= 1.0, (edge + 1) % len(v), np.where(at <= 0.0, edge - 1, edge))
    return np.stack([n[edge], n[other]], axis=1)


def input_warnings(vertices, contacts, material: Material, eps: float | None = None,
                   stress_range: tuple = STRESS_RANGE, emit: bool = True, stacklevel: int = 2) -> list:
    """The GranbreakWarnings a check's input earns (module docstring), emitted with warnings.warn
    unless emit=False, and returned (a list of warning instances, empty when none).

    vertices (n,2) [m] and contacts (gb.Contact or tuples) as `BreakageModel.check` takes them, in
    one frame; material: the check's Material; eps: the check's threshold [Pa] (only named in the
    messages); stress_range: (low, high) [Pa] of σ_c = max|F| / (d_eq × thickness) that passes (the
    low bound only for grains under MM_GRAIN: a toy problem in metres and newtons is not a slip).
    Fixed supports are not judged (their force is the reaction)."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)  # no validation: check validates (this costs 0.1 ms)
    area = signed_area(v)
    if area < 0:
        v, area = v[::-1], -area
    if not area > 0:                                         # no outline to judge: check says why
        return []
    v = v[np.any(v != np.roll(v, -1, axis=0), axis=1)]       # repeated vertices: no zero-length edges
    cs = [c for c in as_contacts(contacts) if not c.fixed]
    out = []
    d = area_diameter(area)
    if cs:
        p = np.array([c.point for c in cs], dtype=float)
        f = np.array([c.force for c in cs], dtype=float)
        mag = np.hypot(f[:, 0], f[:, 1])
        outward = np.einsum("kij,kj->ki", _normals(v, p), f)             # F · n for both normals
        pulls = np.flatnonzero((mag > 0) & np.all(outward > PULL * mag[:, None], axis=1))
        if len(pulls):
            out.append(PullingContactWarning(
                f"{len(pulls)} of {len(cs)} contact forces point out of the grain (contact "
                f"{', '.join(map(str, pulls[:5].tolist()))}{', ...' if len(pulls) > 5 else ''}): a contact can "
                f"only push; give the force acting ON the grain (a plate pushing down on its top: (0, -F))."))
        t = material.thickness
        if t == 1.0 and d < MM_GRAIN:
            out.append(ThicknessWarning(
                f"Material.thickness is the default 1 m for a grain of d_eq = {d:.3g} m: the forces are taken "
                f"as newtons for a 1 m deep prism; if your DEM's forces are for its own depth, set "
                f"Material(thickness=...) (a 1 mm deep grain checked with 1 m is 1000x too strong)."))
        sigma = float(mag.max()) / (d * t)
        lo, hi = stress_range
        if d >= MM_GRAIN:                        # a scaled toy problem (a 2 m disc under 3 N) is not a slip
            lo = 0.0
        if mag.max() > 0 and not lo <= sigma <= hi:
            what = "impulses passed as forces (× dt)?" if sigma < lo else "forces in the wrong unit?"
            strength = "" if eps is None else f", against a strength eps = {eps:.3g} Pa"
            out.append(StressScaleWarning(
                f"the contacts imply a stress max|F| / (d_eq × thickness) = {sigma:.3g} Pa{strength}, outside "
                f"[{lo:g}, {hi:g}] Pa: {what} (d_eq = {d:.3g} m, thickness = {t:g} m; {RANGE_WHY})."))
    if emit:
        for w in out:
            warnings.warn(w, stacklevel=stacklevel)
    return out
