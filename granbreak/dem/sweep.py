"""Parameter sweeps of a scenario on Dask distributed: one run per task, a summary table, overlays.

A sweep file names a scenario, keys set for every run and keys varied over a grid:

    scenario = "oedometer_small"      # a packaged name or a path (relative to the sweep file)
    [set]                             # overrides applied to every run
    "loading.n_stages" = 5
    [vary]                            # every combination of these
    "material.b" = [0.3, 0.5, 0.8]
    "packing.seed" = [1, 2, 3]

Keys are "section.key" of the scenario schema (granbreak.dem.protocol.scenario.SCHEMA); every combination is
validated before any run starts. Each run writes the usual outputs (granbreak.dem.run_scenario)
into DIR/<run>/ and a DIR/<run>/sweep.json with its summary row; a re-run skips the runs whose
sweep.json says complete for the same scenario (a run's folder is the sweep's: a run that is
not skipped replaces what is there, `overwrite=True`). DIR/summary.csv has one row per run, failed
runs included (status "failed" and the error), DIR/ncl_overlay.png and DIR/psd_overlay.png compare
them. The status words are run.json's ("complete", "failed"); a sweep.json of an earlier granbreak
says "completed", which is read as "complete".

Dask moves tasks and results between the client, the scheduler and the workers as pickles, and
unpickling runs code: whoever can talk to the scheduler can run code on the workers and the
client. A scheduler is trusted code; on a shared network use Dask's TLS (`security=`, a
distributed.security.Security, or the `distributed.comm.tls` configuration; docs/sweeps.md).

Each run is one task on one core: [model] workers is set to 1 unless [set] gives it (Dask's
worker processes are daemonic and cannot start a CheckPool's processes). A script that calls
run_sweep without --scheduler starts a LocalCluster of spawned processes, so it needs the usual
`if __name__ == "__main__":` guard.
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granbreak.dem import analysis
from granbreak.dem.protocol import scenario as scn

SUMMARY_TAIL = ("status", "final_void_ratio", "ncl_slope_past_yield", "fractal_dimension",
                "events", "final_grains", "yield_stress", "ncl_slope_predicted", "fractal_decades",
                "hump_share", "relative_breakage", "ultimate_overshoot", "rebreakage_pooled",
                "rebreakage_next_stage",
                "wall_time_s", "error")
_TOP_KEYS = ("scenario", "set", "vary", "cases")


@dataclass(frozen=True)
class Run:
    """One point of the grid: name (its folder), values (dotted key -> value), raw scenario
    dict (the TOML layout, validated)."""

    name: str
    values: dict
    raw: dict

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.raw, sort_keys=True, default=repr).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Sweep:
    source: str
    scenario: str
    vary: dict            # dotted key -> list of values, in file order
    runs: list            # list[Run]: case by case, each the grid in order (last key fastest)
    cases: tuple = ()     # the [cases] names, in file order (none: the grid alone)

    @property
    def keys(self) -> list[str]:
        """summary.csv's columns between run and status: "case" (with [cases]) and the varied keys."""
        return (["case"] if self.cases else []) + list(self.vary)


