"""Deprecated: moved to `granbreak.dem.protocol.oedometer` (granbreak/dem/protocol/oedometer.py)."""
from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.oedometer")
