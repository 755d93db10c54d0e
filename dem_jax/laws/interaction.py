"""InteractionModel: static law slots and the ONE fixed evaluation order (STYLE 6).

geometry → normal elastic (+ plastic) → damping → cohesion → slip threshold → tangential →
rolling → torques. A slot set to ``None`` is absent from the trace and from the pair state.

Every law is a :class:`~dem_jax.laws.registry.Law` row registered next to its function in
the file of its physics (laws/contact.py, friction.py, cohesion.py, joint.py); this module
only reads the rows. Adding a law = one function + one row.
"""

from __future__ import annotations

import dataclasses
import jax.numpy as jnp

from . import cohesion, contact, damping, friction, joint  # noqa: F401 (their rows)
from .geometry import cross_rf
from .registry import (COHESION_LAWS, JOINT_LAWS, NORMAL_LAWS, ROLLING_LAWS, SLOTS,
                       TANGENTIAL_LAWS)


@dataclasses.dataclass(frozen=True)
class Damping:
    """Viscous normal damping (eq. 2.57); ``allow_attractive`` keeps F_el + F_dis when it
    turns negative at the end of a contact instead of clipping it to zero."""

    allow_attractive: bool = False


def _check(name, value, table):
    if value is not None and value not in table:
        raise ValueError(f"unknown {name} law {value!r}; accepted: {sorted(table)} or None")


