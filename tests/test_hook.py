"""The breakage hook's front end: raw DEM contacts in, clean verdicts out (granbreak.contacts, model.check)."""
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import shapely

import granbreak as gb
from granbreak.shapes import SAME_GRAIN
from granbreak.testing import michell_spread

MAT = gb.Material(nu=0.25, eps=1.0)
DISC = gb.disc_polygon(1.0, 2048)


def ten_gon(size=2e-3, seed=0):
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 10, endpoint=False) + rng.uniform(0, 0.3, 10)
    return 0.5 * size * np.column_stack([np.cos(th), np.sin(th)]) * rng.uniform(0.8, 1.0, (10, 1))


def squeeze(v, depth):
    """Penalty-DEM contacts of a grain pressed at its top and bottom: each contact point is the
    centroid of the overlap with a plate, `depth` inside the outline; forces on the grain."""
    cut = shapely.Polygon(v).intersection(shapely.LineString([(0, -1.0), (0, 1.0)]))
    bottom, top = cut.bounds[1], cut.bounds[3]
    return [gb.Contact((0.0, top - depth), (0.0, -1.0)), gb.Contact((0.0, bottom + depth), (0.0, 1.0))]


def test_penalty_contacts_inside_the_grain_are_projected_and_returned():
    v = ten_gon()
    d = gb.geometry.equivalent_diameter(v)
    mat = gb.Material(nu=0.25, eps=1.0, thickness=1e-3)                # a 2 mm grain, 1 mm deep
    model = gb.BreakageModel(mat, elements=48, grid=24)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                                  # balanced after projection: silent
        vd = model.check(v, squeeze(v, 0.04 * d), eps=1.0)      # 4 % of d inside: a deep penalty overlap
    boundary = gb.geometry.Boundary(gb.geometry.as_polygon(v))
    _, dist = boundary.project_many(np.array([c.point for c in vd.contacts]))
    assert len(vd.contacts) == 2 and dist.max() < 1e-15
    np.testing.assert_allclose([c.force for c in vd.contacts], [[0, -1], [0, 1]])
    assert vd.load_factor < np.inf and vd.reason in ("holds", "broken")
    # inside at any depth is this grain's contact (a warning past contacts.DEEP); outside farther than
    # the tolerance is a frame mistake
    with pytest.warns(gb.ContactDepthWarning, match=r"0\.\d+ d_eq inside the grain \(more than 0\.1 d_eq\)"):
        deep = model.check(v, squeeze(v, 0.2 * d), eps=1.0, )
    assert np.isfinite(deep.load_factor)
    outside = [gb.Contact((c.point[0], c.point[1] + np.sign(c.point[1]) * 0.3 * d), c.force) for c in vd.contacts]
    _, gap = boundary.project_many(np.array([c.point for c in outside]))
    assert np.all(gap > 0.2 * d)
    with pytest.raises(ValueError, match=r"contact 0 .* lies 0\.\d+ d_eq .* outside .* tolerance 0\.1 d_eq"):
        model.check(v, outside)
    far = model.check(v, outside, tolerance=0.5)
    assert np.isfinite(far.load_factor) and boundary.project_many(np.array([c.point for c in far.contacts]))[1].max() < 1e-15
    assert gb.BreakageModel(mat, elements=48, grid=24, tolerance=0.5).check(v, outside).load_factor == far.load_factor
    with pytest.raises(ValueError, match="tolerance"):
        model.check(v, outside, tolerance=-1.0)


