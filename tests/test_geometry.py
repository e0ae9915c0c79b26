import numpy as np
import pytest

from granbreak import geometry
from granbreak.geometry import Boundary
from granbreak.testing import ellipse_polygon, project_many_reference


def test_most_corners_keeps_the_sharpest():
    b = Boundary(ellipse_polygon(12, 2.0, d=1.0))
    turn = b.turning()
    kept = b.corners(angle=0.0, most=4)
    assert len(kept) == 4
    sharpest = np.sort(b.s_vertex[:-1][np.argsort(-turn)[:4]])
    np.testing.assert_allclose(kept, sharpest)


def test_chord_share_is_the_piece_a_chord_cuts_off():
    """On convex grains, the chord's smaller part by prefix sums equals the Shapely-sized cut,
    also from a vertex (a corner contact) and for chords along one edge (nothing cut off)."""
    from granbreak import fragments, testing
    rng = np.random.default_rng(0)
    for i in range(60):
        v = testing.grain("packing" if i % 2 else "smooth", rng)
        b = Boundary(v)
        sa, sb = rng.uniform(0, b.perimeter, 2)
        if i % 3 == 0:
            sa = b.s_vertex[rng.integers(len(v))]
        if i % 7 == 0:
            sb = sa + 1e-4 * b.perimeter
        line = fragments.extend(np.vstack([b.point([sa])[0], b.point([sb])[0]]), 0.05 * geometry.equivalent_diameter(v))
        assert b.chord_share(sa, sb) == pytest.approx(fragments.smallest_piece(v, line), abs=1e-9)


def test_cut_face_with_a_micro_spike_is_cleaned_not_refused():
    """A cut face with a micro-spike from GEOS's noding (tests/data/micro_spike_ring.json) leaves
    ccw_ring as a simple polygon that as_polygon accepts, with its area kept to 1e-10; the same ring
    given as input is refused, naming the spike."""
    import json
    from pathlib import Path
    ring = np.array(json.loads((Path(__file__).parent / "data" / "micro_spike_ring.json").read_text())["ring"])
    with pytest.raises(ValueError, match="spike"):
        geometry.as_polygon(ring)
    clean = geometry.as_polygon(geometry.ccw_ring(ring))
    assert len(clean) == len(ring) - 1
    assert geometry.area(clean) == pytest.approx(geometry.area(ring), rel=1e-10, abs=0)


@pytest.mark.parametrize("roll", range(5))
def test_two_vertices_a_rounding_error_apart_become_one_that_keeps_the_area(roll):
    """A needle 100 times longer than wide with two vertices 1.4e-11 apart at one end of its long
    edge: dropping the second moves 1e-9 of its area (the fragment would no longer tile its parent
    to the DEM's 1e-9). The pair becomes one point within 1e-8 × the extent of it that keeps the
    area to round-off, wherever the ring starts; the polygon stays simple."""
    w, d = 0.01, 1e-11
    ring = np.roll(np.array([[0, 0], [0, w], [d, w + d], [1, w], [1, 0]]), roll, axis=0)
    exact = abs(geometry.signed_area(ring))
    clean = geometry.as_polygon(ring)
    assert len(clean) == 4
    assert geometry.area(clean) / exact == pytest.approx(1.0, abs=1e-13)
    assert np.hypot(*(clean - [0, w]).T).min() < 1e-8
    assert geometry.area(geometry.ccw_ring(ring)) / exact == pytest.approx(1.0, abs=1e-13)


def test_an_elongated_grains_cut_tiles_it_to_round_off():
    """A DEM grain of aspect 8 and the line the hook cut it along (tests/data/near_pair_elongated.json):
    GEOS left the line's end 7e-13 m from an outline vertex, and dropping either moved 1.1-1.4e-9 of
    the area — the DEM refused the breakage. Now its two fragments tile it to 1e-12 and are simple."""
    import json
    from pathlib import Path
    from granbreak import fragments
    case = json.loads((Path(__file__).parent / "data" / "near_pair_elongated.json").read_text())
    v, lines = np.array(case["vertices"]), [np.array(line) for line in case["lines"]]
    pieces = fragments.split(v, lines, min_area=case["min_fragment"] * geometry.area(v))
    assert len(pieces) == 2
    assert sum(geometry.area(p) for p in pieces) / geometry.area(v) == pytest.approx(1.0, abs=1e-12)
    for p in pieces:
        geometry.as_polygon(p, "fragment")


@pytest.mark.parametrize("roll", range(7))
@pytest.mark.parametrize("off", [0.0, 1e-20, -1e-20])
def test_a_needle_of_zero_area_is_cut_off_wherever_the_ring_starts(roll, off):
    """A cut face whose outline runs out along an edge and back (a needle of zero area, its tip
    0.2 of the extent away: no micro-spike) leaves ccw_ring as the plain square, area kept, whatever
    vertex GEOS starts the ring at; as input it is refused. (Three breakages of a crushing run were
    refused for "vertex 0 lies 1e-20 from edge 1".)"""
    ring = np.array([[0, 0], [1, 0], [1, 1], [0.5, 1], [0.7, 1 + off], [0.2, 1], [0, 1]])
    ring = np.roll(ring, roll, axis=0)
    with pytest.raises(ValueError, match="simple polygon"):
        geometry.as_polygon(ring)
    clean = geometry.as_polygon(geometry.ccw_ring(ring))
    assert geometry.area(clean) == pytest.approx(1.0, rel=1e-12)
    kept = {tuple(p) for p in clean}
    assert {(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)} <= kept
    back = np.roll(clean, 1, axis=0) - clean, np.roll(clean, -1, axis=0) - clean
    assert not np.any(np.einsum("ij,ij->i", *back) > 0)          # no vertex folds back: no needle left
    # a real spike (area 0.05 of the square's) is a shape, not noise: kept
    spiky = np.array([[0, 0], [1, 0], [1, 1], [0.55, 1], [0.5, 1.5], [0.45, 1], [0, 1.0]])
    assert len(geometry.ccw_ring(spiky)) == 7


