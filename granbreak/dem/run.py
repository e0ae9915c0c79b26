"""Run a scenario (and its unbreakable control) and write the output files.

Output names are a contract: ncl.csv, psd.csv, events.csv, run.json, ncl.png, psd.png,
packing_stageNN.png; the control run's files go to DIR/control/.
"""
from __future__ import annotations

import csv
import json
import math
import platform
from pathlib import Path

import numpy as np

from granbreak import analysis
from granbreak.dem.oedometer import Oedometer, RunResult

NCL_COLUMNS = ("stage", "sigma_v", "void_ratio", "n_grains", "n_events", "relative_breakage",
               "fractal_dimension", "fractal_d_lo", "fractal_d_hi", "fractal_r2")
PSD_COLUMNS = ("stage", "sigma_v", "d", "percent_finer")
EVENT_COLUMNS = ("step", "stage", "parent", "generation", "d", "load_factor", "n_fragments")


def _versions() -> dict:
    import importlib.metadata as md
    out = {"python": platform.python_version()}
    for pkg in ("granbreak", "numpy", "scipy", "shapely", "pymunk", "numba"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def sizes_of(result: RunResult, scenario) -> np.ndarray:
    """Sieve sizes of psd.csv: log-spaced from the smallest size considered (the unbreakable
    diameter, or a tenth of d_small) to the largest grain."""
    p, m = scenario["packing"], scenario["material"]
    lo = min(m["d_min"] or 0.1 * p["d_small"], min(float(s.d.min()) for s in result.stages))
    return analysis.sieve_sizes(lo, p["d_large"], 40)


def fractal_fit_of(stage, scenario) -> analysis.FractalFit:
    """The fractal fit of one stage's PSD: over the sizes finer than the initial smallest grain
    (d_small, where the fragments are) with at least 1 % finer, leaving out the sparse tail of chips."""
    return analysis.fractal_fit(stage.d, stage.area, d_fit_max=scenario["packing"]["d_small"], f_min=1.0)


def summary(result: RunResult, scenario, control: dict | None = None) -> dict:
    """Per-stage table (the ncl.csv rows: void ratio, B_r, fractal fit) and derived numbers: yield
    (the first stage whose e is 2 % below the control's; without a control, the first with
    breakage), the NCL fitted on log e – log σ from half a decade past yield (analysis.NCLFit, with
    McDowell's −(2 − D)/b from the final D), the final fractal fit, final void ratio."""
    sizes = sizes_of(result, scenario)
    f0 = analysis.percent_finer(result.stages[0].d, result.stages[0].area, sizes)
    d_max = scenario["packing"]["d_large"]
    rows, fits = [], []
    for s in result.stages:
        f = analysis.percent_finer(s.d, s.area, sizes)
        br = analysis.relative_breakage(sizes, f0, f, d_max)
        fit = fractal_fit_of(s, scenario)
        fits.append(fit)
        rows.append(dict(stage=s.stage, sigma_v=s.sigma_v, void_ratio=s.void_ratio,
                         n_grains=s.n_grains, n_events=s.n_events, relative_breakage=br,
                         fractal_dimension=fit.dimension, fractal_d_lo=fit.d_lo, fractal_d_hi=fit.d_hi,
                         fractal_r2=fit.r2))
    sig = np.array([r["sigma_v"] for r in rows])
    e = np.array([r["void_ratio"] for r in rows])
    e_ctrl = None if control is None else [r["void_ratio"] for r in control["rows"]]
    ys = analysis.yield_stage([r["n_events"] for r in rows], e, e_ctrl)
    final = fits[-1]
    nf = analysis.ncl_fit(sig, e, ys, final.dimension, scenario["material"]["b"])
    return dict(rows=rows, sizes=sizes, fits=fits, yield_stage=ys, ncl_fit=nf,
                ncl_slope_past_yield=nf.slope, ncl_slope=analysis.ncl_slope(sig, e, 0),
                fractal_dimension=final.dimension, fractal_fit=final,
                final_void_ratio=float(e[-1]))


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v


def write_result(result: RunResult, scenario, out: Path, control: dict | None = None) -> dict:
    """Write the CSVs, run.json and figures of one run into `out`; returns its summary."""
    out.mkdir(parents=True, exist_ok=True)
    sm = summary(result, scenario, control)
    with open(out / "ncl.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(NCL_COLUMNS)
        for r in sm["rows"]:
            wr.writerow([_fmt(r[c]) for c in NCL_COLUMNS])
    with open(out / "psd.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(PSD_COLUMNS)
        for s in result.stages:
            f = analysis.percent_finer(s.d, s.area, sm["sizes"])
            for d, pf in zip(sm["sizes"], f):
                wr.writerow([s.stage, _fmt(s.sigma_v), _fmt(float(d)), _fmt(float(pf))])
    with open(out / "events.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(EVENT_COLUMNS)
        for ev in result.events:
            wr.writerow([_fmt(ev[c]) for c in EVENT_COLUMNS])
    info = dict(
        scenario=scenario.as_toml_dict(), source=scenario.source, versions=_versions(),
        seed=scenario["packing"]["seed"], conservation=result.conservation,
        n_initial=result.n_initial, n_final=result.stages[-1].n_grains,
        n_parents=result.n_parents, n_fragments=result.n_fragments, escaped=result.escaped,
        check_errors=result.check_errors, rejected_fragments=result.rejected_fragments,
        n_checks=result.n_checks, n_screened=result.n_screened,
        box_width=result.width, wall_time_s=result.wall_time, model_time_s=result.model_time,
        peak_ke_ratio_after_breakage=result.peak_ke_ratio,
        yield_stage=sm["yield_stage"], yield_stress=sm["ncl_fit"].yield_stress,
        yield_rule="control" if control is not None else "first breakage",
        ncl_slope=sm["ncl_slope"], ncl_slope_past_yield=sm["ncl_slope_past_yield"],
        ncl_fit_from_stage=sm["ncl_fit"].start, ncl_fit_stages=sm["ncl_fit"].n,
        mcdowell_slope=sm["ncl_fit"].predicted, mcdowell_agreement=sm["ncl_fit"].agreement,
        fractal_dimension_final=sm["fractal_dimension"], fractal_r2_final=sm["fractal_fit"].r2,
        fractal_fit_range_m=[sm["fractal_fit"].d_lo, sm["fractal_fit"].d_hi],
        fractal_fit_decades=sm["fractal_fit"].decades, final_void_ratio=sm["final_void_ratio"],
        steps=[s.steps for s in result.stages])
    if control is not None:
        info["control"] = {"final_void_ratio": control["final_void_ratio"],
                           "ncl_slope": control["ncl_slope"]}
    (out / "run.json").write_text(json.dumps(_clean(info), indent=2, sort_keys=True) + "\n")
    curves = {scenario.name + ("" if scenario["breakage"]["enabled"] else " (unbreakable)"):
              (np.array([r["sigma_v"] for r in sm["rows"]]), np.array([r["void_ratio"] for r in sm["rows"]]))}
    if control is not None:
        curves["unbreakable control"] = (np.array([r["sigma_v"] for r in control["rows"]]),
                                         np.array([r["void_ratio"] for r in control["rows"]]))
    analysis.plot_ncl(out / "ncl.png", curves, sm["ncl_fit"] if scenario["breakage"]["enabled"] else None)
    analysis.plot_psd(out / "psd.png", sm["sizes"],
                      [(s.sigma_v, analysis.percent_finer(s.d, s.area, sm["sizes"])) for s in result.stages],
                      sm["fits"])
    for stage, sigma, polys, gens, w, h in result.snapshots:
        analysis.plot_packing(out / f"packing_stage{stage:02d}.png", polys, gens, w, h,
                              title=f"stage {stage}, σ_v = {sigma:.2e} Pa")
    return sm


def _clean(x):
    """JSON-safe: non-finite floats become strings."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else str(float(x))
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_scenario(scenario, out: str | Path, model_factory=None, progress: bool | None = None):
    """Run `scenario` into directory `out`; with breakage.control, also the unbreakable control
    on the same packing (into out/control) and both NCLs on ncl.png.

    Returns (result, summary, control_result or None, control_summary or None).
    """
    out = Path(out)
    main = Oedometer(scenario, model_factory=model_factory, progress=progress)
    outputs = scenario["output"]
    if outputs["vtk"] or outputs["movie"]:         # the movie's frames are the VTK files
        from granbreak.dem.vtk import VtkWriter
        VtkWriter(out, every=outputs["vtk_every"]).attach(main)
    res = main.run()
    ctrl_res = ctrl_sm = None
    if scenario["breakage"]["control"] and scenario["breakage"]["enabled"]:
        csc = scenario.replace(breakage={"enabled": False, "control": False})
        ctrl = Oedometer(csc, packing=res.packing, progress=progress)
        ctrl_res = ctrl.run()
        ctrl_sm = write_result(ctrl_res, csc, out / "control")
    sm = write_result(res, scenario, out, control=ctrl_sm)
    if outputs["movie"]:
        from granbreak.dem.animate import animate
        animate(out)
    return res, sm, ctrl_res, ctrl_sm
