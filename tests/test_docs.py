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
    assert "fragment_bodies" in (site / "custom_loop" / "index.html").read_text()   # the script
    assert '"material.b"' in (site / "sweeps" / "index.html").read_text().replace("&quot;", '"')


def test_custom_loop_example_runs_conserving_mass(capsys):
    """docs/custom_loop.py, the pymunk-free loop of the README: it breaks grains stage after stage and
    the solid mass never changes by more than round-off. Run through its first 6 of 11 pressures
    (4 grains -> about 70; the last 5 pressures repeat the same code on up to 260 grains, 6 of 7 s)."""
    import re
    path = Path(__file__).parent.parent / "docs" / "custom_loop.py"
    source = path.read_text()
    pressures = "np.geomspace(1e6, 1e8, 11)"
    assert source.count(pressures) == 1
    exec(compile(source.replace(pressures, pressures + "[:6]"), str(path), "exec"), {"__name__": "__main__"})
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("step")]
    grains = [int(re.search(r"grains\s+(\d+)", ln).group(1)) for ln in lines]
    changes = [float(re.search(r"mass change\s+(\S+)", ln).group(1)) for ln in lines]
    assert len(lines) >= 5 and grains[-1] > grains[0]
    assert max(abs(c) for c in changes) < 1e-12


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
