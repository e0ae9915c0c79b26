"""Deprecated: the World moved to `granbreak.dem.engine` (granbreak/dem/engine/world.py)."""
import warnings

_NAMES = ("World", "Grain", "Units", "ArbiterData", "ARBITER_FIELDS", "BODY_FIELDS", "BOX_GROUP")


def __getattr__(name):
    if name in _NAMES:
        warnings.warn(f"granbreak.dem.world.{name} is deprecated: import it from granbreak.dem.engine "
                      f"(granbreak.dem.engine.{name}).", DeprecationWarning, stacklevel=2)
        from granbreak.dem.engine import world
        return getattr(world, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(_NAMES)
