"""DEM fault detectors: a run that has gone wrong stops at once, saying where and what.

Also the rule for failed breakage checks (`failed_checks`, `CheckFailure`): a run whose model
fails on too many grains stops as "failed" too.

Each detector is a plain function over arrays of the present state (internal units), returning
None when the state is sound or a sentence saying what is wrong. The oedometer calls them while
it steps (every `relax.check_every` steps) and at each cycle's end, and raises `DEMFault` with the
stage and the step; `run_scenario` then writes the state for inspection and marks run.json
"status": "failed".
"""
from __future__ import annotations

import math

import numpy as np
import shapely


# A failed breakage check leaves its grain unbroken for that cycle (the run goes on, counting it in
# run.json check_errors, its loads in cases.json). Up to 1 % of the checks missed can change a
# run's breakage counts by about that share, below the model's own 2 % resolution error on the
# load factor (docs/method.md); past it the run is not the scenario's and stops as "failed". A check
# that failed for want of memory stops the run at once: every later check would fail the same way.
CHECK_ERROR_SHARE_MAX = 0.01


class CheckFailure(RuntimeError):
    """Breakage checks failed past CHECK_ERROR_SHARE_MAX of the run's checks, or for want of
    memory: stage, check_errors of n_checks, and what (`what`)."""

    def __init__(self, stage: int, check_errors: int, n_checks: int, what: str):
        self.stage, self.check_errors, self.n_checks, self.what = int(stage), int(check_errors), int(n_checks), what
        super().__init__(f"breakage checks failed at stage {stage}: {what}")


def failed_checks(check_errors: int, n_checks: int, memory_error: str | None = None,
                  memory_only: bool = False) -> str | None:
    """None while the run's failed checks are within bounds, else a sentence saying why not: a
    check failed for want of memory (memory_error, its text), or (unless memory_only) more than
    CHECK_ERROR_SHARE_MAX of the n_checks checks failed."""
    if memory_error:
        return (f"{check_errors} of {n_checks} checks failed, for want of memory ({memory_error}); "
                f"lower [model] elements or grid, or workers")
    if not memory_only and check_errors > CHECK_ERROR_SHARE_MAX * n_checks:
        return (f"{check_errors} of {n_checks} checks failed, more than "
                f"{100 * CHECK_ERROR_SHARE_MAX:g} % (their grains and loads are in cases.json)")
    return None


class DEMFault(RuntimeError):
    """The DEM state is unphysical: stage, step and what went wrong (`what`)."""

    def __init__(self, stage: int, step: int, what: str):
        self.stage, self.step, self.what = int(stage), int(step), what
        super().__init__(f"DEM fault at stage {stage}, step {step}: {what}")


def nonfinite(pos, ang, vel, om, piston_y: float) -> str | None:
    """NaN or infinity in any body's position, angle or velocity, or in the piston height."""
    bad = ~(np.isfinite(pos).all(axis=1) & np.isfinite(ang) & np.isfinite(vel).all(axis=1)
            & np.isfinite(om))
    if bad.any() or not math.isfinite(piston_y):
        n = int(bad.sum())
        return (f"{n} grain(s) with a NaN or infinite position/velocity" if n else
                "the piston position is NaN or infinite")
    return None


def outside_box(gids, pos, width: float, top: float, tol: float) -> str | None:
    """Grain centroids more than `tol` outside the box [0, width] × [0, top] (top: the piston's
    lower face). A centroid lies inside its grain's convex hull, so a grain inside the box (its
    overlap with a wall being at most the collision slop) cannot have one farther out."""
    x, y = pos[:, 0], pos[:, 1]
    out = (x < -tol) | (x > width + tol) | (y < -tol) | (y > top + tol)
    if not out.any():
        return None
    k = np.flatnonzero(out)
    where = []
    for i in k[:3]:
        side = ("left of the left wall" if x[i] < -tol else "right of the right wall" if x[i] > width + tol
                else "below the floor" if y[i] < -tol else "above the piston")
        where.append(f"grain {int(gids[i])} {side} at ({x[i]:.4g}, {y[i]:.4g})")
    return (f"{len(k)} grain(s) left the box (width {width:.4g}, piston at {top:.4g}): "
            + "; ".join(where) + (" ..." if len(k) > 3 else ""))


def overlap_fraction(polygons, width: float, top: float) -> float:
    """Area covered more than once by the grains or lying outside the box, over the solid area:
    (Σ A_i − |∪ P_i ∩ box|) / Σ A_i, polygons (k,2) in world coordinates."""
    geoms = np.array([shapely.Polygon(np.asarray(p)) for p in polygons], dtype=object)
    total = float(np.sum(shapely.area(geoms)))
    if total <= 0:
        return 0.0
    union = shapely.union_all(shapely.make_valid(geoms))
    inside = shapely.intersection(union, shapely.box(0.0, 0.0, width, top))
    return max(0.0, (total - float(shapely.area(inside))) / total)


def overlap(polygons, width: float, top: float, limit: float) -> str | None:
    """Overlap (see `overlap_fraction`) above `limit`, a fraction of the solid area."""
    f = overlap_fraction(polygons, width, top)
    if f > limit:
        return (f"grains overlap each other or the walls over {100 * f:.2f} % of the solid area "
                f"(limit {100 * limit:.2f} %, [faults] overlap_max)")
    return None


class KineticWatch:
    """Kinetic energy growing while the piston stress is held.

    Fed the ratio r = 2 KE / (M σ/ρ) at each check of one relaxation: a fault when r has risen at
    `rises` consecutive checks and is above `limit` (a quasi-static packing's r decays; a
    replacement or a ramp may raise it briefly, to ~1e-2 on the shipped scenarios, not for long)."""

    def __init__(self, limit: float, rises: int = 5):
        self.limit, self.rises = float(limit), int(rises)
        self.reset()

    def reset(self):
        self.last, self.count = math.inf, 0

    def __call__(self, ratio: float) -> str | None:
        self.count = self.count + 1 if ratio > self.last else 0
        self.last = ratio
        if self.count >= self.rises and ratio > self.limit:
            return (f"kinetic energy grew at {self.count} successive checks while the piston "
                    f"stress was held, to 2 KE/(M σ/ρ) = {ratio:.3g} (limit {self.limit:.3g}, "
                    f"[faults] ke_ratio_max)")
        return None
