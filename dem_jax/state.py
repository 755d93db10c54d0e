"""State pytrees: particles, walls, simulation state (DESIGN §3).

All leaves are arrays (traced); shapes are fixed for a compiled model. Units: SI.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

_register = jax.tree_util.register_dataclass


@_register
@dataclasses.dataclass
class Particles:
    """N grains. x, v, a: (N, dim) [m, m/s, m/s²]; w, dw: angular velocity and acceleration,
    (N, 3) in 3D and (N, 1) (about Z) in 2D [rad/s, rad/s²]; radius, mass [kg] (true mass,
    without the mass factor), inertia [kg·m²] (N,); species (N,) int; blocked (N,) bool
    (a blocked grain keeps its velocity: zero for a fixed grain, or a prescribed one);
    q: (N, 4) unit quaternions (w, x, y, z), or None when no law or output needs it.
    """

    x: jax.Array
    v: jax.Array
    w: jax.Array
    a: jax.Array
    dw: jax.Array
    radius: jax.Array
    mass: jax.Array
    inertia: jax.Array
    species: jax.Array
    blocked: jax.Array
    q: Any = None

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]


WALL_KINDS = ("plane", "cylinder", "shear_box", "segment")
POSITION_DRIVERS = ("fixed", "velocity", "cyclic", "after")
FORCE_DRIVERS = ("force", "ramp")
DRIVERS = POSITION_DRIVERS + FORCE_DRIVERS


@_register
@dataclasses.dataclass
class Walls:
    """W rigid walls (thesis §2.3.5.1): frictional contact with the grains only.

    Geometry (per wall; the meaning of the arrays depends on its ``kind``, see
    :mod:`dem_jax.walls`): point (W, dim) [m] the reference point, which moves with the
    wall; normal (W, dim) a unit vector (plane normal towards the grains, cylinder axis, ...);
    edge (W, dim) [m] a second vector (segment: end − start); size (W, 4) scalar shape
    parameters [m] (radii, heights; unused entries 0).
    Motion (per wall and per translation axis, walls never rotate): ``drivers[w][a]`` is the
    static kind of axis a of wall w — position functions 'fixed', 'velocity' (constant
    ``velocity``), 'cyclic' (x = x0 + A cos(ωt + φ) − A cos φ, table 2.3), 'after' (fixed
    until t0, then constant velocity), or force functions 'force' (constant F) and 'ramp'
    (F = min(R t, F_max), table 2.4) under which the wall of ``mass`` [kg] moves with the
    grains' reaction, the applied force and its weight. drive (W, dim, 3): the driver's
    values per axis — velocity: unused (``velocity`` is used); cyclic: (A [m], ω [rad/s],
    φ [rad]); after: (v [m/s], t0 [s], –); force: (F [N], –, –); ramp: (R [N/s], F_max [N], –).
    origin (W, dim): reference point at t = 0 (position drivers); accel (W, dim) [m/s²].
    kinds, drivers: static (part of the compiled trace); only the kinds present in a scene
    appear in its trace.
    """

    point: jax.Array
    normal: jax.Array
    velocity: jax.Array
    edge: Any = None
    size: Any = None
    origin: Any = None
    accel: Any = None
    drive: Any = None
    mass: Any = None
    kinds: tuple = dataclasses.field(default=(), metadata=dict(static=True))
    drivers: tuple = dataclasses.field(default=(), metadata=dict(static=True))

    def __post_init__(self):
        # Fill the optional fields when a user builds Walls(point, normal, velocity). Pytree
        # unflattening passes every field, so this is skipped there (leaves may be tracers
        # or placeholders).
        opt = (self.edge, self.size, self.origin, self.accel, self.drive, self.mass)
        if all(o is not None for o in opt) or not hasattr(self.point, "shape"):
            return
        W, d = self.point.shape
        dt = self.point.dtype
        self.edge = jnp.zeros((W, d), dt) if self.edge is None else self.edge
        self.size = jnp.zeros((W, 4), dt) if self.size is None else self.size
        self.origin = self.point if self.origin is None else self.origin
        self.accel = jnp.zeros((W, d), dt) if self.accel is None else self.accel
        self.drive = jnp.zeros((W, d, 3), dt) if self.drive is None else self.drive
        self.mass = jnp.zeros((W,), dt) if self.mass is None else self.mass  # 0: automatic
        if not self.kinds:
            self.kinds = ("plane",) * W
        if not self.drivers:
            self.drivers = (("velocity",) * d,) * W
        if len(self.kinds) != W or len(self.drivers) != W:
            raise ValueError(f"walls: {W} walls but {len(self.kinds)} kinds and "
                             f"{len(self.drivers)} driver entries")
        for k in self.kinds:
            if k not in WALL_KINDS:
                raise ValueError(f"unknown wall kind {k!r}; accepted: {list(WALL_KINDS)}")
        for dr in self.drivers:
            if len(dr) != d or any(a not in DRIVERS for a in dr):
                raise ValueError(f"wall drivers must give one of {list(DRIVERS)} per axis "
                                 f"({d} axes), got {dr!r}")

    @property
    def n(self) -> int:
        return self.point.shape[0]

    @property
    def dim(self) -> int:
        return self.point.shape[1]

    def __add__(self, other):
        """Concatenate two wall sets (kinds and drivers follow)."""
        if not isinstance(other, Walls):
            return NotImplemented
        cat = lambda a, b: jnp.concatenate([jnp.asarray(a), jnp.asarray(b)])
        return Walls(cat(self.point, other.point), cat(self.normal, other.normal),
                     cat(self.velocity, other.velocity), cat(self.edge, other.edge),
                     cat(self.size, other.size), cat(self.origin, other.origin),
                     cat(self.accel, other.accel), cat(self.drive, other.drive),
                     cat(self.mass, other.mass), self.kinds + other.kinds,
                     self.drivers + other.drivers)


PlaneWalls = Walls  # the name of the first release (plane walls only)


@_register
@dataclasses.dataclass
class Clumps:
    """K rigid clumps of grains, each moving as one driven body (translation only: a clump
    does not rotate), e.g. the track shoe of fig. 4.24.

    point (K, dim) [m] reference point (the members' centre of mass at creation), velocity,
    accel, origin, drive (K, dim, 3), mass (K,) [kg] and ``drivers`` (static) as for
    :class:`Walls`; member (N,) int32: the clump of each grain (−1: none); offset (N, dim)
    [m]: member position relative to its clump's point. Members are blocked grains whose
    position and velocity follow the clump.
    """

    point: jax.Array
    velocity: jax.Array
    origin: jax.Array
    accel: jax.Array
    drive: jax.Array
    mass: jax.Array
    member: jax.Array
    offset: jax.Array
    drivers: tuple = dataclasses.field(default=(), metadata=dict(static=True))

    @property
    def n(self) -> int:
        return self.point.shape[0]


def make_clumps(particles, groups, dtype=None):
    """Group grains into rigid clumps. ``groups``: a list of K index arrays (disjoint).
    Returns (particles with the members blocked, :class:`Clumps` with every axis
    'velocity'-driven at velocity 0; set drivers with :func:`dem_jax.drivers.drive`)."""
    N, d = particles.x.shape
    dtype = dtype or particles.x.dtype
    member = np.full(N, -1, np.int32)
    x = np.asarray(particles.x, float)
    m = np.asarray(particles.mass, float)
    pts, mass = [], []
    for k, g in enumerate(groups):
        g = np.atleast_1d(np.asarray(g, int))
        if g.size == 0 or g.min() < 0 or g.max() >= N:
            raise ValueError(f"clump {k}: grain indices must be in [0, {N}), got {g.tolist()[:10]}")
        if np.any(member[g] >= 0):
            raise ValueError(f"clump {k} shares grains with another clump")
        member[g] = k
        mass.append(m[g].sum())
        pts.append((m[g, None] * x[g]).sum(0) / m[g].sum())
    K = len(groups)
    if K == 0:
        raise ValueError("groups must hold at least one clump")
    pts = np.array(pts)
    offset = np.where(member[:, None] >= 0, x - pts[np.maximum(member, 0)], 0.0)
    f = lambda a: jnp.asarray(a, dtype)
    cl = Clumps(point=f(pts), velocity=f(np.zeros((K, d))), origin=f(pts),
                accel=f(np.zeros((K, d))), drive=f(np.zeros((K, d, 3))), mass=f(mass),
                member=jnp.asarray(member), offset=f(offset), drivers=(("velocity",) * d,) * K)
    P = dataclasses.replace(particles, blocked=jnp.asarray(np.asarray(particles.blocked) | (member >= 0)),
                            v=jnp.where(jnp.asarray(member >= 0)[:, None], 0.0, particles.v))
    return P, cl


@_register
@dataclasses.dataclass
class SimState:
    """Everything that evolves.

    nbrs: jax-md neighbour list (OrderedSparse: each unordered pair once, i < j, padded
    with N); pair: per-pair law state aligned with nbrs.idx columns (dict name -> (C, ...));
    wall_pair: per-(grain, wall) law state (dict name -> (N, W, ...));
    pair_out: last pair results (F_n (C,), force on i (C, dim)); wall_force (W, dim): force
    of the grains on each wall [N]; t [s] (summed with Kahan compensation t_err, so float32
    runs of millions of steps keep an exact clock); step; since_rebuild; n_rebuilds;
    bad_step: first step at which a non-finite value appeared (−1: none);
    liquid: per-grain liquid state of the model's liquid model ({} when dry): ``reserve``
    (N,) [m³] and ``discarded`` [m³] (see :mod:`dem_jax.liquid`); wall_torque (W, 3 or 1):
    moment of the grains' forces on each wall about its reference point [N·m];
    clumps: :class:`Clumps` or None; clump_force (K, dim): resultant force of the grains
    (and walls) on each clump [N]; alarm (2,) int32: first step at which two grains
    overlapped by more than the smaller radius, and first step at which a grain moved more
    than half its radius in one step (contacts can be missed), −1: none (None: unchecked).
    """

    particles: Particles
    walls: PlaneWalls
    nbrs: Any
    pair: dict
    wall_pair: dict
    pair_out: dict
    wall_force: jax.Array
    t: jax.Array
    t_err: jax.Array
    step: jax.Array
    since_rebuild: jax.Array
    n_rebuilds: jax.Array
    bad_step: jax.Array
    liquid: dict = dataclasses.field(default_factory=dict)
    wall_torque: Any = None
    clumps: Any = None
    clump_force: Any = None
    alarm: Any = None


def _as(a, dtype, shape, name):
    a = np.asarray(a, dtype=float if dtype is None else dtype)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _indices(a, N, name):
    """(N,) int32 from a scalar or (N,) of whole numbers (0.7 is refused, not truncated)."""
    a = np.asarray(a)
    if a.shape not in ((), (N,)):
        raise ValueError(f"{name} must be a scalar or have shape ({N},), got {a.shape}")
    if a.dtype == bool or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must hold integer indices, got dtype {a.dtype}")
    if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
        bad = np.nonzero(np.broadcast_to(~np.isfinite(a) | (a != np.round(a)), (N,)))[0]
        raise ValueError(f"{name} must hold integer indices; not integers for particles "
                         f"{bad[:10].tolist()} (e.g. {np.broadcast_to(a, (N,))[bad[0]]})")
    return np.broadcast_to(a, (N,)).astype(np.int32)


def make_particles(positions, radius, density=None, mass=None, velocity=None,
                   angular_velocity=None, species=None, blocked=None, disk_length=1.0,
                   orientation=None, dtype=None):
    """Build :class:`Particles` from arrays, with validation.

    positions (N, dim) [m], dim 2 or 3; radius scalar or (N,) [m]; exactly one of
    ``density`` [kg/m³] (scalar or (N,)) or ``mass`` [kg]. In 2D grains are disks of
    length ``disk_length`` [m] (thesis convention: unit-length cylinders, m = ρπR²L,
    I = mR²/2); in 3D spheres (m = ρ 4πR³/3, I = 2mR²/5).
    ``orientation``: optional (N, 4) quaternions; pass ``True`` for identity quaternions.
    ``dtype``: the run's precision; by default float32 for float32 ``positions`` (also with
    x64 enabled), else JAX's default float.
    """
    dtype = dtype or (jnp.float32 if getattr(positions, "dtype", None) == np.float32
                      else jnp.zeros(()).dtype)
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[1] not in (2, 3):
        raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {x.shape}")
    N, dim = x.shape
    if N == 0:
        raise ValueError("positions must hold at least one particle")
    if not np.all(np.isfinite(x)):
        bad = np.nonzero(~np.all(np.isfinite(x), axis=1))[0]
        raise ValueError(f"positions must be finite; non-finite for particles {bad[:10].tolist()}")
    R = np.asarray(radius, dtype=float)
    if R.shape not in ((), (N,)):
        raise ValueError(f"radius must be a scalar or have shape ({N},) (one per position), "
                         f"got shape {R.shape}")
    R = np.broadcast_to(R, (N,)).copy()
    if not np.all(np.isfinite(R) & (R > 0)):
        raise ValueError(f"radius must be finite and > 0 (m); bad for particles {np.nonzero(~(R > 0))[0][:10].tolist()}")
    if (density is None) == (mass is None):
        raise ValueError("give exactly one of density (kg/m^3) or mass (kg)")
    if mass is None:
        rho = np.asarray(density, dtype=float)
        if rho.shape not in ((), (N,)):
            raise ValueError(f"density must be a scalar or have shape ({N},), got {rho.shape}")
        rho = np.broadcast_to(rho, (N,))
        if not np.all(np.isfinite(rho) & (rho > 0)):
            raise ValueError("density must be finite and > 0 (kg/m^3)")
        vol = np.pi * R**2 * disk_length if dim == 2 else 4.0 / 3.0 * np.pi * R**3
        m = rho * vol
    else:
        m = np.asarray(mass, dtype=float)
        if m.shape not in ((), (N,)):
            raise ValueError(f"mass must be a scalar or have shape ({N},), got {m.shape}")
        m = np.broadcast_to(m, (N,)).copy()
        if not np.all(np.isfinite(m) & (m > 0)):
            raise ValueError("mass must be finite and > 0 (kg)")
    inertia = (0.5 if dim == 2 else 0.4) * m * R**2
    rdim = 1 if dim == 2 else 3
    v = np.zeros((N, dim)) if velocity is None else _as(velocity, None, (N, dim), "velocity")
    w = np.zeros((N, rdim)) if angular_velocity is None else np.asarray(angular_velocity, float).reshape(N, -1)
    if w.shape != (N, rdim):
        raise ValueError(f"angular_velocity must have shape ({N}, {rdim}) for dim={dim}, got {w.shape}")
    for name, arr in (("velocity", v), ("angular_velocity", w)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    sp = np.zeros(N, np.int32) if species is None else _indices(species, N, "species")
    if np.any(sp < 0):
        raise ValueError("species indices must be >= 0")
    if blocked is None:
        bl = np.zeros(N, bool)
    else:
        bl = np.asarray(blocked)
        if bl.shape not in ((), (N,)):
            raise ValueError(f"blocked must be a bool or have shape ({N},), got {bl.shape}")
        bl = np.broadcast_to(bl.astype(bool), (N,))
    q = None
    if orientation is True:
        q = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
    elif orientation is not None:
        q = _as(orientation, None, (N, 4), "orientation")
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
    f = lambda a: jnp.asarray(a, dtype)
    return Particles(
        x=f(x), v=f(v), w=f(w), a=f(np.zeros((N, dim))), dw=f(np.zeros((N, rdim))),
        radius=f(R), mass=f(m), inertia=f(inertia), species=jnp.asarray(sp),
        blocked=jnp.asarray(bl), q=None if q is None else f(q),
    )


def plane_walls(points, normals, velocities=None, dtype=None):
    """Plane walls (lines in 2D): a point [m], a normal pointing to the grains (normalised
    here), an optional prescribed velocity [m/s]. Arrays of shape (W, dim)."""
    dtype = dtype or jnp.zeros(()).dtype
    p = np.atleast_2d(np.asarray(points, float))
    nrm = np.atleast_2d(np.asarray(normals, float))
    if p.shape != nrm.shape:
        raise ValueError(f"wall points and normals must have the same shape, got {p.shape}, {nrm.shape}")
    ln = np.linalg.norm(nrm, axis=1)
    if np.any(ln == 0) or not np.all(np.isfinite(nrm)):
        raise ValueError("wall normals must be finite and non-zero")
    v = np.zeros_like(p) if velocities is None else np.asarray(velocities, float).reshape(p.shape)
    return PlaneWalls(jnp.asarray(p, dtype), jnp.asarray(nrm / ln[:, None], dtype), jnp.asarray(v, dtype))


def box_walls(lo, hi, open_top=True, dtype=None):
    """The walls of an axis-aligned box [lo, hi] (Y vertical): 2·dim planes, or one fewer
    with an open top (the face y = hi[1] is omitted)."""
    lo, hi = np.asarray(lo, float).ravel(), np.asarray(hi, float).ravel()
    if lo.size not in (2, 3) or hi.size != lo.size:
        raise ValueError(f"box_walls: lo and hi must both have 2 (2D) or 3 (3D) entries, got "
                         f"{lo.tolist()} and {hi.tolist()}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise ValueError(f"box_walls: need finite lo < hi on every axis (m), got lo={lo.tolist()}, "
                         f"hi={hi.tolist()}")
    dim = lo.size
    pts, nrm = [], []
    for ax in range(dim):
        e = np.eye(dim)[ax]
        pts.append(lo.copy()); nrm.append(e)
        if not (open_top and ax == 1):
            pts.append(hi.copy()); nrm.append(-e)
    return plane_walls(np.array(pts), np.array(nrm), dtype=dtype)


def float_dtypes(tree, dtype, name):
    """Names of the floating-point leaves of ``tree`` not in ``dtype`` (prefixed ``name``)."""
    return [name + jax.tree_util.keystr(k) + f" ({a.dtype})"
            for k, a in jax.tree_util.tree_flatten_with_path(tree)[0]
            if hasattr(a, "dtype") and jnp.issubdtype(a.dtype, jnp.floating) and a.dtype != dtype]


def no_walls(dim, dtype=None):
    dtype = dtype or jnp.zeros(()).dtype
    z = jnp.zeros((0, dim), dtype)
    return PlaneWalls(z, z, z)
