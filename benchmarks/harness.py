"""What every benchmark section shares: the clock, interleaved rounds with a reference workload,
markdown tables, target rows and the machine description (the closed-form oracles are granbreak.testing's).

The machine this runs on is small and shared, so a section times the things it compares side by
side, in interleaved rounds of one run, and reports medians together with ratios. The reference
workload (a single-threaded 300x300 LU solve) is timed in the same rounds so absolute times can be
compared between runs as multiples of it.
"""
from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import shapely
from threadpoolctl import ThreadpoolController, threadpool_limits

import granbreak as gb

ROOT = Path(__file__).resolve().parents[1]
BLAS = ThreadpoolController()   # built once: its limit() is cheap, unlike a new threadpool_limits()
MODES = ("full", "quick", "tiny")


# --------------------------------------------------------------------------------------------
# configuration: every section states its sizes per mode
# --------------------------------------------------------------------------------------------
COMMON = {"full": dict(seed=0, repeats_big=5, repeats_small=7),
          "quick": dict(repeats_big=2, repeats_small=5),
          "tiny": dict(repeats_big=2, repeats_small=2)}


def sizes(table: dict, quick: bool, tiny: bool) -> dict:
    """The sizes of one mode from {"full": {...}, "quick": {...}, "tiny": {...}}: full, updated by
    quick when quick, then by tiny when tiny (--quick --tiny is tiny)."""
    cfg = dict(table.get("full", {}))
    if quick:
        cfg.update(table.get("quick", {}))
    if tiny:
        cfg.update(table.get("tiny", {}))
    return cfg


# --------------------------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------------------------
_REF_A = np.random.default_rng(12345).standard_normal((300, 300)) + 300 * np.eye(300)
_REF_B = np.ones(300)


def reference():
    """The fixed reference workload: one single-threaded LU solve of a 300x300 system."""
    with threadpool_limits(1):
        sla.solve(_REF_A, _REF_B, check_finite=False)


def clock(fn) -> float:
    """Wall-clock seconds of one call."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def rounds(tasks: dict, repeats: int, inner: dict | None = None) -> dict:
    """Median seconds per call of each task, timed in interleaved rounds (plus the reference, "ref").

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


# --------------------------------------------------------------------------------------------
# markdown
# --------------------------------------------------------------------------------------------
def ms(t) -> str:
    """Seconds shown as milliseconds, 3 significant digits."""
    return f"{1e3 * t:.3g}"


def fmt(x, digits=3) -> str:
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return f"{x:.{digits}g}"


def table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
# targets
# --------------------------------------------------------------------------------------------
def target(name, measured, goal, unit, kind="max") -> dict:
    """One target row: {name, measured, target, unit, met}; kind "max" (≤ goal), "min" (≥ goal) or
    "approx" (≈ goal: met within 20 %)."""
    if kind == "max":
        met, shown = measured <= goal, f"≤ {goal:g}"
    elif kind == "min":
        met, shown = measured >= goal, f"≥ {goal:g}"
    elif kind == "approx":
        met, shown = measured <= 1.2 * goal, f"≈ {goal:g}"
    else:
        raise ValueError(f"kind must be 'max', 'min' or 'approx', got {kind!r}.")
    return dict(name=name, measured=float(measured), target=shown, unit=unit, met=bool(met))


def summary(rows) -> str:
    """The printed Targets table of the rows (empty when there are none)."""
    if not rows:
        return ""
    return "## Targets\n\n" + table(["what", "target", "measured", "met"],
                                     [[r["name"], f"{r['target']} {r['unit']}", fmt(r["measured"]),
                                       "yes" if r["met"] else "no"] for r in rows])


def write_json(rows, path: Path) -> None:
    """The target rows as a JSON list [{name, measured, target, unit, met}, ...]."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rows, indent=1) + "\n")


# --------------------------------------------------------------------------------------------
# machine
# --------------------------------------------------------------------------------------------
def pymunk_version() -> str:
    try:
        import pymunk
        return pymunk.version
    except ImportError:
        return "not installed"


def _revision() -> str:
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
    return f"{rev}, from {src}"


def machine() -> str:
    """Markdown list: date, cores, CPU, load, library versions, threads, the reference time."""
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
        f"granbreak {gb.__version__} ({_revision()})",
        f"- numba: {numba.config.NUMBA_NUM_THREADS} threads (the threading layer used is named at the end); "
        f"BLAS: {blas}",
        f"- thread environment variables: {env}",
        f"- reference workload (single-threaded 300x300 LU solve): {ms(t_ref)} ms",
    ])


def threading_layer() -> str:
    """The sentence naming numba's threading layer, for the end of a report."""
    import numba
    try:
        return f" numba threading layer used: {numba.threading_layer()}."
    except ValueError:
        return " No threaded numba kernel ran."
