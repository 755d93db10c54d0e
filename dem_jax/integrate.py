"""Velocity-Verlet integration (thesis §2.3.2, eqs. 2.30–2.37) and rollouts.

One step, ``step(model, params, state) -> state``:
  1. x(t+dt) = x + v dt + a dt²/2; v(t+dt/2) = v + a dt/2; ω(t+dt/2) = ω + ω̇ dt/2
     (eqs. 2.30–2.32); quaternions advanced by the exact rotation of ω(t+dt/2) dt when
     the model integrates orientations; periodic wrap; walls move at their velocity.
  2. neighbour update; the pair state is remapped by pair key when the list was rebuilt.
  3. pair geometry → pair parameters (mixed in jit) → laws (vmapped) → forces, moments.
  4. walls: same laws with wall geometry.
  5. a = (F + m g)/(κ_m m), ω̇ = M/(κ_m I) (eqs. 2.33–2.35); blocked grains keep their
     velocity; v(t+dt) = v(t+dt/2) + a dt/2 (eqs. 2.36–2.37).
``rollout`` nests two ``lax.scan`` (frames × steps), the inner chunk under
``jax.checkpoint`` so that gradients through long runs keep bounded memory.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import drivers, liquid, neighbor
from .laws.geometry import pair_geometry, vdot
from .params import pair_params
from .state import SimState
from .walls import wall_forces


def _zeros_spec(spec, lead, dtype):
    return {k: jnp.zeros(lead + tuple(shape), dtype) for k, shape in spec.items()}


def pair_forces(model, params, P, m_in, v, w, nbrs, pair_state, with_overlap=False):
    """Forces/moments of all candidate pairs. Returns (F (N, dim), T or None, pair_out,
    new pair state) and, with ``with_overlap``, the largest overlap over the smaller radius
    max(−D_n / min(R_i, R_j)) (0 without contact)."""
    laws = model.laws
    N = P.n
    i, j = nbrs.idx[0], nbrs.idx[1]
    valid = i < N
    ic, jc = jnp.where(valid, i, 0), jnp.where(valid, j, 0)
    # One row gather per side of a packed [x, v, w, R, m] table: far cheaper on CPU than
    # ten separate gathers.
    d, r = P.x.shape[1], w.shape[1]
    table = jnp.concatenate([P.x, v, w, P.radius[:, None], m_in[:, None]], axis=1)
    ti, tj = table[ic], table[jc]
    cut = np.cumsum([0, d, d, r, 1, 1])
    xi_, vi_, wi_, Ri_, mi_ = (ti[:, a:b] for a, b in zip(cut[:-1], cut[1:]))
    xj_, vj_, wj_, Rj_, mj_ = (tj[:, a:b] for a, b in zip(cut[:-1], cut[1:]))
    dr = model.space.displacement(xi_, xj_)
    # Padding pairs get a harmless geometry (far apart) so no law sees 0/0.
    dr = jnp.where(valid[:, None], dr, jnp.ones_like(dr) * (10.0 * model.cutoff + 1.0))
    g = jax.vmap(pair_geometry)(dr, Ri_[:, 0], Rj_[:, 0], vi_, vj_, wi_, wj_, mi_[:, 0], mj_[:, 0])
    if laws.joint is not None:  # solid joints follow the grains' orientations (laws/joint.py)
        g = dict(g, q_i=P.q[ic], q_j=P.q[jc])
    p = pair_params(laws.required_params(), params.species, P.species[ic], P.species[jc])
    # Stage boundaries: without them XLA:CPU re-computes the geometry inside many consumer
    # fusions (measured 3x slower at 60k pairs).
    g, p = jax.lax.optimization_barrier((g, p))
    out, new_state = jax.vmap(laws.evaluate, in_axes=(0, 0, 0, None))(g, p, pair_state, params.dt)
    out, new_state = jax.lax.optimization_barrier((out, new_state))
    # Padding pairs sit far apart: every law returns zero force, moment and state for them,
    # and their index N is dropped by the scatter, so no masking is needed here.
    f = out["force"]
    T = None
    if laws.has_torque:
        # one scatter per side for force and moment together
        d = f.shape[1]
        acc = jnp.zeros((N, d + out["torque_i"].shape[1]), f.dtype)
        acc = acc.at[i].add(jnp.concatenate([f, out["torque_i"]], 1), mode="drop")
        acc = acc.at[j].add(jnp.concatenate([-f, out["torque_j"]], 1), mode="drop")
        F, T = acc[:, :d], acc[:, d:]
    else:
        F = jnp.zeros((N, f.shape[1]), f.dtype).at[i].add(f, mode="drop").at[j].add(-f, mode="drop")
    pair_out = {"F_n": out["F_n"], "force": f}
    if with_overlap:
        ov = jnp.max(jnp.where(valid, -g["D_n"] / jnp.minimum(Ri_[:, 0], Rj_[:, 0]), 0.0),
                     initial=0.0)
        return F, T, pair_out, new_state, jax.lax.stop_gradient(ov)
    return F, T, pair_out, new_state


def accelerations(model, params, state, x, v, w):
    """All forces at (x, v, w): returns (a, ω̇, pair_out, pair state, wall_force, wall state,
    extra) with extra = {wall_torque, F (contact force on each grain, without weight)}."""
    P = state.particles
    P = dataclasses.replace(P, x=x)
    kappa = params.mass_factor
    m_in = kappa * P.mass
    F, T, pair_out, pstate, overlap = pair_forces(model, params, P, m_in, v, w, state.nbrs,
                                                  state.pair, with_overlap=True)
    wall_force = jnp.zeros((0, model.dim), x.dtype)
    wall_torque = jnp.zeros((0, w.shape[1] if model.dim == 3 else 1), x.dtype)
    wstate = state.wall_pair
    if model.n_walls:
        Fw, Tw, wall_force, wstate, wall_torque, ov_w = wall_forces(
            model, params, P, state.walls, m_in, v, w, wstate, with_overlap=True)
        overlap = jnp.maximum(overlap, ov_w)
        F = F + Fw
        if T is not None:
            T = T + Tw
    a = (F + P.mass[:, None] * params.gravity) / m_in[:, None]
    free = ~P.blocked[:, None]
    a = jnp.where(free, a, 0.0)
    if T is None:
        dw = jnp.zeros_like(w)
    else:
        dw = jnp.where(free, T / (kappa * P.inertia)[:, None], 0.0)
    return a, dw, pair_out, pstate, wall_force, wstate, dict(wall_torque=wall_torque, F=F,
                                                             overlap=overlap)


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
    """One velocity-Verlet step (see module docstring)."""
    dt = params.dt
    P = state.particles
    x = P.x + P.v * dt + 0.5 * P.a * dt * dt
    hop = x - P.x  # this step's displacement (for the tunnelling check)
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
    nbrs, pstate, rebuilt, released = neighbor.update(model, state.nbrs, x, state.pair,
                                                      state.since_rebuild, P.radius)
    st = dataclasses.replace(state, nbrs=nbrs, pair=pstate, walls=walls,
                             particles=dataclasses.replace(P, q=q))
    a, dw, pair_out, new_pstate, wall_force, wstate, extra = accelerations(model, params, st, x,
                                                                           v_half, w_half)
    lstate = state.liquid
    if model.liquid is not None:
        lm = model.liquid
        lstate = dict(lstate, reserve=lstate["reserve"] + released)
        redistribute = rebuilt if lm.every is None else (state.step + 1) % lm.every == 0
        new_pstate, lstate = liquid.update(lm, model.space, x, P.radius, nbrs.idx, pstate,
                                           new_pstate, lstate, redistribute)
    pstate = new_pstate
    v = v_half + 0.5 * a * dt
    w = w_half + 0.5 * dw * dt
    if model.n_walls:
        walls = drivers.second_half(walls, wall_force, params.gravity, t_new, dt)
    clump_force = state.clump_force
    if clumps is not None:
        clump_force = _clump_reaction(clumps, extra["F"])
        clumps = drivers.second_half(clumps, clump_force, params.gravity, t_new, dt)
        _, v = _clump_members(clumps, x, v)
    finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(v))
    bad = jnp.where((state.bad_step < 0) & ~finite, state.step, state.bad_step)
    alarm = state.alarm
    if alarm is not None:  # [overlap > min radius, a hop > R/2 in one step]: first steps
        hop2 = jax.lax.stop_gradient(vdot(hop, hop) / (P.radius * P.radius))
        flags = jnp.stack([extra["overlap"] > 1.0, jnp.max(hop2, initial=0.0) > 0.25])
        alarm = jnp.where((alarm < 0) & flags, state.step, alarm)
    P = dataclasses.replace(P, x=x, v=v, w=w, a=a, dw=dw, q=q)
    t = t_new
    return SimState(
        particles=P, walls=walls, nbrs=nbrs, pair=pstate, wall_pair=wstate, pair_out=pair_out,
        wall_force=wall_force, t=t, t_err=(t - state.t) - y, step=state.step + 1,
        since_rebuild=jnp.where(rebuilt, 0, state.since_rebuild + 1),
        n_rebuilds=state.n_rebuilds + rebuilt.astype(jnp.int32), bad_step=bad, liquid=lstate,
        wall_torque=extra["wall_torque"], clumps=clumps, clump_force=clump_force, alarm=alarm,
    )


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
    a, dw, pair_out, _, wall_force, _, extra = accelerations(model, params, state, P.x, P.v, P.w)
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
