"""One run's files, written as the run goes (`Recorder`) or at once (`write_result`).

Nothing is lost: every stage's records reach disk as the stage ends — the checkpoint first, then
the tables and run.json ("running") — so when run.json counts a stage done, its checkpoint is on
disk; between two breakage cycles of a long stage a checkpoint is written every [output]
checkpoint_minutes; the final files carry the run's status, and a failed run's figures that cannot
be drawn do not hide its tables.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from granbreak.dem.outputs import figures
from granbreak.dem.outputs.info import write_info
from granbreak.dem.outputs.summary import RunSummary
from granbreak.dem.outputs.tables import write_tables
from granbreak.dem.protocol import checkpoint
from granbreak.dem.protocol.results import RunResult


class Recorder:
    """Writes one run's files into directory `out` as it goes: headers at the start (`start`),
    checkpoint + tables + run.json ("running") at each stage end (`stage`, an Oedometer on_stage
    callback), a checkpoint between breakage cycles when [output] checkpoint_minutes have passed
    (`cycle`, on_cycle), the final files with the status at the end (`finish`). `saved`: the bytes
    of the last checkpoint of this run (written, or resumed from), what a stopped run's tables fall
    back to (`completed`)."""

    def __init__(self, scenario, out: Path, run_id: str, workers: int | None = None):
        self.sc, self.out, self.run_id, self.workers = scenario, out, run_id, workers
        out.mkdir(parents=True, exist_ok=True)
        self.written = time.monotonic()              # the last checkpoint
        self.saved: bytes | None = None

    def info(self, result: RunResult, sm: RunSummary | None, status: str, control=None, problem=None):
        write_info(result, self.sc, self.out, sm, status, control, problem, self.run_id, self.workers)

    def write(self, result: RunResult, status: str, control: RunSummary | None = None,
              problem: dict | None = None) -> RunSummary | None:
        """The tables and run.json of `result` with `status`; returns the summary."""
        sm = write_tables(result, self.sc, self.out, control)
        self.info(result, sm, status, control, problem)
        return sm

    def start(self, result: RunResult):
        self.write(result, "running")

    def checkpoint(self, state: dict):
        data = checkpoint.encode(state, self.run_id)
        checkpoint.atomic_write(self.out / checkpoint.NAME, data)
        self.saved = data
        self.written = time.monotonic()

    def stage(self, oed, state: dict):
        # the checkpoint first: when run.json counts a stage done, its checkpoint is on disk
        self.workers = oed.workers
        self.checkpoint(state)
        self.write(oed.result, "running")

    def cycle(self, oed, state: dict):
        """Between two breakage cycles: a checkpoint when [output] checkpoint_minutes have passed
        since the last, so a kill late in a long stage loses at most that much."""
        if time.monotonic() - self.written >= 60.0 * self.sc.output.checkpoint_minutes:
            self.checkpoint(state)

    def completed(self) -> RunResult:
        """The records of the last checkpoint (a stopped stage's events are not in the tables,
        those before a mid-stage checkpoint are)."""
        return checkpoint.decode(self.saved)["result"] if self.saved is not None else RunResult()

    def finish(self, result: RunResult, status: str, control: RunSummary | None = None,
               problem: dict | None = None, oed=None) -> RunSummary | None:
        """The final tables, run.json (with `problem`, why the run stopped, if it did) and figures.
        A DEM fault's failing state (problem "fault", the Oedometer `oed`) goes to fault.npz and
        fault.png; figures that fail on a stopped run are said in run.json instead."""
        if problem is not None and "fault" in problem and oed is not None:
            problem["fault"]["state"] = self._fault_state(oed)
        sm = self.write(result, status, control, problem)
        if sm is not None:
            try:
                figures.write_figures(result, self.sc, self.out, sm, control)
            except Exception as fig_err:            # noqa: BLE001 — the tables are what matters
                if problem is None:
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
            figures.plot_packing(self.out / "fault.png",
                                 [p * oed.units.length for p, k in zip(polys, ok) if k],
                                 [g for g, k in zip(gens, ok) if k], w.width * oed.units.length,
                                 w.piston_y * oed.units.length if math.isfinite(w.piston_y) else w.width * oed.units.length,
                                 title=f"fault at stage {oed.stage}, step {w.steps}")
            return f"{checkpoint.FAULT_NAME}, fault.png"
        except Exception as err:                    # noqa: BLE001 — the fault itself is reported
            return f"not written ({type(err).__name__}: {err})"


def write_result(result: RunResult, scenario, out: Path, control: RunSummary | None = None,
                 status: str = "complete", problem: dict | None = None) -> RunSummary | None:
    """Write the CSVs, run.json and figures of one run into `out` at once; returns its summary
    (None without stages). control: the unbreakable control run's summary (yield against it)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sm = write_tables(result, scenario, out, control)
    write_info(result, scenario, out, sm, status, control, problem)
    if sm is not None:
        figures.write_figures(result, scenario, out, sm, control)
    return sm
