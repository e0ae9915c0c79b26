"""End-to-end DEM cost: the energy-landscape criterion against the averaged-stress baseline on the
same scenario and packing, and where the time of a run goes.

Section 5 of `python benchmarks/run.py`; alone:

    python benchmarks/dem.py [--scenario oedometer_small] [--repeats 2]

A warm-up run of each criterion on a tiny packing compiles numba and imports matplotlib first, so
neither lands on whichever criterion happens to run first. The timed runs then alternate
(L, A, A, L, ...) and each criterion keeps its fastest run. The landscape run is profiled last with
cProfile and its time split into pymunk stepping, contact extraction, breakage checks, replacement
and output.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

from granbreak.dem import scenario
from granbreak.dem import run_scenario

AVERAGED = "von_mises"
TARGET = 2.0            # wall-time ratio landscape / averaged (≤), at the accurate resolution below
RESOLUTION = {"elements": 128, "grid": 24}   # BreakageModel's default: load factor within 2 % of converged

# (label, [(file suffix, function name)]) — cumulative times of these functions
CATEGORIES = [
    ("pymunk step", [("pymunk/space.py", "step")]),
    ("contact extraction", [("granbreak/dem/engine/world.py", "arbiters"), ("granbreak/dem/engine/loads.py", "pair_loads"),
                            ("granbreak/dem/engine/loads.py", "body_loads"), ("granbreak/dem/engine/contacts.py", "sanitize")]),
    ("breakage checks", [("granbreak/model.py", "check_many"), ("granbreak/pool.py", "check_many")]),
    ("replacement", [("granbreak/dem/protocol/crushing.py", "replace")]),
    ("output (CSV, JSON, figures)", [("granbreak/dem/outputs/tables.py", "write_tables"),
                                     ("granbreak/dem/outputs/info.py", "write_info"),
                                     ("granbreak/dem/outputs/figures.py", "write_figures"),
                                     ("granbreak/dem/protocol/oedometer.py", "snapshot")]),
    ("checkpoints and stage-boundary rebuilds", [("granbreak/dem/protocol/checkpoint.py", "capture"),
                                                 ("granbreak/dem/protocol/checkpoint.py", "rebuild"),
                                                 ("granbreak/dem/protocol/checkpoint.py", "write")]),
    ("fault checks", [("granbreak/dem/protocol/oedometer.py", "watch"),
                      ("granbreak/dem/protocol/oedometer.py", "watch_overlap")]),
]


def timed_run(sc, out):
    t0 = time.perf_counter()
    res, summary, _, _ = run_scenario(sc, out, progress=False)
    return time.perf_counter() - t0, res, summary


def profile_split(sc, out):
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    run_scenario(sc, out, progress=False)
    prof.disable()
    total = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats
    rows = []
    for label, targets in CATEGORIES:
        ct = sum(v[3] for (f, _, name), v in stats.items()
                 if any(f.replace("\\", "/").endswith(suf) and name == fn for suf, fn in targets))
        rows.append((label, ct))
    rows.append(("other (relaxation bookkeeping, packing, ...)", max(total - sum(r[1] for r in rows), 0.0)))
    return total, rows


def section(cfg, res):
    """Markdown of the end-to-end comparison; res["dem"] gets the ratio."""
    base = scenario.load(cfg["dem_scenario"]).replace(breakage={"control": False}, model=RESOLUTION)
    if cfg.get("dem_grains"):                              # tiny: a few grains, short ramps and relaxations
        base = base.replace(packing={"n_grains": cfg["dem_grains"], "deposit_steps": 300},
                            loading={"n_stages": 3, "ramp_steps": 100}, relax={"max_steps": 400, "min_steps": 50},
                            output={"snapshots": 0})
    crits = ("landscape", AVERAGED)
    runs = {c: base.replace(breakage={"criterion": c}) for c in crits}
    tiny = base.replace(packing={"n_grains": 8, "deposit_steps": 300}, loading={"n_stages": 3})
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for c in crits if cfg.get("dem_warmup", True) else ():   # warm-up: numba compiled, matplotlib imported
            run_scenario(tiny.replace(breakage={"criterion": c}), tmp / f"warm_{c}", progress=False)
        order = []
        for k in range(cfg["repeats_dem"]):
            order += list(crits) if k % 2 == 0 else list(crits)[::-1]
        best = {}
        for k, c in enumerate(order):
            wall, result, summ = timed_run(runs[c], tmp / f"{c}_{k}")
            if c not in best or wall < best[c][0]:
                best[c] = (wall, result, summ)
        total, split = profile_split(runs["landscape"], tmp / "profile")
    rows = []
    for c in crits:
        wall, r, s = best[c]
        steps = sum(st.steps for st in r.stages)
        rows.append([c, f"{wall:.2f}", r.n_parents, r.stages[-1].n_grains, steps, r.n_checks,
                     f"{r.model_time:.2f}", f"{1e3 * wall / steps:.3g}", f"{s.final_void_ratio:.4f}"])
    (wl, rl, _), (wa, ra, _) = best["landscape"], best[AVERAGED]
    ratio = wl / wa
    steps_l, steps_a = (sum(st.steps for st in r.stages) for r in (rl, ra))
    per_step = (wl / steps_l) / (wa / steps_a)
    res["dem"] = {"ratio": ratio, "per_step": per_step}
    share = {label: t / total for label, t in split}
    out = [f"## 5. End to end: `{base.name}`, landscape vs averaged-stress criterion ({AVERAGED}, Eq. 1)", "",
           f"Same scenario and packing, control runs off, {len(order)} timed runs in the order "
           f"{', '.join(order)}" + (" after a warm-up of each criterion on an 8-grain packing" if cfg.get("dem_warmup", True)
                                     else " without a warm-up") + "; each criterion's "
           "fastest run. *checks* = grains handed to the model; *model time* = time inside it.", "",
           "| criterion | wall [s] | breakages | final grains | DEM steps | checks | model time [s] "
           "| wall per step [ms] | final e |",
           "|---|---|---|---|---|---|---|---|---|"]
    out += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    out += ["", f"Wall-time ratio landscape / averaged: **{ratio:.2f}** (target ≤ {TARGET:g}); per DEM step "
            f"{per_step:.2f}. The two criteria break different grains at different stresses, so the runs also "
            "differ in how many grains they simulate and how long they relax; the per-step ratio takes out "
            "the second.", "",
            f"Where the time of the landscape run goes (cProfile, {total:.1f} s with profiling):", "",
            "| part | time [s] | share |", "|---|---|---|"]
    out += [f"| {label} | {t:.2f} | {100 * share[label]:.0f} % |" for label, t in split]
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="oedometer_small")
    ap.add_argument("--repeats", type=int, default=2, help="timed runs per criterion")
    ns = ap.parse_args(argv)
    print(section({"dem_scenario": ns.scenario, "repeats_dem": ns.repeats}, {}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
