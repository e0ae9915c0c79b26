import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import granbreak as gb
from granbreak import bem, geometry
from granbreak.testing import disc_points, equilibrated, hondros_horizontal, hondros_vertical, michell_spread

R = 1.0
DISC = geometry.disc_polygon(R, 8192)
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2.0]])


def brazilian(P=1.0, w=0.01):
    return [gb.Contact((0, R), (0, -P), width=w), gb.Contact((0, -R), (0, P), width=w)]


def rel_error(sigma, exact, centre):
    return np.abs(sigma - exact).max(axis=1) / np.abs(centre).max()


def test_brazilian_disc_against_distributed_michell():
    w = 0.01 * R
    pts, r = disc_points(1500, 0.9 * R)
    sig = gb.sub_particle_stress(DISC, brazilian(w=w), pts, nu=0.25, elements=556)
    angles, forces = [np.pi / 2, -np.pi / 2], [(0, -1.0), (0, 1.0)]
    exact = michell_spread(pts, angles, forces, R, w)
    centre = michell_spread(np.zeros((1, 2)), angles, forces, R, w)
    np.testing.assert_allclose(centre[0], [2 / (np.pi * 2 * R), -6 / (np.pi * 2 * R), 0], atol=1e-4)
    err = rel_error(sig, exact, centre)
    assert err.max() <= 5e-3             # measured 1.4e-3
    assert err[r <= 0.5].max() <= 1.5e-4  # measured 1.1e-4 (1e-4 is reached from about 600 elements)


@pytest.mark.parametrize("K,tangential,seed", [(3, False, 1), (4, True, 2), (5, True, 3), (3, True, 4)])
def test_general_contacts_on_a_disc(K, tangential, seed):
    rng = np.random.default_rng(seed)
    w = 0.01 * R
    ang = np.sort(rng.uniform(0, 2 * np.pi, K))
    n = np.column_stack([np.cos(ang), np.sin(ang)])
    F = -rng.uniform(0.5, 1.5, K)[:, None] * n
    if tangential:
        F += rng.uniform(-0.3, 0.3, K)[:, None] * np.column_stack([-n[:, 1], n[:, 0]])
    F = equilibrated(ang, F, R, w)
    contacts = [gb.Contact(R * n[k], F[k], width=w) for k in range(K)]
    pts, r = disc_points(800, 0.9 * R, seed)
    sol = bem.solve(DISC, contacts, pts, nu=0.3, elements=556)
    exact = michell_spread(pts, ang, F, R, w)
    centre = michell_spread(np.zeros((1, 2)), ang, F, R, w)
    err = rel_error(sol.stress, exact, centre)
    assert err.max() <= 5e-3               # measured <= 3.0e-3
    assert err[r <= 0.5].max() <= 5e-4     # measured <= 3.0e-4
    assert sol.residual < 1e-6   # the distributed loads were equilibrated; the polygon changes little


def pressure_problem(alpha, elements, p=1.0):
    """Uniform radial pressure p over arcs 2α at both poles, through the low-level Operator."""
    b = geometry.Boundary(DISC)
    iv = []
    for c in (np.pi / 2, -np.pi / 2):
        s0 = b.project(R * np.array([np.cos(c - alpha), np.sin(c - alpha)]))[0]
        s1 = b.project(R * np.array([np.cos(c + alpha), np.sin(c + alpha)]))[0]
        iv.append((s0, s0 + np.mod(s1 - s0, b.perimeter)))
    op = bem.Operator(DISC, 0.25, "stress", elements, intervals=np.array(iv))
    mesh = op.mesh
    loaded = np.zeros(mesh.n, dtype=bool)
    for a, bb in iv:
        loaded |= np.mod(mesh.s_mid - a, b.perimeter) < bb - a
    ends = np.stack([mesh.nodes, np.roll(mesh.nodes, -1, axis=0)], axis=1)      # (N,2,2)
    t = -p * ends / np.linalg.norm(ends, axis=2, keepdims=True)
    t[~loaded] = 0.0
    return op, t


