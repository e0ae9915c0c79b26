import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings, strategies as st

import granbreak as gb
from granbreak.testing import michell, michell_spread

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


def test_join_weights_undo_the_weighting_of_the_join_levels():
    """join_levels are ψ at the connection points weighted by join_weights: divided by them, ψ there
    as the BEM gives it (to the saddle refinement's last quadratic step); each weight in (0, 1]."""
    cs = gb.lab.disc.configuration("5-90-60")
    mat = gb.Material(nu=0.25, eps=1.0, lam=0.5)
    vd = gb.BreakageModel(mat, elements=200, grid=36).check(DISC, cs)
    assert len(vd.join_weights) == len(vd.join_levels) >= 2
    assert np.all((vd.join_weights > 0) & (vd.join_weights <= 1))
    stress = gb.bem.Analysis(DISC, vd.contacts, mat.nu, elements=200).stress(vd.connection_points)
    np.testing.assert_allclose(vd.join_levels / vd.join_weights, gb.psi(stress, mat.nu, mat.plane), rtol=5e-3)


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
    """The grain whose two contacts squeeze one corner: the chord between them leaves 2.4 % of the area,
    under min_fragment = 3 %, so it is a chip at every resolution (the line through the samples made
    it 3.2 % at 256 elements / grid 32, which broke it with load factor 0.12; a chord from the points of
    the contacts' arcs nearest the connection point in the plane, 3 %+ at some resolutions)."""
    case = json.loads((Path(__file__).parent / "data" / "chip_rule_flip.json").read_text())
    contacts = [gb.Contact(tuple(p), tuple(f)) for p, f in case["contacts"]]
    for elements, grid in ((64, 32), (256, 32), (256, 64), (None, None), (1024, 64)):
        model = gb.BreakageModel(MAT) if elements is None else gb.BreakageModel(MAT, elements=elements, grid=grid)
        vd = model.check(case["vertices"], contacts)
        assert not vd.broken and vd.load_factor == np.inf


# ---- the contact sets a DEM hands the hook ------------------------------------------------------
R_MM = 0.5e-3
DISC_MM = gb.disc_polygon(R_MM, 256)
MAT_MM = gb.Material(nu=0.25, eps=1e6, thickness=1e-3)


def supports(k, spacing):
    """One 1 N force down at the top of a 1 mm disc, balanced by k equal radial supports spaced by
    `spacing` × perimeter round the bottom (a large grain bedded in fines)."""
    th = -np.pi / 2 + (np.arange(k) - (k - 1) / 2) * spacing * 2 * np.pi
    f = 1.0 / np.sum(np.cos(th + np.pi / 2))
    return [gb.Contact((0, R_MM), (0, -1.0))] + [
        gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (-f * np.cos(t), -f * np.sin(t))) for t in th]


def test_close_supports_stay_a_distributed_load():
    """15 supports over 29 % of the perimeter at 1.95 % spacing once chained into one point load
    (load factor 0.47, as under two opposed forces) and at 2.05 % stayed 15 (0.85): now the load
    factor changes smoothly with the spacing, and every support stays a contact."""
    model = gb.BreakageModel(MAT_MM)
    two = model.check(DISC_MM, supports(1, 0.02)).load_factor
    lf = {}
    for sp in (0.0195, 0.0199, 0.0201, 0.0205):
        vd = model.check(DISC_MM, supports(15, sp))
        assert len(vd.contacts) == 16
        lf[sp] = vd.load_factor
    assert min(lf.values()) > 1.5 * two                     # far from the point load's
    assert abs(lf[0.0201] / lf[0.0199] - 1) < 0.02           # across the old cliff at 2 %
    assert np.all(np.diff([lf[s] for s in sorted(lf)]) > 0)   # wider spread, stronger


def test_many_equal_radial_forces_load_the_disc_hydrostatically():
    """n equal radial forces round a disc tile its outline with their intervals: a uniform pressure
    p = n F/(2π R t), ψ = p √(2(1 − ν)) in plane stress everywhere: the grain breaks at ε/ψ (the
    near-uniform landscape's crush level) — 51 of them once merged into one contact, unbreakable."""
    model = gb.BreakageModel(MAT_MM)
    for n in (51, 60):
        th = 2 * np.pi * np.arange(n) / n
        vd = model.check(DISC_MM, [gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (-np.cos(t), -np.sin(t)))
                                    for t in th])
        p = n / (2 * np.pi * R_MM * MAT_MM.thickness)
        assert vd.reason != "too_few_contacts" and len(vd.contacts) == n
        assert vd.load_factor == pytest.approx(MAT_MM.eps / (p * np.sqrt(2 * (1 - MAT_MM.nu))), rel=0.02)



