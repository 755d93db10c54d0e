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
from .joint import delenne, delenne_state


@dataclasses.dataclass(frozen=True)
class Law:
    fn: Callable
    params: tuple  # names of the per-species (or per-wall) parameters it needs
    state: Callable | None = None  # dim -> {name: shape}
    doc: str = ""
    adhesive: bool = False  # normal law whose fn also returns its adhesive part F_adh ≤ 0


NORMAL_LAWS = {
    "linear": Law(contact.linear, ("K_n",), doc="F = −K_n D_n (eq. 2.1)"),
    "hertz": Law(contact.hertz, ("E", "nu"), doc="Hertz (eq. 2.2)"),
    "plastic": Law(contact.plastic, ("K_n", "K_unload"), contact.plastic_state, "fig. 2.5"),
    "jkr_simplified": Law(cohesion.jkr_simplified_normal, ("K_jkr", "w_adh"),
                          cohesion.jkr_simplified_state, "simplified JKR (eq. 2.6)", True),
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


def capillary_liquid(g, p, s):
    """Soulié capillary bridge (eqs. 2.9–2.11) whose volume is managed by a liquid model
    (:mod:`dem_jax.liquid`: RAY, RES+, RES0, GRAV1, GRAVn). The force is scaled by the
    bridge ``weight`` (1 for a real bridge; a smooth value in (0, 1) only for the relaxed,
    differentiable bridge-density selection of :func:`dem_jax.liquid.distribute`).
    Pair state: ``bonded``, ``V`` [m³], ``weight``.
    """
    F, s = cohesion.capillary(g, p, s)
    return F * s["weight"], s


def capillary_liquid_state(dim):
    return {"bonded": (), "V": (), "weight": ()}


COHESION_LAWS = {
    "uniform": Law(cohesion.uniform, ("f0", "D_form", "D_rupt"), cohesion.uniform_state,
                   "constant −f0 with hysteresis (eq. 2.4)"),
    "affine": Law(cohesion.affine, ("f0", "D_form", "D_rupt"), cohesion.affine_state,
                  "affine capillary (eq. 2.7)"),
    "capillary": Law(capillary_constant_volume, ("theta", "gamma", "D_form", "V_b"),
                     cohesion.capillary_state, "Soulié (eqs. 2.9–2.11)"),
    "capillary_liquid": Law(capillary_liquid, ("theta", "gamma", "D_form"),
                            capillary_liquid_state,
                            "Soulié with volumes from a liquid model (§3.1)"),
    "dmt": Law(cohesion.dmt, ("w_adh",), doc="Hertz + DMT pull-off −2πRw (eq. 2.5)"),
    "jkr": Law(cohesion.jkr, ("w_adh",), doc="Hertz + JKR pull-off −1.5πRw (eq. 2.5)"),
}
ROLLING_LAWS = {
    "rolling": Law(friction.rolling, ("mu_roll", "K_roll"), doc="eq. 2.18"),
}
JOINT_LAWS = {
    "delenne": Law(delenne, ("Psi_n_comp", "Psi_n_trac", "Psi_t", "Psi_bend", "Psi_twist",
                             "Fn_rupt", "Ft_rupt", "Mb_rupt", "Mtw_rupt"), delenne_state,
                   "elastic-brittle solid joint (eqs. 2.12–2.13)"),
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
        _check("normal", self.normal, NORMAL_LAWS)
        _check("tangential", self.tangential, TANGENTIAL_LAWS)
        _check("rolling", self.rolling, ROLLING_LAWS)
        _check("cohesion", self.cohesion, COHESION_LAWS)
        _check("joint", self.joint, JOINT_LAWS)
        if NORMAL_LAWS[self.normal].adhesive and self.cohesion in ("dmt", "jkr"):
            raise ValueError(f"cohesion={self.cohesion!r} adds a pull-off to a contact law; "
                             f"normal={self.normal!r} already contains its adhesion (eq. 2.6)")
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
        if self.joint is not None and not walls:
            out.append(JOINT_LAWS[self.joint])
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
        return self.tangential is not None or self.rolling is not None or self.joint is not None

    def evaluate(self, g, p, s, dt, cohesive=True):
        """Forces and moments of one pair, in the fixed order. Returns (out, s_new).

        ``cohesive=False`` (grain–wall pairs) skips the cohesion slot.
        out: F_n [N] (total normal, > 0 repulsive), F_t [N] (on i), force (on i, global
        frame), and if some law makes moments, torque_i, torque_j [N·m].
        """
        law_n = NORMAL_LAWS[self.normal]
        if law_n.adhesive:  # eq. 2.6: its adhesive part F_adh ≤ 0 counts as F_coh; walls: none
            F_el, K_eff, s, F_adh = law_n.fn(g, p if cohesive else dict(p, w_adh=0 * p["w_adh"]), s)
        else:
            F_el, K_eff, s = law_n.fn(g, p, s)
        F_rep = F_el
        if self.damping is not None:
            F_rep = F_el + damping.viscous(g, p, K_eff)
            if not self.damping.allow_attractive:
                F_rep = jnp.maximum(F_rep, 0.0)
        F_coh = F_adh if law_n.adhesive else jnp.zeros_like(F_rep)
        if self.cohesion is not None and cohesive:
            F_c, s = COHESION_LAWS[self.cohesion].fn(g, p, s)  # F_coh ≤ 0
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
        if self.joint is not None and cohesive:
            # an intact joint replaces every output above; a broken one leaves them (the
            # ordinary laws' state evolves as if there were no joint)
            J, s, intact = JOINT_LAWS[self.joint].fn(g, p, s, dt)
            for k in out:
                out[k] = jnp.where(intact.reshape(intact.shape + (1,) * (out[k].ndim
                                                                          - intact.ndim)),
                                   J[k], out[k])
        return out, s
