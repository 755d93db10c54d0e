"""Wall constructors: cylinders, shear-box halves, 2D segments and polylines (planes and
boxes: :func:`dem_jax.plane_walls`, :func:`dem_jax.box_walls`)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..state import Walls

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
