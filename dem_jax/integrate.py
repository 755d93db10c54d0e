"""Velocity-Verlet integration (thesis §2.3.2, eqs. 2.30–2.37) and rollouts.

One step, ``step(model, params, state) -> state``, is a column of named stages, each
f(model, params, state, work...) -> a small NamedTuple, the same names and order as the
native kernel's per-step loop (native/engine.cc):
  drift          x(t+dt) = x + v dt + a dt²/2; v(t+dt/2) = v + a dt/2; ω(t+dt/2) = ω + ω̇ dt/2
                 (eqs. 2.30–2.32); quaternions by the exact rotation of ω(t+dt/2) dt; clump
                 members follow their clump; periodic wrap; walls' drivers, first half.
  update_list    neighbour update; the pair state is remapped by pair key after a rebuild.
  pair_geometry  per pair D_n, n, v_rel, ... and the mixed parameters.
  pair_laws      the laws (vmapped) → forces, moments, new pair state.
  scatter        sums onto the grains.
  wall_contacts  the same laws with wall geometry; walls' loads.
  bodies         walls' and clumps' drivers, second half.
  kick           a = (F + m g)/(κ_m m), ω̇ = M/(κ_m I) (eqs. 2.33–2.35), blocked grains keep
                 their velocity; v(t+dt) = v(t+dt/2) + a dt/2 (eqs. 2.36–2.37).
  checks         first non-finite step, integrity alarms.
``rollout`` nests two ``lax.scan`` (frames × steps), the inner chunk under
``jax.checkpoint`` so that gradients through long runs keep bounded memory.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import drivers, liquid, neighbor
from .laws.geometry import pair_geometry as _pair_geometry
from .laws.geometry import vdot
from .params import pair_params
from .state import SimState, float_dtypes
from .walls import wall_forces


def _zeros_spec(spec, lead, dtype):
    return {k: jnp.zeros(lead + tuple(shape), dtype) for k, shape in spec.items()}


# --- one step as named stages -------------------------------------------------------------
# Each stage is f(model, params, state, work...) -> a small named result; step() below reads
# as the column of them, in the order of the native kernel's per-step loop (engine.cc):
# drift, update_list, pair_geometry, pair_laws, scatter, wall_contacts, bodies, kick, checks.


class Drift(NamedTuple):
    """drift: positions at t+dt, half-step velocities, the clock and the driven bodies'
    first half (eqs. 2.30–2.32)."""
    x: jax.Array  # x(t+dt), wrapped (clump members placed)
    v: jax.Array  # v(t+dt/2)
    w: jax.Array  # ω(t+dt/2)
    q: jax.Array | None  # orientations at t+dt
    hop: jax.Array  # this step's displacement (tunnelling check)
    t: jax.Array  # t+dt (Kahan sum)
    y: jax.Array  # the Kahan increment (for t_err)
    walls: object
    clumps: object


class ListUpdate(NamedTuple):
    """update_list: the neighbour list at x(t+dt), the pair state remapped by pair key."""
    nbrs: object
    pair: dict
    rebuilt: jax.Array
    released: jax.Array  # liquid of the bridges dropped from the list


class Kinematics(NamedTuple):
    """What the force stages read: positions, velocities, the grains and the list."""
    x: jax.Array
    v: jax.Array
    w: jax.Array
    P: object  # the particles (x replaced)
    m_in: jax.Array  # κ_m m, the inertial mass
    nbrs: object
    walls: object
    a: jax.Array | None = None  # a(t), the dashpot's velocity predictor (damped models)


class PairGeometry(NamedTuple):
    """pair_geometry: per listed pair, the geometry dict of laws.geometry.pair_geometry
    (D_n, n, v_rel, ...), the mixed parameters, and the padding mask."""
    g: dict
    p: dict
    valid: jax.Array
    R_min: jax.Array  # min(R_i, R_j)


class PairLaws(NamedTuple):
    """pair_laws: per pair the laws' outputs (force on i, F_n, moments) and the new pair
    state."""
    out: dict
    pair: dict


class Sums(NamedTuple):
    """scatter / wall_contacts: force and moment on each grain, the largest overlap over
    the smaller radius; with walls also the walls' loads and state."""
    F: jax.Array
    T: jax.Array | None
    overlap: jax.Array
    wall_force: jax.Array | None = None
    wall_torque: jax.Array | None = None
    wall_pair: dict | None = None


