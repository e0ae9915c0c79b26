import numpy as np
import pytest

import granbreak as gb

MAT = gb.Material(nu=0.25, eps=1.0)


def grains(n, seed=0):
    """Random hexagons under three equilibrated compressive contacts."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        th = np.sort(rng.uniform(0, 2 * np.pi, 6))
        th = np.linspace(0, 2 * np.pi, 6, endpoint=False) + th[0] if np.diff(th).min() < 0.4 else th
        v = np.column_stack([np.cos(th), np.sin(th)]) * rng.uniform(0.8, 1.2, (6, 1))
        mids = 0.5 * (v + np.roll(v, -1, axis=0))[[0, 2, 4]]
        f = -mids / np.linalg.norm(mids, axis=1, keepdims=True)
        f[2] = -(f[0] + f[1])
        out.append((v, [gb.Contact(p, q) for p, q in zip(mids, f)], float(rng.uniform(0.3, 3.0))))
    return out


@pytest.fixture(scope="module")
def pool():
    """One 2-worker pool for the module: each start spawns processes that import granbreak (2-3 s)."""
    with gb.CheckPool(MAT, workers=2, elements=32, grid=16) as p:
        yield p


def test_pool_verdicts_equal_one_models_on_first_and_later_checks(pool):
    items = grains(12, seed=1)
    model = gb.BreakageModel(MAT, elements=32, grid=16)
    for _ in range(3):                          # direct solve, then the traction map, then cached
        serial, parallel = model.check_many(items), pool.check_many(items)
        for a, b in zip(serial, parallel):
            assert a.broken == b.broken and a.load_factor == b.load_factor
            assert len(a.fragments) == len(b.fragments)
            for f, g in zip(a.fragments, b.fragments):
                np.testing.assert_array_equal(f, g)
    assert sum(v.broken for v in serial) not in (0, len(items))         # both kinds of verdict seen


def test_pool_hands_back_the_models_errors(pool):
    v, contacts, eps = grains(1)[0]
    bad = [gb.Contact((5.0, 5.0), (1.0, 0.0))] + contacts[1:]
    with pytest.raises(ValueError, match=r"item 1: contact 0 .* d_eq .* outside the grain's outline"):
        pool.check_many([(v, contacts, eps), (v, bad, eps)])
    with pytest.raises(ValueError, match=r"^contact 0 .* outside the grain's outline"):
        pool.check(v, bad, eps)                                  # one check: the error itself
    assert pool.check(v, contacts, eps).load_factor > 0         # still serving after an error
    # tolerance= reaches the workers: a point 3.2 d_eq outside is projected when allowed so far
    far = gb.BreakageModel(MAT, elements=32, grid=16).check(v, bad, eps, tolerance=4.0)
    assert pool.check(v, bad, eps, tolerance=4.0).load_factor == far.load_factor
    assert pool.check_many([(v, bad, eps)], tolerance=4.0)[0].load_factor == far.load_factor
    # skip: the failing items give None, their errors are kept by index, the others are verdicts
    serial = gb.BreakageModel(MAT, elements=32, grid=16)
    for checker in (pool, serial):
        out = checker.check_many([(v, bad, eps), (v, contacts, eps), (v, bad, eps), ("x",)], on_error="skip")
        assert out[0] is None and out[2] is None and out[3] is None
        assert out[1].load_factor == serial.check(v, contacts, eps).load_factor
        assert [k for k, _ in checker.errors] == [0, 2, 3]
        assert str(checker.errors[1][1]).startswith("item 2: contact 0")
        assert isinstance(checker.errors[2][1], TypeError)
    # pose: body-frame vertices, world-frame contacts and fragments, as on one model
    R = np.array([[0.6, -0.8], [0.8, 0.6]])
    world = [gb.Contact(np.asarray(c.point) @ R.T + 5.0, np.asarray(c.force) @ R.T) for c in contacts]
    a, b = pool.check(v, world, 0.2, pose=((5.0, 5.0), np.arctan2(0.8, 0.6))), serial.check(v, contacts, 0.2)
    assert a.load_factor == pytest.approx(b.load_factor, rel=1e-9) and len(a.fragments) == len(b.fragments)
    for f, g in zip(a.fragments, b.fragments):
        np.testing.assert_allclose(f, g @ R.T + 5.0, atol=1e-9)
    with pytest.raises(ValueError, match="workers"):
        gb.CheckPool(MAT, workers=0)
    with pytest.raises(ValueError, match="criterion"):
        gb.CheckPool(MAT, workers=2, criterion="nonsense")


def test_model_and_pool_satisfy_the_hook_protocol(pool):
    """What a DEM loop (and granbreak's own) may call: check, check_many, close."""
    model = gb.BreakageModel(MAT)
    assert isinstance(model, gb.BreakageHook)
    assert isinstance(pool, gb.BreakageHook)
    assert not isinstance(object(), gb.BreakageHook)


def test_a_sigterm_while_the_workers_start_waits_for_them(tmp_path):
    """SIGTERM (what timeout and batch schedulers send) arriving while a pool spawns its workers is
    held until they are up and then reaches the process's own handler: no worker is left
    half-started printing an EOFError from spawn_main (seen once on a loaded machine). Here the
    signal is sent between the first worker's spawn and the writing of its start-up data, and the
    handler runs once both workers are up."""
    import subprocess
    import sys
    import textwrap
    script = tmp_path / "term.py"
    script.write_text(textwrap.dedent('''
        import os, signal, sys
        import granbreak as gb
        def handler(n, f):
            import multiprocessing
            print("handled", len(multiprocessing.active_children()), flush=True)
            sys.exit(143)
        if __name__ == "__main__":
            signal.signal(signal.SIGTERM, handler)
            import multiprocessing.util as util
            spawn = util.spawnv_passfds
            def spawn_and_term(*args):             # between the child's spawn and its start-up data
                pid = spawn(*args)
                os.kill(os.getpid(), signal.SIGTERM)
                return pid
            util.spawnv_passfds = spawn_and_term
            gb.CheckPool(gb.Material(nu=0.2, eps=1e6), workers=2, elements=32, grid=12)
            print("not reached", flush=True)
    '''))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 143, r.stderr
    assert r.stdout.split() == ["handled", "2"]               # once both workers were up
    assert "Traceback" not in r.stderr, r.stderr


def test_the_workers_caches_hold_at_most_half_the_memory(pool):
    from granbreak.model import CACHE_BYTES
    from granbreak.pool import physical_memory, worker_cache_bytes
    gib = 1 << 30
    assert worker_cache_bytes(8, 16 * gib) == 16 * gib // 28                 # 585 MiB: 8 GiB held in all
    assert 8 * 1.75 * worker_cache_bytes(8, 16 * gib) <= 8 * gib             # own, refined, confirmed shapes
    assert worker_cache_bytes(2, 24 * gib) == CACHE_BYTES == 2 * gib         # a large machine: the model's own
    assert worker_cache_bytes(4, None) == CACHE_BYTES                        # the system does not say
    assert worker_cache_bytes(64, 1 * gib) == 64 << 20                       # a floor: a few shapes each
    assert pool.cache_bytes == worker_cache_bytes(2, physical_memory())
    with gb.CheckPool(MAT, workers=1, elements=32, grid=16, cache_bytes=5 << 20) as p:
        assert p.cache_bytes == 5 << 20                                      # asked for: kept
        v, contacts, eps = grains(1)[0]
        assert p.check(v, contacts, eps).load_factor == gb.BreakageModel(
            MAT, elements=32, grid=16).check(v, contacts, eps).load_factor


def test_a_worker_that_dies_is_started_again_and_no_verdict_goes_to_another_grain(caplog):
    """A worker killed between two rounds (as the kernel's OOM killer did to a comminution run's) is
    started again and given its part: every grain gets its own verdict. Answers of a round cut short
    (left in a pipe) are dropped: before, the survivor's stale answers of one round were taken for
    the next one's, and a run applied other grains' fragments (areas 0.74 to 67.5 of the parent)."""
    import os
    import signal
    items = grains(12, seed=3)
    model = gb.BreakageModel(MAT, elements=32, grid=16)
    expected = [v.load_factor for v in model.check_many(items)]
    with gb.CheckPool(MAT, workers=2, elements=32, grid=16) as p:
        assert [v.load_factor for v in p.check_many(items)] == expected
        victim = p._procs[0]
        os.kill(victim.pid, signal.SIGKILL)
        victim.join(timeout=10)
        with caplog.at_level("WARNING", logger="granbreak"):
            assert [v.load_factor for v in p.check_many(items)] == pytest.approx(expected, rel=1e-9)
        assert "worker 0 died (exit code -9: killed, out of memory?)" in caplog.text
        assert p._procs[0].pid != victim.pid and p._procs[0].is_alive()
        p._conns[1].send((p._round, [(0, items[5] + (None, None))]))     # a round whose answer is never read
        reversed_items = items[::-1]
        assert [v.load_factor for v in p.check_many(reversed_items)] == pytest.approx(expected[::-1], rel=1e-9)