def test_hondros_along_both_diameters():
    alpha, p = 0.15, 1.0
    op, t = pressure_problem(alpha, 556, p)
    rho = np.linspace(0.0, 0.9, 10)
    vert = np.column_stack([0 * rho, rho * R])
    hori = np.column_stack([rho * R, 0 * rho])
    sv = op.stress(vert, t)
    sh = op.stress(hori, t)
    ex_v = np.column_stack(hondros_vertical(rho, p, alpha))
    ex_h = np.column_stack(hondros_horizontal(rho, p, alpha))
    scale = abs(ex_v[0, 1])
    assert np.abs(sv[:, :2] - ex_v).max() / scale < 1e-3
    assert np.abs(sh[:, :2] - ex_h).max() / scale < 1e-3
    assert np.abs(sv[:, 2]).max() / scale < 1e-6 and np.abs(sh[:, 2]).max() / scale < 1e-6


def test_second_order_convergence():
    alpha = 0.25
    pts = np.array([[0, 0], [0.3, 0.2], [-0.4, 0.1], [0.1, -0.5]])
    errors = []
    counts = (200, 400, 800)
    for n in counts:
        op, t = pressure_problem(alpha, n)
        s = op.stress(pts[:1], t)
        errors.append(abs(s[0, 1] - hondros_vertical(np.array([0.0]), 1.0, alpha)[1][0]))
    order = -np.polyfit(np.log(counts), np.log(errors), 1)[0]
    assert order > 1.8, (errors, order)


def patch_problem(vertices, s0, elements=120, nu=0.3):
    op = bem.Operator(vertices, nu, "stress", elements)
    nodes = op.mesh.nodes
    tau = (np.roll(nodes, -1, axis=0) - nodes) / op.mesh.lengths[:, None]
    normal = np.column_stack([tau[:, 1], -tau[:, 0]])
    t = np.repeat((normal @ s0.T)[:, None, :], 2, axis=1)
    return op, t


def test_uniform_stress_patch_on_nonconvex_polygon():
    s0 = np.array([[1.0, 0.3], [0.3, -0.5]])
    op, t = patch_problem(L_SHAPE, s0)
    d = 1e-3 * 2.0          # 1e-3 of the polygon size from the boundary
    pts = np.array([[0.5, 0.5], [1.5, 0.5], [d, 1.0], [0.5, 2 - d], [1 - d, 1.5], [1 - d, 1 - d],
                    [1.5, 1 - d], [2 - d, 0.5], [0.5, d], [1.0 + d, 1 - d]])
    s = op.stress(pts, t)
    np.testing.assert_allclose(s, np.tile([1.0, -0.5, 0.3], (len(pts), 1)), atol=1e-8)


def test_rigid_body_motion_does_not_change_stress():
    op = bem.Operator(L_SHAPE, 0.3, "strain", 80)
    pts = np.array([[0.5, 0.5], [1.5, 0.3], [0.3, 1.7]])
    D, S = op.interior_maps(pts)
    stress_of_rigid = S @ op.rigid                       # translations and rotation
    assert np.abs(stress_of_rigid).max() < 1e-9 * np.abs(S).max()


def test_rotating_and_translating_the_problem_rotates_the_stress():
    rng = np.random.default_rng(5)
    v = np.array([[0, 0], [3, 0.2], [2.5, 2], [1, 1.2], [0.2, 2.2]])
    pts = np.array([[1.0, 0.5], [2.2, 1.0], [0.5, 1.2]])
    c = [gb.Contact((1.5, 0.1), (0.1, 1.0)), gb.Contact((0.6, 1.7), (0.3, -1.0)), gb.Contact((2.75, 1.1), (-0.4, 0.05))]
    s1 = bem.solve(v, c, pts, 0.2, elements=150)
    th = rng.uniform(0, 2 * np.pi)
    Q = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    shift = np.array([5.0, -3.0])
    move = lambda x: np.asarray(x) @ Q.T + shift
    c2 = [gb.Contact(move(k.point), np.asarray(k.force) @ Q.T) for k in c]
    s2 = bem.solve(move(v), c2, move(pts), 0.2, elements=150)
    for a, b in zip(s1.stress, s2.stress):
        A = np.array([[a[0], a[2]], [a[2], a[1]]])
        B = Q @ A @ Q.T
        np.testing.assert_allclose([B[0, 0], B[1, 1], B[0, 1]], b, atol=1e-9 * np.abs(a).max())
    assert s1.residual > 1e-3                      # the input was not balanced and says so
    np.testing.assert_allclose(np.linalg.norm(s1.forces.sum(axis=0)), 0, atol=1e-12)


