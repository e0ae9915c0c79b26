"""The engine room (granbreak.dem.engine): units, the arbiter read and its averaging (held equal to a
plain loop), moment-balanced application points, fragments → pymunk bodies in whichever frame the
verdict came, and the deprecated module paths."""
import math
import warnings

import numpy as np
import pymunk
import pytest

import granbreak as gb
from granbreak.dem import engine
from granbreak.dem.engine import ArbiterData, Units, World
from granbreak.replacement import polygon_mass_properties


def box(a, b):
    return np.array([[-a / 2, -b / 2], [a / 2, -b / 2], [a / 2, b / 2], [-a / 2, b / 2]])


def cross(p, f):
    return p[..., 0] * f[..., 1] - p[..., 1] * f[..., 0]


# --- units ------------------------------------------------------------------------------------
def test_units_closed_forms_and_round_trip():
    u = Units(length=2e-3, stress=1e6, thickness=1e-3, density=2500.0)
    T = 2e-3 * math.sqrt(2500.0 / 1e6)
    assert u.scale("time") == pytest.approx(T, rel=1e-15)
    assert u.scale("velocity") == pytest.approx(math.sqrt(1e6 / 2500.0), rel=1e-15)
    assert u.scale("force") == pytest.approx(1e6 * 2e-3 * 1e-3, rel=1e-15) == u.force(1.0)
    assert u.scale("impulse") == pytest.approx(u.scale("force") * T, rel=1e-15)
    assert u.scale("mass") == pytest.approx(2500.0 * 4e-6 * 1e-3, rel=1e-15)
    assert u.scale("moment") == pytest.approx(u.scale("mass") * 4e-6, rel=1e-15)
    assert u.scale("energy") == pytest.approx(u.scale("force") * 2e-3, rel=1e-15) == u.energy(1.0)
    # consistency: force = mass × length / time², energy = mass × velocity²
    assert u.scale("force") == pytest.approx(u.scale("mass") * u.scale("length") / T ** 2, rel=1e-14)
    assert u.scale("energy") == pytest.approx(u.scale("mass") * u.scale("velocity") ** 2, rel=1e-14)
    x = np.array([0.3, 7.0])
    for q in engine.QUANTITIES:
        np.testing.assert_allclose(u.internal(q, u.si(q, x)), x, rtol=1e-15)
    v = Units.from_force(length=1e-3, force=5.0, thickness=2e-3)
    assert v.stress == pytest.approx(5.0 / (1e-3 * 2e-3)) and v.force(1.0) == pytest.approx(5.0)


def test_units_errors_name_the_field():
    with pytest.raises(ValueError, match="stress"):
        Units(length=1e-3, stress=-1.0, thickness=1e-3)
    with pytest.raises(ValueError, match="density"):
        Units(length=1e-3, stress=1e6, thickness=1e-3).scale("time")
    with pytest.raises(ValueError, match="quantity"):
        Units(length=1e-3, stress=1e6, thickness=1e-3).si("speed", 1.0)


def test_step_rates_underflow_in_si_is_an_error():
    """At dt = 2 µs (SI, a mm grain) (1 − 0.2)^(1/dt) underflows to 0: pymunk would correct the whole
    overlap every step. In internal units the rates are what the World sets."""
    bias, damping = engine.step_rates(0.03, 0.2, 0.02)
    assert bias == pytest.approx(0.8 ** (1 / 0.03), rel=1e-14) and damping == pytest.approx(0.98 ** (1 / 0.03))
    with pytest.raises(ValueError, match="underflows"):
        engine.step_rates(2e-6, 0.2, 0.02)
    assert engine.step_rates(2e-6, 0.2, 0.02, strict=False)[0] == 0.0


