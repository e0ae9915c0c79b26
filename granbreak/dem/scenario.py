"""Deprecated: moved to `granbreak.dem.protocol.scenario` (granbreak/dem/protocol/scenario.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.scenario")
