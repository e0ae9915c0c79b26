"""benchmarks/dem_scale.py: the late-crushing packing it builds, and its --json target rows.

No timing assertions: the numbers depend on the machine and its load.
"""
import json
import math
import sys
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import dem_scale  # noqa: E402


def test_late_packing_tiles_the_box_with_fragments_down_to_d_min():
    pk, gens = dem_scale.late_packing(600, seed=2, swell=1.0)
    assert 600 <= len(pk.polygons) <= 620              # a kinked cut may leave three pieces
    polys = [shapely.Polygon(v + x) for v, x in zip(pk.polygons, pk.positions)]
    area = sum(p.area for p in polys)
    assert math.isclose(area, pk.width * pk.top, rel_tol=1e-12)
    assert math.isclose(shapely.union_all(polys).area, area, rel_tol=1e-9)     # no overlaps
    d = np.sqrt(4 * np.array([p.area for p in polys]) / np.pi)
    assert d.min() >= dem_scale.D_MIN and max(gens) >= 3
    convex = [shapely.convex_hull(p).area <= p.area * (1 + 1e-9) for p in polys]
    assert np.mean(convex) < 0.5                                    # mostly non-convex fragments


def test_json_rows(tmp_path):
    out = tmp_path / "t.json"
    dem_scale.main(["--grains", "300", "--steps", "4", "--rounds", "1", "--skip", "exponent",
                    "--json", str(out)])
    rows = json.loads(out.read_text())
    assert [set(r) for r in rows] == [{"name", "measured", "target", "unit", "met"}]
    assert "overhead" in rows[0]["name"] and rows[0]["target"] == dem_scale.TARGET_OVERHEAD
    assert math.isfinite(rows[0]["measured"]) and rows[0]["measured"] > 0
    assert rows[0]["met"] == (rows[0]["measured"] <= rows[0]["target"])


def test_checkpoint_of_a_run_is_read_in_the_safe_format():
    """dem_scale.py --checkpoint DIR: the world of the run's checkpoint.npz, its last stage's
    grains at its stress (internal units: σ / σ_min)."""
    import csv
    from tiny_run import ALL_OUTPUTS, tiny_run
    out = tiny_run(**ALL_OUTPUTS)
    oed, stress = dem_scale.restored(out, 20)
    last = list(csv.DictReader(open(out / "ncl.csv")))[-1]
    assert len(oed.world.grains) == int(last["n_grains"]) and oed.model is None
    assert stress == float(last["sigma_v"]) / oed.units.stress
