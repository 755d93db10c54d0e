"""Former home of the law tables and :class:`InteractionModel`, kept as an import path.

The rows now live next to their functions (:mod:`dem_jax.laws.registry`), the slots and the
evaluation order in :mod:`dem_jax.laws.interaction`.
"""

from .interaction import Damping, InteractionModel
from .registry import (COHESION_LAWS, JOINT_LAWS, NORMAL_LAWS, ROLLING_LAWS, TANGENTIAL_LAWS,
                       Law)

__all__ = ["COHESION_LAWS", "JOINT_LAWS", "NORMAL_LAWS", "ROLLING_LAWS", "TANGENTIAL_LAWS",
           "Damping", "InteractionModel", "Law"]
