"""Smoke test of benchmarks/run.py: sections 1–3 and 5 at tiny sizes print their tables with finite numbers.

No timing assertions: the numbers depend on the machine and its load.
"""
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "run.py"
HEADERS = {
    "## 1. BEM solver": "| elements | cold 500 pts | cold 1000 pts | operator | traction map 1000 | warm eval 1000 |",
    "## 2. Hook cost per check": "| grain | elements | grid | cold | cached | cold / cached | cached / averaged |",
    "## 3. Scaling": "| N grains | total [s] | per grain [ms] |",
    "## 5. End to end": "| criterion | wall [s] | breakages | final grains | DEM steps | checks |",
}
NOTES_MARK = "<!-- notes: everything from this line on is hand-written and kept when run.py rewrites the file -->"
NUMBER = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?$")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "performance.md"
    out.write_text("stale table\n" + NOTES_MARK + "\nhand-written notes\n")
    rows = out.with_name("targets.json")
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--tiny", "--sections", "1,2,3,5", "--out", str(out),
                           "--json", str(rows)], capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout, out.read_text(), json.loads(rows.read_text())


def table_rows(text):
    rows = []
    for line in text.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def test_headers_and_machine(report):
    stdout, doc, _ = report
    for text in (stdout, doc):
        assert "## Machine" in text and "nproc:" in text and "numba" in text
        for section, header in HEADERS.items():
            assert section in text
            assert header in text


def test_numbers_are_finite(report):
    stdout, _, _ = report
    rows = table_rows(stdout)
    assert len(rows) > 10
    numbers = [c for r in rows for c in r if NUMBER.match(c)]
    assert len(numbers) > 30
    assert all(math.isfinite(float(c)) for c in numbers)
    for r in rows:
        for c in r:
            assert c.lower() not in ("nan", "inf", "-inf"), r
    m = re.search(r"Fitted exponent of time vs N: \*\*([^*]+)\*\*", stdout)
    assert m and math.isfinite(float(m.group(1)))
    m = re.search(r"landscape cached \(\d+ el\.\) / averaged = \*\*([^*]+)\*\*", stdout)
    assert m and float(m.group(1)) > 0
    m = re.search(r"Wall-time ratio landscape / averaged: \*\*([^*]+)\*\*", stdout)
    assert m and float(m.group(1)) > 0


def test_notes_survive_rewrite(report):
    _, doc, _ = report
    assert "stale table" not in doc
    assert doc.count(NOTES_MARK) == 1 and doc.rstrip().endswith("hand-written notes")


def test_json_target_rows(report):
    """--json: every target row of the printed Targets table, as data."""
    stdout, _, rows = report
    assert {"warm", "cold", "exponent"} <= {w for r in rows for w in ("warm", "cold", "exponent") if w in r["name"]}
    for r in rows:
        assert set(r) == {"name", "measured", "target", "unit", "met"}
        assert math.isfinite(r["measured"]) and isinstance(r["met"], bool)
        assert r["name"] in stdout