def test_more_contacts_than_the_criterion_takes_become_patches_over_their_arcs():
    """63-400 equal radial forces (the criterion's bit masks take 62 contacts; 63 were an error):
    neighbours are grouped into patches over the arcs their intervals covered, so the load stays the
    uniform pressure (ε/ψ within 2 % of the closed form), the patches tile the outline and carry the
    forces' sum; prepared patches prepare to themselves; a fixed support is never in a patch."""
    model = gb.BreakageModel(MAT_MM)
    P = gb.geometry.Boundary(DISC_MM).perimeter
    for n in (63, 100, 400):
        th = 2 * np.pi * np.arange(n) / n
        vd = model.check(DISC_MM, [gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (-np.cos(t), -np.sin(t)))
                                   for t in th])
        p = n / (2 * np.pi * R_MM * MAT_MM.thickness)
        assert len(vd.contacts) == gb.criterion.tree.MAX_CONTACTS
        assert sum(c.width for c in vd.contacts) == pytest.approx(P, rel=1e-9)
        assert vd.load_factor == pytest.approx(MAT_MM.eps / (p * np.sqrt(2 * (1 - MAT_MM.nu))), rel=0.02)
        cs = [gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (0.3 - np.cos(t), np.sin(3 * t))) for t in th]
        ready = gb.contacts.prepare(DISC_MM, cs)
        np.testing.assert_allclose(np.sum([c.force for c in ready], axis=0), np.sum([c.force for c in cs], axis=0),
                                   atol=1e-12 * n)
        again = gb.contacts.prepare(DISC_MM, ready)
        np.testing.assert_allclose([c.width for c in again], [c.width for c in ready], rtol=1e-12)
        np.testing.assert_allclose([c.point for c in again], [c.point for c in ready], atol=1e-15)
    top = [gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (0.0, -0.1)) for t in np.linspace(0.8, 2.3, 100)]
    fixed = [gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (0.0, 0.0), None, True) for t in (-1.9, -1.2)]
    ready = gb.contacts.prepare(DISC_MM, top + fixed)
    assert len(ready) == 62 and sum(c.fixed for c in ready) == 2
    np.testing.assert_allclose(np.sum([c.force for c in ready], axis=0), (0.0, -10.0), atol=1e-12)
    alternating = [gb.Contact((R_MM * np.cos(t), R_MM * np.sin(t)), (-np.cos(t), -np.sin(t)), None, k % 2 == 0)
                   for k, t in enumerate(2 * np.pi * np.arange(70) / 70)]
    with pytest.raises(ValueError, match="alternate between fixed supports and loads"):
        gb.contacts.prepare(DISC_MM, alternating)


def test_a_grain_bedded_in_fines_is_loaded_continuously_past_the_contact_limit():
    """1 N spread over k equal contacts on a top and a bottom arc of 92° (a large grain bedded in
    fines), k from 20 to 200 a side: the load factor changes smoothly as the count crosses the 62 the
    criterion takes (31 a side), and stays far above the two point loads' (the cushioning)."""
    model = gb.BreakageModel(MAT_MM)

    def bedded(k):
        th = np.linspace(-0.8, 0.8, k) if k > 1 else [0.0]
        return [gb.Contact((R_MM * s * np.sin(t), R_MM * s * np.cos(t)), (0.0, -s / k)) for s in (1, -1) for t in th]
    lf = {k: model.check(DISC_MM, bedded(k)).load_factor for k in (20, 31, 32, 40, 100, 200)}
    assert abs(lf[32] / lf[31] - 1) < 0.01 and abs(lf[40] / lf[31] - 1) < 0.02
    assert abs(lf[200] / lf[100] - 1) < 0.01
    assert min(lf.values()) > 1.5 * model.check(DISC_MM, bedded(1)).load_factor

def test_load_factor_is_continuous_in_the_contact_positions():
    """Every contact moved along the outline by up to 0.1 % of the perimeter: the load factor
    changes by at most 2 % (10 random moves of the 15-support disc and of four harvested grains)."""
    rng = np.random.default_rng(5)
    model = gb.BreakageModel(MAT_MM)
    rows = json.loads((Path(__file__).parent / "data" / "harvested_near_breakage.json").read_text())
    grains = [(DISC_MM, supports(15, 0.02), None)] + [
        (np.array(r["vertices"]), [gb.Contact(tuple(p), tuple(f), w) for p, f, w in r["contacts"]], r["eps"])
        for r in rows[:4]]
    mat = gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01)
    for v, cs, eps in grains:
        m = model if eps is None else gb.BreakageModel(mat, on_residual="ignore")
        b = gb.geometry.Boundary(gb.geometry.as_polygon(v))
        base = m.check(v, cs, eps)
        for _ in range(10):
            s, _ = b.project_many(np.array([c.point for c in base.contacts]))
            moved = b.point(s + rng.uniform(-1e-3, 1e-3, len(s)) * b.perimeter)
            vd = m.check(v, [gb.Contact(tuple(p), c.force, c.width) for p, c in zip(moved, base.contacts)], eps)
            assert vd.load_factor == pytest.approx(base.load_factor, rel=0.02)


