"""granbreak: energy-landscape breakage of crushable grains for 2D DEM."""
from granbreak.records import (BreakageHook, Contact, ContactDepthWarning, FewContactsWarning, PullingContactWarning,
                               StressScaleWarning, ThicknessWarning, GranbreakWarning, Landscape, Material,
                               ResidualWarning, ShapeCacheWarning, Verdict)
from granbreak.bem import solve, sub_particle_stress
from granbreak.psi import psi
from granbreak.geometry import disc_polygon
from granbreak.model import BreakageModel
from granbreak.pool import CheckPool
from granbreak import bem, contacts, geometry, landscape, criterion, fragments, lab, model, replacement

__version__ = "0.1.0"


def __getattr__(name):
    if name == "disc":                       # gb.disc became gb.lab.disc with the lab/ folder
        import warnings
        warnings.warn("granbreak.disc is deprecated: use granbreak.lab.disc (the Brazilian disc "
                      "configurations and critical forces).", DeprecationWarning, stacklevel=2)
        return lab.disc
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["Contact", "Material", "Verdict", "Landscape", "BreakageHook", "BreakageModel", "CheckPool", "sub_particle_stress", "solve", "psi",
           "disc_polygon", "GranbreakWarning", "ResidualWarning", "ContactDepthWarning", "PullingContactWarning", "ThicknessWarning", "StressScaleWarning", "FewContactsWarning", "ShapeCacheWarning",
           "bem", "contacts", "geometry", "landscape", "criterion", "fragments", "lab", "model", "replacement"]
