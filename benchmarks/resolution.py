"""Load factor against resolution: error and cost of BreakageModel at elements x grid, on synthetic
grains and on contact sets harvested from DEM runs.

    python benchmarks/resolution.py [--scale 0.5] [--reference 1024/96] [--verify 1536/128]
                                    [--harvested FILE] [--harvest-step 1] [--json FILE]

Synthetic: the seeded grains of `granbreak.testing.suite` (packing grains with 2-6 equilibrated
contacts, non-convex pieces, slivers of aspect 3, smooth outlines of 128-400 vertices; every contact
with an explicit width of 2-25 % of d). For each resolution: the load factor's relative error
against the reference resolution (median and max over the grains), and the cost of a check of a
grain that holds (eps = 2 psi*): *cold* = a new model's first check (operator, samples and the
displacement-to-stress map built), *warm* = a repeated check of the cached shape (5 per grain),
medians over the grains of the CPU time of this process (and the wall-clock time beside it).
Each resolution row is that resolution alone (BreakageModel(refine=None)); the package's default,
176/32 checked again at 384/48 when its load factor lies in the refinement band (BreakageModel's
refine, refine_band), and a third time at 768/64 when those two differ by more than 2 %
(BreakageModel's confirm, agree), is the row marked "(default)", its costs at eps = 2 psi* (inside
the band: refined) and at eps = 5 psi* (outside it: 176/32 alone).

Harvested (`--harvested`, default benchmarks/data/harvested_oedometer.json from
`benchmarks/harvest.py`): what real loops hand the hook — the oedometer adapter's contacts and a
custom pymunk loop's raw arbiter contacts (corner contacts at vertices, whole-face contacts, large
grains with many contacts, fragments of fragments), each with its own threshold. Against the
reference resolution: median / max error and the count over 2 %, over all grains and over those
near breakage (reference load factor 0.5-2), and the verdict flips (broken at one resolution, not
at the other); of the grains near breakage over 2 % at the default, how many the reference's
elements alone, its grid alone, either or only both bring within 2 % (what to raise for them). At the default resolution, on the grains near breakage: the largest change of the
load factor when every contact moves along the outline by up to 0.1 % of the perimeter (3 random
moves each), and the verdicts that change when the vertices are renumbered (each start vertex).

`--json FILE` writes rows {name, measured, target, unit, met}: the max errors at the default
(synthetic; harvested near breakage), the harvested flips, the move and renumbering checks, the
warm and cold costs outside the refinement band and inside it.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import shapely

import granbreak as gb
from granbreak.model import CONFIRM, DEFAULT_ELEMENTS, DEFAULT_GRID, REFINE
from granbreak.testing import suite

HERE = Path(__file__).parent
HARVESTED = HERE / "data" / "harvested_oedometer.json"
TARGETS = {"error": 0.02, "warm": 2.0, "cold": 10.0, "flips": 0, "move": 0.02, "renumbered": 0}
RESOLUTIONS = ((128, 24), (160, 32), (176, 32), (192, 32), (256, 32))
NEAR = (0.5, 2.0)                 # reference load factors of grains "near breakage"
# the material of the harvested runs (the default oedometer scenario's, without Weibull scatter: each
# grain's own threshold comes with it)
HARVEST_MATERIAL = dict(nu=0.2, eps=1.0, thickness=1e-3, min_fragment=0.01)


DEFAULT = "default"               # a resolution key: the package's default model (176/32, refined near breakage)


def _model(material, resolution, **kw):
    """BreakageModel at (elements, grid) alone, or the package's default for DEFAULT."""
    if resolution == DEFAULT:
        return gb.BreakageModel(material, **kw)
    return gb.BreakageModel(material, elements=resolution[0], grid=resolution[1], refine=None, **kw)


def _label(resolution) -> tuple[str, str]:
    """(elements, grid) columns of a table row."""
    if resolution == DEFAULT:
        return (f"{DEFAULT_ELEMENTS}, near breakage {REFINE[0]}, unconverged {CONFIRM[0]} (default)",
                f"{DEFAULT_GRID}, {REFINE[1]}, {CONFIRM[1]}")
    return str(resolution[0]), str(resolution[1])


def load_factors(cases, resolution, material):
    model = _model(material, resolution, plausibility=False)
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


