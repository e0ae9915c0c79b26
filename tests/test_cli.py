"""The `granbreak run` command: bad output locations and scenario paths fail at once, in one line
with a non-zero exit (no traceback, no simulation first); --resume's arguments; [output] progress."""
import json
import time

import pytest

from granbreak import cli
from granbreak.dem import scenario


@pytest.fixture
def no_run(monkeypatch):
    """run_scenario replaced: a test that reaches it fails (the error must come first)."""
    import granbreak.dem as dem
    calls = []
    monkeypatch.setattr(dem, "run_scenario", lambda *a, **k: calls.append((a, k)) or pytest.fail("ran"))
    return calls


def one_line_error(capsys, *words):
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)
    return err


def test_out_an_existing_file_fails_before_any_step(tmp_path, capsys, no_run):
    target = tmp_path / "existing_file.txt"
    target.write_text("keep me\n")
    t0 = time.perf_counter()
    assert cli.main(["run", "oedometer_small", "--out", str(target)]) == 2
    assert time.perf_counter() - t0 < 5                    # no packing, no stage
    one_line_error(capsys, "existing_file.txt", "not a directory")
    assert target.read_text() == "keep me\n" and not no_run


def test_out_empty_or_unwritable_is_rejected(tmp_path, capsys, no_run):
    assert cli.main(["run", "oedometer_small", "--out", ""]) == 2
    one_line_error(capsys, "''")
    blocker = tmp_path / "file"
    blocker.write_text("")
    # a directory below a file cannot be made (what an unwritable location looks like to root too)
    assert cli.main(["run", "oedometer_small", "--out", str(blocker / "sub")]) == 2
    one_line_error(capsys, "cannot be written")
    assert not no_run


def test_missing_scenario_path_is_an_error_not_the_packaged_scenario(capsys, no_run):
    assert cli.main(["run", "/no/such/dir/oedometer_small.toml"]) == 2
    one_line_error(capsys, "/no/such/dir/oedometer_small.toml", "does not exist")
    assert cli.main(["run", "oedometer_small.toml"]) == 2     # a path (suffix), not in the cwd
    one_line_error(capsys, "does not exist", "'oedometer_small'")
    assert scenario.load("oedometer_small").source == "<packaged oedometer_small.toml>"
    with pytest.raises(ValueError, match="directory"):
        scenario.load(scenario.__file__.rsplit("/", 1)[0])
    assert not no_run


def test_resume_takes_nothing_else_and_needs_a_run(tmp_path, capsys, no_run):
    assert cli.main(["run", "oedometer_small", "--resume", str(tmp_path)]) == 2
    one_line_error(capsys, "--resume")
    assert cli.main(["run", "--resume", str(tmp_path)]) == 2
    one_line_error(capsys, "nothing to resume")
    assert not no_run


def test_unfinished_run_is_not_overwritten(tmp_path, capsys, no_run):
    (tmp_path / "run.json").write_text(json.dumps({"status": "interrupted"}))
    (tmp_path / "checkpoint.pkl").write_bytes(b"")
    assert cli.main(["run", "oedometer_small", "--out", str(tmp_path)]) == 2
    one_line_error(capsys, "unfinished run", "--resume")
    assert not no_run


def test_progress_from_the_scenario_unless_quiet(tmp_path, monkeypatch):
    """The CLI leaves progress to [output] progress (None) and --quiet turns it off."""
    import granbreak.dem as dem
    seen = []

    def fake(sc, out, progress=None, resume=False, overwrite=False):
        seen.append(progress)
        raise KeyboardInterrupt                             # stop here: only the argument matters
    monkeypatch.setattr(dem, "run_scenario", fake)
    assert cli.main(["run", "oedometer_small", "--out", str(tmp_path / "a")]) == 130
    assert cli.main(["run", "oedometer_small", "--out", str(tmp_path / "b"), "--quiet"]) == 130
    assert seen == [None, False]


