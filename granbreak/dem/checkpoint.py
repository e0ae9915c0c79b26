"""Deprecated: moved to `granbreak.dem.protocol.checkpoint` (granbreak/dem/protocol/checkpoint.py)."""
import warnings

from granbreak.dem._moved import forward

__getattr__, __dir__ = forward(__name__, "granbreak.dem.protocol.checkpoint")


def inspect(directory, **sections):
    """Deprecated: `granbreak.dem.Oedometer.from_checkpoint(directory, **sections)`."""
    warnings.warn("granbreak.dem.checkpoint.inspect is deprecated; use "
                  "granbreak.dem.Oedometer.from_checkpoint(directory, **sections).",
                  DeprecationWarning, stacklevel=2)
    from granbreak.dem.protocol.oedometer import Oedometer
    return Oedometer.from_checkpoint(directory, **sections)
