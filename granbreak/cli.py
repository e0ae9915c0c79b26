"""The `granbreak` command: `granbreak run [SCENARIO] [--out DIR]`, `granbreak disc ...`,
`granbreak animate DIR`, `granbreak diagnose DIR`, `granbreak sweep SWEEP.toml`,
`granbreak scenarios [NAME]`."""
from __future__ import annotations

import argparse
import importlib
import sys
import time


def _run(ns) -> int:
    from pathlib import Path
    from granbreak.dem import scenario
    from granbreak.dem import run_scenario
    from granbreak.dem.protocol.faults import CheckFailure, DEMFault
    from granbreak.dem.outputs.rundir import check_out
    from granbreak.dem.run import Terminated, resumable
    resume = ns.resume is not None
    if resume:
        if ns.scenario is not None or ns.out is not None:
            raise ValueError("--resume DIR takes the scenario and the output directory from DIR; "
                             "give no SCENARIO and no --out with it.")
        if ns.overwrite:
            raise ValueError("--resume and --overwrite exclude each other: --resume continues the "
                             "run in DIR, --overwrite replaces it.")
        sc = resumable(ns.resume)
        out = Path(ns.resume)
    else:
        sc = scenario.load(ns.scenario)
        out = check_out(ns.out if ns.out is not None else f"out/{sc.name}", overwrite=ns.overwrite)
    if ns.vtk:
        sc = sc.replace(output={"vtk": True})
    progress = False if ns.quiet else None      # None: the scenario's [output] progress
    t0 = time.perf_counter()
    try:
        res, sm, ctrl, csm = run_scenario(sc, out, progress=progress, resume=resume,
                                          overwrite=ns.overwrite)
    except KeyboardInterrupt as err:
        by = " by SIGTERM" if isinstance(err, Terminated) else ""
        print(f"granbreak: interrupted{by}; the completed stages are in {out}/ (run.json status "
              f"'interrupted'); continue with: granbreak run --resume {out}", file=sys.stderr)
        return 143 if by else 130
    except DEMFault as fault:
        where = getattr(fault, "out", out)
        print(f"granbreak: {fault}; run stopped, state in {where}/fault.npz and fault.png "
              f"(run.json status 'failed')", file=sys.stderr)
        return 1
    except CheckFailure as failure:
        where = getattr(failure, "out", out)
        print(f"granbreak: {failure}; run stopped (run.json status 'failed' in {where}/, the "
              f"grains in cases.json)", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    c = res.conservation
    print(f"{sc.name}: {len(res.stages)} stages, {res.n_parents} breakages "
          f"({res.n_initial} -> {res.stages[-1].n_grains} grains), {res.check_errors} of "
          f"{res.n_checks} checks failed, wall time {wall:.1f} s"
          + (f" (resumed at stage {res.resumed_at[-1]})" if res.resumed_at else ""))
    print(f"  final e = {sm.final_void_ratio:.4f}"
          + (f" (unbreakable control {csm.final_void_ratio:.4f})" if csm else ""))
    nf, ff = sm.ncl_fit, sm.fractal_fit
    print(f"  yield (stage {sm.yield_stage}, sigma_v {nf.yield_stress:.3g} Pa); NCL slope d log e / d log sigma "
          f"past yield: {nf.slope:.3f} over {nf.n} stages, McDowell -(2-D)/b: {nf.predicted:.3f}")
    print(f"  fractal dimension of the final PSD: D = {ff.dimension:.3f} (R^2 {ff.r2:.3f}, "
          f"{ff.decades:.2f} decades of size below d_small)")
    print(f"  conservation: area_rel_error {c['area_rel_error']:.2e}, momentum_rel_change "
          f"{c['momentum_rel_change']:.2e}, max_ke_increase {c['max_ke_increase']:.2e} J")
    unbalanced = [s.stage for s in res.stages if not s.balanced]
    if unbalanced:
        print(f"  NOT BALANCED: stage(s) {unbalanced} ended at max_cycles with grains still "
              f"breaking (ncl.csv balanced = False)")
    unrelaxed = [s for s in res.stages if s.n_unrelaxed]
    if unrelaxed:
        print(f"  NOT RELAXED: {sum(s.n_unrelaxed for s in unrelaxed)} of "
              f"{sum(s.n_relaxations for s in unrelaxed)} relaxations of stage(s) "
              f"{[s.stage for s in unrelaxed]} ended at [relax] max_steps = {sc.relax.max_steps} "
              f"above the tolerance (run.json unrelaxed)")
    fine = res.stages[-1].n_below_dt_floor
    if fine:
        print(f"  {fine} of {res.stages[-1].n_grains} grains finer than the diameter the time step "
              f"is set for (run.json n_below_dt_floor; [numerics] d_scale = 0.2 makes them stable)")
    print(f"  outputs in {out}/")
    return 0


def _animate(ns) -> int:
    from granbreak.dem.outputs.animate import animate
    path = animate(ns.dir, color=ns.color, fps=ns.fps, fmt="gif" if ns.gif else None)
    print(f"wrote {path}")
    return 0


def _diagnose(ns) -> int:
    from granbreak.dem.outputs.diagnostics import write_diagnostics
    print(write_diagnostics(ns.dir), end="")
    print(f"wrote {ns.dir}/diagnostics.md and diagnostics.png")
    return 0


def _scenarios(ns) -> int:
    from importlib import resources
    from granbreak.dem import scenario
    if ns.name is None:
        names = scenario.packaged_names()
        width = max(len(n) for n in names)
        for name in names:
            print(f"{name:<{width}}  {scenario.load(name).description}")
        return 0
    if ns.name not in scenario.packaged_names():
        raise ValueError(f"no packaged scenario {ns.name!r}; packaged: "
                         f"{', '.join(scenario.packaged_names())}.")
    print((resources.files("granbreak") / "scenarios" / f"{ns.name}.toml").read_text(
        encoding="utf-8"), end="")
    return 0


def _sweep(ns) -> int:
    from granbreak.dem import sweep
    rows = sweep.run_sweep(ns.sweep, out=ns.out, scheduler=ns.scheduler, workers=ns.workers,
                           progress=not ns.quiet)
    failed = [r for r in rows if r["status"] != "complete"]
    print(f"{len(rows)} runs, {len(rows) - len(failed)} complete, {len(failed)} failed; "
          f"summary in {sweep.out_dir(ns.sweep, ns.out) / 'summary.csv'}")
    return 1 if failed else 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="granbreak", description="Energy-landscape breakage of "
                                "crushable grains in 2D DEM.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a DEM scenario (default: the embedded oedometer)")
    r.add_argument("scenario", nargs="?", default=None,
                   help="TOML file or packaged scenario name (default: oedometer)")
    r.add_argument("--out", default=None, help="output directory (default: out/<scenario name>)")
    r.add_argument("--quiet", action="store_true", help="no progress bar (overrides [output] "
                   "progress)")
    r.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from its last checkpoint (a completed stage, or a cycle of a long one)")
    r.add_argument("--overwrite", action="store_true", help="replace the run already in the output "
                   "directory (its granbreak files are removed first; other files stay)")
    r.add_argument("--vtk", action="store_true", help="ParaView files (grains.pvd, contacts.pvd) "
                   "at each stage end, as [output] vtk = true")
    r.set_defaults(func=_run)
    a = sub.add_parser("animate", help="movie of a run from its VTK files: DIR/compression.mp4 "
                       "(.gif without ffmpeg)")
    a.add_argument("dir", help="output directory of a run made with --vtk or [output] vtk = true")
    a.add_argument("--color", default="generation", choices=("generation", "d", "strength",
                                                             "load_factor"),
                   help="grain colour (default: generation)")
    a.add_argument("--fps", type=float, default=None, help="frames per second (default: 2 for "
                   "up to 20 frames, else 10)")
    a.add_argument("--gif", action="store_true", help="write compression.gif even with ffmpeg")
    a.set_defaults(func=_animate)
    d = sub.add_parser("diagnose", help="why a run's fragments stop breaking: re-breakage by "
                       "generation, survival by size, load factor against coordination, chips "
                       "(DIR/diagnostics.md and .png)")
    d.add_argument("dir", help="output directory of a run (its events.csv and checkpoint.npz)")
    d.set_defaults(func=_diagnose)
    w = sub.add_parser("sweep", help="parameter sweep of a scenario on Dask (grid of [vary] keys)")
    w.add_argument("sweep", help="sweep TOML: scenario, [set], [vary] (see docs/sweeps.md)")
    w.add_argument("--out", default=None, help="output directory (default: out/<sweep file stem>)")
    w.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, "
                   "e.g. tcp://host:8786 (default: a LocalCluster on this machine)")
    w.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes "
                   "(default: one per core)")
    w.add_argument("--quiet", action="store_true", help="no progress line")
    w.set_defaults(func=_sweep)
    c = sub.add_parser("scenarios", help="list the packaged scenarios, or print one's TOML")
    c.add_argument("name", nargs="?", default=None, help="a packaged scenario name")
    c.set_defaults(func=_scenarios)
    # listed for --help; main() hands `granbreak disc ...` to granbreak.lab.figures's own parser
    sub.add_parser("disc", help="single-particle (disc) figures: granbreak disc [NAMES...] --out DIR",
                   add_help=False)
    return p


def main(argv=None) -> int:
    """The command; an expected failure is one line on stderr and a non-zero exit: 2 bad input
    or output location, 1 a DEM fault, failed breakage checks or an error inside the run, 130
    Ctrl-C, 143 SIGTERM."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv[:1] == ["disc"]:              # its own parser: options may come first
            return importlib.import_module("granbreak.lab.figures").main(argv[1:]) or 0
        ns = parser().parse_args(argv)
        return ns.func(ns) or 0
    except (ValueError, TypeError) as err:
        print(f"granbreak: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"granbreak: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granbreak: interrupted", file=sys.stderr)
        return 130
    except Exception as err:                  # noqa: BLE001 — one line; run.json keeps the traceback
        where = getattr(err, "traceback_in", None)
        print(f"granbreak: error inside the run: {type(err).__name__}: {err}"
              + (f" (traceback in {where})" if where else ""), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