def test_pure_traction_stress_independent_of_elastic_constants_mixed_not():
    pts = np.array([[0.1, 0.2], [-0.3, 0.4]])
    a = [gb.sub_particle_stress(DISC, brazilian(w=0.05), pts, nu, plane, elements=200)
         for nu, plane in ((0.1, "stress"), (0.4, "strain"))]
    np.testing.assert_allclose(a[0], a[1], atol=1e-4 * np.abs(a[0]).max())   # up to discretisation
    mixed = [gb.Contact((0, R), (0, -1.0), width=0.05), gb.Contact((0, -R), fixed=True, width=0.3)]
    b = [bem.solve(DISC, mixed, pts, nu, "strain", elements=200) for nu in (0.1, 0.4)]
    assert np.abs(b[0].stress - b[1].stress).max() > 1e-3 * np.abs(b[0].stress).max()
    np.testing.assert_allclose(b[0].forces[1], [0, 1.0], atol=2e-3)     # the support carries the load


def test_unbalanced_loads_are_projected_and_reported():
    pts = np.array([[0.2, 0.1]])
    bal = bem.solve(DISC, brazilian(), pts, 0.25, elements=200)
    unbal = bem.solve(DISC, [gb.Contact((0, R), (0, -1.1), width=0.01), gb.Contact((0, -R), (0, 0.9), width=0.01)],
                      pts, 0.25, elements=200)
    # the imbalance of 0.2 is taken up in proportion to the forces (1.1 : 0.9): 0.99 on both
    np.testing.assert_allclose(unbal.stress, 0.99 * bal.stress, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(unbal.residual, 0.2 / 2.0, rtol=1e-6)


def test_zero_and_scaled_loads():
    pts = np.array([[0.2, 0.1], [0, 0]])
    zero = gb.sub_particle_stress(DISC, [gb.Contact((0, R), (0, 0)), gb.Contact((0, -R), (0, 0))], pts, 0.25)
    assert np.all(zero == 0)
    s1 = gb.sub_particle_stress(DISC, brazilian(1.0), pts, 0.25)
    s3 = gb.sub_particle_stress(DISC, brazilian(3.0), pts, 0.25, thickness=2.0)
    np.testing.assert_allclose(s3, 1.5 * s1, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("vertices,match", [
    ([[0, 0], [1, 0]], "three"),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "simple"),
    ([[0, 0], [1, 0], [2, 0]], "zero area|simple"),
    ([[0, 0], [1, np.nan], [0, 1]], "NaN"),
])
def test_bad_polygons(vertices, match):
    with pytest.raises(ValueError, match=match):
        gb.sub_particle_stress(vertices, [], [[0.1, 0.1]], 0.25)


def test_bad_contacts_and_parameters():
    sq = [[0, 0], [1, 0], [1, 1], [0, 1]]
    with pytest.raises(ValueError, match="from the boundary"):
        gb.sub_particle_stress(sq, [gb.Contact((0.5, 0.5), (1, 0))], [[0.2, 0.2]], 0.25)
    with pytest.raises(ValueError, match="overlaps"):
        gb.sub_particle_stress(sq, [gb.Contact((0.5, 0), (0, 1), width=0.3), gb.Contact((0.7, 0), (0, -1), width=0.3)],
                               [[0.2, 0.2]], 0.25)
    with pytest.raises(ValueError, match="perimeter"):
        gb.sub_particle_stress(sq, [gb.Contact((0.5, 0), (0, 1), width=5.0)], [[0.2, 0.2]], 0.25)
    with pytest.raises(ValueError, match="Poisson"):
        gb.sub_particle_stress(sq, [], [[0.2, 0.2]], 0.5)
    with pytest.raises(ValueError, match="finite"):
        gb.Contact((0.5, 0), (np.nan, 1))
    with pytest.raises(ValueError, match="inside"):
        gb.sub_particle_stress(sq, [], [[1.2, 0.2]], 0.25)
    with pytest.raises(ValueError, match="same boundary point"):
        gb.sub_particle_stress(sq, [gb.Contact((0.5, 0), (0, 1)), gb.Contact((0.5, 0), (0, -1))], [[0.2, 0.2]], 0.25)


def test_clockwise_polygon_is_accepted():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    c = [gb.Contact((0.5, 0), (0, 1)), gb.Contact((0.5, 1), (0, -1))]
    a = gb.sub_particle_stress(sq, c, [[0.5, 0.5]], 0.25)
    b = gb.sub_particle_stress(sq[::-1], c, [[0.5, 0.5]], 0.25)
    np.testing.assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("nu,plane", [(0.2, "stress"), (0.3, "strain")])
def test_fixed_support_reacts_like_the_opposite_force(nu, plane):
    """A small zero-displacement support opposite the force: far from it, Michell's diametric field."""
    c = [gb.Contact((0, R), (0, -1.0), width=0.02), gb.Contact((0, -R), fixed=True, width=0.02)]
    sol = bem.solve(geometry.disc_polygon(R, 2048), c, [[0.0, 0.0]], nu, plane, elements=300)
    np.testing.assert_allclose(sol.stress[0, :2], [1 / np.pi, -3 / np.pi], rtol=3e-3)
    np.testing.assert_allclose(sol.forces[1], [0, 1.0], atol=1e-4)



@settings(max_examples=15, deadline=None, derandomize=True)
@given(st.integers(0, 10_000))
def test_patch_test_on_random_star_polygons(seed):
    rng = np.random.default_rng(seed)
    n = rng.integers(4, 12)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
    if gaps.min() < 0.1 or gaps.max() > 0.9 * np.pi:
        ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(0.4, 1.0, (n, 1)) + rng.normal(size=2)
    s0 = rng.normal(size=(2, 2))
    s0 = s0 + s0.T
    op, t = patch_problem(v, s0, elements=100, nu=rng.uniform(0, 0.45))
    pts = gb.landscape.sample_grid(op.vertices, 12).points
    s = op.stress(pts, t)
    np.testing.assert_allclose(s, np.tile([s0[0, 0], s0[1, 1], s0[0, 1]], (len(pts), 1)),
                               atol=1e-8 * np.abs(s0).max())


def test_piece_load_kernels_equal_the_element_kernels_on_whole_elements():
    """A constant traction on whole elements, as pieces, gives the element integrals: ∫U t at the
    nodes (per_element(G) t) and the direct term (D t, D per element)."""
    from granbreak.bem import kernels
    op = bem.Operator(L_SHAPE, 0.25, "stress", 24)
    rng = np.random.default_rng(3)
    loaded = np.array([2, 3, 4, 11, 17])
    t = np.zeros((op.mesh.n, 2))
    t[loaded] = rng.normal(size=(len(loaded), 2))
    nodes = op.mesh.nodes
    pieces = np.column_stack([nodes[loaded], np.roll(nodes, -1, axis=0)[loaded]])
    rhs = kernels.load_rhs(nodes, pieces, t[loaded], op.nu)
    np.testing.assert_allclose(rhs, bem.per_element(op.G) @ t.reshape(-1), rtol=1e-10,
                               atol=1e-12 * np.abs(rhs).max())
    pts = np.array([[0.5, 0.5], [1.5, 0.3], [0.2, 1.7], [0.95, 0.95]])
    D, _ = op.interior_maps(pts, per_element=True)
    # the closed form against the elements' adaptive quadrature (its tolerance ~1e-9)
    np.testing.assert_allclose(kernels.load_stress(pts, pieces, t[loaded], op.nu),
                               (D @ t.reshape(-1)).reshape(-1, 3), rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("offset", [0.0, 0.25, 0.5])
def test_cached_mesh_carries_a_contact_narrower_than_an_element(offset):
    """On a cached operator (mesh ignoring the contacts) a contact narrower than an element keeps its
    width: against Michell over the same arcs, r ≤ 0.5 R, for contacts centred `offset` elements
    from a node. Measured 9.3e-3, 1.0e-2, 6.0e-3 at 64 elements (the load spread over whole
    elements: 3.0e-2, 2.6e-2, 1.2e-2) and 1.1e-3, 2.7e-3, 2.7e-3 at 128."""
    w = 0.1 * R
    pts, r = disc_points(200, 0.5 * R)
    errors = []
    for n in (64, 128):
        op = bem.Operator(DISC, 0.25, "stress", n)
        th = np.pi / 2 + offset * 2 * np.pi / n
        a = np.array([np.cos(th), np.sin(th)])
        contacts = [gb.Contact(tuple(a), tuple(-a), width=w), gb.Contact(tuple(-a), tuple(a), width=w)]
        exact = michell_spread(pts, [th, th + np.pi], [-a, a], R, w)
        centre = michell_spread(np.zeros((1, 2)), [th, th + np.pi], [-a, a], R, w)
        sig = bem.Analysis(DISC, contacts, 0.25, operator=op).stress(pts)
        errors.append(rel_error(sig, exact, centre).max())
    assert errors[0] <= 1.5e-2 and errors[1] <= 4e-3


def test_piece_loads_with_contact_edges_a_rounding_error_from_nodes():
    """Cached-mesh loads whose contact edges miss a mesh node by 1e-13 of the perimeter (as DEM
    contacts do by chance): no zero-length piece reaches the kernels (it divided by zero in a crushing
    run), and the stress is that of the same contacts placed exactly on the nodes."""
    import granbreak as gb
    v = gb.geometry.disc_polygon(1.0, 64)
    op = gb.bem.Operator(v, 0.25, "stress", 64)
    s, P = op.mesh.s, op.mesh.period
    pts = np.array([[0.0, 0.0], [0.3, 0.2]])
    out = []
    for eps in (0.0, 1e-13):
        a, b = s[3] + eps * P, s[6] - eps * P          # contact 0 spans nodes 3..6, contact 1 opposite
        c, d = s[35] - eps * P, s[38] + eps * P
        cs = []
        for lo, hi in ((a, b), (c, d)):
            mid = op.boundary.point(0.5 * (lo + hi))[0]
            cs.append(gb.Contact(tuple(mid), tuple(-mid / np.linalg.norm(mid)), width=hi - lo))
        out.append(gb.bem.Analysis(v, cs, 0.25, operator=op).stress(pts))
    assert np.all(np.isfinite(out[1]))
    np.testing.assert_allclose(out[1], out[0], rtol=1e-9, atol=1e-9 * np.abs(out[0]).max())


def test_equilibrated_forces_are_the_force_weighted_least_squares_projection():
    """The 3 x 3 elimination of the load projection equals the least-squares formula weighted by the
    forces' magnitudes (W = diag |F|), leaves no resultant, leaves a contact without force without
    force, and a single contact (singular C W Cᵀ) falls back to least squares."""
    rng = np.random.default_rng(11)
    op = bem.Operator(L_SHAPE, 0.25, "stress", 24)
    for K in range(1, 7):
        forces = rng.normal(size=(K, 2))
        if K > 3:
            forces[0] = 0.0                                  # a contact that carries nothing
        points = op.vertices[rng.choice(len(op.vertices), K, replace=False)]
        got, residual = bem.operator._equilibrate_at(op, forces, points)
        ell = op.boundary.perimeter / (2 * np.pi)
        C = bem.resultant_matrix((points - op.vertices.mean(axis=0)) / ell)
        f = forces.reshape(-1)
        if K > 1:
            W = np.diag(np.repeat(np.hypot(*forces.T), 2))
            want = f - W @ C.T @ np.linalg.solve(C @ W @ C.T, C @ f)
        else:
            want = f - C.T @ np.linalg.lstsq(C @ C.T, C @ f, rcond=None)[0]
        if K > 3:
            assert np.all(got[0] == 0.0)
        np.testing.assert_allclose(got.reshape(-1), want, rtol=0, atol=1e-12 * np.abs(f).max())
        assert residual == pytest.approx(np.linalg.norm(C @ f) / np.hypot(*forces.T).sum(), rel=1e-12)
        if K > 1:
            np.testing.assert_allclose(C @ got.reshape(-1), 0.0, atol=1e-12)


def test_a_contact_before_the_first_node_of_a_cached_mesh_is_loaded():
    """A cached mesh starts at its first corner, not at vertex 0: a contact between s = 0 and that node
    lay "before" every element (load_pieces: "covers no boundary element", a harvested DEM grain at
    32 elements). Vertex 0 mid-edge of a square, a contact just after it: the cached operator's stress
    equals the one on a mesh fitted to the contacts."""
    sq = np.array([[0.05, -1.0], [1, -1], [1, 1], [-1, 1], [-1, -1.0]])     # vertex 0 not a corner
    op = gb.bem.Operator(sq, 0.25, elements=128, eager_G=False)
    s0 = op.mesh.s[0]
    assert s0 > 0.0
    x = 0.05 + 0.5 * s0 + 0.15                      # the contact over s in [s0/2, s0/2 + 0.3]
    cs = [gb.Contact((x, -1.0), (0.0, 1.0), width=0.3), gb.Contact((0.0, 1.0), (0.0, -1.0), width=0.3)]
    pts = np.array([[0.0, 0.0], [0.3, -0.5], [-0.4, 0.6]])
    cached = gb.bem.Analysis(sq, cs, 0.25, operator=op).stress(pts)
    fitted = gb.bem.Analysis(sq, cs, 0.25, elements=512).stress(pts)
    np.testing.assert_allclose(cached, fitted, atol=0.005 * np.abs(fitted).max())


def test_a_point_on_the_outline_to_round_off_is_taken_inside():
    """A point on an edge to within round-off (its projection is the point itself) moves inward
    along the edge's normal by NEAR_BOUNDARY × d_eq, as nearer points do; before, it stayed on the
    outline and the kernels divided by zero (a refinement stencil of a join at the surface, found
    by the property test on a triangle)."""
    v = np.array([[-0.5000000000000004, -0.5773502691896256], [-0.4999999999999998, 0.5773502691896258], [1.0, 0.0]])
    cs = [gb.Contact((-0.5000000000000004, -0.5773502691896256), (-2.81143145887827e-16, -0.49999999999999956)),
          gb.Contact((-0.5, 0.22481686841212345), (3.867951734345115e-16, 0.5000000000000004))]
    a = bem.Analysis(v, cs, 0.2, "stress", 1.0, 32)
    on = np.array([[-0.5000000000000001, -0.07216878364870316]])
    moved = a.op.clear_of_outline(on)
    assert moved[0, 0] - on[0, 0] == pytest.approx(bem.operator.NEAR_BOUNDARY * a.op.d_eq, rel=1e-6)
    assert moved[0, 1] == pytest.approx(on[0, 1], abs=1e-15)
    assert np.all(np.isfinite(a.stress(on)))
    for plane in ("stress", "strain"):
        model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, plane=plane), elements=32, grid=16)
        vd = model.check(v, cs, eps=0.5372849659117714)
        assert vd.reason in gb.records.REASONS and vd.load_factor > 0


