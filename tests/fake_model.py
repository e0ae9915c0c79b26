"""A stand-in breakage model with the BreakageModel interface, for DEM tests without the BEM.

Load measure: the largest contact force magnitude over d·t (d area-equivalent diameter, t the
thickness), a nominal stress. load_factor = ε / that stress; broken when <= 1. The grain splits
along the line through its centroid parallel to that force (the Brazilian-test split).
"""
from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.ops import split

from granbreak.records import Verdict


class FakeBreakageModel:
    def __init__(self, material, criterion="landscape", **resolution):
        self.material = material
        self.criterion = criterion
        self.calls = 0

    def check(self, vertices, contacts, eps=None, pose=None) -> Verdict:
        self.calls += 1
        eps = self.material.eps if eps is None else eps
        v = np.asarray(vertices, dtype=float)
        poly = Polygon(v)
        if not contacts or not math.isfinite(eps):
            return Verdict(broken=False, load_factor=math.inf)
        forces = np.array([c.force for c in contacts])
        k = int(np.argmax(np.hypot(forces[:, 0], forces[:, 1])))
        fmax = float(np.hypot(*forces[k]))
        d = math.sqrt(4 * poly.area / math.pi)
        if fmax <= 0:
            return Verdict(broken=False, load_factor=math.inf)
        lf = eps / (fmax / (d * self.material.thickness))
        if lf > 1:
            return Verdict(broken=False, load_factor=lf)
        c = np.array(poly.centroid.coords[0])
        u = forces[k] / fmax
        line = LineString([c - 4 * d * u, c + 4 * d * u])
        parts = [p for p in shapely.get_parts(split(poly, line)) if p.area > 0]
        frags = []
        for p in parts:
            xy = np.asarray(shapely.orient_polygons(p).exterior.coords)[:-1]
            frags.append(xy)
        return Verdict(broken=len(frags) > 1, load_factor=lf, fragments=frags if len(frags) > 1 else [])

    def check_many(self, items, on_error="raise"):
        return [self.check(*item) for item in items]

    def close(self):
        pass
