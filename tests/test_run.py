"""Running a scenario: status in run.json, records on disk at every stage end, stages that end
unbalanced flagged, Ctrl-C ends cleanly, and each DEM fault detector stops the run saying where."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from granbreak.dem import scenario
from granbreak.dem import Oedometer, run_scenario
from granbreak.dem.protocol import checkpoint
from granbreak.dem.protocol import faults
from granbreak.dem.protocol.faults import DEMFault

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


def tiny(**sections):
    """20 grains, 3 stages from 2 to 10 MPa: breakage in every stage, in stage 1 in both its cycles
    (eps 1.4e7 Pa; at oedometer_small's 2e7, stage 1's second cycle broke nothing), seconds to run."""
    base = dict(packing={"n_grains": 20, "deposit_steps": 2000}, material={"eps": 1.4e7},
                loading={"sigma_min": 2e6, "sigma_max": 1e7, "n_stages": 3, "ramp_steps": 100},
                relax={"min_steps": 100, "max_steps": 600},
                breakage={"control": False, "max_cycles": 2}, output={"snapshots": 0, "progress": False})
    for k, v in sections.items():
        base.setdefault(k, {}).update(v)
    return scenario.load("oedometer_small").replace(**base)


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def fake_factory(material, criterion, **resolution):
    sys.path.insert(0, str(TESTS))
    from fake_model import FakeBreakageModel
    return FakeBreakageModel(material, criterion)


# --- fault detectors, one by one ---------------------------------------------------------------
@pytest.fixture
def built():
    oed = Oedometer(tiny(breakage={"enabled": False}), progress=False)
    oed.build()
    oed.stage = 0
    oed.set_stage_dt(1.0)
    return oed


def test_sound_packing_has_no_fault(built):
    built.watch(1.0, held=True)
    built.watch_overlap()
    polys, _ = built.world.world_polygons()
    # the settled packing overlaps by about the collision slop only: far below the 5 % limit
    assert faults.overlap_fraction(polys, built.world.width, built.world.piston_y) < 0.01


def test_grain_outside_the_box_is_a_fault(built):
    g = next(iter(built.world.grains.values()))
    g.body.position = (-0.5, 1.0)                          # left of the left wall
    with pytest.raises(DEMFault, match=rf"stage 0, step {built.world.steps}: 1 grain\(s\) left the box"
                                       rf".*grain {g.gid} left of the left wall"):
        built.watch(1.0)


def test_nan_is_a_fault(built):
    g = list(built.world.grains.values())[3]
    g.body.velocity = (math.nan, 0.0)
    with pytest.raises(DEMFault, match="NaN"):
        built.watch(1.0)


def test_overlap_above_limit_is_a_fault(built):
    w = built.world
    stack = list(w.grains.values())[:5]
    for g in stack[1:]:
        g.body.position = stack[0].body.position           # five grains on top of each other
    polys, _ = w.world_polygons()
    expected = (sum(g.area for g in stack) - polys_union_area(polys[:5])) / w.solid_area()
    assert expected > 0.1
    # plus the settled packing's own overlap (about the collision slop: well under 1 %)
    assert expected <= faults.overlap_fraction(polys, w.width, w.piston_y) < expected + 0.01
    with pytest.raises(DEMFault, match=r"overlap .* % of the solid area \(limit 5\.00 %"):
        built.watch_overlap()


def polys_union_area(polys):
    import shapely
    return shapely.union_all([shapely.Polygon(p) for p in polys]).area


def test_kinetic_energy_growing_while_held_is_a_fault():
    watch = faults.KineticWatch(limit=0.5, rises=5)
    for r in [1e-2, 5e-3, 2e-3, 1e-3, 5e-4]:                # decaying: sound
        assert watch(r) is None
    watch.reset()
    for r in [0.1, 0.2, 0.4, 0.8, 1.6]:                     # four rises only
        assert watch(r) is None
    assert "grew at 5 successive checks" in watch(3.2)
    watch.reset()
    for r in np.geomspace(1e-3, 0.4, 12):                   # growing but below the limit
        assert watch(float(r)) is None


def test_kinetic_fault_in_a_relaxation(built):
    """A grain pushed harder at every check: the relaxation stops with the fault."""
    w = built.world
    g = list(w.grains.values())[5]
    kick = []

    def step_and_kick(n=1, stress=None, _step=w.step):
        _step(n, stress)
        kick.append(1)
        g.body.velocity = (0.0, 0.05 * 1.5 ** len(kick))
    w.step = step_and_kick
    built.sc = built.sc.replace(faults={"ke_ratio_max": 1e-3})
    built._ke_watch = faults.KineticWatch(1e-3)
    with pytest.raises(DEMFault, match="kinetic energy grew"):
        built.relax(1.0)


# --- whole runs -----------------------------------------------------------------------------------
def test_fault_stops_the_run_status_failed_state_written(tmp_path, capsys):
    from granbreak import cli
    sc = tiny(faults={"overlap_max": 1e-6})                # the slop's overlap exceeds it at once
    path = tmp_path / "s.toml"
    import tomllib  # noqa: F401 — the scenario is written back as TOML below
    path.write_text(to_toml(sc.as_toml_dict()))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "DEM fault at stage 0, step" in err and "overlap" in err
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    assert info["status"] == "failed" and info["fault"]["stage"] == 0
    assert info["fault"]["step"] > 0 and "overlap" in info["fault"]["what"]
    assert "fault.npz" in err and (tmp_path / "o" / "fault.png").stat().st_size > 0
    fault = checkpoint.read(tmp_path / "o", checkpoint.FAULT_NAME)        # the failing state, checked
    assert fault["kind"] == "fault" and fault["run_id"] == info["run_id"] != ""
    assert len(fault["grains"]) >= sc.packing.n_grains and fault["next_stage"] == 0
    assert read_csv(tmp_path / "o" / "ncl.csv") == []       # no stage was completed


def to_toml(d) -> str:
    lines = []
    for k, v in d.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {json.dumps(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {json.dumps(vv) if not isinstance(vv, float) else repr(vv)}"
                      for kk, vv in v.items()]
    return "\n".join(lines).replace("True", "true").replace("False", "false") + "\n"


def test_stage_at_max_cycles_still_breaking_is_flagged(tmp_path, no_figures):
    """The fake model splits every grain whose nominal stress exceeds ε: at 10 MPa with one
    cycle, grains are still breaking when the cycle limit ends the stage."""
    sc = tiny(breakage={"max_cycles": 1}, material={"weibull_m": 0.0})
    res, sm, _, _ = run_scenario(sc, tmp_path, model_factory=fake_factory, progress=False)
    rows = read_csv(tmp_path / "ncl.csv")
    info = json.loads((tmp_path / "run.json").read_text())
    for s, row in zip(res.stages, rows):
        assert row["balanced"] == str(s.n_events == 0)      # one cycle: balanced iff none broke
    assert info["unbalanced_stages"] == [s.stage for s in res.stages if s.n_events > 0] != []
    assert info["balanced"] == [r["balanced"] == "True" for r in rows]


def test_records_on_disk_at_each_stage_end(tmp_path, no_figures):
    """After each stage the CSVs on disk hold exactly the stages so far and run.json says running."""
    seen = []
    from granbreak.dem.outputs.recorder import Recorder
    real = Recorder.stage

    def spy(self, oed, state):
        real(self, oed, state)
        info = json.loads((self.out / "run.json").read_text())
        seen.append((info["status"], len(read_csv(self.out / "ncl.csv")), info["n_stages_done"],
                     len(read_csv(self.out / "events.csv")), len(oed.result.events)))
    Recorder.stage = spy
    try:
        run_scenario(tiny(), tmp_path, model_factory=fake_factory, progress=False)
    finally:
        Recorder.stage = real
    assert [s[:3] for s in seen] == [("running", k, k) for k in (1, 2, 3)]
    assert all(s[3] == s[4] for s in seen)
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "complete"


DRIVER = """
import sys
sys.path.insert(0, {tests!r})
from granbreak import cli
from granbreak.dem import run as run_mod
import test_run
run_mod.Oedometer = lambda sc, model_factory=None, **kw: test_run.Oedometer(
    sc, model_factory={factory}, **kw)
