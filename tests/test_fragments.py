import numpy as np
import pytest
import shapely

import granbreak as gb
from granbreak import fragments
from granbreak.fragments import smallest_piece_by_split

SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])


def star(rng, n, convex):
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
    if gaps.min() < 0.1 or gaps.max() > 0.9 * np.pi:
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + ang[0]
    r = np.ones(n) if convex else rng.uniform(0.4, 1.0, n)
    return gb.geometry.as_polygon(np.column_stack([r * np.cos(ang), r * np.sin(ang)]))


@pytest.mark.parametrize("c", [0.1, 0.37, 0.5, 0.8])
def test_a_straight_cut_of_a_square_leaves_the_closed_form_area(c):
    line = np.array([[c, -0.2], [c + 0.1, 1.2]])
    expected = min(c + 0.05, 0.95 - c)        # a trapezoid of mean width c + 0.05
    assert fragments._cut_area(SQUARE, line) == pytest.approx(expected, abs=1e-14)
    assert smallest_piece_by_split(SQUARE, line) == pytest.approx(expected, abs=1e-12)


def test_cuts_that_miss_touch_or_weave_are_left_to_the_full_split():
    assert np.isnan(fragments._cut_area(SQUARE, np.array([[-1, 2], [2, 2.0]])))              # misses
    assert np.isnan(fragments._cut_area(SQUARE, np.array([[-1, 1], [1, 1], [2, 1.0]])))      # along an edge
    assert np.isnan(fragments._cut_area(SQUARE, np.array([[0.5, -1], [0.5, 0.5]])))          # ends inside
    weave = np.array([[0.2, -1], [0.2, 2], [0.5, 2], [0.5, -1]])                            # in, out, in, out
    assert np.isnan(fragments._cut_area(SQUARE, weave))
    assert fragments.smallest_piece(SQUARE, weave) == pytest.approx(0.2, abs=1e-12)
    assert fragments.smallest_piece(SQUARE, np.array([[0.5, -1], [0.5, 0.5]])) == 0.0


@pytest.mark.parametrize("convex", [True, False])
def test_the_single_cut_walk_equals_the_shapely_split(convex):
    """Lines as the model draws them (boundary point → wiggles → boundary point, both ends pushed out)
    and arbitrary polylines, on random star polygons: the walk answers most and equals the split."""
    rng = np.random.default_rng(7 + convex)
    answered = total = 0
    for _ in range(400):
        v = star(rng, int(rng.integers(3, 12)), convex)
        b = gb.geometry.Boundary(v)
        P, Q = b.point(rng.uniform(0, b.perimeter)), b.point(rng.uniform(0, b.perimeter))
        wiggle = [P + (Q - P) * k / 4 + rng.normal(0, 0.05, 2) for k in (1, 2, 3)]
        for line in (fragments.extend(np.vstack([P, *wiggle, Q]), 0.05), rng.uniform(-1.3, 1.3, (5, 2))):
            fast = fragments._cut_area(v, line)
            total += 1
            if np.isfinite(fast):
                answered += 1
                assert fast == pytest.approx(smallest_piece_by_split(v, line), abs=1e-10)
    assert answered > 0.25 * total


def test_cuts_through_polygon_corners_are_walked():
    """DEM contacts sit on grain corners: cuts from corner to corner or to an edge point."""
    corner_to_edge = fragments.extend(np.array([[0.0, 0.0], [1.0, 0.5]]), 0.1)
    assert fragments._cut_area(SQUARE, corner_to_edge) == pytest.approx(0.25, abs=1e-14)
    diagonal = fragments.extend(np.array([[0.0, 0.0], [0.4, 0.6], [1.0, 1.0]]), 0.1)
    assert fragments._cut_area(SQUARE, diagonal) == pytest.approx(0.5 - 0.1, abs=1e-14)
    rng = np.random.default_rng(5)
    answered = 0
    for _ in range(300):
        v = star(rng, int(rng.integers(4, 10)), convex=bool(rng.integers(2)))
        P = v[rng.integers(len(v))]
        b = gb.geometry.Boundary(v)
        Q = v[rng.integers(len(v))] if rng.integers(2) else b.point(rng.uniform(0, b.perimeter))[0]
        if np.linalg.norm(Q - P) < 0.1:
            continue
        line = fragments.extend(np.vstack([P, 0.5 * (P + Q) + rng.normal(0, 0.03, 2), Q]), 0.05)
        fast = fragments._cut_area(v, line)
        if np.isfinite(fast):
            answered += 1
            assert fast == pytest.approx(smallest_piece_by_split(v, line), abs=1e-10)
    assert answered > 100


