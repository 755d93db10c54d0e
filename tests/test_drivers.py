"""Wall and clump drivers (thesis §2.3.5.1, tables 2.3–2.4): position functions followed
exactly, force-driven walls and clumps in equilibrium with the grains, ramps, clumps in a
mono-periodic cell. Driven walls and clumps are JAX-engine physics: ``engine="jax"``."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import drivers as D

SP = dict(K_n=1e3, alpha_n=0.3, mu=0.3, K_t=2e2)
LAWS = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")


def one_grain(walls, dt=1e-5, gravity=(0, 0, 0), x=((0.0, 5e-3, 0.0),)):
    P = dj.make_particles(np.array(x), 5e-4, density=2500.0)
    return dj.Simulation.create(P, LAWS, SP, walls=walls, dt=dt, gravity=gravity,
                                space=dj.free((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05)),
                                engine="jax")


def test_position_drivers_follow_their_law_exactly():
    w = dj.plane_walls([[0, 0, 0]] * 3, [[0, 1, 0]] * 3)
    w = D.drive(w, 0, x=D.cyclic(2e-3, 40.0, 0.3), y="fixed", z=D.velocity(0.01))
    w = D.drive(w, 1, x=D.after(0.05, 2e-3))
    w = D.drive(w, 2, y="fixed")
    sim = one_grain(w)
    r = sim.run(1000, every=10, fields=("t", "wall_point", "wall_velocity"), progress=False)
    t = r["t"]
    np.testing.assert_allclose(r["wall_point"][:, 0, 0],
                               2e-3 * (np.cos(40 * t + 0.3) - np.cos(0.3)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(r["wall_velocity"][:, 0, 0], -2e-3 * 40 * np.sin(40 * t + 0.3),
                               atol=1e-14)
    np.testing.assert_allclose(r["wall_point"][:, 0, 2], 0.01 * t, atol=1e-15)
    np.testing.assert_array_equal(r["wall_point"][:, 0, 1], 0.0)
    np.testing.assert_allclose(r["wall_point"][:, 1, 0], np.where(t > 2e-3, 0.05 * (t - 2e-3), 0),
                               atol=1e-15)
    np.testing.assert_array_equal(r["wall_point"][:, 2], np.zeros_like(r["wall_point"][:, 2]))


def test_ramp_force_on_a_free_wall():
    # no grain touches it, no gravity: m a = min(R t, F_max)
    w = D.drive(dj.plane_walls([[0, -0.04, 0]], [[0, 1, 0]]), x=D.ramp(2.0, 1e-2), mass=1e-3)
    sim = one_grain(w)
    r = sim.run(2000, every=100, fields=("t", "wall_point"), progress=False)
    t = r["t"]
    m, R, Fm = 1e-3, 2.0, 1e-2
    ts = Fm / R  # 5e-3 s: saturation
    x = np.where(t < ts, R * t**3 / (6 * m),
                 R * ts**3 / (6 * m) + R * ts**2 / (2 * m) * (t - ts) + Fm / (2 * m) * (t - ts) ** 2)
    np.testing.assert_allclose(r["wall_point"][:, 0, 0], x, rtol=2e-3, atol=1e-12)


def test_driver_validation():
    w = dj.plane_walls([[0, 0, 0]], [[0, 1, 0]])
    with pytest.raises(ValueError, match="driver"):
        D.drive(w, y="spin")
    with pytest.raises(ValueError, match="mass"):
        D.drive(w, y=D.force(1.0), mass=-1.0)
    with pytest.raises(ValueError, match="out of range"):
        D.drive(w, 3, y="fixed")


@pytest.mark.slow
def test_force_driven_lid_settles_to_load_equal_force_plus_weight():
    rng = np.random.default_rng(0)
    n = 4
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * 1.05e-3
    R = rng.uniform(0.45e-3, 0.5e-3, len(x))
    P = dj.make_particles(x, R, density=2500.0)
    L = n * 1.05e-3
    box = dj.box_walls([0, 0, 0], [L, 3 * L, L])
    lid = dj.plane_walls([[0, n * 1.05e-3 + 2e-4, 0]], [[0, -1, 0]])
    F = 5e-3  # N, about 6 times the weight of the grains
    lid = D.drive(lid, x="fixed", y=D.force(-F), z="fixed", mass=2e-5)
    sim = dj.Simulation.create(P, LAWS, SP, walls=box + lid, dt_fraction=0.1, engine="jax")
    sim.run(20000, progress=False)
    load = float(sim.state.wall_force[5, 1])  # force of the grains on the lid (up)
    assert load == pytest.approx(F + 2e-5 * 9.81, rel=1e-3)
    weight = float(np.sum(np.asarray(P.mass))) * 9.81
    assert float(sim.state.wall_force[2, 1]) == pytest.approx(-(weight + load), rel=1e-3)
    assert abs(float(sim.state.walls.velocity[5, 1])) < 1e-4
    np.testing.assert_array_equal(np.asarray(sim.state.walls.point[5, [0, 2]]), 0.0)


def test_automatic_wall_mass():
    P = dj.make_particles(np.array([[0.0, 5e-3, 0.0], [2e-3, 5e-3, 0.0]]), 5e-4, density=2500.0)
    lid = D.drive(dj.plane_walls([[0, 0.02, 0]], [[0, -1, 0]]), y=D.force(-1e-3))
    sim = dj.Simulation.create(P, LAWS, SP, walls=lid)
    m = float(np.mean(np.asarray(P.mass)))
    assert float(sim.state.walls.mass[0]) == pytest.approx(2 ** (2 / 3) * m, rel=1e-12)


def clump_scene(v_x=0.0, F_down=0.0, periodic=False, n_base=12):
    """A rough base of blocked grains, a 3-grain clump above it."""
    d = 1e-3
    base = np.array([[(k + 0.5) * d, 0.5 * d, 0.0] for k in range(n_base)])
    shoe = np.array([[2.5 * d, 1.6 * d, 0.0], [3.5 * d, 1.6 * d, 0.0], [4.5 * d, 1.6 * d, 0.0]])
    x = np.concatenate([base, shoe])
    P = dj.make_particles(x, 0.5 * d, density=2500.0, blocked=np.arange(len(x)) < n_base)
    P, cl = dj.make_clumps(P, [np.arange(n_base, n_base + 3)])
    cl = D.drive(cl, 0, x=D.velocity(v_x), y=D.force(-F_down), z="fixed")
    space = (dj.mono_periodic((0, -2e-3, -2e-3), (n_base * d, 6e-3, 2e-3), axis=0) if periodic
             else dj.free((-2e-3, -2e-3, -2e-3), ((n_base + 2) * d, 6e-3, 2e-3)))
    return dj.Simulation.create(P, LAWS, SP, space=space, dt_fraction=0.1, clumps=cl,
                                engine="jax"), n_base


@pytest.mark.slow
def test_clump_moves_rigidly_and_rests_on_the_base_with_its_weight_plus_force():
    sim, nb = clump_scene(F_down=2e-4)
    off = np.asarray(sim.state.clumps.offset)[nb:]
    sim.run(20000, progress=False)
    x = np.asarray(sim.state.particles.x)[nb:]
    np.testing.assert_allclose(x - np.asarray(sim.state.clumps.point)[0], off, atol=1e-15)
    M = float(sim.state.clumps.mass[0])
    Fy = float(sim.state.clump_force[0, 1])  # the base pushes the clump up
    assert Fy == pytest.approx(M * 9.81 + 2e-4, rel=1e-3)
    assert abs(float(sim.state.clumps.velocity[0, 1])) < 1e-4


@pytest.mark.slow
def test_clump_free_fall_is_exact_and_members_are_blocked():
    sim, nb = clump_scene()
    P = sim.state.particles
    sim.state = dataclasses.replace(sim.state, clumps=dataclasses.replace(
        sim.state.clumps, point=sim.state.clumps.point.at[0, 1].add(3e-3)))
    sim.state = dj.refresh_accelerations(sim.model, sim.params, sim.state)
    y0 = float(sim.state.clumps.point[0, 1])
    r = sim.run(400, every=40, fields=("t", "clump_point"), progress=False)  # before landing
    np.testing.assert_allclose(r["clump_point"][:, 0, 1], y0 - 0.5 * 9.81 * r["t"] ** 2,
                               rtol=0, atol=1e-12)
    assert np.all(np.asarray(sim.state.particles.blocked)[nb:])


@pytest.mark.slow
def test_clump_crosses_the_periodic_boundary():
    # a loaded shoe driven along the periodic X axis over the rough base (trafficability
    # geometry): its grains are wrapped into the cell and it keeps sliding on the base
    # images across the boundary
    sim, nb = clump_scene(v_x=0.05, F_down=2e-3, periodic=True)
    L = 12e-3
    r = sim.run(36000, every=200, fields=("x", "clump_point", "clump_force"), progress=False)
    cx = r["clump_point"][:, 0, 0]
    assert cx[-1] - cx[0] > L  # more than a full period
    xm = r["x"][:, nb:, 0]
    assert np.all((xm >= 0) & (xm < L))
    F = r["clump_force"][20:, 0]
    M = float(sim.state.clumps.mass[0])
    assert np.mean(F[:, 1]) == pytest.approx(M * 9.81 + 2e-3, rel=0.05)  # carried by the base
    assert np.mean(F[:, 0]) < 0  # the base resists the motion
    crossing = np.nonzero(np.any(xm[:, :] < 1e-3, axis=1) & np.any(xm > L - 1e-3, axis=1))[0]
    assert len(crossing) and np.all(np.abs(F[np.maximum(crossing - 20, 0), 1]) > 0)
