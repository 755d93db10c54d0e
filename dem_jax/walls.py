"""Grain–wall interactions (thesis §2.3.5.1, fig. 2.24): frictional contact only, never cohesion.

A wall is a rigid body that only translates (its motion: :mod:`dem_jax.drivers`). Its shape
is a small set of geometric **primitives**; each gives, for a grain (x, R), the normal
distance D_n [m] (< 0: overlap), the unit contact normal n (from the wall to the grain) and
where it is valid. A wall kind combines its primitives so that exactly one applies at every
grain position — the local frame "défini sans ambiguïté" of §2.3.5.1 — and D_n is continuous
where the applicable primitive changes (the edge formed by two wall elements, fig. 2.24 b,
is a primitive of its own). The laws are those between grains, the wall playing j (infinite
mass and radius), with the wall's own parameters (K_n•, α_n•, μ•, K_t•) and m_eff = m_i; the
velocity of the wall at the contact point is the wall's velocity (walls translate only).

Primitives (shared by the kinds, no geometry is written twice):

* :func:`half_space` — signed distance to a plane (the plane kind);
* in a *section plane* of coordinates (u, v) — the meridian (ρ, z) of an axisymmetric wall,
  or the frame (along, across) of a segment — the rectangle [u_lo, u_hi] × [v_lo, v_hi]
  (bounds may be ±∞, or equal: a zero-thickness sheet) is built from
  :func:`face_u` and :func:`face_v` (its sides: in 3D a cylinder surface ρ = const, inside or
  outside, and an annular flat plate z = const, bounded or not) and :func:`edge` (a corner: in
  3D a circular edge, the rim; in 2D a segment's end point). :func:`section_box` picks the one
  that applies and gives the exact signed distance to the rectangle.

Kinds (``Walls.kinds``, static: only the kinds present in a scene appear in its trace) and
what they store (see the constructors):

* ``'plane'`` (:func:`dem_jax.plane_walls`, :func:`dem_jax.box_walls`): the half-space
  behind the plane through ``point`` of unit ``normal`` (towards the grains):
  D_n = (x − p)·n̂ − R. ``edge`` and ``size`` unused.
* ``'cylinder'`` (:func:`cylinder_wall`) and ``'shear_box'`` (:func:`shear_box_half`):
  axisymmetric solids: ``point`` on the axis, ``normal`` the unit axis â,
  ``size = (ρ_min, ρ_max, z_min, z_max)`` [m] the solid's section in the meridian plane
  (ρ distance to the axis, z = (x − p)·â; ±inf allowed). Both kinds share one geometry.
  In 2D, ρ is the distance to the axis line: a "cylinder" is a channel between two parallel
  walls (inside) or a bar (outside), a shear-box half two L-shaped blocks.
* ``'segment'`` (2D only; :func:`segments`, :func:`polyline`): ``point`` the start a,
  ``edge`` = b − a, ``normal`` the unit left normal (informational: segments are two-sided),
  ``size = (h, owns_end, t_prev_x, t_prev_y)``: half-thickness h [m] (a capsule of radius h
  around the segment; 0: thin), whether the end point b belongs to this segment (1) or to
  the next one of a polyline (0), and t_prev the unit direction of the previous segment of a
  polyline ending at a (0 for a free start). At a polyline vertex exactly one segment
  answers: the previous one's face where the grain projects on it, the vertex (owned by the
  next segment) only in its own wedge, so no contact is counted twice at a joint.

Periodic cells: a wall interacts with the nearest image of each grain (``space.displacement``)
relative to its reference — ``point`` for planes and axisymmetric walls, the midpoint for
segments (a segment may span up to one period).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .laws.geometry import cross_rf, unit, vdot, wall_geometry
from .params import wall_params
from .state import Walls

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

_WALL_ARGS = ("point", "normal", "edge", "size", "velocity")


def _over_pairs(walls, pair_fn, grain_args):
    """vmap ``pair_fn(geometry, *grain, point, normal, edge, size, velocity)`` over (N, W):
    one vmap per geometry present (walls grouped statically by kind), outputs in wall order."""
    kinds = walls.kinds or ("plane",) * walls.n
    groups = {}
    for k, kind in enumerate(kinds):
        groups.setdefault(_GEOMETRY[kind], []).append(k)
    if "segment" in kinds and walls.dim != 2:
        raise ValueError(f"segment walls are 2D only, got a {walls.dim}D scene")
    outs, order = [], []
    for fn, idx in groups.items():
        wargs = [getattr(walls, a) for a in _WALL_ARGS]
        if len(groups) > 1:
            wargs = [a[np.asarray(idx)] for a in wargs]
        ng = len(grain_args)
        per_wall = jax.vmap(functools.partial(pair_fn, fn), in_axes=(None,) * ng + (0,) * 5)
        outs.append(jax.vmap(per_wall, in_axes=(0,) * ng + (None,) * 5)(*grain_args, *wargs))
        order += idx
    if len(outs) == 1:
        return outs[0]
    out = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a, axis=1), *outs)
    if order != sorted(order):
        inv = np.argsort(order)
        out = jax.tree_util.tree_map(lambda a: a[:, inv], out)
    return out


def distances(walls, x, radius, space=None):
    """Contact distances D_n (N, W) [m] and unit normals n (N, W, dim) (from the wall to the
    grain) of grains at x (N, dim) [m] of radii ``radius`` [m] against ``walls``; ``space``
    (default free) gives the periodic images."""
    from .space import free
    x = jnp.atleast_2d(jnp.asarray(x, walls.point.dtype))
    R = jnp.broadcast_to(jnp.asarray(radius, x.dtype), x.shape[:1])
    space = space or free((-1.0,) * x.shape[1], (1.0,) * x.shape[1])
    return _distances(space, walls, x, R)


@functools.partial(jax.jit, static_argnums=0)
def _distances(space, walls, x, R):
    def pair(fn, xi, Ri, point, normal, edge_, size, vel):
        D_n, n, _ = fn(space, xi, Ri, point, normal, edge_, size)
        return D_n, n

    return _over_pairs(walls, pair, (x, R))


def wall_forces(model, params, P, walls, m_in, v, w, wall_state, with_overlap=False):
    """Forces and moments of all walls on all grains.

    Returns (force (N, dim), torque (N, r) or None, force of the grains on each wall
    (W, dim) [N], new wall-pair state (N, W, ...), moment of the grains' forces on each wall
    about its ``point`` (W, r) [N·m], r = 3 in 3D, 1 (about Z) in 2D). The forces act at the
    contact points x_i − R_i n. ``with_overlap`` adds max(−D_n / R_i) (0 without contact).
    """
    laws = model.laws
    names = laws.required_params(walls=True)
    W = walls.n
    N = P.n
    space = model.space

    def geom(fn, x, R, vi, wi, mi, wpoint, wnormal, wedge, wsize, wvel):
        D_n, n, dx = fn(space, x, R, wpoint, wnormal, wedge, wsize)
        return wall_geometry(D_n, n, R, vi, wi, wvel, mi), dx

    g, dx = _over_pairs(walls, geom, (P.x, P.radius, v, w, m_in))
    p = wall_params(names, params.species, params.walls, P.species[:, None],
                    jnp.arange(W)[None, :])
    p = {k: jnp.broadcast_to(val, (N, W)) for k, val in p.items()}
    g, p = jax.lax.optimization_barrier((g, p))  # see integrate.pair_forces
    def one(g, p, s, dt):
        return laws.evaluate(g, p, s, dt, cohesive=False)

    ev = jax.vmap(jax.vmap(one, in_axes=(0, 0, 0, None)), in_axes=(0, 0, 0, None))
    out, new_state = ev(g, p, wall_state, params.dt)
    out, new_state = jax.lax.optimization_barrier((out, new_state))
    F = jnp.sum(out["force"], axis=1)
    T = jnp.sum(out["torque_i"], axis=1) if laws.has_torque else None
    # reaction of the grains on each wall: force, and moment about the wall's reference
    # point of the forces applied at the contact points x_i − R_i n
    f_w = -out["force"]                                       # (N, W, dim) on the walls
    if all(k == "plane" for k in walls.kinds):  # the plane-only scene, as benchmarked
        arm = space.displacement(P.x[:, None, :] - P.radius[:, None, None] * g["n"],
                                 walls.point[None, :, :])
    else:
        arm = dx - P.radius[:, None, None] * g["n"]
    torque_w = jnp.sum(cross_rf(arm, f_w), axis=0)
    if with_overlap:  # largest overlap over the grain radius (integrity check)
        ov = jnp.max(-g["D_n"] / P.radius[:, None], initial=0.0)
        return F, T, jnp.sum(f_w, axis=0), new_state, torque_w, jax.lax.stop_gradient(ov)
    return F, T, jnp.sum(f_w, axis=0), new_state, torque_w


# --- constructors ------------------------------------------------------------------------


def _vector(a, name, dim=None):
    a = np.asarray(a, float).reshape(-1)
    if a.size not in ((2, 3) if dim is None else (dim,)) or not np.all(np.isfinite(a)):
        want = "2 or 3" if dim is None else str(dim)
        raise ValueError(f"{name} must be a finite vector of {want} components, got {a.tolist()}")
    return a


def _unit(a, name, dim):
    a = _vector(a, name, dim)
    n = np.linalg.norm(a)
    if n == 0:
        raise ValueError(f"{name} must be non-zero")
    return a / n


def _positive(x, name, allow_none=True):
    if x is None and allow_none:
        return None
    x = float(x)
    if not (np.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be finite and > 0 (m), got {x}")
    return x


def _make(points, normals, edges, sizes, kind, velocity, dtype):
    points = np.atleast_2d(points)
    W, d = points.shape
    vel = np.zeros((W, d)) if velocity is None else np.broadcast_to(
        _vector(velocity, "velocity", d), (W, d))
    dtype = dtype or jnp.zeros(()).dtype
    f = lambda a: jnp.asarray(np.asarray(a, float).reshape(W, -1), dtype)
    return Walls(f(points), f(normals), f(vel), edge=f(edges), size=f(sizes), kinds=(kind,) * W)


def cylinder_wall(point, axis, radius, inside=True, height=None, thickness=None,
                  velocity=None, dtype=None):
    """A cylinder wall of radius R_c [m] about the axis through ``point`` along ``axis``
    ("cylindre creux", §2.3.5.1; the lateral wall of the shear cells of §3.2 and §4.1).

    ``inside=True``: a container, grains inside (ρ < R_c): the solid is R_c ≤ ρ ≤ R_c + e
    (``thickness`` e [m], default infinite). ``inside=False``: grains outside, the solid is
    R_c − e ≤ ρ ≤ R_c (default e: a solid rod; e < R_c). ``height`` H [m]: None for an
    infinite cylinder (``point`` anywhere on the axis), else the solid spans 0 ≤ z ≤ H above
    ``point`` (the centre of its base): a rod gets flat end faces, a container wall the rims
    and, with e infinite, a flat top and bottom at z = H and 0 outside the rim (a tube of
    finite e is an open pipe). Contacts: the surface (D_n = R_c − ρ − R inside, ρ − R_c − R
    outside, normal ∓ρ̂), the circular edges, the flat faces.
    ``velocity`` (dim,) [m/s]. Stored: kind 'cylinder', point, normal = unit axis,
    size = (ρ_min, ρ_max, z_min, z_max) (see the module docstring).
    """
    p = _vector(point, "point")
    dim = p.size
    a = _unit(axis, "axis", dim)
    Rc = _positive(radius, "radius", allow_none=False)
    H = _positive(height, "height")
    e = _positive(thickness, "thickness")
    if inside:
        rho = (Rc, np.inf if e is None else Rc + e)
    else:
        if e is not None and e >= Rc:
            raise ValueError(f"thickness must be in (0, radius) = (0, {Rc}) m for an outside "
                             f"cylinder (None: a solid rod), got {e}")
        rho = (-np.inf if e is None else Rc - e, Rc)
    z = (-np.inf, np.inf) if H is None else (0.0, H)
    return _make(p, a, np.zeros(dim), [*rho, *z], "cylinder", velocity, dtype)


def shear_box_half(center, radius, height=None, up=True, plate_radius=None, axis=None,
                   velocity=None, dtype=None):
    """One half of a direct shear box (thesis fig. 2.24, §3.2): a flat plate with a circular
    hole of radius R_c [m] centred at ``center`` (on the shear plane), joined to a cylinder of
    the same radius extending ``height`` H [m] (None: infinite) from the plate along +axis
    (``up=True``: the upper half, grains inside the cylinder and below the plate) or −axis
    (``up=False``: the lower half, grains inside the cylinder and on the plate).
    ``axis`` default +Y (the vertical). The plate extends to ``plate_radius`` [m] (None:
    infinite; > R_c).

    The half-box is the solid ring R_c ≤ ρ ≤ R_plate, 0 ≤ ±z ≤ H (z along the axis from
    ``center``): its inner face is the cylinder (fig. 2.24 a: D_n = R_c − ρ − R, n = −ρ̂), its
    face z = 0 the plate (c: D_n = |z| − R, n = ∓â), the edge between them the rim (b: D_n =
    distance to the circle ρ = R_c, z = 0, minus R, n from the rim to the grain); a grain
    beyond the plate's outer edge meets the edge and the outer face ρ = R_plate. The selection
    is exact and D_n continuous across the three cases. In 2D: two L-shaped blocks.
    ``velocity`` (dim,) [m/s]. Stored: kind 'shear_box', point = center, normal = unit axis,
    size = (R_c, R_plate, z_min, z_max) with (z_min, z_max) = (0, H) up, (−H, 0) down.
    """
    c = _vector(center, "center")
    dim = c.size
    a = np.eye(dim)[1] if axis is None else _unit(axis, "axis", dim)
    Rc = _positive(radius, "radius", allow_none=False)
    H = np.inf if height is None else _positive(height, "height")
    Rp = np.inf if plate_radius is None else _positive(plate_radius, "plate_radius")
    if not Rp > Rc:
        raise ValueError(f"plate_radius must exceed radius = {Rc} m, got {Rp}")
    z = (0.0, H) if up else (-H, 0.0)
    return _make(c, a, np.zeros(dim), [Rc, Rp, *z], "shear_box", velocity, dtype)


def _segment_table(a, b, owns_end, t_prev, thickness):
    e = b - a
    L = np.linalg.norm(e, axis=1)
    if np.any(~(L > 0)):
        raise ValueError(f"segments must have a non-zero length; zero for segments "
                         f"{np.nonzero(~(L > 0))[0][:10].tolist()}")
    h = float(thickness)
    if not (np.isfinite(h) and h >= 0):
        raise ValueError(f"thickness must be finite and >= 0 (m), got {thickness}")
    t = e / L[:, None]
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    size = np.column_stack([np.full(len(a), 0.5 * h), owns_end, t_prev])
    return nrm, e, size


def _points2d(pts, name):
    pts = np.asarray(pts, float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2): segment walls are 2D only, "
                         f"got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name} must be finite")
    return pts


def segments(starts, ends, thickness=0.0, velocity=None, dtype=None):
    """Independent 2D segment walls [a_k, b_k] (thesis §2.3.5.1, "segment"): ``starts``,
    ``ends`` (S, 2) [m]. Two-sided: a grain meets the interior (D_n = |(x − a)·ν̂| − h − R,
    n = ±ν̂) from either side, or an end point (D_n = |x − a| − h − R, n from the end to the
    grain); ``thickness`` 2h [m] makes each segment a capsule (guards against tunnelling
    through a thin wall). ``velocity`` (2,) [m/s] for all. Stored: kind 'segment',
    point = a, edge = b − a, normal = unit left normal ν̂, size = (h, 1, 0, 0).
    """
    a, b = _points2d(starts, "starts"), _points2d(ends, "ends")
    if a.shape != b.shape:
        raise ValueError(f"starts and ends must have the same shape, got {a.shape}, {b.shape}")
    nrm, e, size = _segment_table(a, b, np.ones(len(a)), np.zeros((len(a), 2)), thickness)
    return _make(a, nrm, e, size, "segment", velocity, dtype)


def polyline(points, closed=False, thickness=0.0, velocity=None, dtype=None):
    """A 2D polyline wall through ``points`` (P, 2) [m]: P − 1 segments (P if ``closed``),
    as :func:`segments` but each vertex belongs to one segment only (the next one) and
    answers only in its own wedge, beyond the faces of both segments that meet there: a grain
    never gets two contacts from one joint, D_n is continuous round a joint and a grain
    rolling along collinear pieces feels one flat wall. Move a polyline as a whole (one
    driver for all its segments). Stored per segment k: point = p_k, edge = p_{k+1} − p_k,
    normal = left normal, size = (h, 1 for the last segment of an open polyline else 0,
    t_{k−1}) with t_{k−1} the unit direction of the previous segment (0 for the first of an
    open polyline).
    """
    p = _points2d(points, "points")
    if closed and len(p) > 2 and np.array_equal(p[0], p[-1]):
        p = p[:-1]
    if len(p) < (3 if closed else 2):
        raise ValueError(f"a{' closed' if closed else 'n open'} polyline needs at least "
                         f"{3 if closed else 2} distinct points, got {len(p)}")
    a = p
    b = np.roll(p, -1, axis=0)
    if not closed:
        a, b = a[:-1], b[:-1]
    e = b - a
    L = np.linalg.norm(e, axis=1)
    t = e / np.where(L > 0, L, 1.0)[:, None]
    t_prev = np.roll(t, 1, axis=0)
    owns_end = np.zeros(len(a))
    if not closed:
        t_prev[0] = 0.0
        owns_end[-1] = 1.0
    nrm, e, size = _segment_table(a, b, owns_end, t_prev, thickness)
    return _make(a, nrm, e, size, "segment", velocity, dtype)