@dataclasses.dataclass(frozen=True)
class InteractionModel:
    """Which laws act between grains (and between grains and walls).

    Attributes:
      normal: 'linear' | 'hertz' | 'plastic' | 'jkr_simplified' (complete adhesive normal
        force, eq. 2.6; its adhesive part is F_coh for the slip threshold; none with walls).
      damping: :class:`Damping` or None.
      tangential: None | 'coulomb' | 'spring_slider' | 'norton_hoff'.
      rolling: None | 'rolling'.
      cohesion: None | 'uniform' | 'affine' | 'capillary' | 'dmt' | 'jkr' (pull-off of
        eq. 2.5 while D_n ≤ 0, meant for normal='hertz') (grain–grain only: walls are
        never cohesive, §2.3.5.1).
      joint: None | 'delenne' (solid joints, eqs. 2.12–2.13; grain–grain only, created by
        :func:`dem_jax.joints.create_joints`; needs ``Model(orientation=True)``). An intact
        joint's forces and moments replace those of all the other slots for its pair; a
        broken or never-created one leaves the pair to the ordinary laws.
    """

    normal: str = "linear"
    damping: Damping | None = Damping()
    tangential: str | None = None
    rolling: str | None = None
    cohesion: str | None = None
    joint: str | None = None

    def __post_init__(self):
        if self.normal is None:
            raise ValueError("normal law is required; accepted: " + str(sorted(NORMAL_LAWS)))
        for slot, table in SLOTS.items():
            _check(slot, getattr(self, slot), table)
        coh = self.cohesion and COHESION_LAWS[self.cohesion]
        if NORMAL_LAWS[self.normal].adhesive and coh and coh.pull_off:
            raise ValueError(f"cohesion={self.cohesion!r} adds a pull-off to a contact law; "
                             f"normal={self.normal!r} already contains its adhesion (eq. 2.6)")
        if self.damping is not None and not isinstance(self.damping, Damping):
            raise ValueError(f"damping must be a Damping(...) or None, got {self.damping!r}")

    def slots(self, walls=False) -> dict:
        """{slot: Law row} of the laws set, in evaluation order; ``walls=True``: only
        those acting between grains and walls."""
        out = {}
        for slot, table in SLOTS.items():
            name = getattr(self, slot)
            if name is not None and (table[name].walls or not walls):
                out[slot] = table[name]
        return out

    def laws(self, walls=False) -> list:
        """The :class:`~dem_jax.laws.registry.Law` rows of the laws set."""
        return list(self.slots(walls).values())

    def required_params(self, walls=False) -> tuple:
        names = [n for law in self.laws(walls) for n in law.params]
        if self.damping is not None:
            names.append("alpha_n")
        return tuple(dict.fromkeys(names))

    def state_spec(self, dim, walls=False) -> dict:
        spec = {}
        for law in self.laws(walls):
            if law.state is not None:
                spec.update(law.state(dim))
        return spec

    @property
    def has_torque(self) -> bool:
        return any(law.torque for law in self.laws())

    @property
    def needs_orientation(self) -> bool:
        """Some law follows the grains' orientations (``Model(orientation=True)``)."""
        return any(law.orientation for law in self.laws())

    @property
    def needs_liquid(self) -> bool:
        """Some law's bridge volumes are managed by a liquid model (``Model.liquid``)."""
        return any(law.liquid for law in self.laws())

    @property
    def dt_fraction(self) -> float:
        """Default dt / Δt_c of the normal law (:class:`~dem_jax.Simulation`.create)."""
        return NORMAL_LAWS[self.normal].dt_fraction or 0.05

    def evaluate(self, g, p, s, dt, cohesive=True):
        """Forces and moments of one pair, in the fixed order. Returns (out, s_new).

        ``cohesive=False`` (grain–wall pairs) skips the grain–grain-only laws (``Law.walls``
        False: cohesion, joints) and zeroes the normal law's ``wall_zero`` parameters.
        out: F_n [N] (total normal, > 0 repulsive), F_t [N] (on i), force (on i, global
        frame), and if some law makes moments, torque_i, torque_j [N·m].
        """
        law_n = NORMAL_LAWS[self.normal]
        p_n = p if cohesive else dict(p, **{k: 0 * p[k] for k in law_n.wall_zero})
        if law_n.adhesive:  # eq. 2.6: its adhesive part F_adh ≤ 0 counts as F_coh
            F_el, K_eff, s, F_adh = law_n.fn(g, p_n, s)
        else:
            F_el, K_eff, s = law_n.fn(g, p_n, s)
        F_rep = F_el
        if self.damping is not None:
            q = 0.25 if self.normal == "hertz" else 0.0  # ν ∝ δ^q
            F_rep = F_el + damping.viscous(g, p, K_eff, dt, q, self.damping.allow_attractive)
            if not self.damping.allow_attractive:
                F_rep = jnp.maximum(F_rep, 0.0)
        F_coh = F_adh if law_n.adhesive else jnp.zeros_like(F_rep)
        law_c = self.cohesion and COHESION_LAWS[self.cohesion]
        if law_c and (cohesive or law_c.walls):
            F_c, s = law_c.fn(g, p, s)  # F_coh ≤ 0
            F_coh = F_coh + F_c if law_n.adhesive else F_c
        F_n = F_rep + F_coh
        F_thr = jnp.maximum(F_n - F_coh, 0.0)  # eq. 2.16: μ(F_n − F_coh), never negative
        n = g["n"]
        out = dict(F_n=F_n, force=F_n * n)
        if self.tangential is not None:
            F_t, s = TANGENTIAL_LAWS[self.tangential].fn(g, p, s, F_thr, dt)
            out["F_t"] = F_t
            out["force"] = out["force"] + F_t
        if self.has_torque:
            zero = jnp.zeros_like(cross_rf(n, n))
            tq_i, tq_j = zero, zero
            if self.tangential is not None:
                tq_i = cross_rf(-g["R_i"] * n, out["F_t"])
                tq_j = cross_rf(g["R_j"] * n, -out["F_t"])
            if self.rolling is not None:
                M_i, M_j, s = ROLLING_LAWS[self.rolling].fn(g, p, s, F_thr)
                tq_i, tq_j = tq_i + M_i, tq_j + M_j
            out["torque_i"], out["torque_j"] = tq_i, tq_j
        law_j = self.joint and JOINT_LAWS[self.joint]
        if law_j and (cohesive or law_j.walls):
            # an intact joint replaces every output above; a broken one leaves them (the
            # ordinary laws' state evolves as if there were no joint)
            J, s, intact = law_j.fn(g, p, s, dt)
            for k in out:
                out[k] = jnp.where(intact.reshape(intact.shape + (1,) * (out[k].ndim
                                                                          - intact.ndim)),
                                   J[k], out[k])
        return out, s
