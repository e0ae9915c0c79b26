"""The `granbreak` command: `granbreak run [SCENARIO] [--out DIR]`, `granbreak disc ...`."""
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
    print(f"  NCL slope d log e / d log sigma past yield (stage {sm['yield_stage']}): "
          f"{sm['ncl_slope_past_yield']:.4f}; fractal dimension of final PSD: "
          f"{sm['fractal_dimension']:.3f}")
    print(f"  conservation: area_rel_error {c['area_rel_error']:.2e}, momentum_rel_change "
          f"{c['momentum_rel_change']:.2e}, max_ke_increase {c['max_ke_increase']:.2e} J")
    print(f"  outputs in {out}/")
    return 0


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