# --- averaging: a pure function held equal to a plain loop -------------------------------------
def random_steps(rng, n_steps=5, ids=(101, 202, 303, 404)):
    steps = []
    for _ in range(n_steps):
        rows = []
        for a, b in [(101, 202), (202, 303), (303, 101), (404, 202), (101, 202)]:
            if rng.random() < 0.8:
                rows.append((a, b) if rng.random() < 0.5 else (b, a))
        m = len(rows)
        pa = rng.normal(size=(m, 2, 2))
        count = rng.integers(1, 3, m)
        pa[count == 1, 1] = pa[count == 1, 0]
        steps.append(ArbiterData(ids=np.array(rows, dtype=np.uintp).reshape(-1, 2), impulse=rng.normal(size=(m, 2)),
                                 point_a=pa, point_b=pa + 0.01 * rng.normal(size=(m, 2, 2)), count=count))
    return steps


def plain_pair_loads(steps, dt, key_of):
    """The averaging of engine.pair_loads as a plain loop: entries put A < B by key and their points
    in tangent order, sorted on every column; per pair the impulse sum / (n dt) and per side the
    impulse-weighted mean midpoint and span. Returns (entries in order, {pair: (force, sides)})."""
    rows = []
    for s in steps:
        for (a, b), j, pa, pb in zip(s.ids, s.impulse, s.point_a, s.point_b):
            ka, kb = key_of[int(a)], key_of[int(b)]
            j, pa, pb = np.array(j, dtype=float), np.array(pa, dtype=float), np.array(pb, dtype=float)
            if ka > kb:
                ka, kb, j, pa, pb = kb, ka, -j, pb, pa
            if (pa[1] - pa[0]) @ np.array([-j[1], j[0]]) < 0:
                pa, pb = pa[::-1], pb[::-1]
            rows.append((ka, kb, j, pa, pb))
    rows.sort(key=lambda r: (r[0], r[1], r[2][0], r[2][1], *r[3].ravel(), *r[4].ravel()))
    n = len(steps)
    pairs = {}
    for ka, kb, j, pa, pb in rows:
        pairs.setdefault((ka, kb), []).append((j, pa, pb))
    out = {}
    for key, entries in pairs.items():
        force = np.zeros(2)
        for j, _, _ in entries:
            force = force + j
        w = [math.hypot(*j) for j, _, _ in entries]
        if sum(w) == 0:
            w = [1.0] * len(w)
        sides = []
        for side in (1, 2):
            mid, span_len, wsum = np.zeros(2), 0.0, 0.0
            for e, wi in zip(entries, w):
                mid = mid + wi * 0.5 * (e[side][0] + e[side][1])
                span_len += wi * math.hypot(*(e[side][1] - e[side][0]))
                wsum += wi
            sides.append((mid / wsum, span_len / wsum))
        out[key] = (force / (n * dt), sides)
    return [(r[2] / (n * dt), r[3], r[4]) for r in rows], out


def test_pair_loads_equals_its_plain_loop_twin_bit_for_bit():
    rng = np.random.default_rng(3)
    steps = random_steps(rng)
    key_of = {101: 7, 202: -2, 303: 0, 404: 3}
    got = engine.pair_loads(steps, 0.01, key_of)
    entries, ref = plain_pair_loads(steps, 0.01, key_of)
    assert [tuple(k) for k in got.keys] == sorted(ref)
    for i, k in enumerate(got.keys):
        force, sides = ref[tuple(k)]
        np.testing.assert_allclose(got.force[i], force, rtol=1e-13, atol=1e-15)
        for side, (mid, span_len) in enumerate(sides):
            np.testing.assert_allclose(got.point[i, side], mid, rtol=1e-13, atol=1e-15)
            assert got.width[i, side] == pytest.approx(span_len, rel=1e-13, abs=1e-15)
    assert len(entries) == len(got.pair)
    for (j, pa, pb), gj, gpa, gpb in zip(entries, got.impulse, got.point_a, got.point_b):
        np.testing.assert_array_equal(gpa, pa)
        np.testing.assert_array_equal(gpb, pb)
        np.testing.assert_allclose(gj, j, rtol=1e-15)