def _flatten(table: dict, where: str, prefix: str = "") -> dict:
    """{"material": {"b": 1}} and {"material.b": 1} both -> {"material.b": 1}."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, where, key + "."))
        else:
            out[key] = v
    return out


def _split(dotted: str, where: str) -> tuple[str, str]:
    section, _, key = dotted.rpartition(".")
    if section not in scn.SCHEMA:
        raise ValueError(f"{where}: key {dotted!r} has no scenario section; use 'section.key' with "
                         f"a section of {', '.join(s for s in scn.SCHEMA if s)}.")
    if key not in scn.SCHEMA[section]:
        raise ValueError(f"{where}: key {dotted!r} is unknown; known keys in [{section}]: "
                         f"{', '.join(scn.SCHEMA[section])}.")
    return section, key


def _tables(values: dict) -> dict:
    out: dict = {}
    for dotted, v in values.items():
        section, key = dotted.rpartition(".")[0], dotted.rpartition(".")[2]
        out.setdefault(section, {})[key] = v
    return out


def _token(v) -> str:
    text = repr(v) if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)
    return re.sub(r"[^A-Za-z0-9.+-]", "_", text)


def run_names(keys: list[str], combos: list[tuple]) -> list[str]:
    """Folder names key=value_key=value from the last part of each varied key (the whole dotted
    key where two varied keys share a last part)."""
    short = [k.rpartition(".")[2] for k in keys]
    labels = [k if short.count(s) > 1 else s for k, s in zip(keys, short)]
    return ["_".join(f"{lab}={_token(v)}" for lab, v in zip(labels, combo)) or "run"
            for combo in combos]


def load_sweep(path: str | Path) -> Sweep:
    """Parse and validate a sweep file: every run's scenario is validated here, before any run."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sweep file {str(path)!r} does not exist.")
    try:
        raw = tomllib.loads(scn.read_text(path))
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML: {err}") from None
    for k in raw:
        if k not in _TOP_KEYS:
            raise ValueError(f"{path}: top-level key {k!r} is unknown; a sweep file has "
                             f"{', '.join(_TOP_KEYS)}.")
    name = raw.get("scenario", "oedometer")
    if not isinstance(name, str):
        raise ValueError(f"{path}: scenario must be a packaged name or a path, got {name!r}.")
    candidate = path.parent / name
    base = scn.load(candidate if candidate.is_file() else name)
    fixed = _flatten(raw.get("set", {}), f"{path} [set]")
    vary = _flatten(raw.get("vary", {}), f"{path} [vary]")
    cases = _cases(raw.get("cases"), path)
    for where, table in ((f"{path} [set]", fixed), (f"{path} [vary]", vary),
                         *((f"{path} [cases] {n}", c) for n, c in cases.items())):
        for dotted in table:
            _split(dotted, where)
    for dotted, values in vary.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{path} [vary]: {dotted!r} must be a non-empty list of values, "
                             f"got {values!r}.")
    both = set(fixed) & set(vary)
    if both:
        raise ValueError(f"{path}: {sorted(both)[0]!r} is both in [set] and in [vary].")
    for case, table in cases.items():
        if set(table) & set(vary):
            raise ValueError(f"{path}: {sorted(set(table) & set(vary))[0]!r} is both in [vary] and "
                             f"in [cases] {case}.")
    if "model.workers" not in fixed:
        fixed["model.workers"] = 1              # one task, one core (see the module docstring)
    keys = list(vary)
    combos = list(itertools.product(*(vary[k] for k in keys)))
    grid = run_names(keys, combos) if keys else [""]
    runs = []
    for case, overrides in (cases or {"": {}}).items():
        for grid_name, combo in zip(grid, combos):
            run_name = "_".join(x for x in (case, grid_name) if x) or "run"
            values = ({"case": case} if cases else {}) | dict(zip(keys, combo))
            try:
                sc = base.replace(**_tables({**fixed, **overrides, **dict(zip(keys, combo))}))
            except ValueError as err:
                raise ValueError(f"{path}: run {run_name}: {err}") from None
            sc = sc.replace(**{"": {"name": f"{base.name}-{run_name}"}}, output={"progress": False})
            runs.append(Run(name=run_name, values=values, raw=sc.as_toml_dict()))
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: two runs would share a folder name; make the [vary] values "
                         "and the [cases] names distinct.")
    return Sweep(source=str(path), scenario=name, vary=vary, runs=runs, cases=tuple(cases))


def _cases(table, path) -> dict:
    """[cases]: name = {"section.key" = value, ...}, one run each (times the [vary] grid): the
    levers of a study, one at a time. {} without [cases]."""
    if table is None:
        return {}
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{path} [cases]: a table of named cases, each a table of "
                         f"'section.key' = value (an empty one for the base), got {table!r}.")
    out = {}
    for name, case in table.items():
        if not isinstance(case, dict):
            raise ValueError(f"{path} [cases]: case {name!r} must be a table of 'section.key' = "
                             f"value, got {case!r}.")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+=-]*", name):
            raise ValueError(f"{path} [cases]: case name {name!r} is not a folder name (letters, "
                             f"digits and . _ + = -, not starting with a sign).")
        out[name] = _flatten(case, f"{path} [cases] {name}")
    return out