@pytest.mark.parametrize("width", [None, 2e-6, 5e-5])
def test_fitted_mesh_stress_is_the_full_somigliana_identity(width):
    """A fitted mesh under tractions alone: the stress from the loaded elements' closed form and the
    vectorised double layer equals D t − S u with every element's maps (to round-off)."""
    from granbreak.bem import kernels
    rng = np.random.default_rng(11)
    th = np.sort(rng.uniform(0, 2 * np.pi, 8))
    v = np.c_[np.cos(th), np.sin(th)] * rng.uniform(0.7, 1.0, 8)[:, None] * 1e-3
    b = gb.geometry.Boundary(v)
    pts = b.point(np.sort(rng.uniform(0, b.perimeter, 5)))
    c = pts.mean(axis=0)
    cs = [gb.Contact(p, tuple((c - p) * rng.uniform(0.5, 2) * 1e3), width=width) for p in pts]
    a = bem.Analysis(v, cs, 0.2, "stress", 1e-3, 176)
    inner = np.ascontiguousarray(gb.landscape.sample_grid(a.op.vertices, 24).points)
    D, S = kernels.interior(inner, a.op.mesh.nodes, a.op.nu, False, True)
    full = (D @ a.t.reshape(-1) - S @ a.u.reshape(-1)).reshape(-1, 3)
    np.testing.assert_allclose(a.stress(inner, checked=True), full, rtol=0, atol=1e-10 * np.abs(full).max())