def test_pair_loads_do_not_depend_on_arbiter_order_or_ids():
    """pymunk lists arbiters in address order and its body ids are addresses: the loads are the same
    bytes for any order of the entries and for other ids of the same bodies."""
    rng = np.random.default_rng(8)
    steps = random_steps(rng, 4)
    key_of = {101: 0, 202: 1, 303: 2, 404: 3}
    base = engine.pair_loads(steps, 0.02, key_of)
    for seed in range(3):
        perm = np.random.default_rng(seed)
        shuffled = []
        for s in steps:
            o = perm.permutation(len(s.ids))
            shuffled.append(ArbiterData(s.ids[o] * 3 + 5, s.impulse[o], s.point_a[o], s.point_b[o], s.count[o]))
        other = engine.pair_loads(shuffled, 0.02, {101 * 3 + 5: 0, 202 * 3 + 5: 1, 303 * 3 + 5: 2, 404 * 3 + 5: 3})
        for name in ("keys", "force", "point", "width", "pair", "impulse", "point_a", "point_b"):
            assert getattr(base, name).tobytes() == getattr(other, name).tobytes(), name
    with pytest.raises(ValueError, match="no key"):
        engine.pair_loads(steps, 0.02, {101: 0, 202: 1})


# --- moment-balanced points -------------------------------------------------------------------
def test_balance_zeroes_each_moment_nearest_the_midpoints():
    """Against a brute-force minimum of Σ (t − ½)² on the line Σ (a + t d) × F = 0 within [0, 1]."""
    from scipy.optimize import minimize
    rng = np.random.default_rng(2)
    first = rng.normal(size=(9, 2))
    second = first + rng.normal(scale=0.5, size=(9, 2))
    forces = rng.normal(size=(9, 2))
    body = np.array([0, 0, 0, 1, 1, 1, 1, 2, 2])
    t = engine.balance(first, second, forces, body)
    assert np.all((t >= 0) & (t <= 1))
    for b in range(3):
        sel = body == b
        m = cross(first[sel] + t[sel, None] * (second[sel] - first[sel]), forces[sel]).sum()
        a = cross(second[sel] - first[sel], forces[sel])
        c = cross(first[sel], forces[sel]).sum()
        if np.minimum(a, 0).sum() < -c < np.maximum(a, 0).sum():          # reachable: balanced
            assert abs(m) <= 1e-12 * np.abs(cross(first[sel], forces[sel])).sum()
            ref = minimize(lambda x: np.sum((x - 0.5) ** 2), np.full(sel.sum(), 0.5), method="SLSQP",
                           bounds=[(0, 1)] * sel.sum(),
                           constraints=[{"type": "eq", "fun": lambda x, a=a, c=c: a @ x + c}])
            np.testing.assert_allclose(t[sel], ref.x, atol=1e-6)
        else:                                                              # the nearest corner
            assert set(np.round(t[sel], 12)) <= {0.0, 0.5, 1.0}


