"""Run a scenario (and its unbreakable control) and write the output files.

Output names are a contract (OUTPUT_NAMES, OUTPUT_PATTERNS): ncl.csv, psd.csv, events.csv,
run.json, ncl.png, psd.png, packing_stageNN.png, cases.json, checkpoint.npz, fault.npz,
fault.png, grains.pvd, contacts.pvd, vtk/, compression.mp4 (.gif); the control run's files go to
DIR/control/.

One run per directory, and nothing foreign in it. A run holds an exclusive lock on
DIR/.granbreak.lock (fcntl.flock: released when the run ends, and by the system when its process
dies) for its whole life: a second run into the same directory is refused at once, naming the
holder's pid. A directory holding another run's files (finished or not) is refused unless
`overwrite=True` (`--overwrite`), which first removes that run's files — granbreak's output names
only, never a file it does not know. A run writes a run id into run.json and into every
checkpoint, and resumes only from a checkpoint whose id is run.json's and whose scenario is the
one resumed.

Nothing is lost: the output directory is checked before the first step; every stage's records
reach disk as the stage ends (each file rewritten atomically, with the stage's checkpoint);
run.json says "status": "running" while the run goes on, then "complete", "interrupted" (Ctrl-C
or SIGTERM) or "failed" (a DEM fault, breakage checks failing past
faults.CHECK_ERROR_SHARE_MAX or for want of memory, or an error, with what and where).
`resume=True` continues from the last checkpoint — a stage's end or a cycle boundary of a long
stage ([output] checkpoint_minutes) — to the same CSVs as an uninterrupted run.
"""
from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import platform
import re
import signal
import tempfile
import threading
import time
import traceback
import uuid
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from granbreak.dem import analysis
from granbreak.dem.protocol import checkpoint
from granbreak.dem.protocol import scenario as scn
from granbreak.dem.protocol.faults import CHECK_ERROR_SHARE_MAX, CheckFailure, DEMFault
from granbreak.dem.protocol.oedometer import Oedometer, RunResult
from granbreak.dem.protocol.results import EVENT_COLUMNS

# one vocabulary: run.json "status", and a sweep's summary.csv and sweep.json "status" too
STATUSES = ("running", "complete", "interrupted", "failed")
NCL_COLUMNS = ("stage", "sigma_v", "void_ratio", "n_grains", "n_events", "relative_breakage",
               "fractal_dimension", "fractal_d_lo", "fractal_d_hi", "fractal_r2", "balanced",
               "fractal_decades", "hump_share", "ultimate_overshoot")
PSD_COLUMNS = ("stage", "sigma_v", "d", "percent_finer")
LOCK_NAME = ".granbreak.lock"
# the files a run writes into its directory (and DIR/control/); vtk/ holds VTK_PATTERNS
OUTPUT_NAMES = ("ncl.csv", "psd.csv", "events.csv", "run.json", "ncl.png", "psd.png", "cases.json",
                checkpoint.NAME, checkpoint.FAULT_NAME, *checkpoint.UNSAFE_NAMES, "fault.png",
                "grains.pvd", "contacts.pvd", "compression.mp4", "compression.gif", "sweep.json")
