"""Deprecated: moved to `granbreak.dem.outputs.animate` (granbreak/dem/outputs/animate.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.outputs.animate")