def test_chip_test_has_no_switch_between_a_sides_contacts():
    """Two harvested grains whose load factor jumped under a 0.1 % move of one contact: 1.20 -> 70
    (a sliver's chord clipped a tooth of its serrated outline, and the tooth alone counted as the
    piece cut off) and 0.76 -> 6.7 (the side's contact nearest the connection point switched to one
    whose chord ran along the outline). Swept over ±0.1 % of the perimeter in 21 steps, the load
    factor now changes by at most 6 % from step to step, and stays finite."""
    case = json.loads((Path(__file__).parent / "data" / "chip_switch.json").read_text())
    model = gb.BreakageModel(gb.Material(**case["material"]), on_residual="ignore", plausibility=False)
    for r in case["sets"]:
        v = np.array(r["vertices"])
        cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in r["contacts"]]
        base = model.check(v, cs, r["eps"])
        b = gb.geometry.Boundary(gb.geometry.as_polygon(v))
        s, _ = b.project_many(np.array([c.point for c in base.contacts]))
        lf = []
        for shift in np.linspace(-1e-3, 1e-3, 21) * b.perimeter:
            moved = s.copy()
            moved[r["moved_contact"]] += shift
            lf.append(model.check(v, [gb.Contact(tuple(p), c.force, c.width)
                                      for p, c in zip(b.point(moved), base.contacts)], r["eps"]).load_factor)
        assert np.all(np.isfinite(lf)) and np.abs(np.diff(np.log(lf))).max() < 0.06


def test_a_sides_nearest_contact_does_not_jump_with_the_connection_points_outline_point():
    """A harvested grain (8 contacts, one a whole face): a join's side took as its nearest contact
    the one whose load interval lay nearest along the outline to the connection point's own nearest
    outline point, and that point jumped between two faces as the contacts moved by 0.1 % of the
    perimeter: at 176/32 the join's weight went from 1 to 0.06 and the load factor from 0.55 to
    9.0, past the refinement band (so the default verdict flipped, 0.55 broken -> 9.0 holds). A
    side now measures its contacts by their distance in the plane to the connection point, which is
    continuous: the move changes the load factor by less than 1 %, at either resolution."""
    case = json.loads((Path(__file__).parent / "data" / "side_distance_jump.json").read_text())
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    b = gb.geometry.Boundary(gb.geometry.as_polygon(v))
    for kw in ({}, dict(refine=None)):
        model = gb.BreakageModel(gb.Material(**case["material"]), on_residual="ignore", plausibility=False, **kw)
        base = model.check(v, cs, case["eps"])
        s, _ = b.project_many(np.array([c.point for c in base.contacts]))
        moved = b.point(s + np.array(case["move"]) * b.perimeter)
        vd = model.check(v, [gb.Contact(tuple(p), c.force, c.width) for p, c in zip(moved, base.contacts)], case["eps"])
        assert base.broken and vd.broken
        assert vd.load_factor == pytest.approx(base.load_factor, rel=0.01)
        assert base.load_factor == pytest.approx(0.549, abs=0.01)


def test_a_contact_whose_force_vanishes_leaves_the_load_factor_continuously():
    """A harvested grain: a contact carrying 0.13 N, 0.3 % of the largest force, abuts the largest
    contact. The unweighted projection onto equilibrium gave it 1.9 N of the grain's 10 %
    imbalance, and its join weighed in full however small its force: the load factor 0.516 down to
    1e-10 of its force, 0.299 without it. With the imbalance shared in proportion to the forces and
    each join weighed by the force behind its sides (`fragments.side_force`), the load factor goes
    to the one without the contact as its force goes to zero, and any scaling of that force moves
    it by a few per cent at most."""
    case = json.loads((Path(__file__).parent / "data" / "weak_neighbour.json").read_text())
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01),
                             on_residual="ignore", plausibility=False)
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    weak = int(np.argmin([np.hypot(*c.force) for c in cs]))
    scaled = lambda x: [c if k != weak else gb.Contact(c.point, tuple(x * np.array(c.force)), c.width)
                        for k, c in enumerate(cs)]
    absent = model.check(v, [c for k, c in enumerate(cs) if k != weak], case["eps"]).load_factor
    lf = [model.check(v, scaled(x), case["eps"]).load_factor for x in (3.0, 1.0, 0.1, 1e-3, 1e-10)]
    assert absent == pytest.approx(0.299, rel=0.02)
    assert np.all(np.abs(np.array(lf) / absent - 1) < 0.04)
    assert np.abs(np.diff(np.log(lf))).max() < 0.02