OUTPUT_PATTERNS = (re.compile(r"packing_stage\d+\.png"),)
VTK_PATTERNS = (re.compile(r"(grains|contacts)_\d+\.vtu"),)
# what a write that was stopped half-way leaves: atomic_write's temporary files, the .pvd's, the
# writable-directory probe of check_out
_TEMP_PATTERNS = (re.compile(r"\.(" + "|".join(re.escape(n) for n in OUTPUT_NAMES) + r")-\w+\.tmp"),
                  re.compile(r"(grains|contacts)\.pvd\.tmp"), re.compile(r"\.write-test-\w+"))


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
    if isinstance(v, (float, np.floating)):
        return repr(float(v))                      # the shortest text that reads back exactly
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
               control: dict | None = None, problem: dict | None = None, run_id: str = "",
               workers: int | None = None):
    """run.json: the scenario as run, its run id, versions, status, counters and derived numbers."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}.")
    stages = result.stages
    info = dict(
        status=status, run_id=run_id, scenario=scenario.as_toml_dict(), source=scenario.source,
        versions=_versions(), model_workers=workers,
        check_error_share_max=CHECK_ERROR_SHARE_MAX,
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
        relaxations=[s.n_relaxations for s in stages], unrelaxed=[s.n_unrelaxed for s in stages],
        unrelaxed_stages=[s.stage for s in stages if s.n_unrelaxed],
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


# --- stopping: signals and what run.json says ---------------------------------------------------
class Terminated(KeyboardInterrupt):
    """SIGTERM (what `timeout`, systemd and batch schedulers send), raised in the run like Ctrl-C's
    KeyboardInterrupt: the run stops as "interrupted", resumable, its check workers closed."""


def _problem(err: BaseException) -> dict:
    """run.json fields saying why a run stopped."""
    if isinstance(err, DEMFault):
        return {"fault": {"stage": err.stage, "step": err.step, "what": err.what}}
    if isinstance(err, CheckFailure):
        return {"check_failure": {"stage": err.stage, "check_errors": err.check_errors,
                                  "n_checks": err.n_checks, "what": err.what}}
    if isinstance(err, Terminated):
        return {"interrupted": "stopped by SIGTERM; the stages listed are complete"}
    if isinstance(err, KeyboardInterrupt):
        return {"interrupted": "stopped by SIGINT (Ctrl-C); the stages listed are complete"}
    return {"error": f"{type(err).__name__}: {err}",
            "traceback": "".join(traceback.format_exception(type(err), err, err.__traceback__))}


def _status_of(err: BaseException) -> str:
    return "interrupted" if isinstance(err, KeyboardInterrupt) else "failed"


def _note_traceback(err: BaseException, run_json: Path):
    """Tell the command where the traceback of `err` was written (the first run.json holding it)."""
    if not isinstance(err, (DEMFault, CheckFailure, KeyboardInterrupt)) and not hasattr(err, "traceback_in"):
        try:
            err.traceback_in = str(run_json)
        except AttributeError:                     # an exception type without a __dict__
            pass


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def _sigterm_interrupts():
    """SIGTERM raises Terminated in the run (main thread only; elsewhere, e.g. a Dask worker's
    thread, signals are not ours to take)."""
    if not _main_thread():
        yield
        return

    def stop(signum, frame):
        raise Terminated("SIGTERM")
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


@contextmanager
def _deferred_signals():
    """Hold a second Ctrl-C or SIGTERM while the files of a stopping run are written (main
    thread only)."""
    if not _main_thread():
        yield
        return
    got = []
    previous = {sig: signal.signal(sig, lambda *a: got.append(a)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


# --- the output directory: checked, locked, claimed ---------------------------------------------
def _dir_path(out) -> Path:
    if not isinstance(out, (str, Path)):
        raise TypeError(f"out must be a directory path, got {type(out).__name__}.")
    if str(out).strip() == "":
        raise ValueError("out must be a directory path, got ''.")
    return Path(out)


def _holder(path: Path) -> str:
    """' (pid N)' of the run holding the lock of directory `path`, as it wrote it ('' unknown)."""
    try:
        text = (path / LOCK_NAME).read_text().strip()
    except OSError:
        return ""
    return f" (pid {text})" if text.isdigit() else ""


def lock(path: Path) -> int:
    """Take the run lock of directory `path` (exclusive fcntl.flock of path/.granbreak.lock, the
    pid written into it); the file descriptor holding it. ValueError at once, naming the
    directory and the holder's pid, when another run holds it."""
    try:
        fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise ValueError(f"output directory {str(path)!r} cannot be written: {err.strerror or err}.") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise ValueError(f"output directory {str(path)!r} is in use by another granbreak run"
                         f"{_holder(path)}; wait for it to end or choose another directory.") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def unlock(fd: int):
    """Release a lock taken by `lock` (the lock file stays: removing it would let a third run lock
    a new file while a second still waits on the old one)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def own_files(path: Path, temporary: bool = True) -> list[Path]:
    """The files granbreak's runs write that are in directory `path` (OUTPUT_NAMES,
    OUTPUT_PATTERNS, and those of control/ and vtk/; temporary: also the leftovers of an
    interrupted write), sorted; never anything else."""
    if not path.is_dir():
        return []
    found = []
    for entry in sorted(path.iterdir()):
        name = entry.name
        if entry.is_symlink():
            continue
        if entry.is_dir():
            if name == "control" and path.name != "control":
                found += own_files(entry, temporary)
            elif name == "vtk":
                found += [e for e in sorted(entry.iterdir())
                          if e.is_file() and any(p.fullmatch(e.name) for p in VTK_PATTERNS)]
        elif name in OUTPUT_NAMES or any(p.fullmatch(name) for p in OUTPUT_PATTERNS):
            found.append(entry)
        elif temporary and any(p.fullmatch(name) for p in _TEMP_PATTERNS):
            found.append(entry)
    return found


def remove_own_files(path: Path) -> list[Path]:
    """Remove granbreak's output files from directory `path` (see `own_files`), and the folders
    vtk/ and control/ when that leaves them empty; the files it does not know stay. Returns
    the files removed."""
    gone = own_files(path)
    for f in gone:
        f.unlink(missing_ok=True)
    for folder in (path / "control" / "vtk", path / "control", path / "vtk"):
        if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
            folder.rmdir()
    return gone


def _refuse_other_run(path: Path, resume_hint: bool = True):
    """ValueError when directory `path` holds another run's files (see `own_files`)."""
    found = own_files(path, temporary=False)
    if not found:
        return
    status = run_status(path, strict=False)
    names = ", ".join(str(f.relative_to(path)) for f in found[:4]) + (", ..." if len(found) > 4 else "")
    if status in ("running", "interrupted"):
        what = (f"holds an unfinished run (status {status!r}); continue it with --resume "
                f"(granbreak run --resume {path}), replace it with --overwrite, or choose another directory")
    else:
        what = (f"holds another run ({'status ' + repr(status) if status else names}); replace it "
                f"with --overwrite (overwrite=True: its granbreak files are removed first) or choose "
                f"another directory")
    raise ValueError(f"output directory {str(path)!r} {what}.")