class Kick(NamedTuple):
    """kick: a, ω̇ at t+dt and v(t+dt), ω(t+dt) (eqs. 2.33–2.37)."""
    a: jax.Array
    dw: jax.Array
    v: jax.Array
    w: jax.Array


class Bodies(NamedTuple):
    """bodies: walls and clumps after their drivers' second half."""
    walls: object
    clumps: object
    clump_force: jax.Array | None


class Checks(NamedTuple):
    """checks: first non-finite step, integrity alarms."""
    bad_step: jax.Array
    alarm: jax.Array | None


def drift(model, params, state) -> Drift:
    """x(t+dt) = x + v dt + a dt²/2; v(t+dt/2) = v + a dt/2; ω(t+dt/2) = ω + ω̇ dt/2
    (eqs. 2.30–2.32); quaternions by the exact rotation of ω(t+dt/2) dt; clump members follow
    their clump; periodic wrap; walls move (drivers' first half)."""
    dt = params.dt
    P = state.particles
    x = P.x + P.v * dt + 0.5 * P.a * dt * dt
    hop = x - P.x
    v_half = P.v + 0.5 * P.a * dt
    w_half = P.w + 0.5 * P.dw * dt
    q = P.q
    if model.orientation and q is not None:
        q = _quat_step(q, w_half, dt)
    y = dt - state.t_err  # Kahan summation of the clock
    t_new = state.t + y
    clumps = state.clumps
    if clumps is not None:
        clumps = drivers.first_half(clumps, t_new, dt)
        x, v_half = _clump_members(clumps, x, v_half)
    x = model.space.wrap(x)
    walls = state.walls
    if model.n_walls:
        walls = drivers.first_half(walls, t_new, dt)
    return Drift(x, v_half, w_half, q, hop, t_new, y, walls, clumps)


def update_list(model, params, state, d: Drift) -> ListUpdate:
    """Neighbour update at x(t+dt) (thesis §2.3.7.1); the pair state follows its pair key
    when the list was rebuilt."""
    nbrs, pstate, rebuilt, released = neighbor.update(model, state.nbrs, d.x, state.pair,
                                                      state.since_rebuild,
                                                      state.particles.radius)
    return ListUpdate(nbrs, pstate, rebuilt, released)


def kinematics(model, params, P, x, v, w, nbrs, walls, a=None) -> Kinematics:
    P = dataclasses.replace(P, x=x)
    return Kinematics(x, v, w, P, params.mass_factor * P.mass, nbrs, walls, a)


def predictor_acceleration(model, state):
    """a(t) for the dashpot's end-of-step velocity v(t+dt/2) + a(t) dt/2 (laws/damping.py
    viscous): the grains' accelerations of the previous step (0 for blocked grains), a clump
    member's that of its clump; None for undamped models."""
    if model.laws.damping is None:
        return None
    a = state.particles.a
    cl = state.clumps
    if cl is not None:
        mem = cl.member >= 0
        a = jnp.where(mem[:, None], cl.accel[jnp.maximum(cl.member, 0)], a)
    return a


