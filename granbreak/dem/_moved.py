"""Module paths of granbreak.dem that moved: the old module hands each of its names on from the new
place, with a DeprecationWarning naming it (for one release; CHANGELOG.md, Deprecated)."""
from __future__ import annotations

import importlib
import warnings


def forward(old: str, new: str):
    """(__getattr__, __dir__) of the deprecated module `old` whose names now live in module `new`:
    each name read from `old` warns, naming `new`, and is the object at `new`."""

    def __getattr__(name: str):
        module = importlib.import_module(new)
        if name.startswith("__") or not hasattr(module, name):
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        warnings.warn(f"{old} is deprecated: import {name} from {new} ({new}.{name}).",
                      DeprecationWarning, stacklevel=2)
        return getattr(module, name)

    def __dir__():
        return sorted(n for n in vars(importlib.import_module(new)) if not n.startswith("__"))

    return __getattr__, __dir__
