"""The layering the architecture promises: the core never imports pymunk nor the DEM layer."""
import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "granbreak"


def test_core_imports_without_pymunk():
    code = ("import sys, granbreak, granbreak.pool, granbreak.replacement, granbreak.contacts, granbreak.testing; "
            "print(sorted(m for m in sys.modules if m == 'pymunk' or m.startswith(('pymunk.', 'granbreak.dem'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_core_modules_do_not_import_the_dem_layer():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).parts
        if rel[0] in ("dem", "cli.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{'/'.join(rel)}: {n}" for n in names if n.startswith(("pymunk", "granbreak.dem"))]
    assert offenders == []


def test_only_the_engine_imports_pymunk():
    """Inside granbreak.dem, pymunk is imported by granbreak/dem/engine/ alone: the protocol and the
    outputs go through the engine's public names."""
    offenders = []
    for path in (PACKAGE / "dem").rglob("*.py"):
        rel = path.relative_to(PACKAGE / "dem").parts
        if rel[0] == "engine":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"dem/{'/'.join(rel)}: {n}" for n in names if n.startswith("pymunk")]
    assert offenders == []
