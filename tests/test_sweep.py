"""Sweeps on Dask: validation before any run, the grid, a LocalCluster and a scheduler + worker
on loopback ports, the summary against each run's own run.json, re-runs skipping finished runs."""
import csv
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from granbreak.dem import sweep
from tiny_run import ALL_OUTPUTS, TINY, tiny_run

ROOT = Path(__file__).resolve().parents[1]


def _set_table() -> str:
    """The tiny run's scenario keys as a sweep [set] table."""
    lines = ["[set]"]
    for section, keys in TINY.items():
        for k, v in keys.items():
            text = str(v).lower() if isinstance(v, bool) else repr(v)
            lines.append(f'"{section}.{k}" = {text}')
    return "\n".join(lines) + "\n"


def write_sweep(tmp_path, vary: str, name="s.toml", scenario="oedometer_small") -> Path:
    path = tmp_path / name
    path.write_text(f'scenario = "{scenario}"\n' + _set_table() + "[vary]\n" + vary)
    return path


def test_grid_names_and_overrides(tmp_path):
    path = write_sweep(tmp_path, '"material.b" = [0.3, 0.5, 0.8]\n"packing.seed" = [1, 2, 3]\n'
                       '"material.seed" = [4]\n')
    sw = sweep.load_sweep(path)
    assert len(sw.runs) == 9
    assert sw.runs[0].name == "b=0.3_packing.seed=1_material.seed=4"      # shared last part: dotted
    assert len({r.name for r in sw.runs}) == 9
    r = sw.runs[5]
    assert r.values == {"material.b": 0.5, "packing.seed": 3, "material.seed": 4}
    assert r.raw["material"]["b"] == 0.5 and r.raw["packing"]["seed"] == 3
    assert r.raw["packing"]["n_grains"] == 12                              # [set]
    assert r.raw["model"]["workers"] == 1                                  # one task, one core


def test_cases_one_lever_at_a_time_times_the_grid(tmp_path):
    """[cases]: each named case is one set of overrides on top of [set], run over the [vary] grid;
    its name leads the folder name and is summary.csv's "case" column."""
    path = write_sweep(tmp_path, '"packing.seed" = [1, 2]\n[cases]\nbase = {}\n'
                       'von_mises = {"breakage.criterion" = "von_mises"}\n'
                       '"b=1" = {"material.b" = 1.0, "relax.max_steps" = 300}\n')
    sw = sweep.load_sweep(path)
    assert [r.name for r in sw.runs] == ["base_seed=1", "base_seed=2", "von_mises_seed=1",
                                         "von_mises_seed=2", "b=1_seed=1", "b=1_seed=2"]
    assert sw.keys == ["case", "packing.seed"]
    vm, b1 = sw.runs[3], sw.runs[5]
    assert vm.values == {"case": "von_mises", "packing.seed": 2}
    assert vm.raw["breakage"]["criterion"] == "von_mises" and vm.raw["material"]["b"] == 0.5
    assert b1.raw["material"]["b"] == 1.0 and b1.raw["relax"]["max_steps"] == 300   # over [set]
    assert sw.runs[0].raw["relax"]["max_steps"] == 400
    # without [vary]: the case names alone
    alone = tmp_path / "c.toml"
    alone.write_text('scenario = "oedometer_small"\n[cases]\nbase = {}\nsoft = {"material.eps" = 1e7}\n')
    assert [r.name for r in sweep.load_sweep(alone).runs] == ["base", "soft"]
    for bad, match in (('[cases]\n"a/b" = {}\n', "not a folder name"),
                       ('[cases]\nx = 3\n', "must be a table"),
                       ('[cases]\nx = {"material.bb" = 1}\n', "'material.bb' is unknown"),
                       ('[vary]\n"material.b" = [1.0]\n[cases]\nx = {"material.b" = 2.0}\n', "both in")):
        alone.write_text('scenario = "oedometer_small"\n' + bad)
        with pytest.raises(ValueError, match=match):
            sweep.load_sweep(alone)


@pytest.mark.parametrize("vary, match", [
    ('"material.bb" = [1.0]\n', "'material.bb' is unknown"),
    ('"materials.b" = [1.0]\n', "'materials.b' has no scenario section"),
    ('"material.b" = 0.5\n', "must be a non-empty list"),
    ('"material.b" = [0.5, "x"]\n', r"run b=x: .*'b' in \[material\] must be a number"),
    ('"loading.sigma_max" = [1.0]\n', "must be < sigma_max"),
    ('"loading.ramp_steps" = [10]\n', "both in"),
])
def test_bad_keys_fail_in_one_line_before_any_run(tmp_path, vary, match):
    path = write_sweep(tmp_path, vary)
    with pytest.raises(ValueError, match=match) as err:
        sweep.run_sweep(path, out=tmp_path / "out", progress=False)
    assert "\n" not in str(err.value) and str(path) in str(err.value)
    assert not (tmp_path / "out").exists()


def test_bad_workers_and_scheduler(tmp_path):
    path = write_sweep(tmp_path, '"material.b" = [0.5]\n')
    with pytest.raises(ValueError, match="workers"):
        sweep.run_sweep(path, out=tmp_path / "out", workers=0)
    with pytest.raises(TypeError, match="scheduler"):
        sweep.run_sweep(path, out=tmp_path / "out", scheduler=8786)