def test_prepare_shares_the_boundary_between_overlapping_contacts_and_never_merges():
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]])             # perimeter 8, d_eq 2.257
    d = gb.geometry.equivalent_diameter(sq)
    raw = [gb.Contact((0.0, -1.0), (0.0, 3.0)), gb.Contact((0.0, -1.0), (0.0, 1.0)),      # coincident
           gb.Contact((0.1, -1.0), (0.0, 4.0)),                                            # 0.1 apart
           gb.Contact((1.0, 0.2), (-2.0, 0.0), width=1.6), gb.Contact((0.95, 1.0), (0.0, -1.0), width=0.1)]
    ready = gb.contacts.prepare(sq, raw)
    assert len(ready) == 4                                   # the coincident pair acts as one, nothing else
    np.testing.assert_allclose(np.sum([c.force for c in ready], axis=0), np.sum([c.force for c in raw], axis=0))
    s, _ = gb.geometry.Boundary(sq).project_many(np.array([c.point for c in ready]))
    w = np.array([c.width for c in ready])
    assert all(c.width is not None for c in ready)
    # the pair at s = 1 (default width 0.1 d) and the contact 0.1 further, carrying 4 each, give up
    # equal shares of their overlap (the gap's middle), the far sides keep their half-widths
    np.testing.assert_allclose(ready[0].force, [0.0, 4.0])
    np.testing.assert_allclose([s[0] - 0.5 * w[0], s[0] + 0.5 * w[0]], [1.0 - 0.05 * d, 1.05], rtol=1e-12)
    np.testing.assert_allclose([s[1] - 0.5 * w[1], s[1] + 0.5 * w[1]], [1.05, 1.1 + 0.05 * d], rtol=1e-12)
    # 1.6 wide at s = 3.2 and 0.1 wide at s = 4.05 just touch: both keep their intervals
    cut = 4.0
    np.testing.assert_allclose([s[2] - 0.5 * w[2], s[2] + 0.5 * w[2]], [2.4, 4.0], rtol=1e-12)
    np.testing.assert_allclose([s[3] - 0.5 * w[3], s[3] + 0.5 * w[3]], [cut, 4.1], rtol=1e-12)
    gaps = np.mod(np.roll(s, -1) - s, 8.0)
    assert np.all(gaps - 0.5 * w - 0.5 * np.roll(w, -1) > -1e-12)             # load intervals apart
    # unequal forces: 0.4 wide each, 0.3 apart, carrying 3 and 1 — the weaker gives up three
    # quarters of their overlap of 0.1; prepared contacts prepare to themselves
    pair = gb.contacts.prepare(sq, [gb.Contact((0.0, -1.0), (0.0, 3.0), 0.4), gb.Contact((0.3, -1.0), (0.0, 1.0), 0.4)])
    ends = [(c.point[0] + 1.0 - 0.5 * c.width, c.point[0] + 1.0 + 0.5 * c.width) for c in pair]
    np.testing.assert_allclose(ends, [(0.8, 1.175), (1.175, 1.5)], rtol=1e-12)
    again = gb.contacts.prepare(sq, pair)
    np.testing.assert_allclose([c.point for c in again], [c.point for c in pair], rtol=0, atol=1e-15)
    np.testing.assert_allclose([c.width for c in again], [c.width for c in pair], rtol=1e-12)
    with pytest.raises(ValueError, match=r"contacts 0 and 1 sit at the same boundary point"):
        gb.bem.contact_intervals(gb.geometry.Boundary(sq), raw[:2], 0.1, 2.26)
    with pytest.raises(ValueError, match="fixed support and a loaded contact"):
        gb.contacts.prepare(sq, [gb.Contact((0.0, -1.0), fixed=True), gb.Contact((0.0, -1.0), (0, 1.0))])
    with pytest.raises(ValueError, match=r"contacts\[1\]"):
        gb.contacts.prepare(sq, [raw[0], ((0, 1), (0, 1, 2))])
    with pytest.warns(DeprecationWarning, match="merge=, fill="):
        assert len(gb.contacts.prepare(sq, raw, merge=0.02)) == 4


