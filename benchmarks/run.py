"""granbreak benchmarks: BEM solver, hook cost per check, scaling over grains, BEM vs FEM.

    python benchmarks/run.py [--quick] [--out docs/performance.md] [--sections 1,2,3,4]

Prints markdown tables; with --out also writes them, with a machine description, to a file.
The machine this runs on is small and shared, so every section measures the things it compares
side by side, in interleaved rounds of one run, and reports medians (minimum for the long scaling
passes) together with ratios. A fixed reference workload (a single-threaded 300x300 LU solve)
is timed in the same rounds so absolute times can be compared between runs as multiples of it.
`--tiny` shrinks every size further (for the smoke test; its numbers mean nothing).
"""
from __future__ import annotations

import argparse
import datetime
import gc
import importlib.util
import inspect
import json
import subprocess
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import shapely
from threadpoolctl import ThreadpoolController, threadpool_limits

import granbreak as gb

import dem

ROOT = Path(__file__).resolve().parents[1]
R = 1.0
NU = 0.25


def _oracles():
    spec = importlib.util.spec_from_file_location("granbreak_oracles", ROOT / "tests" / "oracles.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


ORACLES = _oracles()
BLAS = ThreadpoolController()   # built once: its limit() is cheap, unlike a new threadpool_limits()

TARGETS = {
    "cold556_500": 0.25,      # s, cold build+solve, 556 elements, 500 points (≈)
    "warm": 1e-3,             # s, one warm evaluation M @ t at 1000 points (≈)
    "cached_dem": 2e-3,       # s, cached check of a DEM-size grain (≤)
    "cold_hook556": 0.3,      # s, cold hook check at 556 elements (≤)
    "exponent": 1.1,          # scaling exponent of check_many (≤)
    "fem_ratio": 20.0,        # FEM time / BEM time at equal accuracy (≥)
    "dem_ratio": dem.TARGET,  # end-to-end wall time, landscape / averaged stress (≤)
}
SCENARIO_ELEMENTS, SCENARIO_GRID = 128, 24  # the [model] the scenarios use (BreakageModel's default)


# --------------------------------------------------------------------------------------------
# timing helpers
# --------------------------------------------------------------------------------------------
_REF_A = np.random.default_rng(12345).standard_normal((300, 300)) + 300 * np.eye(300)
_REF_B = np.ones(300)


def reference():
    """The fixed reference workload: one single-threaded LU solve of a 300x300 system."""
    with threadpool_limits(1):
        sla.solve(_REF_A, _REF_B, check_finite=False)


def clock(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def rounds(tasks: dict, repeats: int, inner: dict | None = None) -> dict:
    """Median seconds per call of each task, timed in interleaved rounds (plus the reference).

    inner[name] = k times k calls per sample (for sub-millisecond tasks) and divides by k.
    """
    inner = inner or {}
    names = list(tasks) + ["ref"]
    tasks = dict(tasks, ref=reference)
    inner = dict(inner, ref=inner.get("ref", 10))
    samples = {k: [] for k in names}
    for _ in range(repeats):
        for k in names:
            n = inner.get(k, 1)
            fn = tasks[k]
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            samples[k].append((time.perf_counter() - t0) / n)
    return {k: statistics.median(v) for k, v in samples.items()}


def ms(t):
    return f"{1e3 * t:.3g}"


def fmt(x, digits=3):
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return f"{x:.{digits}g}"


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def rel_error(sigma, exact, centre):
    return np.abs(sigma - exact).max(axis=1) / np.abs(centre).max()


# --------------------------------------------------------------------------------------------
# problems
# --------------------------------------------------------------------------------------------
def brazilian(w=0.01):
    return [gb.Contact((0, R), (0, -1.0), width=w), gb.Contact((0, -R), (0, 1.0), width=w)]


def michell(pts, w):
    angles, forces = [np.pi / 2, -np.pi / 2], [(0, -1.0), (0, 1.0)]
    return (ORACLES.michell_spread(pts, angles, forces, R, w),
            ORACLES.michell_spread(np.zeros((1, 2)), angles, forces, R, w))


def hexagon(rng):
    """Random convex hexagon of size ~1 (vertex radii 0.42–0.58, jittered angles)."""
    while True:
        th = (np.arange(6) + rng.uniform(-0.3, 0.3, 6)) * (np.pi / 3) + rng.uniform(0, 2 * np.pi)
        r = rng.uniform(0.42, 0.58, 6)
        v = np.column_stack([r * np.cos(th), r * np.sin(th)])
        e = np.roll(v, -1, axis=0) - v
        en = np.roll(e, -1, axis=0)
        if np.all(e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0] > 0):
            return v


def dem_grain(rng):
    """A DEM-like grain: hexagon with 3–4 contacts on distinct edges, compressive forces of
    magnitude 0.5–1.5 with some friction, projected onto force and moment equilibrium (as point
    forces; the library re-projects for the spread loads)."""
    v = hexagon(rng)
    K = int(rng.integers(3, 5))
    P, F = [], []
    for k in rng.choice(6, K, replace=False):
        a, b = v[k], v[(k + 1) % 6]
        t = (b - a) / np.linalg.norm(b - a)
        n = np.array([t[1], -t[0]])                      # outward normal of a CCW polygon
        P.append(a + rng.uniform(0.3, 0.7) * (b - a))
        F.append(-rng.uniform(0.5, 1.5) * n + rng.uniform(-0.2, 0.2) * t)
    P, F = np.array(P), np.array(F)
    C = gb.bem.resultant_matrix(P - v.mean(axis=0))
    f = F.reshape(-1)
    f = (f - C.T @ np.linalg.solve(C @ C.T, C @ f)).reshape(K, 2)
    return v, [gb.Contact(P[k], f[k]) for k in range(K)]


def good_grain(rng, material, failures):
    """A DEM grain whose landscape check runs (a few raise inside the library; counted)."""
    while True:
        v, c = dem_grain(rng)
        try:
            gb.BreakageModel(material, elements=64).check(v, c)
            return v, c
        except Exception as e:              # noqa: BLE001 — recorded and reported
            failures.append(f"{type(e).__name__}: {e}")


# --------------------------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------------------------
def section_bem(cfg, res):
    v = gb.geometry.disc_polygon(R, 4096)
    contacts = brazilian(0.01)
    pts1000, r1000 = ORACLES.disc_points(1000, 0.9 * R, seed=0)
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
                     ms(tm["warm"]), ms(tm["warm1"]), f"{ms(tm['loaded'])} ({len(nz)})", ms(tm["one"]), tm["cold1000"] / tm["warm"],
                     tm["warm"] / tm["warm1"], tm["cold500"] / tm["ref"]])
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


