"""Checkpoints: the World rebuilt from one steps bit for bit like any other rebuild of it, a cold
model checks like the warm one, writes are atomic, and a run killed with SIGKILL (after a stage,
or while writing a checkpoint) resumes to CSVs byte-identical to an uninterrupted run; one killed
between two breakage cycles resumes from the cycle."""
import hashlib
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import granbreak as gb
from granbreak import cli
from granbreak.dem import Oedometer, checkpoint, run_scenario
import granbreak.dem.run as run_module
from granbreak.dem.packing import random_grain

from test_run import read_csv, tiny, to_toml
from tiny_run import skip_figures

ROOT = Path(__file__).resolve().parents[1]


def state_digest(world) -> str:
    grains, pos, ang, vel, om = world.grain_state()
    arrays = [pos, ang, vel, om, np.array([world.piston.position.y, world.piston.velocity.y])]
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


def test_rebuilt_worlds_step_identically_and_keep_the_state():
    oed = Oedometer(tiny(breakage={"enabled": False}), progress=False)
    oed.build()
    oed.set_stage_dt(1.0)
    oed.world.step(150, 1.0)                          # moving grains, live contacts
    state = checkpoint.capture(oed, 1, 1e6, 0)
    a = checkpoint.rebuild(oed, state)
    b = checkpoint.rebuild(oed, pickle.loads(pickle.dumps(state)))      # as read from disk
    assert state_digest(a) == state_digest(b) == state_digest(oed.world)
    assert [g.gid for g in a.grains.values()] == [g.gid for g in oed.world.grains.values()]
    assert (a.steps, a.dt, a.next_gid, a.piston_force) == (oed.world.steps, oed.world.dt,
                                                           oed.world.next_gid, oed.world.piston_force)
    a.step(200, 1.0)
    b.step(200, 1.0)
    assert state_digest(a) == state_digest(b)


def shapes_and_loads(n):
    rng = np.random.default_rng(5)
    out = []
    for _ in range(n):
        v = random_grain(rng, 1.5e-3, int(rng.integers(5, 11)), 1.3)
        k = rng.choice(len(v), 3, replace=False)
        pts = [(v[i] + v[(i + 1) % len(v)]) / 2 for i in k]
        c = np.mean(v, axis=0)
        out.append((v, [gb.Contact(p, tuple(-(p - c) / np.linalg.norm(p - c) * 30.0)) for p in pts]))
    return out


def test_cold_model_checks_bitwise_like_the_warm_one():
    """A resumed run's model starts with an empty shape cache: a shape's first check and its later
    ones must give the same load factor to the last bit (the same products either way), or a resumed
    run would not end with the CSVs of the uninterrupted one."""
    m = gb.Material(nu=0.2, eps=2e7, thickness=1e-3)
    for v, cs in shapes_and_loads(6):
        warm = gb.BreakageModel(m, elements=32, grid=16)
        lf = [warm.check(v, cs).load_factor for _ in range(3)]
        assert lf[0] == lf[1] == lf[2]
        assert gb.BreakageModel(m, elements=32, grid=16).check(v, cs).load_factor == lf[0]


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    checkpoint.write(tmp_path, {"format": checkpoint.FORMAT, "next_stage": 1})

    def killed(*a):
        raise KeyboardInterrupt                        # as if stopped between write and rename
    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.write(tmp_path, {"format": checkpoint.FORMAT, "next_stage": 2})
    monkeypatch.undo()
    assert checkpoint.read(tmp_path)["next_stage"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [checkpoint.NAME]
    (tmp_path / checkpoint.NAME).write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match="not a readable granbreak checkpoint"):
        checkpoint.read(tmp_path)


KILLER = """
import os, signal, sys
from granbreak.dem import scenario
from granbreak.dem import checkpoint, run_scenario
stage, when = int(sys.argv[3]), sys.argv[4]
real_write, real_atomic = checkpoint.write, checkpoint.atomic_write

def write(directory, state, name=checkpoint.NAME):
    if when == "during_write" and state["next_stage"] == stage + 1:
        def half(path, data):                          # the temporary file written, not renamed
            with open(str(path) + ".partial.tmp", "wb") as fh:
                fh.write(data[: len(data) // 2])
            os.kill(os.getpid(), signal.SIGKILL)
        checkpoint.atomic_write = half
    path = real_write(directory, state, name)
    if when == "after" and state["next_stage"] == stage + 1:
        os.kill(os.getpid(), signal.SIGKILL)
    if when == "between_cycles" and state.get("partial") and state["next_stage"] == stage:
        os.kill(os.getpid(), signal.SIGKILL)
    return path

checkpoint.write = write
if __name__ == "__main__":
    run_scenario(scenario.load(sys.argv[1]), sys.argv[2], progress=False)
"""


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    with pytest.MonkeyPatch.context() as mp:           # the CSVs are compared, not the figures
        mp.setattr(run_module, "write_figures", skip_figures)
        res, _, _, _ = run_scenario(tiny(), out, progress=False)
    assert [s.n_events > 0 for s in res.stages][1:] == [True, True]   # breakage before the kill
    return out


