"""Deprecated: moved to `granbreak.dem.outputs.vtk` (granbreak/dem/outputs/vtk.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.outputs.vtk")
