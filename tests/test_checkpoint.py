"""Checkpoints: plain arrays and JSON that load no Python objects and are checked field by field;
the World rebuilt from one steps bit for bit like any other rebuild of it, a cold model checks like
the warm one, writes are atomic, and a run killed with SIGKILL (after a stage, while writing a
checkpoint, or between two breakage cycles) resumes to CSVs byte-identical to an uninterrupted
run."""
import hashlib
import io
import json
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
from granbreak.dem import Oedometer, run_scenario
from granbreak.dem.protocol import checkpoint
from granbreak.dem.outputs import figures
from granbreak.dem.protocol.packing import random_grain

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
    state = checkpoint.capture(oed, 0, 1e6, 0)
    a = checkpoint.rebuild(oed, state)
    b = checkpoint.rebuild(oed, checkpoint.decode(checkpoint.encode(state)))   # as read from disk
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


def built_state(**sections):
    """An Oedometer of a built tiny packing, stepped so that grains move and touch, and its state."""
    oed = Oedometer(tiny(**sections), progress=False)
    oed.build()
    oed.set_stage_dt(1.0)
    oed.world.step(60, 1.0)
    return oed, checkpoint.capture(oed, 0, 0.0, 0)


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    oed, state = built_state(breakage={"enabled": False})
    checkpoint.write(tmp_path, state)
    later = checkpoint.capture(oed, 0, 0.0, 7)

    def killed(*a):
        raise KeyboardInterrupt                        # as if stopped between write and rename
    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.write(tmp_path, later)
    monkeypatch.undo()
    assert checkpoint.read(tmp_path)["broken_total"] == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [checkpoint.NAME]
    (tmp_path / checkpoint.NAME).write_bytes(b"not an archive")
    with pytest.raises(ValueError, match="not a granbreak checkpoint"):
        checkpoint.read(tmp_path)


def test_round_trip_is_exact_with_infinities_and_unchecked_grains():
    """The unbreakable control's grains (ε = inf), a grain never checked (last_lf None) and one
    checked at inf, an infinite conservation figure, an event: read back bit for bit."""
    oed, _ = built_state(breakage={"enabled": False})
    grains = list(oed.world.grains.values())
    grains[0].last_lf, grains[0].last_load = float("inf"), 2.5
    grains[1].last_lf = 0.7
    oed.result.conservation["momentum_rel_change"] = float("inf")
    oed.result.events.append(dict(step=3, stage=0, parent=4, generation=0, d=1.2e-3, load_factor=0.5,
                                  n_fragments=2))
    state = checkpoint.capture(oed, 0, 0.0, 0)
    back = checkpoint.decode(checkpoint.encode(state, "run-1"))
    assert back["run_id"] == "run-1" and back["kind"] == "checkpoint"
    assert [r["last_lf"] for r in back["grains"]][:3] == [float("inf"), 0.7, None]
    assert all(r["eps"] == float("inf") for r in back["grains"])
    for key in ("position", "angle", "velocity", "angular_velocity"):
        assert back[key].tobytes() == np.asarray(state[key]).tobytes()
    for r0, r1 in zip(state["grains"], back["grains"]):
        assert r0["vertices"].tobytes() == r1["vertices"].tobytes()
        assert [p.tobytes() for p in r0["pieces"]] == [p.tobytes() for p in r1["pieces"]]
        assert ({k: v for k, v in r0.items() if k not in ("vertices", "pieces")}
                == {k: v for k, v in r1.items() if k not in ("vertices", "pieces")})
    assert back["rng"] == state["rng"]
    assert back["world"]["piston"]["position"] == list(state["world"]["piston"]["position"])
    assert back["result"].conservation == state["result"].conservation
    assert back["result"].events == state["result"].events
    pk0, pk1 = state["result"].packing, back["result"].packing
    assert [p.tobytes() for p in pk0.polygons] == [p.tobytes() for p in pk1.polygons]
    assert (pk0.width, pk0.top) == (pk1.width, pk1.top)


def _repack(data: bytes, **changes) -> bytes:
    """The archive `data` with some members replaced (None: removed)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _meta(data: bytes, **changes) -> np.ndarray:
    """The archive's meta member with dotted keys changed."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        meta = json.loads(z["meta"].tobytes())
    for dotted, v in changes.items():
        *path, last = dotted.split(".")
        d = meta
        for k in path:
            d = d[k]
        d[last] = v
    return np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)


@pytest.fixture(scope="module")
def sound():
    _, state = built_state()
    return checkpoint.encode(state, "r")


