"""Solid joints of Delenne (thesis §2.2.2.3, eqs. 2.12–2.13, figs. 2.14–2.16, §2.3.1.5).

A solid joint glues two grains. Its loading is split into decoupled small-displacement
degrees of freedom, each elastic-brittle (eq. 2.12, fig. 2.15):

    F_n  = −Ψ_n (D_n − D_0),   Ψ_n = Ψ_n^comp if D_n − D_0 < 0, Ψ_n^trac otherwise,
    F_t  = −Ψ_t u_t,
    M_b  = −Ψ_bend θ_b,        M_tw = −Ψ_twist θ_tw,

with our sign convention (F_n > 0 repulsive, i.e. compression; forces and moments on i,
the opposite on j):

* D_n − D_0: the normal gap (eq. 2.45) measured from the joint's unstressed reference D_0
  (the gap at creation, or 0 for a pre-stressed joint, §2.2.2.3 last paragraph).
* u_t [m]: the tangential part (plane normal to n) of L_i − L_j, where the *localized
  interaction points* L_i, L_j (§2.3.1.5, fig. 2.14) are material points of each grain,
  coincident at creation in the middle of the gap on the line of centres. They are stored
  in each grain's BODY frame (b_i, b_j) and followed with the orientation quaternions:
  L_i = x_i + Q_i b_i (eq. 2.47 generalised to 3D).
* θ [rad]: the rotation vector of grain i relative to grain j since the creation, from
  the relative quaternion Δ = q_i ⊗ q_0 ⊗ q_j⁻¹ with q_0 = q_i⁻¹ ⊗ q_j at creation (so that
  Δ is the rotation ΔR_i ΔR_j^T, ΔR_k = Q_k Q_k,0^T, expressed in the world frame);
  θ_tw = (θ·n) n is the twist, θ_b = θ − θ_tw the bending (eq. 2.48 generalised). A rigid
  rotation of the bonded pair leaves Δ = 1 and L_i = L_j, so it loads nothing.
  In 2D the rotation is about Z, there is no twist and M_b is the moment M_α of eq. 2.12.

Why relative quaternions rather than ∫(ω_i − ω_j) dt: the angle is then a function of the
current configuration, exact for finite rotations and without drift, it uses the same
orientations as the L points (a rigid rotation gives exactly zero moment), and it does not
depend on the time step or on where in the step ω is sampled.

F_t acts at the mid-point C of L_i and L_j: torque_i = (C − x_i) × F_t + M_b + M_tw,
torque_j = (C − x_j) × (−F_t) − M_b − M_tw. Using one common point (rather than L_i for i
and L_j for j) keeps the total angular momentum exactly balanced once L_i ≠ L_j.

Rupture (eq. 2.13, fig. 2.16): the joint breaks for good when

    ζ = (|F_t|/F_t^rupt)² + (|M_b|/M_b^rupt)² + (|M_tw|/M_tw^rupt)² − F_n/F_n^rupt − 1 ≥ 0.

Eq. 2.13 is printed as ζ = (F_t/F_t^rupt)² + (M_α/M_α^rupt)² + F_n/F_n^rupt + 1. Read
literally, an unloaded joint has ζ = 1 and shear, bending or compression only increase ζ, so
the surface ζ = 0 is reached in pure traction (F_n = −F_n^rupt) but never in pure shear or
bending: the quadratic terms and the linear + constant terms must have opposite signs for
the paraboloid of fig. 2.16. We write the surface the text describes: pure traction breaks at
F_n = −F_n^rupt, pure shear at |F_t| = F_t^rupt, pure bending at |M_b| = M_b^rupt, pure
twisting at |M_tw| = M_tw^rupt, compression is never a rupture mode and raises the shear
strength to |F_t| = F_t^rupt √(1 + F_n/F_n^rupt) (paraboloid opening towards
compression). The criterion is evaluated on the forces of the current step; a joint that
breaks does not act at that step (the ordinary laws do), consistently with the cohesion
laws (laws/cohesion.py).

While a joint is intact its outputs replace those of every other slot of the model for
that pair (normal, damping, cohesion, friction, rolling: the joint is undamped, as
eq. 2.12); the other laws' pair state keeps evolving as if there were no joint, so after
rupture the pair continues with the ordinary laws (e.g. a spring-slider whose ξ reflects
the contact history under the joint).

Parameters: Psi_n_comp, Psi_n_trac, Psi_t [N/m]; Psi_bend, Psi_twist [N·m/rad];
Fn_rupt, Ft_rupt [N]; Mb_rupt, Mtw_rupt [N·m] (Psi_twist, Mtw_rupt are unused in 2D).
Pair state (zero = no joint): ``joint`` (1.0 intact), ``joint_Li``, ``joint_Lj`` (dim,)
[m] the body-frame L points, ``joint_D0`` [m], ``joint_q0`` (4,) the reference relative
quaternion. The geometry ``g`` must carry the grains' quaternions ``q_i``, ``q_j`` (4,)
(the engine adds them when the model has a joint slot).

Joints are created on the host, at the current configuration (also ``dj.joints``)::

    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", joint="delenne"),
                               species=dict(K_n=1e4, alpha_n=0.1, Psi_n_comp=1e4,
                                            Psi_n_trac=1e4, Psi_t=5e3, Psi_bend=1e-4,
                                            Psi_twist=1e-4, Fn_rupt=1.0, Ft_rupt=1.0,
                                            Mb_rupt=1e-4, Mtw_rupt=1e-4),
                               orientation=True)
    sim.state = dj.create_joints(sim.model, sim.state, distance=1e-5, params=sim.params)
    dj.joints.intact(sim.state)        # number of intact joints
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..timestep import contact_duration, smallest_effective_mass, system_effective_mass
from .geometry import cross_rf, unit, vdot
from .registry import Law, register, species_max, species_min

_ID = (1.0, 0.0, 0.0, 0.0)


def quat_mul(a, b):
    """Hamilton product a ⊗ b of (…, 4) quaternions (w, x, y, z)."""
    a0, av = a[..., 0], a[..., 1:]
    b0, bv = b[..., 0], b[..., 1:]
    r0 = a0 * b0 - vdot(av, bv)
    rv = a0[..., None] * bv + b0[..., None] * av + jnp.cross(av, bv)
    return jnp.concatenate([r0[..., None], rv], axis=-1)


def quat_conj(q):
    """q⁻¹ of a unit quaternion."""
    return q * jnp.asarray([1.0, -1.0, -1.0, -1.0], q.dtype)


def rotate(q, v):
    """Q v for a unit quaternion q; v of length 3, or 2 (in the XY plane, q about Z)."""
    d = v.shape[-1]
    if d == 2:
        v = jnp.concatenate([v, jnp.zeros(v.shape[:-1] + (1,), v.dtype)], axis=-1)
    w, u = q[..., 0:1], q[..., 1:]
    t = 2.0 * jnp.cross(u, v)
    out = v + w * t + jnp.cross(u, t)
    return out[..., :d]


def rotation_vector(q):
    """θ = angle × axis [rad] of the unit quaternion q (shortest rotation, |θ| ≤ π);
    finite gradients at θ = 0 (double where, STYLE 5)."""
    q = jnp.where(q[..., 0:1] < 0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    s2 = vdot(v, v)
    nz = s2 > 0
    s = jnp.sqrt(jnp.where(nz, s2, 1.0))
    f = jnp.where(nz, 2.0 * jnp.arctan2(s, w) / s, 2.0 / w)
    return f[..., None] * v


def delenne_state(dim):
    return {"joint": (), "joint_Li": (dim,), "joint_Lj": (dim,), "joint_D0": (), "joint_q0": (4,)}


def joint_reference(g, q_i, q_j, prestress=False):
    """Pair state of a joint created at geometry ``g`` with orientations q_i, q_j.

    L_i = L_j = the middle of the gap on the line of centres: L_i − x_i = −(R_i + D_n/2) n,
    L_j − x_j = (R_j + D_n/2) n, stored in the body frames. D_0 = D_n, or 0 with
    ``prestress`` (the joint is then loaded by the initial gap or overlap, §2.2.2.3).
    """
    n, D_n = g["n"], g["D_n"]
    a_i = -(g["R_i"] + 0.5 * D_n)[..., None] * n
    a_j = (g["R_j"] + 0.5 * D_n)[..., None] * n
    return {
        "joint": jnp.ones_like(D_n),
        "joint_Li": rotate(quat_conj(q_i), a_i),
        "joint_Lj": rotate(quat_conj(q_j), a_j),
        "joint_D0": jnp.zeros_like(D_n) if prestress else D_n,
        "joint_q0": quat_mul(quat_conj(q_i), q_j),
    }


def delenne_parts(g, p, s):
    """Joint forces and rupture function at geometry ``g`` (see the module docstring).

    Returns a dict: F_n [N] (> 0 compression), F_t (dim,) [N] on i, M_b, M_tw [N·m] on i
    ((3,) in 3D; (1,) in 2D with M_tw = 0), torque_i, torque_j [N·m], zeta (–).
    """
    n, D_n = g["n"], g["D_n"]
    dim = n.shape[-1]
    on = s["joint"] > 0
    q_i, q_j = g["q_i"], g["q_j"]
    q0 = jnp.where(on[..., None], s["joint_q0"], jnp.asarray(_ID, n.dtype))
    dr = (D_n + g["R_i"] + g["R_j"])[..., None] * n  # x_i − x_j (minimum image)
    a_i = rotate(q_i, s["joint_Li"])  # L_i − x_i
    a_j = rotate(q_j, s["joint_Lj"])  # L_j − x_j
    u = dr + a_i - a_j  # L_i − L_j
    u_t = u - vdot(u, n)[..., None] * n
    dD = D_n - s["joint_D0"]
    Psi_n = jnp.where(dD < 0, p["Psi_n_comp"], p["Psi_n_trac"])
    F_n = -Psi_n * dD
    F_t = -p["Psi_t"][..., None] * u_t
    theta = rotation_vector(quat_mul(quat_mul(q_i, q0), quat_conj(q_j)))
    zeta = vdot(F_t, F_t) / p["Ft_rupt"] ** 2 - F_n / p["Fn_rupt"] - 1.0
    if dim == 3:
        th_tw = vdot(theta, n)[..., None] * n
        M_tw = -p["Psi_twist"][..., None] * th_tw
        M_b = -p["Psi_bend"][..., None] * (theta - th_tw)
        zeta = zeta + vdot(M_tw, M_tw) / p["Mtw_rupt"] ** 2
    else:
        M_b = -p["Psi_bend"][..., None] * theta[..., 2:3]
        M_tw = jnp.zeros_like(M_b)
    zeta = zeta + vdot(M_b, M_b) / p["Mb_rupt"] ** 2
    arm = 0.5 * (a_i + a_j)  # C = x_i + arm − dr/2 = x_j + arm + dr/2
    M = M_b + M_tw
    torque_i = cross_rf(arm - 0.5 * dr, F_t) + M
    torque_j = cross_rf(arm + 0.5 * dr, -F_t) - M
    return dict(F_n=F_n, F_t=F_t, M_b=M_b, M_tw=M_tw, torque_i=torque_i, torque_j=torque_j,
                zeta=zeta)


def delenne(g, p, s, dt):
    """Delenne elastic-brittle solid joint (eqs. 2.12–2.13), one pair.

    Returns (out, s_new, intact): ``out`` has F_n [N] (> 0 repulsive), F_t [N], force
    (F_n n + F_t, on i), torque_i, torque_j [N·m]; ``intact`` (bool) is True where the
    joint existed and did not break at this step (ζ < 0): there ``out`` replaces the
    ordinary laws. A broken joint's state is reset to zeros, so it never re-forms. ``dt``
    is unused (the law depends on the configuration only).
    """
    del dt
    J = delenne_parts(g, p, s)
    intact = (s["joint"] > 0) & (J["zeta"] < 0)
    out = dict(F_n=J["F_n"], F_t=J["F_t"], force=J["F_n"][..., None] * g["n"] + J["F_t"],
               torque_i=J["torque_i"], torque_j=J["torque_j"])
    s_new = dict(s)
    for k in delenne_state(1):
        s_new[k] = jnp.where(intact.reshape(intact.shape + (1,) * (s[k].ndim - intact.ndim)),
                             s[k], 0.0)
    return out, s_new, intact


def delenne_time_step(params, particles, v_max=1.0):
    """Half-periods of a solid joint (eq. 2.12) [s]: π√(m_eff,min/Ψ_max) for its normal
    and shear springs, π√(I_eff,min/Ψ_rot,max) for bending and twisting, π√((I/R²)_eff,min
    /Ψ_t) for the shear spring turning the grains."""
    kappa = float(params.mass_factor)
    mx = lambda k: species_max(params.species, k)
    K = max(mx("Psi_n_comp"), mx("Psi_n_trac"), mx("Psi_t"))
    out = float(contact_duration(system_effective_mass(params, particles), K))
    I = kappa * np.asarray(particles.inertia)
    K_rot = max(mx("Psi_bend"), mx("Psi_twist"))
    if K_rot > 0:
        out = min(out, float(np.pi * np.sqrt(smallest_effective_mass(I) / K_rot)))
    if mx("Psi_t") > 0:  # the shear spring acting at the lever R on the grains' rotation
        I_R2 = smallest_effective_mass(I / np.asarray(particles.radius) ** 2)
        out = min(out, float(np.pi * np.sqrt(I_R2 / mx("Psi_t"))))
    return out


def delenne_range(species, bridge_volume=None, R_max=None):
    """Traction stretch at rupture of a joint created at D_0 = 0, max Fn_rupt / min
    Psi_n_trac [m] (eqs. 2.12–2.13)."""
    P_min = species_min(species, "Psi_n_trac")
    if not P_min > 0:  # (bad values are reported by make_params)
        return 0.0
    return species_max(species, "Fn_rupt") / P_min



# --- creating and counting joints (host side) ------------------------------------------
# A joint lives in the pair state of a model with ``joint='delenne'`` (and
# ``orientation=True``): the zero state is "no joint", so pairs start unbonded and joints
# are set on the host with :func:`create_joints`. The joint state is aligned with the
# neighbour list and carried across rebuilds by pair key like any pair state
# (dem_jax/history.py); the list range includes the traction stretch at rupture
# (:func:`delenne_range`), and a joint pair that nevertheless leaves the list (e.g. a joint
# created across a gap D_0 > 0 without pre-stress, then stretched) loses its state and
# counts as broken.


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
        from ..integrate import refresh_accelerations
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

# --- registry row (laws/registry.py) ---------------------------------------------------

register("joint", "delenne", Law(
    delenne, ("Psi_n_comp", "Psi_n_trac", "Psi_t", "Psi_bend", "Psi_twist", "Fn_rupt",
              "Ft_rupt", "Mb_rupt", "Mtw_rupt"), delenne_state,
    "elastic-brittle solid joint (eqs. 2.12–2.13)", range=delenne_range,
    dt=delenne_time_step, walls=False, torque=True, orientation=True))
