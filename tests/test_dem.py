"""DEM layer: contact forces from pymunk arbiters, piston, replacement in the world, and the
oedometer_small scenario end to end at 20 grains (conservation, breakage, NCL, PSD, outputs) and
the tiny run's reproducibility."""
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from granbreak import replacement as rp
from granbreak.geometry import equivalent_diameter, rotation, signed_area
from granbreak.dem import scenario
from granbreak.dem import Oedometer, run_scenario
from granbreak.dem.engine import World


def box(a, b):
    return np.array([[-a / 2, -b / 2], [a / 2, -b / 2], [a / 2, b / 2], [-a / 2, b / 2]])


def test_resting_block_contact_is_its_weight():
    """A 2×1 block on the floor under gravity g: one merged contact, force m g up, width 2."""
    w = World(width=10.0, wall_height=5.0, friction=0.5, slop=1e-3)
    g = w.add_grain(box(2.0, 1.0), (5.0, 0.5))
    w.space.gravity = (0.0, -3.0)
    w.set_timestep(0.01, bias=0.2, damping=0.02)
    w.step(300)
    contacts = w.averaged_contacts(50)
    pts, f, wd = contacts[g.gid]
    assert len(f) == 1                                   # two points, one contact
    np.testing.assert_allclose(f[0], [0.0, 2.0 * 3.0], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(pts[0], [0.0, -0.5], atol=2e-3)
    assert wd[0] == pytest.approx(2.0, rel=1e-3)


def test_batch_body_state_matches_pymunk_bodies():
    """pymunk.batch's column order changed between 7.3 and 7.4: positions, angles and velocities
    read in one batch equal what each body says."""
    w = World(width=10.0, wall_height=8.0, friction=0.5, slop=1e-3)
    gs = [w.add_grain(box(1.0, 0.5), (2.0 + 2 * k, 1.0 + k), angle=0.3 * k, velocity=(k, -k),
                      angular_velocity=0.1 * k + 0.05) for k in range(3)]
    ids, pos, ang, vel, om = w.bodies()
    for g in gs:
        i = list(ids).index(g.body.id)
        np.testing.assert_allclose(pos[i], tuple(g.body.position), rtol=0, atol=1e-15)
        np.testing.assert_allclose([ang[i], om[i]], [g.body.angle, g.body.angular_velocity], rtol=0, atol=1e-15)
        np.testing.assert_allclose(vel[i], tuple(g.body.velocity), rtol=0, atol=1e-15)


def test_contact_forces_in_body_frame_and_newton_third_law():
    """Two blocks stacked, the upper one rotated by 90°: the force on it expressed in its frame."""
    w = World(width=10.0, wall_height=8.0, friction=0.5, slop=1e-3)
    low = w.add_grain(box(2.0, 1.0), (5.0, 0.5))
    top = w.add_grain(box(1.0, 2.0), (5.0, 1.5), angle=math.pi / 2)   # a 2-wide, 1-high block
    w.space.gravity = (0.0, -1.0)
    w.set_timestep(0.01, bias=0.2, damping=0.02)
    w.step(400)
    c = w.averaged_contacts(50)
    pts_t, f_t, _ = c[top.gid]
    # world force (0, m g) with m = 2 rotated by −90°: (m g, 0) in the top block's frame
    np.testing.assert_allclose(f_t[0], [2.0, 0.0], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(pts_t[0], [-0.5, 0.0], atol=2e-3)
    pts_l, f_l, _ = c[low.gid]
    assert len(f_l) == 2                                  # the floor and the top block
    total = f_l.sum(axis=0)                               # balances the lower block's weight
    np.testing.assert_allclose(total, [0.0, 2.0], rtol=1e-6, atol=1e-4)
    on_low_from_top = f_l[np.argmin(np.abs(f_l[:, 1] - (-2.0)))]
    np.testing.assert_allclose(on_low_from_top, [0.0, -2.0], rtol=1e-5, atol=1e-4)  # action = −reaction


def test_piston_moves_vertically_and_carries_its_stress():
    sc = scenario.load("oedometer_small").replace(
        breakage={"enabled": False, "control": False}, packing={"n_grains": 30},
        output={"progress": False})
    oed = Oedometer(sc)
    oed.build()
    w = oed.world
    x0 = w.piston.position.x
    oed.set_stage_dt(1.0)
    w.step(600, 1.0)
    oed.relax(1.0)
    assert w.piston.position.x == pytest.approx(x0, abs=1e-9)
    assert w.piston.velocity.x == pytest.approx(0.0, abs=1e-9)
    # time-averaged forces the grains exert on the piston and on the floor (walls frictionless)
    on_piston, on_static = np.zeros(2), np.zeros(2)
    n = 200
    for _ in range(n):
        w.step(1, 1.0)
        a = w.arbiters()
        f_a = a.impulse / w.dt                            # on body A; −f_a on body B
        for col, sign in ((0, 1.0), (1, -1.0)):
            on_piston += sign * f_a[a.ids[:, col] == w.piston.id].sum(axis=0) / n
            on_static += sign * f_a[a.ids[:, col] == w.space.static_body.id].sum(axis=0) / n
    assert on_piston[1] == pytest.approx(1.0 * w.width, rel=0.02)
    assert on_static[1] == pytest.approx(-1.0 * w.width, rel=0.05)


def test_replacement_in_world_conserves_mass_momentum_energy():
    from shapely.geometry import Polygon, box as sbox
    from granbreak.records import Verdict
    from fake_model import FakeBreakageModel
    sc = scenario.load("oedometer_small").replace(packing={"n_grains": 20},
                                                  output={"progress": False})
    oed = Oedometer(sc, model_factory=FakeBreakageModel)
    oed.build()
    w = oed.world
    g = max(w.grains.values(), key=lambda g: g.area)
    g.body.velocity = (0.3, -0.2)
    g.body.angular_velocity = 1.7
    m, v, om, inertia = g.body.mass, np.array(g.body.velocity), 1.7, g.body.moment
    poly = Polygon(g.vertices * oed.units.length)
    quadrant = sbox(-1, -1, 0, 0)
    frags = [np.asarray(poly.difference(quadrant).exterior.coords)[:-1],     # non-convex (an L)
             np.asarray(poly.intersection(quadrant).exterior.coords)[:-1]]
    n0, mass0 = len(w.grains), w.solid_area()
    oed.crusher.replace(oed.world, g, Verdict(broken=True, load_factor=0.5, fragments=frags), stage=0)
    assert len(w.grains) == n0 + 1
    assert w.solid_area() == pytest.approx(mass0, rel=1e-14)
    new = [x for x in w.grains.values() if x.parent == g.gid]
    assert len(new) == 2 and {len(x.shapes) > 1 for x in new} == {True, False}
    assert sum(x.body.mass for x in new) == pytest.approx(m, rel=1e-14)
    p_new = sum(x.body.mass * np.array(x.body.velocity) for x in new)
    np.testing.assert_allclose(p_new, m * v, rtol=1e-12, atol=1e-15)
    ke_new = sum(0.5 * x.body.mass * x.body.velocity.dot(x.body.velocity)
                 + 0.5 * x.body.moment * x.body.angular_velocity ** 2 for x in new)
    assert ke_new <= (0.5 * m * v @ v + 0.5 * inertia * om ** 2) * (1 + 1e-12)
    assert all(x.generation == 1 for x in new)
    ev = oed.result.events[-1]
    assert ev["parent"] == g.gid and ev["n_fragments"] == 2 and ev["generation"] == 0
    # the fragments tile the parent: no overlap between them, none created with neighbours
    world_polys = [Polygon(x.vertices @ rotation(x.body.angle).T + np.array(x.body.position))
                   for x in new]
    assert world_polys[0].intersection(world_polys[1]).area < 1e-12 * poly.area


# --- the small scenario, end to end --------------------------------------------------------------
@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """The shipped oedometer_small with its control (40 grains): final e 0.396 with breakage against
    0.408 for the control, 53 grains broken, all in the last two stages, no straight stretch of the
    grading (0.398 and 43 before grains near breakage were checked again at 384/48; 137 and 0.296
    before the moment-balanced contacts, contact zones and weighted chips). The control's figures
    are not drawn (no test reads them), the run's are."""
    from granbreak.dem.outputs import figures
    sc = scenario.load("oedometer_small")
    out = tmp_path_factory.mktemp("small")
    real = figures.write_figures

    def main_run_only(result, scenario, where, *args, **kwargs):
        if Path(where) != out / "control":
            real(result, scenario, where, *args, **kwargs)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "write_figures", main_run_only)
        res, sm, ctrl, csm = run_scenario(sc, out, progress=False)
    assert (out / "ncl.png").exists() and not (out / "control" / "ncl.png").exists()
    return dict(sc=sc, out=out, res=res, sm=sm, ctrl=ctrl, csm=csm)


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_small_conservation(small_run):
    res = small_run["res"]
    assert res.n_parents > 0, "no breakage happened"
    assert res.conservation["area_rel_error"] < 1e-9
    assert res.conservation["mass_rel_error"] < 1e-12
    assert res.conservation["momentum_rel_change"] < 1e-10
    # kinetic energy is never raised by a replacement beyond round-off (J)
    sc = small_run["sc"]
    ke_scale = sc.loading.sigma_max * sc.packing.d_large ** 2 * sc.material.thickness
    assert res.conservation["max_ke_increase"] < 1e-12 * ke_scale
    # no overlap explosion: while relaxing after replacements the grains' rms speed stays
    # below 0.2 sqrt(σ/ρ) (measured peak 2 KE / (M σ/ρ): 0.021 at 20 grains, 0.012 at 40)
    assert 0 < res.peak_ke_ratio < 0.04
    # grain count = initial + fragments − parents, stage by stage and in events.csv
    events = read_csv(small_run["out"] / "events.csv")
    assert len(events) == res.n_parents
    assert res.stages[-1].n_grains == res.n_initial + sum(int(e["n_fragments"]) for e in events) - len(events)
    ncl = read_csv(small_run["out"] / "ncl.csv")
    cum = res.n_initial
    for row in ncl:
        evs = [e for e in events if e["stage"] == row["stage"]]
        cum += sum(int(e["n_fragments"]) - 1 for e in evs)
        assert int(row["n_grains"]) == cum and int(row["n_events"]) == len(evs)
    assert res.escaped == 0 and small_run["ctrl"].escaped == 0


@pytest.mark.slow
def test_small_breakage_compresses_more_than_control(small_run):
    e_break = small_run["sm"].final_void_ratio
    e_ctrl = small_run["csm"].final_void_ratio
    assert small_run["ctrl"].n_parents == 0
    assert e_break < e_ctrl - 0.005          # (0.396 against 0.408: the runs differ only by breakage)
    # both runs started from the same packing
    assert small_run["res"].stages[0].void_ratio == pytest.approx(small_run["ctrl"].stages[0].void_ratio, abs=0.01)


@pytest.mark.slow
def test_small_psd_finer_and_ncl_decreasing(small_run):
    rows = read_csv(small_run["out"] / "psd.csv")
    stages = sorted({int(r["stage"]) for r in rows})
    first = np.array([float(r["percent_finer"]) for r in rows if int(r["stage"]) == stages[0]])
    last = np.array([float(r["percent_finer"]) for r in rows if int(r["stage"]) == stages[-1]])
    assert np.all(last >= first - 1e-9) and np.any(last > first + 1.0)
    e = np.array([float(r["void_ratio"]) for r in read_csv(small_run["out"] / "ncl.csv")])
    # monotone within a tolerance of 0.005 in e (rearrangement noise of a 20-grain sample)
    assert np.all(np.diff(e) < 0.005), e
    br = [float(r["relative_breakage"]) for r in read_csv(small_run["out"] / "ncl.csv")]
    assert br[0] == 0.0 and br[-1] > 0


@pytest.mark.slow
def test_small_outputs_contract(small_run):
    out = small_run["out"]
    for name in ("ncl.csv", "psd.csv", "events.csv", "run.json", "ncl.png", "psd.png"):
        assert (out / name).stat().st_size > 0, name
    assert list(read_csv(out / "ncl.csv")[0]) == ["stage", "sigma_v", "void_ratio", "n_grains",
                                                  "n_events", "relative_breakage", "fractal_dimension",
                                                  "fractal_d_lo", "fractal_d_hi", "fractal_r2", "balanced",
                                                  "fractal_decades", "hump_share", "ultimate_overshoot"]
    rows = read_csv(out / "ncl.csv")
    last = rows[-1]
    # the last stage's fit is the one run.json reports; its range lies below d_small, R² in [0, 1] —
    # or, where no stretch of the grading is straight (analysis.self_similar_fit), all four are nan
    fit = [float(last[k]) for k in ("fractal_dimension", "fractal_d_lo", "fractal_d_hi", "fractal_r2")]
    if np.isnan(fit[0]):
        assert np.all(np.isnan(fit)) and float(last["fractal_decades"]) == 0.0
    else:
        assert fit[2] <= small_run["sc"].packing.d_small * (1 + 1e-12)
        assert fit[1] < fit[2] and 0 <= fit[3] <= 1
    assert list(read_csv(out / "psd.csv")[0]) == ["stage", "sigma_v", "d", "percent_finer"]
    with open(out / "events.csv") as fh:
        assert fh.readline().strip() == "step,stage,parent,generation,d,load_factor,n_fragments"
    info = json.loads((out / "run.json").read_text())
    assert set(info["conservation"]) >= {"area_rel_error", "momentum_rel_change", "max_ke_increase"}
    assert info["seed"] == small_run["sc"].packing.seed and info["versions"]["pymunk"]
    assert info["scenario"]["name"] == "oedometer_small" and info["status"] == "complete"
    assert float(info["fractal_dimension_final"]) == pytest.approx(float(last["fractal_dimension"]), nan_ok=True)
    assert info["yield_rule"] == "control" and info["yield_stage"] <= len(rows)
    assert (out / "control" / "ncl.csv").exists()
    assert list(out.glob("packing_stage*.png"))


def test_same_seed_identical_csvs_serial_or_pooled_screened_or_not(tmp_path, no_figures):
    """The same seed gives the same CSVs whether the checks run in this process or on two workers,
    and whether the model screens provably holding grains or not: the tiny run (12 grains, 8 of
    them breaking in its last stage) with workers = 2 and screen = true against the shared one
    (workers = 1, no screen). Verdict by verdict the same is held in test_pool and test_model."""
    from tiny_run import ALL_OUTPUTS, tiny_run, tiny_scenario
    alone = tiny_run(**ALL_OUTPUTS)
    sc = tiny_scenario()
    assert sc.model.workers == 1 and sc.model.screen is False
    run_scenario(sc.replace(model={"workers": 2, "screen": True}), tmp_path, progress=False)
    events = read_csv(alone / "events.csv")
    assert len(events) > 0                                               # grains did break
    for name in ("ncl.csv", "psd.csv", "events.csv"):
        assert (tmp_path / name).read_text() == (alone / name).read_text(), name


def test_sanitize_contacts_on_boundary_shared_and_clear():
    from granbreak.dem.engine import project_to_boundary, sanitize
    sq = box(2.0, 2.0)                                    # perimeter 8, vertex 0 at (−1, −1)
    q, s = project_to_boundary(sq, np.array([[0.0, -1.1], [1.05, 0.3], [0.9, 0.0]]))
    np.testing.assert_allclose(q, [[0.0, -1.0], [1.0, 0.3], [1.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(s, [1.0, 3.3, 3.0], atol=1e-15)
    # two contacts 0.05 apart on the bottom face keep their forces (no merged point load); of the
    # overlap of their default intervals the one carrying 1 gives up three times the share the one
    # carrying 3 does, but never past its own point (less MIN_WIDTH/2 x d_eq, which it keeps); a wide
    # contact on the right face and the one at the corner just touch, and keep their intervals
    pts = np.array([[0.0, -1.0], [0.05, -1.0], [1.0, 0.2], [0.95, 1.0]])
    f = np.array([[0.0, 3.0], [0.0, 1.0], [-2.0, 0.0], [0.0, -1.0]])
    w = np.array([0.0, 0.0, 1.6, 0.1])
    p2, f2, w2 = sanitize(sq, pts, f, w)
    assert len(f2) == 4 and np.all(w2 > 0)
    np.testing.assert_allclose(f2, f, atol=1e-15)
    _, s2 = project_to_boundary(sq, p2)
    d = equivalent_diameter(sq)
    half, over, keep = 0.05 * d, 0.1 * d - 0.05, 0.5e-3 * d
    split = min(max(half - 0.25 * over, keep), 0.05 - keep)
    np.testing.assert_allclose(s2[0] + 0.5 * w2[0], 1.0 + split, rtol=1e-12)
    np.testing.assert_allclose(s2[1] - 0.5 * w2[1], 1.0 + split, rtol=1e-12)
    cut = 4.0
    np.testing.assert_allclose(s2[2] + 0.5 * w2[2], 4.0, rtol=1e-12)
    np.testing.assert_allclose(s2[3] - 0.5 * w2[3], cut, rtol=1e-12)
    order = np.argsort(s2)
    gaps = np.mod(np.roll(s2[order], -1) - s2[order], 8.0)
    half = 0.5 * w2[order]
    assert np.all(gaps - half - np.roll(half, -1) > -1e-12)   # load intervals do not overlap


def test_material_from_scenario_and_brazilian_strength():
    import granbreak as gb
    from granbreak.dem import make_material
    sc = scenario.load("oedometer_small")
    m = make_material(sc)
    assert m.eps == sc.material.eps and m.d_ref == sc.packing.d_large
    assert m.weibull_m == 5.0 and m.seed == sc.packing.seed
    m2 = make_material(sc.replace(material={"tensile_strength": 5e6}))
    centre = np.array([[5e6, -15e6, 0.0]])                 # Brazilian centre at σ_t = 5 MPa
    assert m2.eps == pytest.approx(float(gb.psi(centre, m2.nu, m2.plane)[0]), rel=1e-12)


def test_fragments_second_strength_set():
    """[material] fragment_strength / fragment_weibull_m: the fragments' Material is the grains'
    with ε scaled and its own Weibull modulus; at the defaults it is the grains' own (same draws)."""
    from granbreak.dem import make_material
    from granbreak.dem.protocol.oedometer import fragment_material
    sc = scenario.load("oedometer_small")
    m = make_material(sc)
    assert fragment_material(m, sc.material) is m
    spec = sc.replace(material={"fragment_strength": 0.5, "fragment_weibull_m": 2.0}).material
    f = fragment_material(m, spec)
    assert f.eps == 0.5 * m.eps and f.weibull_m == 2.0 and (f.b, f.d_ref, f.d_min) == (m.b, m.d_ref, m.d_min)
    # mean over many draws: half the grains' at every size (Weibull factors of mean 1)
    d = np.full(200_000, 1e-3)
    ratio = f.strength(d, np.random.default_rng(1)).mean() / m.strength(d, np.random.default_rng(1)).mean()
    assert ratio == pytest.approx(0.5, rel=0.01)
    with pytest.raises(ValueError, match="fragment_strength"):
        sc.replace(material={"fragment_strength": 0.0})


def test_collision_shapes_simplified_within_tolerance_mass_exact():
    from shapely.geometry import Polygon
    w = World(width=10.0, wall_height=5.0, slop=0.01, shape_tolerance=0.005)
    x = np.linspace(-1, 1, 41)
    cut = np.column_stack([x, 0.5 + 0.002 * np.sin(40 * x)])  # a finely sampled wiggly cut
    v = np.vstack([[[-1.0, -0.5], [1.0, -0.5]], cut[::-1]])
    v = v - rp.polygon_mass_properties(v)[1]
    g = w.add_grain(v, (5.0, 2.0))
    area, _, j = rp.polygon_mass_properties(v)
    assert g.body.mass == pytest.approx(area, rel=1e-14, abs=0)             # exact polygon
    assert g.body.moment == pytest.approx(j, rel=1e-14)
    assert g.vertices is v or np.array_equal(g.vertices, v)
    coll = [np.array(s.get_vertices()) for s in g.shapes]
    assert len(g.shapes) == 1 and len(coll[0]) < 10                  # the wiggles are gone
    dev = Polygon(v).hausdorff_distance(Polygon(coll[0]))
    assert dev <= 0.005 + 1e-12


def test_invalid_fragments_are_rejected_not_replaced():
    from fake_model import FakeBreakageModel
    from granbreak.records import Contact, Verdict
    sc = scenario.load("oedometer_small").replace(packing={"n_grains": 20},
                                                  output={"progress": False})
    oed = Oedometer(sc, model_factory=FakeBreakageModel, log=lambda s: None)
    oed.build()
    g = next(iter(oed.world.grains.values()))
    g.model_vertices = g.vertices * oed.units.length
    bowtie = np.array([[0, 0], [1, 1], [1, 0], [0, 1.0]]) * 1e-4          # self-intersecting
    half = [g.model_vertices[:3], bowtie]
    assert not oed.crusher.valid(g, Verdict(True, 0.5, fragments=half))
    short = [g.model_vertices[:3]]                                         # does not tile
    loads = [Contact(tuple(g.model_vertices[0]), (1.0, 0.0)), Contact(tuple(g.model_vertices[2]), (-1.0, 0.0))]
    assert not oed.crusher.valid(g, Verdict(True, 0.5, fragments=short), loads)
    assert oed.result.rejected_fragments == 2
    # each kept as a reproducer: the grain, its loads and eps, what was wrong, the fragments
    bad, tiling = oed.result.cases
    assert bad["kind"] == tiling["kind"] == "rejected_fragments" and "fragment" in bad["why"]
    assert "sum to" in tiling["why"] and tiling["contacts"][1][1] == [-1.0, 0.0] and tiling["eps"] == g.eps
    np.testing.assert_array_equal(tiling["vertices"], g.model_vertices)
    from granbreak.dem import write_result
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as tmp:
        oed.result.stages = []
        write_result(oed.result, sc, Path(tmp))
        assert json.loads((Path(tmp) / "cases.json").read_text()) == oed.result.cases


def test_fragments_with_repeated_vertices_are_cleaned_not_fatal():
    """A model's fragment with a repeated vertex (zero-length edge) is cleaned before it reaches the
    world; one that does not tile the parent is rejected."""
    from types import SimpleNamespace
    from granbreak.records import Verdict
    o = Oedometer(scenario.load("oedometer_small").replace(model={"workers": 1}), progress=False,
                  log=lambda s: None)
    g = SimpleNamespace(gid=1, model_vertices=box(2.0, 2.0), eps=1e7)
    left = np.array([[-1, -1], [0, -1], [0, -1], [0, 1], [-1, 1.0]])
    right = np.array([[0, -1], [0, 1], [1, 1], [1, -1.0]])                 # clockwise
    v = Verdict(True, 0.5, fragments=[left, right])
    assert o.crusher.valid(g, v)
    assert [len(f) for f in v.fragments] == [4, 4]
    assert all(signed_area(f) > 0 for f in v.fragments)
    assert not o.crusher.valid(g, Verdict(True, 0.5, fragments=[left]))
    assert o.result.rejected_fragments == 1


def test_collision_cover_of_fragment_within_hull_tolerance_mass_exact():
    """An L fragment (area 3, hull 3.5): with hull_tolerance ≥ 1/6 it collides as its hull, one
    shape; below, as its two exact pieces. Mass and moment are the exact polygon's either way."""
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2.0]])
    ell = ell - rp.polygon_mass_properties(ell)[1]
    area, _, j = rp.polygon_mass_properties(ell)
    for tol, n_shapes, collision_area in ((0.2, 1, 3.5), (0.1, 2, 3.0)):
        w = World(width=10.0, wall_height=5.0, slop=0.01, hull_tolerance=tol)
        g = w.add_grain(ell, (5.0, 2.0))
        assert len(g.shapes) == n_shapes and w.n_shapes == n_shapes
        assert sum(s.area for s in g.shapes) == pytest.approx(collision_area, rel=1e-12, abs=0)
        assert g.body.mass == pytest.approx(area, rel=1e-14, abs=0) and g.area == g.body.mass
        assert g.body.moment == pytest.approx(j, rel=1e-14)
        w.remove_grain(g)
        assert w.n_shapes == 0


def test_spatial_hash_world_gives_the_same_resting_contact():
    """With pymunk's spatial hash as broad phase the resting block's contact is still its weight."""
    w = World(width=10.0, wall_height=5.0, friction=0.5, slop=1e-3, hash_cell=1.0)
    g = w.add_grain(box(2.0, 1.0), (5.0, 0.5))
    w.space.gravity = (0.0, -3.0)
    w.set_timestep(0.01, bias=0.2, damping=0.02)
    w.step(300)
    _, f, _ = w.averaged_contacts(50)[g.gid]
    np.testing.assert_allclose(f[0], [0.0, 6.0], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("kw, name", [({"width": -1.0}, "width"), ({"slop": 0.0}, "slop"),
                                      ({"hull_tolerance": -0.1}, "hull_tolerance"),
                                      ({"hash_cell": "big"}, "hash_cell")])
def test_world_rejects_bad_arguments_by_name(kw, name):
    args = dict(width=10.0, wall_height=5.0)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        World(**args)


def test_density_scaling_fine_fragments_momentum_kept_energy_not_raised():
    """numerics.d_scale = 1: fragments finer than d_small get inertia density (d_small/d)², the
    time step follows d_small instead of the finest fragment; areas stay exact, the momentum of
    the replaced grain is kept exactly and its kinetic energy is not raised."""
    from shapely.geometry import Polygon, box as sbox
    from granbreak.records import Verdict
    from fake_model import FakeBreakageModel
    sc = scenario.load("oedometer_small").replace(packing={"n_grains": 20}, numerics={"d_scale": 1.0},
                                                  output={"progress": False})
    oed = Oedometer(sc, model_factory=FakeBreakageModel)
    oed.build()
    w = oed.world
    d_small = sc.packing.d_small / oed.units.length
    assert w.d_scale == pytest.approx(d_small)
    g = max(w.grains.values(), key=lambda g: g.area)
    assert g.body.mass == g.area                          # initial grains are never finer than d_small
    g.body.velocity, g.body.angular_velocity = (0.3, -0.2), 1.7
    m, ke0 = g.body.mass, 0.5 * g.body.mass * 0.13 + 0.5 * g.body.moment * 1.7 ** 2
    p0 = m * np.array([0.3, -0.2])
    poly = Polygon(g.vertices * oed.units.length)
    x0, y0, x1, y1 = poly.bounds
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    frags = [np.asarray(poly.intersection(sbox(*b)).exterior.coords)[:-1]
             for b in ((x0, y0, xm, ym), (xm, y0, x1, ym), (xm, ym, x1, y1), (x0, ym, xm, y1))]
    area0 = w.solid_area()
    oed.crusher.replace(oed.world, g, Verdict(broken=True, load_factor=0.5, fragments=frags), stage=0)
    new = [x for x in w.grains.values() if x.parent == g.gid]
    assert len(new) == 4 and sum(x.d < d_small for x in new) >= 2
    assert w.solid_area() == pytest.approx(area0, rel=1e-14, abs=0)              # areas exact
    for x in new:                                                          # ρ = (d_small / d)²
        rho = (d_small / x.d) ** 2 if x.d < d_small else 1.0
        assert x.body.mass == pytest.approx(x.area * rho, rel=1e-12, abs=0)
        j = rp.polygon_mass_properties(x.vertices)[2]
        assert x.body.moment == pytest.approx(j * rho, rel=1e-9)
    p1 = sum(x.body.mass * np.array(x.body.velocity) for x in new)
    np.testing.assert_allclose(p1, p0, rtol=1e-12, atol=1e-15)
    ke1 = sum(0.5 * x.body.mass * x.body.velocity.dot(x.body.velocity)
              + 0.5 * x.body.moment * x.body.angular_velocity ** 2 for x in new)
    assert ke1 <= ke0 * (1 + 1e-12)
    assert oed.result.conservation["momentum_rel_change"] < 1e-12
    assert oed.result.conservation["max_ke_increase"] <= 0
    # the time step is d_small's, not the finest fragment's
    oed.set_stage_dt(1.0)
    assert w.dt == pytest.approx(oed._timestep(1.0, d_small), rel=1e-14)
    assert min(x.d for x in w.grains.values()) < d_small
