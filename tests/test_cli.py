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

    def fake(sc, out, progress=None, resume=False):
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