@pytest.mark.parametrize("when,stage", [("after", 1), ("during_write", 1)])
def test_killed_run_resumes_to_identical_csvs(tmp_path, uninterrupted, when, stage, no_figures):
    """SIGKILL after stage 1's checkpoint, or while writing stage 1's checkpoint (stage 0's then
    stays the valid one), then `granbreak run --resume`: ncl, psd and events CSVs byte-identical.
    The run killed after stage 1 writes VTK (which only reads the DEM state): its resumed grains.pvd
    lists one file per stage, in stress order, each holding that stage's grains (the series is
    continued, not restarted)."""
    from granbreak.dem.vtk import read_pvd
    import meshio
    vtk = when == "after"
    path = tmp_path / "s.toml"
    path.write_text(to_toml(tiny(output={"vtk": vtk}).as_toml_dict()))
    (tmp_path / "killer.py").write_text(KILLER)
    out = tmp_path / "o"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, str(tmp_path / "killer.py"), str(path), str(out), str(stage), when],
                       env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == -signal.SIGKILL, p.stderr
    state = checkpoint.read(out)
    done = stage + 1 if when == "after" else stage
    assert state["next_stage"] == done
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 0
    for name in ("ncl.csv", "psd.csv", "events.csv"):
        assert (out / name).read_bytes() == (uninterrupted / name).read_bytes(), name
    import json
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "complete" and info["resumed_at"] == [done]
    rows = read_csv(out / "ncl.csv")
    assert len(rows) == 3
    assert (out / "grains.pvd").exists() == vtk
    if vtk:
        series = read_pvd(out / "grains.pvd")
        assert [t for t, _ in series] == [float(r["sigma_v"]) for r in rows]
        for (t, f), r in zip(series, rows):
            assert sum(len(b.data) for b in meshio.read(f).cells) == int(r["n_grains"])


def test_killed_between_cycles_resumes_from_the_next_cycle(tmp_path, uninterrupted, no_figures):
    """checkpoint_minutes = 0: a checkpoint after each breakage cycle but a stage's last. SIGKILL
    right after stage 1's; --resume goes on with stage 1's second cycle (no second ramp). Up to
    the kill the run is the uninterrupted one (stage 0's row and every event before the checkpoint
    byte-identical: writing it does not touch the run); after it, a run of its own (the rebuilt
    World starts its contacts afresh), complete, with every event counted once, area conserved."""
    path = tmp_path / "s.toml"
    path.write_text(to_toml(tiny(output={"checkpoint_minutes": 0.0}).as_toml_dict()))
    (tmp_path / "killer.py").write_text(KILLER)
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, str(tmp_path / "killer.py"), str(path), str(out), "1", "between_cycles"],
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=300)
    assert p.returncode == -signal.SIGKILL, p.stderr
    state = checkpoint.read(out)
    assert state["next_stage"] == 1 and state["partial"]["cycle"] == 1
    before = len(state["result"].events)
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 0
    got, whole = read_csv(out / "events.csv"), read_csv(uninterrupted / "events.csv")
    assert before > 0 and got[:before] == whole[:before]
    assert {e["stage"] for e in got[:before]} >= {"1"}                  # stage 1 had broken grains
    rows, ref = read_csv(out / "ncl.csv"), read_csv(uninterrupted / "ncl.csv")
    assert len(rows) == 3 and rows[0] == ref[0]
    assert int(rows[1]["n_events"]) >= state["partial"]["n_events"] > 0
    import json
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "complete" and info["resumed_at"] == [1]
    assert info["n_parents"] == len(got) == sum(int(r["n_events"]) for r in rows)
    assert info["conservation"]["area_rel_error"] < 1e-9
