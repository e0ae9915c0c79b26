"""The criterion: merge tree and connection points (criterion.tree, against their plain twins),
the averaged-stress baselines (criterion.averaged) against Michell's solution."""
import numpy as np
import pytest

import granbreak as gb
from granbreak import criterion, landscape
from granbreak.testing import merge_tree_reference, seed_masks_reference, tree_path_reference

R = 1.0
DISC = gb.geometry.disc_polygon(R, 2048)


def diametric(P=1.0, w=0.02):
    return [gb.Contact((0, R), (0, -P), width=w), gb.Contact((0, -R), (0, P), width=w)]


def test_averaged_stress_of_the_diametric_cylinder():
    F, r, L = 2.0, 0.5, 0.1
    s = criterion.averaged_stress(gb.geometry.disc_polygon(r, 4096), [(0, r), (0, -r)], [(0, -F), (0, F)], L)
    np.testing.assert_allclose(s, [0, -2 * F / (np.pi * r * L), 0], rtol=1e-5, atol=1e-9)
    # each baseline is calibrated to break the diametric test at the landscape's critical force
    mat = gb.Material.from_brazilian(0.25, radius=R, force=1.0)
    for name in criterion.AVERAGED:
        lf = gb.BreakageModel(mat, criterion=name).check(DISC, diametric(1.0)).load_factor
        assert lf == pytest.approx(1.0, rel=1e-3)


def test_merge_tree_matches_reference():
    rng = np.random.default_rng(3)
    g = landscape.sample_grid(DISC, 20)
    pts, indptr, indices = g.points, g.indptr, g.indices
    psi = rng.random(len(pts))
    seeds = np.zeros(len(pts), dtype=np.int64)
    for k, i in enumerate(rng.choice(len(pts), 5, replace=False)):
        seeds[i] = 1 << k
    fast, _ = criterion.merge_tree(psi, indptr, indices, seeds)
    ref = merge_tree_reference(psi, indptr, indices, seeds)
    assert [tuple(map(int, r)) for r in fast] == [tuple(map(int, r)) for r in ref]
    assert len(ref) == 4                                       # five seeds, four joins


def test_seed_masks_equal_their_numpy_twin_with_ties_and_far_contacts():
    rng = np.random.default_rng(8)
    for _ in range(50):
        pts = np.round(rng.uniform(0, 1, (int(rng.integers(5, 120)), 2)) * 6) / 6     # ties in distance
        K = int(rng.integers(1, 6))
        cp, radius, h = rng.uniform(-0.3, 1.3, (K, 2)), rng.uniform(0, 0.2, K), rng.uniform(0.01, 0.1)
        got = criterion.seed_masks(pts, h, cp, radius)
        np.testing.assert_array_equal(got, seed_masks_reference(pts, h, cp, radius))
        assert np.all((got & (got - 1)) == 0)                  # a sample seeds one contact at most


def test_compiled_tree_path_is_a_shortest_path_like_scipys():
    rng = np.random.default_rng(11)
    g = gb.landscape.sample_grid(DISC, 24)
    for _ in range(10):
        psi = rng.random(len(g.points))
        seeds = np.zeros(len(psi), dtype=np.int64)
        seeds[rng.choice(len(psi), 3, replace=False)] = [1, 2, 4]
        _, edges = criterion.merge_tree(psi, g.indptr, g.indices, seeds)
        tree = criterion.forest(edges, len(psi))
        for start in rng.choice(len(psi), 5):
            targets = rng.choice(len(psi), 4, replace=False)
            fast = criterion.tree_path(tree, start, targets)
            ref = tree_path_reference(tree, start, targets)
            assert len(fast) == len(ref) and fast[0] == start and fast[-1] in targets
            hops = {tuple(sorted(e)) for e in edges.tolist()}
            assert all(tuple(sorted(p)) in hops for p in zip(fast, fast[1:]))


def test_compiled_saddle_steps_equal_the_numpy_fit():
    """The Newton step −H⁻¹g of the least-squares quadratic, compiled, against landscape.local_quadratic."""
    rng = np.random.default_rng(8)
    g = gb.landscape.sample_grid(DISC, 30)
    x, y = g.points.T
    for _ in range(5):
        a = rng.normal(size=5)
        f = a[0] * np.sin(2 * x + a[1]) * np.cos(y * a[2]) + a[3] * x * y + a[4] * y
        samples = rng.choice(len(f), 8, replace=False)
        fast = criterion.saddle_steps(g.points, f, samples, 2.5 * g.h)
        for s, step in zip(samples, fast):
            _, grad, H = gb.landscape.local_quadratic(g.points, f, g.points[s], 2.5 * g.h)
            np.testing.assert_allclose(step, -np.linalg.solve(H, grad), rtol=1e-7, atol=1e-9 * g.h)