def section_hook(cfg, res):
    mat = gb.Material(nu=NU, eps=1.0)
    failures = []
    v, contacts = good_grain(np.random.default_rng(cfg["seed"]), mat, failures)
    disc = gb.geometry.disc_polygon(R, 4096)
    bz = brazilian(0.01)
    hold = 1e3                                       # eps far above the grain's ψ*: it holds
    cases = [dict(key=f"hexagon{n}", label=f"hexagon ({len(contacts)} contacts), breaks", n=n, grid=32, v=v,
                  c=contacts, eps=None) for n in cfg["hook_elements"]]
    cases += [dict(key=f"hold_hexagon{n}", label=f"hexagon ({len(contacts)} contacts), holds", n=n, grid=32, v=v,
                   c=contacts, eps=hold) for n in cfg["hook_elements"]]
    cases.append(dict(key=f"dem_hexagon{SCENARIO_ELEMENTS}", label="hexagon, scenario resolution, holds",
                      n=SCENARIO_ELEMENTS, grid=SCENARIO_GRID, v=v, c=contacts, eps=hold))
    cases.append(dict(key=f"disc{cfg['hook_disc']}", label="disc (2 contacts)", n=cfg["hook_disc"], grid=32, v=disc,
                      c=bz, eps=None))
    for k in cases:                                                # warm-up: numba compile excluded
        gb.BreakageModel(mat, elements=k["n"], grid=k["grid"]).check(k["v"], k["c"], k["eps"])
    avg = gb.BreakageModel(mat, criterion="von_mises")
    avg.check(v, contacts)
    tasks, inner, cold = {}, {}, {}
    for k in cases:
        n, g, vv, cc, e = k["n"], k["grid"], k["v"], k["c"], k["eps"]
        cold["cold_" + k["key"]] = (lambda n=n, g=g, vv=vv, cc=cc, e=e:
                                    gb.BreakageModel(mat, elements=n, grid=g).check(vv, cc, e))
        m = gb.BreakageModel(mat, elements=n, grid=g)
        m.check(vv, cc, e)                  # a shape builds its displacement-to-stress map on its first check
        tasks["cached_" + k["key"]] = (lambda m=m, vv=vv, cc=cc, e=e: m.check(vv, cc, e))
        inner["cached_" + k["key"]] = 5
    tasks["averaged"] = lambda: avg.check(v, contacts)
    inner["averaged"] = 50
    tm = rounds(tasks, cfg["repeats_small"], inner)
    tm.update({k: t for k, t in rounds(cold, cfg["repeats_big"]).items() if k != "ref"})
    rows = []
    for k in cases:
        c, w = tm["cold_" + k["key"]], tm["cached_" + k["key"]]
        rows.append([k["label"], k["n"], k["grid"], ms(c), ms(w), c / w, w / tm["averaged"]])
    res["hook"] = tm
    base = f"hexagon{cfg['hook_elements'][0]}"
    verdict = gb.BreakageModel(mat, elements=cfg["hook_elements"][0]).check(v, contacts)
    out = ["## 2. Hook cost per check (`BreakageModel.check`, landscape criterion)", "",
           f"Times in ms. *cold* = new model each call (operator, samples, displacement-to-stress map built; numba compiled "
           f"beforehand; median of {cfg['repeats_big']} interleaved rounds); *cached* = same model and vertices, repeated "
           f"call (median of {cfg['repeats_small']} rounds of 5 calls). *breaks*: eps = 1, the grain breaks "
           f"(load factor {verdict.load_factor:.3g}), so the check also traces the fragmenting lines along the ridges "
           f"and cuts {len(verdict.fragments)} fragments — once in a grain's life; *holds*: eps = {hold:g}, the check "
           "every other step of the grain's life. *scenario resolution*: the `[model]` of the shipped scenarios.", "",
           table(["grain", "elements", "grid", "cold", "cached", "cold / cached", "cached / averaged"], rows), "",
           f"Averaged-stress baseline (`criterion=\"von_mises\"`) on the same hexagon: {ms(tm['averaged'])} ms; "
           f"landscape cached ({cfg['hook_elements'][0]} el.) / averaged = "
           f"**{tm['cached_' + base] / tm['averaged']:.3g}**."]
    if failures:
        out += ["", f"Grains skipped because the check raised: {len(failures)} (first: `{failures[0][:120]}`)."]
    return "\n".join(out)