def test_a_weak_contact_between_strong_ones_keeps_a_width_the_mesh_resolves():
    """Overlaps are shared by width times force, so a contact carrying almost nothing between two
    strong neighbours gives up almost all of its interval — but keeps MIN_WIDTH/2 × d_eq on each
    side: shrunk to nothing, the mesh fitted to it ran out of memory. Forces are kept, and the check
    of the grain gives a finite load factor close to the one without the weak contact."""
    disc = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 96, endpoint=False)),
                            np.sin(np.linspace(0, 2 * np.pi, 96, endpoint=False))]) * 1e-3
    d = gb.geometry.equivalent_diameter(disc)
    at = lambda a: (1e-3 * np.cos(a), 1e-3 * np.sin(a))
    push = lambda a, f: (-f * np.cos(a), -f * np.sin(a))
    strong = [gb.Contact(at(-0.05), push(-0.05, 5.0)), gb.Contact(at(0.05), push(0.05, 5.0)),
              gb.Contact(at(np.pi), push(np.pi, 10.0))]
    weak = gb.Contact(at(0.0), push(0.0, 1e-9))
    ready = gb.contacts.prepare(disc, strong + [weak])
    w = {round(float(np.arctan2(c.point[1], c.point[0])), 2): c.width for c in ready}
    assert len(ready) == 4 and min(w.values()) >= gb.records.MIN_WIDTH * d * (1 - 1e-9)
    np.testing.assert_allclose(np.sum([c.force for c in ready], axis=0), np.sum([c.force for c in strong + [weak]], axis=0),
                               atol=1e-12)
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1e6), on_residual="ignore", plausibility=False)
    with_weak = model.check(disc, strong + [weak]).load_factor
    without = model.check(disc, strong).load_factor
    assert np.isfinite(with_weak) and with_weak == pytest.approx(without, rel=0.03)


def test_no_sliver_leaves_the_hook_and_areas_tile_the_parent():
    """48 elements / grid 24, 2 mm 10-vertex grains under 3–6 contacts: before slivers were merged,
    one such grain gave 7 fragments, three of 0.10–0.17 % of its area (min_fragment 0.03)."""
    rng = np.random.default_rng(1)
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1e-3), elements=48, grid=24, on_residual="ignore")
    smallest, broken = 1.0, 0
    for t in range(20):
        v = ten_gon(seed=t)
        ring = shapely.Polygon(v).exterior
        k = int(rng.integers(3, 7))
        cp = np.array([ring.interpolate(x, normalized=True).coords[0] for x in np.sort(rng.uniform(0, 1, k))])
        f = -cp / np.linalg.norm(cp, axis=1)[:, None] * rng.uniform(0.5, 2.0, (k, 1))
        vd = model.check(v, [gb.Contact(p, q) for p, q in zip(cp, f)])
        if vd.broken:
            broken += 1
            a = np.array([gb.geometry.area(x) for x in vd.fragments]) / gb.geometry.area(v)
            assert abs(a.sum() - 1.0) <= 1e-9 and len(a) >= 2
            smallest = min(smallest, a.min())
    assert broken >= 15 and smallest >= 0.03, (broken, smallest)


def test_reason_says_why_the_load_factor_is_infinite():
    model = gb.BreakageModel(MAT, elements=64, grid=24)
    two = [gb.Contact((0, 1), (0, -1.0)), gb.Contact((0, -1), (0, 1.0))]
    assert model.check(DISC, two, eps=1e-3).reason == "broken"
    assert model.check(DISC, two, eps=1e3).reason == "holds"
    assert model.check(DISC, two, eps=math.inf).reason == "unbreakable"
    assert model.check(DISC, []).reason == "too_few_contacts"
    with pytest.warns(gb.FewContactsWarning):
        vd = model.check(DISC, two[:1] + [gb.Contact((0, -1), (0, 0.0))])
    assert vd.reason == "too_few_contacts" and vd.load_factor == math.inf
    th = np.deg2rad([80, 100])                       # two close contacts: their only join chips
    p = np.column_stack([np.cos(th), np.sin(th)])
    vd = gb.BreakageModel(gb.Material(nu=0.25, eps=1.0, min_fragment=0.3), elements=64, grid=24).check(
        DISC, [gb.Contact(p[0], (0.1, -1.0)), gb.Contact(p[1], (-0.1, 1.0))])
    assert vd.reason == "only_chips" and vd.load_factor == math.inf


