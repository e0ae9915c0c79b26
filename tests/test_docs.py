"""The documentation site builds with `mkdocs build --strict`: no broken links or anchors, every
page in the nav, the API reference generated from the docstrings."""
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
needs = [m for m in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")
         if importlib.util.find_spec(m.split(".")[0]) is None]


@pytest.mark.skipif(bool(needs), reason=f"the docs extra is not installed (missing {needs}); "
                    "pip install '.[test]' brings it")
def test_mkdocs_build_strict(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f",
                           str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    site = tmp_path / "site"
    api = (site / "api" / "granbreak" / "index.html").read_text()
    for name in ("sub_particle_stress", "BreakageModel", "Material", "psi"):
        assert f"granbreak.{name}" in api or name in api
    outputs = (site / "api" / "outputs" / "index.html").read_text()
    assert "VtkWriter" in outputs and "run_sweep" in outputs
    assert "body_contacts" in (site / "custom_loop" / "index.html").read_text()     # the script
    assert "pair_loads" in (site / "api" / "engine" / "index.html").read_text()
    assert '"material.b"' in (site / "sweeps" / "index.html").read_text().replace("&quot;", '"')


def custom_loop_lines(capsys, size="dict(grains=16, stages=3, relax_steps=2000)"):
    """docs/custom_loop.py at a tiny size (16 grains, 3 stages: 4 s), its stage lines parsed."""
    import re
    path = ROOT / "docs" / "custom_loop.py"
    source = path.read_text()
    default = "SIZE = dict(grains=40, stages=5, relax_steps=3000)"
    assert source.count(default) == 1
    exec(compile(source.replace(default, f"SIZE = {size}"), str(path), "exec"), {"__name__": "__main__"})
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("stage")]
    number = r"([-+0-9.e]+)"
    fields = {"broken": rf"broken\s+{number}", "intact": rf"max {number} before any breakage",
              "over": rf"> 0.05 in {number} of", "checks": rf"of {number} checks",
              "area": rf"area error {number}", "mass": rf"mass error {number}",
              "momentum": rf"momentum change {number}"}
    return [{k: float(re.search(p, ln).group(1)) for k, p in fields.items()} for ln in lines]


def test_custom_loop_example_breaks_grains_conserving_and_balanced(capsys):
    """docs/custom_loop.py, your own pymunk loop: grains break; area, mass and momentum are kept to
    round-off; the relaxed packing's contacts, read by engine.body_contacts, load every grain with a
    residual under bem.RESIDUAL_TOL (0.0079 measured before the first breakage; the mean of each
    arbiter's points put a quarter of the grains above it), and after breakage hardly any check is
    above it (0 of 186 here, 12 of 1293 at the script's full size: creeping fragments, tips where
    the core merges nearly opposite forces of two neighbours)."""
    import warnings
    import granbreak as gb
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = custom_loop_lines(capsys)
    assert len(rows) == 3 and rows[-1]["broken"] >= 1
    assert max(r["area"] for r in rows) < 1e-10 and max(r["mass"] for r in rows) < 1e-14
    assert max(r["momentum"] for r in rows) < 1e-9
    assert rows[-1]["intact"] < 0.02
    assert rows[-1]["over"] <= 0.02 * rows[-1]["checks"]
    assert sum(issubclass(w.category, gb.ResidualWarning) for w in caught) <= rows[-1]["over"]


def test_custom_loop_glue_is_under_sixty_lines():
    """The hook glue of the pymunk loop — collect, check, replace, and its bookkeeping — between its
    two marks."""
    lines = (ROOT / "docs" / "custom_loop.py").read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("# --- the hook glue"))
    end = next(i for i, ln in enumerate(lines) if ln.startswith("# --- end of the hook glue"))
    assert 0 < end - start - 1 <= 60


def test_comminution_fines_table_counts_every_grain_once():
    """docs/comminution_fines.py on the tiny run's checkpoint: its size classes hold every grain
    once and the whole solid area, with shares that are percentages."""
    import re
    from tiny_run import ALL_OUTPUTS, tiny_run
    spec = importlib.util.spec_from_file_location("fines", ROOT / "docs" / "comminution_fines.py")
    fines = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fines)
    text = fines.size_classes(tiny_run(**ALL_OUTPUTS))
    total = int(re.match(r"(\d+) grains at", text).group(1))
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in text.splitlines()
            if ln.startswith("| ") and ln[2].isdigit()]
    assert sum(int(r[1]) for r in rows) == total > 0
    assert abs(sum(float(r[2]) for r in rows) - 100.0) < 0.1 * len(rows)
    assert all(0 <= float(r[3]) <= 100 and 0 <= float(r[4]) <= 100 for r in rows)
    assert all(float(r[7]) >= 1 and 0 <= float(r[8]) <= 100 for r in rows)      # elongation: 1 for a disc


def test_comminution_pieces_of_a_brazilian_disc():
    """docs/comminution_pieces.py on a disc between two diametral forces, just past its load factor:
    one line through the centre (0.5 d_eq from the outline), two halves, and at the connection
    point the Brazilian stress state σ₁/|σ₂| = 1/3 (σ₁ = F/(π R t) in tension)."""
    import numpy as np
    import granbreak as gb
    spec = importlib.util.spec_from_file_location("pieces", ROOT / "docs" / "comminution_pieces.py")
    pieces = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pieces)
    R, f = 0.5e-3, 2.0
    disc = gb.disc_polygon(R, 256)
    contacts = [gb.Contact((0.0, R), (0.0, -f)), gb.Contact((0.0, -R), (0.0, f))]
    mat = gb.Material(**pieces.resolution.HARVEST_MATERIAL)
    level = mat.eps / gb.BreakageModel(mat).check(disc, contacts).load_factor   # ψ at the join
    rows = pieces.pieces_of_harvested([dict(vertices=disc, contacts=contacts, eps=level)])
    assert rows.shape == (1, 7)
    n, lines, count, big, dist, s1, s2 = rows[0]
    assert (n, lines, count) == (2, 1, 2)
    assert big == pytest.approx(0.5, abs=0.01) and dist == pytest.approx(0.5, abs=0.03)
    assert s1 / abs(s2) == pytest.approx(1 / 3, abs=0.03)
    assert s1 == pytest.approx(f / (np.pi * R * mat.thickness), rel=0.05)
