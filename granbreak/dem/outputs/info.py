"""run.json: the record of one run — its status, the scenario as run, its run id, the versions, the
counters of the RunResult and the numbers of its RunSummary — and reading it back.

One status vocabulary (STATUSES), also a sweep's summary.csv and sweep.json: "running" while the
run goes on, then "complete", "interrupted" (Ctrl-C or SIGTERM) or "failed" (a DEM fault, failed
breakage checks, an error: `problem` says what and where).
"""
from __future__ import annotations

import json
import math
import platform
from pathlib import Path

import numpy as np

from granbreak.dem.outputs.summary import RunSummary
from granbreak.dem.outputs.tables import write_text
from granbreak.dem.protocol.faults import CHECK_ERROR_SHARE_MAX
from granbreak.dem.protocol.results import RunResult

STATUSES = ("running", "complete", "interrupted", "failed")


def versions() -> dict:
    """The versions of Python and of the packages a run's numbers depend on (None: not installed)."""
    import importlib.metadata as md
    out = {"python": platform.python_version()}
    for pkg in ("granbreak", "numpy", "scipy", "shapely", "pymunk", "numba"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def json_safe(x):
    """x as JSON values: non-finite floats become strings, numpy scalars Python ones."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else str(float(x))
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_record(result: RunResult, scenario, sm: RunSummary | None, status: str = "complete",
               control: RunSummary | None = None, problem: dict | None = None, run_id: str = "",
               workers: int | None = None) -> dict:
    """run.json's record (before json_safe): the scenario as run, its run id, versions, status,
    the RunResult's counters and per-stage lists, the summary's derived numbers (sm; none before
    the first stage), the control's final e and NCL slope, and `problem` (why the run stopped)."""
    if status not in STATUSES:
        raise ValueError(f"status must be one of {STATUSES}, got {status!r}.")
    stages = result.stages
    info = dict(
        status=status, run_id=run_id, scenario=scenario.as_toml_dict(), source=scenario.source,
        versions=versions(), model_workers=workers,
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
        nf, ff = sm.ncl_fit, sm.fractal_fit
        info.update(yield_stage=sm.yield_stage, yield_stress=nf.yield_stress, yield_rule=sm.yield_rule,
                    ncl_slope=sm.ncl_slope, ncl_slope_past_yield=sm.ncl_slope_past_yield,
                    ncl_fit_from_stage=nf.start, ncl_fit_stages=nf.n,
                    mcdowell_slope=nf.predicted, mcdowell_agreement=nf.agreement,
                    fractal_dimension_final=sm.fractal_dimension, fractal_r2_final=ff.r2,
                    fractal_fit_range_m=[ff.d_lo, ff.d_hi], fractal_fit_decades=ff.decades,
                    fractal_self_similar_final=ff.self_similar, hump_share_final=sm.rows[-1].hump_share,
                    relative_breakage_final=sm.rows[-1].relative_breakage,
                    final_void_ratio=sm.final_void_ratio)
    if control is not None:
        info["control"] = {"final_void_ratio": control.final_void_ratio, "ncl_slope": control.ncl_slope}
    if problem is not None:
        info.update(problem)
    return info


def write_info(result: RunResult, scenario, out: Path, sm: RunSummary | None, status: str = "complete",
               control: RunSummary | None = None, problem: dict | None = None, run_id: str = "",
               workers: int | None = None):
    """out/run.json (`run_record`), written atomically."""
    info = run_record(result, scenario, sm, status, control, problem, run_id, workers)
    write_text(Path(out) / "run.json", json.dumps(json_safe(info), indent=2, sort_keys=True) + "\n")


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