def test_douglas_peucker_equals_geos():
    rng = np.random.default_rng(2)
    for _ in range(200):
        line = np.cumsum(rng.normal(size=(int(rng.integers(3, 40)), 2)), axis=0)
        tol = float(rng.uniform(0.05, 2.0))
        ref = np.asarray(shapely.simplify(shapely.LineString(line), tol, preserve_topology=False).coords)
        np.testing.assert_array_equal(fragments.simplify(line, tol), ref)


def test_smooth_keeps_ends_and_straight_lines_and_damps_wiggles_below_its_width():
    """`fragments.smooth`: the ends stay, a straight polyline stays on its line, a wiggle of wavelength
    `width` keeps under 2 % of its amplitude (a Gaussian of σ = width/2: exp(-π²/2) = 0.7 %, sampled
    every width/4), one of ten widths over 80 %, and a circular arc of radius R moves by about σ²/(2R)."""
    rng = np.random.default_rng(4)
    straight = np.array([0.0, 0.0]) + np.sort(rng.uniform(0, 3, 12))[:, None] * np.array([0.6, 0.8])
    out = fragments.smooth(straight, 0.1)
    np.testing.assert_allclose(out[[0, -1]], straight[[0, -1]])
    np.testing.assert_allclose(out[:, 0] * 0.8 - out[:, 1] * 0.6, 0.0, atol=1e-12)
    x = np.linspace(0.0, 4.0, 801)
    for wavelength, lo, hi in ((0.1, 0.0, 0.02), (1.0, 0.8, 1.0)):
        line = np.column_stack([x, 0.01 * np.sin(2 * np.pi * x / wavelength)])
        out = fragments.smooth(line, 0.1)
        inner = (out[:, 0] > 1.0) & (out[:, 0] < 3.0)
        assert lo <= np.abs(out[inner, 1]).max() / 0.01 <= hi
        np.testing.assert_allclose(out[[0, -1]], line[[0, -1]])
    R, width = 1.0, 0.05
    arc = R * np.column_stack([np.cos(np.linspace(0, 2, 400)), np.sin(np.linspace(0, 2, 400))])
    r = np.hypot(*fragments.smooth(arc, width).T)[50:-50]
    assert np.allclose(R - r, (width / 2) ** 2 / (2 * R), rtol=0.05)
    short = np.array([[0.0, 0.0], [0.05, 0.02], [0.1, 0.0]])
    np.testing.assert_array_equal(fragments.smooth(short, 0.1), short)


def test_crushing_run_fragment_with_a_needle_piece():
    """A fragment from a crushing run whose chip test once cut off a needle (its short side a repeated
    vertex; then broken at load factor 0.62 along the damaged layer of its loaded face, which now only
    chips): the check completes with one verdict at every resolution, and broken at 0.1 of the
    threshold, the fragments tile the grain."""
    import json
    from pathlib import Path
    import granbreak as gb
    from granbreak.dem import scenario
    from granbreak.dem.protocol.oedometer import make_material
    case = json.loads((Path(__file__).parent / "data" / "needle_split.json").read_text())
    mat = make_material(scenario.load("comminution"))
    contacts = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    v = np.array(case["vertices"])
    reasons = {gb.BreakageModel(mat, elements=e, grid=g).check(v, contacts, case["eps"]).reason
               for e, g in ((128, 24), (192, 32), (512, 64))}
    assert reasons == {"only_chips"}
    verdict = gb.BreakageModel(mat, elements=128, grid=24).check(v, contacts, 1e-3 * case["eps"])
    if verdict.broken:
        total = sum(gb.geometry.area(f) for f in verdict.fragments)
        assert len(verdict.fragments) >= 2 and total == pytest.approx(gb.geometry.area(v), rel=1e-9, abs=0)


