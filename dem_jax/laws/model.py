"""InteractionModel: static law slots and the ONE fixed evaluation order (STYLE 6).

geometry → normal elastic (+ plastic) → damping → cohesion → slip threshold → tangential →
rolling → torques. A slot set to ``None`` is absent from the trace and from the pair state.

Every law is registered in one of the tables below with the parameters it needs and the
per-pair state it carries; adding a law = one function + one row.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax.numpy as jnp

from . import cohesion, contact, damping, friction
from .geometry import cross_rf


@dataclasses.dataclass(frozen=True)
class Law:
    fn: Callable
    params: tuple  # names of the per-species (or per-wall) parameters it needs
    state: Callable | None = None  # dim -> {name: shape}
    doc: str = ""


NORMAL_LAWS = {
    "linear": Law(contact.linear, ("K_n",), doc="F = −K_n D_n (eq. 2.1)"),
    "hertz": Law(contact.hertz, ("E", "nu"), doc="Hertz (eq. 2.2)"),
    "plastic": Law(contact.plastic, ("K_n", "K_unload"), contact.plastic_state, "fig. 2.5"),
}
TANGENTIAL_LAWS = {
    "coulomb": Law(friction.coulomb, ("mu", "K_t"), doc="regularized Coulomb (eq. 2.16)"),
    "spring_slider": Law(
        friction.spring_slider, ("mu", "K_t"), friction.spring_slider_state, "Coulomb with history"
    ),
    "norton_hoff": Law(friction.norton_hoff, ("mu", "p_nh"), doc="eq. 2.17"),
}
def capillary_constant_volume(g, p, s):
    """Soulié capillary bridge (eqs. 2.9–2.11) whose volume is V_b when it forms.

    Until the liquid-distribution models land, every bridge carries the volume V_b [m³]
    given as a parameter; a broken bridge releases its volume (V = 0) and a re-formed one
    takes V_b again. Pair state: ``bonded``, ``V`` [m³].
    """
    V = jnp.where(s["V"] > 0, s["V"], p["V_b"])
    F, s = cohesion.capillary(g, p, dict(s, V=V))
    return F, dict(s, V=jnp.where(s["bonded"] > 0, V, 0.0))


COHESION_LAWS = {
    "uniform": Law(cohesion.uniform, ("f0", "D_form", "D_rupt"), cohesion.uniform_state,
                   "constant −f0 with hysteresis (eq. 2.4)"),
    "affine": Law(cohesion.affine, ("f0", "D_form", "D_rupt"), cohesion.affine_state,
                  "affine capillary (eq. 2.7)"),
    "capillary": Law(capillary_constant_volume, ("theta", "gamma", "D_form", "V_b"),
                     cohesion.capillary_state, "Soulié (eqs. 2.9–2.11)"),
}
ROLLING_LAWS = {
    "rolling": Law(friction.rolling, ("mu_roll", "K_roll"), doc="eq. 2.18"),
}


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
      normal: 'linear' | 'hertz' | 'plastic'.
      damping: :class:`Damping` or None.
      tangential: None | 'coulomb' | 'spring_slider' | 'norton_hoff'.
      rolling: None | 'rolling'.
      cohesion: None | 'uniform' | 'affine' | 'capillary' (grain–grain only: walls are
        never cohesive, §2.3.5.1).
    """

    normal: str = "linear"
    damping: Damping | None = Damping()
    tangential: str | None = None
    rolling: str | None = None
    cohesion: str | None = None

    def __post_init__(self):
        if self.normal is None:
            raise ValueError("normal law is required; accepted: " + str(sorted(NORMAL_LAWS)))
        _check("normal", self.normal, NORMAL_LAWS)
        _check("tangential", self.tangential, TANGENTIAL_LAWS)
        _check("rolling", self.rolling, ROLLING_LAWS)
        _check("cohesion", self.cohesion, COHESION_LAWS)
        if self.damping is not None and not isinstance(self.damping, Damping):
            raise ValueError(f"damping must be a Damping(...) or None, got {self.damping!r}")

    def laws(self, walls=False):
        out = [NORMAL_LAWS[self.normal]]
        if self.cohesion is not None and not walls:
            out.append(COHESION_LAWS[self.cohesion])
        if self.tangential is not None:
            out.append(TANGENTIAL_LAWS[self.tangential])
        if self.rolling is not None:
            out.append(ROLLING_LAWS[self.rolling])
        return out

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
        return self.tangential is not None or self.rolling is not None

    def evaluate(self, g, p, s, dt, cohesive=True):
        """Forces and moments of one pair, in the fixed order. Returns (out, s_new).

        ``cohesive=False`` (grain–wall pairs) skips the cohesion slot.
        out: F_n [N] (total normal, > 0 repulsive), F_t [N] (on i), force (on i, global
        frame), and if some law makes moments, torque_i, torque_j [N·m].
        """
        F_el, K_eff, s = NORMAL_LAWS[self.normal].fn(g, p, s)
        F_rep = F_el
        if self.damping is not None:
            F_rep = F_el + damping.viscous(g, p, K_eff)
            if not self.damping.allow_attractive:
                F_rep = jnp.maximum(F_rep, 0.0)
        F_coh = jnp.zeros_like(F_rep)
        if self.cohesion is not None and cohesive:
            F_coh, s = COHESION_LAWS[self.cohesion].fn(g, p, s)  # F_coh ≤ 0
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
        return out, s
