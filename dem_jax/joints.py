"""Creating and counting Delenne solid joints (thesis §2.2.2.3; law in laws/joint.py).

A joint lives in the pair state of a model whose :class:`~dem_jax.InteractionModel` has
``joint='delenne'`` (and ``orientation=True``): the zero state is "no joint", so pairs start
unbonded and joints are set on the host with :func:`create_joints`::

    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", joint="delenne"),
                               species=dict(K_n=1e4, alpha_n=0.1, Psi_n_comp=1e4,
                                            Psi_n_trac=1e4, Psi_t=5e3, Psi_bend=1e-4,
                                            Psi_twist=1e-4, Fn_rupt=1.0, Ft_rupt=1.0,
                                            Mb_rupt=1e-4, Mtw_rupt=1e-4),
                               orientation=True)
    sim.state = dj.joints.create_joints(sim.model, sim.state, distance=1e-5,
                                        params=sim.params)
    dj.joints.intact(sim.state)        # number of intact joints

The joint state is aligned with the neighbour list and carried across rebuilds by pair
key like any pair state (dem_jax/history.py). The list range includes the traction
stretch at rupture Fn_rupt/Psi_n_trac (:func:`dem_jax.simulation.interaction_range`); a
joint pair that nevertheless leaves the list (e.g. a joint created across a gap D_0 > 0
without pre-stress, then stretched) loses its state and counts as broken.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .laws.geometry import unit
from .laws.joint import delenne_state, joint_reference


def _list_geometry(model, state):
    P = state.particles
    idx = np.asarray(state.nbrs.idx)
    N = P.n
    valid = idx[0] < N
    ic, jc = np.where(valid, idx[0], 0), np.where(valid, idx[1], 0)
    dr = model.space.displacement(P.x[ic], P.x[jc])
    n, dist = unit(dr)
    g = dict(n=n, D_n=dist - P.radius[ic] - P.radius[jc], R_i=P.radius[ic], R_j=P.radius[jc])
    return idx, valid, ic, jc, g


def create_joints(model, state, pairs=None, distance=0.0, prestress=False, params=None):
    """Bond pairs with solid joints at the current configuration; returns the new state.

    Args:
      model: a :class:`~dem_jax.Model` whose laws have ``joint`` set (orientation=True).
      state: its :class:`~dem_jax.SimState`.
      pairs: optional (K, 2) integer array of grain pairs to bond (any order within a
        pair); each must be in the neighbour list (ValueError naming the first that is
        not). When None, every list pair with gap D_n ≤ ``distance`` [m] is bonded.
      distance: largest gap D_n [m] (eq. 2.45; negative = overlap) of the pairs bonded
        when ``pairs`` is None (up to a round-off tolerance of 1e-12 (R_i + R_j), so that
        the default 0 bonds grains placed exactly in contact).
      prestress: False: the current gap is the joint's unstressed reference (D_0 = D_n);
        True: the reference is D_n = 0, so grains bonded apart or overlapping are
        pre-stressed (§2.2.2.3: "le créer lorsque les grains ne sont pas en contact ou
        sont interpénétrés"). The L points are put in the middle of the gap either way,
        so the tangential and rotational DOFs start unloaded.
      params: optional :class:`~dem_jax.Params`; when given, the accelerations and pair
        outputs are recomputed with the new joints (so the next step starts from
        consistent forces, e.g. with pre-stress).

    Existing joints on the selected pairs are replaced (their reference reset); other
    pairs keep their state. A broken joint never re-forms by itself; re-bonding it here is
    an explicit user action.
    """
    if model.laws.joint is None:
        raise ValueError("create_joints needs a model with a joint law "
                         "(InteractionModel(..., joint='delenne'))")
    P = state.particles
    if P.q is None:
        raise ValueError("create_joints needs the grains' orientations: build the model with "
                         "orientation=True (state.particles.q is None)")
    idx, valid, ic, jc, g = _list_geometry(model, state)
    N = P.n
    if pairs is None:
        d = float(distance)
        if not np.isfinite(d):
            raise ValueError(f"distance must be a finite gap (m), got {distance}")
        # (touching grains built from coordinates have |D_n| ~ round-off: tolerated)
        tol = 1e-12 * np.asarray(g["R_i"] + g["R_j"])
        sel = valid & (np.asarray(g["D_n"]) <= d + tol)
    else:
        pr = np.asarray(pairs)
        if pr.ndim != 2 or pr.shape[1] != 2 or not np.issubdtype(pr.dtype, np.integer):
            raise ValueError(f"pairs must be an integer array of shape (K, 2), got {pr.dtype} "
                             f"{pr.shape}")
        a, b = np.minimum(pr[:, 0], pr[:, 1]), np.maximum(pr[:, 0], pr[:, 1])
        bad = (a < 0) | (b >= N) | (a == b)
        if np.any(bad):
            k = int(np.nonzero(bad)[0][0])
            raise ValueError(f"pairs[{k}] = {pr[k].tolist()} is not a pair of distinct grains "
                             f"in [0, {N})")
        key = {(int(i), int(j)): c for c, (i, j) in enumerate(zip(idx[0], idx[1])) if i < N}
        sel = np.zeros(idx.shape[1], bool)
        for k, (i, j) in enumerate(zip(a, b)):
            c = key.get((int(i), int(j)))
            if c is None:
                raise ValueError(f"pairs[{k}] = ({int(i)}, {int(j)}) is not in the neighbour "
                                 "list (grains too far apart for the list range)")
            sel[c] = True
    ref = joint_reference(g, P.q[ic], P.q[jc], prestress=bool(prestress))
    sel_j = jnp.asarray(sel)
    pair = dict(state.pair)
    for k in delenne_state(model.dim):
        old = pair[k]
        m = sel_j.reshape(sel_j.shape + (1,) * (old.ndim - 1))
        pair[k] = jnp.where(m, ref[k].astype(old.dtype), old)
    state = dataclasses.replace(state, pair=pair)
    if params is not None:
        from .integrate import refresh_accelerations
        state = refresh_accelerations(model, params, state)
    return state


def intact_mask(state):
    """(C,) bool: list columns holding an intact joint (aligned with state.nbrs.idx)."""
    if "joint" not in state.pair:
        raise ValueError("the state has no joint state: the model has no joint law")
    return (np.asarray(state.pair["joint"]) > 0) & (np.asarray(state.nbrs.idx[0]) <
                                                     state.particles.n)


def intact(state) -> int:
    """Number of intact solid joints."""
    return int(np.sum(intact_mask(state)))


def joint_pairs(state):
    """(K, 2) int array of the grain pairs (i < j) bonded by an intact joint."""
    return np.asarray(state.nbrs.idx)[:, intact_mask(state)].T.copy()
