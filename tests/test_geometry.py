import numpy as np
import pytest

from granbreak import geometry
from granbreak.geometry import Boundary, mesh_boundary
from granbreak.testing import ellipse_polygon


def node_gap(mesh, points):
    """Distance from each point to the nearest mesh node."""
    return np.min(np.linalg.norm(points[:, None] - mesh.nodes[None], axis=2), axis=1)


@pytest.mark.parametrize("n,aspect,elements", [(256, 3.0, 64), (400, 1.0, 32), (128, 2.0, 128), (1000, 1.5, 100)])
def test_smooth_outline_is_resampled_uniformly(n, aspect, elements):
    """A finely sampled ellipse: no vertex is a corner, the mesh has the elements asked for, of one size."""
    mesh = mesh_boundary(Boundary(ellipse_polygon(n, aspect, d=1.0)), elements)
    assert abs(mesh.n - elements) <= 1
    L = mesh.lengths
    assert L.max() <= 1.05 * L.mean() and L.min() >= 0.9 * L.mean()


def test_polygon_corners_are_nodes_and_sides_share_the_elements():
    v = np.array([[0, 0], [3, 0], [3.5, 1], [2, 2.5], [0, 2], [-0.5, 1.0]])
    mesh = mesh_boundary(Boundary(geometry.as_polygon(v)), 60)
    assert abs(mesh.n - 60) <= 3
    assert node_gap(mesh, v).max() < 1e-12
    assert mesh.lengths.max() <= 1.5 * mesh.lengths.mean()


def test_fragment_with_a_finely_sampled_cut():
    """A pentagon whose one side is a traced cut of 40 vertices turning by a few degrees: the five real
    corners are nodes, the cut is resampled (its vertices are not all nodes), sizes stay even."""
    t = np.linspace(0, 1, 42)[1:-1]
    cut = np.column_stack([2 * t, -0.15 * np.sin(np.pi * t) + 0.005 * np.sin(40 * t)])
    corners = np.array([[2.0, 0], [2.2, 1.0], [1.0, 1.8], [-0.2, 1.0], [0.0, 0.0]])
    v = geometry.as_polygon(np.vstack([corners[-1:], cut, corners[:-1]]))
    b = Boundary(v)
    assert len(b.corners()) == 5
    mesh = mesh_boundary(b, 48)
    assert abs(mesh.n - 48) <= 3
    assert node_gap(mesh, corners).max() < 1e-12
    assert mesh.lengths.max() <= 2.0 * mesh.lengths.mean()


def test_contact_edges_are_nodes():
    b = Boundary(ellipse_polygon(256, 3.0, d=1.0))
    intervals = np.array([[0.1, 0.13], [1.5, 1.62]])
    mesh = mesh_boundary(b, 64, intervals)
    gap = np.abs(np.mod(intervals.ravel(), b.perimeter)[:, None] - mesh.s[None])
    assert gap.min(axis=1).max() < 1e-12
    assert mesh.n <= 80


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
    assert geometry.area(clean) == pytest.approx(geometry.area(ring), rel=1e-10)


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
    for got, want in zip(b.project_many(pts), b.project_many_reference(pts)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


def test_convex_flag_of_a_square_and_a_notched_square():
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    notched = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 1.0], [0.0, 2.0]])
    assert Boundary(sq).convex and not Boundary(notched).convex