def run_one(raw: dict, out: str, values: dict, digest: str) -> dict:
    """One run of a sweep (a Dask task): run_scenario into `out`, its summary row back.

    Any error becomes a row with status "failed" and the error text; the row is also written to
    out/sweep.json so that a re-run skips complete runs. The folder is the sweep's: what an
    earlier, failed or stopped, run left there is replaced (overwrite=True)."""
    t0 = time.perf_counter()
    row = dict(values)
    out_path = Path(out)
    try:
        from granbreak.dem import run_scenario
        sc = scn.validate(raw, f"<sweep run {out_path.name}>")
        res, sm, _, _ = run_scenario(sc, out_path, progress=False, overwrite=True)
        last = sm.rows[-1]
        ev = {k: np.array([e[k] for e in res.events], dtype=int)
              for k in ("parent", "stage", "generation", "n_fragments")}
        rb = analysis.rebreakage(ev["generation"], ev["n_fragments"])
        by_age = analysis.rebreakage_by_age(ev["parent"], ev["stage"], ev["generation"], ev["n_fragments"],
                                            res.n_initial, len(res.stages))
        row.update(status="complete", final_void_ratio=sm.final_void_ratio,
                   ncl_slope_past_yield=sm.ncl_slope_past_yield,
                   fractal_dimension=sm.fractal_dimension, events=res.n_parents,
                   final_grains=res.stages[-1].n_grains, yield_stress=sm.ncl_fit.yield_stress,
                   ncl_slope_predicted=sm.ncl_fit.predicted, fractal_decades=sm.fractal_fit.decades,
                   hump_share=last.hump_share, relative_breakage=last.relative_breakage,
                   ultimate_overshoot=last.ultimate_overshoot, rebreakage_pooled=rb.pooled,
                   rebreakage_next_stage=by_age.within(1) if len(res.stages) > 1 else float("nan"), error="")
    except Exception as err:                     # noqa: BLE001 — a failed run is a row
        row.update(status="failed", error=f"{type(err).__name__}: {err}".replace("\n", " "))
    row["wall_time_s"] = time.perf_counter() - t0
    out_path.mkdir(parents=True, exist_ok=True)
    (out_path / "sweep.json").write_text(json.dumps(dict(row=_jsonable(row), digest=digest),
                                                    indent=1) + "\n")
    return row


def old_status(status):
    """A status as this granbreak says it (run.json's words): the "completed" of a sweep.json or
    summary.csv of an earlier granbreak is "complete"."""
    return "complete" if status == "completed" else status


def _jsonable(row: dict) -> dict:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else repr(v)) for k, v in row.items()}


def _done(run: Run, folder: Path) -> dict | None:
    try:
        info = json.loads((folder / "sweep.json").read_text())
    except (OSError, ValueError):
        return None
    if info.get("digest") != run.digest or old_status(info.get("row", {}).get("status")) != "complete":
        return None
    row = dict(info["row"], status="complete")
    return {k: (float(v) if isinstance(v, str) and v in ("nan", "inf", "-inf") else v)
            for k, v in row.items()}


def out_dir(sweep_path, out=None) -> Path:
    """The sweep's output folder: `out`, or out/<sweep file stem>."""
    return Path(out) if out else Path("out") / Path(sweep_path).stem


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ValueError("granbreak sweep runs on Dask distributed, which is not installed: "
                         "pip install 'granbreak[sweep]'.") from None
    return distributed