def test_residual_warns_or_raises_above_its_threshold_and_is_returned():
    """A net force of half the largest contact force: the stress is that of the projected loads."""
    cs = [gb.Contact((0, 1), (0, -1.0)), gb.Contact((0, -1), (0, 0.5))]
    with pytest.warns(gb.ResidualWarning, match="out of equilibrium by more than 0.05"):
        sol = gb.solve(DISC, cs, [[0.0, 0.0]], nu=0.25, elements=128)
    assert sol.residual == pytest.approx(0.5 / 1.5, rel=1e-6)
    np.testing.assert_allclose(sol.forces.sum(axis=0), 0.0, atol=1e-12)       # projected onto equilibrium
    with pytest.raises(ValueError, match="out of equilibrium .* residual 0.333"):
        gb.sub_particle_stress(DISC, cs, [[0.0, 0.0]], nu=0.25, on_residual="raise")
    with pytest.raises(ValueError, match="out of equilibrium"):
        gb.BreakageModel(MAT, elements=64, on_residual="raise").check(DISC, cs)
    with pytest.warns(gb.ResidualWarning, match="one lone contact"):          # a lone contact: residual ≥ 1
        assert gb.solve(DISC, cs[:1], [[0.0, 0.0]], nu=0.25).residual >= 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")                                         # balanced: silent
        vd = gb.BreakageModel(MAT, elements=64).check(DISC, [cs[0], gb.Contact((0, -1), (0, 1.0))])
    assert vd.residual < 1e-9


def test_pose_body_frame_shape_cache_and_world_frame_results():
    v = ten_gon(size=2.0, seed=3)
    body = [gb.Contact(p, -0.8 * p / np.linalg.norm(p)) for p in (v[0], v[5])]
    model = gb.BreakageModel(MAT, elements=48, grid=24)
    ref = model.check(v, body, eps=0.2)
    assert ref.broken
    for position, angle in (((3.0, -1.0), 0.7), ((1e3, 2e3), -2.0)):
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        world = [gb.Contact(np.asarray(c.point) @ R.T + position, np.asarray(c.force) @ R.T) for c in body]
        vd = model.check(v, world, eps=0.2, pose=(position, angle))
        assert vd.load_factor == pytest.approx(ref.load_factor, rel=1e-9)
        parent = shapely.Polygon(v @ R.T + position)
        assert sum(shapely.Polygon(f).area for f in vd.fragments) == pytest.approx(parent.area, rel=1e-9, abs=0)
        assert all(shapely.Polygon(f).difference(parent).area < 1e-9 * parent.area for f in vd.fragments)
        np.testing.assert_allclose(vd.connection_points, ref.connection_points @ R.T + position, atol=1e-9)
        np.testing.assert_allclose(sorted(c.force for c in vd.contacts), sorted(c.force for c in world), atol=1e-12)
    assert len(model.shapes.shapes) == 1                                    # one grain, one operator


def test_world_frame_vertices_of_one_grain_warn():
    v = ten_gon(size=2.0, seed=4)
    model = gb.BreakageModel(MAT, elements=24, grid=10)
    with pytest.warns(gb.ShapeCacheWarning, match="pose="):
        for k in range(SAME_GRAIN):
            a = 0.1 * k
            R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            w = v @ R.T
            model.check(w, [gb.Contact(w[0], -w[0]), gb.Contact(w[5], -w[5])], eps=100.0)


def test_check_uses_material_strength_without_scatter():
    mat = gb.Material(nu=0.25, eps=1.0, b=0.5, d_ref=2.0, weibull_m=3.0, d_min=0.5)
    model = gb.BreakageModel(mat, elements=64, grid=24)
    two = lambda r: [gb.Contact((0, r), (0, -r)), gb.Contact((0, -r), (0, r))]     # same stress at any size
    big, small = model.check(DISC, two(1.0)), model.check(0.5 * DISC, two(0.5))
    assert small.load_factor / big.load_factor == pytest.approx(2.0 ** 0.5, rel=1e-6)   # ε ∝ d^-b
    assert model.check(0.2 * DISC, two(0.2)).reason == "unbreakable"                  # d = 0.4 < d_min


