"""MicroHand: planar in-hand micro-manipulation with adhesive contacts.

The hand and adhesion contact model (:class:`PlanarObject`, :class:`HandParams`,
:class:`HandModel`) and the Gymnasium environment ``MicroHand-v0``.
"""

from .geometry import BUILTIN_OBJECTS, ContourSamples, PlanarObject
from .hand import N_FINGERS, Grasp, HandModel
from .params import HandParams
from .tables import StabilityTables, cache_dir, load_tables

__all__ = [
    "BUILTIN_OBJECTS",
    "N_FINGERS",
    "ContourSamples",
    "Grasp",
    "HandModel",
    "HandParams",
    "PlanarObject",
    "StabilityTables",
    "cache_dir",
    "load_tables",
]

__version__ = "0.1.0"
from .envs import registration as _registration  # noqa: F401
