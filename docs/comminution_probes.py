"""What limits the compression physics: one small crushing run per lever, side by side.

    python docs/comminution_probes.py [--grains 60] [--sigma-max 1.9e7] [--only NAME,...]

Every probe is the `comminution` scenario shrunk to a few dozen grains and two decades of stress
(no control run, checks in this process), with the material and relaxation the probes were measured
on (b = 1, Weibull m = 2, eps 2e7 Pa, KE tolerance 1e-8 within 2000 steps, 4 cycles: PROBED) and
one key changed. It prints, per probe, the void
ratio at each stage, the number of grains, the final fractal fit (D, R², decades below d_small) and
the compaction per breakage Δe/event over the last two stages: which lever moves the void ratio,
which moves the grading. Each probe takes one to three minutes on two shared cores.
"""
from __future__ import annotations

import argparse
import math
import time

from granbreak.dem import scenario
from granbreak.dem.protocol.oedometer import Oedometer
from granbreak.dem.run import fractal_fit_of

PROBED = {"material": {"eps": 2.0e7, "b": 1.0, "weibull_m": 2.0},
          "relax": {"tolerance": 1.0e-8, "max_steps": 2000}, "breakage": {"max_cycles": 4, "control": False}}

PROBES = {
    "base": {},
    "friction 0.1": {"packing": {"friction": 0.1}},
    "chips of 3 % are not fragments (min_fragment 0.03)": {"material": {"min_fragment": 0.03}},
    "no scatter (weibull_m 0)": {"material": {"weibull_m": 0.0}},
    "b = 0.5": {"material": {"b": 0.5}},
    "coarse criterion (elements 32, grid 16)": {"model": {"elements": 32, "grid": 16}},
    "long relaxation, 10 cycles": {"relax": {"tolerance": 1e-10, "min_steps": 1000, "max_steps": 8000},
                                   "breakage": {"max_cycles": 10}},
}


def probe(base, overrides):
    sc = base
    for section, values in overrides.items():
        sc = sc.replace(**{section: values})
    t0 = time.perf_counter()
    res = Oedometer(sc, progress=False, log=lambda s: None).run()
    st = res.stages
    fit = fractal_fit_of(st[-1], sc)
    de = (st[-3].void_ratio - st[-1].void_ratio) / max(1, st[-1].n_events + st[-2].n_events)
    return dict(e=[s.void_ratio for s in st], grains=st[-1].n_grains, events=sum(s.n_events for s in st),
                D=fit.dimension, r2=fit.r2, decades=fit.decades, de_per_event=de,
                wall=time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=60)
    ap.add_argument("--sigma-max", type=float, default=1.9e7)
    ap.add_argument("--stages", type=int, default=6)
    ap.add_argument("--only", default="", help="comma-separated probe names (default: all)")
    args = ap.parse_args(argv)
    base = scenario.load("comminution").replace(
        packing={"n_grains": args.grains}, loading={"sigma_max": args.sigma_max, "n_stages": args.stages},
        model={"workers": 1}, output={"progress": False, "snapshots": 0, "vtk": False}, **PROBED)
    wanted = [p.strip() for p in args.only.split(",") if p.strip()] or list(PROBES)
    print("| probe | e per stage | grains | events | D (R², decades) | Δe per event (last 2 stages) | wall [s] |")
    print("|---|---|---|---|---|---|---|")
    for name in wanted:
        r = probe(base, PROBES[name])
        D = "nan" if math.isnan(r["D"]) else f"{r['D']:.2f} ({r['r2']:.3f}, {r['decades']:.2f})"
        print(f"| {name} | {' '.join(f'{e:.4f}' for e in r['e'])} | {r['grains']} | {r['events']} | {D} | "
              f"{r['de_per_event']:.2e} | {r['wall']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