def pair_geometry(model, params, state, k: Kinematics) -> PairGeometry:
    """Geometry (laws/geometry.py) and mixed parameters of every listed pair."""
    laws = model.laws
    P, v, w, m_in = k.P, k.v, k.w, k.m_in
    N = P.n
    i, j = k.nbrs.idx[0], k.nbrs.idx[1]
    valid = i < N
    ic, jc = jnp.where(valid, i, 0), jnp.where(valid, j, 0)
    # One row gather per side of a packed [x, v, w, R, m] table: far cheaper on CPU than
    # ten separate gathers.
    d, r = P.x.shape[1], w.shape[1]
    acc = [] if k.a is None else [k.a]
    table = jnp.concatenate([P.x, v, w, P.radius[:, None], m_in[:, None], *acc], axis=1)
    ti, tj = table[ic], table[jc]
    cut = np.cumsum([0, d, d, r, 1, 1] + [d] * len(acc))
    xi_, vi_, wi_, Ri_, mi_, *ai_ = (ti[:, a:b] for a, b in zip(cut[:-1], cut[1:]))
    xj_, vj_, wj_, Rj_, mj_, *aj_ = (tj[:, a:b] for a, b in zip(cut[:-1], cut[1:]))
    dr = model.space.displacement(xi_, xj_)
    # Padding pairs get a harmless geometry (far apart) so no law sees 0/0.
    dr = jnp.where(valid[:, None], dr, jnp.ones_like(dr) * (10.0 * model.cutoff + 1.0))
    g = jax.vmap(_pair_geometry)(dr, Ri_[:, 0], Rj_[:, 0], vi_, vj_, wi_, wj_, mi_[:, 0],
                                 mj_[:, 0], *ai_, *aj_)
    if laws.needs_orientation:  # e.g. solid joints follow the grains' orientations
        g = dict(g, q_i=P.q[ic], q_j=P.q[jc])
    p = pair_params(laws.required_params(), params.species, P.species[ic], P.species[jc])
    # Stage boundaries: without them XLA:CPU re-computes the geometry inside many consumer
    # fusions (measured 3x slower at 60k pairs).
    g, p = jax.lax.optimization_barrier((g, p))
    return PairGeometry(g, p, valid, jnp.minimum(Ri_[:, 0], Rj_[:, 0]))


def pair_laws(model, params, state, geo: PairGeometry, pair_state) -> PairLaws:
    """The contact laws of every pair (vmapped laws.evaluate, fixed order of laws/model.py).
    Padding pairs sit far apart: every law returns zero force, moment and state for them."""
    out, new_state = jax.vmap(model.laws.evaluate, in_axes=(0, 0, 0, None))(
        geo.g, geo.p, pair_state, params.dt)
    out, new_state = jax.lax.optimization_barrier((out, new_state))
    return PairLaws(out, new_state)


def scatter(model, params, state, k: Kinematics, geo: PairGeometry, lw: PairLaws) -> Sums:
    """Sum the pair forces (and moments) onto the grains (padding index N dropped)."""
    N = k.P.n
    i, j = k.nbrs.idx[0], k.nbrs.idx[1]
    out = lw.out
    f = out["force"]
    T = None
    if model.laws.has_torque:
        # one scatter per side for force and moment together
        d = f.shape[1]
        acc = jnp.zeros((N, d + out["torque_i"].shape[1]), f.dtype)
        acc = acc.at[i].add(jnp.concatenate([f, out["torque_i"]], 1), mode="drop")
        acc = acc.at[j].add(jnp.concatenate([-f, out["torque_j"]], 1), mode="drop")
        F, T = acc[:, :d], acc[:, d:]
    else:
        F = jnp.zeros((N, f.shape[1]), f.dtype).at[i].add(f, mode="drop").at[j].add(-f, mode="drop")
    ov = jnp.max(jnp.where(geo.valid, -geo.g["D_n"] / geo.R_min, 0.0), initial=0.0)
    return Sums(F, T, jax.lax.stop_gradient(ov))


def wall_contacts(model, params, state, k: Kinematics, sums: Sums) -> Sums:
    """Grain–wall contacts (the same laws with wall geometry) added to the grains' sums; the
    walls' loads and moments."""
    dim = model.dim
    x, w = k.x, k.w
    if not model.n_walls:
        return sums._replace(wall_force=jnp.zeros((0, dim), x.dtype),
                             wall_torque=jnp.zeros((0, w.shape[1] if dim == 3 else 1), x.dtype),
                             wall_pair=state.wall_pair)
    Fw, Tw, wall_force, wstate, wall_torque, ov_w = wall_forces(
        model, params, k.P, k.walls, k.m_in, k.v, w, state.wall_pair, with_overlap=True, a=k.a)
    T = sums.T + Tw if sums.T is not None else None
    return Sums(sums.F + Fw, T, jnp.maximum(sums.overlap, ov_w), wall_force, wall_torque,
                wstate)