def test_load_factor_is_continuous_as_a_contact_force_goes_to_zero():
    """A DEM's contacts come and go with their forces passing through zero. Seeded grains with 3-5
    contacts, their forces out of balance by some 10 % (as a DEM hands them), and one more contact
    between two of them whose force shrinks to 1e-7 of the largest: the load factor goes to the one
    without that contact (the imbalance is shared in proportion to the forces, so a contact that
    carries nothing takes none of it; its join weighs by the force behind it)."""
    from granbreak.testing.grains import cases
    rng = np.random.default_rng(3)
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01),
                             on_residual="ignore", plausibility=False)
    checked = 0
    for case in cases(8, seed=5):
        v, cs = case.vertices, list(case.contacts)
        cs = [gb.Contact(c.point, tuple(np.array(c.force) * rng.uniform(0.9, 1.1)), c.width) for c in cs]
        b = gb.geometry.Boundary(gb.geometry.as_polygon(v))
        s, _ = b.project_many(np.array([c.point for c in cs]))
        order = np.sort(s)
        k = int(np.argmax(np.diff(np.append(order, order[0] + b.perimeter))))      # the widest gap
        spot = b.point(np.array([order[k] + 0.5 * (np.append(order, order[0] + b.perimeter)[k + 1] - order[k])]))[0]
        inward = gb.geometry.centroid(v) - spot
        fmax = max(np.hypot(*c.force) for c in cs)
        absent = model.check(v, cs).load_factor
        if not np.isfinite(absent):
            continue
        near = model.check(v, cs + [gb.Contact(tuple(spot), tuple(1e-7 * fmax * inward / np.hypot(*inward)))]).load_factor
        assert near == pytest.approx(absent, rel=1e-3), case.name
        checked += 1
    assert checked >= 5


def test_chord_side_share_keeps_a_clipped_tooth_on_its_side():
    """A comb: the chord across its teeth cuts the base off at a quarter of the area, whether it
    clips the teeth's tips or not; as the smallest piece alone, a clipped tip was 'the piece'."""
    from granbreak.fragments import chord_side_share, smallest_piece
    comb = np.array([[0, 0], [4, 0], [4, 2], [3.5, 2], [3, 1], [2.5, 2], [2, 1], [1.5, 2], [1, 1],
                     [0.5, 2], [0, 1]], dtype=float)
    total = gb.geometry.area(comb)
    below = lambda y: 4 * y / total                                   # the base up to y < 1
    for y in (0.5, 0.9):
        chord = np.array([[-1, y], [5, y]])
        assert chord_side_share(comb, chord) == pytest.approx(min(below(y), 1 - below(y)), rel=1e-9)
    clip = np.array([[-1, 1.9], [5, 1.9]])        # the tips alone: three triangles of 0.005 and
    assert total == pytest.approx(6.25)           # the flat-topped tooth's 0.1 × (0.55 + 0.5)/2
    assert smallest_piece(comb, clip) == pytest.approx(0.005 / total, rel=1e-6)
    assert chord_side_share(comb, clip) == pytest.approx((3 * 0.005 + 0.0525) / total, rel=1e-6)


def test_corner_and_face_loads_converge_and_ignore_the_numbering():
    """A custom pymunk loop's grain: one contact at a vertex (no width), one whole-face contact (1.43
    d_eq). It once gave 1.13 / 0.97 / 0.72 / 0.64 at 128 / 256 / 512 / 1024 elements, and rolling its
    vertices turned "holds" into "only_chips" (the face contact's seeds, a disc of half its width,
    covered the other contact). With contact zones round the loaded arcs: one verdict, converged."""
    c = json.loads((Path(__file__).parent / "data" / "corner_face_contact.json").read_text())
    v, pose = np.array(c["vertices"]), (np.array(c["pose"][0]), c["pose"][1])
    cs = [gb.Contact(x["point"], x["force"], x["width"]) for x in c["contacts"]]
    m = gb.Material(nu=0.2, eps=c["eps"], thickness=1e-3)
    ref = gb.BreakageModel(m, elements=1024, grid=96).check(v, cs, c["eps"], pose).load_factor
    for e, g in ((128, 24), (None, None), (512, 48)):
        model = gb.BreakageModel(m) if e is None else gb.BreakageModel(m, elements=e, grid=g)
        for roll in range(len(v)):
            vd = model.check(np.roll(v, roll, axis=0), cs, c["eps"], pose)
            assert vd.reason == "holds" and vd.load_factor == pytest.approx(ref, rel=0.01)


