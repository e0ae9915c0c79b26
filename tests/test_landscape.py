import numpy as np
import pytest

import granbreak as gb
from granbreak import landscape
from granbreak.testing import derivatives_reference, trace_ridge_reference

SQUARE = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]])


def test_finite_differences_are_exact_for_a_quadratic():
    g = landscape.sample_grid(SQUARE, 20)
    x, y = g.points.T
    f = 1.0 + 2 * x - y + 0.5 * 3 * x * x + 0.7 * x * y - 0.5 * 2 * y * y
    grad, hess = g.derivatives(f)
    on = slice(0, g.n_grid)                   # the grid; the row along the outline takes its hosts'
    np.testing.assert_allclose(grad[on], np.column_stack([2 + 3 * x + 0.7 * y, -1 + 0.7 * x - 2 * y])[on], atol=1e-9)
    np.testing.assert_allclose(hess, np.broadcast_to([[3.0, 0.7], [0.7, -2.0]], hess.shape), atol=1e-8)
    assert len(g.points) > g.n_grid and np.array_equal(grad[g.n_grid:], grad[g.host[g.n_grid:]])
    c, gq, hq = landscape.local_quadratic(g.points, f, np.array([0.1, 0.2]), 0.4)
    np.testing.assert_allclose(gq, [2 + 0.3 + 0.14, -1 + 0.07 - 0.4], atol=1e-9)
    np.testing.assert_allclose(hq, [[3.0, 0.7], [0.7, -2.0]], atol=1e-9)


def test_the_outline_row_lies_just_inside_every_stretch_whatever_the_numbering():
    """One sample per spacing of each stretch between corners, SKIN spacings inside, none within half a
    spacing of a corner; rolling the vertices moves none of them."""
    v = np.array([[0, 0], [3.0, 0], [3.0, 1.0], [1.0, 2.0], [0, 2.0]])
    g = landscape.sample_grid(v, 24)
    row = g.points[g.n_grid:]
    b = gb.geometry.Boundary(v)
    _, dist = b.project_many(row)
    np.testing.assert_allclose(dist, landscape.SKIN * g.h, rtol=1e-9)
    expected = 0
    for p, q in zip(v, np.roll(v, -1, axis=0)):                  # every vertex is a corner here
        L = np.hypot(*(q - p))
        k = int(np.ceil(L / g.h))
        at = L * (np.arange(k) + 0.5) / k
        expected += np.count_nonzero((at >= 0.5 * g.h) & (L - at >= 0.5 * g.h))
    assert len(row) == expected
    for k in range(1, len(v)):
        other = landscape.sample_grid(np.roll(v, k, axis=0), 24).points[g.n_grid:]
        assert np.allclose(np.sort(other, axis=0), np.sort(row, axis=0), atol=1e-12)
    src = np.repeat(np.arange(len(g.points)), np.diff(g.indptr))  # the graph is symmetric
    pairs = set(zip(src.tolist(), g.indices.tolist()))
    assert all((b_, a_) in pairs for a_, b_ in pairs)


def test_the_outline_row_keeps_the_default_grids_depth_on_finer_grids():
    """The skin is a length of the grain, not of the grid: SKIN spacings of a grid of SKIN_GRID
    across it, on every finer grid too (coarser ones: SKIN of their own spacing), and no grid sample
    lies nearer the outline than the row does."""
    v = np.array([[0, 0], [3.0, 0], [3.0, 1.0], [1.0, 2.0], [0, 2.0]])
    b = gb.geometry.Boundary(v)
    base = landscape.sample_grid(v, landscape.SKIN_GRID).h * landscape.SKIN_GRID
    for n in (16, 32, 48, 96):
        g = landscape.sample_grid(v, n)
        _, row = b.project_many(g.points[g.n_grid:])
        _, inner = b.project_many(g.points[:g.n_grid])
        depth = landscape.SKIN * base / min(n, landscape.SKIN_GRID)
        np.testing.assert_allclose(row, depth, rtol=1e-9)
        assert inner.min() >= max(0.5 * g.h, depth) * (1 - 1e-9)


def test_ridge_direction_is_the_eigenvector_of_largest_magnitude():
    rng = np.random.default_rng(0)
    for _ in range(200):
        A = rng.normal(size=(2, 2))
        A = A + A.T
        w, V = np.linalg.eigh(A)
        u = landscape.ridge_direction(A)
        assert abs(abs(u @ V[:, np.argmax(np.abs(w))]) - 1) < 1e-9
    np.testing.assert_allclose(landscape.ridge_direction(np.diag([-3.0, 1.0])), [1, 0])


@pytest.mark.parametrize("bend", [0.0, 0.4])
def test_trace_follows_a_curved_ridge(bend):
    """ψ = 1 − (x − bend·y²)² + 0.2 y: its ridge is x = bend·y² (Eq. 8), rising with y."""
    g = landscape.sample_grid(SQUARE, 40)
    x, y = g.points.T
    f = 1 - 4 * (x - bend * y**2) ** 2 + 0.2 * y
    grad, hess = g.derivatives(f)
    path = landscape.trace_ridge(g, grad, hess, start=(bend * 0.7**2, -0.7), target=(bend * 0.8**2, 0.8), stop=0.05)
    off = path[:, 0] - bend * path[:, 1] ** 2
    assert np.abs(off).max() < 0.5 * g.h
    assert path[-1, 1] == pytest.approx(0.8)