def costs(cases, resolution, material, lf_ref, factor: float = 2.0):
    """Median cold and warm check times [ms] of grains that hold (eps = factor × ψ*): CPU time of this
    process (time.process_time; the checks are single-threaded) and wall-clock time."""
    cold, warm = [], []
    for c, lf in zip(cases, lf_ref):
        eps = factor * material.eps / lf if np.isfinite(lf) else material.eps
        model = _model(material, resolution, plausibility=False)
        cold.append(_timed(lambda: model.check(c.vertices, c.contacts, eps)))
        warm += [_timed(lambda: model.check(c.vertices, c.contacts, eps)) for _ in range(5)]
    return [1e3 * statistics.median(t) for t in (*zip(*cold), *zip(*warm))]     # cold cpu, wall, warm cpu, wall


def _timed(f):
    t, w = time.process_time(), time.perf_counter()
    f()
    return time.process_time() - t, time.perf_counter() - w


# --- harvested DEM contact sets ----------------------------------------------------------------------
def harvested(path=HARVESTED, step: int = 1) -> list[dict]:
    """The contact sets of a harvest file, every `step`-th: {source, vertices (n,2), contacts, eps}."""
    rows = json.loads(Path(path).read_text())[::step]
    return [dict(source=r["source"], vertices=np.array(r["vertices"]), eps=float(r["eps"]),
                 contacts=[gb.Contact(tuple(p), tuple(f), w) for p, f, w in r["contacts"]]) for r in rows]


def harvested_verdicts(sets, resolution, **kw) -> list:
    """Verdicts of harvested sets at a resolution ((elements, grid) alone, or DEFAULT)."""
    model = _model(gb.Material(**HARVEST_MATERIAL), resolution, on_residual="ignore", plausibility=False, **kw)
    with warnings.catch_warnings():          # a harvest holds lone and pulling contacts: what DEMs hand
        warnings.simplefilter("ignore", gb.GranbreakWarning)
        return [model.check(s["vertices"], s["contacts"], s["eps"]) for s in sets]


def harvested_factors(sets, resolution, **kw):
    """Load factors of harvested sets at a resolution ((elements, grid) alone, or DEFAULT)."""
    return _factors(harvested_verdicts(sets, resolution, **kw))


def _factors(verdicts) -> np.ndarray:
    return np.array([v.load_factor for v in verdicts])


def moved(sets, seed: int = 0, share: float = 1e-3, repeats: int = 3, resolution=DEFAULT, ids=None):
    """Per grain, the largest relative change of the load factor (at a resolution, default: the
    package's default model) when each contact moves along the outline by up to `share` of the
    perimeter (repeats random moves per grain, drawn from (seed, its id; ids default 0, 1, ...): the
    same moves at every resolution)."""
    model = _model(gb.Material(**HARVEST_MATERIAL), resolution, on_residual="ignore", plausibility=False)
    worst = np.zeros(len(sets))
    for i, s in enumerate(sets):
        rng = np.random.default_rng((seed, i if ids is None else int(ids[i])))
        base = model.check(s["vertices"], s["contacts"], s["eps"])
        b = gb.geometry.Boundary(gb.geometry.as_polygon(s["vertices"]))
        arc, _ = b.project_many(np.array([c.point for c in base.contacts]))
        for _ in range(repeats):
            pts = b.point(arc + rng.uniform(-share, share, len(arc)) * b.perimeter)
            lf = model.check(s["vertices"], [gb.Contact(tuple(p), c.force, c.width)
                                             for p, c in zip(pts, base.contacts)], s["eps"]).load_factor
            worst[i] = max(worst[i], float(relative_error([lf], [base.load_factor])[0]))
    return worst


def renumbered(sets):
    """(verdicts that change, largest relative load-factor change) over every start vertex, with the
    package's default model."""
    model = _model(gb.Material(**HARVEST_MATERIAL), DEFAULT, on_residual="ignore", plausibility=False)
    flips, worst = 0, 0.0
    for s in sets:
        base = model.check(s["vertices"], s["contacts"], s["eps"])
        for k in range(1, len(s["vertices"])):
            vd = model.check(np.roll(s["vertices"], k, axis=0), s["contacts"], s["eps"])
            flips += vd.broken != base.broken
            worst = max(worst, float(relative_error([vd.load_factor], [base.load_factor])[0]))
    return flips, worst