def test_default_run_fragment_with_a_spike_on_a_clockwise_fold():
    """The default run's one rejected breakage, replayed from its cases.json: the check's fragments
    are simple polygons (as the DEM validates them) and tile the grain."""
    import json
    from pathlib import Path
    import granbreak as gb
    from granbreak.dem import scenario
    from granbreak.dem.protocol.oedometer import make_material
    case = json.loads((Path(__file__).parent / "data" / "fold_spike.json").read_text())
    sc = scenario.load("oedometer")
    contacts = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    v = np.array(case["vertices"])
    verdict = gb.BreakageModel(make_material(sc), elements=sc.model.elements, grid=sc.model.grid).check(
        v, contacts, 0.5 * case["eps"])        # (its load factor at the run's threshold is 1.7 now)
    assert verdict.broken and len(verdict.fragments) == 2
    for f in verdict.fragments:
        gb.geometry.as_polygon(f, "fragment")
    assert sum(gb.geometry.area(f) for f in verdict.fragments) == pytest.approx(gb.geometry.area(v), rel=1e-9, abs=0)


def test_crushing_run_fragment_with_a_needle_tip():
    """A breakage an eps = 5 MPa oedometer run refused ("vertex 1 lies 6.84e-21 from edge 2": GEOS
    left a needle of zero area on a cut face), replayed from its cases.json: the fragments are
    simple polygons now, and tile the grain."""
    import json
    from pathlib import Path
    import granbreak as gb
    from granbreak.dem import scenario
    from granbreak.dem.protocol.oedometer import make_material
    case = json.loads((Path(__file__).parent / "data" / "needle_tip.json").read_text())[0]
    def refused(f):
        try:
            gb.geometry.as_polygon(np.array(f))
        except ValueError as err:
            return "simple polygon" in str(err)
        return False
    assert sum(map(refused, case["fragments"])) == 1     # what the run's check returned then
    sc = scenario.load("oedometer")
    contacts = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    v = np.array(case["vertices"])
    verdict = gb.BreakageModel(make_material(sc), elements=sc.model.elements, grid=sc.model.grid).check(
        v, contacts, case["eps"])
    assert verdict.broken and len(verdict.fragments) >= 2
    for f in verdict.fragments:
        gb.geometry.as_polygon(f, "fragment")
    assert sum(gb.geometry.area(f) for f in verdict.fragments) == pytest.approx(gb.geometry.area(v), rel=1e-9, abs=0)


def test_a_lobe_pinched_to_its_fragment_at_one_point_is_its_own_fragment():
    """GEOS left a cut face whose lobe touches the rest at one point ("vertex 5 lies 1.1e-20 from
    edge 7"): the DEM refused the breakage. unpinched cuts such a ring into simple rings sharing
    the vertex; the replayed check's fragments are simple polygons that tile the grain."""
    import json
    from pathlib import Path
    import granbreak as gb
    from granbreak.dem import scenario
    from granbreak.dem.protocol.oedometer import make_material
    ring = np.array([[0, 0], [1, 0], [1, 1], [0.5, 1], [0.6, 1.3], [0.4, 1.3], [0.5, 1 + 1e-21], [0, 1]])
    with pytest.raises(ValueError, match="simple polygon"):
        gb.geometry.as_polygon(ring)
    parts = fragments.unpinched(gb.geometry.ccw_ring(ring))
    assert sorted(round(gb.geometry.area(p), 12) for p in parts) == [0.03, 1.0]
    for p in parts:
        gb.geometry.as_polygon(p)
    case = json.loads((Path(__file__).parent / "data" / "pinched_lobe.json").read_text())[0]
    sc = scenario.load("oedometer")
    v = np.array(case["vertices"])
    verdict = gb.BreakageModel(make_material(sc), elements=sc.model.elements, grid=sc.model.grid).check(
        v, [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]], case["eps"])
    assert verdict.broken and len(verdict.fragments) >= 2
    for f in verdict.fragments:
        gb.geometry.as_polygon(f, "fragment")
    assert sum(gb.geometry.area(f) for f in verdict.fragments) == pytest.approx(gb.geometry.area(v), rel=1e-9, abs=0)


