"""Deprecated: moved to `granbreak.dem.protocol.results` (granbreak/dem/protocol/results.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.results")