def test_cli_parses_run_and_registers_disc(capsys, tmp_path):
    from granbreak import cli
    p = cli.parser()
    ns = p.parse_args(["run"])
    assert ns.scenario is None and ns.out is None          # embedded default, out/<name>
    ns = p.parse_args(["run", "oedometer_small", "--out", str(tmp_path)])
    assert ns.scenario == "oedometer_small" and ns.out == str(tmp_path)
    assert "disc" in p._subparsers._group_actions[0].choices
    import sys, types
    seen = {}
    fake = types.ModuleType("granbreak.lab.figures")
    fake.main = lambda args: seen.setdefault("args", args) and 0
    saved = sys.modules.get("granbreak.lab.figures")
    sys.modules["granbreak.lab.figures"] = fake
    try:
        cli.main(["disc", "--force", "3"])                  # options after disc pass through
    finally:
        if saved is None:
            del sys.modules["granbreak.lab.figures"]
        else:
            sys.modules["granbreak.lab.figures"] = saved
    assert seen["args"] == ["--force", "3"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[packing]\nn_grains = -4\n")
    assert cli.main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "n_grains" in err


# --- one run per directory ------------------------------------------------------------------------
def test_second_run_into_a_locked_directory_is_refused_at_once(tmp_path, capsys, no_run):
    """A run holds DIR/.granbreak.lock for its life: a second run into DIR, by the command or
    run_scenario, is refused before anything else, naming the directory and the holder's pid."""
    import os
    from granbreak.dem import run as run_mod
    from granbreak.dem.outputs import rundir
    out = tmp_path / "o"
    out.mkdir()
    fd = rundir.lock(out)                                  # as a run in progress holds it
    try:
        assert cli.main(["run", "oedometer_small", "--out", str(out)]) == 2
        one_line_error(capsys, str(out), "in use by another granbreak run", f"pid {os.getpid()}")
        assert cli.main(["run", "oedometer_small", "--out", str(out), "--overwrite"]) == 2
        one_line_error(capsys, "in use")
        with pytest.raises(ValueError, match="in use by another granbreak run"):
            run_mod.run_scenario(scenario.load("oedometer_small"), out)
    finally:
        rundir.unlock(fd)
    assert not no_run and sorted(p.name for p in out.iterdir()) == [".granbreak.lock"]


def test_lock_of_a_killed_run_is_free_again(tmp_path):
    """The lock goes with the process: a run killed with SIGKILL leaves the directory free."""
    import signal
    import subprocess
    import sys
    from granbreak.dem.outputs import rundir
    code = ("import sys, time; from pathlib import Path; from granbreak.dem.outputs import rundir; "
            "rundir.lock(Path(sys.argv[1])); print('locked', flush=True); time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        with pytest.raises(ValueError, match=rf"in use by another granbreak run \(pid {p.pid}\)"):
            rundir.lock(tmp_path)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
    rundir.unlock(rundir.lock(tmp_path))


def finished_run_dir(path):
    """A directory as a finished run with VTK, a control and a fault left it, plus files of the
    user's own; returns the user's files."""
    files = ["ncl.csv", "psd.csv", "events.csv", "ncl.png", "psd.png", "packing_stage00.png",
             "packing_stage04.png", "cases.json", "checkpoint.npz", "fault.npz", "fault.png",
             "grains.pvd", "contacts.pvd", "compression.mp4", ".ncl.csv-abc123.tmp",
             "vtk/grains_0000.vtu", "vtk/contacts_0000.vtu", "control/ncl.csv", "control/run.json",
             "control/checkpoint.npz", "control/ncl.png"]
    mine = ["notes.txt", "vtk/my_view.pvsm", "control/remarks.md", "ncl.csv.bak"]
    for name in files + mine:
        (path / name).parent.mkdir(parents=True, exist_ok=True)
        (path / name).write_text("x")
    (path / "run.json").write_text(json.dumps({"status": "complete", "run_id": "old"}))
    return mine


def test_finished_run_is_refused_unless_overwrite_which_removes_only_its_files(tmp_path, capsys,
                                                                               monkeypatch):
    """Rerunning into a finished run's directory is refused (one line, --overwrite named);
    with --overwrite the old run's files are removed before the new run starts (here it stops
    at once, at its model), the user's own files stay, folders left empty go."""
    from granbreak.dem import run as run_mod
    out = tmp_path / "o"
    mine = finished_run_dir(out)
    assert cli.main(["run", "oedometer_small", "--out", str(out)]) == 2
    one_line_error(capsys, str(out), "holds another run", "'complete'", "--overwrite")
    monkeypatch.setattr(run_mod, "Oedometer", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    assert cli.main(["run", "oedometer_small", "--out", str(out), "--overwrite"]) == 130
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    # the new run's own start: headers and run.json
    assert left == sorted([".granbreak.lock", "events.csv", "ncl.csv", "psd.csv", "run.json", *mine])
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted" and info["run_id"] not in ("", "old")
    assert (out / "ncl.csv").read_text().startswith("stage,") and (out / "notes.txt").read_text() == "x"
    # an empty directory, or one of the user's files only, takes a run without --overwrite
    empty = tmp_path / "e"
    empty.mkdir()
    (empty / "notes.txt").write_text("x")
    from granbreak.dem.outputs.rundir import check_out
    assert check_out(empty) == empty


def test_fresh_run_never_reads_a_checkpoint_it_did_not_write(tmp_path, monkeypatch):
    """A new run stopped before its first stage ends writes its own (empty) tables, not those
    of a checkpoint found in the directory (with --overwrite it is removed first; and a
    checkpoint of another run id is not resumed)."""
    from granbreak.dem import run as run_mod
    from granbreak.dem.protocol import checkpoint
    out = tmp_path / "o"
    out.mkdir()
    (out / "checkpoint.npz").write_bytes(b"foreign")
    (out / "run.json").write_text(json.dumps({"status": "complete", "run_id": "old"}))
    monkeypatch.setattr(run_mod, "Oedometer", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        run_mod.run_scenario(scenario.load("oedometer_small"), out, overwrite=True)
    assert not (out / "checkpoint.npz").exists() and (out / "ncl.csv").read_text().count("\n") == 1
    # a checkpoint that is sound but of another run: --resume refuses it
    from test_checkpoint import built_state
    _, state = built_state()
    checkpoint.write(out, state, run_id="someone-else")
    with pytest.raises(ValueError, match="written by run 'someone-else'.*different runs"):
        run_mod.resumable(out)


def test_resume_of_a_missing_directory_does_not_create_it(tmp_path, capsys, no_run):
    missing = tmp_path / "nothing" / "here"
    assert cli.main(["run", "--resume", str(missing)]) == 2
    one_line_error(capsys, str(missing), "no such directory", "nothing to resume")
    assert not missing.exists() and not missing.parent.exists()


def test_corrupt_run_json_is_reported_as_corrupt(tmp_path, capsys, no_run):
    (tmp_path / "run.json").write_text('{"status": "runn')
    assert cli.main(["run", "--resume", str(tmp_path)]) == 2
    one_line_error(capsys, "run.json", "not valid JSON", "corrupt")
    assert cli.main(["run", "oedometer_small", "--out", str(tmp_path)]) == 2
    one_line_error(capsys, "holds another run")
    assert not no_run


def test_latin1_scenario_error_names_the_file(tmp_path, capsys, no_run):
    path = tmp_path / "sable_fin.toml"
    path.write_bytes('description = "sable fin, grains anguleux à 2 mm"\n'.encode("latin-1"))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    one_line_error(capsys, str(path), "not UTF-8", "0xe0")
    assert not no_run


def test_traceback_is_pointed_to_only_where_it_was_written(tmp_path, capsys, monkeypatch):
    """An error inside a run: run.json holds the traceback and the line says where; an error
    before any run.json: the line does not point to one."""
    import granbreak.dem as dem
    from granbreak.dem import run as run_mod

    def broken(*a, **k):
        raise RuntimeError("model broke")
    monkeypatch.setattr(run_mod, "Oedometer", broken)
    out = tmp_path / "o"
    assert cli.main(["run", "oedometer_small", "--out", str(out)]) == 1
    err = one_line_error(capsys, "RuntimeError: model broke", f"traceback in {out / 'run.json'}")
    assert "RuntimeError: model broke" in json.loads((out / "run.json").read_text())["traceback"]
    monkeypatch.setattr(dem, "run_scenario", broken)
    assert cli.main(["run", "oedometer_small", "--out", str(tmp_path / "p")]) == 1
    err = one_line_error(capsys, "RuntimeError: model broke")
    assert "traceback" not in err
