"""What a DEM loop pays before its checks run at their steady cost, and when a CheckPool pays.

    python benchmarks/first_costs.py [--grains 24] [--rounds 5] [--workers 2] [--tiny]

1. **The first check in a process** (a fresh interpreter per row): `import granbreak`, then the first
   `BreakageModel.check` of a 10-vertex 2 mm grain under two contacts — with an empty numba cache
   (NUMBA_CACHE_DIR set to a new folder: every kernel compiled), and again with that cache filled (a
   second process: the kernels loaded from disk). Every @njit of granbreak has cache=True (inline
   helpers are compiled into their callers; tests/test_numba_cache.py holds that).
2. **The first round of a loop**: `check_many` on `--grains` new grains (every shape cold: operator,
   samples, S map) against the same grains in later rounds (cached), per check.
3. **When a pool pays**: the same rounds on `CheckPool(workers)` against one process, per check, for
   rounds of 1, 4, 16 and 64 grains, and the pool's start (workers spawned, their numba caches loaded).

Wall-clock medians over rounds (a round runs each variant once, interleaved); numbers move with the
load of a shared machine, read the ratios. Not a timed test.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

FIRST = r"""
import time, json
t0 = time.perf_counter()
import numpy as np
import granbreak as gb
from granbreak.dem.protocol.packing import random_grain
t1 = time.perf_counter()
rng = np.random.default_rng(7)
v = random_grain(rng, 2e-3, 10, 1.2)
top, bottom = v[np.argmax(v[:, 1])], v[np.argmin(v[:, 1])]
u = (bottom - top) / np.linalg.norm(bottom - top)
cs = [gb.Contact(top, 30.0 * u), gb.Contact(bottom, -30.0 * u)]
model = gb.BreakageModel(gb.Material.from_brazilian(nu=0.2, radius=1e-3, thickness=1e-3, tensile_strength=5e6))
t2 = time.perf_counter()
model.check(v, cs)
t3 = time.perf_counter()
model.check(v, cs)
t4 = time.perf_counter()
print(json.dumps(dict(imports=t1 - t0, first=t3 - t2, second=t4 - t3)))
"""


def first_check(cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", FIRST], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def grains(n: int, seed: int):
    """n 10-vertex grains of 1.5-2.5 mm squeezed between their top and bottom vertices (20 N, held)."""
    import granbreak as gb
    from granbreak.dem.protocol.packing import random_grain
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = random_grain(rng, rng.uniform(1.5e-3, 2.5e-3), 10, 1.2)
        top, bottom = v[np.argmax(v[:, 1])], v[np.argmin(v[:, 1])]
        u = (bottom - top) / np.linalg.norm(bottom - top)      # a balanced pair along the line
        out.append((v, [gb.Contact(top, 20.0 * u), gb.Contact(bottom, -20.0 * u)], 1e9))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=24, help="grains of the first-round measurement")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sizes", default="1,4,16,64", help="round sizes of the pool comparison")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--tiny", action="store_true", help="no compile from an empty cache, 3 grains, one round, "
                    "rounds of 1 and 3 grains (the smoke test; its numbers mean nothing)")
    ns = ap.parse_args(argv)
    if ns.tiny:
        ns.grains, ns.rounds, ns.sizes = 3, 1, "1,3"
    import granbreak as gb
    res = {}

    print("## 1. First check in a process")
    with tempfile.TemporaryDirectory() as cache:
        # an empty cache compiles every kernel (about a minute); --tiny uses the installed cache for both
        where = os.environ.get("NUMBA_CACHE_DIR", "") if ns.tiny else cache
        cold = first_check(where) if not ns.tiny else None
        warm = [first_check(where) for _ in range(max(1, ns.rounds - 2))]
    med = {k: statistics.median(w[k] for w in warm) for k in warm[0]}
    res["first_check"] = dict(compile=cold, cached=med)
    print("| numba cache | import granbreak [s] | first check [ms] | second check [ms] |")
    print("|---|---|---|---|")
    if cold is not None:
        print(f"| empty (compiles) | {cold['imports']:.2f} | {1e3 * cold['first']:.0f} | {1e3 * cold['second']:.1f} |")
    print(f"| filled (a second process) | {med['imports']:.2f} | {1e3 * med['first']:.0f} | {1e3 * med['second']:.1f} |")

    material = gb.Material.from_brazilian(nu=0.2, radius=1e-3, thickness=1e-3, tensile_strength=5e6)
    print(f"\n## 2. First round of a loop ({ns.grains} grains, each shape new)")
    model = gb.BreakageModel(material)
    model.check(*grains(1, 99)[0][:2])               # kernels in this process
    items = grains(ns.grains, 1)
    t0 = time.perf_counter()
    model.check_many(items)
    first_round = (time.perf_counter() - t0) / len(items)
    later = []
    for _ in range(ns.rounds):
        t0 = time.perf_counter()
        model.check_many(items)
        later.append((time.perf_counter() - t0) / len(items))
    res["first_round"] = dict(first=first_round, later=statistics.median(later))
    print("| round | per check [ms] |")
    print("|---|---|")
    print(f"| first (every shape cold) | {1e3 * first_round:.1f} |")
    print(f"| later (cached) | {1e3 * statistics.median(later):.2f} |")

    print(f"\n## 3. CheckPool(workers={ns.workers}) against one process")
    t0 = time.perf_counter()
    pool = gb.CheckPool(material, workers=ns.workers)
    pool.check_many(grains(2 * ns.workers, 98))       # workers up, kernels loaded
    start = time.perf_counter() - t0
    sizes = [int(s) for s in ns.sizes.split(",")]
    rows = []
    try:
        for n in sizes:
            batch = grains(n, 1000 + n)
            model.check_many(batch)
            pool.check_many(batch)                    # both cached
            t_one, t_pool = [], []
            for _ in range(ns.rounds):
                t0 = time.perf_counter()
                model.check_many(batch)
                t_one.append((time.perf_counter() - t0) / n)
                t0 = time.perf_counter()
                pool.check_many(batch)
                t_pool.append((time.perf_counter() - t0) / n)
            rows.append(dict(n=n, one=statistics.median(t_one), pool=statistics.median(t_pool)))
    finally:
        pool.close()
    res["pool"] = dict(start=start, rows=rows)
    print(f"pool start (spawn, first checks): {start:.2f} s")
    print("| grains per round | one process [ms/check] | pool [ms/check] | pool / one |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['n']} | {1e3 * r['one']:.2f} | {1e3 * r['pool']:.2f} | {r['pool'] / r['one']:.2f} |")
    print(f"\nmachine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    if ns.json:
        with open(ns.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
