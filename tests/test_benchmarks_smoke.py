"""Smoke test of the benchmarks: every section of benchmarks/run.py at tiny sizes, in-process, prints
its tables with finite numbers; the target rows keep their meaning; one run of the script itself
checks the command line (its main, in this process), --json and --out (notes below the mark survive a rewrite).

No timing assertions: the numbers depend on the machine and its load.
"""
import json
import math
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
SCRIPT = BENCH / "run.py"
HEADERS = {
    "## 1. BEM solver": "| elements | cold 500 pts | cold 1000 pts | operator | traction map 1000 | warm eval 1000 |",
    "## 2. Hook cost per check": "| grain | elements | grid | cold | cached | cold / cached | cached / averaged |",
    "## 3. Scaling": "| N grains | total [s] | per grain [ms] |",
    "## 4. BEM vs FEM": "| BEM elements | error | time [ms] |",
    "## 5. End to end": "| criterion | wall [s] | breakages | final grains | DEM steps | checks |",
}
NUMBER = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?$")


@pytest.fixture(scope="module")
def bench():
    """The benchmark modules, imported as run.py imports them (its folder on the path)."""
    sys.path.insert(0, str(BENCH))
    try:
        import run
        import scaling
        yield run, scaling
    finally:
        sys.path.remove(str(BENCH))


@pytest.fixture(scope="module")
def report(bench):
    """Every section at tiny sizes. The DEM runs of section 5 write no figures: they were 65-75 % of
    its time there, and test_dem's output contract checks the figures of a run."""
    from granbreak.dem.outputs import figures
    run, _ = bench
    cfg = run.config(quick=True, tiny=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "write_figures", lambda *a, **k: None)
        res, parts = run.run_sections(list(run.SECTIONS), cfg, echo=lambda *a, **k: None)
    return "\n\n".join(parts), run.target_rows(res), res


def table_rows(text):
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in text.splitlines() if line.startswith("|") and not line.startswith("|---")]


def test_headers(report):
    text, _, _ = report
    for section, header in HEADERS.items():
        if section.startswith("## 4.") and "scikit-fem is not installed" in text:
            continue
        assert section in text and header in text


def test_numbers_are_finite(report):
    text, _, _ = report
    rows = table_rows(text)
    assert len(rows) > 10
    numbers = [c for r in rows for c in r if NUMBER.match(c)]
    assert len(numbers) > 30
    assert all(math.isfinite(float(c)) for c in numbers)
    for r in rows:
        for c in r:
            assert c.lower() not in ("nan", "inf", "-inf"), r
    m = re.search(r"Fitted exponent of time vs N: \*\*([^*]+)\*\*", text)
    assert m and math.isfinite(float(m.group(1)))
    m = re.search(r"landscape cached \(\d+ el\.\) / averaged = \*\*([^*]+)\*\*", text)
    assert m and float(m.group(1)) > 0
    m = re.search(r"Wall-time ratio landscape / averaged: \*\*([^*]+)\*\*", text)
    assert m and float(m.group(1)) > 0


def test_target_rows_of_a_tiny_run(report):
    """At tiny sizes: the hook rows at 32 elements, the cold disc at 64, the exponent, end to end (the
    556-element rows and the FEM ratio need sizes tiny does not run)."""
    text, rows, res = report
    names = [r["name"] for r in rows]
    assert names == ["warm (cached) DEM-size check, 32 el., grain holds",
                     "warm (cached) DEM-size check, 32 el., grain breaks, fragments cut",
                     "cold hook check, disc 64 el.",
                     "scaling exponent of check_many over grains",
                     "end to end, landscape / averaged-stress wall time"]
    for r in rows:
        assert set(r) == {"name", "measured", "target", "unit", "met"}
        assert math.isfinite(r["measured"]) and r["measured"] > 0 and isinstance(r["met"], bool)
    assert rows[2]["measured"] == pytest.approx(1e3 * res["hook"]["cold_disc64"])
    assert rows[3]["measured"] == res["scaling"]["slope_med"]


def test_target_semantics(bench):
    """≤, ≥ and ≈ (met within 20 % above the goal); rows of the 556-element solve in ms."""
    import harness
    import bem_solver
    assert harness.target("a", 2.0, 2.0, "ms")["met"] and not harness.target("a", 2.01, 2.0, "ms")["met"]
    assert harness.target("b", 20.0, 20.0, "x", "min")["met"] and not harness.target("b", 19.9, 20.0, "x", "min")["met"]
    assert harness.target("c", 1.2, 1.0, "ms", "approx")["met"] and not harness.target("c", 1.21, 1.0, "ms", "approx")["met"]
    assert harness.target("c", 1.0, 1.0, "ms", "approx")["target"] == "≈ 1"
    with pytest.raises(ValueError, match="kind"):
        harness.target("d", 1.0, 1.0, "ms", "about")
    rows = bem_solver.targets({"bem": {556: {"cold500": 0.31, "loaded": 7e-5}}})
    assert [(r["measured"], r["target"], r["met"]) for r in rows] == [
        (pytest.approx(310.0), "≈ 250", False), (pytest.approx(0.07), "≈ 1", True)]
    assert bem_solver.targets({"bem": {100: {}}}) == []


