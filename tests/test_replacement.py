"""Fragments → rigid bodies: closed-form mass properties, momentum and energy of a split body."""
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from granbreak import replacement as rp
from granbreak.geometry import rotation, signed_area
from granbreak.records import strength


def rectangle(a, b, x0=0.0, y0=0.0):
    return np.array([[x0, y0], [x0 + a, y0], [x0 + a, y0 + b], [x0, y0 + b]])


def test_rectangle_closed_form():
    a, b = 3.0, 1.5
    area, c, j = rp.polygon_mass_properties(rectangle(a, b, 2.0, -1.0))
    assert area == pytest.approx(a * b, rel=1e-14)
    np.testing.assert_allclose(c, [2.0 + a / 2, -1.0 + b / 2], rtol=1e-14)
    assert j == pytest.approx(a * b * (a * a + b * b) / 12, rel=1e-13)


def test_triangle_closed_form_and_clockwise():
    v = np.array([[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]])
    sides = [np.sum((v[i] - v[i - 1]) ** 2) for i in range(3)]
    for poly in (v, v[::-1]):                     # CCW and CW give the same positive values
        area, c, j = rp.polygon_mass_properties(poly)
        assert area == pytest.approx(6.0, rel=1e-14)
        np.testing.assert_allclose(c, v.mean(axis=0), rtol=1e-14)
        assert j == pytest.approx(area * sum(sides) / 36, rel=1e-13, abs=0)   # m(a²+b²+c²)/36


def test_bad_polygon_raises():
    with pytest.raises(ValueError, match="zero area"):
        rp.polygon_mass_properties(np.array([[0, 0], [1, 1], [2, 2.0]]))
    with pytest.raises(ValueError, match="n>=3"):
        rp.polygon_mass_properties(np.zeros((2, 2)))


def split_rectangle():
    """A 2×1 rectangle centred at the origin cut into a triangle and a quadrilateral."""
    parent = rectangle(2.0, 1.0, -1.0, -0.5)
    frags = [np.array([[-1.0, -0.5], [0.3, -0.5], [-1.0, 0.5]]),
             np.array([[0.3, -0.5], [1.0, -0.5], [1.0, 0.5], [-1.0, 0.5]])]
    return parent, frags


def test_split_conserves_mass_momentum_energy():
    parent, frags = split_rectangle()
    rho, pos, ang, v, om = 2.5, np.array([3.0, 4.0]), 0.7, np.array([0.4, -1.2]), 2.3
    area, c, j = rp.polygon_mass_properties(parent)
    m, inertia = rho * area, rho * j
    bodies = rp.fragment_bodies(frags, rho, pos, ang, v, om)
    assert sum(b.mass for b in bodies) == pytest.approx(m, rel=1e-15)
    np.testing.assert_allclose(rp.momentum(bodies), m * v, rtol=1e-14, atol=1e-14)
    ke_parent = 0.5 * m * v @ v + 0.5 * inertia * om ** 2
    assert rp.kinetic_energy(bodies) == pytest.approx(ke_parent, rel=1e-13)
    # angular momentum about the world origin is also kept (parallel axis)
    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]
    lz = sum(b.mass * cross(b.position, b.velocity) + b.moment * b.angular_velocity for b in bodies)
    assert lz == pytest.approx(m * cross(pos, v) + inertia * om, rel=1e-13)
    # fragment bodies sit at their world centroids and keep the parent's orientation and ω
    for f, b in zip(frags, bodies):
        _, cf, _ = rp.polygon_mass_properties(f)
        r = rotation(ang) @ cf
        np.testing.assert_allclose(b.position, pos + r, rtol=1e-14)
        np.testing.assert_allclose(b.velocity, v + om * np.array([-r[1], r[0]]), rtol=1e-14)
        assert b.angle == ang and b.angular_velocity == om
        np.testing.assert_allclose(rp.polygon_mass_properties(b.vertices)[1], 0, atol=1e-15)


def test_split_of_body_with_offset_centroid():
    """parent_centroid: the body frame origin need not be the centre of mass."""
    parent, frags = split_rectangle()
    shift = np.array([0.2, -0.1])
    frags_s = [f + shift for f in frags]
    v, om = np.array([1.0, 0.0]), -1.0
    bodies = rp.fragment_bodies(frags_s, 1.0, (0, 0), 0.0, v, om, parent_centroid=shift)
    np.testing.assert_allclose(rp.momentum(bodies), 2.0 * v, rtol=1e-14, atol=1e-14)


def test_fragment_bodies_rejects_bad_input():
    with pytest.raises(ValueError, match="density"):
        rp.fragment_bodies([rectangle(1, 1)], 0.0, (0, 0), 0, (0, 0), 0)
    with pytest.raises(ValueError, match="at least one"):
        rp.fragment_bodies([], 1.0, (0, 0), 0, (0, 0), 0)


def test_strength_size_law_and_unbreakable():
    d = np.array([0.5e-3, 1e-3, 2e-3, 1e-5])
    e = strength(d, eps=1e7, b=0.5, d_ref=1e-3, d_min=1e-4)
    np.testing.assert_allclose(e[:3], 1e7 * (d[:3] / 1e-3) ** -0.5, rtol=1e-14)
    assert math.isinf(e[3])
    with pytest.raises(ValueError, match="d_ref"):
        strength(d, eps=1e7, b=0.5)
    with pytest.raises(ValueError, match="rng"):
        strength(d, eps=1e7, weibull_m=3.0)


