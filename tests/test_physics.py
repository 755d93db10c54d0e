"""System-level physics validation (float64, see conftest.py).

Each test builds a tiny scene with the public API, runs it with ``Simulation.run`` and
compares with a closed-form (or independently integrated) result:

1. Hertz impacts (two spheres, sphere on a wall): δ_max, F_max, contact duration.
2. Linear spring–dashpot restitution vs α_n, with and without the attractive tail.
3. A sphere (3D) and a disk (2D) launched sliding on a floor: deceleration μg, friction
   opposing the slip, final rolling velocity 5v0/7 (sphere) and 2v0/3 (disk), ωR = v.
4. Energy conservation of an undamped, frictionless linear system in a closed box with gravity.
5. 2D/3D consistency of an in-plane collision.
6. Mass factor κ_m: weight m g on the wall, free fall at g/κ.
7. Blocked grains keep their velocity and still push others.
8. Grains that start out of neighbour-list range.

Each test names the engine it validates: the scenes the native engine covers (impacts,
restitution, friction on a wall, the energy of a walled box) run on both (``engine`` in the
test id), the others on the JAX engine. Tests marked ``slow`` (left out by ``make test-fast``)
cost more than ~5 s each, mostly the compilation of their scene by the JAX engine.
"""

import dataclasses

import numpy as np
import pytest

import dem_jax as dj
from _engines import both_engines, both_engines_jax_slow, on_both, used

G = 9.81


def _zero_crossing(t, d, k):
    """Time at which d (sampled at t) crosses zero between samples k and k+1 (linear)."""
    return t[k] + (t[k + 1] - t[k]) * d[k] / (d[k] - d[k + 1])


def _contact_interval(t, d):
    """(t_in, t_out) of the single contact in the overlap series d (<0: in contact)."""
    on = np.nonzero(d < 0)[0]
    assert on.size > 0, "no contact happened"
    a, b = on[0], on[-1]
    assert np.all(d[a:b + 1] < 0), "more than one contact"
    assert a > 0 and b + 1 < d.size, "contact not fully recorded"
    return _zero_crossing(t, d, a - 1), _zero_crossing(t, d, b)


def _hertz_reference(m_eff, R_eff, E_star, v):
    d_max = (15.0 * m_eff * v**2 / (16.0 * E_star * np.sqrt(R_eff))) ** 0.4
    F_max = 4.0 / 3.0 * E_star * np.sqrt(R_eff) * d_max**1.5
    t_c = 2.9432 * d_max / v
    return d_max, F_max, t_c


# ---------------------------------------------------------------------------------------
# 1. Hertz impacts
# ---------------------------------------------------------------------------------------

R_G, E_G, NU_G, RHO_G = 1e-3, 70e9, 0.22, 2500.0  # glass bead


@both_engines_jax_slow
def test_hertz_impact_two_spheres(engine):
    v = 0.5  # relative approach speed [m/s]
    gap = 1e-5
    x = np.array([[-R_G - gap / 2, 0.0, 0.0], [R_G + gap / 2, 0.0, 0.0]])
    P = dj.make_particles(x, R_G, density=RHO_G, velocity=[[v / 2, 0, 0], [-v / 2, 0, 0]])
    m = float(P.mass[0])
    m_eff, R_eff = m / 2, R_G / 2
    E_star = E_G / (2.0 * (1.0 - NU_G**2))
    d_max, F_max, t_c = _hertz_reference(m_eff, R_eff, E_star, v)
    np.testing.assert_allclose(dj.hertz_contact_duration(m_eff, R_eff, E_star, v), t_c, rtol=1e-4)

    dt = t_c / 200
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("hertz", damping=None),
                               species=dict(E=E_G, nu=NU_G), dt=dt, gravity=(0, 0, 0),
                               engine=engine)
    used(sim, engine)
    n = int((gap / v + 1.3 * t_c) / dt)
    res = sim.run(n, every=1, fields=("t", "x", "v", "pair_F_n"), progress=False)
    d = np.linalg.norm(res["x"][:, 0] - res["x"][:, 1], axis=1) - 2 * R_G
    t_in, t_out = _contact_interval(res["t"], d)
    err_d = -d.min() / d_max - 1
    err_F = res["pair_F_n"].max() / F_max - 1
    err_t = (t_out - t_in) / t_c - 1
    print(f"hertz pair: d_max err {err_d:.2e}, F_max err {err_F:.2e}, t_c err {err_t:.2e}")
    assert abs(err_d) < 1e-2 and abs(err_F) < 1e-2 and abs(err_t) < 1e-2
    # elastic: the grains separate with the approach speed reversed
    np.testing.assert_allclose(res["v"][-1, :, 0], [-v / 2, v / 2], rtol=1e-3)


