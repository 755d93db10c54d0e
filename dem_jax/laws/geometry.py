"""Pair geometry: normal distance, normal, contact-point relative velocity (thesis §2.3.4).

Conventions (DESIGN §2): for a pair (i, j), ``n`` points from j to i, D_n = |x_i − x_j| −
R_i − R_j (negative = overlap). The relative velocity is that of the contact point of i
with respect to the contact point of j (the opposite sign of the thesis's V_ij, eq. 2.49),
so that friction on i is −(something) × v_t: it opposes the sliding of i relative to j.

Functions work on one pair (scalars, vectors of length dim); angular velocities are
3-vectors in 3D and length-1 vectors (about Z) in 2D.
"""

from __future__ import annotations

import jax.numpy as jnp


def cross_wr(w, r):
    """ω × r: (3,)×(3,) in 3D, (1,)×(2,) in 2D (ω about Z)."""
    if r.shape[-1] == 2:
        return w[..., 0:1] * jnp.stack([-r[..., 1], r[..., 0]], axis=-1)
    return jnp.cross(w, r)


def cross_rf(r, f):
    """Moment r × f: (3,) in 3D, (1,) (Z component) in 2D."""
    if r.shape[-1] == 2:
        return (r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0])[..., None]
    return jnp.cross(r, f)


def vdot(a, b):
    """a·b over the last axis, unrolled over the 2 or 3 components.

    XLA:CPU turns a reduction over a minor axis of size 3 into a slow loop (≈10× slower
    than the unrolled sum on (C, 3) arrays of pairs), so all per-pair code uses this.
    """
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def safe_norm(v, eps=0.0):
    """|v| with a finite gradient at v = 0 (double-where, STYLE 5)."""
    sq = vdot(v, v)
    nz = sq > eps
    return jnp.where(nz, jnp.sqrt(jnp.where(nz, sq, 1.0)), 0.0)


def unit(v):
    """(v/|v|, |v|), zero vector where |v| = 0, gradients finite."""
    nrm = safe_norm(v)
    nz = nrm > 0
    return jnp.where(nz[..., None], v / jnp.where(nz, nrm, 1.0)[..., None], 0.0), nrm


def pair_geometry(dr, R_i, R_j, v_i, v_j, w_i, w_j, m_i, m_j, a_i=None, a_j=None):
    """Geometry of a grain pair.

    Args:
      dr: x_i − x_j (minimum image) [m].
      R_i, R_j: radii [m]; v_*: centre velocities [m/s]; w_*: angular velocities [rad/s];
      m_*: inertial masses [kg].
    Returns a dict: D_n [m], n, v_rel (contact point of i minus that of j, eq. 2.50 with the
    opposite sign), v_n = v_rel·n = dD_n/dt [m/s], v_t (tangential part), w_rel = ω_i − ω_j,
    m_eff = m_i m_j/(m_i + m_j) [kg], R_eff = R_i R_j/(R_i + R_j) [m], R_i, R_j; with the
    centres' accelerations a_i, a_j [m/s²] also a_n = (a_i − a_j)·n (the dashpot's velocity
    predictor, laws/damping.py viscous).
    """
    n, dist = unit(dr)
    v_rel = (v_i + cross_wr(w_i, -R_i * n)) - (v_j + cross_wr(w_j, R_j * n))
    g = _geometry(dist - R_i - R_j, n, v_rel, w_i - w_j, m_i * m_j / (m_i + m_j),
                  R_i * R_j / (R_i + R_j), R_i, R_j)
    if a_i is not None:
        g["a_n"] = vdot(a_i - a_j, n)
    return g


def _geometry(D_n, n, v_rel, w_rel, m_eff, R_eff, R_i, R_j):
    v_n = vdot(v_rel, n)
    return dict(D_n=D_n, n=n, v_rel=v_rel, v_n=v_n, v_t=v_rel - v_n[..., None] * n,
                w_rel=w_rel, m_eff=m_eff, R_eff=R_eff, R_i=R_i, R_j=R_j)


def wall_geometry(D_n, n, R_i, v_i, w_i, v_wall, m_i, a_i=None):
    """Geometry of a grain–wall pair (the wall plays j: infinite mass and radius; R_j is
    reported as 0 so that no moment is computed for the wall).

    D_n [m] and the unit normal ``n`` (from the wall to the grain) come from the wall shape;
    ``v_wall`` is the velocity of the wall at the contact point [m/s]; with the grain's
    acceleration a_i [m/s²] also a_n = a_i·n (the wall's own acceleration is not included).
    """
    v_rel = v_i + cross_wr(w_i, -R_i * n) - v_wall
    g = _geometry(D_n, n, v_rel, w_i, m_i, R_i, R_i, jnp.zeros_like(R_i))
    if a_i is not None:
        g["a_n"] = vdot(a_i, n)
    return g