def test_default_contact_width_is_physical_not_numerical():
    """A contact without width is spread over Material.contact_width × d_eq at any element count, so
    the load — and the stress it makes — does not change with the resolution (the old default, two
    element lengths, made the load 16× narrower from 32 to 512 elements)."""
    cs = [gb.Contact((0, 1), (0, -1.0)), gb.Contact((0, -1), (0, 1.0))]
    d_eq = gb.geometry.equivalent_diameter(DISC)
    exact = michell_spread(np.zeros((1, 2)), [np.pi / 2, -np.pi / 2], [(0, -1.0), (0, 1.0)], 1.0, 0.1 * d_eq)[0]
    for n in (32, 128, 512):
        a = gb.bem.Analysis(DISC, cs, 0.25, elements=n)
        np.testing.assert_allclose(a.intervals[:, 1] - a.intervals[:, 0], 0.1 * d_eq, rtol=1e-12)
        share = gb.bem.overlap_shares(a.op.mesh, a.intervals)             # (contacts, elements)
        Lh = 0.5 * a.op.mesh.lengths
        for k, c in enumerate(cs):                                         # each load is its force
            sel = share[k] > 0
            np.testing.assert_allclose((Lh[sel, None] * (a.t[sel, 0] + a.t[sel, 1])).sum(axis=0), c.force,
                                       atol=1e-12)
        centre = gb.sub_particle_stress(DISC, cs, [[0.0, 0.0]], 0.25, elements=n)[0]
        assert np.abs(centre - exact).max() < (0.02 if n == 32 else 0.002) * abs(exact[1]), (n, centre, exact)
    wide = gb.bem.Analysis(DISC, cs, 0.25, elements=64, contact_width=0.2)
    np.testing.assert_allclose(wide.intervals[:, 1] - wide.intervals[:, 0], 0.2 * d_eq, rtol=1e-12)


def test_degenerate_and_far_away_grains():
    m = gb.BreakageModel(MAT, elements=48, grid=24)
    with pytest.raises(ValueError, match="too thin"):
        m.check([[0, 0], [2, 0], [1, 1e-4]], [gb.Contact((0.5, 0), (0, 1)), gb.Contact((1, 1e-4), (0, -1))])
    d = gb.disc_polygon(1.0, 64)
    two = lambda o: [gb.Contact(d[16] + o, -d[16]), gb.Contact(d[48] + o, -d[48])]
    ref = m.check(d, two(0.0), eps=1e-3)
    for offset in (1e8, 1e12):                 # was ZeroDivisionError, then one fragment with 2.6e-5 lost
        vd = m.check(d + offset, two(offset), eps=1e-3)
        assert len(vd.fragments) == len(ref.fragments) == 2
        # the tiling is exact about the grain's centre; cut points returned at the offset are rounded
        # to its spacing (1.5e-8 at 1e8, 1.2e-4 at 1e12): the area to that precision
        tol = 4 * np.spacing(offset) * 2 * np.pi / gb.geometry.area(d)
        assert vd.load_factor == pytest.approx(ref.load_factor, rel=max(10 * tol, 1e-9))
        assert sum(gb.geometry.area(f) for f in vd.fragments) == pytest.approx(gb.geometry.area(d + offset), rel=tol, abs=0)
    g = gb.disc_polygon(0.5e-3, 10)
    assert gb.geometry.area(g + 10.0) == pytest.approx(gb.geometry.area(g), rel=1e-11, abs=0)   # was 3.7e-8 off
    for bad, name in ((dict(elements=3), "elements"), (dict(elements=0), "elements"),
                      (dict(elements=2.5), "elements"), (dict(grid=4), "grid"), (dict(on_residual="x"), "on_residual")):
        with pytest.raises((ValueError, TypeError), match=name):
            gb.BreakageModel(MAT, **bad)
    with pytest.raises(TypeError, match="pose"):
        m.check(d, two(0.0), pose=(1.0, 2.0, 3.0))
    # a point-like fixed support: spread over bem.MIN_WIDTH × d_eq (1e-6 wide took 72 s to mesh, 1e-9
    # ran out of memory), so any narrower width gives the same verdict
    lf = [m.check(d, [gb.Contact((0, 1), (0, -1.0), width=w), gb.Contact((0, -1), fixed=True, width=w)],
                  eps=0.1).load_factor for w in (1e-9, 1e-6, 1e-3)]
    assert lf[0] == lf[1] == lf[2]