@pytest.mark.parametrize("n", [2, 4])
def test_narrow_contacts_are_solved_on_a_fitted_mesh(n):
    """n equal forces over 0.005 R on a disc, narrower than the cached mesh's elements: the join level
    within 0.5 % of the exact one (Michell superposed over the loaded arcs; 3.7 % and 4.1 % off on the
    cached mesh) — the saddle at the centre for n = 2, found on a fine grid of the exact ψ for n = 4."""
    from granbreak.landscape import sample_grid
    w = 0.005 * R_MM
    angles = 2 * np.pi * np.arange(n) / n + np.pi / 2
    forces = [(-np.cos(a), -np.sin(a)) for a in angles]
    cs = [gb.Contact((R_MM * np.cos(a), R_MM * np.sin(a)), f, w) for a, f in zip(angles, forces)]
    disc = gb.disc_polygon(R_MM, 2048)
    assert gb.bem.narrow(gb.bem.Operator(disc, 0.25, elements=176, eager_G=False).mesh,
                         gb.bem.contact_intervals(gb.geometry.Boundary(disc), cs, 1.0, 2 * R_MM))
    vd = gb.BreakageModel(MAT_MM).check(disc, cs)
    if n == 2:
        exact = gb.psi(michell_spread(np.zeros((1, 2)), angles, forces, R_MM, w, t=1e-3), 0.25)[0]
    else:
        grid = sample_grid(disc, 200)
        values = gb.psi(michell_spread(grid.points, angles, forces, R_MM, w, t=1e-3, m=100), 0.25)
        mask = np.zeros(len(values), dtype=np.int64)
        for k, a in enumerate(angles):
            near = np.hypot(*(grid.points - R_MM * np.array([np.cos(a), np.sin(a)])).T) <= 3 * grid.h
            mask[near & (mask == 0)] = 1 << k
        joins, _ = gb.criterion.merge_tree(values, grid.indptr, grid.indices, mask)
        exact = values[joins[0, 0]]
    assert MAT_MM.eps / vd.load_factor == pytest.approx(exact, rel=0.005)


def test_harvested_dem_contacts_converge_at_the_default_resolution():
    """24 grains near breakage (load factor 0.5-2) harvested from the default oedometer run
    (benchmarks/harvest.py: the adapter's contacts and a custom loop's raw arbiter contacts — corner
    contacts at vertices, whole-face contacts, fragments of fragments): the default resolution's load
    factor within 2 % of 512 elements / grid 64 on every one (0.6 % the largest), no verdict flipped."""
    rows = json.loads((Path(__file__).parent / "data" / "harvested_near_breakage.json").read_text())
    mat = gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01)
    fine, default = gb.BreakageModel(mat, elements=512, grid=64, on_residual="ignore"), \
        gb.BreakageModel(mat, on_residual="ignore")
    err, flips = [], 0
    for r in rows:
        v, cs = np.array(r["vertices"]), [gb.Contact(tuple(p), tuple(f), w) for p, f, w in r["contacts"]]
        a, b = default.check(v, cs, r["eps"]), fine.check(v, cs, r["eps"])
        err.append(abs(a.load_factor / b.load_factor - 1))
        flips += a.broken != b.broken
        assert a.reason == b.reason
    assert flips == 0 and max(err) <= 0.02, sorted(err)[-3:]


def test_joins_take_their_sides_in_the_refined_levels_order():
    """A harvested DEM grain whose two highest saddles swap when refined: by the samples contact 3
    joined 0 first, then {0, 3} joined 1, but the refined saddle of 0 and 1 lies higher. With the
    samples' sides the chip test saw the pair (3, 0), which chips, and the grain held at 1.105
    where 512 elements / grid 64 break it at 0.669 (a 0.1 % move of the contacts swapped the order
    and broke it at 0.655). Joins are taken in their refined levels' order, each side the contacts
    joined above it: within 2 % of converged at the default resolution, and under moves."""
    case = json.loads((Path(__file__).parent / "data" / "swapped_saddles.json").read_text())
    material = gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01)
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    model = gb.BreakageModel(material, on_residual="ignore", plausibility=False)
    fine = gb.BreakageModel(material, elements=512, grid=64, on_residual="ignore", plausibility=False)
    converged = fine.check(v, cs, case["eps"]).load_factor
    assert converged == pytest.approx(0.669, rel=0.01)
    verdict = model.check(v, cs, case["eps"])
    assert verdict.broken and verdict.load_factor == pytest.approx(converged, rel=0.02)
    b = gb.geometry.Boundary(gb.geometry.as_polygon(v))
    arc, _ = b.project_many(np.array([c.point for c in verdict.contacts]))
    rng = np.random.default_rng(0)
    for _ in range(3):
        pts = b.point(arc + rng.uniform(-1e-3, 1e-3, len(arc)) * b.perimeter)
        moved = model.check(v, [gb.Contact(tuple(p), c.force, c.width) for p, c in zip(pts, verdict.contacts)], case["eps"])
        assert moved.load_factor == pytest.approx(verdict.load_factor, rel=0.02)


