"""Deprecated: the DEM contact helpers moved to `granbreak.dem.engine` (granbreak/dem/engine/contacts.py)."""
import warnings

_NAMES = ("project_to_boundary", "sanitize")


def __getattr__(name):
    if name in _NAMES:
        warnings.warn(f"granbreak.dem.contacts.{name} is deprecated: import it from granbreak.dem.engine "
                      f"(granbreak.dem.engine.{name}).", DeprecationWarning, stacklevel=2)
        from granbreak.dem.engine import contacts
        return getattr(contacts, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(_NAMES)