def test_unknown_top_level_key(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('scenario = "oedometer_small"\n[vary]\n"material.b" = [0.5]\n[sett]\n')
    with pytest.raises(ValueError, match="'sett' is unknown"):
        sweep.load_sweep(path)


def test_failed_run_is_a_row(tmp_path):
    row = sweep.run_one({"packing": {"n_grains": -1}}, str(tmp_path / "bad"), {"packing.n_grains": -1},
                        "x")
    assert row["status"] == "failed" and "n_grains" in row["error"]
    assert json.loads((tmp_path / "bad" / "sweep.json").read_text())["row"]["status"] == "failed"
    sweep.write_summary(tmp_path / "summary.csv", ["packing.n_grains"], [dict(run="bad", **row)])
    (back,) = csv.DictReader(open(tmp_path / "summary.csv"))
    assert back["status"] == "failed" and "n_grains" in back["error"]


def test_old_completed_status_is_read_as_complete(tmp_path):
    """A sweep.json of an earlier granbreak says "completed": the run counts as complete (skipped,
    its row says "complete"); any other word, or another scenario, reruns it."""
    path = write_sweep(tmp_path, '"material.b" = [0.5]\n')
    run = sweep.load_sweep(path).runs[0]
    folder = tmp_path / "out" / run.name
    folder.mkdir(parents=True)
    for status, digest, done in (("completed", run.digest, True), ("complete", run.digest, True),
                                 ("failed", run.digest, False), ("completed", "other", False)):
        (folder / "sweep.json").write_text(json.dumps({"row": {"status": status, "final_void_ratio": 0.4},
                                                       "digest": digest}))
        row = sweep._done(run, folder)
        assert (row is not None) == done and (row is None or row["status"] == "complete")


def test_scheduler_security_is_handed_to_dask(tmp_path, monkeypatch):
    """run_sweep(security=...) connects to the scheduler with it (Dask's TLS for a shared
    cluster, docs/sweeps.md): the Client gets the Security object as given."""
    seen = {}

    class Stop(Exception):
        pass

    class FakeClient:
        def __init__(self, address, timeout=None, security=None):
            seen.update(address=address, security=security)
            raise Stop
    fake = type("distributed", (), {"Client": FakeClient, "LocalCluster": None, "as_completed": None})
    monkeypatch.setattr(sweep, "_distributed", lambda: fake)
    marker = object()
    path = write_sweep(tmp_path, '"material.b" = [0.5]\n')
    with pytest.raises(Stop):
        sweep.run_sweep(path, out=tmp_path / "out", scheduler="tls://head:8786", security=marker,
                        progress=False)
    assert seen == {"address": "tls://head:8786", "security": marker}
    text = (ROOT / "docs" / "sweeps.md").read_text()
    for needed in ("pickle", "trusted", "distributed.security.Security", "--tls-ca-file", "--tls-cert",
                   "--tls-key", "require-encryption", "tls://"):
        assert needed in text, needed


def _check_rows(out: Path, rows, keys):
    table = list(csv.DictReader(open(out / "summary.csv")))
    assert [r["run"] for r in table] == [r["run"] for r in rows]
    assert list(table[0])[:1 + len(keys)] == ["run", *keys]
    for r in table:
        info = json.loads((out / r["run"] / "run.json").read_text())
        assert r["status"] == "complete" == info["status"]          # one vocabulary
        assert float(r["final_void_ratio"]) == info["final_void_ratio"]
        assert int(r["events"]) == info["n_parents"]
        assert int(r["final_grains"]) == info["n_final"]
        assert float(r["wall_time_s"]) > 0
    return table


@pytest.mark.slow
def test_local_cluster_two_runs_and_rerun_skips(tmp_path):
    path = write_sweep(tmp_path, '"material.b" = [0.5, 0.8]\n')
    out = tmp_path / "out"
    lines = []
    rows = sweep.run_sweep(path, out=out, workers=2, log=lines.append)
    table = _check_rows(out, rows, ["material.b"])
    assert [float(r["material.b"]) for r in table] == [0.5, 0.8]
    assert any("2/2 runs done" in s for s in lines)
    # b = 0.5 is the tiny run itself: on a Dask worker it gives the in-process result exactly
    # (and the in-process run wrote VTK files and a movie: outputs only read the DEM state)
    alone = list(csv.DictReader(open(tiny_run(**ALL_OUTPUTS) / "ncl.csv")))
    assert list(csv.DictReader(open(out / "b=0.5" / "ncl.csv"))) == alone
    for png in ("ncl_overlay.png", "psd_overlay.png"):
        assert (out / png).stat().st_size > 10_000
    stamp = [(out / r["run"] / "sweep.json").stat().st_mtime_ns for r in rows]
    lines.clear()
    t0 = time.perf_counter()
    again = sweep.run_sweep(path, out=out, workers=2, log=lines.append)
    assert time.perf_counter() - t0 < 5                      # no cluster started, no run
    assert lines == ["sweep: 2/2 runs already complete, skipped"]
    assert [(out / r["run"] / "sweep.json").stat().st_mtime_ns for r in rows] == stamp
    assert [r["final_void_ratio"] for r in again] == [r["final_void_ratio"] for r in rows]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_scheduler_and_worker_on_loopback(tmp_path):
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                       address, "--host", "127.0.0.1", "--nworkers", "1",
                                       "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                                      env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        path = write_sweep(tmp_path, '"packing.seed" = [2]\n')
        rows = sweep.run_sweep(path, out=tmp_path / "out", scheduler=address, progress=False)
        _check_rows(tmp_path / "out", rows, ["packing.seed"])
        info = json.loads((tmp_path / "out" / "seed=2" / "run.json").read_text())
        assert info["seed"] == 2
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_latin1_sweep_file_names_the_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes('scenario = "oedometer_small"\n# à\n'.encode("latin-1"))
    with pytest.raises(ValueError, match=rf"{path}: not UTF-8"):
        sweep.load_sweep(path)
