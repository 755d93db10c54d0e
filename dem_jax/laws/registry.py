"""The law registry: one :class:`Law` row per law, in the file of its physics.

Each physics module (laws/contact.py, laws/friction.py, laws/cohesion.py, laws/joint.py)
ends with the rows of its laws, ``register(slot, name, Law(...))``; the tables below are
filled when :mod:`dem_jax.laws` is imported. The rest of the code asks the row, never the
law's name: the parameters it needs (their ranges, units and mixing rules are the
parameter's, in :data:`dem_jax.params.PARAMETERS`), its pair state, how far it reaches
(:func:`dem_jax.simulation.interaction_range`), how it bounds the time step
(:func:`dem_jax.timestep.critical_time_step`) and whether the native kernel covers it
(:func:`dem_jax.native.unsupported`). Adding a law = one function + one row.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np


@dataclasses.dataclass(frozen=True)
class Law:
    """Everything the code asks about one law.

    Attributes:
      fn: the pure per-pair function, with its slot's signature: normal
        ``(g, p, s) -> (F_el, K_eff, s)`` (+ ``F_adh`` if ``adhesive``), cohesion
        ``(g, p, s) -> (F_coh, s)``, tangential ``(g, p, s, F_rep, dt) -> (F_t, s)``,
        rolling ``(g, p, s, F_rep) -> (M_i, M_j, s)``, joint
        ``(g, p, s, dt) -> (out, s, intact)``.
      params: names of the per-species (or per-wall) parameters it reads, all in PARAMETERS.
      state: ``dim -> {name: shape}``, the per-pair state it carries (None: stateless).
      doc: one line with the thesis equation.
      range: ``(species, bridge_volume, R_max) -> D_n`` [m], the largest gap at which it
        can act, from the species table (name -> scalar or array), the largest bridge
        volume [m³] a liquid model may form and the largest radius [m]; None: contact only.
      dt: ``(params, particles, v_max) -> Δt_c`` [s], the contact duration (or half
        period) that bounds the time step (:func:`dem_jax.timestep.critical_time_step`
        takes the smallest over the model's laws); None: it sets no bound.
      dt_fraction: default dt/Δt_c (normal laws; the time-to-accuracy benchmark).
      native: the native kernel's integer code of the law in its slot (None: the kernel
        does not cover it; the scene then runs on the JAX engine).
      native_cols: the parameter names the kernel reads for it, in its column order
        (None: a zero column).
      adhesive: normal law whose fn also returns its adhesive part F_adh ≤ 0 (eq. 2.6).
      walls: acts between grains and walls too (False: grain–grain only; walls are never
        cohesive, §2.3.5.1).
      wall_zero: parameters set to zero for grain–wall pairs (the adhesion of an adhesive
        normal law).
      torque: makes moments on the grains.
      pull_off: cohesion law that adds a contact pull-off; refused with an adhesive
        normal law, which already contains its adhesion.
      orientation: follows the grains' orientations (needs ``Model(orientation=True)``;
        the geometry then carries the quaternions ``q_i``, ``q_j``).
      liquid: its bridge volumes are managed by a liquid model (``Model.liquid``).
    """

    fn: Callable
    params: tuple
    state: Callable | None = None
    doc: str = ""
    range: Callable | None = None
    dt: Callable | None = None
    dt_fraction: float | None = None
    native: int | None = None
    native_cols: tuple | None = None
    adhesive: bool = False
    walls: bool = True
    wall_zero: tuple = ()
    torque: bool = False
    pull_off: bool = False
    orientation: bool = False
    liquid: bool = False


NORMAL_LAWS: dict[str, Law] = {}
COHESION_LAWS: dict[str, Law] = {}
TANGENTIAL_LAWS: dict[str, Law] = {}
ROLLING_LAWS: dict[str, Law] = {}
JOINT_LAWS: dict[str, Law] = {}

# the InteractionModel slots and their tables, in the order of InteractionModel.laws()
SLOTS = {"normal": NORMAL_LAWS, "cohesion": COHESION_LAWS, "tangential": TANGENTIAL_LAWS,
         "rolling": ROLLING_LAWS, "joint": JOINT_LAWS}


def register(slot: str, name: str, law: Law) -> Law:
    """Add ``law`` under ``name`` to the table of ``slot`` (a name is registered once)."""
    if slot not in SLOTS:
        raise ValueError(f"unknown law slot {slot!r}; accepted: {list(SLOTS)}")
    if not isinstance(law, Law):
        raise TypeError(f"register needs a Law row, got {type(law).__name__}")
    table = SLOTS[slot]
    if name in table:
        raise ValueError(f"a {slot} law named {name!r} is already registered")
    table[name] = law
    return law


def species_max(species, name, default=0.0) -> float:
    """Largest value of ``species[name]`` (``default`` when absent), for ``Law.range``."""
    return float(np.max(np.asarray(species.get(name, default), float)))


def species_min(species, name, default=np.inf) -> float:
    """Smallest value of ``species[name]`` (``default`` when absent), for ``Law.range``."""
    return float(np.min(np.asarray(species.get(name, default), float)))
