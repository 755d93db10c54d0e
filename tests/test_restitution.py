"""Restitution ↔ α_n mapping (dem_jax.laws.damping) for every normal law and damping
convention, checked against binary collisions simulated by dem_jax (issue 12, items 12,
13, 6).

Measured e = |v_rel,after| / |v_rel,before| of two equal spheres head-on (R = 1 mm,
ρ = 2500 kg/m³, 1 m/s relative), no gravity; one compiled rollout per law and convention,
α_n varied as a traced parameter.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax.laws import damping as D

R, RHO, V = 1e-3, 2500.0, 1.0
SPECIES = {"linear": dict(K_n=1e4), "hertz": dict(E=1e8, nu=0.3)}
CONV = {"clipped": dj.Damping(), "attractive": dj.Damping(allow_attractive=True)}


def _collide(normal, conv, alphas, dt_fraction, dtype=np.float64, phase=0.37, span=1.6):
    """Measured restitution for each α_n (one rollout compiled per call)."""
    laws = dj.InteractionModel(normal, CONV[conv])
    m_eff = RHO * 4 / 3 * math.pi * R**3 / 2
    if normal == "linear":
        t_c = float(dj.contact_duration(m_eff, SPECIES[normal]["K_n"]))
    else:
        Es = float(dj.laws.contact.hertz_modulus(1e8, 0.3, 1e8, 0.3))
        t_c = float(dj.hertz_contact_duration(m_eff, R / 2, Es, V))
    dt = dt_fraction * t_c
    gap = phase * V * dt  # first overlap `phase` of a step after the first drift
    x = np.array([[-R - gap / 2, 0, 0], [R + gap / 2, 0, 0]], dtype)
    vel = np.array([[V / 2, 0, 0], [-V / 2, 0, 0]], dtype)
    P = dj.make_particles(x, R, density=RHO, velocity=vel, dtype=dtype)
    space = dj.free((-10 * R, -5 * R, -5 * R), (10 * R, 5 * R, 5 * R))
    n = int(math.ceil(span * t_c / dt))
    out = []
    for a in np.atleast_1d(alphas):
        sim = dj.Simulation.create(P, laws=laws, species=dict(SPECIES[normal], alpha_n=float(a)),
                                   dt=dt, gravity=(0.0, 0.0, 0.0), space=space)
        st, _ = dj.rollout_jit(sim.model, sim.params, sim.state, 1, n,
                               observe=_no_obs)
        v = np.asarray(st.particles.v, float)
        out.append((v[1, 0] - v[0, 0]) / V)
    return np.array(out), sim


def _no_obs(s):
    return jnp.zeros(())


E_CASES = (0.2, 0.5, 0.9)


@pytest.mark.parametrize("conv", CONV)
@pytest.mark.parametrize("normal", D.COVERED)
def test_mapping_matches_simulated_collision(normal, conv):
    """At dt = 0.05 % of the contact duration the simulated e equals the requested one
    within 1e-3 (the integrator's own error, O(dt), is then ≈ 1e-4)."""
    alpha = D.alpha_from_restitution(np.array(E_CASES), normal, CONV[conv])
    e_sim, _ = _collide(normal, conv, alpha, 5e-4)
    np.testing.assert_allclose(e_sim, E_CASES, atol=1e-3)


def test_zero_restitution_hertz_attractive():
    """e = 0 (α_n = √(5/6)): the pair never separates; 10 contact durations after the
    impact the grains creep apart at < 1e-3 of the impact velocity."""
    a = D.alpha_from_restitution(0.0, "hertz", CONV["attractive"])
    e_sim, sim = _collide("hertz", "attractive", a, 0.02, span=10.0)
    assert abs(e_sim[0]) < 1e-3


def test_default_call_is_eq_2_58_and_hertz_table_matches_issue():
    """The legacy call keeps eq. 2.58; the clipped Hertz restitution of the legacy α_n is
    what issue 12 measured (0.299, 0.444, 0.608, 0.793, 0.893, 0.978)."""
    e = np.array([0.2, 0.4, 0.6, 0.8, 0.9, 0.98])
    a = dj.alpha_from_restitution(e)
    le = np.log(e)
    np.testing.assert_allclose(a, -le / np.sqrt(le**2 + np.pi**2), rtol=1e-14)
    np.testing.assert_allclose(D.restitution_from_alpha(a, "linear", CONV["attractive"]), e,
                               rtol=1e-12)
    got = D.restitution_from_alpha(a, "hertz", CONV["clipped"])
    np.testing.assert_allclose(got, [0.299, 0.444, 0.608, 0.793, 0.893, 0.978], atol=1.5e-3)
    assert np.all(np.abs(got - e) > 1e-3)  # why the mapping per law is needed


@pytest.mark.parametrize("conv", CONV)
@pytest.mark.parametrize("normal", D.COVERED)
def test_mapping_is_monotone_and_consistent(normal, conv):
    d = CONV[conv]
    lo, inc = D.restitution_range(normal, d)
    e = np.linspace(lo if inc else lo + 1e-3, 1.0, 400)
    a = D.alpha_from_restitution(e, normal, d)
    assert np.all(np.diff(a) < 0) and a[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all((a >= 0) & (a < 1))
    np.testing.assert_allclose(D.restitution_from_alpha(a, normal, d), e, atol=1e-6)
    # against a direct solution of the dimensionless contact ODE (no table)
    pick = a[::57]
    np.testing.assert_allclose(D._solve(pick, normal, d.allow_attractive), e[::57], atol=2e-6)


def test_closed_form_limits():
    # linear attractive: the solver reproduces the closed form (validates the ODE solver)
    a = np.array([0.05, 0.3, 0.6, 0.9])
    np.testing.assert_allclose(D._solve(a, "linear", True),
                               np.exp(-a * np.pi / np.sqrt(1 - a**2)), atol=1e-7)
    # clipped linear at critical damping: x = t e^{−t}, force x + 2x' = (2 − t) e^{−t}
    # vanishes at t = 2, where |x'| = e^{−2}
    assert D._solve(np.array([1.0]), "linear", False)[0] == pytest.approx(math.exp(-2), abs=1e-7)
    # attractive Hertz: e = 0 from √(5/6) on
    assert D.restitution_from_alpha(0.92, "hertz", CONV["attractive"]) == 0.0
    assert D.alpha_from_restitution(0.0, "hertz", CONV["attractive"]) == pytest.approx(
        math.sqrt(5 / 6))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -0.1, 1.01])
