"""Restitution ↔ α_n mapping (dem_jax.laws.damping) for every normal law and damping
convention, checked against binary collisions simulated by dem_jax (issue 12, items 12,
13, 6).

Measured e = |v_rel,after| / |v_rel,before| of two equal spheres head-on (R = 1 mm,
ρ = 2500 kg/m³, 1 m/s relative), no gravity; one compiled rollout per law and convention,
α_n varied as a traced parameter.
"""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax.laws import damping as D

from _engines import both_engines, used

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


# --- at the default dt (issue 12 item 13) ----------------------------------------------------
# e over [0.15, 0.9] (clipped: reachable from 0.1353 linear, 0.1196 Hertz), three contact
# phases. Max |e − e_req| measured (float64 and float32, both engines alike): linear 3.7e-3
# at its default 5 % Δt_c, Hertz 1.5e-4 at 2 % (was 3.2e-2 / 6.0e-3 with the half-step
# velocity over whole steps; README, time step).
DEFAULT_TOL = {"linear": 6e-3, "hertz": 4e-4}
SPACE = dj.free((-10 * R, -5 * R, -5 * R), (10 * R, 5 * R, 5 * R))  # one compile per law


def _steps(laws):
    """Steps of a collision run at the default dt: 1.6 contact durations."""
    return int(math.ceil(1.6 / laws.dt_fraction))


def _collide_default(normal, alphas, engine, dtype, phases=(0.1, 0.5, 0.9)):
    """Measured e (len(phases), len(alphas)) at the default dt of ``Simulation.create``;
    one simulation, its α_n and first gap replaced (one compile)."""
    laws = dj.InteractionModel(normal, CONV["clipped"])
    space = SPACE
    vel = np.array([[V / 2, 0, 0], [-V / 2, 0, 0]], dtype)
    x0 = np.array([[-R, 0, 0], [R, 0, 0]], dtype)
    P = dj.make_particles(x0 * 1.01, R, density=RHO, velocity=vel, dtype=dtype)
    sim = dj.Simulation.create(P, laws=laws, species=dict(SPECIES[normal], alpha_n=0.1),
                               gravity=(0.0, 0.0, 0.0), space=space, engine=engine)
    used(sim, engine)
    params, state = sim.params, sim.state
    dt = float(params.dt)  # the default dt (Hertz: impact at 1 m/s)
    t_c = dt / laws.dt_fraction
    n = _steps(laws)
    out = np.zeros((len(phases), len(alphas)))
    for k, ph in enumerate(phases):
        gap = ph * V * dt  # first overlap `ph` of a step after the first drift
        x = x0 + np.array([[-gap / 2, 0, 0], [gap / 2, 0, 0]], dtype)
        st = dataclasses.replace(state, particles=dataclasses.replace(
            state.particles, x=jnp.asarray(x)))
        for m, a in enumerate(alphas):
            sp = dict(params.species, alpha_n=jnp.full_like(params.species["alpha_n"], a))
            sim.params, sim.state = dataclasses.replace(params, species=sp), st
            if engine == "jax":
                st_end, _ = dj.rollout_jit(sim.model, sim.params, st, 1, n, observe=_no_obs)
                v = np.asarray(st_end.particles.v)
            else:
                v = sim.run(n, every=n, fields=("v",), progress=False)["v"][-1]
            assert v.dtype == dtype
            v = v.astype(float)
            out[k, m] = (v[1, 0] - v[0, 0]) / V
    return out, dt / t_c


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("normal", D.COVERED)
@both_engines
def test_default_dt_restitution(normal, dtype, engine):
    """Clipped damping (the default) at the default dt: |e − e_req| below DEFAULT_TOL (the
    half-step velocity over whole steps gave 3.2e-2 linear, 6.0e-3 Hertz)."""
    e = np.array([0.15, 0.3, 0.5, 0.9])
    alpha = D.alpha_from_restitution(e, normal, CONV["clipped"])
    got, frac = _collide_default(normal, alpha, engine, dtype)
    assert frac == pytest.approx(0.05 if normal == "linear" else 0.02)
    err = np.abs(got - e).max()
    print(f"{normal} {engine} {np.dtype(dtype).name}: max |e - e_req| {err:.2e}")
    assert err < DEFAULT_TOL[normal]


@pytest.mark.parametrize("dtype", [np.float64, np.float32], ids=["f64", "f32"])
@pytest.mark.parametrize("normal", D.COVERED)
@both_engines
def test_static_contact_not_softened(normal, dtype, engine):
    """A grain at rest on a fixed one under gravity, placed at the analytic equilibrium
    overlap (m g = K_n δ, or (4/3)E*√R_eff δ^{3/2}), strongly damped (α_n = 0.6), default
    dt, ≥ 200 steps: it stays there (the dashpot's velocity predictor uses the grains' total
    acceleration, 0 at rest; a predictor from the pair's own force alone would soften the
    contact by 1 + α_n π dt/Δt_c, 9 % here)."""
    m = RHO * 4 / 3 * math.pi * R**3
    g = 9.81
    if normal == "linear":
        sp = dict(K_n=10.0)
        delta = m * g / sp["K_n"]
    else:
        sp = dict(E=1e5, nu=0.3)
        Es = float(dj.laws.contact.hertz_modulus(1e5, 0.3, 1e5, 0.3))
        delta = (3 * m * g / (4 * Es * math.sqrt(R / 2))) ** (2 / 3)
    x = np.array([[0, 0, 0], [0, 2 * R - delta, 0]], dtype)
    P = dj.make_particles(x, R, density=RHO, blocked=np.array([True, False]), dtype=dtype)
    laws = dj.InteractionModel(normal, CONV["clipped"])
    sim = dj.Simulation.create(P, laws=laws, species=dict(sp, alpha_n=0.6),
                               gravity=(0.0, -g, 0.0), space=SPACE, engine=engine)
    used(sim, engine)
    n = _steps(laws)  # the collision test's run: the same compiled rollout
    reps = int(math.ceil(200 / n))
    if engine == "jax":
        st = sim.state
        for _ in range(reps):
            st, _ = dj.rollout_jit(sim.model, sim.params, st, 1, n, observe=_no_obs)
        xe, ve = np.asarray(st.particles.x, float), np.asarray(st.particles.v, float)
    else:
        res = sim.run(reps * n, every=reps * n, fields=("x", "v"), progress=False)
        xe, ve = res["x"][-1].astype(float), res["v"][-1].astype(float)
    d = 2 * R - (xe[1, 1] - xe[0, 1])
    tol = 1e-9 if dtype == np.float64 else 2e-3
    assert abs(d / delta - 1) < tol
    assert abs(ve[1, 1]) < tol * delta / float(sim.params.dt)