def test_cache_size_from_public_info(bench):
    """The scaling section's cache size is the model's public `cache_info`: two checked grains hold
    at least their displacement-to-stress maps (3M x 2N float32, M samples, N elements) and at most
    the bytes budgeted for them."""
    _, scaling = bench
    import numpy as np
    import granbreak as gb
    from granbreak.landscape import sample_grid
    import problems

    mat = gb.Material(nu=problems.NU, eps=1.0)
    rng = np.random.default_rng(5)
    pool = [problems.dem_grain(rng) for _ in range(2)]
    model = scaling.big_cache_model(mat, 2)
    for v, contacts in pool:
        model.check(v, contacts)
    info = model.cache_info
    assert info.shapes == 2 and info.max_shapes == model.shapes.size
    maps = sum(4 * 3 * len(sample_grid(v, problems.SCENARIO_GRID).points) * 2 * problems.SCENARIO_ELEMENTS
               for v, _ in pool)
    assert maps <= info.held_bytes <= info.budget_bytes
    assert scaling.cache_held(model, pool, mat) == (float(info.held_bytes), "`BreakageModel.cache_info`")


def test_script_json_and_notes(bench, tmp_path, capsys):
    """The script's main on its cheapest section (in this process: a subprocess would pay the
    imports again for the same lines): --json rows, --out report, notes below the mark kept."""
    mark = "<!-- notes: everything from this line on is hand-written and kept when run.py rewrites the file -->"
    out = tmp_path / "performance.md"
    out.write_text("stale table\n" + mark + "\nhand-written notes\n")
    rows_file = tmp_path / "targets.json"
    run, _ = bench
    run.main(["--quick", "--tiny", "--sections", "3", "--out", str(out), "--json", str(rows_file)])
    stdout = capsys.readouterr().out
    doc = out.read_text()
    for text in (stdout, doc):
        assert "## Machine" in text and "nproc:" in text and "numba" in text and "reference workload" in text
        assert "## 3. Scaling" in text and HEADERS["## 3. Scaling"] in text and "## Targets" in text
    assert "stale table" not in doc
    assert doc.count(mark) == 1 and doc.rstrip().endswith("hand-written notes")
    rows = json.loads(rows_file.read_text())
    assert [r["name"] for r in rows] == ["scaling exponent of check_many over grains"]
    assert rows[0]["name"] in stdout and rows[0]["target"] == "≤ 1.1" and rows[0]["unit"] == "-"


def test_unknown_section_is_refused(bench, capsys):
    run, _ = bench
    with pytest.raises(SystemExit) as e:
        run.main(["--sections", "1,9"])
    assert e.value.code == 2 and "unknown sections ['9']; choose from 1,2,3,4,5" in capsys.readouterr().err


# --- every benchmark the README and the docs name, at a tiny size, in this process ----------------
def _module(name):
    sys.path.insert(0, str(BENCH))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(BENCH))


def test_dem_scale_tiny_passes_the_runs_fault_detection(capsys, tmp_path):
    """benchmarks/dem_scale.py (README: the DEM step against bare pymunk, the run-time exponent):
    its built late packing relaxes without a DEMFault (at HEAD 2 grains left the box at step 20 of
    the 20 000-grain packing), and both target rows come out finite."""
    dem_scale = _module("dem_scale")
    rows_file = tmp_path / "rows.json"
    assert dem_scale.main(["--tiny", "--json", str(rows_file)]) == 0
    rows = json.loads(rows_file.read_text())
    assert [r["name"].split(" at ")[0] for r in rows] == ["DEM step overhead", "DEM run time exponent vs final grain count (CPU time)"]
    assert rows[0]["measured"] > 0 and math.isfinite(rows[1]["measured"])   # a slope over 3 tiny runs: any sign
    table = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| 4")]
    assert table and float(table[0].split("|")[2]) >= 1.0          # shapes per grain


def test_dem_scale_late_packing_obeys_the_chip_rule():
    """No piece of the built packing is below 3 % of the grain it was cut from, nor below D_MIN."""
    dem_scale = _module("dem_scale")
    rng = __import__("numpy").random.default_rng(4)
    import shapely
    cell = shapely.box(0, 0, 0.8, 0.8)
    for _ in range(40):
        pieces = dem_scale._ridge_cut(cell, rng)
        if len(pieces) > 1:
            assert min(p.area for p in pieces) >= max(dem_scale.MIN_FRAGMENT * cell.area,
                                                       math.pi / 4 * dem_scale.D_MIN ** 2)


