"""The shape cache (granbreak.shapes): bounded, least recently used dropped first, and a warm
check equal to a cold one and to a model that caches nothing."""
import numpy as np
import pytest

import granbreak as gb
from granbreak.testing import D_GRAIN, cases, random_contacts

MAT = gb.Material(nu=0.25, eps=1.0)


def _same_verdict(a, b, d):
    """Two verdicts of one check agree to round-off: outcome, load factor, fragments."""
    assert (a.broken, a.reason) == (b.broken, b.reason)
    assert a.load_factor == pytest.approx(b.load_factor, rel=1e-12)
    assert len(a.fragments) == len(b.fragments)
    for fa, fb in zip(a.fragments, b.fragments):
        np.testing.assert_allclose(fa, fb, rtol=0, atol=1e-12 * d)


def _held(model):
    """The shape object the model used last (the most recently used one in its cache)."""
    return next(reversed(model.shapes.shapes.values()))


def test_shape_cache_is_bounded_and_a_warm_check_equals_the_cold_one():
    """Five grains through a cache of three: each grain's second check reuses the shape (operator,
    samples, traction map) its first check built, with the same verdict; the cache never holds more
    than three, and evicts the least recently used."""
    model = gb.BreakageModel(MAT, elements=32, grid=12, cache_size=3)
    grains = cases(5, seed=4, kinds=("packing", "nonconvex"))
    built, broken = [], 0
    for k, g in enumerate(grains):
        cold = model.check(g.vertices, g.contacts)
        built.append(_held(model))
        warm = model.check(g.vertices, g.contacts)
        assert _held(model) is built[k]                     # the second check did not rebuild
        assert model.cache_info.shapes == min(k + 1, 3)
        _same_verdict(warm, cold, D_GRAIN)
        broken += cold.broken and len(cold.fragments) >= 2
    assert broken >= 4                                     # ε = 1 Pa: the fragments are compared too
    assert [s for s in model.shapes.shapes.values()] == built[2:]
    model.check(grains[4].vertices, grains[4].contacts)    # still held
    assert _held(model) is built[4]
    model.check(grains[0].vertices, grains[0].contacts)    # evicted by the fourth grain: built again
    assert _held(model) is not built[0] and model.cache_info.shapes == 3
    assert built[2] not in model.shapes.shapes.values()          # now the least recently used


def test_checks_through_the_cache_equal_checks_without_it():
    """Warm checks under new loads (the shape built by other loads) give the verdicts of a model
    that keeps no shape between checks (cache_size=0 holds only the grain just checked: the grains
    alternate, so each of its checks builds its shape afresh)."""
    cached = gb.BreakageModel(MAT, elements=32, grid=12)
    uncached = gb.BreakageModel(MAT, elements=32, grid=12, cache_size=0)
    grains = cases(4, seed=7, kinds=("packing", "nonconvex"), contacts=(3, 4))
    for g in grains:
        cached.check(g.vertices, g.contacts)                # builds the shape under the first loads
    rng = np.random.default_rng(11)
    loads = [random_contacts(g.vertices, k, rng) for k in (2, 5) for g in grains]
    previous = None
    for eps in (1e6, None):                                 # 1 MPa (holds) and 1 Pa (breaks)
        broken = []
        for k, contacts in enumerate(loads):
            g = grains[k % len(grains)]
            warm = cached.check(g.vertices, contacts, eps=eps)
            cold = uncached.check(g.vertices, contacts, eps=eps)
            assert _held(uncached) is not previous and uncached.cache_info.shapes == 1
            previous = _held(uncached)
            _same_verdict(warm, cold, D_GRAIN)
            broken.append(warm.broken)
        assert sum(broken) == 0 if eps == 1e6 else sum(broken) >= len(loads) // 2
    assert cached.cache_info.shapes == len(grains)


def test_shapes_of_refined_checks_keep_no_map_and_the_budget_counts_every_array():
    """A model's own shapes keep their float32 S map after the first check; its refined checks'
    shapes keep none (they are cold on DEM contacts) and give the verdict of a model at that
    resolution with its map, to the map's rounding. Each shape's budget counts what it will hold —
    map, H and the LU of its bordered system — and what it holds now never exceeds it."""
    g = cases(1, seed=3, kinds=("packing",))[0]
    model = gb.BreakageModel(MAT, refine_band=(0.0, np.inf))          # every check refined
    verdict = model.check(g.vertices, g.contacts)
    assert verdict.refined and verdict.resolution == (384, 48)
    own, fine = _held(model), _held(model._fine)
    assert own._S is not None and own._S.dtype == np.float32 and fine._S is None and not fine.keep_map
    plain = gb.BreakageModel(MAT, elements=384, grid=48)
    assert verdict.load_factor == pytest.approx(plain.check(g.vertices, g.contacts).load_factor, rel=1e-7)
    assert _held(plain)._S is not None
    for shape in (own, fine, _held(plain)):
        n, m = shape.op.mesh.n, 2 * shape.op.mesh.n + 3
        lu = shape.op.bordered.lu[0]
        assert lu.shape == (m, m) and lu.dtype == (np.float32 if m >= 600 else np.float64)
        maps = 0 if shape._S is None else shape._S.nbytes
        assert shape.nbytes == maps + shape.op.H.nbytes + lu.nbytes + 4 * m
        assert shape.held_bytes <= shape.nbytes
    assert model._fine.cache_info.budget_bytes == fine.nbytes