def attribution(sets, ref, ref_res) -> str:
    """Of harvested grains off at the default resolution alone: how many come within 2 % of the
    reference with its elements and the default grid, how many with the default elements and its
    grid — what to raise for them (BreakageModel's elements, grid)."""
    lf_e = harvested_factors(sets, (ref_res[0], DEFAULT_GRID))
    lf_g = harvested_factors(sets, (DEFAULT_ELEMENTS, ref_res[1]))
    by_e, by_g = relative_error(lf_e, ref) <= 0.02, relative_error(lf_g, ref) <= 0.02
    return (f"the {len(sets)} near breakage over 2 % at {DEFAULT_ELEMENTS}/{DEFAULT_GRID} alone: {np.sum(by_e & ~by_g)} within 2 % with "
            f"{ref_res[0]} elements alone (grid {DEFAULT_GRID}), {np.sum(by_g & ~by_e)} with grid {ref_res[1]} "
            f"alone ({DEFAULT_ELEMENTS} elements), {np.sum(by_e & by_g)} with either, {np.sum(~by_e & ~by_g)} "
            f"need both")


def diagnosis(sets, verdicts, references) -> str:
    """Of harvested grains off at the default model (their verdicts there and at the reference):
    whether the join that sets the load factor is the reference's (connection points within 5 % of
    d_eq), and then which part of its weighted level errs more — ψ at the connection point (the BEM
    and the grid) or its weight (the piece its cut leaves, the contacts its sides hold;
    `Verdict.join_weights`) — or another join sets it; and how deep the reference's connection points
    lie below the outline."""
    kinds, depth = [], []
    for s, a, b in zip(sets, verdicts, references):
        v = gb.geometry.as_polygon(s["vertices"])
        d_eq = gb.geometry.equivalent_diameter(v)
        if not (len(a.connection_points) and len(b.connection_points)) or \
                np.hypot(*(a.connection_points[0] - b.connection_points[0])) > 0.05 * d_eq:
            kinds.append("another join")
            continue
        psi_err = (a.join_levels[0] / a.join_weights[0]) / (b.join_levels[0] / b.join_weights[0]) - 1
        kinds.append("psi" if abs(psi_err) >= abs(a.join_weights[0] / b.join_weights[0] - 1) else "weight")
        depth.append(shapely.Polygon(v).exterior.distance(shapely.Point(b.connection_points[0])) / d_eq)
    count = lambda k: sum(x == k for x in kinds)
    shallow = int(np.sum(np.array(depth) < 0.02))
    return (f"the {len(sets)} near breakage over 2 % with the default model: the reference's join sets the load "
            f"factor on {len(depth)} ({count('psi')} with ψ at its connection point off more than its weight, "
            f"{count('weight')} its weight), another join on {count('another join')}; of those {len(depth)} "
            f"connection points {shallow} lie within 0.02 d_eq of the outline")


def necked(vertices) -> bool:
    """Whether a grain has a neck the cut would go through (parts of at least 1 % of its area)."""
    v = gb.geometry.as_polygon(vertices)
    return len(gb.fragments.unnecked(v, gb.fragments.NECK, 0.01 * gb.geometry.area(v))) > 1