def test_a_sliver_is_meshed_with_elements_in_proportion_to_its_outline():
    """`bem.scaled_elements`: q = P²/(4πA) is 1 for a disc. An outline with q ≤ ELONGATED keeps the
    count asked; a slender one gets q / ELONGATED times it (at most MAX_SCALE times), no more than its
    stress map at `samples` points holds in SCALED_BYTES, and never fewer than asked."""
    t = np.linspace(0.0, 2 * np.pi, 256, endpoint=False)
    disc = np.column_stack([np.cos(t), np.sin(t)])
    assert bem.operator.outline_ratio(disc) == pytest.approx(1.0, rel=1e-3)
    assert bem.scaled_elements(disc, 176) == 176 and bem.sliver_scale(disc) == 1.0
    rectangle = lambda L: np.array([[0.0, 0.0], [L, 0.0], [L, 1.0], [0.0, 1.0]])
    for L in (1.0, 5.0):                                   # q = 1.27 and 2.29
        assert bem.scaled_elements(rectangle(L), 176) == 176
    q = (2 * 21.0) ** 2 / (4 * np.pi * 20.0)               # 7.02
    assert bem.operator.outline_ratio(rectangle(20.0) + 1e3) == pytest.approx(q, rel=1e-9)
    assert bem.scaled_elements(rectangle(20.0), 176) == round(176 * q / bem.operator.ELONGATED)
    assert bem.scaled_elements(rectangle(200.0), 176) == round(176 * bem.operator.MAX_SCALE)
    fits = bem.operator.SCALED_BYTES / (24.0 * 200_000)    # elements whose map at 200 000 samples fits
    assert bem.scaled_elements(rectangle(200.0), 176, samples=200_000) == round(fits)
    assert bem.scaled_elements(rectangle(200.0), 176, samples=10**7) == 176