@both_engines_jax_slow
def test_hertz_impact_sphere_on_wall(engine):
    v = 0.5
    E_w, nu_w = 210e9, 0.3  # steel wall: E* mixes grain and wall moduli
    gap = 1e-5
    P = dj.make_particles([[0.0, R_G + gap, 0.0]], R_G, density=RHO_G, velocity=[[0, -v, 0]])
    walls = dj.plane_walls([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    m = float(P.mass[0])
    E_star = 1.0 / ((1 - NU_G**2) / E_G + (1 - nu_w**2) / E_w)
    d_max, F_max, t_c = _hertz_reference(m, R_G, E_star, v)
    np.testing.assert_allclose(dj.hertz_contact_duration(m, R_G, E_star, v), t_c, rtol=1e-4)

    dt = t_c / 200
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("hertz", damping=None),
                               species=dict(E=E_G, nu=NU_G), walls=walls,
                               wall_params=dict(E=E_w, nu=nu_w), dt=dt, gravity=(0, 0, 0),
                               engine=engine)
    used(sim, engine)
    n = int((gap / v + 1.3 * t_c) / dt)
    res = sim.run(n, every=1, fields=("t", "x", "v", "wall_force"), progress=False)
    d = res["x"][:, 0, 1] - R_G
    t_in, t_out = _contact_interval(res["t"], d)
    # force of the grain on the wall points into the wall (−Y)
    assert np.all(res["wall_force"][:, 0, 1] <= 0)
    err_d = -d.min() / d_max - 1
    err_F = -res["wall_force"][:, 0, 1].min() / F_max - 1
    err_t = (t_out - t_in) / t_c - 1
    print(f"hertz wall: d_max err {err_d:.2e}, F_max err {err_F:.2e}, t_c err {err_t:.2e}")
    assert abs(err_d) < 1e-2 and abs(err_F) < 1e-2 and abs(err_t) < 1e-2
    np.testing.assert_allclose(res["v"][-1, 0, 1], v, rtol=1e-3)


# ---------------------------------------------------------------------------------------
# 2. Linear spring–dashpot restitution
# ---------------------------------------------------------------------------------------

ALPHAS = np.array([0.05, 0.2, 0.4, 0.6])


def _restitution_sim(allow_attractive, engine, steps_per_contact=1000):
    """One simulation, one pair per α_n (species s = pair s), pairs far apart; returns e."""
    R, K, m, v = 1e-3, 1e3, 1e-5, 0.2
    S = ALPHAS.size
    gap = 2e-6
    x, vel = [], []
    for s in range(S):
        y = 10 * R * s
        x += [[-R - gap / 2, y, 0.0], [R + gap / 2, y, 0.0]]
        vel += [[v / 2, 0, 0], [-v / 2, 0, 0]]
    P = dj.make_particles(np.array(x), R, mass=m, velocity=np.array(vel),
                          species=np.repeat(np.arange(S), 2))
    m_eff = m / 2
    dt_c = dj.contact_duration(m_eff, K)
    dt = dt_c / steps_per_contact
    laws = dj.InteractionModel("linear", dj.Damping(allow_attractive=allow_attractive))
    sim = used(dj.Simulation.create(P, laws=laws, species=dict(K_n=K, alpha_n=ALPHAS), dt=dt,
                                    gravity=(0, 0, 0), engine=engine), engine)
    n = int((gap / v + 1.5 * dt_c) / dt)
    res = sim.run(n, every=n, fields=("x", "v"), progress=False)
    vf = res["v"][-1].reshape(S, 2, 3)
    xf = res["x"][-1].reshape(S, 2, 3)
    assert np.all(xf[:, 1, 0] - xf[:, 0, 0] > 2 * R), "a pair is still in contact"
    return (vf[:, 1, 0] - vf[:, 0, 0]) / v


def _clipped_restitution_rk4(alphas, h=2e-4):
    """e of m δ̈ = −max(K δ + ν δ̇, 0), ν = 2α√(mK), δ(0) = 0, δ̇(0) = 1, integrated with RK4
    (units m = K = 1) until δ returns to 0."""
    a = np.asarray(alphas, float)
    nu = 2.0 * a

    def f(y):
        d, dd = y
        return np.array([dd, -np.maximum(d + nu * dd, 0.0)])

    y = np.array([np.zeros_like(a), np.ones_like(a)])
    e = np.full(a.shape, np.nan)
    for _ in range(int(10.0 / h)):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y_new = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        ended = np.isnan(e) & (y_new[0] < 0)
        e[ended] = -y_new[1][ended]  # free flight after the force vanished: δ̇ constant
        y = y_new
        if not np.any(np.isnan(e)):
            break
    assert not np.any(np.isnan(e))
    return e


@both_engines_jax_slow
def test_restitution_attractive_tail_allowed(engine):
    e = _restitution_sim(True, engine)
    e_ref = dj.restitution_from_alpha(ALPHAS)
    np.testing.assert_allclose(e_ref, np.exp(-ALPHAS * np.pi / np.sqrt(1 - ALPHAS**2)))
    err = e / e_ref - 1
    print("restitution (attractive allowed) rel. err:", err)
    assert np.all(np.abs(err) < 5e-3)
    np.testing.assert_allclose(dj.alpha_from_restitution(e_ref), ALPHAS, rtol=1e-12)


@both_engines
def test_restitution_clipped(engine):
    e = _restitution_sim(False, engine)
    e_ref = _clipped_restitution_rk4(ALPHAS)
    err = e / e_ref - 1
    print("restitution (clipped) e:", e, "ref:", e_ref, "rel. err:", err)
    assert np.all(np.abs(err) < 5e-3)
    assert np.all(e_ref > dj.restitution_from_alpha(ALPHAS))
    assert np.all(e > dj.restitution_from_alpha(ALPHAS))


# ---------------------------------------------------------------------------------------
# 3. Sliding → rolling on a floor
# ---------------------------------------------------------------------------------------


def _sliding_run(dim, tangential, K_t, engine, v0=0.5, mu=0.4):
    R, K_n = 1e-3, 1e4
    if dim == 3:
        P0 = dj.make_particles([[0.0, 0.0, 0.0]], R, density=RHO_G)
    else:
        P0 = dj.make_particles([[0.0, 0.0]], R, density=RHO_G, disk_length=1e-3)
    m = float(P0.mass[0])
    y0 = R - m * G / K_n  # static overlap: no bounce
    x0 = np.zeros((1, dim))
    x0[0, 1] = y0
    vel = np.zeros((1, dim))
    vel[0, 0] = v0
    P = dj.make_particles(x0, R, mass=m, velocity=vel)
    walls = dj.plane_walls([np.zeros(dim)], [np.eye(dim)[1]])
    dt = dj.contact_duration(m, K_n) / 50
    I_ratio = 0.4 if dim == 3 else 0.5  # I / (m R²)
    v_end = v0 / (1 + I_ratio)  # 5v0/7 or 2v0/3
    t_slide = (v0 - v_end) / (mu * G)
    every = 10
    n = every * int(1.6 * t_slide / (dt * every))
    gravity = -G * np.eye(dim)[1]
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping(),
                                                           tangential=tangential),
                               species=dict(K_n=K_n, alpha_n=0.3, mu=mu, K_t=K_t), walls=walls,
                               dt=dt, gravity=gravity, engine=engine)
    used(sim, engine)
    res = sim.run(n, every=every, fields=("t", "x", "v", "w", "wall_force"), progress=False)
    return res, dict(R=R, m=m, v0=v0, mu=mu, v_end=v_end, t_slide=t_slide, dt=dt)