def big_cache_model(mat, n):
    """A landscape model whose shape cache holds n grains (the keyword has changed over versions)."""
    params = inspect.signature(gb.BreakageModel).parameters
    kw = {}
    if "cache_size" in params:
        kw["cache_size"] = n + 10
    if "cache_bytes" in params:
        kw["cache_bytes"] = max(n, 1) * (16 << 20)
    return gb.BreakageModel(mat, elements=SCENARIO_ELEMENTS, grid=SCENARIO_GRID, **kw)


def cache_bytes(model) -> float:
    """Bytes held by the model's shape cache (private attributes, so NaN if they moved)."""
    try:
        total = 0
        for sh in model._shapes.values():
            if hasattr(sh, "held_bytes"):
                total += sh.held_bytes
            elif hasattr(sh, "nbytes"):
                total += sh.nbytes
            else:
                total += sh.traction_map.nbytes + sh.op.H.nbytes + sh.op.G.nbytes
        return float(total)
    except Exception:                             # noqa: BLE001
        return float("nan")


def section_scaling(cfg, res):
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
    cache_mb = cache_bytes(model) / 1e6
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
    res["scaling"] = {"T": T, "slope": slope, "slope_med": slope_med}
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
           f"({cache_mb / len(pool):.2f} MB per grain, almost all of it the traction map)."]
    if failures:
        out += ["", f"Grains skipped because the check raised: {len(failures)} of {len(failures) + len(pool)} "
                f"(first: `{failures[0][:120]}`)."]
    return "\n".join(out)