def test_joins_in_level_order_are_kruskal_over_the_contacts():
    """Three contacts in a row, the saddle of 0 and 1 and that of 1 and 2 given in the samples' order
    but with the second refined higher: the joins come out in decreasing level, 1 | 2 first and then
    0 | {1, 2}; in the samples' order the sides stay as they were; a second meeting of the same two
    contacts (a zone in two parts) stays as it was."""
    from granbreak.criterion.tree import Join, in_level_order
    points = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.5, 0.5]])
    mask = np.array([1, 2, 4, 4], dtype=np.int64)                      # sample k in contact k's zone
    first = Join(0, np.array([0.5, 0.0]), 1.0, [0], [1])
    second = Join(1, np.array([1.5, 0.0]), 2.0, [0, 1], [2])
    out = in_level_order([first, second], points, mask)
    assert [(j.level, j.side_a, j.side_b) for j in out] == [(2.0, [1], [2]), (1.0, [0], [1, 2])]
    above = Join(0, np.array([0.5, 0.0]), 3.0, [0], [1])
    same = in_level_order([above, second], points, mask)
    assert [(j.side_a, j.side_b) for j in same] == [([0], [1]), ([0, 1], [2])]
    again = Join(3, np.array([1.5, 0.4]), 0.5, [1], [2])            # 1's zone meets 2 a second time
    kept = in_level_order([above, second, again], points, mask)
    assert [(j.level, j.side_a, j.side_b) for j in kept] == [(3.0, [0], [1]), (2.0, [0, 1], [2]), (0.5, [1], [2])]


def _refined_sets():
    case = json.loads((Path(__file__).parent / "data" / "refined_near_breakage.json").read_text())
    return gb.Material(**case["material"]), [(np.array(r["vertices"]), [gb.Contact(tuple(p), tuple(f), w)
                                             for p, f, w in r["contacts"]], r["eps"]) for r in case["sets"]]


def test_a_grain_near_breakage_is_decided_at_the_finer_resolution():
    """Two harvested DEM grains near breakage whose load factor at 176 elements / grid 32 alone is
    off by 65 % (breaks, where 1024/96 holds it at 1.725) and 20 %: the default model checks them
    again at 384/48 (768/64 where the two disagree; the second, a little slender at q = 2.7, with
    `bem.sliver_scale` = 1.09 times the elements), returns that verdict (marked refined, with the
    resolution it was made at), and comes within 2 % of 1024/96."""
    material, sets = _refined_sets()
    model = gb.BreakageModel(material, on_residual="ignore", plausibility=False)
    coarse = gb.BreakageModel(material, on_residual="ignore", plausibility=False, refine=None)
    fine = gb.BreakageModel(material, elements=384, grid=48, on_residual="ignore", plausibility=False)
    converged = gb.BreakageModel(material, elements=1024, grid=96, on_residual="ignore", plausibility=False)
    assert fine.refine is None and converged.refine is None          # nothing finer to refine to
    for (v, cs, eps), off in zip(sets, (0.5, 0.1)):
        ref = converged.check(v, cs, eps).load_factor
        alone = coarse.check(v, cs, eps)
        assert not alone.refined and abs(alone.load_factor / ref - 1) > off
        verdict = model.check(v, cs, eps)
        e, g = verdict.resolution           # 384/48, or 768/64 where it disagrees; a sliver's with more elements
        scale = gb.bem.sliver_scale(v)
        assert verdict.refined and (e, g) in ((round(384 * scale), 48), (round(768 * scale), 64))
        same = gb.BreakageModel(material, elements=e, grid=g, on_residual="ignore", plausibility=False)
        # (the refined check's S u without a map, float64; the plain model's float32 map: to 3e-8)
        assert verdict.load_factor == pytest.approx(same.check(v, cs, eps).load_factor, rel=1e-6)
        assert verdict.load_factor == pytest.approx(ref, rel=0.02) and verdict.broken == (ref <= 1)


def _confirmed_case():
    case = json.loads((Path(__file__).parent / "data" / "confirmed_near_breakage.json").read_text())
    contacts = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    return gb.Material(**case["material"]), np.array(case["vertices"]), contacts, case["eps"], case["converged"]


