"""Section 1: the BEM solver on the Brazilian disc — cold solve, operator and map builds, the warm
product a cached shape makes per check, and the error against the distributed Michell solution."""
from __future__ import annotations

import numpy as np

import granbreak as gb
from granbreak.testing import disc_points
from harness import BLAS, clock, ms, rounds, table, target
from problems import NU, R, brazilian, michell, rel_error

SIZES = {"full": dict(bem_elements=(100, 200, 556)),
         "tiny": dict(bem_elements=(32, 64))}
TARGETS = {
    "cold556_500": 0.25,      # s, cold build+solve, 556 elements, 500 points (≈)
    "warm": 1e-3,             # s, one warm evaluation at 1000 points, loaded columns (≈)
}


def section(cfg, res):
    """Markdown of section 1; res["bem"][n] gets the median times [s] at n elements."""
    v = gb.geometry.disc_polygon(R, 4096)
    contacts = brazilian(0.01)
    pts1000, r1000 = disc_points(1000, 0.9 * R, seed=0)
    pts500 = pts1000[:500]
    exact, centre = michell(pts1000, 0.01)
    gb.bem.solve(v, contacts, pts500[:10], NU, elements=32)      # numba compile / load
    rows, err_rows = [], []
    for n in cfg["bem_elements"]:
        op = gb.bem.Operator(v, NU, "stress", n)
        M = op.traction_map(pts1000)
        a = gb.bem.Analysis(v, contacts, NU, operator=op)
        iv = gb.bem.contact_intervals(op.boundary, contacts, op.default_width(), op.d_eq)
        t = gb.bem.load(op, contacts, 1.0, iv).traction.reshape(-1)    # each contact spread over whole elements
        k_warm = max(1, int(0.02 / max(clock(lambda: M @ t), 1e-6)))

        def warm1():
            with BLAS.limit(limits=1):
                M @ t

        nz = np.flatnonzero(t)
        MF = np.asfortranarray(M)

        def warm_loaded():
            with BLAS.limit(limits=1):
                MF[:, nz] @ t[nz]

        tm = rounds({
            "cold500": lambda: gb.bem.solve(v, contacts, pts500, NU, elements=n),
            "cold1000": lambda: gb.bem.solve(v, contacts, pts1000, NU, elements=n),
            "operator": lambda: gb.bem.Operator(v, NU, "stress", n),
            "map": lambda: op.traction_map(pts1000),
            "warm": lambda: M @ t,
            "warm1": warm1,
            "loaded": warm_loaded,
            "one": lambda: a.stress(pts1000[:1]),
        }, cfg["repeats_big"], inner={"warm": k_warm, "warm1": k_warm, "loaded": k_warm, "one": 5})
        sol = gb.bem.solve(v, contacts, pts1000, NU, elements=n)
        e_cold = rel_error(sol.stress, exact, centre)
        e_warm = rel_error((M @ t).reshape(-1, 3), exact, centre)
        rows.append([n, ms(tm["cold500"]), ms(tm["cold1000"]), ms(tm["operator"]), ms(tm["map"]),
                     ms(tm["warm"]), ms(tm["warm1"]), f"{ms(tm['loaded'])} ({len(nz)})", ms(tm["one"]),
                     tm["cold1000"] / tm["warm"], tm["warm"] / tm["warm1"], tm["cold500"] / tm["ref"]])
        err_rows.append([n, e_cold[r1000 <= 0.5 * R].max(), e_cold.max(), e_warm[r1000 <= 0.5 * R].max(),
                         e_warm.max()])
        res.setdefault("bem", {})[n] = tm
    out = ["## 1. BEM solver (Brazilian disc, 4096-gon, contact width 0.01 R)", "",
           "Times in ms (median of interleaved rounds). *cold* = `gb.bem.solve` (mesh fitted to the contacts, "
           "assembly, solve, stress at the points); *operator* = `gb.bem.Operator` build; *map* = "
           "`op.traction_map` at 1000 points; *warm* = one `M @ t` at 1000 points with numpy's default BLAS "
           "threads, *warm 1 thr* = the same limited to one BLAS thread, *loaded cols* = `MF[:, nz] @ t[nz]` over "
           "the nonzero entries of t only (their number in brackets; MF a column-major copy of M, one thread, "
           "the gather included); *1 pt* = `Analysis.stress` at a single point (the call the landscape makes to "
           "refine saddles: its cost is the kernels' fixed cost per call); "
           "*ref* = the reference workload timed in the same rounds.", "",
           table(["elements", "cold 500 pts", "cold 1000 pts", "operator", "traction map 1000",
                  "warm eval 1000", "warm 1 thr", "loaded cols", "1 pt", "cold1000 / warm", "warm / warm 1 thr",
                  "cold500 / ref"], rows), "",
           "Max error vs the distributed Michell solution, relative to the largest centre stress component "
           "(*cold*: contact-fitted mesh; *warm*: the cached operator's mesh, which ignores the contact edges):", "",
           table(["elements", "cold r ≤ 0.5 R", "cold r ≤ 0.9 R", "warm r ≤ 0.5 R", "warm r ≤ 0.9 R"], err_rows)]
    return "\n".join(out)


def targets(res):
    """Rows of the 556-element solve (none when that size was not run)."""
    t = res.get("bem", {}).get(556)
    if t is None:
        return []
    return [target("cold 556-element analysis, 500 pts", 1e3 * t["cold500"], 1e3 * TARGETS["cold556_500"],
                   "ms", "approx"),
            target("warm evaluation, 556 el., 1000 pts, loaded columns", 1e3 * t["loaded"],
                   1e3 * TARGETS["warm"], "ms", "approx")]