def test_bad_restitution_raises(bad):
    with pytest.raises(ValueError, match=r"restitution e must be in"):
        dj.alpha_from_restitution(bad)
    with pytest.raises(ValueError, match=r"restitution e must be in \(0.1353, 1\]"):
        D.alpha_from_restitution(bad if bad == bad and bad > 1 else 0.1, "linear",
                                 CONV["clipped"])


def test_unreachable_and_uncovered():
    with pytest.raises(ValueError, match=r"e must be in \(0, 1\]"):
        dj.alpha_from_restitution(0.0)  # needs α_n = 1 (critical), outside [0, 1)
    with pytest.raises(ValueError, match=r"\(0.1196, 1\]"):
        D.alpha_from_restitution(0.1, "hertz", CONV["clipped"])
    for law in ("plastic", "jkr_simplified"):
        with pytest.raises(ValueError, match="mapping covers normal"):
            D.alpha_from_restitution(0.5, law, CONV["clipped"])
    with pytest.raises(ValueError, match="alpha_n must be in"):
        dj.restitution_from_alpha(math.nan)
    # an InteractionModel carries the law and the convention
    m = dj.InteractionModel("hertz", dj.Damping())
    assert D.alpha_from_restitution(0.5, m) == D.alpha_from_restitution(0.5, "hertz", dj.Damping())


def test_float32_collision():
    """Library precision: float32 arrays (explicit under x64), linear clipped e = 0.5 at
    dt = 0.2 % Δt_c; tolerance 2e-3 (integrator error 0.9e-3 there, rounding ≈ 1e-5)."""
    a = D.alpha_from_restitution(0.5, "linear", CONV["clipped"])
    e_sim, sim = _collide("linear", "clipped", a, 2e-3, dtype=np.float32)
    assert sim.state.particles.x.dtype == np.float32
    assert abs(e_sim[0] - 0.5) < 2e-3


@pytest.mark.xfail(strict=True, reason="issue 12 item 13 open: at the default dt the dashpot "
                   "sees the half-step velocity and switches on at first overlap; the error "
                   "is 3e-2 (linear, 5 % Δt_c) / 6e-3 (Hertz, 2 %), see README time step")
@pytest.mark.parametrize("normal", D.COVERED)
def test_default_dt_reaches_1e_3(normal):
    alpha = D.alpha_from_restitution(np.array([0.2, 0.5]), normal, CONV["clipped"])
    frac = 0.05 if normal == "linear" else 0.02
    errs = [np.abs(_collide(normal, "clipped", alpha, frac, phase=ph)[0] - [0.2, 0.5]).max()
            for ph in (0.1, 0.5, 0.9)]
    assert max(errs) < 1e-3