@pytest.mark.parametrize("change, field", [
    (lambda d: _repack(d, grain_vertex_offsets=np.array([0, 3], dtype=np.int64)), "grain_vertex_offsets"),
    (lambda d: _repack(d, position=np.full((20, 2), np.nan)), "position"),
    (lambda d: _repack(d, grain_mass=np.ones(20, dtype=np.int64)), "grain_mass"),
    (lambda d: _repack(d, angle=np.zeros(19)), "angle"),
    (lambda d: _repack(d, extra=np.zeros(3)), "extra"),
    (lambda d: _repack(d, stage_d=None), "stage_d"),
    (lambda d: _repack(d, grain_eps=np.array([object()] * 20, dtype=object)), "grain_eps"),
    (lambda d: _repack(d, meta=_meta(d, format=1)), "format"),
    (lambda d: _repack(d, meta=_meta(d, **{"rng.bit_generator": "MT19937"})), "rng.bit_generator"),
    (lambda d: _repack(d, meta=_meta(d, **{"world.dt": -1.0})), "world.dt"),
    (lambda d: _repack(d, meta=_meta(d, **{"scenario.packing.n_grains": -3})), "scenario"),
    (lambda d: _repack(d, meta=_meta(d, next_stage=2)), "result.stages"),
    (lambda d: _repack(d, meta=_meta(d, **{"world.next_gid": 3})), "world.next_gid"),
    (lambda d: _repack(d, meta=np.frombuffer(b"\xff{", dtype=np.uint8)), "meta"),
])
def test_every_field_is_checked_on_load(tmp_path, sound, change, field):
    """A doctored or damaged checkpoint: one line naming the file and the field; a member holding
    Python objects (a pickle inside the archive) is refused, not unpickled."""
    (tmp_path / checkpoint.NAME).write_bytes(change(sound))
    with pytest.raises(ValueError) as err:
        checkpoint.read(tmp_path)
    text = str(err.value)
    assert "\n" not in text and str(tmp_path / checkpoint.NAME) in text and f"'{field}'" in text, text


class _Payload:
    """What a doctored pickle does when it is loaded: here, leave a file."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_old_pickle_checkpoint_is_refused_not_loaded(tmp_path, capsys):
    """A checkpoint.pkl (the old format; here one whose loading runs code) is never unpickled:
    --resume says it is of the old unsafe format, in one line, and nothing runs."""
    marker = tmp_path / "payload-ran"
    out = tmp_path / "o"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"status": "interrupted", "scenario": tiny().as_toml_dict()}))
    (out / "checkpoint.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    assert cli.main(["run", "--resume", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "old pickle format" in err and "checkpoint.pkl" in err
    assert not marker.exists()
    with pytest.raises(ValueError, match="old pickle format"):
        checkpoint.read(out)
    (out / "fault.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ValueError, match="fault.pkl: a checkpoint in the old pickle format"):
        checkpoint.read(out, checkpoint.FAULT_NAME)
    assert not marker.exists()


def test_checkpoint_does_not_import_the_oedometer():
    """protocol/checkpoint.py imports no Oedometer at all: it knows the Oedometer by the attributes it
    reads; the Oedometer of a checkpoint is Oedometer.from_checkpoint, and the old path's
    checkpoint.inspect only a deprecated alias of it (in the deprecated module, not in this one)."""
    import ast
    tree = ast.parse((ROOT / "granbreak" / "dem" / "protocol" / "checkpoint.py").read_text())
    imported = [getattr(n, "module", None) or n.names[0].name for n in ast.walk(tree)
                if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not [m for m in imported if "oedometer" in m], imported
    assert not hasattr(checkpoint, "inspect")
    assert callable(Oedometer.from_checkpoint)
    from granbreak.dem import checkpoint as old
    with pytest.warns(DeprecationWarning, match="Oedometer.from_checkpoint"):
        with pytest.raises(ValueError, match="no checkpoint.npz"):
            old.inspect(ROOT / "tests")


KILLER = """
import os, signal, sys
from pathlib import Path
from granbreak.dem import scenario
from granbreak.dem import run_scenario
from granbreak.dem.protocol import checkpoint
stage, when = int(sys.argv[3]), sys.argv[4]
real_atomic = checkpoint.atomic_write

def atomic(path, data):
    if Path(path).name != checkpoint.NAME:
        return real_atomic(path, data)
    state = checkpoint.decode(data)
    if when == "during_write" and state["next_stage"] == stage + 1:
        with open(str(path) + ".partial.tmp", "wb") as fh:   # the temporary file written, not renamed
            fh.write(data[: len(data) // 2])
        os.kill(os.getpid(), signal.SIGKILL)
    real_atomic(path, data)
    if when == "after" and state["next_stage"] == stage + 1:
        os.kill(os.getpid(), signal.SIGKILL)
    if when == "between_cycles" and state["partial"] and state["next_stage"] == stage:
        os.kill(os.getpid(), signal.SIGKILL)

checkpoint.atomic_write = atomic
if __name__ == "__main__":
    run_scenario(scenario.load(sys.argv[1]), sys.argv[2], progress=False)
"""


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    with pytest.MonkeyPatch.context() as mp:           # the CSVs are compared, not the figures
        mp.setattr(figures, "write_figures", skip_figures)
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
    from granbreak.dem.outputs.vtk import read_pvd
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


def test_killed_between_cycles_resumes_to_identical_csvs(tmp_path, uninterrupted, no_figures):
    """checkpoint_minutes = 0: a checkpoint after each breakage cycle but a stage's last. SIGKILL
    right after stage 1's; --resume goes on with stage 1's second cycle (no second ramp) and ends
    with the uninterrupted run's CSVs, byte for byte: both runs rebuild their World at every cycle
    boundary, whether a checkpoint is written there or not, so pymunk's contact warm start is the
    same in both."""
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
    for name in ("ncl.csv", "psd.csv", "events.csv"):
        assert (out / name).read_bytes() == (uninterrupted / name).read_bytes(), name
    got, rows = read_csv(out / "events.csv"), read_csv(out / "ncl.csv")
    assert before > 0 and {e["stage"] for e in got[:before]} >= {"1"}     # stage 1 had broken grains
    assert int(rows[1]["n_events"]) > state["partial"]["n_events"] > 0    # and broke more after it
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "complete" and info["resumed_at"] == [1]
    assert info["n_parents"] == len(got) == sum(int(r["n_events"]) for r in rows)
    assert info["conservation"]["area_rel_error"] < 1e-9