@pytest.mark.parametrize("dim,tangential,K_t,engine", [
    *on_both(3, "spring_slider", 2857.0, jax_slow=True),
    # regularization viscosity [N.s/m]: slip-velocity scale μmg/K_t ~ 1e-4 m/s
    *on_both(3, "coulomb", 0.5, jax_slow=True),
    pytest.param(2, "spring_slider", 2857.0, "jax", marks=pytest.mark.slow),  # 2D: JAX only
])
def test_sliding_to_rolling(dim, tangential, K_t, engine):
    res, c = _sliding_run(dim, tangential, K_t, engine)
    R, v0, mu, v_end, t_s = c["R"], c["v0"], c["mu"], c["v_end"], c["t_slide"]
    t, vx = res["t"], res["v"][:, 0, 0]
    wz = res["w"][:, 0, -1]
    slip = vx + wz * R  # contact-point velocity along X (ω_z < 0 when rolling to +X)
    sliding = (t > 0.1 * t_s) & (t < 0.85 * t_s)
    assert np.all(slip[sliding] > 0)
    # deceleration μ g while sliding
    decel = -np.polyfit(t[sliding], vx[sliding], 1)[0]
    err_a = decel / (mu * G) - 1
    # the friction force on the grain (minus the force on the wall) opposes the slip (+X)
    F_grain = -res["wall_force"][:, 0]
    assert np.all(F_grain[sliding, 0] < 0)
    np.testing.assert_allclose(-F_grain[sliding, 0] / F_grain[sliding, 1], mu, rtol=1e-3)
    # the normal load stays m g (no bounce)
    np.testing.assert_allclose(F_grain[:, 1], c["m"] * G, rtol=1e-2)
    # final rolling without slipping
    late = t > 1.3 * t_s
    v_fin = vx[late].mean()
    err_v = v_fin / v_end - 1
    err_roll = np.abs(slip[late]).max() / v_end
    print(f"{dim}D {tangential}: decel err {err_a:.2e}, v_end err {err_v:.2e}, "
          f"max |v - ωR|/v_end {err_roll:.2e}")
    assert abs(err_a) < 2e-2
    assert abs(err_v) < 1e-2
    assert np.all(np.abs(vx[late] / v_end - 1) < 1e-2)
    assert err_roll < 1e-2


