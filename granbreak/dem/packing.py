"""Deprecated: moved to `granbreak.dem.protocol.packing` (granbreak/dem/protocol/packing.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.packing")