def bodies(model, params, state, d: Drift, sums: Sums) -> Bodies:
    """Driven walls and clumps: their drivers' second half from the loads at t+dt."""
    walls, clumps, clump_force = d.walls, d.clumps, state.clump_force
    if model.n_walls:
        walls = drivers.second_half(walls, sums.wall_force, params.gravity, d.t, params.dt)
    if clumps is not None:
        clump_force = _clump_reaction(clumps, sums.F)
        clumps = drivers.second_half(clumps, clump_force, params.gravity, d.t, params.dt)
    return Bodies(walls, clumps, clump_force)


def accelerations(model, params, state, k: Kinematics, sums: Sums):
    """a = (F + m g)/(κ_m m), ω̇ = M/(κ_m I) (eqs. 2.33–2.35); blocked grains: 0."""
    P = k.P
    a = (sums.F + P.mass[:, None] * params.gravity) / k.m_in[:, None]
    free = ~P.blocked[:, None]
    a = jnp.where(free, a, 0.0)
    if sums.T is None:
        dw = jnp.zeros_like(k.w)
    else:
        dw = jnp.where(free, sums.T / (params.mass_factor * P.inertia)[:, None], 0.0)
    return a, dw


def kick(model, params, state, k: Kinematics, sums: Sums, b: Bodies | None = None) -> Kick:
    """v(t+dt) = v(t+dt/2) + a dt/2, ω likewise (eqs. 2.36–2.37); clump members take their
    clump's velocity."""
    a, dw = accelerations(model, params, state, k, sums)
    v = k.v + 0.5 * a * params.dt
    w = k.w + 0.5 * dw * params.dt
    if b is not None and b.clumps is not None:
        _, v = _clump_members(b.clumps, k.x, v)
    return Kick(a, dw, v, w)


def checks(model, params, state, d: Drift, kk: Kick, sums: Sums) -> Checks:
    """First step with non-finite positions or velocities; alarms [overlap > min radius,
    a hop > R/2 in one step] (first steps)."""
    finite = jnp.all(jnp.isfinite(d.x)) & jnp.all(jnp.isfinite(kk.v))
    bad = jnp.where((state.bad_step < 0) & ~finite, state.step, state.bad_step)
    alarm = state.alarm
    if alarm is not None:
        R = state.particles.radius
        hop2 = jax.lax.stop_gradient(vdot(d.hop, d.hop) / (R * R))
        flags = jnp.stack([sums.overlap > 1.0, jnp.max(hop2, initial=0.0) > 0.25])
        alarm = jnp.where((alarm < 0) & flags, state.step, alarm)
    return Checks(bad, alarm)


def forces(model, params, state, k: Kinematics, pair_state):
    """pair_geometry → pair_laws → scatter → wall_contacts at the kinematics k."""
    geo = pair_geometry(model, params, state, k)
    lw = pair_laws(model, params, state, geo, pair_state)
    sums = scatter(model, params, state, k, geo, lw)
    return lw, wall_contacts(model, params, state, k, sums)


def pair_forces(model, params, P, m_in, v, w, nbrs, pair_state, with_overlap=False):
    """Forces/moments of all candidate pairs. Returns (F (N, dim), T or None, pair_out,
    new pair state) and, with ``with_overlap``, the largest overlap over the smaller radius
    max(−D_n / min(R_i, R_j)) (0 without contact)."""
    k = Kinematics(P.x, v, w, P, m_in, nbrs, None)
    geo = pair_geometry(model, params, None, k)
    lw = pair_laws(model, params, None, geo, pair_state)
    sums = scatter(model, params, None, k, geo, lw)
    pair_out = {"F_n": lw.out["F_n"], "force": lw.out["force"]}
    if with_overlap:
        return sums.F, sums.T, pair_out, lw.pair, sums.overlap
    return sums.F, sums.T, pair_out, lw.pair


