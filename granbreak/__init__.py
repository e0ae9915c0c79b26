"""granbreak: energy-landscape breakage of crushable grains for 2D DEM."""
from .records import Contact, Material, Verdict
from .bem import sub_particle_stress
from .landscape import psi
from .model import BreakageModel
from .pool import CheckPool
from . import bem, geometry, landscape, criterion, fragments, disc

__version__ = "0.1.0"
__all__ = ["Contact", "Material", "Verdict", "BreakageModel", "CheckPool", "sub_particle_stress", "psi",
           "bem", "geometry", "landscape", "criterion", "fragments", "disc"]