def test_balance_at_the_box_uses_its_exact_root():
    """One body, two contacts pushed by (0, 1) with spans (1, 0) and (0.1, 0): a = (1, 0.1) and the
    balance t₁ + 0.1 t₂ = −Σ first × F. For 0.9 the min-norm t = ½ + λ a lies in the box; for 1.06 it
    would put t₁ at 1.005, so t₁ = 1 and t₂ = 0.6 (λ = 1: the exact root past the breakpoint)."""
    forces = np.array([[0.0, 1.0], [0.0, 1.0]])
    body = np.zeros(2, dtype=int)
    for target, expect in ((0.9, None), (1.06, [1.0, 0.6])):
        first = np.array([[-target, 0.0], [0.0, 0.0]])
        second = first + np.array([[1.0, 0.0], [0.1, 0.0]])
        t = engine.balance(first, second, forces, body)
        assert abs(cross(first + t[:, None] * (second - first), forces).sum()) < 1e-15
        if expect is None:
            lam = (target - 0.5 * 1.1) / 1.01
            expect = [0.5 + lam, 0.5 + 0.1 * lam]
        np.testing.assert_allclose(t, expect, rtol=1e-13)
    # out of reach (t₁ + 0.1 t₂ = 2): the corner that comes nearest, t = (1, 1)
    first = np.array([[-2.0, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(engine.balance(first, first + [[1.0, 0.0], [0.1, 0.0]], forces, body), [1.0, 1.0])


def test_onto_outline_keeps_the_moment_and_lands_on_the_outline():
    sq = box(2.0, 2.0)
    points = np.array([[0.3, -1.02], [0.9, 0.5], [0.0, 0.8]])      # outside, inside, deep inside
    forces = np.array([[0.2, 1.0], [-1.0, 0.1], [0.0, -2.0]])
    out = engine.onto_outline(sq, points, forces)
    np.testing.assert_allclose(cross(out, forces), cross(points, forces), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.max(np.abs(out), axis=1), 1.0, rtol=1e-14)   # on the square
    np.testing.assert_allclose(out[2], [0.0, 1.0], atol=1e-15)      # the line enters at the top
    np.testing.assert_allclose(out[0], [0.3 + 0.2 * 0.02, -1.0], atol=1e-14)     # up along the force


# --- body contacts from a pymunk space --------------------------------------------------------
def resting_space(angle=0.3):
    space = pymunk.Space()
    space.gravity = (0.0, -3.0)
    space.collision_slop = 1e-3
    floor = pymunk.Poly(space.static_body, [(-10, -1), (10, -1), (10, 0), (-10, 0)])
    floor.friction = 0.5
    space.add(floor)
    v = box(2.0, 1.0)
    body = engine.polygon_body(v, density=1.0, position=(0.0, 0.5))
    shapes = engine.convex_shapes(body, v, like=floor)
    space.add(body, *shapes)
    space.collision_bias, space.damping = engine.step_rates(0.01, 0.2, 0.02)
    for _ in range(300):
        space.step(0.01)
    return space, body, v


def test_body_contacts_of_a_resting_block_in_physical_units():
    """A 2×1 block (mass 2) resting under g = 3: one contact, force m g up, on the bottom face, spread
    over it; in SI through Units (length 1 mm, stress 1 MPa, thickness 2 mm)."""
    space, body, v = resting_space()
    steps = []
    for _ in range(30):
        space.step(0.01)
        steps.append(engine.read_arbiters(space))
    u = Units(length=1e-3, stress=1e6, thickness=2e-3)
    cs = engine.body_contacts(space, steps, 0.01, {body: v}, u)[body]
    assert len(cs) == 1
    np.testing.assert_allclose(cs[0].force, [0.0, 6.0 * u.force(1.0)], rtol=1e-6, atol=1e-6 * u.force(1.0))
    np.testing.assert_allclose(cs[0].point, [0.0, -0.5e-3], atol=1e-6)
    assert cs[0].width == pytest.approx(2e-3, rel=1e-3)


def test_relaxed_packing_balanced_read_gives_no_residual_warning():
    """oedometer_small's packing after its first stage's ramp and relaxation: with the mean of each
    arbiter's points 28-32 % of the grains load with a residual above bem.RESIDUAL_TOL
    (benchmarks/contact_balance.py); with the balanced points none does, and the model warns of none."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import contact_balance as cb
    finally:
        sys.path.pop(0)
    from granbreak.dem import Oedometer, scenario
    sc = scenario.load("oedometer_small").replace(breakage={"enabled": False, "control": False},
                                                  output={"progress": False})
    oed = Oedometer(sc)
    oed.build()
    oed.stage = 0
    oed.set_stage_dt(1.0)
    for k in range(1, sc.loading.ramp_steps + 1):
        oed.world.step(1, k / sc.loading.ramp_steps)
    oed.relax(1.0)
    model = gb.BreakageModel(oed.material, elements=32, grid=16, on_residual="ignore")
    r = cb.residuals(oed, model, 40, 1.0)
    assert len(r["mid"]) >= 20
    assert np.mean(r["mid"] > gb.bem.RESIDUAL_TOL) > 0.2            # the old read: a quarter or more
    assert np.nanmax(r["balanced"]) < 0.2 * gb.bem.RESIDUAL_TOL        # measured 0.0056
    assert r["pymunk"].max() < 1e-6                                  # the solver's own balance
    # the oedometer's own hand-over (Crusher.averaged_contacts) to a model that warns: no warning
    from granbreak.dem.protocol.crushing import Crusher
    warned = gb.BreakageModel(oed.material, elements=32, grid=16)    # on_residual="warn"
    crusher = Crusher(warned, oed.material, oed.units, sc.breakage, 40, np.random.default_rng(0), oed.result,
                      print)
    by_gid = {g.gid: g for g in oed.world.grains.values()}
    checked = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", gb.ResidualWarning)
        for gid, cs in crusher.averaged_contacts(oed.world, 1.0).items():
            if len(cs) >= 2:
                warned.check(by_gid[gid].vertices * oed.units.length, cs, eps=1e300)
                checked += 1
    assert checked >= 20


# --- fragments → bodies, one frame story -------------------------------------------------------
def halves(v):
    """The left and right halves of a box about the origin (a verdict's fragments, body frame)."""
    a, b = v[:, 0].max(), v[:, 1].max()
    return [np.array([[-a, -b], [0, -b], [0, b], [-a, b]]), np.array([[0, -b], [a, -b], [a, b], [0, b]])]


def moving_body(space):
    v = box(2.0, 1.0)
    body = engine.polygon_body(v, density=3.0, position=(4.0, 6.0), angle=0.7, velocity=(0.2, -0.1),
                               angular_velocity=1.3)
    space.add(body, *engine.convex_shapes(body, v))
    return body, v


def test_replace_takes_either_frame_and_keeps_mass_momentum_energy():
    from granbreak.geometry import rotation
    from granbreak.records import Verdict
    results = []
    for frame in ("body", "world"):
        space = pymunk.Space()
        body, v = moving_body(space)
        frags = halves(v) if frame == "body" else [f @ rotation(0.7).T + (4.0, 6.0) for f in halves(v)]
        m0, p0 = body.mass, body.mass * np.array(body.velocity)
        ke0 = 0.5 * body.mass * body.velocity.dot(body.velocity) + 0.5 * body.moment * body.angular_velocity ** 2
        new = engine.replace(space, body, Verdict(True, 0.5, fragments=frags), v)
        assert body not in space.bodies and len(space.bodies) == 2
        masses = [b.mass for b, _ in new]
        assert sum(masses) == pytest.approx(m0, rel=1e-15)
        np.testing.assert_allclose(sum(b.mass * np.array(b.velocity) for b, _ in new), p0, rtol=1e-13)
        ke1 = sum(0.5 * b.mass * b.velocity.dot(b.velocity) + 0.5 * b.moment * b.angular_velocity ** 2 for b, _ in new)
        assert ke1 == pytest.approx(ke0, rel=1e-12)
        # the left half's centroid: (−0.5, 0) in the body frame, rotated by 0.7 about (4, 6)
        left = new[0][0]
        np.testing.assert_allclose(left.position, rotation(0.7) @ [-0.5, 0.0] + (4.0, 6.0), rtol=1e-14)
        assert all(b.angle == 0.7 and b.angular_velocity == 1.3 for b, _ in new)
        results.append([(tuple(b.position), tuple(b.velocity), b.mass, b.moment) for b, _ in new])
    for a, b in zip(*results):
        np.testing.assert_allclose(np.hstack([a[0], a[1], a[2:]]), np.hstack([b[0], b[1], b[2:]]), rtol=1e-12)


def test_fragments_not_on_the_parent_are_an_error_naming_both_frames():
    from granbreak.records import Verdict
    space = pymunk.Space()
    body, v = moving_body(space)
    shifted = [f + (0.3, 0.0) for f in halves(v)]                  # another grain's, or another pose
    with pytest.raises(ValueError, match="do not lie on the parent.*body frame.*world frame"):
        engine.replace(space, body, Verdict(True, 0.5, fragments=shifted), v)
    assert body in space.bodies                                     # nothing removed
    in_metres = [f * 1e-3 for f in halves(v)]                       # a units slip: metres vs mm
    with pytest.raises(ValueError, match="units"):
        engine.replace(space, body, Verdict(True, 0.5, fragments=in_metres), v)
    u = Units(length=1e-3, stress=1e6, thickness=1e-3)
    assert len(engine.replace(space, body, Verdict(True, 0.5, fragments=in_metres), v, units=u)) == 2


def test_core_fragment_bodies_with_parent_checks_the_frame():
    from granbreak import replacement as rp
    from granbreak.geometry import rotation
    v = box(2.0, 1.0)
    world = [f @ rotation(0.7).T + (4.0, 6.0) for f in halves(v)]
    a = rp.fragment_bodies(halves(v), 2.0, (4.0, 6.0), 0.7, (0.0, 0.0), 0.0, parent=v)
    b = rp.fragment_bodies(world, 2.0, (4.0, 6.0), 0.7, (0.0, 0.0), 0.0, parent=v)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x.position, y.position, rtol=1e-14)
        np.testing.assert_allclose(x.vertices, y.vertices, atol=1e-14)
    with pytest.raises(ValueError, match="do not lie on the parent"):
        rp.fragment_bodies([f + 1.0 for f in world], 2.0, (4.0, 6.0), 0.7, (0.0, 0.0), 0.0, parent=v)
    # without parent=: world-frame fragments taken as body-frame ones cannot tile a parent about the
    # origin (their centroid is 7.2 away, they reach 1.1): an error, not centroids at the wrong place
    with pytest.raises(ValueError, match="are they in the world frame"):
        rp.fragment_bodies(world, 2.0, (4.0, 6.0), 0.7, (0.0, 0.0), 0.0)
    assert len(rp.fragment_bodies(halves(v), 2.0, (4.0, 6.0), 0.7, (0.0, 0.0), 0.0)) == 2


# --- the World's covers --------------------------------------------------------------------------
def test_cover_that_swallows_a_neighbour_becomes_exact_pieces():
    """An L whose hull (area 3.5 for 3) would hold a square grain in its notch: with hull_tolerance
    0.2 it is added as its hull; at the next step, the square lying inside that hull, it collides as
    its two exact pieces. Alone, it keeps its hull."""
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2.0]])
    c = polygon_mass_properties(ell)[1]
    for with_neighbour, n_shapes in ((True, 2), (False, 1)):
        w = World(width=10.0, wall_height=5.0, slop=0.01, hull_tolerance=0.2)
        g = w.add_grain(ell - c, (3.0 + c[0], 1.0 + c[1]))
        if with_neighbour:
            w.add_grain(box(0.8, 0.8), (4.5, 2.5))                   # in the notch, inside the hull
        assert len(g.shapes) == 1
        w.set_timestep(0.01, 0.2, 0.02)
        w.step(1)
        assert len(g.shapes) == n_shapes and w.n_shapes == n_shapes + with_neighbour
        assert g.body.mass == pytest.approx(3.0, rel=1e-14)


