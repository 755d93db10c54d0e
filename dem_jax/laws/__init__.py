"""Interaction laws: pure per-pair functions (STYLE 1), each with its registry row in the
file of its physics (laws/registry.py), and the fixed evaluation order (laws/interaction.py)."""

from . import cohesion, contact, damping, friction, geometry, joint, registry
from .cohesion import capillary_force, capillary_rupture_distance
from .damping import alpha_from_restitution, restitution_from_alpha
from .interaction import Damping, InteractionModel
from .registry import (COHESION_LAWS, JOINT_LAWS, NORMAL_LAWS, ROLLING_LAWS, SLOTS,
                       TANGENTIAL_LAWS, Law, register)

__all__ = [
    "cohesion", "contact", "damping", "friction", "geometry", "capillary_force",
    "capillary_rupture_distance", "COHESION_LAWS", "alpha_from_restitution",
    "restitution_from_alpha", "NORMAL_LAWS", "ROLLING_LAWS", "TANGENTIAL_LAWS", "Damping",
    "InteractionModel", "joint", "JOINT_LAWS", "Law", "register", "registry", "SLOTS",
]
