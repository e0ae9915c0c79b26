"""How the hook cuts a grain a DEM loads: the pieces, and where and in what stress the first join lies.

    python docs/comminution_pieces.py

On the contact sets harvested from DEM runs (benchmarks/resolution.py, `harvested()`), at the
package's default resolution: each grain near breakage (load factor in [0.5, 2]) has its loads
scaled to just past its load factor and is checked again; printed are the lines and pieces of that
breakage (the largest piece's share of the area: near 1/n for a split, near 1 for a chip), how far
its primary connection point lies from the outline (over d_eq) and the principal stresses there.
docs/comminution.md, "Why fragments stop breaking", quotes the output.
"""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
from shapely.geometry import Point, Polygon

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import resolution  # noqa: E402

import granbreak as gb  # noqa: E402
from granbreak import bem  # noqa: E402
from granbreak.geometry import equivalent_diameter, signed_area  # noqa: E402


def pieces_of_harvested(sets=None):
    """Rows (contacts, lines, pieces, largest share, cp distance / d_eq, σ₁, σ₂ [Pa]) of the sets near breakage."""
    mat = gb.Material(**resolution.HARVEST_MATERIAL)
    model = gb.BreakageModel(mat, on_residual="ignore", plausibility=False)
    rows = []
    for s in resolution.harvested() if sets is None else sets:
        lf = model.check(s["vertices"], s["contacts"], s["eps"]).load_factor
        if not (0.5 <= lf <= 2):
            continue
        k = lf * (1 + 1e-6)
        cs = [gb.Contact(c.point, tuple(k * np.asarray(c.force)), c.width, c.fixed)
              for c in gb.contacts.as_contacts(s["contacts"])]
        v = model.check(s["vertices"], cs, s["eps"])
        if not v.broken:
            continue
        verts = np.asarray(s["vertices"], float)
        cp = v.connection_points[0]
        dist = Polygon(verts).exterior.distance(Point(*cp)) / equivalent_diameter(verts)
        areas = np.array([abs(signed_area(f)) for f in v.fragments])
        try:
            a = bem.Analysis(verts, v.contacts, mat.nu, mat.plane, mat.thickness, gb.model.DEFAULT_ELEMENTS,
                             contact_width=mat.contact_width)
            sx, sy, txy = a.stress(np.ascontiguousarray(cp[None, :]))[0]
            c, r = 0.5 * (sx + sy), np.hypot(0.5 * (sx - sy), txy)
            s1, s2 = c + r, c - r
        except ValueError:             # contacts the fresh analysis cannot re-fit: stress not known
            s1 = s2 = np.nan
        rows.append((len(v.contacts), len(v.lines), len(areas), areas.max() / areas.sum(), dist, s1, s2))
    return np.array(rows)


def main():
    warnings.simplefilter("ignore")
    x = pieces_of_harvested()
    n, lines, pieces, big, dist, s1, s2 = x.T
    q = lambda y: f"median {np.median(y):.2f} (quartiles {np.percentile(y, 25):.2f}-{np.percentile(y, 75):.2f})"
    print(f"{len(x)} harvested grains near breakage, broken just past their load factor (default resolution):")
    print(f"  lines {np.median(lines):.0f} (median); two pieces {100 * np.mean(pieces == 2):.0f} %; "
          f"largest piece {q(big)}; above 0.8: {100 * np.mean(big > 0.8):.0f} %")
    print(f"  primary connection point from the outline: {q(dist)} d_eq")
    ok = np.isfinite(s1)
    print(f"  stress there ({ok.sum()} grains): sigma_1 > 0 (tension) in {100 * np.mean(s1[ok] > 0):.0f} %, "
          f"sigma_1/|sigma_2| median {np.median(s1[ok] / np.abs(s2[ok])):.2f} (Brazilian centre 0.33)")
    for lo, hi in ((2, 3), (3, 4), (4, 6), (6, 10 ** 6)):
        m = (n >= lo) & (n < hi)
        if m.any():
            label = f"{lo}" if hi == lo + 1 else (f"{lo}-{hi - 1}" if hi < 10 ** 6 else f">= {lo}")
            print(f"  {label} contacts: {m.sum()} grains, largest piece median {np.median(big[m]):.2f}, "
                  f"connection point {np.median(dist[m]):.3f} d_eq from the outline")


if __name__ == "__main__":
    main()