def _clump_members(cl, x, v):
    """Members' positions and velocities from their clump (rigid translation)."""
    mem = cl.member >= 0
    k = jnp.maximum(cl.member, 0)
    x = jnp.where(mem[:, None], cl.point[k] + cl.offset, x)
    v = jnp.where(mem[:, None], cl.velocity[k], v)
    return x, v


def _clump_reaction(cl, F):
    """Resultant contact force on each clump (K, dim)."""
    mem = cl.member >= 0
    return jax.ops.segment_sum(jnp.where(mem[:, None], F, 0.0), jnp.where(mem, cl.member, cl.n),
                               num_segments=cl.n + 1)[:-1]


def _quat_step(q, w, dt):
    """q(t+dt) = exp(ω dt/2) ⊗ q (exact rotation by |ω| dt about ω, cf. eq. 2.43), renormalised."""
    if w.shape[-1] == 1:  # 2D: rotation about Z
        w = jnp.concatenate([jnp.zeros(w.shape[:-1] + (2,), w.dtype), w], axis=-1)
    wn2 = vdot(w, w)
    nz = wn2 > 0
    wn = jnp.sqrt(jnp.where(nz, wn2, 1.0))
    half = 0.5 * jnp.where(nz, wn, 0.0) * dt
    axis = jnp.where(nz[..., None], w / wn[..., None], 0.0)
    dq0 = jnp.cos(half)
    dqv = jnp.sin(half)[..., None] * axis
    q0, qv = q[..., 0], q[..., 1:]
    r0 = dq0 * q0 - vdot(dqv, qv)
    rv = dq0[..., None] * qv + q0[..., None] * dqv + jnp.cross(dqv, qv)
    r = jnp.concatenate([r0[..., None], rv], axis=-1)
    return r / jnp.sqrt(vdot(r, r))[..., None]


def step(model, params, state: SimState) -> SimState:
    """One velocity-Verlet step (see module docstring), stage by stage."""
    d = drift(model, params, state)
    lst = update_list(model, params, state, d)
    k = kinematics(model, params, dataclasses.replace(state.particles, q=d.q), d.x, d.v, d.w,
                   lst.nbrs, d.walls, predictor_acceleration(model, state))
    st = dataclasses.replace(state, nbrs=lst.nbrs, pair=lst.pair, walls=d.walls)
    geo = pair_geometry(model, params, st, k)
    lw = pair_laws(model, params, st, geo, lst.pair)
    sums = scatter(model, params, st, k, geo, lw)
    sums = wall_contacts(model, params, st, k, sums)
    b = bodies(model, params, st, d, sums)
    kk = kick(model, params, st, k, sums, b)
    chk = checks(model, params, state, d, kk, sums)
    pair, lstate = _liquid_exchange(model, state, d, lst, lw.pair)
    P = dataclasses.replace(state.particles, x=d.x, v=kk.v, w=kk.w, a=kk.a, dw=kk.dw, q=d.q)
    return SimState(
        particles=P, walls=b.walls, nbrs=lst.nbrs, pair=pair, wall_pair=sums.wall_pair,
        pair_out={"F_n": lw.out["F_n"], "force": lw.out["force"]},
        wall_force=sums.wall_force, t=d.t, t_err=(d.t - state.t) - d.y, step=state.step + 1,
        since_rebuild=jnp.where(lst.rebuilt, 0, state.since_rebuild + 1),
        n_rebuilds=state.n_rebuilds + lst.rebuilt.astype(jnp.int32), bad_step=chk.bad_step,
        liquid=lstate, wall_torque=sums.wall_torque, clumps=b.clumps,
        clump_force=b.clump_force, alarm=chk.alarm,
    )


