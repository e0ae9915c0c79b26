import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings, strategies as st

import granbreak as gb
from granbreak.testing import (michell)

R = 1.0
DISC = gb.geometry.disc_polygon(R, 2048)
MAT = gb.Material(nu=0.25, eps=1.0)


def diametric(P=1.0, w=0.02):
    return [gb.Contact((0, R), (0, -P), width=w), gb.Contact((0, -R), (0, P), width=w)]


@pytest.fixture(scope="module")
def model():
    return gb.BreakageModel(MAT, elements=200, grid=40)


def test_diametric_load_factor_connection_point_and_halves(model):
    P = 3.0
    vd = model.check(DISC, diametric(P))
    centre = michell(np.zeros((1, 2)), np.array([[0, R], [0, -R]]), np.array([[0, -P], [0, P]]), R)
    expected = MAT.eps / gb.psi(centre, MAT.nu)[0]
    assert vd.load_factor == pytest.approx(expected, rel=0.01)
    assert vd.broken and vd.residual < 1e-9
    assert np.linalg.norm(vd.connection_points[0]) < 0.01 * R
    assert len(vd.fragments) == 2
    areas = np.array([gb.geometry.area(f) for f in vd.fragments])
    np.testing.assert_allclose(areas.sum(), gb.geometry.area(DISC), rtol=1e-9)
    np.testing.assert_allclose(areas / areas.sum(), 0.5, atol=0.02)
    cut = np.vstack(vd.lines[0])                        # the line joining the contacts, as drawn
    direction = np.linalg.svd(cut - cut.mean(axis=0))[2][0]
    assert np.degrees(np.arccos(min(abs(direction[1]), 1.0))) < 2.0
    assert np.abs(cut[:, 0]).max() < 0.02 * R
    for f in vd.fragments:
        assert shapely.Polygon(f).is_valid and gb.geometry.signed_area(f) > 0


def test_load_scaling_and_rigid_motion(model):
    base = model.check(DISC, diametric(1.0))
    k = 2.5
    assert model.check(DISC, diametric(k)).load_factor == pytest.approx(base.load_factor / k, rel=1e-9)
    th = 0.7
    Q = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    shift = np.array([3.0, -1.0])
    moved = [gb.Contact(np.asarray(c.point) @ Q.T + shift, np.asarray(c.force) @ Q.T, width=c.width)
             for c in diametric(1.0)]
    vd = model.check(DISC @ Q.T + shift, moved)
    assert vd.load_factor == pytest.approx(base.load_factor, rel=0.01)   # up to the sample grid
    np.testing.assert_allclose(vd.connection_points[0], shift, atol=0.01 * R)


def test_elastic_modulus_never_enters_and_thickness_scales():
    thick = gb.BreakageModel(gb.Material(nu=0.25, eps=1.0, thickness=2.0), elements=128)
    thin = gb.BreakageModel(MAT, elements=128)
    assert thick.check(DISC, diametric()).load_factor == pytest.approx(2 * thin.check(DISC, diametric()).load_factor,
                                                                         rel=1e-9)


def test_lambda_adds_lines_never_removes():
    cs = gb.lab.disc.configuration("5-90-60")
    counts = []
    for lam in (1.0, 0.9, 0.75, 0.5):
        vd = gb.BreakageModel(gb.Material(nu=0.25, eps=1.0, lam=lam), elements=200, grid=36).check(DISC, cs)
        counts.append(len(vd.lines))
        levels = vd.join_levels
        assert np.all(levels >= lam * levels[0] - 1e-12)
    assert counts == sorted(counts) and counts[0] >= 1 and counts[-1] > counts[0]


def test_critical_force_grows_with_coordination_number():
    mat = gb.Material.from_brazilian(0.25, radius=R, force=1.0)
    f = {n: gb.lab.disc.critical_force(n, mat, elements=200, grid=36) for n in ("2", "3-120", "4-90", "5-90-60", "6-60")}
    assert f["2"] == pytest.approx(1.0, rel=0.02)              # calibrated on it
    vals = list(f.values())
    assert all(b > a for a, b in zip(vals, vals[1:])), f


def test_no_contacts_or_zero_forces_is_not_broken(model):
    for cs in ([], [gb.Contact((0, R), (0, 0)), gb.Contact((0, -R), (0, 0))]):
        vd = model.check(DISC, cs)
        assert not vd.broken and vd.load_factor == np.inf and vd.fragments == []


def test_close_contacts_make_a_chip_not_a_break():
    th = np.deg2rad([80, 100])
    pts = np.column_stack([np.cos(th), np.sin(th)])
    cs = [gb.Contact(pts[0], -pts[0]), gb.Contact(pts[1], -pts[1]), gb.Contact((0, -1), -(pts[0] + pts[1]) * -1)]
    cs[-1] = gb.Contact((0, -R), tuple(-(np.asarray(cs[0].force) + np.asarray(cs[1].force))))
    vd = gb.BreakageModel(gb.Material(nu=0.25, eps=1.0, min_fragment=0.05), elements=128).check(DISC, cs)
    for line in vd.lines:            # whatever breaks, no cut leaves a sliver between the two close contacts
        assert gb.fragments.smallest_piece(DISC, line) >= 0.05