def test_spike_clean_up_never_drops_two_neighbouring_vertices():
    """A crushing run's refused breakage ("the fragments' areas sum to 0.99736 of the parent's"):
    a cut face's vertex 0 was a micro-spike of vertex 13 and vertex 13 a needle tip, each a
    triangle of 1e-10 of the area, and dropping both at once cut off the corner between them
    (0.26 %). Replayed with the lines the hook drew for it (recorded with the case, so that a
    change of the criterion does not change what this tests): the fragments tile the grain."""
    import json
    from pathlib import Path
    import granbreak as gb
    case = json.loads((Path(__file__).parent / "data" / "neighbour_drops.json").read_text())[0]
    v = np.array(case["vertices"])
    lines = [np.array(line) for line in case["lines"]]
    fragments = gb.fragments.split(v, lines, min_area=max(case["min_fragment"], 1e-3) * gb.geometry.area(v))
    assert len(fragments) == 3
    for f in fragments:
        gb.geometry.as_polygon(f, "fragment")
    assert sum(gb.geometry.area(f) for f in fragments) == pytest.approx(gb.geometry.area(v), rel=1e-9, abs=0)


@pytest.mark.slow
def test_a_cut_into_thousands_of_faces_merges_them_in_bounded_time_and_leaves_no_sliver():
    """A DEM run's needle (870 µm × 4 µm, d_eq 65 µm, narrower than the sample spacing): the 12 lines
    the hook drew along it cross each other into 22 000 faces, of which two hold 1 % or more of
    the area. Merged pairwise (every small face intersected with every other) the cut took tens of
    minutes and the run stood still; and slivers whose merge moved the area by 1e-12 of their own
    (tiny) union were refused and came out as fragments of 1e-9 of the grain. Replayed with the
    recorded lines: two fragments, none below min_fragment, that tile the needle to the DEM's 1e-9
    (of two vertices GEOS left within 1e-9 × the extent of each other, the one whose drop moves
    less area goes: dropping the second of one pair moved 3.4e-9 of a needle this thin, and the
    DEM refused the breakage)."""
    import json
    from pathlib import Path
    import granbreak as gb
    case = json.loads((Path(__file__).parent / "data" / "needle_many_faces.json").read_text())[0]
    v = np.array(case["vertices"])
    lines = [np.array(line) for line in case["lines"]]
    whole = gb.geometry.area(v)
    fragments = gb.fragments.split(v, lines, min_area=case["min_fragment"] * whole)
    shares = sorted(gb.geometry.area(f) / whole for f in fragments)
    assert shares == pytest.approx([0.1093, 0.8907], abs=2e-4)
    for f in fragments:
        gb.geometry.as_polygon(f, "fragment")
    assert sum(shares) == pytest.approx(1.0, abs=1e-10)


def test_slivers_between_close_lines_all_merge_whatever_their_size():
    """Six wavy lines 1e-9 × the size apart across an octagon away from the origin leave slivers of
    1e-11 of its area side by side; a merge of two of them moves the area by round-off of the
    coordinates, 1e-12 of the whole but far more than 1e-12 of their own union. Judged against that
    union they were refused and came out as nine fragments of 1e-11; judged against the whole,
    every sliver joins a piece."""
    import granbreak as gb
    x0, s = 3e-4, 1e-3
    turn = np.linspace(0, 2 * np.pi, 9)[:-1]
    v = x0 + s * np.c_[np.cos(turn), np.sin(turn)]
    y = np.linspace(-1.5 * s, 1.5 * s, 40)
    lines = [x0 + np.c_[s * (0.1 + k * 1e-9 + 1e-3 * np.sin(7 * y / s + 0.3)), y] @ np.array([[0.8, 0.6], [-0.6, 0.8]])
             for k in range(6)]
    fragments = gb.fragments.split(v, lines, min_area=0.01 * gb.geometry.area(v))
    assert len(fragments) == 2
    assert min(gb.geometry.area(f) for f in fragments) > 0.4 * gb.geometry.area(v)
    assert sum(gb.geometry.area(f) for f in fragments) == pytest.approx(gb.geometry.area(v), rel=1e-9, abs=0)