def test_outlines_that_are_no_polygon_are_refused_in_words_before_any_warning():
    """With the plausibility warnings on (the default), a degenerate outline was a ZeroDivisionError
    of the warnings (their stress scale divides by d_eq) or an empty-sequence error: the check now
    validates first."""
    m = gb.BreakageModel(MAT)
    two = [gb.Contact((0.5, 0.0), (0.0, 1.0)), gb.Contact((0.5, 1.0), (0.0, -1.0))]
    for v, words in (([[0, 0], [1, 0], [2, 0]], "not a simple polygon"),
                     ([[0, 0], [1, 1], [1, 0], [0, 1]], "not a simple polygon"),
                     ([[0, 0], [1, 0]], "at least three distinct vertices"),
                     (np.zeros((4, 3)), r"\(n, 2\) array")):
        with pytest.raises(ValueError, match=words):
            m.check(v, two)
    assert gb.plausibility.input_warnings([[0, 0], [1, 0], [2, 0]], two, MAT, emit=False) == []


def test_a_check_is_the_same_at_any_scale_of_the_forces():
    """ψ is homogeneous of degree one in the loads, and the check runs at forces of order one: the
    same contacts scaled by 1e-200 ... 1e200 give the load factor divided by the scale (to
    round-off), ψ and the join levels times it, the same fragments (1e-200 N stopped on an empty
    array, 1e200 N overflowed ψ²)."""
    m = gb.BreakageModel(MAT, keep_landscape=True)
    d = gb.disc_polygon(1.0, 64)
    cs = lambda k: [gb.Contact(d[16], -k * d[16]), gb.Contact(d[48], -k * d[48]), gb.Contact(d[0], (-0.2 * k, 0.1 * k))]
    ref = m.check(d, cs(1.0), eps=0.01)
    assert ref.broken and len(ref.fragments) >= 2
    for k in (1e-200, 1e-30, 3.0, 1e30, 1e200):
        vd = m.check(d, cs(k), eps=0.01 * k)
        assert (vd.broken, vd.reason, len(vd.fragments)) == (ref.broken, ref.reason, len(ref.fragments))
        assert vd.load_factor == pytest.approx(ref.load_factor, rel=1e-12)
        np.testing.assert_allclose(vd.join_levels, k * ref.join_levels, rtol=1e-12)
        np.testing.assert_allclose(vd.landscape.psi, k * ref.landscape.psi, rtol=1e-12,
                                   atol=1e-12 * k * ref.landscape.psi.max())
        assert vd.landscape.eps == 0.01 * k
        for a, b in zip(vd.fragments, ref.fragments):
            np.testing.assert_allclose(a, b, atol=1e-12)
        held = m.check(d, cs(k), eps=1e3 * k)
        assert not held.broken and held.load_factor == pytest.approx(1e5 * ref.load_factor, rel=1e-12)

def test_stress_points_at_the_boundary_are_evaluated_there():
    """Uniform tension 1 of a square: points 1e-9 to 1e-13 of its size from an edge gave up to 1.7e4."""
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]])
    cs = [gb.Contact((1, 0), (2, 0), width=1.999), gb.Contact((-1, 0), (-2, 0), width=1.999)]
    pts = np.array([[1 - 10.0 ** -k, 0.3] for k in range(7, 14)] + [[0.2, 1 - 1e-12]])
    s = gb.sub_particle_stress(sq, cs, pts, 0.25, elements=128)
    np.testing.assert_allclose(s[:, 0], 1.0, atol=3e-3)
    assert np.abs(s[:, 1:]).max() < 3e-3


def test_public_names_the_readme_uses():
    assert {"disc_polygon", "replacement", "contacts", "solve", "GranbreakWarning"} <= set(gb.__all__)
    assert gb.disc_polygon is gb.geometry.disc_polygon and gb.geometry.area_diameter(np.pi) == 2.0


def test_penalty_dem_example_runs_and_breaks_a_grain_conserving_area(capsys):
    """docs/penalty_dem.py (public names only): the stack carries the plate until one grain breaks,
    near the Brazilian estimate π σ_t r t = 15.7 N of its 2 mm, 5 MPa grains, with the area kept."""
    import pathlib
    import runpy
    path = pathlib.Path(__file__).parent.parent / "docs" / "penalty_dem.py"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gb.GranbreakWarning)
        runpy.run_path(str(path), run_name="__main__")
    lines = [line.split() for line in capsys.readouterr().out.splitlines() if line.startswith("stage")]
    broke = [row for row in lines if int(row[row.index("broken") + 1]) > 0]
    assert broke, lines
    force = float(broke[0][row_index(broke[0], "force")])
    assert 5.0 < force < 40.0, force
    assert max(float(row[-1]) for row in lines) < 1e-12                     # area error


