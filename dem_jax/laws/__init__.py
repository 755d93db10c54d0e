"""Interaction laws: pure per-pair functions (STYLE 1) and the fixed evaluation order."""

from . import cohesion, contact, damping, friction, geometry, joint
from .cohesion import capillary_force, capillary_rupture_distance
from .damping import alpha_from_restitution, restitution_from_alpha
from .model import JOINT_LAWS
from .model import (COHESION_LAWS, NORMAL_LAWS, ROLLING_LAWS, TANGENTIAL_LAWS, Damping,
                    InteractionModel)

__all__ = [
    "cohesion", "contact", "damping", "friction", "geometry", "capillary_force",
    "capillary_rupture_distance", "COHESION_LAWS", "alpha_from_restitution",
    "restitution_from_alpha", "NORMAL_LAWS", "ROLLING_LAWS", "TANGENTIAL_LAWS", "Damping",
    "InteractionModel", "joint", "JOINT_LAWS",
]
