"""The static description of a run: :class:`Model` (hashable; it changes the trace).

A Model bundles the domain (:class:`~dem_jax.space.Space`), the interaction laws
(:class:`~dem_jax.laws.interaction.InteractionModel`), the number of plane walls, whether grain
orientations are integrated, and the neighbour-list settings (thesis §2.3.7.1).
Traced data (parameters, state) live in :class:`~dem_jax.params.Params` and
:class:`~dem_jax.state.SimState`; ``jit(step, static_argnames="model")`` compiles once per
Model.
"""

from __future__ import annotations

import dataclasses

from .laws.interaction import InteractionModel
from .liquid import Liquid
from .space import Space


@dataclasses.dataclass(frozen=True)
class Model:
    """Static configuration.

    Attributes:
      space: the domain.
      laws: grain–grain and grain–wall laws (walls use the same laws with their own
        parameters; no cohesion with walls, §2.3.5.1).
      n_walls: number of plane walls.
      orientation: integrate quaternions (needed by orientation-dependent laws/outputs).
      cutoff: largest interaction distance between centres [m] (2 R_max for contact laws).
      skin: alert margin D_alerte [m]; the list holds pairs closer than cutoff + skin and is
        rebuilt when a grain moved more than skin/2 since the last build.
      n_regen: also rebuild every n_regen steps (None: displacement criterion only).
      capacity_multiplier: spare capacity of the pair list at allocation.
      liquid: the liquid distribution model (:class:`~dem_jax.liquid.Liquid`), required by
        and only allowed with the ``capillary_liquid`` cohesion law.
    """

    space: Space
    laws: InteractionModel = InteractionModel()
    n_walls: int = 0
    orientation: bool = False
    cutoff: float = 0.0
    skin: float = 0.0
    n_regen: int | None = None
    capacity_multiplier: float = 1.5
    liquid: Liquid | None = None

    def __post_init__(self):
        if not isinstance(self.space, Space):
            raise ValueError(f"space must be a dem_jax.Space, got {type(self.space).__name__}")
        if not isinstance(self.laws, InteractionModel):
            raise ValueError(f"laws must be an InteractionModel, got {type(self.laws).__name__}")
        if self.cutoff <= 0:
            raise ValueError(f"cutoff must be > 0 (m), got {self.cutoff}")
        if self.skin < 0:
            raise ValueError(f"skin must be >= 0 (m), got {self.skin}")
        if self.n_regen is not None and int(self.n_regen) < 1:
            raise ValueError(f"n_regen must be >= 1 or None, got {self.n_regen}")
        if self.capacity_multiplier < 1:
            raise ValueError(f"capacity_multiplier must be >= 1, got {self.capacity_multiplier}")
        if self.liquid is not None and not isinstance(self.liquid, Liquid):
            raise ValueError(f"liquid must be a dem_jax.Liquid or None, got {self.liquid!r}")
        if self.laws.needs_liquid != (self.liquid is not None):
            raise ValueError("the 'capillary_liquid' cohesion law and a liquid model go together: "
                             f"got cohesion={self.laws.cohesion!r}, liquid={self.liquid!r}")
        if self.n_walls < 0:
            raise ValueError(f"n_walls must be >= 0, got {self.n_walls}")
        if self.laws.needs_orientation and not self.orientation:
            raise ValueError(f"the solid-joint law joint={self.laws.joint!r} follows the grains' "
                             "orientations (L points, relative rotation): it needs "
                             "orientation=True")

    @property
    def dim(self) -> int:
        return self.space.dim