def test_area_diameter_takes_an_area_equivalent_diameter_a_polygon():
    import math
    from granbreak.geometry import area_diameter, disc_polygon, equivalent_diameter
    assert area_diameter(math.pi / 4) == pytest.approx(1.0)
    np.testing.assert_allclose(area_diameter(np.array([math.pi, 4 * math.pi])), [2, 4])
    assert equivalent_diameter(disc_polygon(1.0, 4096)) == pytest.approx(2.0, rel=1e-6)


def test_projection_onto_the_outline_equals_its_numpy_twin_and_a_square_by_hand():
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    s, d = Boundary(sq).project_many([[1.0, -0.5], [2.5, 1.5], [1.0, 1.9], [-1.0, -1.0]])
    np.testing.assert_allclose(s, [1.0, 3.5, 5.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(d, [0.5, 0.5, 0.1, np.sqrt(2.0)], atol=1e-15)
    rng = np.random.default_rng(3)
    v = ellipse_polygon(300, 2.5, d=1.0)
    pts = rng.uniform(-1.2, 1.2, size=(200, 2))
    b = Boundary(v)
    for got, want in zip(b.project_many(pts), project_many_reference(b, pts)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


def test_convex_flag_of_a_square_and_a_notched_square():
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    notched = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 1.0], [0.0, 2.0]])
    assert Boundary(sq).convex and not Boundary(notched).convex


@pytest.mark.parametrize("aspect", [1.0, 2.5, 10.0, 80.0])
def test_elongation_of_rectangles_and_ellipses_is_their_aspect(aspect):
    """An a × 1 rectangle and an ellipse of axes a, 1 (2048 vertices): elongation a, whatever the
    rotation, position, orientation and starting vertex; a regular polygon: 1."""
    rect = np.array([[0, 0], [aspect, 0], [aspect, 1], [0, 1]], float)
    t = np.linspace(0, 2 * np.pi, 2048, endpoint=False)
    ellipse = np.c_[aspect * np.cos(t), np.sin(t)]
    c, s = np.cos(0.7), np.sin(0.7)
    for v in (rect, ellipse):
        moved = np.roll(v @ np.array([[c, s], [-s, c]]) + [3e-3, -2.0], 1, axis=0)
        assert geometry.elongation(v) == pytest.approx(aspect, rel=1e-9)
        assert geometry.elongation(moved) == pytest.approx(aspect, rel=1e-9)
        assert geometry.elongation(moved[::-1]) == pytest.approx(aspect, rel=1e-9)
    assert geometry.elongation(geometry.disc_polygon(1e-3, 7)) == pytest.approx(1.0, rel=1e-9)
    with pytest.raises(ValueError, match="not a simple polygon|zero area"):
        geometry.elongation([[0, 0], [1, 0], [2, 0]])


def dumbbell(w, tail=1.0):
    """Two unit squares joined by a strip of width w and length tail."""
    h = 0.5 * w
    return np.array([[0, 0], [1, 0], [1, 0.5 - h], [1 + tail, 0.5 - h], [1 + tail, 0], [2 + tail, 0], [2 + tail, 1],
                     [1 + tail, 1], [1 + tail, 0.5 + h], [1, 0.5 + h], [1, 1], [0, 1]], float)


@pytest.mark.parametrize("roll", [0, 3, 7])
@pytest.mark.parametrize("angle", [0.0, 0.7])
def test_necks_of_a_dumbbell_are_its_strip_whatever_the_pose_and_numbering(roll, angle):
    w = 0.01
    c, s = np.cos(angle), np.sin(angle)
    v = np.roll(dumbbell(w) @ np.array([[c, s], [-s, c]]) + [3.0, -2.0], roll, axis=0)
    found = geometry.necks(v, 0.05)
    assert found and found[0][0] == pytest.approx(w, rel=1e-12)
    gap, k, j, q = found[0]
    e = np.roll(v, -1, axis=0) - v
    assert abs(e[j, 0] * (q - v[j])[1] - e[j, 1] * (q - v[j])[0]) <= 1e-12 and np.hypot(*(q - v[k])) == pytest.approx(gap, rel=1e-12)
    assert geometry.necks(v, 0.99 * w) == []


def test_a_slot_a_thin_rectangle_and_a_wedge_have_no_necks():
    """Narrow only across the outside (a slot), across a short side, or at a sharp tip: none is a
    ligament of material with its two sides far apart along the outline."""
    slot = np.array([[0, 0], [2, 0], [2, 2], [1.001, 2], [1.001, 0.3], [0.999, 0.3], [0.999, 2], [0, 2]], float)
    thin = np.array([[0, 0], [1, 0], [1, 1e-3], [0, 1e-3]], float)
    wedge = np.array([[0, 0], [1, 0], [1, 0.01], [0.05, 0.0005]], float)    # vertex 3 near the tip
    for v in (slot, thin, wedge):
        assert geometry.necks(v, 0.1) == []


def test_necks_of_a_list_are_those_of_its_array_and_a_flat_list_is_an_error():
    hair = [[0, 0], [1, 0], [1, 0.5], [1.5, 0.5], [1.5, 0.5001], [1, 0.5001], [1, 1], [0, 1]]
    assert geometry.necks(hair, 0.01)[0][0] == pytest.approx(1e-4, rel=1e-9)
    with pytest.raises(ValueError, match=r"\(n, 2\) array"):
        geometry.necks([1.0, 2.0, 3.0], 0.1)