def _client(scheduler, workers, n_tasks, security=None):
    Client, LocalCluster = _distributed().Client, _distributed().LocalCluster
    if scheduler:
        return Client(scheduler, timeout="30s", security=security), None
    n = min(workers or os.cpu_count() or 1, max(n_tasks, 1))
    import logging
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_sweep(path, out=None, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, log=None, security=None) -> list[dict]:
    """Run a sweep file on Dask: a LocalCluster of `workers` processes (default one per core),
    or the scheduler at `scheduler` (tcp://host:8786, tls://host:8786). security: Dask's
    distributed.security.Security for the scheduler's connection (None: Dask's configuration,
    which is where `distributed.comm.tls` settings are read from). Returns the summary rows
    (grid order) and writes DIR/summary.csv, DIR/ncl_overlay.png, DIR/psd_overlay.png."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}.")
    if scheduler is not None and not isinstance(scheduler, str):
        raise TypeError(f"scheduler must be an address string like 'tcp://host:8786', "
                        f"got {scheduler!r}.")
    sweep = load_sweep(path)
    root = out_dir(path, out)
    root.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict] = {}
    todo = []
    for run in sweep.runs:
        done = _done(run, root / run.name)
        if done is not None:
            rows[run.name] = done
        else:
            todo.append(run)
    total = len(sweep.runs)
    if progress and rows:
        log(f"sweep: {len(rows)}/{total} runs already complete, skipped")
    if todo:
        as_completed = _distributed().as_completed
        client, cluster = _client(scheduler, workers, len(todo), security)
        try:
            futures = {client.submit(run_one, r.raw, str((root / r.name).resolve()), r.values,
                                     r.digest, key=f"granbreak-sweep-{r.name}-{r.digest}",
                                     pure=False): r for r in todo}
            for fut in as_completed(futures):
                r = futures[fut]
                try:
                    row = fut.result()
                except Exception as err:         # noqa: BLE001 — the worker itself failed
                    row = dict(r.values, status="failed", wall_time_s=float("nan"),
                               error=f"{type(err).__name__}: {err}")
                rows[r.name] = row
                if progress:
                    n_failed = sum(1 for x in rows.values() if x["status"] != "complete")
                    log(f"sweep: {len(rows)}/{total} runs done ({n_failed} failed); "
                        f"{r.name}: {row['status']} in {row['wall_time_s']:.1f} s")
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    ordered = [dict(run=r.name, **rows[r.name]) for r in sweep.runs]
    write_summary(root / "summary.csv", sweep.keys, ordered)
    plot_overlays(root, sweep, ordered)
    return ordered


def write_summary(path: Path, keys: list[str], rows: list[dict]):
    """summary.csv: run, the varied keys, status, the run's numbers, error."""
    cols = ["run", *keys, *SUMMARY_TAIL]
    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        wr.writeheader()
        for row in rows:
            wr.writerow({c: row.get(c, "") for c in cols})


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def plot_overlays(root: Path, sweep: Sweep, rows: list[dict]):
    """ncl_overlay.png (e vs σ_v, log σ) and psd_overlay.png (final PSD, log d) of the complete
    runs, coloured by the first varied key (a colour bar when it is numeric, else a legend)."""
    from granbreak.dem.outputs.figures import pyplot
    plt = pyplot()
    from matplotlib import cm, colors as mcolors
    done = [r for r in rows if r["status"] == "complete" and (root / r["run"] / "ncl.csv").is_file()]
    keys = sweep.keys
    key = keys[0] if keys else None
    vals = [r.get(key) for r in done] if key else []
    numeric = bool(vals) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                 for v in vals)
    if numeric:
        lo, hi = min(vals), max(vals)
        norm = mcolors.Normalize(lo, hi if hi > lo else lo + 1)
        cmap = plt.get_cmap("viridis")
        colour = lambda r: cmap(norm(r[key]))
    else:
        cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        colour = lambda r: cycle[done.index(r) % len(cycle)]
    styles = ["-", "--", ":", "-."]
    others = keys[1:]
    combos = sorted({tuple(repr(r.get(k)) for k in others) for r in done})
    style = lambda r: styles[combos.index(tuple(repr(r.get(k)) for k in others)) % len(styles)]
    legend = len(done) <= 12
    for name, xlabel, ylabel, series in (
            ("ncl_overlay.png", "vertical stress σ_v [Pa]", "void ratio e", _ncl_series),
            ("psd_overlay.png", "grain size d [m]", "percent finer by area [%]", _psd_series)):
        fig, ax = plt.subplots(figsize=(7, 5))
        for r in done:
            x, y = series(root / r["run"])
            ax.plot(x, y, style(r), color=colour(r), marker="o" if name.startswith("ncl") else None,
                    ms=3, label=r["run"])
        ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{Path(sweep.source).stem}: {len(done)} complete runs"
                     + (f" of {len(rows)}" if len(done) < len(rows) else ""))
        if numeric:
            fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, label=key)
        if legend and done:
            ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(root / name, dpi=120)
        plt.close(fig)


def _ncl_series(folder: Path):
    rows = _read_csv(folder / "ncl.csv")
    return [float(r["sigma_v"]) for r in rows], [float(r["void_ratio"]) for r in rows]


def _psd_series(folder: Path):
    rows = _read_csv(folder / "psd.csv")
    last = max(int(r["stage"]) for r in rows)
    rows = [r for r in rows if int(r["stage"]) == last]
    return [float(r["d"]) for r in rows], [float(r["percent_finer"]) for r in rows]
