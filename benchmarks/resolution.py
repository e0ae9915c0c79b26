"""Load factor against resolution: error and cost of BreakageModel at elements x grid.

    python benchmarks/resolution.py [--scale 0.5] [--reference 256/32] [--verify 512/64] [--json FILE]

On the seeded grains of `granbreak.testing.suite` (packing grains with 2-6 equilibrated contacts,
non-convex pieces, slivers of aspect 3, smooth outlines of 128-400 vertices; every contact with an
explicit width of 2-25 % of d) it prints, for each resolution, the load factor's relative error
against the reference resolution (median and max over the grains) and the cost of a check of a
grain that holds (eps = 2 psi*): *cold* = a new model's first check (operator, samples and the
displacement-to-stress map built), *warm* = a repeated check of the cached shape (5 per grain),
medians over the grains of the CPU time of this process (the checks are single-threaded, and on
a small shared machine the wall-clock time also counts the other processes; it is printed too).
`--verify` also compares the reference with a finer resolution on every grain. With `--json FILE`
it writes rows {name, measured, target, unit, met}: the max error at the default resolution, and
its warm and cold costs.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

import granbreak as gb
from granbreak.model import DEFAULT_ELEMENTS, DEFAULT_GRID
from granbreak.testing import suite

TARGETS = {"error": 0.02, "warm": 2.0, "cold": 10.0}     # max relative error; median ms
RESOLUTIONS = ((32, 16), (64, 16), (64, 24), (96, 24), (128, 24), (128, 32))


def load_factors(cases, elements, grid, material):
    model = gb.BreakageModel(material, elements=elements, grid=grid)
    return np.array([model.check(c.vertices, c.contacts).load_factor for c in cases])


def relative_error(lf, ref):
    """|lf/ref − 1| per grain; 0 where both are infinite (no join that breaks), inf where one is."""
    lf, ref = np.asarray(lf, float), np.asarray(ref, float)
    both = np.isinf(lf) & np.isinf(ref)
    with np.errstate(invalid="ignore"):
        err = np.abs(lf / np.where(both, 1.0, ref) - 1)
    err[both] = 0.0
    err[np.isinf(lf) != np.isinf(ref)] = np.inf
    return err


def costs(cases, elements, grid, material, lf_ref):
    """Median cold and warm check times [ms] of grains that hold (eps = 2 ψ*): CPU time of this
    process (time.process_time; the checks are single-threaded) and wall-clock time."""
    cold, warm = [], []
    for c, lf in zip(cases, lf_ref):
        eps = 2.0 * material.eps / lf if np.isfinite(lf) else material.eps
        model = gb.BreakageModel(material, elements=elements, grid=grid)
        cold.append(_timed(lambda: model.check(c.vertices, c.contacts, eps)))
        warm += [_timed(lambda: model.check(c.vertices, c.contacts, eps)) for _ in range(5)]
    return [1e3 * statistics.median(t) for t in (*zip(*cold), *zip(*warm))]     # cold cpu, wall, warm cpu, wall


def _timed(f):
    t, w = time.process_time(), time.perf_counter()
    f()
    return time.process_time() - t, time.perf_counter() - w


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="share of each group of the suite")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reference", default="256/32", help="converged resolution, elements/grid")
    ap.add_argument("--verify", default=None, help="a finer resolution to check the reference against")
    ap.add_argument("--resolutions", default=None, help="elements/grid,... instead of the table's")
    ap.add_argument("--json", default=None, help="write {name, measured, target, unit, met} rows here")
    args = ap.parse_args(argv)
    material = gb.Material(nu=0.25, eps=1.0)
    cases = suite(args.seed, args.scale)
    load_factors(cases[:1], 32, 16, material)                    # numba compile / load
    ref_e, ref_g = map(int, args.reference.split("/"))
    ref = load_factors(cases, ref_e, ref_g, material)
    print(f"{len(cases)} grains, reference {ref_e} elements / grid {ref_g}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    if args.verify:
        e, g = map(int, args.verify.split("/"))
        d = relative_error(load_factors(cases, e, g, material), ref)
        print(f"reference vs {e}/{g}: median {100 * np.median(d):.3f} %, max {100 * d.max():.3f} %\n")
    resolutions = ([tuple(map(int, r.split("/"))) for r in args.resolutions.split(",")] if args.resolutions
                   else list(RESOLUTIONS))
    if (DEFAULT_ELEMENTS, DEFAULT_GRID) not in resolutions:
        resolutions.append((DEFAULT_ELEMENTS, DEFAULT_GRID))
    print("| elements | grid | error median | error max | worst grain | cold [ms CPU] | warm [ms CPU] | "
          "cold [ms wall] | warm [ms wall] |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = {}
    for e, g in resolutions:
        err = relative_error(load_factors(cases, e, g, material), ref)
        cold, cold_wall, warm, warm_wall = costs(cases, e, g, material, ref)
        worst = cases[int(np.argmax(err))].name
        mark = " (default)" if (e, g) == (DEFAULT_ELEMENTS, DEFAULT_GRID) else ""
        print(f"| {e}{mark} | {g} | {100 * np.median(err):.2f} % | {100 * err.max():.2f} % | {worst} | "
              f"{cold:.1f} | {warm:.2f} | {cold_wall:.1f} | {warm_wall:.2f} |", flush=True)
        rows[(e, g)] = (float(err.max()), cold, warm)
    err, cold, warm = rows[(DEFAULT_ELEMENTS, DEFAULT_GRID)]
    out = [dict(name=f"max load-factor error at the default resolution {DEFAULT_ELEMENTS}/{DEFAULT_GRID}",
                measured=err, target=TARGETS["error"], unit="relative"),
           dict(name="warm check (cached shape, holds), median CPU time", measured=warm, target=TARGETS["warm"],
                unit="ms"),
           dict(name="cold check (new shape, holds), median CPU time", measured=cold, target=TARGETS["cold"],
                unit="ms")]
    for r in out:
        r["met"] = bool(r["measured"] <= r["target"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