def test_weibull_scatter_seeded_mean_one():
    d = np.full(20000, 1e-3)
    a = strength(d, 1e7, weibull_m=4.0, rng=np.random.default_rng(7))
    b = strength(d, 1e7, weibull_m=4.0, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert np.mean(a) / 1e7 == pytest.approx(1.0, abs=0.01)
    # Weibull modulus from the coefficient of variation: CV(m=4) = 0.2805
    assert np.std(a) / np.mean(a) == pytest.approx(0.2805, abs=0.01)


def test_convex_pieces_of_l_shape():
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2.0]])
    pieces = rp.convex_pieces(ell)
    assert len(pieces) == 2
    assert sum(signed_area(p) for p in pieces) == pytest.approx(3.0, rel=1e-14)
    for p in pieces:
        assert signed_area(p) > 0 and rp.is_convex(p)
    union = Polygon(pieces[0]).union(Polygon(pieces[1]))
    assert union.symmetric_difference(Polygon(ell)).area < 1e-12


def test_convex_polygon_is_one_piece():
    sq = rectangle(1, 1)[::-1]
    pieces = rp.convex_pieces(sq)
    assert len(pieces) == 1 and signed_area(pieces[0]) == pytest.approx(1.0)



@pytest.mark.parametrize("n,seed", [(8, 0), (30, 1), (90, 2)])
def test_convex_pieces_of_random_star_polygons(n, seed):
    import shapely
    rng = np.random.default_rng(seed)
    th = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = 1 + 0.4 * rng.random(n)
    v = np.column_stack([r * np.cos(th), r * np.sin(th)])[::-1]      # clockwise input
    pieces = rp.convex_pieces(v)
    area = Polygon(v).area
    assert sum(signed_area(p) for p in pieces) == pytest.approx(area, rel=1e-12, abs=0)
    assert all(signed_area(p) > 0 and rp.is_convex(p) for p in pieces)
    union = shapely.union_all([Polygon(p) for p in pieces])
    assert union.symmetric_difference(Polygon(v)).area < 1e-12 * area
    assert len(pieces) <= n - 2                                      # at most the triangles


def test_convex_hull_matches_shapely_ccw():
    import shapely
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(200, 2))
    h = rp.convex_hull(np.vstack([pts, [[0.0, 0.0]] * 3]))          # repeated interior points
    ref = shapely.convex_hull(shapely.MultiPoint(pts))
    assert signed_area(h) == pytest.approx(ref.area, rel=1e-14, abs=0)
    assert rp.is_convex(h) and signed_area(h) > 0
    assert len(h) == len(ref.exterior.coords) - 1
    # collinear points on the hull are dropped
    sq = np.array([[0, 0], [1, 0], [2, 0], [2, 2], [0, 2.0]])
    assert len(rp.convex_hull(sq)) == 4


def test_convex_cover_of_l_shape_within_tolerance():
    """L of area 3 whose hull has area 3.5: tolerance ≥ 1/6 gives the hull alone; below, the two
    exact pieces; a three-armed comb merges its two cheapest pieces first."""
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2.0]])
    one = rp.convex_cover(ell, 0.5 / 3)
    assert len(one) == 1 and signed_area(one[0]) == pytest.approx(3.5, rel=1e-14)
    two = rp.convex_cover(ell, 0.16)
    assert len(two) == 2 and sum(signed_area(p) for p in two) == pytest.approx(3.0, rel=1e-14)
    assert len(rp.convex_cover(ell, 0.0)) == 2
    # an E-shaped comb (area 7 + 2·0.1): spine 0..1 × 0..5, teeth of length 2, 1, 0.1 at y = 0, 2, 4
    comb = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 2], [2, 2], [2, 3], [1, 3], [1, 4],
                     [1.1, 4], [1.1, 5], [0, 5.0]])
    area = signed_area(comb)
    exact = rp.convex_cover(comb, 0.0)
    cover = rp.convex_cover(comb, 0.02)
    assert len(cover) < len(exact)
    excess = sum(signed_area(p) for p in cover) - area
    assert 0 <= excess <= 0.02 * area + 1e-12
    union = shapely.union_all([Polygon(p) for p in cover])
    assert union.contains(Polygon(comb).buffer(-1e-9))               # the cover holds the grain
    assert all(rp.is_convex(p) and signed_area(p) > 0 for p in cover)
    with pytest.raises(ValueError, match="tolerance"):
        rp.convex_cover(ell, -0.1)


@pytest.mark.parametrize("tol", [0.02, 0.1])
def test_convex_cover_of_random_stars_bounded_excess(tol):
    rng = np.random.default_rng(11)
    for _ in range(10):
        th = np.sort(rng.uniform(0, 2 * np.pi, 14))
        r = 1 + 0.5 * rng.random(14)
        v = np.column_stack([r * np.cos(th), r * np.sin(th)])
        area = Polygon(v).area
        cover = rp.convex_cover(v, tol)
        union = shapely.union_all([Polygon(p) for p in cover])
        assert union.area <= sum(signed_area(p) for p in cover) + 1e-12
        assert sum(signed_area(p) for p in cover) <= (1 + tol) * area * (1 + 1e-12)
        assert Polygon(v).difference(union).area < 1e-9 * area
        assert len(cover) <= len(rp.convex_pieces(v))