def test_resolution_tiny_rows(capsys):
    """benchmarks/resolution.py (README: the load factor at the DEM resolution against converged)."""
    resolution = _module("resolution")
    rows = resolution.main(["--scale", "0.03", "--reference", "48/16", "--resolutions", "32/12",
                            "--harvest-step", "60"])
    assert [r["unit"] for r in rows] == ["relative", "ms", "ms", "ms", "ms", "relative", "grains", "relative", "grains"]
    assert all(math.isfinite(r["measured"]) and r["measured"] >= 0 for r in rows)
    out = capsys.readouterr().out
    assert "| 176, near breakage 384, unconverged 768 (default) | 32, 48, 64 |" in out and "| 32 | 12 |" in out
    assert re.search(r"the default checked \d+ of the \d+ sets a third time, at 768/64", out)
    assert re.search(r"fall on the \d+ harvested grains with a neck narrower than 0.02 d_eq.*without them, near "
                     r"breakage \(\d+\): max [\d.]+ %, \d+ over 2 %, \d+ flips\)", out)


def test_the_harvested_grains_with_a_neck_are_three_grains_in_their_two_forms():
    """Of the 659 harvested sets, three grains (each with the adapter's and the arbiters' contacts)
    have a neck the cut would now go through: the slit that ends 2.6e-3 d_eq from the opposite edge,
    and necks of 5.9e-3 and 9.0e-3 d_eq."""
    resolution = _module("resolution")
    sets = resolution.harvested()
    assert len(sets) == 659
    assert [i for i, s in enumerate(sets) if resolution.necked(s["vertices"])] == [554, 555, 580, 581, 657, 658]


def test_resolution_attribution_splits_the_grains_off_by_what_they_need():
    """The split of harvested grains off at the default by the resolution that brings them within
    2 %: its counts add up to the grains, and against the default itself every grain needs
    neither more elements nor a finer grid alone (both bring it back: 'with either')."""
    resolution = _module("resolution")
    sets = resolution.harvested(step=120)
    ref = resolution.harvested_factors(sets, (176, 32))
    line = resolution.attribution(sets, ref, (176, 32))
    counts = [int(x) for x in re.findall(r"(\d+) (?:within|with|need)", line)]
    assert len(counts) == 4 and sum(counts) == len(sets) and counts[2] == len(sets), line


def test_resolution_diagnosis_splits_the_grains_off_by_the_part_that_errs():
    """The split of harvested grains off at the default by what errs — ψ at the reference's
    connection point, its weight, or another join: against the default itself every grain's join is
    the reference's, and its counts add up to the grains."""
    resolution = _module("resolution")
    sets = [s for s in resolution.harvested(step=60)
            if math.isfinite(resolution.harvested_factors([s], resolution.DEFAULT)[0])][:4]
    verdicts = resolution.harvested_verdicts(sets, resolution.DEFAULT)
    line = resolution.diagnosis(sets, verdicts, verdicts)
    joined, psi, weight, other = (int(x) for x in re.search(
        r"sets the load factor on (\d+) \((\d+) with ψ.*?(\d+) its weight\), another join on (\d+)", line).groups())
    assert len(sets) == 4 and joined == psi + weight == len(sets) and other == 0, line


def test_hook_frames_prints_its_table(capsys):
    """benchmarks/hook_frames.py (docs/integration.md: cost of a check by check number and frame)."""
    _module("hook_frames").main()
    out = capsys.readouterr().out
    assert re.search(r"world-frame vertices, new pose each check: [0-9.]+ ms", out)
    assert out.count("| holds |") == 1 and out.count("| breaks |") == 1


def test_first_costs_tiny(capsys, tmp_path):
    """benchmarks/first_costs.py (docs/integration.md: the first check in a process, the first round,
    when a pool pays): every number finite, the first round dearer than later ones."""
    first_costs = _module("first_costs")
    out = tmp_path / "costs.json"
    assert first_costs.main(["--tiny", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["first_check"]["cached"]["first"] > res["first_check"]["cached"]["second"] > 0
    assert res["first_round"]["first"] > res["first_round"]["later"] > 0
    assert [r["n"] for r in res["pool"]["rows"]] == [1, 3]
    assert all(r["one"] > 0 and r["pool"] > 0 for r in res["pool"]["rows"])


def test_contact_balance_one_stage(capsys):
    """benchmarks/contact_balance.py (docs/dem.md, docs/integration.md: the residual shares of the
    two contact reads): the balanced read's share is 0 % on the relaxed packing."""
    assert _module("contact_balance").main(["--stages", "1"]) == 0
    row = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| 0 |")][0]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert float(cells[3].rstrip("%")) > 10 and cells[5] == "0.0%"