def harvested_report(path, step, ref_res, resolutions, verify=None, seed=0):
    sets = harvested(path, step)
    source = np.array([s["source"] for s in sets])
    t = time.perf_counter()
    ref_verdicts = harvested_verdicts(sets, ref_res)
    ref = _factors(ref_verdicts)
    print(f"\n{len(sets)} harvested contact sets from {Path(path).name} ({np.sum(source == 'adapter')} "
          f"oedometer adapter, {np.sum(source == 'arbiter')} raw pymunk arbiters), reference "
          f"{ref_res[0]}/{ref_res[1]} ({time.perf_counter() - t:.0f} s)")
    near = (ref >= NEAR[0]) & (ref <= NEAR[1])
    if verify:
        d = relative_error(harvested_factors([s for s, n in zip(sets, near) if n], verify), ref[near])
        print(f"reference vs {verify[0]}/{verify[1]} near breakage: median {100 * np.median(d):.2f} %, "
              f"max {100 * d.max():.2f} %, over 2 %: {np.sum(d > 0.02)}")
    print(f"\n| elements | grid | all: median | all: over 2 % | near breakage ({near.sum()}): median | max | over 2 % "
          f"| verdict flips |")
    print("|---|---|---|---|---|---|---|---|")
    rows, off, off_default, third = {}, [], [], ""
    for res in resolutions:
        verdicts = harvested_verdicts(sets, res)
        lf = _factors(verdicts)
        err = relative_error(lf, ref)
        flipped = (lf <= 1) != (ref <= 1)
        flips = int(flipped.sum())
        en = err[near] if near.any() else np.zeros(1)            # (a thinned harvest may hold none)
        print(f"| {' | '.join(_label(res))} | {100 * np.median(err):.2f} % | {np.sum(err > 0.02)} | "
              f"{100 * np.median(en):.2f} % | {100 * en.max():.1f} % | {np.sum(en > 0.02)} | "
              f"{flips} |", flush=True)
        rows[res] = (float(en.max()), flips)
        if res == (DEFAULT_ELEMENTS, DEFAULT_GRID):
            off = np.flatnonzero(near & (err > 0.02))
        if res == DEFAULT:
            off_default = np.flatnonzero(near & (err > 0.02))
            default_verdicts = verdicts
            thirds = sum(v.resolution is not None and v.resolution[1] == CONFIRM[1] for v in verdicts)
            third = (f"the default checked {thirds} of the {len(sets)} sets a "
                     f"third time, at {CONFIRM[0]}/{CONFIRM[1]} (its first two resolutions disagreed)")
            held = np.array([necked(s["vertices"]) for s in sets])
            rest = near & ~held
            er = err[rest] if rest.any() else np.zeros(1)
            print(f"\n(of the default's {flips} flips, {np.sum(held & flipped)} fall on the "
                  f"{held.sum()} harvested grains with a neck narrower than {gb.fragments.NECK:g} d_eq, which the "
                  f"cut no longer makes: docs/method.md, Necks; without them, near breakage ({rest.sum()}): max "
                  f"{100 * er.max():.1f} %, {np.sum(er > 0.02)} over 2 %, "
                  f"{np.sum(rest & flipped)} flips)\n")
    if len(off):                  # which of the two resolutions each grain off at the default needs
        print("\n" + attribution([sets[i] for i in off], ref[off], ref_res))
    if third:
        print("\n" + third)
    if len(off_default):          # and which part of the load factor errs at the default model
        print("\n" + diagnosis([sets[i] for i in off_default], [default_verdicts[i] for i in off_default],
                                [ref_verdicts[i] for i in off_default]))
    close = [s for s, n in zip(sets, near) if n]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", gb.GranbreakWarning)
        changes = moved(close, seed)
        over = np.flatnonzero(changes > 0.02)
        converged = moved([close[i] for i in over], seed, resolution=ref_res, ids=over) if len(over) else []
        flips, worst = renumbered(close)
    move = float(changes.max()) if len(changes) else 0.0
    print(f"\nwith the default model, near breakage: contacts moved by up to 0.1 % of the perimeter change "
          f"the load factor by at most {100 * move:.2f} % ({len(over)} of {len(changes)} grains over "
          f"2 %, median {100 * np.median(changes) if len(changes) else 0:.2f} %); renumbering the vertices changes {flips} verdicts "
          f"(load factor by at most {100 * worst:.3f} %)")
    if len(over):       # the continuum's own sensitivity (converged) against the discretisation's
        print(f"the same moves at the reference {ref_res[0]}/{ref_res[1]} on those {len(over)}: "
              + ", ".join(f"{100 * a:.1f} % ({100 * b:.1f} %)" for a, b in sorted(zip(converged, changes[over]), key=lambda x: -x[1]))
              + f" [reference (default)]; {np.sum(np.asarray(converged) > 0.02)} over 2 % at the reference as well")
    return rows, move, flips


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="share of each group of the synthetic suite")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reference", default="1024/96", help="converged resolution, elements/grid")
    ap.add_argument("--verify", default=None, help="a finer resolution to check the reference against")
    ap.add_argument("--resolutions", default=None, help="elements/grid,... instead of the table's")
    ap.add_argument("--harvested", default=str(HARVESTED), help="harvested contact sets (JSON); 'none' to skip")
    ap.add_argument("--harvest-step", type=int, default=1, help="every n-th harvested set")
    ap.add_argument("--json", default=None, help="write {name, measured, target, unit, met} rows here")
    args = ap.parse_args(argv)
    material = gb.Material(nu=0.25, eps=1.0)
    cases = suite(args.seed, args.scale)
    load_factors(cases[:1], (32, 16), material)                    # numba compile / load
    parse = lambda r: tuple(map(int, r.split("/")))
    ref_res = parse(args.reference)
    ref = load_factors(cases, ref_res, material)
    print(f"{len(cases)} synthetic grains, reference {ref_res[0]} elements / grid {ref_res[1]}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    if args.verify:
        d = relative_error(load_factors(cases, parse(args.verify), material), ref)
        print(f"reference vs {args.verify}: median {100 * np.median(d):.3f} %, max {100 * d.max():.3f} %\n")
    resolutions = [parse(r) for r in args.resolutions.split(",")] if args.resolutions else list(RESOLUTIONS)
    resolutions.append(DEFAULT)
    print("| elements | grid | error median | error max | worst grain | cold [ms CPU] | warm [ms CPU] | "
          "cold [ms wall] | warm [ms wall] |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = {}
    for res in resolutions:
        err = relative_error(load_factors(cases, res, material), ref)
        cold, cold_wall, warm, warm_wall = costs(cases, res, material, ref)
        worst = cases[int(np.argmax(err))].name
        print(f"| {' | '.join(_label(res))} | {100 * np.median(err):.2f} % | {100 * err.max():.2f} % | {worst} | "
              f"{cold:.1f} | {warm:.2f} | {cold_wall:.1f} | {warm_wall:.2f} |", flush=True)
        rows[res] = (float(err.max()), cold, warm)
    err, cold_in, warm_in = rows[DEFAULT]
    cold, _, warm, _ = costs(cases, DEFAULT, material, ref, factor=5.0)
    print(f"\nthe default model on grains that hold at eps = 5 psi* (outside the refinement band: "
          f"{DEFAULT_ELEMENTS}/{DEFAULT_GRID} alone): cold {cold:.1f} ms, warm {warm:.2f} ms CPU; at eps = 2 psi* "
          f"(inside it: checked again at {REFINE[0]}/{REFINE[1]}) cold {cold_in:.1f} ms, warm {warm_in:.2f} ms")
    out = [dict(name="max load-factor error of the default model, synthetic grains",
                measured=err, target=TARGETS["error"], unit="relative"),
           dict(name="warm check (cached shape, holds outside the refinement band), median CPU time",
                measured=warm, target=TARGETS["warm"], unit="ms"),
           dict(name="cold check (new shape, holds outside the refinement band), median CPU time",
                measured=cold, target=TARGETS["cold"], unit="ms"),
           dict(name="warm check (cached shape, holds near breakage: refined), median CPU time",
                measured=warm_in, target=TARGETS["warm"], unit="ms"),
           dict(name="cold check (new shape, holds near breakage: refined), median CPU time",
                measured=cold_in, target=TARGETS["cold"], unit="ms")]
    if args.harvested != "none":
        hrows, move, renum = harvested_report(args.harvested, args.harvest_step, ref_res, resolutions,
                                              parse(args.verify) if args.verify else None, args.seed)
        herr, hflips = hrows[DEFAULT]
        out += [dict(name=f"max load-factor error of the default model, harvested DEM grains near breakage",
                     measured=herr, target=TARGETS["error"], unit="relative"),
                dict(name="verdict flips default vs reference, harvested DEM grains", measured=hflips,
                     target=TARGETS["flips"], unit="grains"),
                dict(name="load-factor change under a 0.1 % move of the contacts, near breakage", measured=move,
                     target=TARGETS["move"], unit="relative"),
                dict(name="verdicts changed by renumbering the vertices, near breakage", measured=renum,
                     target=TARGETS["renumbered"], unit="grains")]
    for r in out:
        r["met"] = bool(r["measured"] <= r["target"])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