# --- section 4: BEM vs FEM ------------------------------------------------------------------
W_FEM = 0.1 * R


def fem_stress(nref, pts):
    """scikit-fem P2 plane-stress solution of the Brazilian disc, stress (M,3) at pts.

    MeshTri.init_circle(nref); the boundary nodes nearest the four arc ends are moved onto them so
    the loaded facets are exactly the arcs' chords; uniform traction F/(chord length) on them;
    rigid modes removed by pinning the centre node (both components) and the y-component of the
    node at (R, 0) (the load is exactly equilibrated, so the pins carry no force). The gradient of
    P2 is P1 per triangle, so its L2 projection on discontinuous P1 is exact; probed at the points.
    """
    from skfem import (Basis, ElementTriDG, ElementTriP1, ElementTriP2, ElementVector, FacetBasis,
                       LinearForm, MeshTri, asm, condense, solve)
    from skfem.helpers import sym_grad
    from skfem.models.elasticity import linear_elasticity

    m = MeshTri.init_circle(nref)
    p = m.p.copy()
    b = m.boundary_nodes()
    ang = np.arctan2(p[1, b], p[0, b])
    half = W_FEM / (2 * R)
    for c in (np.pi / 2, -np.pi / 2):
        for e in (c - half, c + half):
            k = b[np.argmin(np.abs(np.angle(np.exp(1j * (ang - e)))))]
            p[:, k] = R * np.cos(e), R * np.sin(e)
    m = MeshTri(p, m.t)
    el = ElementVector(ElementTriP2())
    basis = Basis(m, el, intorder=4)
    E = 1.0
    lam = E * NU / (1 - NU**2)              # plane-stress λ*
    mu = E / (2 * (1 + NU))
    K = asm(linear_elasticity(lam, mu), basis)
    bf = m.boundary_facets()
    mid = m.p[:, m.facets[:, bf]].mean(axis=1)
    fang = np.arctan2(mid[1], mid[0])
    f = np.zeros(basis.N)
    for c, F in ((np.pi / 2, (0.0, -1.0)), (-np.pi / 2, (0.0, 1.0))):
        sel = bf[np.abs(np.angle(np.exp(1j * (fang - c)))) < half]
        if len(sel) == 0:
            raise ValueError(f"init_circle({nref}) is too coarse for a contact of width {W_FEM}; use n >= 4.")
        L = np.linalg.norm(m.p[:, m.facets[0, sel]] - m.p[:, m.facets[1, sel]], axis=0).sum()
        tr = np.array(F) / L

        @LinearForm
        def traction(v, w, tr=tr):
            return tr[0] * v[0] + tr[1] * v[1]

        f += asm(traction, FacetBasis(m, el, facets=sel, intorder=4))
    ic = int(np.argmin(np.linalg.norm(m.p, axis=0)))
    ir = int(np.argmin(np.linalg.norm(m.p - np.array([[R], [0.0]]), axis=0)))
    nd = basis.nodal_dofs
    u = solve(*condense(K, f, D=np.array([nd[0, ic], nd[1, ic], nd[1, ir]])))
    b0 = basis.with_element(ElementTriDG(ElementTriP1()))
    eps = sym_grad(basis.interpolate(u))
    tr_e = eps[0, 0] + eps[1, 1]
    comps = [b0.project(2 * mu * eps[0, 0] + lam * tr_e), b0.project(2 * mu * eps[1, 1] + lam * tr_e),
             b0.project(2 * mu * eps[0, 1])]
    P = b0.probes(pts.T)
    return np.column_stack([P @ s for s in comps]), m.t.shape[1]


