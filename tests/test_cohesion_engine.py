"""Cohesion laws wired into the engine: two-grain pull test with hysteresis (figs. 2.12–2.13),
walls never cohesive, neighbour range includes the rupture distance. The pull tests and the
wall test run on both engines (``engine`` in the test id); the gradient test differentiates
``rollout``, which is the JAX engine. The JAX cases and the gradient are marked ``slow``
(compilation-bound, several seconds each)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from _engines import both_engines_jax_slow, used
from _gradcheck import assert_grad_matches_fd
from dem_jax.laws import capillary_force, capillary_rupture_distance

V_B, THETA, GAMMA = 1e-12, 0.1, 0.072


def pull_sim(R1, R2, cohesion="capillary", engine="jax", **species):
    # both grains blocked: grain 1 is driven at a prescribed velocity along X
    x = np.array([[0.0, 0.0, 0.0], [R1 + R2 - 1e-6, 0.0, 0.0]])
    P = dj.make_particles(x, radius=[R1, R2], density=2500.0, blocked=True,
                          velocity=[[0, 0, 0], [0.1, 0, 0]])
    sp = dict(K_n=1e4, alpha_n=0.1, theta=THETA, gamma=GAMMA, D_form=0.0, V_b=V_B)
    sp.update(species)
    laws = dj.InteractionModel("linear", dj.Damping(), cohesion=cohesion)
    return dj.Simulation.create(P, laws=laws, species=sp, dt=1e-6, gravity=(0, 0, 0),
                                engine=engine)


def gap_and_force(sim, n):
    r = sim.run(n, every=10, fields=("x", "pair_idx", "pair_F_n"), progress=False)
    R = np.asarray(sim.state.particles.radius)
    D_n = np.linalg.norm(r["x"][:, 1] - r["x"][:, 0], axis=1) - R.sum()
    valid = r["pair_idx"][:, 0, :] < 2
    F = np.where(valid, r["pair_F_n"], 0.0).sum(axis=1)
    return D_n, F


@pytest.mark.parametrize("R1, R2", [(5e-4, 5e-4), (4e-4, 6e-4)])
@both_engines_jax_slow
def test_capillary_pull_test_with_hysteresis(R1, R2, engine):
    sim = used(pull_sim(R1, R2, engine=engine), engine)
    D_rupt = float(capillary_rupture_distance(V_B, THETA))
    assert sim.model.cutoff >= R1 + R2 + D_rupt  # the list sees the whole bridge
    D_n, F = gap_and_force(sim, 2000)  # separates to 0.2 mm > D_rupt = 0.105 mm
    gap = (D_n > 1e-7) & (D_n < D_rupt - 1e-7)
    assert gap.sum() > 50
    np.testing.assert_allclose(F[gap], capillary_force(D_n[gap], R1, R2, V_B, THETA, GAMMA),
                               rtol=1e-9)
    assert np.all(F[D_n > D_rupt + 1e-7] == 0.0)
    # approach again: no bridge until contact (D_form = 0), then repulsion
    P = sim.state.particles
    sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(
        P, v=P.v.at[1, 0].set(-0.1)))
    D_back, F_back = gap_and_force(sim, 2100)
    assert np.all(F_back[D_back > 1e-7] == 0.0)
    assert np.any(D_back < 0) and np.all(F_back[D_back < -1e-7] > 0)


@both_engines_jax_slow
def test_uniform_cohesion_forms_at_D_form_and_breaks_at_D_rupt(engine):
    sim = used(pull_sim(5e-4, 5e-4, cohesion="uniform", engine=engine, f0=1e-4, D_form=0.0,
                        D_rupt=5e-5), engine)
    D_n, F = gap_and_force(sim, 1000)
    np.testing.assert_allclose(F[(D_n > 1e-7) & (D_n < 5e-5 - 1e-7)], -1e-4)
    assert np.all(F[D_n > 5e-5 + 1e-7] == 0.0)


@both_engines_jax_slow
def test_walls_are_never_cohesive(engine):
    P = dj.make_particles(np.array([[0.0, 5.01e-4, 0.0]]), radius=5e-4, density=2500.0,
                          blocked=True)
    laws = dj.InteractionModel("linear", dj.Damping(), cohesion="uniform")
    sim = dj.Simulation.create(P, laws=laws, walls=dj.plane_walls([[0, 0, 0]], [[0, 1, 0]]),
                               species=dict(K_n=1e4, alpha_n=0.1, f0=1.0, D_form=1e-5, D_rupt=1e-4),
                               dt=1e-6, gravity=(0, 0, 0), engine=engine)
    used(sim, engine)
    r = sim.run(10, every=10, fields=("wall_force",), progress=False)
    assert np.all(r["wall_force"] == 0.0) and sim.state.wall_pair == {}


def test_bad_cohesion_parameters():
    with pytest.raises(ValueError, match="cohesion"):
        dj.InteractionModel("linear", cohesion="glue")
    with pytest.raises(ValueError, match="D_form"):
        pull_sim(5e-4, 5e-4, cohesion="uniform", f0=1e-4, D_form=1e-4, D_rupt=5e-5)
    with pytest.raises(ValueError, match="theta"):
        pull_sim(5e-4, 5e-4, theta=2.0)


def test_capillary_curves_figure(tmp_path):
    from dem_jax.scenes import capillary
    c = capillary.curves()
    for V, (D, F) in c.items():
        np.testing.assert_allclose(D[-1], capillary_rupture_distance(V, 0.0))
        F0 = F[np.argmin(np.abs(D))]
        assert abs(-F0 / 5e-4 - 0.4) < 0.02  # κ ≈ 0.4 N/m (eq. 3.23)
    assert (tmp_path / "c.png").exists() is False
    capillary.plot(str(tmp_path / "c.png"))
    assert (tmp_path / "c.png").stat().st_size > 1000


@pytest.mark.slow
def test_grad_of_wet_rollout_wrt_gamma_theta_and_K_n():
    # two free grains bonded by a bridge and given separating velocities: the bridge pulls
    # them back into contact and they oscillate; the final separation depends smoothly on
    # γ, θ and K_n
    R = 5e-4
    x = np.array([[0.0, 0.0, 0.0], [2 * R - 1e-7, 0.0, 0.0]])
    P = dj.make_particles(x, radius=R, density=2500.0, velocity=[[-0.02, 0, 0], [0.02, 0, 0]])
    laws = dj.InteractionModel("linear", dj.Damping(), cohesion="capillary")
    sim = dj.Simulation.create(P, laws=laws, species=dict(K_n=1e4, alpha_n=0.1, theta=0.2,
                               gamma=0.072, D_form=0.0, V_b=1e-12), dt=1e-6, gravity=(0, 0, 0),
                               engine="jax")
    model, params, state = sim.model, sim.params, sim.state

    def sep(gamma, theta, K_n):
        sp = {**params.species, "gamma": jnp.full((1,), gamma), "theta": jnp.full((1,), theta),
              "K_n": jnp.full((1,), K_n)}
        final, _ = dj.rollout(model, dataclasses.replace(params, species=sp), state, 10, 100,
                              observe=lambda s: s.t)
        return final.particles.x[1, 0] - final.particles.x[0, 0]

    assert_grad_matches_fd(sep, (0.072, 0.2, 1e4))