if __name__ == "__main__":                   # spawned check workers import this file too
    sys.exit(cli.main(sys.argv[1:]))
"""


def cli_process(tmp_path, sc, out, factory="test_run.fake_factory"):
    path = tmp_path / "s.toml"
    path.write_text(to_toml(sc.as_toml_dict()))
    script = tmp_path / "driver.py"
    script.write_text(DRIVER.format(tests=str(TESTS), factory=factory))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, str(script), "run", str(path), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=_default_sigint)


def _default_sigint():
    """Ctrl-C as a terminal delivers it: a suite started in the background of a script (as a
    CI runner may) passes SIGINT on ignored, and Python keeps an ignored SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(pred, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


def stages_done(out):
    try:
        return json.loads((out / "run.json").read_text())["n_stages_done"]
    except (OSError, ValueError, KeyError):
        return -1


def children(pid):
    """The check workers among a process's children (not multiprocessing's resource tracker,
    which the spawn start method may launch beside them)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            kids = [int(p) for p in fh.read().split()]
    except OSError:
        return []
    return [k for k in kids if "resource_tracker" not in _cmdline(k)]


def _cmdline(pid) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig, after", [(signal.SIGINT, 0), (signal.SIGINT, 1), (signal.SIGTERM, 0)])
def test_sigint_or_sigterm_ends_cleanly_interrupted(tmp_path, sig, after):
    """Ctrl-C or SIGTERM (what timeout, systemd and batch schedulers send) before the first stage
    ends (after = 0: the real model on a 2-worker CheckPool) or after one (the stand-in model):
    one line, exit 130 (SIGINT) or 143 (SIGTERM), run.json "interrupted" and naming the signal,
    the CSVs valid with the completed stages, the pool's workers gone, the run resumable."""
    from granbreak.dem.run import resumable
    out = tmp_path / "o"
    pooled = after == 0
    sc = tiny(loading={"n_stages": 6, "sigma_max": 1e8}, model={"workers": 2 if pooled else 1},
              relax={"max_steps": 4000, "tolerance": 1e-30})   # long stages: time to interrupt
    p = cli_process(tmp_path, sc, out, factory="None" if pooled else "test_run.fake_factory")
    try:
        assert wait_for(lambda: stages_done(out) >= after and (not pooled or len(children(p.pid)) >= 2))
        workers = children(p.pid)
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == (130 if sig == signal.SIGINT else 143), err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("granbreak: interrupted")
    assert len([ln for ln in err.splitlines() if ln.startswith("granbreak:")]) == 1
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted" and sig.name in info["interrupted"]
    assert resumable(out).as_toml_dict() == sc.as_toml_dict()
    rows = read_csv(out / "ncl.csv")
    assert len(rows) == info["n_stages_done"] >= after
    assert [int(r["stage"]) for r in rows] == list(range(len(rows)))
    events = read_csv(out / "events.csv")
    assert len(events) == info["n_parents"]
    assert all(int(e["stage"]) < len(rows) for e in events)    # the stopped stage's are not there
    assert len(workers) >= 2 if pooled else workers == []     # (+ multiprocessing's resource tracker)
    assert wait_for(lambda: not any(alive(w) for w in workers), timeout=10), "a check worker survived"


# --- the 1e9 Pa case: grains left the box, two "identical" runs differed -------------------------
def test_contact_averaging_does_not_depend_on_pymunk_arbiter_order():
    """pymunk lists arbiters in memory-address order, which differs between processes. Entries
    of one pair that tie in impulse and first contact point but differ otherwise (several
    arbiters when a fragment's convex pieces touch one neighbour) must still sum in one order:
    the averaged contact is bitwise the same for any order of the list."""
    from granbreak.dem.engine import ArbiterData, World
    w = World(width=10.0, wall_height=5.0)
    a = w.add_grain(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]]), (3.0, 2.0))
    b = w.add_grain(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]]), (5.0, 2.0))
    ids = np.array([[a.body.id, b.body.id]] * 5, dtype=np.uintp)
    imp = np.array([[0.3, 0.1], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    pa = np.zeros((5, 2, 2))
    pa[:, 0] = [4.0, 0.0]                                  # one first point on A for all
    # second points: the rows' mean points 0.1, 0.2, 0.3 add to 0.6000000000000001 in this order
    # and to 0.6 in the reverse one
    pa[:, 1] = [[4.0, 0.0], [4.0, 0.2], [4.0, 0.4], [4.0, 0.6], [4.0, 0.0]]
    pb = pa.copy()
    rows = ArbiterData(ids=ids, impulse=imp, point_a=pa, point_b=pb, count=np.full(5, 2))
    results = []
    for order in ([0, 1, 2, 3, 4], [0, 4, 3, 2, 1], [3, 1, 4, 0, 2]):
        w.step = lambda n=1, stress=None: None
        w.arbiters = lambda o=order: ArbiterData(rows.ids[o], rows.impulse[o], rows.point_a[o],
                                                 rows.point_b[o], rows.count[o])
        pts, f, wd = w.averaged_contacts(1)[a.gid]
        results.append(pts.tobytes() + f.tobytes() + wd.tobytes())
    assert len(set(results)) == 1


@pytest.mark.slow
def test_escape_case_no_silent_escape_fragments_below_dt_floor_reported(tmp_path, no_figures):
    """The 20-grain, Weibull m = 1 case taken to 1e9 Pa (tests/data/escape_at_1e9.toml; once 154
    grains left the box, counted in the void ratio, rc 0), shortened to its last two stages: a
    grain outside the box now stops the run (status failed, the fault named) and otherwise none
    is outside; the grains finer than the diameter the time step is set for are counted
    (measured on the full case at 1e9 Pa: 715 of 840, the finest 1/21 of it)."""
    sc = scenario.load(TESTS / "data" / "escape_at_1e9.toml").replace(
        loading={"sigma_min": 1e8, "sigma_max": 1e9, "n_stages": 2, "ramp_steps": 100},
        relax={"min_steps": 100, "max_steps": 400}, breakage={"max_cycles": 2},
        output={"snapshots": 0})
    try:
        res, _, _, _ = run_scenario(sc, tmp_path, progress=False)
    except DEMFault as fault:
        info = json.loads((tmp_path / "run.json").read_text())
        assert info["status"] == "failed" and info["fault"]["what"] == fault.what
        return
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == "complete" and res.escaped == 0 == info["escaped"]
    assert info["n_below_dt_floor"][-1] > 0 and res.stages[-1].n_below_dt_floor > 0


# --- failed breakage checks, relaxations that never settle ----------------------------------------
def failing_factory(every: int, error=ValueError):
    """The stand-in model, failing with `error` on every `every`-th check."""
    def factory(material, criterion, **resolution):
        from fake_model import FakeBreakageModel

        class Failing(FakeBreakageModel):
            def check(self, vertices, contacts, eps=None, pose=None):
                self.calls += 1
                if self.calls % every == 0:
                    raise error("Allocation failed (probably too large)." if error is MemoryError else "no")
                self.calls -= 1
                out = super().check(vertices, contacts, eps, pose)
                return out
        return Failing(material, criterion)
    sys.path.insert(0, str(TESTS))
    return factory


def one_granbreak_line(err: str) -> bool:
    """The command's own message is one line, the last (the run's progress lines come before)."""
    lines = err.strip().splitlines()
    return [ln for ln in lines if ln.startswith("granbreak:")] == lines[-1:]


def cli_in_process(monkeypatch, tmp_path, sc, factory):
    """`granbreak run` of scenario sc with the breakage model `factory`: (exit code, stdout, stderr)."""
    from granbreak import cli
    import granbreak.dem.run as run_mod
    from granbreak.dem.outputs import figures
    path = tmp_path / "s.toml"
    path.write_text(to_toml(sc.as_toml_dict()))
    monkeypatch.setattr(figures, "write_figures", lambda *a, **k: None)
    monkeypatch.setattr(run_mod, "Oedometer", lambda s, model_factory=None, **kw: Oedometer(
        s, model_factory=factory, **kw))
    return cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"])


def test_checks_failing_for_want_of_memory_fail_the_run(tmp_path, monkeypatch, capsys):
    """Every check a MemoryError (what [model] elements = 1000000 gave): the run stops after the
    first cycle, "failed", exit 1, one line saying how many checks of how many failed."""
    code = cli_in_process(monkeypatch, tmp_path, tiny(), failing_factory(1, MemoryError))
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err and one_granbreak_line(err), err
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    fail = info["check_failure"]
    assert info["status"] == "failed" and fail["stage"] == 0
    assert fail["check_errors"] == fail["n_checks"] > 0 and "MemoryError" in fail["what"]
    assert f"{fail['check_errors']} of {fail['n_checks']} checks failed" in err and "memory" in err
    assert read_csv(tmp_path / "o" / "ncl.csv") == []


def test_an_interrupt_inside_a_compiled_check_stops_the_run(tmp_path, monkeypatch, capsys):
    """SIGTERM landing while a numba kernel's dispatcher runs Python code surfaces as SystemError
    ("... returned a result with an exception set") with the interrupt as its cause: the run stops
    "interrupted", exit 143, instead of counting a failed check and running on (as a crushing run
    once did for minutes); the same in check_many's own loop."""
    from granbreak.dem.run import Terminated
    from granbreak.items import check_each

    def wrapped_interrupt(*_):
        try:
            raise Terminated("SIGTERM")
        except Terminated as t:
            raise SystemError("CPUDispatcher(<function k>) returned a result with an exception set") from t

    def factory(material, criterion, **resolution):
        from fake_model import FakeBreakageModel

        class Interrupted(FakeBreakageModel):
            def check(self, vertices, contacts, eps=None, pose=None):
                self.calls += 1
                if self.calls == 3:
                    wrapped_interrupt()
                self.calls -= 1
                return super().check(vertices, contacts, eps, pose)
        return Interrupted(material, criterion)
    sys.path.insert(0, str(TESTS))
    code = cli_in_process(monkeypatch, tmp_path, tiny(), factory)
    err = capsys.readouterr().err
    assert code == 143 and one_granbreak_line(err) and "interrupted" in err.splitlines()[-1], err
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    assert info["status"] == "interrupted" and info["check_errors"] == 0
    for on_error in ("raise", "skip"):
        with pytest.raises(Terminated):
            check_each(wrapped_interrupt, [(None, [])], on_error)


def test_checks_failing_past_the_share_fail_the_run(tmp_path, monkeypatch, capsys):
    """One check in three failing (ValueError): past faults.CHECK_ERROR_SHARE_MAX (1 %) at the first
    stage end, so the run is "failed", exit 1; the rule itself at its bound."""
    code = cli_in_process(monkeypatch, tmp_path, tiny(), failing_factory(3))
    err = capsys.readouterr().err
    assert code == 1 and one_granbreak_line(err), err
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    fail = info["check_failure"]
    assert info["status"] == "failed" and info["check_error_share_max"] == faults.CHECK_ERROR_SHARE_MAX == 0.01
    assert fail["check_errors"] == fail["n_checks"] // 3 > 0 and "more than 1 %" in fail["what"]
    assert faults.failed_checks(1, 100) is None and faults.failed_checks(2, 100) is not None
    assert faults.failed_checks(0, 0) is None and faults.failed_checks(1, 1000, "MemoryError: x") is not None


def test_summary_line_says_failed_checks_and_unsettled_relaxations(tmp_path, monkeypatch, capsys):
    """A run whose relaxations all end at max_steps (tolerance 1e-30): run.json counts them per
    stage and the summary says so; the summary line says how many checks failed of how many."""
    sc = tiny(relax={"tolerance": 1e-30, "min_steps": 100, "max_steps": 200})
    assert cli_in_process(monkeypatch, tmp_path, sc, fake_factory) == 0
    out = capsys.readouterr().out
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    assert info["status"] == "complete" and info["unrelaxed_stages"] == [0, 1, 2]
    assert info["unrelaxed"] == info["relaxations"] and min(info["relaxations"]) >= 1
    assert f"0 of {info['n_checks']} checks failed" in out and info["n_checks"] > 0
    assert (f"NOT RELAXED: {sum(info['unrelaxed'])} of {sum(info['relaxations'])} relaxations of "
            f"stage(s) [0, 1, 2] ended at [relax] max_steps = 200") in out
