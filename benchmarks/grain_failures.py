"""Does the library raise on the benchmarks' grains? The hook and scaling sections skip (and count)
grains whose check raises; this checks the grains they draw and says which raise and where.

    python benchmarks/grain_failures.py [--grains 2000] [--save] [--replay benchmarks/cases/*.json]

Draws `--grains` grains from each stream the sections use (`problems.dem_grain`: the hook
section's seed at 64 elements / grid 32, the scaling section's at 32 elements / grid 16), checks
each with a new model (eps = 1: most break, so lines and fragments are cut too) and counts the
exceptions by type and raising function. `--save` writes each failing grain as a JSON case
(vertices, contacts, elements, grid, error) under benchmarks/cases/; `--replay` checks cases again.
"""
from __future__ import annotations

import argparse
import collections
import json
import traceback
from pathlib import Path

import numpy as np

import granbreak as gb
from problems import NU, SCENARIO_ELEMENTS, SCENARIO_GRID, dem_grain

CASES = Path(__file__).resolve().parent / "cases"
STREAMS = ((0, 64, 32), (1, SCENARIO_ELEMENTS, SCENARIO_GRID))     # (seed, elements, grid)


def check(case: dict):
    """The exception a case's check raises, or None."""
    contacts = [gb.Contact(p, f) for p, f in case["contacts"]]
    try:
        gb.BreakageModel(gb.Material(nu=NU, eps=1.0), elements=case["elements"], grid=case["grid"]).check(
            np.array(case["vertices"]), contacts)
    except Exception as e:                                   # noqa: BLE001 — what this script counts
        return e
    return None


def where(e: Exception) -> str:
    f = traceback.extract_tb(e.__traceback__)[-1]
    return f"{Path(f.filename).name}:{f.lineno} {f.name}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", type=int, default=2000, help="grains per stream")
    ap.add_argument("--save", action="store_true", help="write failing grains to benchmarks/cases/")
    ap.add_argument("--replay", nargs="*", type=Path, help="check these JSON cases instead")
    args = ap.parse_args(argv)
    if args.replay:
        for p in args.replay:
            e = check(json.loads(p.read_text()))
            print(f"{p}: " + ("no error" if e is None else f"{type(e).__name__} at {where(e)}: {e}"))
        return 0
    counts = collections.Counter()
    for seed, elements, grid in STREAMS:
        rng = np.random.default_rng(seed)
        before = sum(counts.values())
        for i in range(args.grains):
            v, c = dem_grain(rng)
            case = dict(seed=seed, index=i, elements=elements, grid=grid, vertices=v.tolist(),
                        contacts=[(list(map(float, x.point)), list(map(float, x.force))) for x in c])
            e = check(case)
            if e is None:
                continue
            key = (type(e).__name__, where(e))
            counts[key] += 1
            if args.save:
                CASES.mkdir(exist_ok=True)
                case["error"] = f"{type(e).__name__} at {key[1]}: {e}"
                (CASES / f"{key[0]}_{seed}_{i}.json").write_text(json.dumps(case, indent=1) + "\n")
        print(f"seed {seed}, {elements} elements / grid {grid}: {args.grains} grains, "
              f"{sum(counts.values()) - before} raised")
    for (kind, at), n in counts.most_common():
        print(f"{n} x {kind} at {at}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