# ---------------------------------------------------------------------------------------
# 4. Energy conservation
# ---------------------------------------------------------------------------------------


@both_engines_jax_slow
def test_energy_conservation_box_with_gravity(engine):
    rng = np.random.default_rng(1)
    R, K, rho = 1e-3, 1e3, RHO_G
    L = 8e-3
    lo, hi = np.zeros(3), np.full(3, L)
    # 12 grains on a jittered 3x2x2 lattice, no initial overlap
    grid = np.stack(np.meshgrid(np.arange(3), np.arange(2), np.arange(2), indexing="ij"), -1)
    x = (grid.reshape(-1, 3) + 0.5) * np.array([L / 3, L / 2, L / 2])
    x += rng.uniform(-0.3 * R, 0.3 * R, x.shape)
    x[4] = x[0] + [2.1 * R, 0.0, 0.0]  # one pair starts inside the neighbour-list range
    N = x.shape[0]
    v = rng.normal(0.0, 0.1, (N, 3))
    P = dj.make_particles(x, R, density=rho, velocity=v)
    m = np.asarray(P.mass)
    walls = dj.box_walls(lo, hi, open_top=False)
    dt_c = dj.contact_duration(m[0] / 2, K)
    # Velocity Verlet makes an O(dt^p) energy error at each contact onset/end (the force has
    # a kink at D_n = 0); they add up like a random walk: dt = 1 % of Δt_c gives ~1e-4 over
    # this run, 0.5 % ~5e-6.
    dt = 0.005 * dt_c
    g = np.array([0.0, -G, 0.0])
    # capacity for all pairs: no list re-allocation (and recompilation) during the run
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", damping=None),
                               species=dict(K_n=K), walls=walls, dt=dt, gravity=g,
                               capacity_multiplier=N * (N - 1) / 2, engine=engine)
    used(sim, engine)
    n_steps, every = 100_000, 1000
    res = sim.run(n_steps, every=every, fields=("x", "v"), progress=False)
    X = np.concatenate([x[None], res["x"]])
    V = np.concatenate([v[None], res["v"]])
    wp, wn = np.asarray(walls.point), np.asarray(walls.normal)

    def energy(xf, vf):
        kin = 0.5 * np.sum(m * np.sum(vf * vf, 1))
        pot = np.sum(m * (-(xf - lo) @ g))
        d = np.linalg.norm(xf[:, None] - xf[None], axis=-1) - 2 * R
        iu = np.triu_indices(N, 1)
        ov = np.minimum(d[iu], 0.0)
        el = 0.5 * K * np.sum(ov**2)
        dw = np.einsum("nwd,wd->nw", xf[:, None] - wp[None], wn) - R
        el += 0.5 * K * np.sum(np.minimum(dw, 0.0) ** 2)
        n_contacts = np.sum(ov < 0) + np.sum(dw < 0)
        return kin + pot + el, kin, n_contacts

    E = np.array([energy(X[k], V[k])[0] for k in range(X.shape[0])])
    kin = np.array([energy(X[k], V[k])[1] for k in range(X.shape[0])])
    # the run is eventful: kinetic energy changes a lot and there were contacts
    assert kin.max() > 1.5 * kin.min()
    assert int(sim.state.n_rebuilds) > 0 and sim.n_reallocations == 0
    drift = np.abs(E - E[0]).max() / E[0]
    print(f"energy: max relative deviation over {n_steps} steps = {drift:.2e}")
    assert drift < 1e-4


