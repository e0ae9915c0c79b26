"""The `granbreak` command: `granbreak run [SCENARIO] [--out DIR]`, `granbreak disc ...`,
`granbreak animate DIR`, `granbreak sweep SWEEP.toml`, `granbreak scenarios [NAME]`."""
from __future__ import annotations

import argparse
import importlib
import sys
import time


def _run(ns) -> int:
    from granbreak import scenario
    from granbreak.dem import run_scenario
    sc = scenario.load(ns.scenario)
    if ns.vtk:
        sc = sc.replace(output={"vtk": True})
    out = ns.out or f"out/{sc.name}"
    t0 = time.perf_counter()
    res, sm, ctrl, csm = run_scenario(sc, out, progress=not ns.quiet)
    wall = time.perf_counter() - t0
    c = res.conservation
    print(f"{sc.name}: {len(res.stages)} stages, {res.n_parents} breakages "
          f"({res.n_initial} -> {res.stages[-1].n_grains} grains), wall time {wall:.1f} s")
    print(f"  final e = {sm['final_void_ratio']:.4f}"
          + (f" (unbreakable control {csm['final_void_ratio']:.4f})" if csm else ""))
    nf, ff = sm["ncl_fit"], sm["fractal_fit"]
    print(f"  yield (stage {sm['yield_stage']}, sigma_v {nf.yield_stress:.3g} Pa); NCL slope d log e / d log sigma "
          f"past yield: {nf.slope:.3f} over {nf.n} stages, McDowell -(2-D)/b: {nf.predicted:.3f}")
    print(f"  fractal dimension of the final PSD: D = {ff.dimension:.3f} (R^2 {ff.r2:.3f}, "
          f"{ff.decades:.2f} decades of size below d_small)")
    print(f"  conservation: area_rel_error {c['area_rel_error']:.2e}, momentum_rel_change "
          f"{c['momentum_rel_change']:.2e}, max_ke_increase {c['max_ke_increase']:.2e} J")
    print(f"  outputs in {out}/")
    return 0


def _animate(ns) -> int:
    from granbreak.dem.animate import animate
    path = animate(ns.dir, color=ns.color, fps=ns.fps, fmt="gif" if ns.gif else None)
    print(f"wrote {path}")
    return 0


def _scenarios(ns) -> int:
    from importlib import resources
    from granbreak import scenario
    if ns.name is None:
        names = scenario.packaged_names()
        width = max(len(n) for n in names)
        for name in names:
            print(f"{name:<{width}}  {scenario.load(name).data['']['description']}")
        return 0
    if ns.name not in scenario.packaged_names():
        raise ValueError(f"no packaged scenario {ns.name!r}; packaged: "
                         f"{', '.join(scenario.packaged_names())}.")
    print((resources.files("granbreak") / "scenarios" / f"{ns.name}.toml").read_text(
        encoding="utf-8"), end="")
    return 0


def _sweep(ns) -> int:
    from granbreak import sweep
    rows = sweep.run_sweep(ns.sweep, out=ns.out, scheduler=ns.scheduler, workers=ns.workers,
                           progress=not ns.quiet)
    failed = [r for r in rows if r["status"] != "completed"]
    print(f"{len(rows)} runs, {len(rows) - len(failed)} completed, {len(failed)} failed; "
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
    r.add_argument("--quiet", action="store_true", help="no progress bar")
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
    # listed for --help; main() hands `granbreak disc ...` to granbreak.disc_cli's own parser
    sub.add_parser("disc", help="single-particle (disc) figures: granbreak disc [NAMES...] --out DIR",
                   add_help=False)
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv[:1] == ["disc"]:              # its own parser: options may come first
            return importlib.import_module("granbreak.disc_cli").main(argv[1:]) or 0
        ns = parser().parse_args(argv)
        return ns.func(ns) or 0
    except ValueError as err:
        print(f"granbreak: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