def row_index(row, word):
    return row.index(word) + 1


def test_check_warns_of_inputs_that_pass_and_still_mislead():
    """model.check runs granbreak.plausibility on its input: flipped forces (every contact pulling),
    the default 1 m thickness on a millimetre grain; plausibility=False silences it."""
    v = ten_gon()
    push = squeeze(v, 0.0)
    mat = gb.Material(nu=0.25, eps=1e6, thickness=1e-3)
    with pytest.warns(gb.PullingContactWarning, match="2 of 2 contact forces point out of the grain"):
        gb.BreakageModel(mat, elements=48, grid=24).check(v, [gb.Contact(c.point, -np.asarray(c.force)) for c in push])
    with pytest.warns(gb.ThicknessWarning, match="default 1 m"):
        gb.BreakageModel(gb.Material(nu=0.25, eps=1e6), elements=48, grid=24).check(v, push)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gb.BreakageModel(gb.Material(nu=0.25, eps=1e6), elements=48, grid=24, plausibility=False).check(v, push)
        gb.BreakageModel(mat, elements=48, grid=24).check(v, push)


def test_narrow_contacts_widen_into_the_room_left_whatever_their_order():
    """A contact narrower than the floor MIN_WIDTH x d_eq is widened into the room its neighbours
    leave. That room came from the neighbours of other contacts unless the list was in arc order (a
    harvested grain rolled to start at a contact's vertex: "contact 6 overlaps contact 7", raised from
    inside a check), and two narrow neighbours each took all the room between them. Three narrow
    contacts a quarter of the floor apart between two wide ones, four times round a disc: each gets
    a quarter of the floor, in any order, and no two overlap."""
    disc = gb.disc_polygon(1.0, 256)
    bd = gb.geometry.Boundary(disc)
    d_eq = gb.geometry.equivalent_diameter(disc)
    floor = gb.bem.operator.MIN_WIDTH * d_eq
    gap, wide = 0.25 * floor, 0.3
    cs = []
    for g in range(4):
        s0 = g * bd.perimeter / 4 + 0.1          # the first wide contact's interval wraps round arc 0
        for s, w in ((s0 - 2 * gap - wide / 2, wide), (s0 - gap, 1e-9), (s0, 1e-9), (s0 + gap, 1e-9),
                     (s0 + 2 * gap + wide / 2, wide)):
            p = bd.point(np.array([s % bd.perimeter]))[0]
            cs.append(gb.Contact(tuple(p), tuple(-p), w))
    ref = gb.bem.contact_intervals(bd, cs, 0.1, d_eq)
    width = ref[:, 1] - ref[:, 0]
    np.testing.assert_allclose(width[np.arange(20) % 5 % 4 != 0], gap, rtol=1e-6)
    np.testing.assert_allclose(width[np.arange(20) % 5 % 4 == 0], wide, rtol=1e-9)
    for seed in range(10):
        perm = np.random.default_rng(seed).permutation(len(cs))
        got = gb.bem.contact_intervals(bd, [cs[k] for k in perm], 0.1, d_eq)
        np.testing.assert_allclose(got, ref[perm], rtol=0, atol=1e-12)


def test_a_harvested_grain_starting_at_a_contact_checks_as_from_any_other_vertex():
    """tests/data/contact_at_start_vertex.json: a harvested grain of 32 contacts, several narrower than
    the floor and touching their neighbours, rolled so that its first vertex carries a contact. Its
    check raised "contact 6 overlaps contact 7"; it now gives the load factor of the unrolled grain."""
    case = json.loads((Path(__file__).parent / "data" / "contact_at_start_vertex.json").read_text())
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01), elements=64,
                             grid=16, refine=None, on_residual="ignore", plausibility=False)
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    lf = [model.check(np.roll(v, k, axis=0), cs, case["eps"]).load_factor for k in (0, 15, 1)]
    assert lf[0] == pytest.approx(lf[1], rel=1e-6) and lf[0] == pytest.approx(lf[2], rel=1e-6)
