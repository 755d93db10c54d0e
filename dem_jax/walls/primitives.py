"""Wall geometry: the primitives (half-space; faces and edge of a section rectangle) and, per
wall kind, the contact distance D_n, normal and displacement of one grain against one wall
(see :mod:`dem_jax.walls`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..laws.geometry import unit, vdot

# D_n [m] of a primitive that does not apply: no force (walls are never cohesive).
NO_CONTACT = 1.0e6
# which primitive of a section box applies (see section_box)
FACE_U, FACE_V, EDGE = 0, 1, 2

# --- primitives ------------------------------------------------------------------------


def half_space(dx, normal):
    """Plane primitive: (d, n) with d = dx·n̂ [m] the signed distance from the plane through
    the wall point to the grain centre at dx from it, n = n̂. Valid everywhere."""
    return vdot(dx, normal), normal


def _slab(s, lo, hi):
    """Signed distance along one section coordinate to the nearer side of the slab
    [lo, hi]: q = max(lo − s, s − hi) (> 0 outside, ≤ 0 inside) and the outward sign σ
    (−1 on the lo side, +1 on the hi side). Bounds may be ±inf."""
    below = (lo - s) > (s - hi)
    one = jnp.ones_like(s)
    return jnp.where(below, lo - s, s - hi), jnp.where(below, -one, one)


def face_u(qu, su, qv, sv):
    """Side u = const of a section rectangle (in 3D: a cylinder surface ρ = R_c, facing the
    axis or away from it; in 2D an end face): (d, (n_u, n_v), valid), d = q_u. Valid where
    the grain is not beyond an edge and this side is the nearer (ties: this one)."""
    zero = jnp.zeros_like(qu)
    return qu, (su, zero), ~((qu > 0) & (qv > 0)) & (qu >= qv)


def face_v(qu, su, qv, sv):
    """Side v = const of a section rectangle (in 3D: an annular flat plate z = const,
    ρ in [ρ_min, ρ_max], facing up or down; for a segment: its interior, either side)."""
    zero = jnp.zeros_like(qu)
    return qv, (zero, sv), ~((qu > 0) & (qv > 0)) & (qv > qu)


def edge(qu, su, qv, sv):
    """Corner of a section rectangle (in 3D: the circular edge, e.g. the rim where the plate
    meets the cylinder, fig. 2.24 b; in 2D: a segment end point): d = |(q_u, q_v)|, normal
    from the corner to the grain. Valid where the grain is beyond both sides (q_u, q_v > 0)."""
    valid = (qu > 0) & (qv > 0)
    one = jnp.ones_like(qu)
    cu, cv = jnp.where(valid, qu, one), jnp.where(valid, qv, one)  # safe: d > 0
    d = jnp.sqrt(cu * cu + cv * cv)
    return d, (su * cu / d, sv * cv / d), valid


def section_box(u, v, u_lo, u_hi, v_lo, v_hi):
    """Signed distance from (u, v) to the rectangle [u_lo, u_hi] × [v_lo, v_hi] of a section
    plane (bounds ±inf allowed, or equal: a zero-thickness sheet), from its primitives
    :func:`face_u`, :func:`face_v`, :func:`edge`, which are mutually exclusive.

    Returns (d [m] (< 0 inside), n_u, n_v (unit outward normal in the section), case
    (FACE_U, FACE_V or EDGE)). d is continuous everywhere (1-Lipschitz); the normal is
    continuous outside the rectangle.
    """
    q = _slab(u, u_lo, u_hi) + _slab(v, v_lo, v_hi)  # (q_u, σ_u, q_v, σ_v)
    d, (nu, nv), _ = edge(*q)
    case = jnp.full(jnp.shape(u), EDGE, jnp.int32)
    for code, prim in ((FACE_V, face_v), (FACE_U, face_u)):
        dk, (nuk, nvk), ok = prim(*q)
        d, nu, nv = jnp.where(ok, dk, d), jnp.where(ok, nuk, nu), jnp.where(ok, nvk, nv)
        case = jnp.where(ok, code, case)
    return d, nu, nv, case


def axial_frame(dx, axis):
    """(ρ, z, ρ̂) of a point at dx from a point of the axis â: z = dx·â, ρ the distance to
    the axis, ρ̂ the unit radial direction (a fixed direction normal to â on the axis)."""
    z = vdot(dx, axis)
    rho_hat, rho = unit(dx - z[..., None] * axis)
    return rho, z, jnp.where((rho > 0)[..., None], rho_hat, _perpendicular(axis))


def _perpendicular(a):
    if a.shape[-1] == 2:
        return jnp.stack([-a[..., 1], a[..., 0]], axis=-1)
    e = jax.nn.one_hot(jnp.argmin(jnp.abs(a), axis=-1), 3, dtype=a.dtype)
    c = jnp.cross(a, e)
    return c / jnp.sqrt(vdot(c, c))[..., None]


# --- kinds: one grain, one wall -> (D_n [m], n, dx = grain image − wall point) ----------


def plane_geometry(space, x, R, point, normal, edge_, size):
    """'plane': D_n = (x − p)·n̂ − R (thesis §2.3.5.1)."""
    dx = space.displacement(x, point)
    d, n = half_space(dx, normal)
    return d - R, n, dx


def axisymmetric_geometry(space, x, R, point, normal, edge_, size):
    """'cylinder' and 'shear_box': D_n = d(ρ, z) − R with d the signed distance to the
    solid's meridian section ``size = (ρ_min, ρ_max, z_min, z_max)``; n = n_ρ ρ̂ + n_z â."""
    dx = space.displacement(x, point)
    rho, z, rho_hat = axial_frame(dx, normal)
    d, nu, nv, _ = section_box(rho, z, size[0], size[1], size[2], size[3])
    return d - R, nu[..., None] * rho_hat + nv[..., None] * normal, dx


def segment_geometry(space, x, R, point, normal, edge_, size):
    """'segment' (2D): D_n = |x − q| − h − R with q the closest point of [a, b] (interior or
    end point), ``NO_CONTACT`` where the closest feature belongs to a neighbour segment."""
    L = jnp.sqrt(vdot(edge_, edge_))
    t = edge_ / L
    nrm = jnp.stack([-t[..., 1], t[..., 0]], axis=-1)
    dxm = space.displacement(x, point + 0.5 * edge_)  # nearest image about the midpoint
    u, v = vdot(dxm, t) + 0.5 * L, vdot(dxm, nrm)
    zero = jnp.zeros_like(u)
    d, cu, cv, _ = section_box(u, v, zero, L, zero, zero)
    dx = dxm + 0.5 * edge_
    # closest point a (u ≤ 0) while the grain is on the previous segment's face, or b
    # (u ≥ L) when b is the next segment's: not this segment's contact
    foreign_start = (u <= 0) & (vdot(dx, size[2:4]) < 0)
    foreign_end = (u >= L) & (size[1] <= 0)
    D_n = jnp.where(foreign_start | foreign_end, NO_CONTACT, d - size[0] - R)
    return D_n, cu[..., None] * t + cv[..., None] * nrm, dx


_GEOMETRY = {"plane": plane_geometry, "cylinder": axisymmetric_geometry,
             "shear_box": axisymmetric_geometry, "segment": segment_geometry}
