"""granbreak: energy-landscape breakage of crushable grains for 2D DEM."""
from .records import Contact, Material, Verdict
from .bem import sub_particle_stress
from . import bem, geometry

__version__ = "0.1.0"
__all__ = ["Contact", "Material", "Verdict", "sub_particle_stress", "bem", "geometry"]
from .landscape import psi