def section_fem(cfg, res):
    try:
        import skfem
    except ImportError:
        return ("## 4. BEM vs FEM\n\nSkipped: scikit-fem is not installed "
                "(`pip install scikit-fem`, the `bench` extra).")
    goal = 1e-3
    pts, _ = ORACLES.disc_points(1000, 0.5 * R, seed=3)
    exact, centre = michell(pts, W_FEM)
    v = gb.geometry.disc_polygon(R, 4096)
    contacts = brazilian(W_FEM)
    gb.bem.solve(v, contacts, pts[:10], NU, elements=16)
    bem_rows, bem_pick = [], None
    for n in cfg["fem_bem_elements"]:
        t0 = time.perf_counter()
        s = gb.bem.solve(v, contacts, pts, NU, elements=n).stress
        dt = time.perf_counter() - t0
        err = rel_error(s, exact, centre).max()
        bem_rows.append([n, err, ms(dt)])
        if err <= goal:
            bem_pick = (n, err)
            break
    fem_stress(4, pts[:5])                              # imports, first-call overheads
    fem_rows, fem_pick = [], None
    for nref in cfg["fem_nref"]:
        t0 = time.perf_counter()
        s, ntri = fem_stress(nref, pts)
        dt = time.perf_counter() - t0
        err = rel_error(s, exact, centre).max()
        fem_rows.append([nref, ntri, err, ms(dt)])
        if err <= goal:
            fem_pick = (nref, err, dt, ntri)
            break
    if fem_pick is None:            # not reached within the sizes tried: compare with the finest
        nref, ntri, err, dt = fem_rows[-1]
        fem_pick = (nref, err, float(dt) / 1e3, ntri)
    out = ["## 4. BEM vs FEM (Brazilian disc, contact width 0.1 R, error over r ≤ 0.5 R, 1000 points)", "",
           f"Goal: max error ≤ {goal:g} of the largest centre stress component vs the distributed Michell "
           f"solution. FEM: scikit-fem {skfem.__version__}, P2 triangles on `MeshTri.init_circle(n)`, plane stress, "
           "direct sparse solve (`skfem.solve`), stress by exact DG-P1 projection and probing. Both timings "
           "include everything from the geometry to the stress at the 1000 points.", "",
           "Search (single runs):", "",
           table(["BEM elements", "error", "time [ms]"], bem_rows), "",
           table(["FEM refinements n", "triangles", "error", "time [ms]"], fem_rows), ""]
    if bem_pick is None:
        out.append("BEM did not reach the goal within the element counts tried; no ratio.")
        return "\n".join(out)
    n, e_bem = bem_pick
    nref, e_fem, t_fem_single, ntri = fem_pick
    tasks = {"bem": lambda: gb.bem.solve(v, contacts, pts, NU, elements=n)}
    reps = cfg["repeats_fem"]
    if reps > 1 and t_fem_single < 30:
        tasks["fem"] = lambda: fem_stress(nref, pts)
        tm = rounds(tasks, reps)
        t_fem = tm["fem"]
    else:
        tm = rounds(tasks, cfg["repeats_big"])
        t_fem = t_fem_single
    ratio = t_fem / tm["bem"]
    res["fem"] = {"ratio": ratio}
    reached = "reached" if e_fem <= goal else "NOT reached (finest tried)"
    out += [table(["method", "size", "error", "time [ms]"],
                  [["BEM", f"{n} elements", e_bem, ms(tm["bem"])],
                   ["FEM P2", f"n = {nref} ({ntri} triangles), goal {reached}", e_fem, ms(t_fem)]]), "",
            f"FEM time / BEM time at the goal accuracy: **{ratio:.3g}** (target ≥ {TARGETS['fem_ratio']:g}; "
            f"medians of {reps if 'fem' in tasks else 1} FEM and {reps if 'fem' in tasks else cfg['repeats_big']} "
            "BEM runs, interleaved)."]
    return "\n".join(out)


def target(name, measured, goal, unit, kind="max"):
    """One target row: {name, measured, target, unit, met}; kind "max" (≤ goal), "min" (≥ goal) or
    "approx" (≈ goal: met within 20 %)."""
    if kind == "max":
        met, shown = measured <= goal, f"≤ {goal:g}"
    elif kind == "min":
        met, shown = measured >= goal, f"≥ {goal:g}"
    else:
        met, shown = measured <= 1.2 * goal, f"≈ {goal:g}"
    return dict(name=name, measured=float(measured), target=shown, unit=unit, met=bool(met))


