"""Fragmenting lines → fragments (Shapely), and fragment validity checks."""
from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from .geometry import as_polygon, flush


def extend(line: np.ndarray, length: float) -> np.ndarray:
    """Polyline with both ends pushed outward by `length` along their end segments."""
    line = np.asarray(line, float)
    if len(line) < 2:
        return line
    a = line[0] - line[1]
    b = line[-1] - line[-2]
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    head = line[0] + (a / na * length if na > 0 else 0)
    tail = line[-1] + (b / nb * length if nb > 0 else 0)
    return np.vstack([head, line, tail])


def split(vertices: np.ndarray, lines, min_area: float = 0.0) -> list[np.ndarray]:
    """Cut a polygon along polylines; returns CCW (k,2) fragments whose areas sum to the parent's.

    Lines that do not reach the boundary on both sides cut nothing. Pieces smaller than
    `min_area` are merged into their largest neighbour so no sliver is produced.
    """
    scale = np.abs(vertices).max()
    poly = Polygon(flush(vertices, scale))
    if not lines:
        return [as_polygon(vertices)]
    cut = shapely.unary_union([poly.exterior] + [LineString(flush(l, scale)) for l in lines if len(l) >= 2])
    faces = [f for f in shapely.get_parts(shapely.polygonize(shapely.get_parts(cut)))
             if f.area > 1e-12 * poly.area and poly.contains(f.representative_point())]
    faces = _fill_holes(faces)
    faces = _merge_small(faces, min_area)
    out = []
    for f in faces:
        f = shapely.simplify(f, 0.0)
        if not f.is_valid:                   # a ring touching itself: its simple parts
            f = shapely.make_valid(f)
        for part in shapely.get_parts(f):
            if part.geom_type == "Polygon" and part.area > 1e-12 * poly.area:
                out.append(as_polygon(np.asarray(part.exterior.coords)))
    return out


def _fill_holes(faces):
    """A closed loop of lines inside a piece leaves it a hole: the loop's inside rejoins the piece."""
    out = []
    filled = [Polygon(f.exterior) for f in faces]
    for k, f in enumerate(faces):
        inside_other = any(j != k and len(faces[j].interiors) and filled[j].contains(f.representative_point())
                           for j in range(len(faces)))
        if not inside_other:
            out.append(filled[k])
    return out


def _merge_small(faces, min_area):
    faces = list(faces)
    while len(faces) > 1:
        areas = [f.area for f in faces]
        k = int(np.argmin(areas))
        if areas[k] >= min_area:
            break
        small = faces.pop(k)
        shared = [small.intersection(f).length for f in faces]
        j = int(np.argmax(shared))
        faces[j] = shapely.union(faces[j], small)
        if faces[j].geom_type != "Polygon":
            faces[j] = max(shapely.get_parts(faces[j]), key=lambda g: g.area)
    return faces


def smallest_piece(vertices: np.ndarray, line: np.ndarray) -> float:
    """Area fraction of the smallest piece a single line cuts off (0 if it cuts nothing)."""
    parts = split(vertices, [line])
    if len(parts) < 2:
        return 0.0
    a = np.array([abs(Polygon(p).area) for p in parts])
    return float(a.min() / a.sum())
