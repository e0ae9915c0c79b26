"""Property-based checks of the hook: any grain and contacts give a ValueError or a clean verdict.

Random convex and star polygons (3–40 vertices, aspect <= 10) and smooth many-vertex outlines,
2–6 equilibrated contacts (some fixed supports), both planes. A verdict must be finite where it is
a number and its fragments must tile the parent to 1e-9; nothing but ValueError may be raised.
200 derandomized examples in the suite; GRANBREAK_FUZZ=5000 runs that many random ones:
    GRANBREAK_FUZZ=5000 pytest tests/test_property.py -q
"""
import os
import warnings

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings, strategies as st

import granbreak as gb
from granbreak.bem import resultant_matrix

FUZZ = int(os.environ.get("GRANBREAK_FUZZ", "0"))
EXAMPLES = FUZZ or 200
MODEL = {plane: gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, plane=plane), elements=32, grid=16,
                                 cache_size=50)
         for plane in ("stress", "strain")}
COUNT = {"checks": 0, "broken": 0, "refused": 0}
REFUSED = []


@st.composite
def outline(draw):
    kind = draw(st.sampled_from(["convex", "star", "smooth"]))
    aspect = draw(st.floats(1.0, 10.0))
    scale = 10.0 ** draw(st.floats(-4, 1))
    angle = draw(st.floats(0, np.pi))
    if kind == "smooth":
        n = draw(st.integers(40, 160))
        th = np.linspace(0, 2 * np.pi, n, endpoint=False)
        r = 1.0 + draw(st.floats(0, 0.15)) * np.cos(draw(st.integers(2, 5)) * th)
    else:
        n = draw(st.integers(3, 40))
        th = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=n, max_size=n, unique=True))))
        gaps = np.diff(np.concatenate([th, [th[0] + 2 * np.pi]]))
        if gaps.max() >= np.pi or gaps.min() < 1e-3:      # keep the origin inside: a simple star
            th = th[0] + np.linspace(0, 2 * np.pi, n, endpoint=False)
        r = (np.ones(n) if kind == "convex" else
             np.array(draw(st.lists(st.floats(0.4, 1.0), min_size=n, max_size=n))))
    v = np.column_stack([r * np.cos(th), r * np.sin(th) / aspect])
    c, s = np.cos(angle), np.sin(angle)
    v = scale * v @ np.array([[c, s], [-s, c]])
    if kind == "convex":
        v = np.asarray(shapely.convex_hull(shapely.MultiPoint(v)).exterior.coords)[:-1]
    return v + scale * np.array(draw(st.tuples(st.floats(-5, 5), st.floats(-5, 5))))


@st.composite
def loaded_grain(draw):
    v = draw(outline())
    poly = shapely.Polygon(v)
    k = draw(st.integers(2, 6))
    s = np.sort(np.array(draw(st.lists(st.floats(0, 1), min_size=k, max_size=k))))
    if np.diff(np.append(s, s[0] + 1)).min() < 0.05 and draw(st.integers(0, 3)):   # mostly apart
        s = (s[0] + np.arange(k) / k) % 1
    pts = np.array([poly.exterior.interpolate(x, normalized=True).coords[0] for x in s])
    f = np.array(draw(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=k, max_size=k)))
    C = resultant_matrix(pts - np.asarray(poly.centroid.coords[0]))
    f = (f.reshape(-1) - C.T @ np.linalg.lstsq(C @ C.T, C @ f.reshape(-1), rcond=None)[0]).reshape(k, 2)
    fixed = [draw(st.booleans()) and draw(st.booleans()) for _ in range(k)]
    depth = draw(st.floats(0, 0.05))                       # penalty-DEM points inside the outline
    centre = np.asarray(poly.centroid.coords[0])
    pts = pts + depth * (centre - pts)
    contacts = [gb.Contact(p, q, fixed=x) for p, q, x in zip(pts, f, fixed)]
    eps = 10.0 ** draw(st.floats(-3, 1)) * max(np.abs(f).max(), 1e-3) / np.sqrt(poly.area)
    return v, contacts, float(eps), draw(st.sampled_from(["stress", "strain"]))


@settings(max_examples=EXAMPLES, deadline=None, derandomize=not FUZZ, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
@given(loaded_grain())
def test_any_grain_gives_a_value_error_or_a_clean_verdict(case):
    v, contacts, eps, plane = case
    COUNT["checks"] += 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gb.GranbreakWarning)
        try:
            vd = MODEL[plane].check(v, contacts, eps=eps)
        except ValueError as e:
            COUNT["refused"] += 1
            REFUSED.append(str(e)[:90])
            return
    assert vd.reason in gb.records.REASONS
    assert not np.isnan(vd.load_factor) and vd.load_factor > 0
    assert np.isfinite(vd.residual)
    assert vd.broken == (vd.reason == "broken") == bool(vd.fragments)
    assert all(np.all(np.isfinite(np.asarray(c.point))) for c in vd.contacts)
    if not vd.broken:
        return
    COUNT["broken"] += 1
    parent = gb.geometry.area(v)
    areas = np.array([gb.geometry.area(f) for f in vd.fragments])
    assert len(areas) >= 2 and np.all(np.isfinite(np.concatenate(vd.fragments)))
    assert abs(areas.sum() - parent) <= 1e-9 * parent
    assert areas.min() >= 0.03 * parent * (1 - 1e-9)                  # Material.min_fragment: no sliver
    # tiling: GEOS's floating overlay can fail on pieces whose shared points differ in the last bit
    # (it once reported two halves of a triangle as overlapping); on a 1e-12 grid it does not
    grid = 1e-12 * np.ptp(v, axis=0).max()
    union = shapely.union_all([shapely.Polygon(f) for f in vd.fragments], grid_size=grid)
    assert shapely.symmetric_difference(shapely.Polygon(v), union, grid_size=grid).area <= 1e-8 * parent


def test_the_suite_saw_both_kinds_of_verdict():
    """Runs after the property test (same module): the examples were not all refused or all holding."""
    if COUNT["checks"] == 0:
        pytest.skip("the property test did not run")
    print(f"\nproperty checks: {COUNT}", *sorted(REFUSED), sep="\n")
    assert COUNT["broken"] >= 0.1 * COUNT["checks"] and COUNT["refused"] <= 0.2 * COUNT["checks"], COUNT
