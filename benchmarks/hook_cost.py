"""Section 2: the cost of one `BreakageModel.check` on a DEM-like grain and on the disc, cold (a new
model) and cached (the same model and vertices again), against the averaged-stress baseline."""
from __future__ import annotations

import numpy as np

import granbreak as gb
from harness import ms, rounds, table, target
from problems import NU, R, SCENARIO_ELEMENTS, SCENARIO_GRID, brazilian, good_grain

SIZES = {"full": dict(hook_elements=(64, 128), hook_disc=556),
         "tiny": dict(hook_elements=(32,), hook_disc=64)}
TARGETS = {
    "cached_dem": 2e-3,       # s, cached check of a DEM-size grain (≤)
    "cold_hook556": 0.3,      # s, cold hook check at 556 elements (≤)
}
HOLD = 1e3                    # eps far above the grain's ψ*: it holds


def section(cfg, res):
    """Markdown of section 2; res["hook"] gets the median times [s] keyed cold_<case>, cached_<case>,
    averaged."""
    mat = gb.Material(nu=NU, eps=1.0)
    failures = []
    v, contacts = good_grain(np.random.default_rng(cfg["seed"]), mat, failures)
    disc = gb.geometry.disc_polygon(R, 4096)
    bz = brazilian(0.01)
    cases = [dict(key=f"hexagon{n}", label=f"hexagon ({len(contacts)} contacts), breaks", n=n, grid=32, v=v,
                  c=contacts, eps=None) for n in cfg["hook_elements"]]
    cases += [dict(key=f"hold_hexagon{n}", label=f"hexagon ({len(contacts)} contacts), holds", n=n, grid=32, v=v,
                   c=contacts, eps=HOLD) for n in cfg["hook_elements"]]
    cases.append(dict(key=f"dem_hexagon{SCENARIO_ELEMENTS}", label="hexagon, scenario resolution, holds",
                      n=SCENARIO_ELEMENTS, grid=SCENARIO_GRID, v=v, c=contacts, eps=HOLD))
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
           f"and cuts {len(verdict.fragments)} fragments — once in a grain's life; *holds*: eps = {HOLD:g}, the check "
           "every other step of the grain's life. *scenario resolution*: the `[model]` of the shipped scenarios.", "",
           table(["grain", "elements", "grid", "cold", "cached", "cold / cached", "cached / averaged"], rows), "",
           f"Averaged-stress baseline (`criterion=\"von_mises\"`) on the same hexagon: {ms(tm['averaged'])} ms; "
           f"landscape cached ({cfg['hook_elements'][0]} el.) / averaged = "
           f"**{tm['cached_' + base] / tm['averaged']:.3g}**."]
    if failures:
        out += ["", f"Grains skipped because the check raised: {len(failures)} (first: `{failures[0][:120]}`)."]
    return "\n".join(out)


def targets(res):
    """The cached DEM-size checks (holding, breaking) at the fewest elements, and the cold disc check."""
    hook = res.get("hook", {})
    rows = []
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
    return rows