def test_psi_is_twice_strain_energy_and_homogeneous():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(50, 3))
    for plane in ("stress", "strain"):
        nu, E = 0.3, 7.0
        szz = nu * (s[:, 0] + s[:, 1]) if plane == "strain" else 0 * s[:, 0]
        full = np.zeros((50, 3, 3))
        full[:, 0, 0], full[:, 1, 1], full[:, 2, 2] = s[:, 0], s[:, 1], szz
        full[:, 0, 1] = full[:, 1, 0] = s[:, 2]
        strain = ((1 + nu) * full - nu * np.trace(full, axis1=1, axis2=2)[:, None, None] * np.eye(3)) / E
        W = 0.5 * np.einsum("pij,pij->p", full, strain)
        np.testing.assert_allclose(gb.psi(s, nu, plane) ** 2, 2 * E * W, rtol=1e-12)
        np.testing.assert_allclose(gb.psi(-3.0 * s, nu, plane), 3.0 * gb.psi(s, nu, plane), rtol=1e-12)
    sv = np.sqrt(s[:, 0] ** 2 - s[:, 0] * s[:, 1] + s[:, 1] ** 2 + 3 * s[:, 2] ** 2)      # Eq. 3 as written
    sm = (s[:, 0] + s[:, 1]) / 3
    eq3 = sv * np.sqrt(2 / 3 * 1.3 + 3 * 0.4 * (sm / sv) ** 2)
    np.testing.assert_allclose(gb.psi(s, 0.3), eq3, rtol=1e-12)


def test_psi_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        gb.psi(np.zeros((3, 2)), 0.3)
    with pytest.raises(ValueError, match="Poisson"):
        gb.psi(np.zeros((3, 3)), 0.7)
    with pytest.raises(ValueError, match="plane"):
        gb.psi(np.zeros((3, 3)), 0.3, "plate")


def test_compiled_ridge_trace_equals_its_numpy_twin():
    """Random smooth landscapes on a non-convex particle, random starts, targets and headings."""
    rng = np.random.default_rng(3)
    v = np.array([[-1, -1], [1, -1], [1, 1], [0.2, 0.1], [-1, 1.0]])
    g = landscape.sample_grid(v, 30)
    x, y = g.points.T
    for _ in range(20):
        a = rng.normal(size=6)
        f = a[0] * np.sin(2 * x + a[1]) + a[2] * np.cos(3 * y + a[3]) + a[4] * x * y + a[5] * x**2
        grad, hess = g.derivatives(f)
        start, target = g.points[rng.choice(len(x), 2, replace=False)]
        heading = rng.normal(size=2)
        fast = landscape.trace_ridge(g, grad, hess, start, target, 0.1, heading=heading)
        ref = trace_ridge_reference(g, grad, hess, start, target, 0.1, heading=heading)
        assert fast.shape == ref.shape
        np.testing.assert_allclose(fast, ref, atol=1e-12)


def test_compiled_derivatives_equal_their_numpy_twin():
    rng = np.random.default_rng(4)
    for v, n in ((SQUARE, 17), (np.array([[-1, -1], [1, -1], [1, 1], [0.2, 0.1], [-1, 1.0]]), 23),
                 (gb.geometry.disc_polygon(1.0, 7), 12)):
        g = landscape.sample_grid(v, n)
        f = rng.normal(size=len(g.points))
        for a, b in zip(g.derivatives(f), derivatives_reference(g, f)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_no_edge_of_the_sample_graph_leaves_the_grain():
    """Seeded non-convex grains and slivers at grids 16-48: every edge of the sample graph (grid
    neighbours, outline row to grid, along the row) lies in the polygon. An edge across a notch
    short-circuits the landscape: on a harvested grain with a re-entrant corner two contacts joined
    through one at 23x the level of their real saddle at grid 32 (load factor 0.099 against 2.55 at
    256/48 and 512/64); now 2.54 at the default resolution."""
    import json
    from pathlib import Path
    import shapely
    from granbreak.testing.grains import cases
    slit = np.array([[0, 0], [1, 0], [1, 1], [0.52, 1], [0.5, 0.4], [0.48, 1], [0, 1.0]])    # a V notch
    shapes = [("slit", slit)] + [(c.name, c.vertices) for c in cases(6, seed=2, kinds=("nonconvex", "sliver"))]
    for name, outline in shapes:
        v = gb.geometry.as_polygon(outline)
        poly = shapely.Polygon(v).buffer(1e-12 * np.ptp(v, axis=0).max())
        for n in (16, 32, 48):
            g = landscape.sample_grid(v, n)
            src = np.repeat(np.arange(len(g.points)), np.diff(g.indptr))
            segs = shapely.linestrings(np.stack([g.points[src], g.points[g.indices]], axis=1))
            assert shapely.covered_by(segs, poly).all(), (name, n)
    case = json.loads((Path(__file__).parent / "data" / "notch_short_circuit.json").read_text())
    model = gb.BreakageModel(gb.Material(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01),
                             on_residual="ignore", plausibility=False)
    vd = model.check(np.array(case["vertices"]), [gb.Contact(tuple(p), tuple(f), w) for p, f, w in case["contacts"]],
                     case["eps"])
    assert vd.load_factor == pytest.approx(2.547, rel=0.02)
