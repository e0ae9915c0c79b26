"""granbreak: energy-landscape breakage of crushable grains for 2D DEM."""
from .records import (BreakageHook, Contact, FewContactsWarning, GranbreakWarning, Material, ResidualWarning, ShapeCacheWarning,
                      Verdict)
from .bem import solve, sub_particle_stress
from .psi import psi
from .geometry import disc_polygon
from .model import BreakageModel
from .pool import CheckPool
from . import bem, contacts, geometry, landscape, criterion, fragments, disc, model, replacement

__version__ = "0.1.0"
__all__ = ["Contact", "Material", "Verdict", "BreakageHook", "BreakageModel", "CheckPool", "sub_particle_stress", "solve", "psi",
           "disc_polygon", "GranbreakWarning", "ResidualWarning", "FewContactsWarning", "ShapeCacheWarning",
           "bem", "contacts", "geometry", "landscape", "criterion", "fragments", "disc", "model", "replacement"]
