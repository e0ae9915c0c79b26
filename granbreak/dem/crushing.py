"""Deprecated: moved to `granbreak.dem.protocol.crushing` (granbreak/dem/protocol/crushing.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.crushing")
