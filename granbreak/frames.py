"""Coordinate frames of a check: a far-off grain worked on about its centre, and a DEM pose
(body-frame vertices, world-frame contacts and results)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from granbreak.geometry import as_polygon, rotation
from granbreak.records import Contact, Verdict

FAR = 4.0               # vertices farther than this × their extent from the origin are shifted to their centre


def centred(vertices):
    """Validated vertices and the origin they were shifted by (None when near the origin already):
    a grain far from the origin (FAR × its extent) is worked on about its bounding-box centre, where
    its coordinates keep their digits (at an offset of 1e12 a 2 m disc lost 2.6e-5 of its area)."""
    v = as_polygon(vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = 0.5 * (lo + hi)
    if np.abs(centre).max() <= FAR * np.ptp(v, axis=0).max():
        return v, None
    return as_polygon(np.asarray(vertices, dtype=float) - centre), centre


def rotation_of(pose):
    """(rotation (2,2), position (2,)) of a pose (position, angle), or (None, None)."""
    if pose is None:
        return None, None
    try:
        position, angle = pose
        p = np.asarray(position, dtype=float).reshape(2)
        angle = float(angle)
    except (TypeError, ValueError):
        raise TypeError(f"pose must be (position (2,), angle [rad]), got {pose!r}.") from None
    if not (np.all(np.isfinite(p)) and math.isfinite(angle)):
        raise ValueError(f"pose must be finite, got position={p.tolist()}, angle={angle!r}.")
    return rotation(angle), p


def to_frame(verdict: Verdict, origin, rot, shift) -> Verdict:
    """The verdict's geometry moved back by origin, then to the world frame of a pose."""
    if origin is None and rot is None:
        return verdict

    def move(x):
        x = np.asarray(x, dtype=float)
        if origin is not None:
            x = x + origin
        return x @ rot.T + shift if rot is not None else x

    verdict.fragments = [move(f) for f in verdict.fragments]
    verdict.lines = [move(line) for line in verdict.lines]
    if len(verdict.connection_points):
        verdict.connection_points = move(verdict.connection_points)
    verdict.contacts = [Contact(move(c.point), np.asarray(c.force) @ rot.T if rot is not None else c.force,
                                c.width, c.fixed) for c in verdict.contacts]
    if verdict.landscape is not None:
        verdict.landscape = dataclasses.replace(verdict.landscape, points=move(verdict.landscape.points))
    return verdict