def random_polygon(draw, convex):
    n = draw(st.integers(5, 10))
    ang = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=n, max_size=n, unique=True))))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
    if gaps.min() < 0.15 or gaps.max() > 0.9 * np.pi:        # keep the star polygon simple
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + ang[0]
    r = np.ones(n) if convex else np.array(draw(st.lists(st.floats(0.5, 1.0), min_size=n, max_size=n)))
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)])


@st.composite
def loaded_particle(draw):
    convex = draw(st.booleans())
    v = random_polygon(draw, convex)
    poly = shapely.Polygon(v)
    ring = poly.exterior
    k = draw(st.integers(2, 4))
    s = np.sort(np.array(draw(st.lists(st.floats(0, 1), min_size=k, max_size=k, unique=True))))
    if np.min(np.diff(np.concatenate([s, [s[0] + 1]]))) < 0.12:
        s = (s[0] + np.arange(k) / k) % 1
    cp = np.array([ring.interpolate(x, normalized=True).coords[0] for x in s])
    c = np.asarray(poly.centroid.coords[0])
    mags = np.array(draw(st.lists(st.floats(0.2, 2.0), min_size=k, max_size=k)))
    forces = (c - cp) / np.linalg.norm(c - cp, axis=1)[:, None] * mags[:, None]
    return v, [gb.Contact(p, f) for p, f in zip(cp, forces)]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(loaded_particle())
def test_fragments_conserve_area_and_are_valid(case):
    v, contacts = case
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1e-6), elements=48, grid=16)
    vd = model.check(v, contacts)
    assert vd.broken or (vd.load_factor == np.inf and not vd.lines)     # unbroken only if every join is a chip
    assert vd.broken == bool(vd.fragments)
    if not vd.broken:
        return
    assert all(np.all(np.isfinite(f)) for f in vd.fragments)
    areas = np.array([gb.geometry.area(f) for f in vd.fragments])
    parent = shapely.Polygon(v).area
    assert abs(areas.sum() - parent) <= 1e-9 * parent
    assert len(vd.fragments) >= 1
    for f in vd.fragments:
        p = shapely.Polygon(f)
        assert p.is_valid and gb.geometry.signed_area(f) > 0
        assert p.area > 1e-4 * parent
        # nothing outside the parent (as the library sees it: coordinates below 1e-12 of its size are
        # 0; GEOS mis-orients the raw ring when one is 1e-237 and would report a union too large)
        flushed = shapely.Polygon(gb.geometry.flush(v, np.abs(v).max()))
        assert shapely.union(p, flushed).area <= parent * (1 + 1e-9)


def test_screening_never_changes_a_verdict():
    rng = np.random.default_rng(11)
    plain = gb.BreakageModel(gb.Material(nu=0.25, eps=1.0), elements=48, grid=20)
    screened = gb.BreakageModel(gb.Material(nu=0.25, eps=1.0), elements=48, grid=20, screen=True)
    n_screened = n_broken = 0
    for _ in range(60):
        n = rng.integers(5, 9)
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False) + ang[0] if np.diff(ang).min() < 0.3 else ang
        v = np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(0.8, 1.2, (n, 1))
        v = np.asarray(shapely.convex_hull(shapely.MultiPoint(v)).exterior.coords)[:-1]
        k = rng.choice(len(v), 3, replace=False)
        mids = 0.5 * (v[k] + v[(k + 1) % len(v)])
        forces = -mids * 10 ** rng.uniform(-1.5, 1.0, (3, 1))
        cs = [gb.Contact(p, f) for p, f in zip(mids, forces)]
        a, b = plain.check(v, cs), screened.check(v, cs)
        assert a.broken == b.broken
        if b.screened:
            n_screened += 1
            assert b.load_factor <= a.load_factor * (1 + 1e-12) and a.load_factor > 1.0
        else:
            assert b.load_factor == a.load_factor
            assert len(a.fragments) == len(b.fragments)
        n_broken += a.broken
    assert n_screened > 5 and n_broken > 5, (n_screened, n_broken)      # both branches exercised


def test_brazilian_calibration_recovers_the_measured_force_at_any_size():
    mat = gb.Material.from_brazilian(0.2, radius=0.05, thickness=0.02, force=1500.0)
    assert gb.lab.disc.critical_force("2", mat, 0.05, elements=200, grid=36) == pytest.approx(1500.0, rel=0.01)
    assert gb.lab.disc.critical_force("2", mat, 0.05, 0.04, elements=200, grid=36) == pytest.approx(3000.0, rel=0.01)
    with pytest.raises(ValueError, match="form"):
        gb.lab.disc.configuration("4-x")