def target_rows(res) -> list[dict]:
    """Every target row the sections measured."""
    rows = []
    bem = res.get("bem", {})
    if 556 in bem:
        t = bem[556]
        rows.append(target("cold 556-element analysis, 500 pts", 1e3 * t["cold500"],
                           1e3 * TARGETS["cold556_500"], "ms", "approx"))
        rows.append(target("warm evaluation, 556 el., 1000 pts, loaded columns", 1e3 * t["loaded"],
                           1e3 * TARGETS["warm"], "ms", "approx"))
    hook = res.get("hook", {})
    for prefix, what in (("cached_hold_hexagon", "holds"), ("cached_hexagon", "breaks, fragments cut")):
        cached = [k for k in hook if k.startswith(prefix)]
        if cached:
            k = min(cached, key=lambda s: int(s.removeprefix(prefix)))
            rows.append(target(f"warm (cached) DEM-size check, {k.removeprefix(prefix)} el., grain {what}",
                               1e3 * hook[k], 1e3 * TARGETS["cached_dem"], "ms"))
    cold = [k for k in hook if k.startswith("cold_disc")]
    if cold:
        k = cold[0]
        rows.append(target(f"cold hook check, disc {k.removeprefix('cold_disc')} el.", 1e3 * hook[k],
                           1e3 * TARGETS["cold_hook556"], "ms"))
    if "scaling" in res:
        rows.append(target("scaling exponent of check_many over grains", res["scaling"]["slope_med"],
                           TARGETS["exponent"], "-"))
    if "dem" in res:
        rows.append(target("end to end, landscape / averaged-stress wall time", res["dem"]["ratio"],
                           TARGETS["dem_ratio"], "x"))
    if "fem" in res:
        rows.append(target("FEM / BEM time at 1e-3", res["fem"]["ratio"], TARGETS["fem_ratio"], "x", "min"))
    return rows


def summary(rows) -> str:
    if not rows:
        return ""
    return "## Targets\n\n" + table(["what", "target", "measured", "met"],
                                     [[r["name"], f"{r['target']} {r['unit']}", fmt(r["measured"]),
                                       "yes" if r["met"] else "no"] for r in rows])


def pymunk_version() -> str:
    try:
        import pymunk
        return pymunk.version
    except ImportError:
        return "not installed"