def test_a_grain_whose_two_resolutions_disagree_is_checked_a_third_time():
    """A harvested grain near breakage at 0.96 by 176/32 and 1.01 by 384/48 (4.7 % apart), 1.48 from
    768/64 to 1536/96: the default model sees the first two disagree by more than `agree` and returns
    the verdict of `confirm` (768/64), within 2 % of converged; agree=inf, confirm=None or a
    confirm_band without the refined load factor keep 384/48's."""
    material, v, cs, eps, converged = _confirmed_case()
    kw = dict(on_residual="ignore", plausibility=False)
    model = gb.BreakageModel(material, **kw)
    assert model.refine == (384, 48) and model.confirm == (768, 64) and model.agree == 0.02
    assert model.confirm_band == (0.5, 2.0)
    coarse = gb.BreakageModel(material, refine=None, **kw).check(v, cs, eps).load_factor
    fine = gb.BreakageModel(material, elements=384, grid=48, **kw).check(v, cs, eps).load_factor
    assert abs(fine / coarse - 1) > 0.02 and abs(fine / converged["1024/96"] - 1) > 0.2
    verdict = model.check(v, cs, eps)
    assert verdict.refined and not verdict.broken and verdict.resolution == (768, 64)
    # (a refined check's S u without a map, float64; the plain model's float32 map: to 3e-8)
    plain = gb.BreakageModel(material, elements=768, grid=64, **kw).check(v, cs, eps).load_factor
    assert verdict.load_factor == pytest.approx(plain, rel=1e-6)
    for ref in converged.values():
        assert verdict.load_factor == pytest.approx(ref, rel=0.02)
    for other in (dict(agree=np.inf), dict(confirm=None), dict(confirm_band=(1.1, 2.0))):
        kept = gb.BreakageModel(material, **other, **kw).check(v, cs, eps)
        assert kept.load_factor == pytest.approx(fine, rel=1e-6) and kept.resolution == (384, 48)
    far = model.check(v, cs, 10 * eps)                                          # far from breakage
    assert not far.refined and far.resolution == (176, 32)
    assert gb.BreakageModel(material, criterion="von_mises", **kw).check(v, cs, eps).resolution is None
    assert gb.BreakageModel(material, refine=None, **kw).confirm is None       # no refinement, no third check
    assert gb.BreakageModel(material, confirm=(256, 32), **kw).confirm is None  # not finer than refine


def test_a_grain_far_from_breakage_is_not_refined():
    """Outside the refinement band (load factor 5 at 176/32) the default model's verdict is that of
    176/32 alone, to the bit; inside it (its top widened by `bem.sliver_scale` on a slender grain),
    that of 384/48; refine=None never refines."""
    material, sets = _refined_sets()
    v, cs, eps = sets[1]
    coarse = gb.BreakageModel(material, on_residual="ignore", plausibility=False, refine=None)
    lf = coarse.check(v, cs, eps).load_factor
    model = gb.BreakageModel(material, on_residual="ignore", plausibility=False)
    far = model.check(v, cs, 5.0 * eps / lf)
    assert not far.refined and far.load_factor == pytest.approx(5.0, rel=1e-12)
    top = model.refine_band[1] * gb.bem.sliver_scale(v)      # 2.71: the grain is a little slender (q 2.7)
    assert top == pytest.approx(2.71, abs=0.01)
    assert model.check(v, cs, 0.97 * top * eps / lf).refined and not model.check(v, cs, 1.03 * top * eps / lf).refined
    assert not coarse.check(v, cs, eps).refined


@pytest.mark.parametrize("kw, error", [(dict(refine=(352,)), TypeError), (dict(refine=(352, 4)), ValueError),
                                       (dict(refine_band=(2.0, 0.5)), ValueError), (dict(refine_band=3), TypeError),
                                       (dict(refine=(2.5, 48)), TypeError), (dict(confirm=768), TypeError),
                                       (dict(agree=-0.1), ValueError), (dict(agree=np.nan), ValueError),
                                       (dict(agree="tight"), TypeError), (dict(confirm_band=(2, 1)), ValueError)])
def test_bad_refinement_is_refused_when_the_model_is_made(kw, error):
    with pytest.raises(error, match="refine|grid|elements|confirm|agree"):
        gb.BreakageModel(MAT_MM, **kw)


def test_a_refined_check_warns_of_the_residual_once():
    """A grain near breakage with loads out of equilibrium: one ResidualWarning for the check, not
    one for each resolution it is checked at."""
    material, sets = _refined_sets()
    v, cs, eps = sets[0]
    cs = [gb.Contact(c.point, tuple(1.3 * np.asarray(c.force)) if k == 0 else c.force, c.width) for k, c in enumerate(cs)]
    model = gb.BreakageModel(material, plausibility=False)
    with pytest.warns(gb.ResidualWarning) as caught:
        verdict = model.check(v, cs, eps)
    assert verdict.refined and sum(issubclass(w.category, gb.ResidualWarning) for w in caught) == 1


def test_a_join_between_contacts_whose_intervals_touch_cuts_nothing_at_any_start_vertex():
    """The harvested sliver of tests/data/touching_intervals.json: the join between two contacts
    whose load intervals share an end has a chord of no length, which is no cut — the same verdict
    and load factor from every start vertex (at one of 21 the chord took a direction from round-off
    and cut a 5.4 % chip: 0.150 against 0.748)."""
    case = json.loads((Path(__file__).parent / "data" / "touching_intervals.json").read_text())
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01), elements=176,
                             grid=32, refine=None, on_residual="ignore", plausibility=False)
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    lf = np.array([model.check(np.roll(v, -k, axis=0), cs, case["eps"]).load_factor for k in range(len(v))])
    assert lf.max() / lf.min() - 1 < 1e-6
    assert lf[15] == pytest.approx(0.748, abs=1e-3)


