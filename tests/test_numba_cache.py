"""Every numba kernel of granbreak is cached on disk (cache=True), so only the first process on a
machine compiles them (54 s measured on this 2-core machine, loaded) and every later one loads them
(0.64 s for its first check: benchmarks/first_costs.py). Helpers inlined into their callers
(inline="always") are compiled into those callers' cache entries."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "granbreak"


JIT = ("njit", "jit", "vectorize", "guvectorize", "generated_jit")


def _name(func):
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")


def njit_decorators():
    """(where, keywords) of every numba compilation in granbreak: decorators, and the
    njit(...)(function) calls that compile twins (bem/kernels.py's serial and parallel kernels)."""
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                for dec in node.decorator_list:
                    call = dec if isinstance(dec, ast.Call) else None
                    if _name(call.func if call else dec) in JIT:
                        yield f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name}", \
                            {k.arg: k.value for k in (call.keywords if call else [])}
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Call)
                  and _name(node.func.func) in JIT):
                wrapped = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
                yield f"{path.relative_to(PACKAGE)}:{node.lineno} " + ",".join(sorted(wrapped)), \
                    {k.arg: k.value for k in node.func.keywords}


def test_every_kernel_is_cached_or_inlined():
    found = list(njit_decorators())
    assert len(found) >= 30
    bad = [where for where, kw in found
           if not (isinstance(kw.get("cache"), ast.Constant) and kw["cache"].value is True)
           and not (isinstance(kw.get("inline"), ast.Constant) and kw["inline"].value == "always")]
    assert bad == []


def test_inlined_helpers_are_called_from_kernels_only():
    """An inline="always" helper called from plain Python would compile uncached in every process."""
    inline = {where.split()[1] for where, kw in njit_decorators()
              if isinstance(kw.get("inline"), ast.Constant) and kw["inline"].value == "always"}
    jitted = {name for where, _ in njit_decorators() for name in where.split()[1].split(",")}
    callers = []
    for path in PACKAGE.rglob("*.py"):
        for fn in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(fn, ast.FunctionDef) and fn.name not in jitted:
                for node in ast.walk(fn):
                    if isinstance(node, ast.Call) and getattr(node.func, "id", None) in inline:
                        callers.append(f"{path.name}: {fn.name} calls {node.func.id}")
    assert inline and callers == []