def _liquid_exchange(model, state, d: Drift, lst: ListUpdate, new_pair):
    """Liquid models (liquid.py): the bridges' volumes after this step's ruptures."""
    if model.liquid is None:
        return new_pair, state.liquid
    lm = model.liquid
    lstate = dict(state.liquid, reserve=state.liquid["reserve"] + lst.released)
    redistribute = lst.rebuilt if lm.every is None else (state.step + 1) % lm.every == 0
    return liquid.update(lm, model.space, d.x, state.particles.radius, lst.nbrs.idx, lst.pair,
                         new_pair, lstate, redistribute)


def rollout(model, params, state, n_frames: int, steps_per_frame: int, observe=None):
    """Run n_frames × steps_per_frame steps; returns (final state, stacked observations).

    ``observe(state) -> pytree`` is evaluated after each frame (default: positions).
    The inner scan is checkpointed (memory of a gradient ~ n_frames states).
    """
    observe = observe or (lambda s: s.particles.x)

    @jax.checkpoint
    def frame(s):
        return jax.lax.scan(lambda c, _: (step(model, params, c), None), s, None,
                            length=steps_per_frame)[0]

    def outer(s, _):
        s = frame(s)
        return s, observe(s)

    return jax.lax.scan(outer, state, None, length=n_frames)


@functools.partial(jax.jit, static_argnames=("model", "n_frames", "steps_per_frame", "observe"))
def rollout_jit(model, params, state, n_frames, steps_per_frame, observe=None):
    return rollout(model, params, state, n_frames, steps_per_frame, observe)


step_jit = jax.jit(step, static_argnames="model")


@functools.partial(jax.jit, static_argnames=("model", "max_frames", "steps_per_frame", "observe"))
def run_frames(model, params, state, n_frames, max_frames, steps_per_frame, observe):
    """Host-driver chunk: ``n_frames`` (traced, ≤ max_frames) frames of steps_per_frame
    steps; observations in a (max_frames, ...) buffer, rows ≥ n_frames unused. One
    compilation serves every chunk length (not differentiable: use :func:`rollout`)."""
    obs0 = observe(state)
    buf = jax.tree_util.tree_map(lambda o: jnp.zeros((max_frames,) + o.shape, o.dtype), obs0)

    def frame(k, carry):
        s, b = carry
        s = jax.lax.scan(lambda c, _: (step(model, params, c), None), s, None,
                         length=steps_per_frame)[0]
        b = jax.tree_util.tree_map(lambda B, o: B.at[k].set(o), b, observe(s))
        return s, b

    return jax.lax.fori_loop(0, n_frames, frame, (state, buf))


def _check_coincident(model, P, nbrs):
    """Coincident centres leave the contact normal undefined: refuse them at set-up."""
    idx = np.asarray(nbrs.idx)
    N = P.n
    ok = idx[0] < N
    i, j = idx[0][ok], idx[1][ok]
    if not len(i):
        return
    x, R = np.asarray(P.x, float), np.asarray(P.radius, float)
    d = np.asarray(model.space.displacement(x[i], x[j]))
    dist = np.linalg.norm(d, axis=1)
    bad = dist <= 1e-9 * (R[i] + R[j])
    if np.any(bad):
        pairs = np.stack([i[bad], j[bad]], 1)[:10].tolist()
        raise ValueError(f"particles with coincident centres (distance <= 1e-9 (R_i + R_j)): "
                         f"{pairs}; the contact normal is undefined — move them apart")


