"""Run a scenario (and its unbreakable control) into a directory; continue it; stop it cleanly.

`run_scenario` checks and locks the directory (granbreak.dem.outputs.rundir), runs the Oedometer
(granbreak.dem.protocol) with a Recorder on its stage and cycle callbacks
(granbreak.dem.outputs.recorder), then the control on the same packing into DIR/control/, and the
movie. run.json says "status": "running" while the run goes on, then "complete", "interrupted"
(Ctrl-C or SIGTERM) or "failed" (a DEM fault, breakage checks failing past
faults.CHECK_ERROR_SHARE_MAX or for want of memory, or an error, with what and where).

A run writes a run id into run.json and into every checkpoint. `resume=True` continues from the
last checkpoint — a stage's end or a cycle boundary of a long stage ([output] checkpoint_minutes)
— to the same CSVs as an uninterrupted run, and only from a checkpoint whose id is run.json's and
whose scenario is the one resumed.
"""
from __future__ import annotations

import importlib
import signal
import threading
import traceback
import uuid
import warnings
from contextlib import contextmanager
from pathlib import Path

from granbreak.dem.outputs import info as run_json
from granbreak.dem.outputs import rundir
from granbreak.dem.outputs.recorder import Recorder
from granbreak.dem.protocol import checkpoint
from granbreak.dem.protocol import scenario as scn
from granbreak.dem.protocol.faults import CheckFailure, DEMFault
from granbreak.dem.protocol.oedometer import Oedometer
from granbreak.dem.protocol.results import RunResult

__all__ = ["run_scenario", "resumable", "Terminated"]

# names this module held before the outputs had their own room: each warns, naming its new place
_MOVED = {name: "granbreak.dem.outputs." + room for room, names in {
    "summary": ("summary", "sizes_of", "fractal_fit_of"),
    "recorder": ("write_result",),
    "tables": ("NCL_COLUMNS", "PSD_COLUMNS", "write_tables"),
    "info": ("STATUSES", "write_info", "read_info", "run_status"),
    "figures": ("write_figures",),
    "rundir": ("LOCK_NAME", "OUTPUT_NAMES", "OUTPUT_PATTERNS", "VTK_PATTERNS", "own_files",
               "check_out", "lock", "unlock", "remove_own_files"),
}.items() for name in names}


def __getattr__(name):
    if name in _MOVED:
        warnings.warn(f"granbreak.dem.run.{name} is deprecated: import it from {_MOVED[name]} "
                      f"({_MOVED[name]}.{name}).", DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --- stopping: signals and what run.json says ---------------------------------------------------
class Terminated(KeyboardInterrupt):
    """SIGTERM (what `timeout`, systemd and batch schedulers send), raised in the run like Ctrl-C's
    KeyboardInterrupt: the run stops as "interrupted", resumable, its check workers closed."""


def _problem(err: BaseException, run_json: Path) -> dict:
    """run.json fields saying why a run stopped (an error's traceback among them: the command is
    told it is in `run_json`)."""
    if isinstance(err, DEMFault):
        return {"fault": {"stage": err.stage, "step": err.step, "what": err.what}}
    if isinstance(err, CheckFailure):
        return {"check_failure": {"stage": err.stage, "check_errors": err.check_errors,
                                  "n_checks": err.n_checks, "what": err.what}}
    if isinstance(err, Terminated):
        return {"interrupted": "stopped by SIGTERM; the stages listed are complete"}
    if isinstance(err, KeyboardInterrupt):
        return {"interrupted": "stopped by SIGINT (Ctrl-C); the stages listed are complete"}
    _note_traceback(err, run_json)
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


# --- resuming --------------------------------------------------------------------------------------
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
    info = run_json.read_info(out)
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
    path = rundir.check_out(out, resume=True)
    info = run_json.read_info(path)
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


# --- the run -----------------------------------------------------------------------------------------
def _run_one(scenario, out: Path, make, resume: bool, run_id: str, packing=None, expected_id=None):
    """One Oedometer run into `out` (a finished one is read back from its checkpoint); returns
    (result, recorder)."""
    state = data = None
    if resume:
        found_id, state, data = _resume_point(out, scenario, expected_id)
        run_id = found_id or run_id
    rec = Recorder(scenario, out, run_id, workers=None)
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
            rec.finish(rec.completed(), _status_of(err), problem=_problem(err, out / "run.json"), oed=oed)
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
    path = rundir.check_out(out, resume, overwrite)
    fd = rundir.lock(path)
    try:
        if not resume:
            if overwrite:
                rundir.remove_own_files(path)
            rundir.refuse_other_run(path)                   # (another run may have written since)
        with _sigterm_interrupts():
            return _run_locked(scenario, path, model_factory, progress, resume)
    finally:
        rundir.unlock(fd)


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
                rec.write(res, _status_of(err), problem={"control": _problem(err, out / "control" / "run.json")})
            raise
        ctrl_sm = crec.finish(ctrl_res, "complete")
    sm = rec.finish(res, "complete", control=ctrl_sm)
    if outputs.movie:
        from granbreak.dem.outputs.animate import animate
        animate(out)
    return res, sm, ctrl_res, ctrl_sm