def test_joins_in_the_surface_layer_converge_with_the_skin_at_a_fixed_depth():
    """A harvested DEM grain (tests/data/surface_skin.json) two of whose contacts join in the surface
    layer: with the outline's row at SKIN spacings of each grid, finer grids sampled ever nearer the
    outline, that join rose with the grid (4.36e7 at grid 64, 4.80e7 at 96), the joins' order changed
    and the load factor went 0.74 / 0.74 / 0.86 / 1.13 at 176/32, 384/48, 768/64 and 1024/96. With
    the skin a length of the grain (`landscape.SKIN_GRID`) it converges: within 1.5 % of 0.745."""
    case = json.loads((Path(__file__).parent / "data" / "surface_skin.json").read_text())
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    material, kw = gb.Material(**case["material"]), dict(refine=None, on_residual="ignore", plausibility=False)
    lf = [gb.BreakageModel(material, elements=e, grid=g, **kw).check(v, cs, case["eps"]).load_factor
          for e, g in [(176, 32), (384, 48), (768, 64), (1024, 96)]]
    assert lf == pytest.approx([0.745] * 4, rel=0.015)


def test_a_contact_split_into_touching_pieces_keeps_its_verdict():
    """The Brazilian disc with its top contact cut into 1, 2, 3 or 5 touching pieces of the same
    pressure (each one's force radial at its middle): the same load factor to 0.2 %."""
    R, F, w = 1e-3, 100.0, 1e-4
    t = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    v = np.c_[R * np.cos(t), R * np.sin(t)]
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, thickness=1e-3), refine=None, on_residual="ignore",
                             plausibility=False)
    lf = []
    for n in (1, 2, 3, 5):
        th = np.pi / 2 - w / (2 * R) + (np.arange(n) + 0.5) * w / (R * n)
        cs = [gb.Contact((0.0, -R), (0.0, F), w)] + [
            gb.Contact((R * np.cos(a), R * np.sin(a)), (-F / n * np.cos(a), -F / n * np.sin(a)), w / n) for a in th]
        lf.append(model.check(v, cs, 3e6).load_factor)
    assert max(lf) / min(lf) - 1 < 2e-3


def test_a_sliver_near_breakage_is_refined_with_elements_along_its_outline(monkeypatch):
    """A harvested sliver (q = P²/4πA = 9.8, tips of 6° and 8°) near breakage: at 176 elements over
    its outline its load factor is 2.79, past the refinement band, where 2048 elements give 1.72 at
    grid 64 and 128 and 3072 / grid 64 1.73. The default model refines a sliver up to `sliver_scale`
    times the band's top and meshes its refined checks with elements in proportion to its outline
    (`bem.scaled_elements`: 1152 at refine's 384, more than confirm's 768, so it is not checked a third
    time): 1.67, within 4 % of 1.73 (1.71 at 1506 elements), the verdict marked with the count it used.
    The coarse check alone, or a sliver meshed as a rounded grain, stays 1.5 times off."""
    case = json.loads((Path(__file__).parent / "data" / "sliver_elements.json").read_text())
    v = np.array(case["vertices"])
    cs = [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]]
    material, kw = gb.Material(**case["material"]), dict(on_residual="ignore", plausibility=False)
    assert gb.bem.scaled_elements(v, 384) == 1152 and gb.bem.sliver_scale(v) == 3.0       # q / 2.5 = 3.92, capped
    verdict = gb.BreakageModel(material, **kw).check(v, cs, case["eps"])
    assert verdict.refined and verdict.resolution == (1152, 48)          # no third check: as many elements as confirm
    assert verdict.load_factor == pytest.approx(1.73, rel=0.04)
    assert gb.BreakageModel(material, refine=None, **kw).check(v, cs, case["eps"]).load_factor > 1.5 * 1.73
    tiny = 1e-3 * gb.geometry.Boundary(v).perimeter / 1152          # narrower than an element: a fitted mesh
    narrow = gb.BreakageModel(material, **kw).check(v, [cs[0], gb.Contact(cs[1].point, cs[1].force, tiny), *cs[2:]],
                                                    case["eps"])
    assert narrow.refined and narrow.resolution == (1152, 48)           # fitted with as many elements
    monkeypatch.setattr(gb.bem.operator, "MAX_SCALE", 1.0)      # the count asked, whatever the outline
    assert gb.BreakageModel(material, **kw).check(v, cs, case["eps"]).load_factor > 1.5 * 1.73
