"""Deprecated: moved to `granbreak.dem.protocol.faults` (granbreak/dem/protocol/faults.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.faults")
