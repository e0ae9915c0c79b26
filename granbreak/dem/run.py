"""Run a scenario (and its unbreakable control) and write the output files.

Output names are a contract: ncl.csv, psd.csv, events.csv, run.json, ncl.png, psd.png,
packing_stageNN.png, checkpoint.pkl; the control run's files go to DIR/control/.

Nothing is lost: the output directory is checked before the first step; every stage's records
reach disk as the stage ends (each file rewritten atomically, with the stage's checkpoint);
run.json says "status": "running" while the run goes on, then "complete", "interrupted" (Ctrl-C)
or "failed" (a DEM fault or an error, with what and where). `resume=True` continues from the
last checkpoint: after a completed stage, to the same CSVs as an uninterrupted run; between two
breakage cycles of a long stage ([output] checkpoint_minutes), with the stage's next cycle.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import signal
import tempfile
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from granbreak.dem import analysis
from granbreak.dem import checkpoint
from granbreak.dem.faults import DEMFault
from granbreak.dem.oedometer import Oedometer, RunResult

STATUSES = ("running", "complete", "interrupted", "failed")
NCL_COLUMNS = ("stage", "sigma_v", "void_ratio", "n_grains", "n_events", "relative_breakage",
               "fractal_dimension", "fractal_d_lo", "fractal_d_hi", "fractal_r2", "balanced",
               "fractal_decades", "hump_share", "ultimate_overshoot")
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
    p, m = scenario.packing, scenario.material
    lo = min(m.d_min or 0.1 * p.d_small, min(float(s.d.min()) for s in result.stages))
    return analysis.sieve_sizes(lo, p.d_large, 40)


def fractal_fit_of(stage, scenario) -> analysis.FractalFit:
    """The fractal fit of one stage's PSD over its self-similar range below the initial smallest
    grain (d_small, where the fragments are): analysis.self_similar_fit."""
    return analysis.self_similar_fit(stage.d, stage.area, d_hi=scenario.packing.d_small)


def summary(result: RunResult, scenario, control: dict | None = None) -> dict:
    """Per-stage table (the ncl.csv rows: void ratio, Einav's B_r with the ultimate cut at d_min and
    its overshoot, D over the self-similar range below d_small and the hump share, balanced) and derived
    numbers: yield (the first stage whose e is 2 % below the control's; without a control, the
    first with breakage), the NCL fitted on log e – log σ from half a decade past yield
    (analysis.NCLFit, with McDowell's −(2 − D)/b from the final D), the final fractal fit, final
    void ratio."""
    sizes = sizes_of(result, scenario)
    s0, d_max = result.stages[0], scenario.packing.d_large
    d_min = scenario.material.d_min or 0.1 * scenario.packing.d_small     # B_r's smallest size
    rows, fits = [], []
    for s in result.stages:
        br = analysis.relative_breakage_of(s0.d, s0.area, s.d, s.area, d_min, d_max)
        over = analysis.ultimate_overshoot(s0.d, s0.area, s.d, s.area, d_min, d_max)
        fit = fractal_fit_of(s, scenario)
        fits.append(fit)
        rows.append(dict(stage=s.stage, sigma_v=s.sigma_v, void_ratio=s.void_ratio,
                         n_grains=s.n_grains, n_events=s.n_events, relative_breakage=br,
                         fractal_dimension=fit.dimension, fractal_d_lo=fit.d_lo, fractal_d_hi=fit.d_hi,
                         fractal_r2=fit.r2, balanced=bool(s.balanced), fractal_decades=fit.decades,
                         hump_share=analysis.hump(s.d, s.area, d_hi=scenario.packing.d_small).share,
                         ultimate_overshoot=over))
    sig = np.array([r["sigma_v"] for r in rows])
    e = np.array([r["void_ratio"] for r in rows])
    e_ctrl = None if control is None else [r["void_ratio"] for r in control["rows"]]
    ys = analysis.yield_stage([r["n_events"] for r in rows], e, e_ctrl)
    final = fits[-1]
    nf = analysis.ncl_fit(sig, e, ys, final.dimension, scenario.material.b)
    return dict(rows=rows, sizes=sizes, fits=fits, yield_stage=ys, ncl_fit=nf,
                ncl_slope_past_yield=nf.slope, ncl_slope=analysis.ncl_slope(sig, e, 0),
                fractal_dimension=final.dimension, fractal_fit=final,
                final_void_ratio=float(e[-1]))


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v


def _atomic_write(path: Path, text: str):
    checkpoint.atomic_write(path, text.encode("utf-8"))


def _csv_text(header, rows) -> str:
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\r\n")
    wr.writerow(header)
    wr.writerows(rows)
    return buf.getvalue()


def write_tables(result: RunResult, scenario, out: Path, control: dict | None = None) -> dict | None:
    """ncl.csv, psd.csv and events.csv of the stages recorded so far (headers only before the
    first), and cases.json when a breakage was rejected or a check failed (the grains as
    reproducers); returns the summary (None without stages; yield against `control`'s summary)."""
    sm = summary(result, scenario, control) if result.stages else None
    ncl = [[_fmt(r[c]) for c in NCL_COLUMNS] for r in sm["rows"]] if sm else []
    psd = []
    for s in (result.stages if sm else []):
        f = analysis.percent_finer(s.d, s.area, sm["sizes"])
        psd += [[s.stage, _fmt(s.sigma_v), _fmt(float(d)), _fmt(float(pf))] for d, pf in zip(sm["sizes"], f)]
    events = [[_fmt(ev[c]) for c in EVENT_COLUMNS] for ev in result.events]
    _atomic_write(out / "ncl.csv", _csv_text(NCL_COLUMNS, ncl))
    _atomic_write(out / "psd.csv", _csv_text(PSD_COLUMNS, psd))
    _atomic_write(out / "events.csv", _csv_text(EVENT_COLUMNS, events))
    cases = getattr(result, "cases", [])           # (absent from checkpoints written before it was)
    if cases:
        _atomic_write(out / "cases.json", json.dumps(cases, indent=1))
    return sm


def write_info(result: RunResult, scenario, out: Path, sm: dict | None, status: str = "complete",
               control: dict | None = None, problem: dict | None = None):
    """run.json: the scenario as run, versions, status, counters and derived numbers."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}.")
    stages = result.stages
    info = dict(
        status=status, scenario=scenario.as_toml_dict(), source=scenario.source, versions=_versions(),
        seed=scenario.packing.seed, conservation=result.conservation,
        n_stages_done=len(stages), n_stages=scenario.loading.n_stages,
        n_initial=result.n_initial, n_final=stages[-1].n_grains if stages else result.n_initial,
        n_parents=result.n_parents, n_fragments=result.n_fragments, escaped=result.escaped,
        check_errors=result.check_errors, rejected_fragments=result.rejected_fragments,
        n_checks=result.n_checks, n_screened=result.n_screened,
        box_width=result.width, wall_time_s=result.wall_time, model_time_s=result.model_time,
        peak_ke_ratio_after_breakage=result.peak_ke_ratio,
        steps=[s.steps for s in stages],
        balanced=[bool(getattr(s, "balanced", True)) for s in stages],
        unbalanced_stages=[s.stage for s in stages if not getattr(s, "balanced", True)],
        n_below_dt_floor=[getattr(s, "n_below_dt_floor", 0) for s in stages],
        resumed_at=list(getattr(result, "resumed_at", [])))
    if sm is not None:
        nf, ff = sm["ncl_fit"], sm["fractal_fit"]
        info.update(yield_stage=sm["yield_stage"], yield_stress=nf.yield_stress,
                    yield_rule="control" if control is not None else "first breakage",
                    ncl_slope=sm["ncl_slope"], ncl_slope_past_yield=sm["ncl_slope_past_yield"],
                    ncl_fit_from_stage=nf.start, ncl_fit_stages=nf.n,
                    mcdowell_slope=nf.predicted, mcdowell_agreement=nf.agreement,
                    fractal_dimension_final=sm["fractal_dimension"], fractal_r2_final=ff.r2,
                    fractal_fit_range_m=[ff.d_lo, ff.d_hi], fractal_fit_decades=ff.decades,
                    fractal_self_similar_final=ff.self_similar, hump_share_final=sm["rows"][-1]["hump_share"],
                    relative_breakage_final=sm["rows"][-1]["relative_breakage"],
                    final_void_ratio=sm["final_void_ratio"])
    if control is not None:
        info["control"] = {"final_void_ratio": control["final_void_ratio"],
                           "ncl_slope": control["ncl_slope"]}
    if problem is not None:
        info.update(problem)
    _atomic_write(out / "run.json", json.dumps(_clean(info), indent=2, sort_keys=True) + "\n")


def write_figures(result: RunResult, scenario, out: Path, sm: dict, control: dict | None = None):
    """ncl.png, psd.png and the packing snapshots."""
    curves = {scenario.name + ("" if scenario.breakage.enabled else " (unbreakable)"):
              (np.array([r["sigma_v"] for r in sm["rows"]]), np.array([r["void_ratio"] for r in sm["rows"]]))}
    if control is not None:
        curves["unbreakable control"] = (np.array([r["sigma_v"] for r in control["rows"]]),
                                         np.array([r["void_ratio"] for r in control["rows"]]))
    analysis.plot_ncl(out / "ncl.png", curves, sm["ncl_fit"] if scenario.breakage.enabled else None)
    analysis.plot_psd(out / "psd.png", sm["sizes"],
                      [(s.sigma_v, analysis.percent_finer(s.d, s.area, sm["sizes"])) for s in result.stages],
                      sm["fits"])
    for stage, sigma, polys, gens, w, h in result.snapshots:
        analysis.plot_packing(out / f"packing_stage{stage:02d}.png", polys, gens, w, h,
                              title=f"stage {stage}, σ_v = {sigma:.2e} Pa")


def write_result(result: RunResult, scenario, out: Path, control: dict | None = None,
                 status: str = "complete", problem: dict | None = None) -> dict | None:
    """Write the CSVs, run.json and figures of one run into `out`; returns its summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sm = write_tables(result, scenario, out, control)
    write_info(result, scenario, out, sm, status, control, problem)
    if sm is not None:
        write_figures(result, scenario, out, sm, control)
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



def _problem(err: BaseException) -> dict:
    """run.json fields saying why a run stopped."""
    if isinstance(err, DEMFault):
        return {"fault": {"stage": err.stage, "step": err.step, "what": err.what}}
    if isinstance(err, KeyboardInterrupt):
        return {"interrupted": "stopped by SIGINT (Ctrl-C); the stages listed are complete"}
    return {"error": f"{type(err).__name__}: {err}",
            "traceback": "".join(traceback.format_exception(type(err), err, err.__traceback__))}


@contextmanager
def _deferred_sigint():
    """Hold a second Ctrl-C while the files of a stopping run are written (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    previous = signal.signal(signal.SIGINT, lambda *a: got.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def check_out(out, resume: bool = False) -> Path:
    """The output directory, created and proven writable before any work; ValueError naming it
    otherwise. Without resume, a directory holding an unfinished (running or interrupted) run
    is refused: starting over would overwrite what `resume` would continue from."""
    if not isinstance(out, (str, Path)):
        raise TypeError(f"out must be a directory path, got {type(out).__name__}.")
    if str(out).strip() == "":
        raise ValueError("out must be a directory path, got ''.")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ValueError(f"output directory {str(path)!r} exists and is not a directory.")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(f"output directory {str(path)!r} cannot be written: "
                         f"{err.strerror or err}.") from None
    for name in ("ncl.csv", "psd.csv", "events.csv", "run.json", "control"):
        target = path / name
        if name == "control":
            if target.exists() and not target.is_dir():
                raise ValueError(f"{str(target)!r} exists and is not a directory (the control "
                                 f"run's outputs go there).")
        elif target.is_dir():
            raise ValueError(f"{str(target)!r} is a directory; the run writes a file of that name.")
    if not resume:
        status = run_status(path)
        if status in ("running", "interrupted") and (path / checkpoint.NAME).exists():
            raise ValueError(f"output directory {str(path)!r} holds an unfinished run (status "
                             f"{status!r}); continue it with resume (granbreak run --resume "
                             f"{path}) or choose another output directory.")
    return path


def run_status(out) -> str | None:
    """The "status" in out/run.json (None when there is no readable run.json)."""
    try:
        return json.loads((Path(out) / "run.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return None


class _Recorder:
    """Writes one run's files as it goes: headers at the start, tables + run.json ("running")
    + checkpoint at each stage end (and between breakage cycles of long stages), the final files
    with the status at the end."""

    def __init__(self, scenario, out: Path):
        self.sc, self.out = scenario, out
        out.mkdir(parents=True, exist_ok=True)
        self.written = time.monotonic()              # the last checkpoint

    def start(self, result: RunResult):
        write_tables(result, self.sc, self.out)
        write_info(result, self.sc, self.out, None, "running")

    def stage(self, oed, state):
        sm = write_tables(oed.result, self.sc, self.out)
        write_info(oed.result, self.sc, self.out, sm, "running")
        checkpoint.write(self.out, state)
        self.written = time.monotonic()

    def cycle(self, oed, capture):
        """Between two breakage cycles: a checkpoint when [output] checkpoint_minutes have passed
        since the last, so a kill late in a long stage loses at most that much."""
        if time.monotonic() - self.written >= 60.0 * self.sc.output.checkpoint_minutes:
            checkpoint.write(self.out, capture())
            self.written = time.monotonic()

    def finish(self, result: RunResult, status: str, control=None, err=None, oed=None) -> dict | None:
        problem = None if err is None else _problem(err)
        if isinstance(err, DEMFault) and oed is not None:
            problem["fault"]["state"] = self._fault_state(oed)
        sm = write_tables(result, self.sc, self.out, control)
        write_info(result, self.sc, self.out, sm, status, control, problem)
        if sm is not None:
            try:
                write_figures(result, self.sc, self.out, sm, control)
            except Exception as fig_err:            # noqa: BLE001 — the tables are what matters
                if err is None:
                    raise
                problem["figures"] = f"not written: {type(fig_err).__name__}: {fig_err}"
                write_info(result, self.sc, self.out, sm, status, control, problem)
        return sm

    def _fault_state(self, oed) -> str:
        """The failing state for inspection: fault.pkl (checkpoint layout) and fault.png."""
        try:
            state = checkpoint.capture(oed, oed.stage, float("nan"), oed.result.n_parents)
            checkpoint.write(self.out, state, name="fault.pkl")
            polys, gens = oed.world.world_polygons()
            w = oed.world
            ok = [np.all(np.isfinite(p)) for p in polys]
            analysis.plot_packing(self.out / "fault.png",
                                  [p * oed.units.length for p, k in zip(polys, ok) if k],
                                  [g for g, k in zip(gens, ok) if k], w.width * oed.units.length,
                                  w.piston_y * oed.units.length if math.isfinite(w.piston_y) else w.width * oed.units.length,
                                  title=f"fault at stage {oed.stage}, step {w.steps}")
            return "fault.pkl, fault.png"
        except Exception as err:                    # noqa: BLE001 — the fault itself is reported
            return f"not written ({type(err).__name__}: {err})"


def _completed(out: Path) -> RunResult:
    """The records of what a resumed run continues from: those of the last checkpoint (a stopped
    stage's events are not in the tables, but those before a mid-stage checkpoint)."""
    try:
        state = checkpoint.read(out)
    except ValueError:
        state = None
    return state["result"] if state is not None else RunResult()


def _run_one(scenario, out: Path, make, resume: bool, packing=None):
    """One Oedometer run into `out` (a finished one is read back from its checkpoint)."""
    state = checkpoint.read(out) if resume else None
    n_stages = scenario.loading.n_stages
    if state is not None and state["next_stage"] >= n_stages:
        return state["result"], None
    rec = _Recorder(scenario, out)
    if state is None:
        rec.start(RunResult())
    oed = None
    try:
        oed = make(scenario, packing)
        res = oed.run(on_stage=rec.stage, resume=state, on_cycle=rec.cycle)
    except BaseException as err:
        with _deferred_sigint():
            status = "interrupted" if isinstance(err, KeyboardInterrupt) else "failed"
            rec.finish(_completed(out), status, err=err, oed=oed)
        if isinstance(err, DEMFault):
            err.out = out
        raise
    return res, rec


def run_scenario(scenario, out: str | Path, model_factory=None, progress: bool | None = None,
                 resume: bool = False):
    """Run `scenario` into directory `out`; with breakage.control, also the unbreakable control
    on the same packing (into out/control) and both NCLs on ncl.png.

    The directory is checked first (ValueError if it cannot be written). resume: continue from
    out/checkpoint.pkl (and out/control/checkpoint.pkl), or start over when there is none.
    Ctrl-C (KeyboardInterrupt) and faults (faults.DEMFault) propagate after run.json says
    "interrupted" or "failed". Returns (result, summary, control_result or None,
    control_summary or None).
    """
    out = check_out(out, resume)
    with_control = scenario.breakage.control and scenario.breakage.enabled
    if with_control:
        check_out(out / "control", resume)

    outputs = scenario.output

    def make(sc, packing):
        oed = Oedometer(sc, model_factory=model_factory, packing=packing, progress=progress)
        if sc is scenario and (outputs.vtk or outputs.movie):    # the movie's frames are the VTK files
            from granbreak.dem.vtk import VtkWriter
            VtkWriter(out, every=outputs.vtk_every).attach(oed)
        return oed

    res, rec = _run_one(scenario, out, make, resume)
    ctrl_res = ctrl_sm = None
    if with_control:
        csc = scenario.replace(breakage={"enabled": False, "control": False})
        try:
            ctrl_res, crec = _run_one(csc, out / "control", make, resume, packing=res.packing)
        except BaseException as err:
            with _deferred_sigint():
                status = "interrupted" if isinstance(err, KeyboardInterrupt) else "failed"
                sm = write_tables(res, scenario, out)
                write_info(res, scenario, out, sm, status, problem={"control": _problem(err)})
            raise
        ctrl_sm = (crec or _Recorder(csc, out / "control")).finish(ctrl_res, "complete")
    sm = (rec or _Recorder(scenario, out)).finish(res, "complete", control=ctrl_sm)
    if outputs.movie:
        from granbreak.dem.animate import animate
        animate(out)
    return res, sm, ctrl_res, ctrl_sm
