"""Drivers of walls and clumps, per body and per translation axis (thesis §2.3.5.1,
tables 2.3 and 2.4).

Position functions prescribe the motion exactly:
  * ``fixed()`` — the axis does not move;
  * ``velocity(v)`` — constant velocity v [m/s];
  * ``cyclic(A, omega, phase=0)`` — x = x0 + A(cos(ωt + φ) − cos φ) [m], v = −Aω sin(ωt + φ);
  * ``after(v, t0)`` — fixed until t0 [s], then constant velocity v (e.g. a trap opening).
Force functions apply a force and let the body move under it, its weight and the reaction
of the grains (velocity Verlet with the grains' step):
  * ``force(F)`` — constant F [N];
  * ``ramp(rate, F_max)`` — F = min(R t, F_max) (R [N/s]).
A force-driven body needs a mass; by default a wall gets n^(2/3) × the mean grain mass
(§2.3.5.1, the rule for a plane on a cube of n grains) and a clump the sum of its grains'.

Usage::

    lid = dj.plane_walls([[0, h, 0]], [[0, -1, 0]])
    lid = dj.drivers.drive(lid, y=dj.drivers.force(-2.0), x="fixed", z="fixed")
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .state import DRIVERS, FORCE_DRIVERS


@dataclasses.dataclass(frozen=True)
class Axis:
    kind: str
    values: tuple = (0.0, 0.0, 0.0)


def fixed():
    return Axis("fixed")


def velocity(v):
    return Axis("velocity", (float(v), 0.0, 0.0))


def cyclic(A, omega, phase=0.0):
    if not float(omega) >= 0:
        raise ValueError(f"cyclic omega must be >= 0 (rad/s), got {omega}")
    return Axis("cyclic", (float(A), float(omega), float(phase)))


def after(v, t0):
    if not float(t0) >= 0:
        raise ValueError(f"after t0 must be >= 0 (s), got {t0}")
    return Axis("after", (float(v), float(t0), 0.0))


def force(F):
    return Axis("force", (float(F), 0.0, 0.0))


def ramp(rate, F_max):
    return Axis("ramp", (float(rate), float(F_max), 0.0))


_AXES = "xyz"


def _axis(spec):
    if isinstance(spec, Axis):
        if spec.kind not in DRIVERS:
            raise ValueError(f"unknown driver {spec.kind!r}; accepted: {list(DRIVERS)}")
        return spec
    if spec in ("fixed", "velocity"):
        return Axis(spec)
    raise ValueError(f"a driver must be dj.drivers.fixed(), velocity(v), cyclic(A, omega, phase), "
                     f"after(v, t0), force(F), ramp(rate, F_max) or 'fixed'/'velocity'; got {spec!r}")


def drive(body, index=None, mass=None, x=None, y=None, z=None):
    """Return ``body`` (:class:`~dem_jax.state.Walls` or :class:`Clumps`) with the drivers of
    bodies ``index`` (default all) set per axis; an axis not given keeps its driver.
    ``mass`` [kg] for force-driven bodies (default: see the module docstring)."""
    W, d = body.point.shape
    idx = range(W) if index is None else np.atleast_1d(index).tolist()
    specs = {a: s for a, s in zip(_AXES[:d], (x, y, z)[:d]) if s is not None}
    drivers = [list(dr) for dr in body.drivers]
    dv = np.array(body.drive, float)
    vel = np.array(body.velocity, float)
    for k in idx:
        if not 0 <= k < W:
            raise ValueError(f"index {k} out of range for {W} bodies")
        for a, spec in specs.items():
            ax = _AXES.index(a)
            s = _axis(spec)
            drivers[k][ax] = s.kind
            dv[k, ax] = s.values
            if s.kind == "velocity" and isinstance(spec, Axis):
                vel[k, ax] = s.values[0]
            elif s.kind in ("fixed", "cyclic", "after"):
                vel[k, ax] = -s.values[0] * s.values[1] * np.sin(s.values[2]) if s.kind == "cyclic" else 0.0
            elif s.kind in FORCE_DRIVERS:
                pass  # keeps its initial velocity
    m = np.array(body.mass, float)
    if mass is not None:
        if not np.all(np.asarray(mass, float) > 0):
            raise ValueError(f"mass must be > 0 (kg), got {mass}")
        m[list(idx)] = mass
    dt = jnp.asarray(body.point).dtype
    return dataclasses.replace(body, drivers=tuple(tuple(dr) for dr in drivers),
                               drive=jnp.asarray(dv, dt), velocity=jnp.asarray(vel, dt),
                               mass=jnp.asarray(m, dt))


def has_force_axes(body) -> bool:
    return any(a in FORCE_DRIVERS for dr in body.drivers for a in dr)


# --- engine ----------------------------------------------------------------------------


def _columns(body, kinds):
    """(W, dim) bool mask of the axes whose driver is in ``kinds``."""
    return np.array([[a in kinds for a in dr] for dr in body.drivers], bool).reshape(
        body.point.shape)


def first_half(body, t_new, dt):
    """Positions at t + dt and the velocities used for the forces of the step.

    Position-driven axes get their exact x(t+dt), v(t+dt); force-driven axes the Verlet
    update x + v dt + a dt²/2, v + a dt/2. Only the driver kinds present are traced."""
    present = {a for dr in body.drivers for a in dr}
    x, v = body.point, body.velocity
    D = body.drive
    if "velocity" in present:
        m = _columns(body, ("velocity",))
        x = jnp.where(m, x + v * dt, x)
    if "fixed" in present:
        m = _columns(body, ("fixed",))
        v = jnp.where(m, 0.0, v)
    if "cyclic" in present:
        m = _columns(body, ("cyclic",))
        A, w, ph = D[..., 0], D[..., 1], D[..., 2]
        xc = body.origin + A * (jnp.cos(w * t_new + ph) - jnp.cos(ph))
        x = jnp.where(m, xc, x)
        v = jnp.where(m, -A * w * jnp.sin(w * t_new + ph), v)
    if "after" in present:
        m = _columns(body, ("after",))
        va, t0 = D[..., 0], D[..., 1]
        on = t_new > t0
        x = jnp.where(m, body.origin + jnp.where(on, va * (t_new - t0), 0.0), x)
        v = jnp.where(m, jnp.where(on, va, 0.0), v)
    if present & set(FORCE_DRIVERS):
        m = _columns(body, FORCE_DRIVERS)
        a = body.accel
        x = jnp.where(m, x + v * dt + 0.5 * a * dt * dt, x)
        v = jnp.where(m, v + 0.5 * a * dt, v)
    return dataclasses.replace(body, point=x, velocity=v)


def applied_force(body, t):
    """(W, dim) force of the force drivers at time t [N] (0 on other axes)."""
    present = {a for dr in body.drivers for a in dr}
    F = jnp.zeros_like(body.point)
    D = body.drive
    if "force" in present:
        F = jnp.where(_columns(body, ("force",)), D[..., 0], F)
    if "ramp" in present:
        F = jnp.where(_columns(body, ("ramp",)), jnp.minimum(D[..., 0] * t, D[..., 1]), F)
    return F


def acceleration(body, reaction, gravity, t):
    """Force-driven axes: a = (F_applied(t) + reaction)/m + g (0 on the other axes).
    ``reaction`` (W, dim): force of the grains on each body [N]."""
    m = _columns(body, FORCE_DRIVERS)
    a = (applied_force(body, t) + reaction) / body.mass[:, None] + gravity[None, :]
    return jnp.where(m, a, 0.0)


def second_half(body, reaction, gravity, t_new, dt):
    """Force-driven axes: new acceleration and v(t+dt) = v(t+dt/2) + a dt/2."""
    if not has_force_axes(body):
        return body
    m = _columns(body, FORCE_DRIVERS)
    a = acceleration(body, reaction, gravity, t_new)
    return dataclasses.replace(body, accel=a, velocity=jnp.where(m, body.velocity + 0.5 * a * dt,
                                                                   body.velocity))


def with_acceleration(body, reaction, gravity, t):
    """``body`` with the acceleration of its force-driven axes at the current forces."""
    if not has_force_axes(body):
        return body
    return dataclasses.replace(body, accel=acceleration(body, reaction, gravity, t))


def default_masses(body, particles):
    """Force-driven bodies without a mass get n^(2/3) × the mean grain mass (§2.3.5.1)."""
    if not has_force_axes(body):
        return body
    m = np.asarray(body.mass, float)
    auto = float(particles.n) ** (2.0 / 3.0) * float(np.mean(np.asarray(particles.mass)))
    return dataclasses.replace(body, mass=jnp.asarray(np.where(m > 0, m, auto), body.point.dtype))