# ---------------------------------------------------------------------------------------
# 5. 2D / 3D consistency
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_in_plane_collision_2d_equals_3d():
    """Two disks vs two spheres in the XY plane (same masses, same moments of inertia),
    damped linear contact, spring–slider friction, rolling friction, a tilted floor and
    gravity: identical trajectories to round-off."""
    tangential, rolling = "spring_slider", "rolling"
    R, m, K = 1e-3, 1e-5, 1e3
    # centres 2.09 R apart: the pair is in the neighbour list from the start
    x2 = np.array([[-1.0 * R, 1.3 * R], [1.0 * R, 0.7 * R]])
    v2 = np.array([[0.3, -0.05], [-0.2, 0.02]])
    w2 = np.array([[5.0], [-20.0]])
    walls2 = dj.plane_walls([[0.0, -0.5 * R]], [[0.1, 1.0]])
    species = dict(K_n=K, alpha_n=0.2, mu=0.4, K_t=0.8 * K, mu_roll=0.05, K_roll=1e-3)
    laws = dj.InteractionModel("linear", dj.Damping(), tangential=tangential, rolling=rolling)
    dt = dj.contact_duration(m / 2, K) / 60
    n, every = 1200, 20
    out = {}
    for dim in (2, 3):
        pad = lambda a, z: np.concatenate([a, np.full((a.shape[0], 1), z)], 1) if dim == 3 else a
        w = np.concatenate([np.zeros((2, 2)), w2], 1) if dim == 3 else w2
        P = dj.make_particles(pad(x2, 0.0), R, mass=m, velocity=pad(v2, 0.0), angular_velocity=w)
        if dim == 3:  # the same moment of inertia as the disks, so rotations compare too
            P = dataclasses.replace(P, inertia=P.inertia * 1.25)
        walls = dj.plane_walls(pad(np.asarray(walls2.point), 0.0), pad(np.asarray(walls2.normal), 0.0))
        g = np.zeros(dim)
        g[1] = -G
        sim = dj.Simulation.create(P, laws=laws, species=species, walls=walls, dt=dt, gravity=g,
                                   engine="jax")  # rolling friction: JAX engine only
        out[dim] = sim.run(n, every=every, fields=("x", "v", "w", "wall_force"), progress=False)
    r2, r3 = out[2], out[3]
    print(f"2D/3D: max |dx| = {np.abs(r3['x'][..., :2] - r2['x']).max():.1e} m, "
          f"max |dv| = {np.abs(r3['v'][..., :2] - r2['v']).max():.1e} m/s, "
          f"max |dw| = {np.abs(r3['w'][..., 2] - r2['w'][..., 0]).max():.1e} rad/s, "
          f"max wall force {np.abs(r2['wall_force']).max():.1e} N, "
          f"Δv = {np.abs(r2['v'][-1] - v2).max():.2f} m/s, w_end = {r2['w'][-1, :, 0]}")
    # the run contains a pair collision and wall contacts
    assert np.abs(r2["wall_force"]).max() > 0
    np.testing.assert_allclose(r3["x"][..., 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(r3["v"][..., 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(r3["x"][..., :2], r2["x"], rtol=0, atol=1e-12 * R)
    np.testing.assert_allclose(r3["v"][..., :2], r2["v"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r3["w"][..., :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(r3["w"][..., 2], r2["w"][..., 0], rtol=0, atol=1e-9)
    assert np.abs(r2["w"][-1, :, 0] - w2[:, 0]).max() > 10.0  # friction changed the spins
    np.testing.assert_allclose(r3["wall_force"][..., :2], r2["wall_force"], rtol=0, atol=1e-12)
    # something actually happened to the velocities (collision)
    assert np.abs(r2["v"][-1] - v2).max() > 0.05


# ---------------------------------------------------------------------------------------
# 6. Mass factor
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_mass_factor_weight_and_free_fall():
    R, K, m, kappa = 1e-3, 1e3, 1e-5, 4.0
    h = 5e-3
    x = np.array([[0.0, R, 0.0], [10 * R, h, 0.0]])  # grain 0 touches the floor, 1 falls
    P = dj.make_particles(x, R, mass=m)
    walls = dj.plane_walls([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    dt = dj.contact_duration(kappa * m, K) / 50
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                               species=dict(K_n=K, alpha_n=0.5), walls=walls, dt=dt,
                               gravity=(0, -G, 0), mass_factor=kappa, engine="jax")
    every = 10
    n = every * int(0.015 / (dt * every))
    res = sim.run(n, every=every, fields=("t", "x", "wall_force"), progress=False)
    t = res["t"]
    # free fall at g/κ (velocity Verlet is exact for a constant acceleration)
    y1 = res["x"][:, 1, 1]
    np.testing.assert_allclose(y1, h - 0.5 * (G / kappa) * t**2, rtol=0, atol=1e-12)
    assert y1[-1] > R, "the falling grain must not have landed"
    np.testing.assert_allclose(np.asarray(sim.state.particles.a)[1], [0, -G / kappa, 0], rtol=1e-12)
    # settled grain: the wall carries m g (not κ m g), overlap m g / K
    print(f"mass factor: wall load / (m g) - 1 = {-res['wall_force'][-1, 0, 1] / (m * G) - 1:.1e}, "
          f"max |y - (h - g t²/2κ)| = {np.abs(y1 - (h - 0.5 * (G / kappa) * t**2)).max():.1e} m")
    np.testing.assert_allclose(res["wall_force"][-1, 0], [0.0, -m * G, 0.0], rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(R - res["x"][-1, 0, 1], m * G / K, rtol=1e-5)


# ---------------------------------------------------------------------------------------
# 7. Blocked grains
# ---------------------------------------------------------------------------------------


def test_blocked_grain_supports_a_grain_under_gravity():
    R, K, m = 1e-3, 1e3, 1e-5
    x = np.array([[0.0, 0.0, 0.0], [0.0, 2 * R, 0.0]])  # 1 sits on the fixed grain 0
    P = dj.make_particles(x, R, mass=m, blocked=[True, False])
    dt = dj.contact_duration(m, K) / 50
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                               species=dict(K_n=K, alpha_n=0.5), dt=dt, gravity=(0, -G, 0),
                               engine="jax")
    every = 100
    n = every * int(0.01 / (dt * every))
    res = sim.run(n, every=every, fields=("x", "v"), progress=False)
    np.testing.assert_array_equal(res["x"][:, 0], 0.0)
    np.testing.assert_array_equal(res["v"][:, 0], 0.0)
    np.testing.assert_allclose(2 * R - res["x"][-1, 1, 1], m * G / K, rtol=1e-5)
    np.testing.assert_allclose(res["v"][-1, 1], 0.0, atol=1e-9)


def test_blocked_grain_with_prescribed_velocity_pushes():
    R, K, m, vb = 1e-3, 1e3, 1e-5, 0.2
    gap = 1e-4
    x = np.array([[-R - gap, 0.0, 0.0], [R, 0.0, 0.0]])
    P = dj.make_particles(x, R, mass=m, velocity=[[vb, 0, 0], [0, 0, 0]], blocked=[True, False])
    dt_c = dj.contact_duration(m, K)  # a blocked grain behaves as an infinite mass
    dt = dt_c / 200
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", damping=None),
                               species=dict(K_n=K), dt=dt, gravity=(0, 0, 0), engine="jax")
    every = 10
    n = every * int((gap / vb + 2.0 * dt_c) / (dt * every))
    res = sim.run(n, every=every, fields=("t", "x", "v"), progress=False)
    t = res["t"]
    np.testing.assert_allclose(res["x"][:, 0, 0], x[0, 0] + vb * t, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(res["v"][:, 0], np.tile([vb, 0, 0], (t.size, 1)))
    # elastic collision with an infinite mass moving at vb: the free grain leaves at 2 vb
    err = res["v"][-1, 1, 0] / (2 * vb) - 1
    print(f"blocked push: v_free/(2 v_b) - 1 = {err:.2e}")
    assert abs(err) < 1e-3
    np.testing.assert_allclose(res["v"][-1, 1, 1:], 0.0, atol=1e-14)


# ---------------------------------------------------------------------------------------
# 8. Grains that start out of neighbour-list range
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_grains_entering_neighbour_range_from_afar():
    """Two grains 6 R apart approach and collide elastically (velocities exchanged): the
    list starts with no pair in range and must make room when one appears."""
    R, K, m, v = 1e-3, 1e3, 1e-5, 0.5
    P = dj.make_particles([[-3 * R, 0, 0], [3 * R, 0, 0]], R, mass=m,
                          velocity=[[v, 0, 0], [-v, 0, 0]])
    dt_c = dj.contact_duration(m / 2, K)
    dt = dt_c / 100
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", damping=None),
                               species=dict(K_n=K), dt=dt, gravity=(0, 0, 0), engine="jax")
    n = 100 * int((4 * R / (2 * v) + 2 * dt_c) / (100 * dt))
    res = sim.run(n, every=100, fields=("v",), progress=False)
    np.testing.assert_allclose(res["v"][-1, :, 0], [-v, v], rtol=1e-3)
