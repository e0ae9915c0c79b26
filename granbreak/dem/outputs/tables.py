"""A run's tables and their column schemas: ncl.csv (a StageRow per stage), psd.csv (percent finer
per stage on the summary's sieve sizes), events.csv (a breakage per row), and cases.json (the
grains a breakage was rejected on or a check failed on, as reproducers).

Floats are written by repr, the shortest text that reads back to the same double; every file is
written whole through a temporary file (protocol.checkpoint.atomic_write), so a reader or a kill
finds the old table or the new one, never half of one.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from granbreak.dem import analysis
from granbreak.dem.outputs.summary import RunSummary, StageRow, summary
from granbreak.dem.protocol.checkpoint import atomic_write
from granbreak.dem.protocol.results import EVENT_COLUMNS, RunResult

NCL_COLUMNS = tuple(f.name for f in fields(StageRow))
PSD_COLUMNS = ("stage", "sigma_v", "d", "percent_finer")
__all__ = ["NCL_COLUMNS", "PSD_COLUMNS", "EVENT_COLUMNS", "write_tables", "csv_text", "write_text"]


def cell(v):
    """A CSV cell: a float as the shortest text that reads back exactly, anything else as it is."""
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def csv_text(header, rows) -> str:
    """A CSV file's text: the header, then the rows (CRLF line ends, as the csv module writes)."""
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\r\n")
    wr.writerow(header)
    wr.writerows(rows)
    return buf.getvalue()


def write_text(path: Path, text: str):
    """`text` into `path` as UTF-8, atomically."""
    atomic_write(path, text.encode("utf-8"))


def ncl_rows(sm: RunSummary | None) -> list[list]:
    return [[cell(getattr(r, c)) for c in NCL_COLUMNS] for r in sm.rows] if sm else []


def psd_rows(result: RunResult, sm: RunSummary | None) -> list[list]:
    rows = []
    for s in (result.stages if sm else []):
        f = analysis.percent_finer(s.d, s.area, sm.sizes)
        rows += [[s.stage, cell(s.sigma_v), cell(float(d)), cell(float(pf))] for d, pf in zip(sm.sizes, f)]
    return rows


def event_rows(result: RunResult) -> list[list]:
    return [[cell(ev[c]) for c in EVENT_COLUMNS] for ev in result.events]


def write_tables(result: RunResult, scenario, out: Path, control: RunSummary | None = None) -> RunSummary | None:
    """ncl.csv, psd.csv and events.csv of the stages recorded so far (headers only before the
    first), and cases.json when a breakage was rejected or a check failed; returns the summary
    (None without stages; yield against `control`, the control run's summary)."""
    out = Path(out)
    sm = summary(result, scenario, control) if result.stages else None
    write_text(out / "ncl.csv", csv_text(NCL_COLUMNS, ncl_rows(sm)))
    write_text(out / "psd.csv", csv_text(PSD_COLUMNS, psd_rows(result, sm)))
    write_text(out / "events.csv", csv_text(EVENT_COLUMNS, event_rows(result)))
    cases = getattr(result, "cases", [])           # (absent from checkpoints written before it was)
    if cases:
        write_text(out / "cases.json", json.dumps(cases, indent=1))
    return sm