def init_state(model, params, particles, walls, capacity_multiplier=None,
               clumps=None) -> SimState:
    """Allocate the neighbour list, zero the pair state and compute a(0), ω̇(0).

    clumps: optional :class:`~dem_jax.state.Clumps` (see :func:`dem_jax.make_clumps`)."""
    if particles.dim != model.dim:
        raise ValueError(f"particles are {particles.dim}D but the model's space is {model.dim}D")
    if walls.n != model.n_walls:
        raise ValueError(f"model.n_walls={model.n_walls} but {walls.n} walls were given")
    if model.orientation and particles.q is None:
        q0 = jnp.tile(jnp.asarray([1.0, 0, 0, 0], particles.x.dtype), (particles.n, 1))
        particles = dataclasses.replace(particles, q=q0)
    n_species = int(np.max(np.asarray(particles.species))) + 1
    for name, v in params.species.items():
        if v.shape[0] < n_species:
            raise ValueError(f"species[{name!r}] has {v.shape[0]} entries but species index "
                             f"{n_species - 1} is used")
    dtype = particles.x.dtype
    bad = float_dtypes(params, dtype, "params")
    if bad:  # float64 params would promote a float32 step (x64 enabled)
        raise ValueError(f"params must be in the particles' precision {dtype.name} "
                         f"(make_params(..., dtype=particles.x.dtype)); got {', '.join(bad[:5])}")
    # walls and clumps follow the grains' precision (float32 grains with x64 enabled)
    cast = lambda a: (jnp.asarray(a, dtype) if hasattr(a, "dtype")
                      and jnp.issubdtype(a.dtype, jnp.floating) else a)
    walls = jax.tree_util.tree_map(cast, walls)
    clumps = None if clumps is None else jax.tree_util.tree_map(cast, clumps)
    nbrs = neighbor.allocate(model, particles.x, capacity_multiplier)
    _check_coincident(model, particles, nbrs)
    C = nbrs.idx.shape[1]
    spec = model.laws.state_spec(model.dim)
    N, W = particles.n, walls.n
    state = SimState(
        particles=particles, walls=walls, nbrs=nbrs,
        pair=_zeros_spec(spec, (C,), dtype),
        wall_pair=_zeros_spec(model.laws.state_spec(model.dim, walls=True), (N, W), dtype),
        pair_out={"F_n": jnp.zeros((C,), dtype), "force": jnp.zeros((C, model.dim), dtype)},
        wall_force=jnp.zeros((W, model.dim), dtype), t=jnp.zeros((), dtype),
        t_err=jnp.zeros((), dtype),
        step=jnp.zeros((), jnp.int32), since_rebuild=jnp.zeros((), jnp.int32),
        n_rebuilds=jnp.zeros((), jnp.int32), bad_step=jnp.full((), -1, jnp.int32),
        alarm=jnp.full((2,), -1, jnp.int32),
        liquid={} if model.liquid is None else liquid.init_liquid_state(N, dtype),
        wall_torque=jnp.zeros((W, 3 if model.dim == 3 else 1), dtype),
    )
    if W:
        state = dataclasses.replace(state, walls=drivers.default_masses(walls, particles))
    if clumps is not None:
        if clumps.member.shape[0] != N:
            raise ValueError(f"clumps.member has {clumps.member.shape[0]} entries for {N} grains")
        state = dataclasses.replace(state, clumps=clumps,
                                    clump_force=jnp.zeros((clumps.n, model.dim), dtype))
    return refresh_accelerations(model, params, state)


@functools.partial(jax.jit, static_argnames="model")
def refresh_accelerations(model, params, state):
    """Recompute a, ω̇ (and pair outputs) at the current positions without moving."""
    P = state.particles
    k = kinematics(model, params, P, P.x, P.v, P.w, state.nbrs, state.walls)
    lw, sums = forces(model, params, state, k, state.pair)
    a, dw = accelerations(model, params, state, k, sums)
    pair_out = {"F_n": lw.out["F_n"], "force": lw.out["force"]}
    wall_force, extra = sums.wall_force, dict(wall_torque=sums.wall_torque, F=sums.F)
    P = dataclasses.replace(P, a=a, dw=dw)
    walls, clumps, clump_force = state.walls, state.clumps, state.clump_force
    if model.n_walls:
        walls = drivers.with_acceleration(walls, wall_force, params.gravity, state.t)
    if clumps is not None:
        clump_force = _clump_reaction(clumps, extra["F"])
        clumps = drivers.with_acceleration(clumps, clump_force, params.gravity, state.t)
    return dataclasses.replace(state, particles=P, pair_out=pair_out, wall_force=wall_force,
                               wall_torque=extra["wall_torque"], walls=walls, clumps=clumps,
                               clump_force=clump_force)