def test_coordinates_spanning_many_decades_do_not_fool_geos():
    """Regression: a contact at y = 7.6e-45 once put a whole fragment outside its parent."""
    v = np.array([[0.5, 0.0], [0.7071067811865476, 0.7071067811865475], [6.123233995736766e-17, 1.0],
                  [-0.7071067811865475, 0.7071067811865476], [-1.0, 1.2246467991473532e-16],
                  [-0.7071067811865477, -0.7071067811865475], [-1.8369701987210297e-16, -1.0],
                  [0.3535533905932737, -0.35355339059327384]])
    cs = [gb.Contact((0.5, 7.642704408238102e-45), (-0.9946744962760048, 0.10306622365293172)),
          gb.Contact((0.07519812620247113, 0.9688519162618929), (-0.25973408746706594, -0.9656801767705758)),
          gb.Contact((-0.9267766952966368, 0.1767766952966371), (0.9901100338721152, -0.14029298209732044)),
          gb.Contact((-0.2783552643908025, -0.884701474331381), (0.11616198536134364, 0.9932302820378117))]
    vd = gb.BreakageModel(gb.Material(nu=0.2, eps=1e-6), elements=48, grid=16).check(v, cs)
    parent = shapely.Polygon(v)
    assert len(vd.fragments) >= 2
    for f in vd.fragments:
        assert shapely.Polygon(f).difference(parent).area < 1e-12


def test_unbreakable_grain_is_simply_not_broken():
    vd = gb.BreakageModel(MAT).check(DISC, diametric(100.0), eps=np.inf)
    assert not vd.broken and vd.load_factor == np.inf
    with pytest.raises(ValueError, match="positive"):
        gb.BreakageModel(MAT).check(DISC, diametric(1.0), eps=-1.0)


def test_split_returns_simple_pieces_when_lines_touch_at_a_point():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2.0]])
    lines = [np.array([[-0.1, 1.0], [1.0, 1.0], [1.0, 2.1]]), np.array([[1.0, 1.0], [2.1, -0.1]])]
    parts = gb.fragments.split(sq, lines)
    assert abs(sum(gb.geometry.area(p) for p in parts) - 4.0) < 1e-12
    assert all(shapely.Polygon(p).is_valid for p in parts) and len(parts) == 3


# ---- accuracy at the default resolution ---------------------------------------------------
import json
from pathlib import Path

from granbreak import testing


def relative_errors(lf, ref):
    lf, ref = np.asarray(lf), np.asarray(ref)
    both = np.isinf(lf) & np.isinf(ref)
    err = np.abs(np.where(both, 1.0, lf) / np.where(both, 1.0, ref) - 1)
    return np.where(np.isinf(lf) != np.isinf(ref), np.inf, err)


def test_load_factor_converged_at_the_default_resolution():
    """Ten seeded grains (packing, non-convex, sliver, smooth; 2-6 equilibrated contacts with widths
    of 2-25 % of d): the default resolution's load factor within 2 % of 256 elements / grid 32,
    which is within 0.3 % of 512 / 64 (benchmarks/resolution.py --verify 512/64)."""
    cases = testing.cases(10, seed=11, kinds=testing.KINDS, contacts=(2, 3, 4, 5, 6))
    fine, default = gb.BreakageModel(MAT, elements=256, grid=32), gb.BreakageModel(MAT)
    ref = [fine.check(c.vertices, c.contacts).load_factor for c in cases]
    got = [default.check(c.vertices, c.contacts).load_factor for c in cases]
    assert np.isfinite(ref).sum() >= 6         # (the others chip at every resolution)
    assert relative_errors(got, ref).max() <= 0.02


@pytest.mark.parametrize("axis", [0, 64])
def test_finely_sampled_ellipse_matches_1024_elements(axis):
    """A 256-vertex ellipse of aspect 3 compressed along its long (vertex 0) or short (vertex 64)
    axis: its vertices are not corners, so the cached mesh is uniform and the load factor is that
    of 1024 elements (measured 0.2 % long, 1.1 % short; with every vertex turning by 1° a node the
    mesh had 110 elements for 64 and the short-axis load factor was 33.8 against 0.285)."""
    v = testing.ellipse_polygon(256, 3.0, d=1.0)
    contacts = [gb.Contact(tuple(v[k]), tuple(-v[k] / np.linalg.norm(v[k])), width=0.05) for k in (axis, axis + 128)]
    ref = gb.BreakageModel(MAT, elements=1024).check(v, contacts).load_factor
    assert gb.BreakageModel(MAT).check(v, contacts).load_factor == pytest.approx(ref, rel=0.02)


def test_chip_rule_verdict_does_not_flip_with_resolution():
    """The grain whose two contacts squeeze one corner: the cut between them leaves 2.4 % of the
    area (chord), under min_fragment = 3 %, so it is a chip at every resolution (the line through
    the samples made it 3.2 % at 256 elements / grid 32, which broke it with load factor 0.12)."""
    case = json.loads((Path(__file__).parent / "data" / "chip_rule_flip.json").read_text())
    contacts = [gb.Contact(tuple(p), tuple(f)) for p, f in case["contacts"]]
    for elements, grid in ((64, 32), (256, 32), (256, 64), (None, None)):
        model = gb.BreakageModel(MAT) if elements is None else gb.BreakageModel(MAT, elements=elements, grid=grid)
        vd = model.check(case["vertices"], contacts)
        assert not vd.broken and vd.load_factor == np.inf