def test_a_piece_enclosed_by_merged_slivers_rejoins_the_piece_round_it():
    """A DEM grain's cut (tests/data/ring_of_slivers.json): slivers merged into the largest piece
    came to enclose a piece of 1.3 % of the area, and the largest piece kept its outline alone —
    three fragments that summed to 1.0126 of the parent. The enclosed piece rejoins the piece
    round it: two fragments, no overlap, tiling the grain to round-off."""
    import json
    from pathlib import Path
    import shapely
    import granbreak as gb
    case = json.loads((Path(__file__).parent / "data" / "ring_of_slivers.json").read_text())
    v, lines = np.array(case["vertices"]), [np.array(line) for line in case["lines"]]
    whole = gb.geometry.area(v)
    pieces = gb.fragments.split(v, lines, min_area=case["min_fragment"] * whole)
    assert len(pieces) == 2
    assert sum(gb.geometry.area(p) for p in pieces) / whole == pytest.approx(1.0, abs=1e-12)
    assert shapely.Polygon(pieces[0]).intersection(shapely.Polygon(pieces[1])).area <= 1e-12 * whole
    assert sorted(gb.geometry.area(p) / whole for p in pieces) == pytest.approx([0.0173, 0.9827], abs=1e-4)


def test_a_fragment_is_cut_through_a_neck_into_parts_that_tile_it():
    """Two squares joined by a strip 6e-5 d_eq wide: cut at the strip's root along the chord of the
    neck; the parts are simple polygons whose areas sum to the ring's exactly."""
    from test_geometry import dumbbell
    v = gb.geometry.as_polygon(dumbbell(1e-4))
    parts = fragments.unnecked(v, fragments.NECK, 0.01 * gb.geometry.area(v))
    assert sorted(round(gb.geometry.area(p), 12) for p in parts) == [1.0, 1.0001]
    for p in parts:
        gb.geometry.as_polygon(p, "part")
    assert sum(gb.geometry.area(p) for p in parts) == pytest.approx(gb.geometry.area(v), rel=1e-14, abs=0)
    wide = gb.geometry.as_polygon(dumbbell(4e-2))       # 2.5e-2 d_eq: wider than NECK, kept whole
    assert len(fragments.unnecked(wide, fragments.NECK, 0.0)) == 1


def test_a_neck_that_would_leave_a_part_below_the_smallest_fragment_is_kept():
    """A hair (a strip of 1e-4 × 0.5 on a square) is narrower than any neck, but cut off it would
    be a fragment of 5e-5 of the area: it stays on the piece."""
    hair = np.array([[0, 0], [1, 0], [1, 0.5], [1.5, 0.5], [1.5, 0.5001], [1, 0.5001], [1, 1], [0, 1]], float)
    assert len(fragments.unnecked(hair, fragments.NECK, 1e-3)) == 1
    assert len(fragments.unnecked(hair, fragments.NECK, 0.0)) == 2