def check_out(out, resume: bool = False, overwrite: bool = False) -> Path:
    """The output directory, proven writable and free before any work; ValueError naming it
    otherwise. Without resume it is created if needed, and must not hold another run's files
    unless `overwrite` (they are removed when the run starts, not here); with resume it must
    exist. A directory another run is writing (its lock held) is refused in every case."""
    path = _dir_path(out)
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run in the "
                         "directory, overwrite replaces it.")
    if path.exists() and not path.is_dir():
        raise ValueError(f"output directory {str(path)!r} exists and is not a directory.")
    if resume and not path.is_dir():
        raise ValueError(f"{str(path)!r}: no such directory; nothing to resume.")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(f"output directory {str(path)!r} cannot be written: "
                         f"{err.strerror or err}.") from None
    unlock(lock(path))                               # in use by another run: said at once
    for name in ("ncl.csv", "psd.csv", "events.csv", "run.json", "control"):
        target = path / name
        if name == "control":
            if target.exists() and not target.is_dir():
                raise ValueError(f"{str(target)!r} exists and is not a directory (the control "
                                 f"run's outputs go there).")
        elif target.is_dir():
            raise ValueError(f"{str(target)!r} is a directory; the run writes a file of that name.")
    if not resume and not overwrite:
        _refuse_other_run(path)
    return path


def read_info(out) -> dict | None:
    """out/run.json as a dict, None when there is none; ValueError when it is there but is not
    a run.json (not JSON, not a record)."""
    path = Path(out) / "run.json"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot be read ({err}); the run's record is corrupt.") from None
    try:
        info = json.loads(text)
    except ValueError as err:
        raise ValueError(f"{path}: not valid JSON ({err}); the run's record is corrupt.") from None
    if not isinstance(info, dict):
        raise ValueError(f"{path}: not a run record (a JSON {type(info).__name__}); the run's record is corrupt.")
    return info


def run_status(out, strict: bool = True) -> str | None:
    """The "status" in out/run.json (None when there is no run.json; a corrupt one raises
    ValueError, or gives None when not strict)."""
    try:
        info = read_info(out)
    except ValueError:
        if strict:
            raise
        return None
    return None if info is None else info.get("status")


def _physics(raw: dict) -> dict:
    """A scenario as run, without its [output] table (what a run writes, not what it computes)."""
    d = scn.validate(raw, "<resumed>").as_toml_dict()
    d.pop("output", None)
    return d


def _resume_point(out: Path, scenario, expected_id: str | None = None):
    """(run id, checkpoint state or None, checkpoint bytes or None) of the run in `out` that a
    resume continues; (None, None, None) when `out` holds no run. ValueError when run.json is
    corrupt, the checkpoint is unsound or of the old format, the two are of different runs, or
    their scenario is not `scenario`."""
    info = read_info(out)
    data = checkpoint.read_raw(out)
    state = None if data is None else checkpoint.decode(data, str(out / checkpoint.NAME))
    if info is None:
        if state is not None:
            raise ValueError(f"{out / checkpoint.NAME}: no run.json beside it; a checkpoint is resumed "
                             f"only with the run.json of its run.")
        return None, None, None
    run_id = info.get("run_id")
    if not isinstance(run_id, str) or not run_id:
        run_id = None
    if expected_id is not None and run_id is not None and run_id != expected_id:
        raise ValueError(f"{out / 'run.json'}: of run {run_id!r}, not of run {expected_id!r} whose "
                         f"control it should be; not resumed.")
    if state is not None and state["run_id"] != run_id:
        raise ValueError(f"{out / checkpoint.NAME}: written by run {state['run_id']!r}, but "
                         f"{out / 'run.json'} is of run {run_id!r}; not resumed (they are of different runs).")
    want = _physics(scenario.as_toml_dict())
    for where, raw in ((out / "run.json", info.get("scenario")),
                       (out / checkpoint.NAME, None if state is None else state["scenario"])):
        if raw is None:
            continue
        try:
            same = isinstance(raw, dict) and _physics(raw) == want
        except ValueError:
            same = False
        if not same:
            raise ValueError(f"{where}: its scenario is not the one resumed; not resumed.")
    return run_id, state, data


