"""Delenne solid joints (thesis §2.2.2.3, eqs. 2.12–2.13, figs. 2.14–2.16) in the engine.

Two bonded spheres are loaded quasi-statically by prescribed velocities (both grains
blocked: they keep their velocity and angular velocity) in each pure mode: the force or
moment grows with the stiffness Ψ of that mode and the joint breaks at the threshold; a
compression–shear path breaks on the paraboloid |F_t| = F_t^rupt √(1 + F_n/F_n^rupt).
Then: a broken joint never re-forms, pre-stress, rigid motions of the bonded pair load
nothing, gradients w.r.t. the stiffnesses, rebuild-frequency independence, a cantilever.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from _gradcheck import assert_grad_matches_fd, assert_value_and_grad_matches_fd
from dem_jax.integrate import pair_forces
from dem_jax.laws.joint import quat_mul, rotation_vector

R = 5e-4  # m, density 2500 kg/m³
SP = dict(K_n=1e4, Psi_n_comp=2e4, Psi_n_trac=1e4, Psi_t=5e4, Psi_bend=1e-3, Psi_twist=5e-4,
          Fn_rupt=0.1, Ft_rupt=0.05, Mb_rupt=1e-5, Mtw_rupt=2e-5)
DT = 1e-7
N_STEPS = 2000
LAWS = dj.InteractionModel("linear", None, joint="delenne")
BOX = {d: dj.free((-3e-3,) * d, (3e-3,) * d) for d in (2, 3)}  # one compiled model per set-up


def pair_sim(v1=(0, 0, 0), w0=(0, 0, 0), w1=(0, 0, 0), v0=(0, 0, 0), dim=3, laws=LAWS, **sp):
    """Grain 0 at the origin, grain 1 touching it on +x (n = −x̂ for the pair (0, 1)),
    both blocked with prescribed velocities; one joint created at contact."""
    x = np.array([[0.0, 0.0, 0.0], [2 * R, 0.0, 0.0]])[:, :dim]
    r = 3 if dim == 3 else 1
    P = dj.make_particles(x, radius=R, density=2500.0, blocked=True,
                          velocity=np.array([v0, v1], float)[:, :dim],
                          angular_velocity=np.array([w0, w1], float)[:, 3 - r:])
    sim = dj.Simulation.create(P, laws=laws, species={**SP, **sp}, dt=DT,
                               gravity=np.zeros(dim), orientation=True)
    if laws.joint is not None:
        sim.state = dj.create_joints(sim.model, sim.state, distance=1e-12, params=sim.params)
        assert dj.joints.intact(sim.state) == 1
    return sim


def set_velocities(sim, v=None, w=None):
    P = sim.state.particles
    P = dataclasses.replace(P, v=P.v if v is None else jnp.asarray(v, P.v.dtype).reshape(P.v.shape),
                            w=P.w if w is None else jnp.asarray(w, P.w.dtype).reshape(P.w.shape))
    sim.state = dataclasses.replace(sim.state, particles=P)


@functools.partial(jax.jit, static_argnames=("model", "n"))
def _drive(model, params, state, n):
    def body(s, _):
        s = dj.step(model, params, s)
        P = s.particles
        valid = s.nbrs.idx[0] < P.n
        # moments of the pair, re-evaluated at the end-of-step state (blocked grains report
        # no ω̇): the same forces as the step's if the joint is intact
        _, T, _, _ = pair_forces(model, params, P, P.mass, P.v, P.w, s.nbrs, s.pair)
        rec = dict(x=P.x, q=P.q, T=T, F_n=jnp.sum(jnp.where(valid, s.pair_out["F_n"], 0.0)),
                   force=jnp.sum(jnp.where(valid[:, None], s.pair_out["force"], 0.0), 0),
                   joint=jnp.sum(jnp.where(valid, s.pair["joint"], 0.0)))
        return s, rec

    return jax.lax.scan(body, state, None, length=n)


def drive(sim, n=N_STEPS):
    sim.state, rec = _drive(sim.model, sim.params, sim.state, n)
    return jax.tree_util.tree_map(np.asarray, rec)


def last_intact(rec):
    on = rec["joint"] > 0
    k = int(np.argmin(on)) if not on.all() else None
    assert k is not None and k > 100, "the joint did not break (or broke at once)"
    assert np.all(on[:k]) and not np.any(on[k:]), "the joint re-formed"
    return k - 1


def fit_slope(x, y):
    return np.polyfit(x, y, 1)[0]


# --- pure modes: stiffness and rupture threshold ---------------------------------------


def test_traction_stiffness_and_rupture():
    sim = pair_sim(v1=(0.1, 0, 0))  # 1e-8 m per step: rupture at 1e-5 m, step 1000
    rec = drive(sim)
    k = last_intact(rec)
    D = np.linalg.norm(rec["x"][:, 1] - rec["x"][:, 0], axis=1) - 2 * R
    assert fit_slope(D[:k], rec["F_n"][:k]) == pytest.approx(-SP["Psi_n_trac"], rel=1e-9)
    # breaks within one load increment (Ψ_n^trac × 1e-8 m = 1e-4 N) of −Fn_rupt
    assert -SP["Fn_rupt"] < rec["F_n"][k] < -SP["Fn_rupt"] + 1.01e-4
    assert np.all(rec["F_n"][k + 1:] == 0.0)  # apart: the ordinary contact law acts
    np.testing.assert_allclose(rec["force"][:, 1:], 0.0, atol=1e-15)  # no shear
    np.testing.assert_allclose(rec["T"][:k], 0.0, atol=1e-18)


def test_compression_stiffness_is_psi_comp():
    sim = pair_sim(v1=(-0.02, 0, 0))
    rec = drive(sim, n=N_STEPS)
    assert np.all(rec["joint"] == 1.0)  # compression never breaks a joint
    D = np.linalg.norm(rec["x"][:, 1] - rec["x"][:, 0], axis=1) - 2 * R
    assert D[-1] < 0
    # the joint replaces the linear contact (K_n = 1e4): slope Ψ_n^comp = 2e4
    assert fit_slope(D, rec["F_n"]) == pytest.approx(-SP["Psi_n_comp"], rel=1e-9)


def test_shear_stiffness_and_rupture():
    sim = pair_sim(v1=(0, 0.01, 0))  # 1e-9 m per step: rupture at 1e-6 m
    rec = drive(sim)
    k = last_intact(rec)
    u = rec["x"][:, 1, 1] - rec["x"][0, 1, 1] + 0.01 * DT  # y-displacement of grain 1
    F_t = rec["force"][:, 1]  # force on i = grain 0
    assert fit_slope(u[:k], F_t[:k]) == pytest.approx(SP["Psi_t"], rel=1e-6)
    F_t_mag = np.linalg.norm(rec["force"][:, 1:], axis=1)
    assert SP["Ft_rupt"] * (1 - 1.01e-3) < F_t_mag[k] < SP["Ft_rupt"]  # one increment
    # F_t acts at the mid-point of L_i, L_j: moments R F_t on both grains, same sign
    np.testing.assert_allclose(rec["T"][k, 0, 2], R * F_t[k], rtol=1e-4)
    np.testing.assert_allclose(rec["T"][k, 1, 2], R * F_t[k], rtol=1e-4)


@pytest.mark.parametrize("dim", [3, 2])
def test_bending_stiffness_and_rupture(dim):
    # opposite spins about z (normal to n = −x̂): L_0 and L_1 stay on the x axis, so the
    # joint is in pure bending, θ = 2Ω t (in 2D: the moment M_α of eq. 2.12)
    sim = pair_sim(w0=(0, 0, 50.0), w1=(0, 0, -50.0), dim=dim)
    rec = drive(sim)
    k = last_intact(rec)
    theta = 2 * 50.0 * DT * np.arange(1, N_STEPS + 1)
    z = 2 if dim == 3 else 0
    M0 = rec["T"][:, 0, z]
    assert fit_slope(theta[:k], M0[:k]) == pytest.approx(-SP["Psi_bend"], rel=1e-6)
    np.testing.assert_allclose(rec["T"][:k, 1, z], -M0[:k], rtol=1e-9)
    assert SP["Mb_rupt"] * (1 - 2e-3) < abs(M0[k]) < SP["Mb_rupt"]
    assert np.max(np.abs(rec["force"][:k])) < 1e-9 * SP["Ft_rupt"]
    np.testing.assert_allclose(rec["T"][:k, :, :z], 0.0, atol=1e-18)


def test_twisting_stiffness_and_rupture():
    sim = pair_sim(w0=(400.0, 0, 0))  # spin of grain 0 about the normal
    rec = drive(sim)
    k = last_intact(rec)
    theta = 400.0 * DT * np.arange(1, N_STEPS + 1)
    M0 = rec["T"][:, 0, 0]
    assert fit_slope(theta[:k], M0[:k]) == pytest.approx(-SP["Psi_twist"], rel=1e-6)
    assert SP["Mtw_rupt"] * (1 - 2e-3) < abs(M0[k]) < SP["Mtw_rupt"]
    np.testing.assert_allclose(rec["T"][:k, 0, 1:], 0.0, atol=1e-18)
    np.testing.assert_allclose(rec["force"][:k], 0.0, atol=1e-15)


def test_compression_raises_the_shear_strength():
    sim = pair_sim(v1=(-2.5e-2, 0, 0))  # 2000 steps × 2.5e-9 m: F_n = Ψ_comp 5e-6 = Fn_rupt
    rec = drive(sim)
    F_n = rec["F_n"][-1]
    assert F_n == pytest.approx(SP["Fn_rupt"], rel=1e-9)
    set_velocities(sim, v=[[0, 0, 0], [0, 0, 0.01]])  # then shear along z
    rec = drive(sim)
    k = last_intact(rec)
    n = rec["x"][:, 0] - rec["x"][:, 1]
    n /= np.linalg.norm(n, axis=1, keepdims=True)  # tilts by u/2R during the shear
    F_t = np.linalg.norm(rec["force"] - rec["F_n"][:, None] * n, axis=1)
    strength = SP["Ft_rupt"] * np.sqrt(1 + rec["F_n"][k] / SP["Fn_rupt"])  # ≈ √2 Ft_rupt
    assert strength == pytest.approx(np.sqrt(2) * SP["Ft_rupt"], rel=1e-4)
    assert strength * (1 - 1e-3) < F_t[k] < strength


# --- brittleness, pre-stress, kinematics ------------------------------------------------


def test_a_broken_joint_never_reforms():
    sim = pair_sim(v1=(0.1, 0, 0))
    drive(sim)
    assert dj.joints.intact(sim.state) == 0
    set_velocities(sim, v=[[0, 0, 0], [-0.15, 0, 0]])  # back from 2e-5 m to −1e-5 m overlap
    rec = drive(sim)
    D = np.linalg.norm(rec["x"][:, 1] - rec["x"][:, 0], axis=1) - 2 * R
    assert np.all(rec["joint"] == 0.0)
    assert D.min() < -5e-6 and D.max() > 5e-6
    np.testing.assert_array_equal(rec["F_n"][D > 0], 0.0)  # no traction any more
    np.testing.assert_allclose(rec["F_n"][D < 0], -SP["K_n"] * D[D < 0], rtol=1e-9)


@pytest.mark.parametrize("gap", [-4e-6, 3e-6])
def test_prestress(gap):
    x = np.array([[0.0, 0.0, 0.0], [2 * R + gap, 0.0, 0.0]])
    P = dj.make_particles(x, radius=R, density=2500.0, blocked=True)
    sim = dj.Simulation.create(P, laws=LAWS, species=SP, dt=DT, gravity=(0, 0, 0),
                               orientation=True, space=BOX[3])
    F_ordinary = float(sim.state.pair_out["F_n"][0])
    assert F_ordinary == pytest.approx(max(-SP["K_n"] * gap, 0.0))
    relaxed = dj.create_joints(sim.model, sim.state, distance=1e-5, params=sim.params)
    assert float(relaxed.pair_out["F_n"][0]) == pytest.approx(0.0, abs=1e-15)  # gap = reference
    pre = dj.create_joints(sim.model, sim.state, distance=1e-5, prestress=True,
                           params=sim.params)
    Psi = SP["Psi_n_comp"] if gap < 0 else SP["Psi_n_trac"]
    assert float(pre.pair_out["F_n"][0]) == pytest.approx(-Psi * gap, rel=1e-9)
    np.testing.assert_allclose(pre.pair_out["force"][0, 1:], 0.0, atol=1e-15)
    # a pair outside `distance` is not bonded
    none = dj.create_joints(sim.model, sim.state, distance=-1e-5, params=sim.params)
    assert dj.joints.intact(none) == 0


def _random_quat(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@functools.partial(jax.jit, static_argnames="model")
def _pair_loads(model, params, state):
    P = state.particles
    _, T, out, _ = pair_forces(model, params, P, P.mass, P.v, P.w, state.nbrs, state.pair)
    c = jnp.argmin(state.nbrs.idx[0])  # the pair's column (padding holds N)
    return out["force"][c], out["F_n"][c], T


@pytest.mark.parametrize("dim", [3, 2])
def test_rigid_motion_of_the_bonded_pair_loads_nothing(dim):
    rng = np.random.default_rng(0)
    R_ = np.array([4e-4, 6e-4])
    n = np.array([0.6, -0.3, 0.74])[:dim]
    n = n / np.linalg.norm(n)
    x = np.stack([np.zeros(dim), (R_.sum() + 2e-6) * n])
    if dim == 3:
        q = _random_quat(rng, 2)
    else:
        a = rng.uniform(-np.pi, np.pi, 2)
        q = np.stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)], 1)
    P = dj.make_particles(x, radius=R_, density=2500.0, orientation=q)
    sim = dj.Simulation.create(P, laws=LAWS, species=SP, dt=DT, gravity=np.zeros(dim),
                               orientation=True, space=BOX[dim])
    st = dj.create_joints(sim.model, sim.state, distance=1e-5)
    assert dj.joints.intact(st) == 1
    f0, Fn0, T0 = _pair_loads(sim.model, sim.params, st)
    np.testing.assert_allclose(f0, 0.0, atol=1e-12 * SP["Ft_rupt"])  # round-off
    # rotate the pair by 70° about an oblique axis (about Z in 2D) through a point c, and
    # translate it: both centres and both orientations move rigidly
    ang = np.deg2rad(70.0)
    axis = np.array([0.2, 0.9, -0.4]) if dim == 3 else np.array([0.0, 0.0, 1.0])
    axis = axis / np.linalg.norm(axis)
    qr = np.concatenate([[np.cos(ang / 2)], np.sin(ang / 2) * axis])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    Rm = (np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K)[:dim, :dim]
    c = np.array([1e-4, -2e-4, 3e-4])[:dim]
    x_new = (x - c) @ Rm.T + c + np.array([5e-5, 1e-5, -2e-5])[:dim]
    q_new = np.asarray(quat_mul(jnp.asarray(qr), jnp.asarray(q)))
    Pn = dataclasses.replace(st.particles, x=jnp.asarray(x_new), q=jnp.asarray(q_new))
    f1, Fn1, T1 = _pair_loads(sim.model, sim.params, dataclasses.replace(st, particles=Pn))
    np.testing.assert_allclose(f1, 0.0, atol=1e-12 * SP["Ft_rupt"])
    np.testing.assert_allclose(T1, 0.0, atol=1e-12 * SP["Mb_rupt"])
    # whereas turning grain 0 alone by 1e-3 rad about the same axis loads it
    dq = np.concatenate([[np.cos(5e-4)], np.sin(5e-4) * axis])
    q_one = np.stack([np.asarray(quat_mul(jnp.asarray(dq), jnp.asarray(q[0]))), q[1]])
    Pn = dataclasses.replace(st.particles, q=jnp.asarray(q_one))
    f2, _, T2 = _pair_loads(sim.model, sim.params, dataclasses.replace(st, particles=Pn))
    assert dj.joints.intact(st) == 1 and np.linalg.norm(f2) > 0.1 * SP["Ft_rupt"]
    assert np.max(np.abs(T2)) > 0.5e-3 * SP["Psi_bend"]


def test_rotation_vector_of_quaternions():
    th = jnp.array([0.3, -0.2, 0.5])
    a = jnp.linalg.norm(th)
    q = jnp.concatenate([jnp.cos(a / 2)[None], jnp.sin(a / 2) * th / a])
    np.testing.assert_allclose(rotation_vector(q), th, rtol=1e-12)
    np.testing.assert_allclose(rotation_vector(-q), th, rtol=1e-12)  # same rotation
    np.testing.assert_allclose(rotation_vector(jnp.array([1.0, 0, 0, 0])), 0.0)
    g = jax.jacobian(rotation_vector)(jnp.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(g[:, 1:], 2 * np.eye(3))  # finite at the identity


# --- gradients ----------------------------------------------------------------------------


def _loaded_pair_state():
    """A joint loaded in all modes (well inside the rupture surface)."""
    sim = pair_sim(v1=(0.01, 0.001, -0.0005), w0=(40.0, 1.0, -0.5), w1=(0, -1.0, 0.5))
    drive(sim, n=N_STEPS)
    assert dj.joints.intact(sim.state) == 1
    return sim


def test_gradient_of_the_joint_loads_wrt_the_stiffnesses():
    sim = _loaded_pair_state()
    names = ("Psi_n_trac", "Psi_t", "Psi_bend", "Psi_twist")
    weights = jnp.array([1.0, 1.0, 1.0, 1e3, 1e3, 1e3, 1e3, 1e3, 1e3])

    def loads(*vals):
        sp = dict(sim.params.species)
        for name, v in zip(names, vals):
            sp[name] = jnp.full_like(sp[name], v)
        params = dataclasses.replace(sim.params, species=sp)
        P = sim.state.particles
        F, T, _, _ = pair_forces(sim.model, params, P, P.mass, P.v, P.w, sim.state.nbrs,
                                 sim.state.pair)
        return jnp.sum(weights * jnp.concatenate([F[0], T[0], T[1] * jnp.array([7.0, 3.0, 1.0])]))

    assert_grad_matches_fd(loads, tuple(jnp.asarray(SP[k]) for k in names))


def test_gradient_of_a_bonded_rollout():
    # grain 1 free, bonded to the fixed grain 0, launched sideways and spinning
    x = np.array([[0.0, 0.0, 0.0], [2 * R, 0.0, 0.0]])
    P = dj.make_particles(x, radius=R, density=2500.0, blocked=[True, False],
                          velocity=[[0, 0, 0], [0.002, 0.01, 0.0]],
                          angular_velocity=[[0, 0, 0], [3.0, 0, 10.0]])
    sim = dj.Simulation.create(P, laws=LAWS, species=SP, gravity=(0, 0, 0), orientation=True)
    sim.state = dj.create_joints(sim.model, sim.state, params=sim.params)
    names = ("Psi_n_trac", "Psi_t", "Psi_bend")

    def final(*vals):
        sp = dict(sim.params.species)
        for name, v in zip(names, vals):
            sp[name] = jnp.full_like(sp[name], v)
        params = dataclasses.replace(sim.params, species=sp)
        s, _ = dj.rollout(sim.model, params, sim.state, 2, 25)  # stays in traction
        obs = s.particles.x[1, 0] * 1e4 + s.particles.x[1, 1] * 1e3 + s.particles.w[1, 2] * 1e-3
        return obs, jnp.sum((s.pair["joint"] > 0) & (s.nbrs.idx[0] < s.particles.n))  # intact

    # value, gradient and the central differences from one compiled value_and_grad
    intact = assert_value_and_grad_matches_fd(final, tuple(jnp.asarray(SP[k]) for k in names))
    assert int(intact) == 1  # the joint carried the load through the rollout


# --- engine: rebuilds, never-created joints, cantilever, validation --------------------


def _chain(n_regen, skin):
    n = 4
    x = np.stack([np.arange(n) * 2 * R, np.zeros(n), np.zeros(n)], 1)
    rng = np.random.default_rng(1)
    v = np.array([0.05, 0.02, 0.0]) + 2e-4 * rng.normal(size=(n, 3))
    w = 0.2 * rng.normal(size=(n, 3))
    P = dj.make_particles(x, radius=R, density=2500.0, velocity=v, angular_velocity=w)
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping(),
                                                           tangential="spring_slider",
                                                           joint="delenne"),
                               species={**SP, "alpha_n": 0.1, "mu": 0.3, "K_t": 5e3},
                               dt=DT * 5, gravity=(0, 0, 0), orientation=True, skin=skin,
                               n_regen=n_regen)
    sim.state = dj.create_joints(sim.model, sim.state, distance=1e-9, params=sim.params)
    assert dj.joints.intact(sim.state) == n - 1
    return sim


def test_joints_survive_rebuilds_and_do_not_depend_on_their_frequency():
    a, b = _chain(None, 0.02 * R), _chain(1, 0.02 * R)
    ra = a.run(1000, every=100, fields=("x", "q", "w"), progress=False)
    rb = b.run(1000, every=100, fields=("x", "q", "w"), progress=False)
    assert 3 <= int(a.state.n_rebuilds) < 100 and int(b.state.n_rebuilds) == 1000
    assert dj.joints.intact(a.state) == dj.joints.intact(b.state) == 3
    for f in ("x", "q", "w"):
        np.testing.assert_allclose(ra[f], rb[f], rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(dj.joints.joint_pairs(a.state), [[0, 1], [1, 2], [2, 3]])


def test_without_a_joint_the_ordinary_laws_act():
    # InteractionModel.evaluate with the joint slot but a zero (never created or broken)
    # joint state gives exactly the outputs and state of the same model without the slot
    base = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider",
                               rolling="rolling", cohesion="uniform")
    with_j = dataclasses.replace(base, joint="delenne")
    rng = np.random.default_rng(3)
    C = 16
    n = rng.normal(size=(C, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    g = dict(D_n=jnp.asarray(rng.uniform(-2e-6, 2e-6, C)), n=jnp.asarray(n),
             v_rel=jnp.asarray(rng.normal(size=(C, 3)) * 1e-2),
             w_rel=jnp.asarray(rng.normal(size=(C, 3))), m_eff=jnp.full(C, 6e-7),
             R_eff=jnp.full(C, R / 2), R_i=jnp.full(C, R), R_j=jnp.full(C, R))
    g["v_n"] = jnp.sum(g["v_rel"] * g["n"], 1)
    g["v_t"] = g["v_rel"] - g["v_n"][:, None] * g["n"]
    g_j = dict(g, q_i=jnp.asarray(_random_quat(rng, C)), q_j=jnp.asarray(_random_quat(rng, C)))
    p = {k: jnp.full(C, v) for k, v in {**SP, "alpha_n": 0.2, "mu": 0.4, "K_t": 5e3,
                                          "mu_roll": 0.05, "K_roll": 1e-6, "f0": 1e-3,
                                          "D_form": 0.0, "D_rupt": 1e-6}.items()}
    s = {k: jnp.zeros((C,) + sh) for k, sh in with_j.state_spec(3).items()}
    s["xi"] = jnp.asarray(rng.normal(size=(C, 3)) * 1e-7)
    s["bonded"] = jnp.asarray(rng.integers(0, 2, C), float)
    ev = lambda m, g_, s_: jax.vmap(m.evaluate, in_axes=(0, 0, 0, None))(g_, p, s_, DT)
    out0, s0 = ev(base, g, {k: s[k] for k in base.state_spec(3)})
    out1, s1 = ev(with_j, g_j, s)
    for k in out0:
        np.testing.assert_array_equal(out0[k], out1[k])
    for k in s0:
        np.testing.assert_array_equal(s0[k], s1[k])
    np.testing.assert_array_equal(s1["joint"], 0.0)


def test_cantilever_under_gravity_bends_down_and_stays_intact():
    # 10 grains in a row along x, grain 0 clamped (blocked), undamped joints: starting from
    # rest the tip oscillates between 0 and twice the static sag (first maximum ≈ step 2500)
    n, Psi_bend = 10, 1e-2
    x = np.stack([np.arange(n) * 2 * R, np.zeros(n), np.zeros(n)], 1)
    P = dj.make_particles(x, radius=R, density=2500.0, blocked=np.arange(n) == 0)
    sim = dj.Simulation.create(P, laws=LAWS, species={**SP, "Psi_bend": Psi_bend},
                               orientation=True)
    sim.state = dj.create_joints(sim.model, sim.state, params=sim.params)
    assert dj.joints.intact(sim.state) == n - 1
    r = sim.run(3000, every=20, fields=("x",), progress=False)
    y = r["x"][:, :, 1]
    assert dj.joints.intact(sim.state) == n - 1
    assert np.all(y[:, -1] <= 1e-12)
    k = int(np.argmin(y[:, -1]))
    assert 0 < k < len(y) - 1  # a true minimum
    assert np.all(np.diff(y[k]) < 0)  # deflection grows along the beam
    # static sag from the joint rotations θ_k = M_k/Ψ_bend (shear compliance negligible):
    # the joint k at x = (2k+1)R carries M_k = m g R Σ_{m>k} (2(m−k)−1)
    m, g = float(P.mass[0]), 9.81
    static = sum(m * g * R * sum(2 * (q - k_) - 1 for q in range(k_ + 1, n)) / Psi_bend
                 * (2 * (n - 1) - 2 * k_ - 1) * R for k_ in range(n - 1))
    assert -y[k, -1] == pytest.approx(2 * static, rel=0.05)


def test_validation():
    with pytest.raises(ValueError, match="joint"):
        dj.InteractionModel("linear", joint="glue")
    P = dj.make_particles(np.array([[0.0, 0, 0], [2 * R, 0, 0]]), radius=R, density=2500.0)
    with pytest.raises(ValueError, match="orientation=True"):
        dj.Simulation.create(P, laws=LAWS, species=SP, dt=DT)
    with pytest.raises(ValueError, match="Psi_n_trac"):
        dj.Simulation.create(P, laws=LAWS, species={**SP, "Psi_n_trac": 0.0}, dt=DT,
                             orientation=True)
    with pytest.raises(ValueError, match="Mb_rupt"):
        dj.Simulation.create(P, laws=LAWS, species={k: v for k, v in SP.items()
                                                    if k != "Mb_rupt"}, dt=DT, orientation=True)
    x3 = np.array([[0.0, 0, 0], [2 * R, 0, 0], [20 * R, 0, 0]])
    P3 = dj.make_particles(x3, radius=R, density=2500.0)
    sim = dj.Simulation.create(P3, laws=LAWS, species=SP, dt=DT, orientation=True)
    with pytest.raises(ValueError, match="joint law"):
        dj.create_joints(dataclasses.replace(sim.model, laws=dj.InteractionModel("linear")),
                         sim.state)
    st = dj.create_joints(sim.model, sim.state, pairs=np.array([[1, 0]]))
    assert dj.joints.intact(st) == 1
    with pytest.raises(ValueError, match=r"pairs\[1\] = \(1, 2\) is not in the neighbour"):
        dj.create_joints(sim.model, sim.state, pairs=np.array([[0, 1], [2, 1]]))
    with pytest.raises(ValueError, match="distinct grains"):
        dj.create_joints(sim.model, sim.state, pairs=np.array([[1, 1]]))
    # walls never carry joints (grain–grain only)
    assert not any(k.startswith("joint") for k in LAWS.state_spec(3, walls=True))
    assert not any(k.startswith("Psi") for k in LAWS.required_params(walls=True))
    # the list range covers the traction stretch at rupture
    assert sim.model.cutoff >= 2 * R + SP["Fn_rupt"] / SP["Psi_n_trac"]
