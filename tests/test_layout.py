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


ROOMS = {"analysis": 0, "engine": 1, "protocol": 2, "outputs": 3}     # anything else of dem/: 4


def _room(dotted: str) -> int:
    """The floor of a granbreak.dem module path: analysis 0, engine 1, protocol 2, outputs 3, the rest
    (run, sweep, the package, the deprecated paths) 4."""
    parts = dotted.split(".")
    return ROOMS.get(parts[2], 4) if len(parts) > 2 else 4


def test_the_dem_rooms_import_downwards():
    """run.py and sweep.py → outputs → protocol → engine, and every room → analysis.py, which imports
    nothing of granbreak.dem: no room reaches one above it (the protocol never imports the outputs)."""
    upwards = []
    for path in (PACKAGE / "dem").rglob("*.py"):
        rel = path.relative_to(PACKAGE / "dem").with_suffix("").parts
        here = _room("granbreak.dem." + ".".join(rel))
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module == "granbreak.dem":
                targets = [f"granbreak.dem.{a.name}" for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                targets = [node.module or ""]
            else:
                continue
            upwards += [f"dem/{'/'.join(rel)}.py: {t}" for t in targets
                        if t.startswith("granbreak.dem") and _room(t) > here]
    assert upwards == []
    assert _room("granbreak.dem.outputs.vtk") == 3 and _room("granbreak.dem.run") == 4