def resumable(out) -> "scn.Scenario":
    """The scenario of the run in directory `out` that a resume continues (from its checkpoint,
    else from its run.json: a run stopped before its first stage ended starts over); ValueError
    when `out` does not exist, holds no run, or its records are corrupt or of different runs."""
    path = check_out(out, resume=True)
    info = read_info(path)
    state = checkpoint.read(path)
    if state is None and info is None:
        raise ValueError(f"--resume {str(out)!r}: no {checkpoint.NAME} and no run.json there; nothing to resume.")
    if state is not None:
        sc = scn.validate(state["scenario"], state["source"])
    else:
        raw = info.get("scenario")
        if not isinstance(raw, dict):
            raise ValueError(f"{path / 'run.json'}: holds no scenario; nothing to resume.")
        sc = scn.validate(raw, info.get("source", str(path / "run.json")))
    _resume_point(path, sc)
    return sc


# --- one run's files ------------------------------------------------------------------------------
class _Recorder:
    """Writes one run's files as it goes: headers at the start, tables + run.json ("running")
    + checkpoint at each stage end (and between breakage cycles of long stages), the final files
    with the status at the end. `saved`: the bytes of the last checkpoint of this run (written,
    or resumed from), what a stopped run's tables fall back to."""

    def __init__(self, scenario, out: Path, run_id: str, workers: int | None = None):
        self.sc, self.out, self.run_id, self.workers = scenario, out, run_id, workers
        out.mkdir(parents=True, exist_ok=True)
        self.written = time.monotonic()              # the last checkpoint
        self.saved: bytes | None = None

    def info(self, result, sm, status, control=None, problem=None):
        write_info(result, self.sc, self.out, sm, status, control, problem, self.run_id, self.workers)

    def start(self, result: RunResult):
        write_tables(result, self.sc, self.out)
        self.info(result, None, "running")

    def checkpoint(self, state):
        data = checkpoint.encode(state, self.run_id)
        checkpoint.atomic_write(self.out / checkpoint.NAME, data)
        self.saved = data
        self.written = time.monotonic()

    def stage(self, oed, state):
        # the checkpoint first: when run.json counts a stage done, its checkpoint is on disk
        self.workers = oed.workers
        self.checkpoint(state)
        sm = write_tables(oed.result, self.sc, self.out)
        self.info(oed.result, sm, "running")

    def cycle(self, oed, state):
        """Between two breakage cycles: a checkpoint when [output] checkpoint_minutes have passed
        since the last, so a kill late in a long stage loses at most that much."""
        if time.monotonic() - self.written >= 60.0 * self.sc.output.checkpoint_minutes:
            self.checkpoint(state)

    def completed(self) -> RunResult:
        """The records of the last checkpoint (a stopped stage's events are not in the tables,
        those before a mid-stage checkpoint are)."""
        return checkpoint.decode(self.saved)["result"] if self.saved is not None else RunResult()

    def finish(self, result: RunResult, status: str, control=None, err=None, oed=None) -> dict | None:
        problem = None if err is None else _problem(err)
        if isinstance(err, DEMFault) and oed is not None:
            problem["fault"]["state"] = self._fault_state(oed)
        if problem is not None and "traceback" in problem:
            _note_traceback(err, self.out / "run.json")
        sm = write_tables(result, self.sc, self.out, control)
        self.info(result, sm, status, control, problem)
        if sm is not None:
            try:
                write_figures(result, self.sc, self.out, sm, control)
            except Exception as fig_err:            # noqa: BLE001 — the tables are what matters
                if err is None:
                    raise
                problem["figures"] = f"not written: {type(fig_err).__name__}: {fig_err}"
                self.info(result, sm, status, control, problem)
        return sm

    def _fault_state(self, oed) -> str:
        """The failing state for inspection: fault.npz (checkpoint layout, kind "fault") and fault.png."""
        try:
            state = checkpoint.capture(oed, oed.stage, float("nan"), oed.result.n_parents)
            checkpoint.write(self.out, state, name=checkpoint.FAULT_NAME, run_id=self.run_id, kind="fault")
            polys, gens = oed.world.world_polygons()
            w = oed.world
            ok = [np.all(np.isfinite(p)) for p in polys]
            analysis.plot_packing(self.out / "fault.png",
                                  [p * oed.units.length for p, k in zip(polys, ok) if k],
                                  [g for g, k in zip(gens, ok) if k], w.width * oed.units.length,
                                  w.piston_y * oed.units.length if math.isfinite(w.piston_y) else w.width * oed.units.length,
                                  title=f"fault at stage {oed.stage}, step {w.steps}")
            return f"{checkpoint.FAULT_NAME}, fault.png"
        except Exception as err:                    # noqa: BLE001 — the fault itself is reported
            return f"not written ({type(err).__name__}: {err})"