def test_the_grain_held_by_a_thread_is_cut_at_the_thread():
    """A fragment of the default run whose slit ends 2.6e-3 d_eq from the opposite edge: its load
    factor converged to 0.094 only from 768 elements on (2.55 at 176 to 512). Made by a cut today,
    it is two fragments of 0.21 and 0.79 of its area, tiling it."""
    import json
    from pathlib import Path
    v = np.array(json.loads((Path(__file__).parent / "data" / "thread_grain.json").read_text())[0]["vertices"])
    whole = gb.geometry.area(v)
    parts = fragments.split(v, [], 0.01 * whole, neck=fragments.NECK)
    assert len(parts) == 1                                 # no line: nothing is cut, as before
    parts = fragments.unnecked(gb.geometry.as_polygon(v), fragments.NECK, 0.01 * whole)
    assert sorted(round(gb.geometry.area(p) / whole, 4) for p in parts) == [0.2099, 0.7901]
    assert sum(gb.geometry.area(p) for p in parts) == pytest.approx(whole, rel=1e-12, abs=0)
    for p in parts:
        gb.geometry.as_polygon(p, "part")
        assert gb.geometry.necks(p, fragments.NECK * gb.geometry.equivalent_diameter(p)) == []


def test_no_fragment_of_a_check_keeps_a_neck_it_could_be_cut_at():
    """Every fragment of the seeded suite's broken checks: none has a neck narrower than NECK × its
    d_eq whose parts would both keep min_fragment of the parent; the fragments tile the parent."""
    from granbreak.testing import suite
    material = gb.Material(nu=0.25, eps=1.0, min_fragment=0.01)
    model = gb.BreakageModel(material, plausibility=False)
    broken = 0
    for c in suite(0, 0.5):
        verdict = model.check(c.vertices, c.contacts, 0.2)
        if not verdict.broken:
            continue
        broken += 1
        whole = gb.geometry.area(c.vertices)
        assert sum(gb.geometry.area(f) for f in verdict.fragments) == pytest.approx(whole, rel=1e-9, abs=0)
        for f in verdict.fragments:
            assert len(fragments.unnecked(f, fragments.NECK, 0.01 * whole)) == 1
    assert broken >= 10


def test_a_sides_contacts_are_measured_by_their_distance_in_the_plane():
    """`Cutter.distances`: from a point to each contact's loaded arc, the closed-form distance to the
    nearest piece of the outline under the load interval — on a face, round a corner, at a narrow
    contact's point — and continuous where the point's own nearest outline point jumps between faces
    (the diagonal of a square)."""
    v = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    # arc lengths from vertex 0: bottom face 0-1, right 1-2, top 2-3, left 3-4
    intervals = [(0.2, 0.4), (1.5, 2.5), (3.3, 3.3)]      # bottom, round the top-right corner, a point on the left
    cutter = fragments.Cutter(v, None, None, None, None, intervals, np.zeros(3), 0.01)
    x = np.array([0.7, 0.3])
    d = cutter.distances([0, 1, 2], x)
    assert d == pytest.approx([np.hypot(0.3, 0.3), np.hypot(0.3, 0.2), np.hypot(0.7, 0.4)], abs=1e-12)
    for eps in (1e-9, -1e-9):                                   # across the diagonal y = x
        y = np.array([0.5 + eps, 0.5 - eps])
        assert cutter.distances([0, 1], y) == pytest.approx([np.hypot(0.1, 0.5), 0.5], abs=1e-8)


def test_distances_to_loaded_arcs_equal_shapelys_on_random_grains():
    """`Cutter.distances` against Shapely's distance to the arc the load interval covers
    (`shapely.ops.substring` of the outline), on random (non-)convex grains and intervals that
    turn corners."""
    from shapely.geometry import LineString, Point
    from shapely.ops import substring
    rng = np.random.default_rng(7)
    for trial in range(20):
        v = star(rng, int(rng.integers(5, 12)), convex=trial % 2 == 0)
        ring = LineString(np.vstack([v, v[:1]]))
        P = ring.length
        a = np.sort(rng.uniform(0, 0.8 * P, 4))
        intervals = np.column_stack([a, np.minimum(a + rng.uniform(0, 0.3 * P, 4), 0.999 * P)])
        cutter = fragments.Cutter(v, None, None, None, None, intervals, np.zeros(4), 0.01)
        for x in rng.uniform(-0.5, 0.5, (5, 2)):
            want = [substring(ring, lo, hi).distance(Point(x)) for lo, hi in intervals]
            assert cutter.distances(range(4), x) == pytest.approx(want, abs=1e-12)
