"""Section 3: `model.check_many` over N distinct DEM-like grains at the scenarios' resolution, on a
model whose cache holds every shape: time against N (the exponent), and the memory the cache holds."""
from __future__ import annotations

import gc
import statistics
import time

import numpy as np

import granbreak as gb
from harness import clock, ms, table, target
from problems import NU, SCENARIO_ELEMENTS, SCENARIO_GRID, dem_grain

SIZES = {"full": dict(scaling=(500, 1000, 2000, 4000), repeats_scaling=2, chunk=50),
         "quick": dict(scaling=(50, 100, 200, 400), repeats_scaling=1, chunk=10),
         "tiny": dict(scaling=(4, 8, 16), repeats_scaling=1, chunk=4)}
TARGETS = {"exponent": 1.1}   # scaling exponent of check_many (≤)


def big_cache_model(mat, n):
    """A landscape model whose shape cache holds n grains."""
    return gb.BreakageModel(mat, elements=SCENARIO_ELEMENTS, grid=SCENARIO_GRID, cache_size=n + 10,
                            cache_bytes=max(n, 1) * (16 << 20))


def cache_held(model, pool, mat) -> tuple[float, str]:
    """Bytes the model's shape cache holds (`BreakageModel.cache_info`), and where the number comes from."""
    return float(model.cache_info.held_bytes), "`BreakageModel.cache_info`"


def section(cfg, res):
    """Markdown of section 3; res["scaling"] gets the fastest totals T[N] [s] and both exponents."""
    mat = gb.Material(nu=NU, eps=1.0)
    sizes = cfg["scaling"]
    rng = np.random.default_rng(cfg["seed"] + 1)
    model = big_cache_model(mat, max(sizes))
    pool, failures = [], []
    t_first = 0.0
    while len(pool) < max(sizes):                 # first pass: builds every grain's cached shape
        v, c = dem_grain(rng)
        t0 = time.perf_counter()
        try:
            model.check(v, c)
        except Exception as e:                    # noqa: BLE001 — recorded and reported
            failures.append(f"{type(e).__name__}: {e}")
            continue
        t_first += time.perf_counter() - t0
        model.check(v, c)                         # a shape may build its stress map on its 2nd check
        pool.append((v, c, None))
    held, source = cache_held(model, pool, mat)
    cache_mb = held / 1e6
    CH = cfg["chunk"]
    totals = {N: [] for N in sizes}
    chunks = {N: [] for N in sizes}
    common = {N: [] for N in sizes}           # the slices of the first sizes[0] grains, in every pass
    n_common = -(-sizes[0] // CH)
    gc.collect()
    order = []
    for k in range(cfg["repeats_scaling"]):       # ABC, CBA, ...: drifts in the load hit every N alike
        order += list(sizes) if k % 2 == 0 else list(sizes)[::-1]
    for N in order:
        items = pool[:N]
        parts = []
        for i in range(0, N, CH):
            part = items[i:i + CH]
            parts.append(clock(lambda: model.check_many(part)) / len(part))
        totals[N].append(sum(p * len(items[i:i + CH]) for p, i in zip(parts, range(0, N, CH))))
        chunks[N].extend(parts)
        common[N].extend(parts[:n_common])
    T = {N: min(totals[N]) for N in sizes}
    Tm = {N: N * statistics.median(chunks[N]) for N in sizes}
    logN = np.log(sizes)
    slope = float(np.polyfit(logN, np.log([T[N] for N in sizes]), 1)[0])
    slope_med = float(np.polyfit(logN, np.log([Tm[N] for N in sizes]), 1)[0])
    res["scaling"] = {"T": T, "slope": slope, "slope_med": slope_med, "cache_bytes": held}
    Tc = {N: statistics.median(common[N]) for N in sizes}
    rows = [[N, f"{T[N]:.3g}", ms(T[N] / N), ms(Tm[N] / N), (Tm[N] / N) / (Tm[sizes[0]] / sizes[0]),
             ms(Tc[N]), Tc[N] / Tc[sizes[0]]] for N in sizes]
    out = [f"## 3. Scaling (`model.check_many`, distinct random DEM grains, scenario resolution: {SCENARIO_ELEMENTS} "
           f"elements, grid {SCENARIO_GRID}, cached operators)", "",
           f"Each size is the first N grains of one pool; a first pass built the cached shapes "
           f"({ms(t_first / len(pool))} ms per grain). Each timed pass calls `check_many` on consecutive "
           f"{CH}-grain slices of the N items and sums them; passes run in the order "
           f"{', '.join(map(str, order))}. *total* is the fastest pass; *median per grain* is the median "
           f"over all slices of the size, which a burst of load from other users barely moves. Grains differ "
           f"in cost (contacts, broken or not), so the last two columns take only the first {sizes[0]} grains, "
           f"which every pass checks: a change with N there is N's doing, not the grains'.", "",
           table(["N grains", "total [s]", "per grain [ms]", "median per grain [ms]",
                  "median per grain / at smallest N", f"same {sizes[0]} grains: median [ms]",
                  "same grains / at smallest N"], rows), "",
           f"Fitted exponent of time vs N: **{slope_med:.3f}** from the medians, {slope:.3f} from the totals "
           f"(target ≤ {TARGETS['exponent']}). "
           f"Cache held by the model: {cache_mb:.0f} MB for {len(pool)} grains "
           f"({cache_mb / len(pool):.2f} MB per grain, almost all of it the traction map; from {source})."]
    if failures:
        out += ["", f"Grains skipped because the check raised: {len(failures)} of {len(failures) + len(pool)} "
                f"(first: `{failures[0][:120]}`)."]
    return "\n".join(out)


def targets(res):
    if "scaling" not in res:
        return []
    return [target("scaling exponent of check_many over grains", res["scaling"]["slope_med"],
                   TARGETS["exponent"], "-")]
