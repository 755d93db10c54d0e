"""Contact adhesion in a model (thesis §2.2.2.1): Hertz + DMT/JKR pull-off (eq. 2.5) as
cohesion laws, the simplified JKR law (eq. 2.6) as a normal law with its bond status;
slip threshold on the repulsive part (eq. 2.16); engine pull test; gradients; bad input.
JKR and DMT are JAX-engine laws: the runs pin ``engine="jax"``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from _gradcheck import assert_grad_matches_fd, assert_value_and_grad_matches_fd
from dem_jax.laws import cohesion as coh
from dem_jax.laws import contact
from dem_jax.laws.geometry import pair_geometry
from dem_jax.simulation import interaction_range

R1 = R2 = 5e-4            # m
W_ADH, K_JKR = 0.05, 1e5  # J/m², N/m² (soft, so that D_rupt ≈ 18 µm spans many steps)
E, NU = 1e7, 0.3


def geometry(D_n, R_i=R1, R_j=R2, v_i=(0.0, 0.0, 0.0), dim=3):
    """i at the origin, j on +x at gap D_n; i moves at v_i, j at rest; masses 1 mg."""
    dr = jnp.zeros(dim).at[0].set(-(R_i + R_j + D_n))
    z = jnp.zeros(dim)
    return pair_geometry(dr, jnp.float64(R_i), jnp.float64(R_j), jnp.asarray(v_i, float)[:dim],
                         z, jnp.zeros(3), jnp.zeros(3), 1e-6, 1e-6)


def jkr_complete(D_n, R_eff, w=W_ADH, K=K_JKR):
    """Independent numpy transcription of eq. 2.6 for an active bond (0 beyond D_rupt)."""
    Dr = (R_eff * (6 * np.pi * w) ** 2 / (4 * K**2)) ** (1 / 3)
    d = np.clip(Dr - np.asarray(D_n, float), 0.0, None)
    return K * R_eff**0.5 * d**1.5 - np.sqrt(6 * np.pi * w * K) * R_eff**0.75 * d**0.75


# --- laws in the model -----------------------------------------------------------------


@pytest.mark.parametrize("law, f", [("dmt", 2.0), ("jkr", 1.5)])
def test_hertz_plus_pull_off(law, f):
    m = dj.InteractionModel("hertz", None, cohesion=law)
    assert m.required_params() == ("E", "nu", "w_adh") and m.state_spec(3) == {}
    E_star = float(dj.laws.contact.hertz_modulus(E, NU, E, NU))
    p = dict(E_star=E_star, w_adh=W_ADH)
    R = R1 * R2 / (R1 + R2)
    Ds = np.concatenate([-np.geomspace(1e-5, 1e-12, 200), [0.0]])
    F = np.asarray(jax.jit(jax.vmap(lambda D: m.evaluate(geometry(D), p, {}, 1e-6)[0]["F_n"]))(
        jnp.asarray(Ds)))
    hertz = 4 / 3 * E_star * np.sqrt(R) * np.clip(-Ds, 0, None) ** 1.5
    np.testing.assert_allclose(F, hertz - f * np.pi * R * W_ADH, rtol=1e-12, atol=1e-16)
    # pull-off (eq. 2.5): the most attractive force of the contact, reached at D_n → 0⁻
    assert F.min() == pytest.approx(-f * np.pi * R * W_ADH, rel=1e-12)
    assert F[-1] == pytest.approx(-f * np.pi * R * W_ADH, rel=1e-14)
    # no force once the grains do not touch (state-free: forms/breaks at D_n = 0)
    assert float(m.evaluate(geometry(1e-9), p, {}, 1e-6)[0]["F_n"]) == 0.0


def test_jkr_simplified_pull_off_and_split():
    m = dj.InteractionModel("jkr_simplified", None)
    assert m.state_spec(3) == {"bonded": ()}
    assert set(m.required_params()) == {"K_jkr", "w_adh"}
    R_i, R_j = 4e-4, 6e-4
    R = R_i * R_j / (R_i + R_j)
    p = dict(K_jkr=K_JKR, w_adh=W_ADH)
    Dr = float(coh.jkr_rupture_distance(R, W_ADH, K_JKR))
    Ds = np.linspace(-3 * Dr, Dr * (1 - 1e-9), 4001)
    ev = jax.jit(jax.vmap(lambda D: m.evaluate(geometry(D, R_i, R_j), p,
                                               {"bonded": jnp.float64(1.0)}, 1e-6)[0]["F_n"]))
    F = np.asarray(ev(jnp.asarray(Ds)))
    np.testing.assert_allclose(F, jkr_complete(Ds, R), rtol=1e-10, atol=1e-16)
    # minimum = JKR pull-off −1.5 π R γ (eq. 2.5 with f = 1.5)
    assert F.min() == pytest.approx(-1.5 * np.pi * R * W_ADH, rel=1e-5)
    # split: F_rep = K√R δ^{3/2}, F_adh ≤ 0, K_tan = max(dF/dδ, 0)
    D = -0.5 * Dr
    g = geometry(D, R_i, R_j)
    F_rep, K_tan, s, F_adh = contact.jkr_simplified_normal(g, p, {"bonded": jnp.float64(0.0)})
    assert float(s["bonded"]) == 1.0  # formed at contact
    assert float(F_rep) == pytest.approx(K_JKR * np.sqrt(R) * (Dr - D) ** 1.5, rel=1e-12)
    assert float(F_adh) < 0
    dFdd = jax.grad(lambda d: coh.jkr_simplified(dict(D_n=Dr - d, R_eff=jnp.float64(R)), p,
                                                 {"bonded": 1.0})[0])(jnp.float64(Dr - D))
    assert float(K_tan) == pytest.approx(max(float(dFdd), 0.0), rel=1e-10)
    # near rupture dF/dδ < 0 (→ −∞): the damping stiffness is 0 there, finite everywhere
    _, K_tan, _, _ = contact.jkr_simplified_normal(geometry(Dr * (1 - 1e-6), R_i, R_j), p,
                                               {"bonded": jnp.float64(1.0)})
    assert float(K_tan) == 0.0
    # with w_adh = 0 it is Hertz with K_jkr = 4/3 E*, gradients finite
    p0 = dict(K_jkr=K_JKR, w_adh=0.0)
    F0 = m.evaluate(geometry(-1e-6, R_i, R_j), p0, {"bonded": jnp.float64(0.0)}, 1e-6)[0]["F_n"]
    assert float(F0) == pytest.approx(K_JKR * np.sqrt(R) * 1e-9, rel=1e-12)
    gr = jax.grad(lambda w, K: m.evaluate(geometry(-1e-6, R_i, R_j), dict(K_jkr=K, w_adh=w),
                                          {"bonded": jnp.float64(1.0)}, 1e-6)[0]["F_n"],
                  argnums=(0, 1))(0.0, K_JKR)
    assert all(np.isfinite(float(x)) for x in gr)


def test_friction_threshold_uses_the_repulsive_part():
    # slipping Coulomb (K_t |v_t| ≫ μ F): |F_t| = μ (F_n − F_coh) (eq. 2.16)
    mu, R = 0.4, R1 * R2 / (R1 + R2)
    m = dj.InteractionModel("jkr_simplified", None, tangential="coulomb")
    p = dict(K_jkr=K_JKR, w_adh=W_ADH, mu=mu, K_t=1e6)
    Dr = float(coh.jkr_rupture_distance(R, W_ADH, K_JKR))
    for D in (-2 * Dr, 0.0, 0.5 * Dr):   # repulsive total, attractive at contact, in the gap
        out, _ = m.evaluate(geometry(D, v_i=(0.0, 0.3, 0.0)), p, {"bonded": jnp.float64(1.0)},
                            1e-6)
        F_rep = K_JKR * np.sqrt(R) * (Dr - D) ** 1.5
        assert float(jnp.linalg.norm(out["F_t"])) == pytest.approx(mu * F_rep, rel=1e-12)
        assert float(out["F_t"][1]) < 0  # opposes the sliding of i
    assert float(out["F_n"]) < 0  # the gap case: the total force pulls, friction still acts
    # Hertz + DMT: threshold = μ × Hertz force, not μ × max(F_n, 0)
    m = dj.InteractionModel("hertz", None, tangential="coulomb", cohesion="dmt")
    E_star = float(dj.laws.contact.hertz_modulus(E, NU, E, NU))
    out, _ = m.evaluate(geometry(-1e-9, v_i=(0.0, 0.3, 0.0)),
                        dict(E_star=E_star, w_adh=W_ADH, mu=mu, K_t=1e6), {}, 1e-6)
    hertz = 4 / 3 * E_star * np.sqrt(R) * 1e-9 ** 1.5
    assert float(out["F_n"]) < 0
    assert float(jnp.linalg.norm(out["F_t"])) == pytest.approx(mu * hertz, rel=1e-12)


def test_walls_are_not_adhesive_with_jkr_simplified():
    # cohesive=False (grain–wall pairs): w_adh is ignored, the law is Hertz-like
    m = dj.InteractionModel("jkr_simplified", None)
    p = dict(K_jkr=K_JKR, w_adh=W_ADH)
    for D, expect in ((1e-7, 0.0), (-1e-6, K_JKR * np.sqrt(R1) * 1e-9)):
        g = dict(geometry(D), R_eff=jnp.float64(R1))
        out, _ = m.evaluate(g, p, {"bonded": jnp.float64(1.0)}, 1e-6, cohesive=False)
        assert float(out["F_n"]) == pytest.approx(expect, rel=1e-12, abs=0.0)


# --- engine ----------------------------------------------------------------------------


def pull_sim(R_a, R_b, laws, overlap=5e-6, **species):
    """Both grains blocked; grain 1 is driven at +0.1 m/s along X (1e-7 m per step)."""
    x = np.array([[0.0, 0.0, 0.0], [R_a + R_b - overlap, 0.0, 0.0]])
    P = dj.make_particles(x, radius=[R_a, R_b], density=2500.0, blocked=True,
                          velocity=[[0, 0, 0], [0.1, 0, 0]])
    sp = dict(K_jkr=K_JKR, w_adh=W_ADH)
    sp.update(species)
    return dj.Simulation.create(P, laws=laws, species=sp, dt=1e-6, gravity=(0, 0, 0),
                                engine="jax")


def gap_and_force(sim, n):
    r = sim.run(n, every=1, fields=("x", "pair_idx", "pair_F_n"), progress=False)
    R = np.asarray(sim.state.particles.radius)
    D_n = np.linalg.norm(r["x"][:, 1] - r["x"][:, 0], axis=1) - R.sum()
    valid = r["pair_idx"][:, 0, :] < 2
    return D_n, np.where(valid, r["pair_F_n"], 0.0).sum(axis=1)


def reverse(sim):
    P = sim.state.particles
    sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(
        P, v=P.v.at[1, 0].multiply(-1.0)))


@pytest.mark.parametrize("R_a, R_b", [(5e-4, 5e-4), (4e-4, 6e-4)])
def test_jkr_pull_test_with_hysteresis(R_a, R_b):
    R = R_a * R_b / (R_a + R_b)
    sim = pull_sim(R_a, R_b, dj.InteractionModel("jkr_simplified", None))
    Dr = float(coh.jkr_rupture_distance(R, W_ADH, K_JKR))
    assert sim.model.cutoff >= R_a + R_b + Dr  # the stretched bond stays listed
    D_n, F = gap_and_force(sim, 400)  # from −5 µm to +35 µm > D_rupt ≈ 16–18 µm
    bond = D_n < Dr - 1e-9
    assert (bond & (D_n > 1e-9)).sum() > 100  # many steps stretched in the gap
    np.testing.assert_allclose(F[bond], jkr_complete(D_n[bond], R), rtol=1e-9, atol=1e-15)
    assert np.all(F[bond & (D_n > 0)] < 0)
    assert np.all(F[D_n > Dr + 1e-9] == 0.0)  # broken at D_rupt
    assert float(sim.state.pair["bonded"].max()) == 0.0
    # approach: no re-formation before contact, then the bonded law again
    reverse(sim)
    D_b, F_b = gap_and_force(sim, 400)
    assert np.all(F_b[D_b > 1e-9] == 0.0)
    touch = D_b <= 0
    assert touch.sum() > 10
    np.testing.assert_allclose(F_b[touch], jkr_complete(D_b[touch], R), rtol=1e-9, atol=1e-15)


def test_dmt_engine_force_equals_law_and_breaks_at_contact():
    laws = dj.InteractionModel("hertz", None, cohesion="dmt")
    sim = pull_sim(R1, R2, laws, E=E, nu=NU)
    assert sim.model.cutoff == pytest.approx(2 * R1)  # contact law: no range beyond contact
    D_n, F = gap_and_force(sim, 100)
    R = R1 * R2 / (R1 + R2)
    E_star = float(dj.laws.contact.hertz_modulus(E, NU, E, NU))
    c = D_n <= 0
    assert 10 < c.sum() < 100
    np.testing.assert_allclose(
        F[c], 4 / 3 * E_star * np.sqrt(R) * (-D_n[c]) ** 1.5 - 2 * np.pi * R * W_ADH, rtol=1e-9)
    assert np.all(F[~c] == 0.0)


def test_range_and_time_step():
    laws = dj.InteractionModel("jkr_simplified", dj.Damping())
    sp = dict(K_jkr=[K_JKR, 2 * K_JKR], w_adh=[W_ADH, 0.5 * W_ADH], alpha_n=0.1)
    r = interaction_range(laws, sp, R_max=6e-4)
    assert r == pytest.approx(float(coh.jkr_rupture_distance(3e-4, W_ADH, K_JKR)), rel=1e-12)
    with pytest.raises(ValueError, match="R_max"):
        interaction_range(laws, sp)
    assert interaction_range(dj.InteractionModel("hertz", cohesion="jkr"), {"w_adh": 1.0}) == 0.0
    P = dj.make_particles(np.array([[0.0, 0, 0], [1.1e-3, 0, 0]]), radius=5e-4, density=2500.0)
    params = dj.make_params(laws, 1, 0, dict(K_jkr=K_JKR, w_adh=W_ADH, alpha_n=0.1))
    dt_c = dj.critical_time_step(laws, params, P, v_max=1.0)
    m_eff = float(P.mass[0]) / 2
    hertz = float(dj.hertz_contact_duration(m_eff, 2.5e-4, 0.75 * K_JKR, 1.0))
    K_eq = 0.75 * K_JKR ** (2 / 3) * (6 * np.pi * W_ADH) ** (1 / 3) * 2.5e-4 ** (2 / 3)
    assert dt_c == pytest.approx(min(hertz, np.pi * np.sqrt(m_eff / K_eq)), rel=1e-12)
    assert 0 < dt_c <= hertz
    # more adhesion, stiffer well: shorter or equal estimate
    params2 = dj.make_params(laws, 1, 0, dict(K_jkr=K_JKR, w_adh=1e3 * W_ADH, alpha_n=0.1))
    assert dj.critical_time_step(laws, params2, P) < dt_c


@pytest.mark.slow
def test_grad_of_jkr_rollout_matches_fd():
    # two free grains in adhesive contact, pushed apart slowly: the bond holds, they
    # oscillate about the force-free overlap; the final separation is smooth in w_adh, K_jkr
    R = 5e-4
    x = np.array([[0.0, 0.0, 0.0], [2 * R - 2e-6, 0.0, 0.0]])
    P = dj.make_particles(x, radius=R, density=2500.0, velocity=[[-1e-3, 0, 0], [1e-3, 0, 0]])
    laws = dj.InteractionModel("jkr_simplified", dj.Damping())
    sim = dj.Simulation.create(P, laws=laws, species=dict(K_jkr=K_JKR, w_adh=W_ADH, alpha_n=0.1),
                               dt=2e-6, gravity=(0, 0, 0), engine="jax")
    model, params, state = sim.model, sim.params, sim.state

    def sep(w, K):
        sp = {**params.species, "w_adh": jnp.full((1,), w), "K_jkr": jnp.full((1,), K)}
        final, D = dj.rollout(model, dataclasses.replace(params, species=sp), state, 5, 100,
                              observe=lambda s: s.particles.x[1, 0] - s.particles.x[0, 0] - 2 * R)
        return final.particles.x[1, 0] - final.particles.x[0, 0], (final.pair["bonded"].max(),
                                                                    D.max())

    # value, gradient, central differences and the unperturbed run's contact record, all
    # from one compiled value_and_grad
    bonded, D_max = assert_value_and_grad_matches_fd(sep, (W_ADH, K_JKR))
    assert float(bonded) == 1.0 and float(D_max) < 0  # held contact


@pytest.mark.parametrize("normal, cohesion", [("jkr_simplified", None), ("hertz", "dmt"),
                                              ("hertz", "jkr")])
def test_law_gradients_match_fd_away_from_kinks(normal, cohesion):
    # kinks: D_n = 0 (DMT/JKR pull-off switch, δ = D_rupt for eq. 2.6) and the damping
    # stiffness K_tan = max(dF/dδ, 0); sample overlaps on the stable branch, moving grains
    m = dj.InteractionModel(normal, dj.Damping(), cohesion=cohesion)
    E_star = float(dj.laws.contact.hertz_modulus(E, NU, E, NU))
    for D in (-3e-6, -1e-5, -4e-5):
        g = geometry(D, 4e-4, 6e-4, v_i=(-0.01, 0.02, 0.0))  # separating: F_dis < 0

        def F_n(w, K):
            p = dict(w_adh=w, K_jkr=K, E_star=K * E_star / K_JKR, alpha_n=0.2)
            return m.evaluate(g, p, {"bonded": jnp.float64(1.0)}, 1e-6)[0]["F_n"]

        p = dict(w_adh=W_ADH, K_jkr=K_JKR, E_star=E_star, alpha_n=0.2)
        F_dis = dj.laws.damping.viscous(g, p, 1.0)
        assert float(F_n(W_ADH, K_JKR)) - float(F_n(0.0, K_JKR)) < 0 and float(F_dis) < 0
        assert_grad_matches_fd(F_n, (W_ADH, K_JKR))


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize("name, value", [("w_adh", -0.1), ("K_jkr", 0.0), ("K_jkr", np.nan)])
def test_bad_adhesion_parameters(name, value):
    with pytest.raises(ValueError, match=name):
        pull_sim(R1, R2, dj.InteractionModel("jkr_simplified", None), **{name: value})


def test_bad_adhesion_configuration():
    with pytest.raises(ValueError, match="w_adh"):
        pull_sim(R1, R2, dj.InteractionModel("hertz", None, cohesion="dmt"), E=E, nu=NU,
                 w_adh=-1.0)
    with pytest.raises(ValueError, match="cohesion"):
        dj.InteractionModel("jkr_simplified", cohesion="jkr")
    with pytest.raises(ValueError, match="normal"):
        dj.InteractionModel("jkrs")