# --- deprecated paths --------------------------------------------------------------------------
@pytest.mark.parametrize("module, name", [("granbreak.dem.world", "World"), ("granbreak.dem.world", "Units"),
                                          ("granbreak.dem.world", "ArbiterData"),
                                          ("granbreak.dem.contacts", "sanitize"),
                                          ("granbreak.dem.contacts", "project_to_boundary")])
def test_old_dem_paths_warn_and_name_the_new_place(module, name):
    import importlib
    mod = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=rf"granbreak\.dem\.engine\.{name}"):
        obj = getattr(mod, name)
    assert obj is getattr(engine, name)


def test_sanitize_takes_a_vanishing_width_as_a_point():
    """A balanced point at an end of its span has a width of ~1e-17: prepare's arc arithmetic made it
    0.0 and Contact refused it, which stopped the default oedometer run at 9.8 MPa. It is a point:
    the material's default width (0.1 d_eq)."""
    sq = box(2.0, 2.0)
    _, f, w = engine.sanitize(sq, [[0.3, -1.0], [0.0, 1.0]], [[0.0, 1.0], [0.0, -1.0]], [1e-17, 0.5])
    np.testing.assert_allclose(w, [0.1 * gb.geometry.equivalent_diameter(sq), 0.5], rtol=1e-12)
    np.testing.assert_array_equal(f, [[0.0, 1.0], [0.0, -1.0]])