def _bordered(op, scale=1.0):
    return np.block([[op.H * scale, op.rigid * scale], [op.rigid.T * scale, np.zeros((3, 3))]])


def test_large_bordered_systems_in_float32_refined_to_the_float64_solution(monkeypatch):
    """A system of SINGLE_LU unknowns or more is factored in float32 and its solutions refined in
    float64: the same displacements as a float64 LU to round-off, on a disc and on a 10:1 sliver (whose
    matrix is the worse conditioned), for one right-hand side and many. Where float32 cannot hold the
    matrix (entries past its range, pivots below it) or refinement does not converge, the solver uses a
    float64 LU, without a warning."""
    rng = np.random.default_rng(3)
    sliver = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [0.0, 1.0]])
    for v, elements in ((geometry.disc_polygon(1.0, 64), 400), (sliver, 600)):
        op = bem.Operator(v, 0.25, "stress", elements, eager_G=False)
        m = 2 * op.mesh.n + 3
        assert m >= bem.operator.SINGLE_LU and op.bordered.single
        for b in (rng.standard_normal(m), rng.standard_normal((m, 5))):
            b[-3:] = 0.0
            exact = np.linalg.solve(_bordered(op), b)
            assert np.abs(op.bordered.solve(b) - exact).max() <= 1e-11 * np.abs(exact).max()
    small = bem.Operator(geometry.disc_polygon(1.0, 64), 0.25, "stress", 128, eager_G=False)
    assert not small.bordered.single and small.bordered.lu[0].dtype == np.float64

    op = bem.Operator(geometry.disc_polygon(1.0, 64), 0.25, "stress", 400, eager_G=False)
    b = rng.standard_normal(2 * op.mesh.n + 3)
    b[-3:] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for scale in (1e40, 1e-40):
            B = bem.operator.Bordered(op.H * scale, op.rigid * scale)
            assert not B.single and B.lu[0].dtype == np.float64
            exact = np.linalg.solve(_bordered(op, scale), b)
            assert np.abs(B.solve(b) - exact).max() <= 1e-11 * np.abs(exact).max()
        B = bem.operator.Bordered(op.H * 1e-30, op.rigid * 1e-30)     # a solution past float32's range
        assert B.single
        exact = np.linalg.solve(_bordered(op, 1e-30), b * 1e10)
        assert np.abs(B.solve(b * 1e10) - exact).max() <= 1e-11 * np.abs(exact).max() and B.fallbacks == 1
        # the fallback changes nothing for the next load: the same bits as a solver that never fell back
        fresh = bem.operator.Bordered(op.H * 1e-30, op.rigid * 1e-30)
        assert np.array_equal(B.solve(b), fresh.solve(b)) and B.fallbacks == 1 and fresh.fallbacks == 0
        monkeypatch.setattr(bem.operator, "REFINEMENTS", 0)
        B = bem.operator.Bordered(op.H, op.rigid)
        assert B.single
        x = B.solve(b)
        assert B.fallbacks == 1
        assert np.abs(_bordered(op) @ x - b).max() <= 1e-11 * np.abs(b).max()
