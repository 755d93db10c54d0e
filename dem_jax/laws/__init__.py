"""Interaction laws: pure per-pair functions (STYLE 1) and the fixed evaluation order."""

from . import contact, damping, friction, geometry
from .damping import alpha_from_restitution, restitution_from_alpha
from .model import NORMAL_LAWS, ROLLING_LAWS, TANGENTIAL_LAWS, Damping, InteractionModel

__all__ = [
    "contact", "damping", "friction", "geometry", "alpha_from_restitution",
    "restitution_from_alpha", "NORMAL_LAWS", "ROLLING_LAWS", "TANGENTIAL_LAWS", "Damping",
    "InteractionModel",
]