def _run_one(scenario, out: Path, make, resume: bool, run_id: str, packing=None, expected_id=None):
    """One Oedometer run into `out` (a finished one is read back from its checkpoint); returns
    (result, recorder)."""
    state = data = None
    if resume:
        found_id, state, data = _resume_point(out, scenario, expected_id)
        run_id = found_id or run_id
    rec = _Recorder(scenario, out, run_id, workers=None)
    rec.saved = data
    n_stages = scenario.loading.n_stages
    if state is not None and state["next_stage"] >= n_stages:
        return state["result"], rec
    if state is None:
        rec.start(RunResult())
    oed = None
    try:
        oed = make(scenario, packing)
        rec.workers = oed.workers
        res = oed.run(on_stage=rec.stage, resume=state, on_cycle=rec.cycle)
    except BaseException as err:
        with _deferred_signals():
            rec.finish(rec.completed(), _status_of(err), err=err, oed=oed)
        if isinstance(err, (DEMFault, CheckFailure)):
            err.out = out
        raise
    return res, rec


def run_scenario(scenario, out: str | Path, model_factory=None, progress: bool | None = None,
                 resume: bool = False, overwrite: bool = False):
    """Run `scenario` into directory `out`; with breakage.control, also the unbreakable control
    on the same packing (into out/control) and both NCLs on ncl.png.

    The directory is checked and locked first (ValueError if it cannot be written, another run
    holds it, or it holds another run's files and not `overwrite`, which removes those first).
    resume: continue the run in `out` from out/checkpoint.npz (and out/control/checkpoint.npz),
    or start it over when it stopped before its first checkpoint. Ctrl-C and SIGTERM
    (KeyboardInterrupt; SIGTERM as run.Terminated), faults (faults.DEMFault) and failed checks
    (faults.CheckFailure) propagate after run.json says "interrupted" or "failed". Returns
    (result, summary, control_result or None, control_summary or None).
    """
    path = check_out(out, resume, overwrite)
    fd = lock(path)
    try:
        if not resume:
            if overwrite:
                remove_own_files(path)
            _refuse_other_run(path)                  # (another run may have written since)
        with _sigterm_interrupts():
            return _run_locked(scenario, path, model_factory, progress, resume)
    finally:
        unlock(fd)


def _run_locked(scenario, out: Path, model_factory, progress, resume):
    with_control = scenario.breakage.control and scenario.breakage.enabled
    outputs = scenario.output

    def make(sc, packing):
        oed = Oedometer(sc, model_factory=model_factory, packing=packing, progress=progress)
        if sc is scenario and (outputs.vtk or outputs.movie):    # the movie's frames are the VTK files
            from granbreak.dem.outputs.vtk import VtkWriter
            VtkWriter(out, every=outputs.vtk_every).attach(oed)
        return oed

    res, rec = _run_one(scenario, out, make, resume, uuid.uuid4().hex)
    ctrl_res = ctrl_sm = None
    if with_control:
        csc = scenario.replace(breakage={"enabled": False, "control": False})
        cid = f"{rec.run_id}-control"
        try:
            ctrl_res, crec = _run_one(csc, out / "control", make, resume, cid, packing=res.packing,
                                      expected_id=cid)
        except BaseException as err:
            with _deferred_signals():
                sm = write_tables(res, scenario, out)
                rec.info(res, sm, _status_of(err), problem={"control": _problem(err)})
            raise
        ctrl_sm = crec.finish(ctrl_res, "complete")
    sm = rec.finish(res, "complete", control=ctrl_sm)
    if outputs.movie:
        from granbreak.dem.outputs.animate import animate
        animate(out)
    return res, sm, ctrl_res, ctrl_sm