def machine():
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba
    import scipy
    try:
        import skfem
        fem = skfem.__version__
    except ImportError:
        fem = "not installed"
    try:
        load = "%.2f %.2f %.2f" % os.getloadavg()
    except OSError:
        load = "?"
    try:
        avail = len(os.sched_getaffinity(0))
    except AttributeError:
        avail = os.cpu_count()
    t_ref = rounds({}, 7)["ref"]
    src = Path(gb.__file__).resolve().parent
    rev = os.environ.get("GRANBREAK_BENCH_REV")        # set when benchmarking an exported commit
    if not rev:
        try:
            head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=src, capture_output=True,
                                  text=True, timeout=10).stdout.strip()
            dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=src,
                                   capture_output=True, text=True, timeout=10).stdout.strip()
            rev = (f"git {head}" + (" with uncommitted changes" if dirty else "")) if head else "not a git tree"
        except (OSError, subprocess.SubprocessError):
            rev = "unknown"
    rev = f"{rev}, from {src}"
    blas = ", ".join(f"{i['internal_api']} {i.get('version', '')} ({i['num_threads']} threads)"
                     for i in BLAS.info() if i.get("user_api") == "blas") or "unknown"
    env = ", ".join(f"{k}={os.environ[k]}" for k in ("NUMBA_NUM_THREADS", "NUMBA_THREADING_LAYER",
                                                      "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
                    if k in os.environ) or "none set"
    return "\n".join([
        f"- date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
        f"- nproc: {avail} (cpu_count {os.cpu_count()}); load average at start: {load}",
        f"- CPU: {cpu}",
        f"- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"numba {numba.__version__}, shapely {shapely.__version__}, pymunk {pymunk_version()}, scikit-fem {fem}, "
        f"granbreak {gb.__version__} ({rev})",
        f"- numba: {numba.config.NUMBA_NUM_THREADS} threads (the threading layer used is named at the end); "
        f"BLAS: {blas}",
        f"- thread environment variables: {env}",
        f"- reference workload (single-threaded 300x300 LU solve): {ms(t_ref)} ms",
    ])


def config(quick: bool, tiny: bool) -> dict:
    cfg = dict(seed=0, bem_elements=(100, 200, 556), hook_elements=(64, 128), hook_disc=556,
               scaling=(500, 1000, 2000, 4000), repeats_big=5, repeats_small=7, repeats_scaling=2, chunk=50,
               repeats_fem=3, fem_bem_elements=(16, 24, 32, 48, 64, 96, 128, 192, 256),
               fem_nref=(4, 5, 6, 7), dem_scenario="oedometer_small", dem_grains=None, repeats_dem=2)
    if quick:
        cfg.update(scaling=(50, 100, 200, 400), repeats_big=2, repeats_small=5, repeats_scaling=1, chunk=10,
                   fem_nref=(4, 5, 6), repeats_fem=1, repeats_dem=1)
    if tiny:
        cfg.update(bem_elements=(32, 64), hook_elements=(32,), hook_disc=64, scaling=(4, 8, 16), chunk=4,
                   repeats_big=2, repeats_small=2, repeats_scaling=1, fem_bem_elements=(16, 32),
                   fem_nref=(4,), repeats_fem=1, dem_grains=10, repeats_dem=1)
    return cfg


NOTES_MARK = "<!-- notes: everything from this line on is hand-written and kept when run.py rewrites the file -->"
SECTIONS = {"1": section_bem, "2": section_hook, "3": section_scaling, "4": section_fem, "5": dem.section}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller scaling sizes and fewer repeats (< 60 s)")
    ap.add_argument("--tiny", action="store_true", help="tiny sizes for the smoke test (numbers meaningless)")
    ap.add_argument("--out", type=Path, help="also write the report (markdown) to this file")
    ap.add_argument("--sections", default="1,2,3,4,5", help="comma-separated subset of 1,2,3,4,5")
    ap.add_argument("--json", type=Path, help="also write every target row as JSON: "
                    "[{name, measured, target, unit, met}, ...]")
    args = ap.parse_args(argv)
    cfg = config(args.quick, args.tiny)
    wanted = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in wanted if s not in SECTIONS]
    if bad:
        ap.error(f"unknown sections {bad}; choose from 1,2,3,4,5")
    t_start = time.perf_counter()
    mode = "tiny" if args.tiny else ("quick" if args.quick else "full")
    head = ["# granbreak performance", "",
            f"Generated by `python benchmarks/run.py{' --quick' if args.quick else ''}"
            f"{' --tiny' if args.tiny else ''}{' --out ' + str(args.out) if args.out else ''}` ({mode} run). "
            "Targets and the meaning of each number: benchmarks/README.md.", "",
            "## Machine", "", machine()]
    print("\n".join(head), "\n", flush=True)
    res, parts = {}, []
    for s in wanted:
        t0 = time.perf_counter()
        text = SECTIONS[s](cfg, res)
        text += f"\n\n_(section {s} took {time.perf_counter() - t0:.1f} s)_"
        parts.append(text)
        print(text, "\n", flush=True)
    rows = target_rows(res)
    tail = summary(rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    import numba
    try:
        layer = f" numba threading layer used: {numba.threading_layer()}."
    except ValueError:
        layer = " No threaded numba kernel ran."
    total = f"Total run time: {time.perf_counter() - t_start:.0f} s.{layer}"
    print(tail, "\n\n" + total, flush=True)
    if args.out:
        notes = ""
        if args.out.exists():                   # hand-written notes below the mark survive a rerun
            old = args.out.read_text()
            if NOTES_MARK in old:
                notes = "\n" + old[old.index(NOTES_MARK):]
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(head) + "\n\n" + (tail + "\n\n" if tail else "") + "\n\n".join(parts)
                            + "\n\n" + total + "\n" + notes)
    return res


if __name__ == "__main__":
    main()
