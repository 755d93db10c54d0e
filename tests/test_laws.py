"""Per-pair interaction laws (thesis §2.2), their evaluation order and parameter tables.

Each law gets (a) an analytic value on a hand-built pair (geometry from
``pair_geometry``), (b) a finite-difference gradient check away from its kinks, with
respect to the geometry, the parameters and the pair state, and (c) invariances: i ↔ j
(opposite force on i), translation plus a common velocity (Galilean), rotation (vectors
rotate with the frame). Then ``InteractionModel.evaluate`` end to end, 2D against 3D,
``make_params`` validation and mixing, and the restitution helpers.
"""

import dataclasses
import itertools
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import dem_jax as dj
from dem_jax.laws import contact, damping, friction
from dem_jax.laws.geometry import pair_geometry
from dem_jax.laws import (NORMAL_LAWS, ROLLING_LAWS, TANGENTIAL_LAWS, Damping,
                          InteractionModel)
from dem_jax.params import make_params, pair_params, wall_params

# Dimensionless O(1) values, so that the finite differences of check_grads (eps = 1e-4)
# are meaningful; the laws do not care about the unit system.
P = dict(K_n=10.0, K_unload=40.0, E_star=50.0, alpha_n=0.3, mu=0.4, K_t=2.0, p_nh=0.5,
         mu_roll=0.1, K_roll=0.7, K_jkr=20.0, w_adh=0.05)
DT = 0.05
F_REP = 1.5  # slip threshold μ F_rep = 0.6, rolling threshold μ_roll F_rep = 0.15


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def config(dim=3, D_n=-0.1):
    """A generic overlapping pair: all vectors oblique, both grains moving and spinning."""
    n = _unit([0.6, -0.3, 0.74] if dim == 3 else [0.8, -0.6])
    R_i, R_j = 1.0, 0.6
    x_i = np.array([0.3, 1.2, -0.4])[:dim]
    c = dict(x_i=x_i, x_j=x_i - (R_i + R_j + D_n) * n, R_i=R_i, R_j=R_j,
             v_i=np.array([0.2, -0.5, 0.1])[:dim], v_j=np.array([-0.1, 0.3, 0.4])[:dim],
             m_i=2.0, m_j=3.0)
    if dim == 3:
        c.update(w_i=np.array([0.5, -0.2, 0.3]), w_j=np.array([-0.4, 0.1, 0.2]))
    else:
        c.update(w_i=np.array([0.3]), w_j=np.array([-0.2]))
    return c


def simple(dim=3, D_n=-0.1, v_i=None, w_i=None, v_j=None, w_j=None, R_i=1.0, R_j=0.5,
           m_i=2.0, m_j=2.0):
    """i at the origin, j on +x: n = −x̂, D_n as given, grains at rest unless told."""
    r = 3 if dim == 3 else 1
    z, zw = np.zeros(dim), np.zeros(r)
    x_j = np.zeros(dim)
    x_j[0] = R_i + R_j + D_n
    return dict(x_i=np.zeros(dim), x_j=x_j, R_i=R_i, R_j=R_j,
                v_i=z if v_i is None else np.asarray(v_i, float),
                v_j=z if v_j is None else np.asarray(v_j, float),
                w_i=zw if w_i is None else np.asarray(w_i, float),
                w_j=zw if w_j is None else np.asarray(w_j, float), m_i=m_i, m_j=m_j)


def geom(c):
    a = {k: jnp.asarray(v, jnp.float64) for k, v in c.items()}
    return pair_geometry(a["x_i"] - a["x_j"], a["R_i"], a["R_j"], a["v_i"], a["v_j"],
                         a["w_i"], a["w_j"], a["m_i"], a["m_j"])


def swap(c):
    """The same pair seen from j: every *_i value becomes the *_j value (dr is negated)."""
    other = {"i": "j", "j": "i"}
    return {k[:-1] + other[k[-1]]: v for k, v in c.items()}


def moved(c, shift, boost):
    return dict(c, x_i=c["x_i"] + shift, x_j=c["x_j"] + shift, v_i=c["v_i"] + boost,
                v_j=c["v_j"] + boost)


def rotation(dim, seed=0):
    rng = np.random.default_rng(seed)
    if dim == 2:
        t = rng.uniform(0, 2 * np.pi)
        return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


PSEUDO = ("M_i", "M_j", "torque_i", "torque_j")  # moments: (1,) about Z in 2D


def rotate_value(key, v, Q):
    v = np.asarray(v)
    if v.ndim == 0 or (Q.shape[0] == 2 and key in PSEUDO):
        return v  # scalars, and 2D moments about Z, do not change
    return Q @ v


def rotated(c, Q):
    out = {k: (Q @ v if k[0] in "xv" else v) for k, v in c.items()}
    if Q.shape[0] == 3:
        out["w_i"], out["w_j"] = Q @ c["w_i"], Q @ c["w_j"]
    return out


def assert_close(a, b, tol=1e-12):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_allclose(np.asarray(a[k]), np.asarray(b[k]), rtol=tol, atol=tol,
                                   err_msg=k)


# --------------------------------------------------------------------------------------
# Law runners: (g, p, s, F_rep) -> (outputs, new state). "force" is the force on i.
# --------------------------------------------------------------------------------------

def run_normal(fn):
    def run(g, p, s, F_rep):
        F_el, K_eff, s = fn(g, p, s)
        return dict(force=F_el * g["n"], F=F_el, K_eff=K_eff), s
    return run


def run_viscous(g, p, s, F_rep):
    F = damping.viscous(g, p, p["K_n"])
    return dict(force=F * g["n"], F=F), s


def run_tangential(fn):
    def run(g, p, s, F_rep):
        F_t, s = fn(g, p, s, F_rep, DT)
        return dict(force=F_t), s
    return run


def run_rolling(g, p, s, F_rep):
    M_i, M_j, s = friction.rolling(g, p, s, F_rep)
    return dict(M_i=M_i, M_j=M_j), s


def xi0(dim, scale=1.0):
    return scale * np.array([0.02, 0.03, -0.01])[:dim]


# name -> (runner, params to differentiate, parameter overrides, initial state(dim))
LAWS = {
    "linear": (run_normal(contact.linear), ("K_n",), {}, lambda d: {}),
    "hertz": (run_normal(contact.hertz), ("E_star",), {}, lambda d: {}),
    "plastic_loading": (run_normal(contact.plastic), ("K_n", "K_unload"), {},
                        lambda d: dict(delta_max=0.05, loaded=1.0)),
    "plastic_unloading": (run_normal(contact.plastic), ("K_n", "K_unload"), {},
                          lambda d: dict(delta_max=0.12, loaded=0.0)),
    "viscous": (run_viscous, ("alpha_n", "K_n"), {}, lambda d: {}),
    "coulomb_regularized": (run_tangential(friction.coulomb), ("mu", "K_t"), dict(K_t=0.3),
                            lambda d: {}),
    "coulomb_saturated": (run_tangential(friction.coulomb), ("mu", "K_t"), {}, lambda d: {}),
    "spring_slider_stick": (run_tangential(friction.spring_slider), ("mu", "K_t"), {},
                            lambda d: dict(xi=xi0(d))),
    "spring_slider_slip": (run_tangential(friction.spring_slider), ("mu", "K_t"), {},
                           lambda d: dict(xi=xi0(d, 15.0))),
    "norton_hoff": (run_tangential(friction.norton_hoff), ("mu", "p_nh"), {}, lambda d: {}),
    "rolling_regularized": (run_rolling, ("mu_roll", "K_roll"), dict(K_roll=0.1),
                            lambda d: {}),
    "rolling_saturated": (run_rolling, ("mu_roll", "K_roll"), {}, lambda d: {}),
}


def run_law(name, c, s=None, F_rep=F_REP):
    runner, _, over, state0 = LAWS[name]
    dim = len(c["x_i"])
    s = state0(dim) if s is None else s
    s = {k: jnp.asarray(v) for k, v in s.items()}
    return runner(geom(c), {**P, **over}, s, F_rep)


def jacobian(f, x, mode):
    """Dense Jacobian of f at x from jvps (columns) or vjps (rows)."""
    eye = jnp.eye(x.shape[0], dtype=x.dtype)
    if mode == "fwd":
        return jnp.stack([jax.jvp(f, (x,), (e,))[1] for e in eye], axis=-1)
    y, pull = jax.vjp(f, x)
    return jnp.stack([pull(e)[0] for e in jnp.eye(y.shape[0], dtype=y.dtype)])


def _stick(F, thr):
    return np.linalg.norm(F) < 0.9 * thr


def test_branches_of_the_invariance_configs():
    """The configurations above sit where their names say (so the checks mean something)."""
    for dim in (2, 3):
        c = config(dim)
        thr = P["mu"] * F_REP
        assert _stick(run_law("coulomb_regularized", c)[0]["force"], thr)
        assert np.isclose(np.linalg.norm(run_law("coulomb_saturated", c)[0]["force"]), thr)
        assert _stick(run_law("spring_slider_stick", c)[0]["force"], thr)
        assert np.isclose(np.linalg.norm(run_law("spring_slider_slip", c)[0]["force"]), thr)
        M = run_law("rolling_regularized", c)[0]["M_i"]
        assert np.linalg.norm(M) < 0.9 * P["mu_roll"] * F_REP * c["R_i"]
        M = run_law("rolling_saturated", c)[0]["M_i"]
        assert np.isclose(np.linalg.norm(M), P["mu_roll"] * F_REP * c["R_i"])
        out, s = run_law("plastic_unloading", c)
        assert 0.0 < out["F"] < P["K_n"] * 0.1 and s["loaded"] == 0.0


# --------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------

def test_pair_geometry_values():
    g = geom(simple(D_n=-0.1, v_i=[0.5, 0.0, 0.2], R_i=1.0, R_j=0.5, m_i=2.0, m_j=6.0))
    np.testing.assert_allclose(g["D_n"], -0.1)
    np.testing.assert_allclose(g["n"], [-1.0, 0.0, 0.0])
    np.testing.assert_allclose(g["v_n"], -0.5)  # i moves towards j: dD_n/dt < 0
    np.testing.assert_allclose(g["v_t"], [0.0, 0.0, 0.2])
    np.testing.assert_allclose(g["m_eff"], 1.5)
    np.testing.assert_allclose(g["R_eff"], 1.0 / 3.0)
    # i rolls without sliding on a fixed j: the contact point of i is at rest.
    g = geom(simple(v_i=[0.0, 0.0, 0.3], w_i=[0.0, 0.3, 0.0], R_i=1.0))
    np.testing.assert_allclose(g["v_rel"], 0.0, atol=1e-15)
    # v_n is the time derivative of D_n.
    c = config()

    def D_n(x_i):
        return geom(dict(c, x_i=x_i))["D_n"]

    _, dD = jax.jvp(D_n, (jnp.asarray(c["x_i"]),), (jnp.asarray(c["v_i"] - c["v_j"]),))
    np.testing.assert_allclose(dD, geom(dict(c, w_i=0 * c["w_i"], w_j=0 * c["w_j"]))["v_n"])


# --------------------------------------------------------------------------------------
# (a) analytic values
# --------------------------------------------------------------------------------------

def test_linear_value():
    g = geom(simple(D_n=-0.1))
    F, K, s = contact.linear(g, P, {})
    np.testing.assert_allclose(F, P["K_n"] * 0.1)
    np.testing.assert_allclose(K, P["K_n"])
    assert s == {}
    # pushes i away from j (j is on +x)
    np.testing.assert_allclose(F * g["n"], [-1.0, 0.0, 0.0])
    assert contact.linear(geom(simple(D_n=0.05)), P, {})[0] == 0.0
    assert contact.linear(geom(simple(D_n=0.0)), P, {})[0] == 0.0


def test_hertz_value_and_tangent_stiffness():
    E, nu = 7.0e4, 0.25
    np.testing.assert_allclose(contact.hertz_modulus(E, nu, E, nu), E / (2 * (1 - nu**2)))
    np.testing.assert_allclose(contact.hertz_modulus(E, nu, np.inf, 0.3), E / (1 - nu**2))
    p = dict(E_star=5.0)
    c = simple(D_n=-0.04, R_i=1.0, R_j=0.5)
    F, K, _ = contact.hertz(geom(c), p, {})
    np.testing.assert_allclose(F, 4.0 / 3.0 * 5.0 * np.sqrt(1.0 / 3.0) * 0.04**1.5)
    # K_eff = dF/dδ = −dF/dD_n
    dF = jax.grad(lambda D: contact.hertz(dict(geom(c), D_n=D), p, {})[0])(-0.04)
    np.testing.assert_allclose(K, -dF)
    assert contact.hertz(geom(simple(D_n=0.01)), p, {})[:2] == (0.0, 0.0)


def test_plastic_loading_unloading_reloading_and_reset():
    K_n, K_u = P["K_n"], P["K_unload"]
    s = dict(delta_max=jnp.asarray(0.0), loaded=jnp.asarray(1.0))

    def step(delta, s):
        return contact.plastic(geom(simple(D_n=-delta)), P, s)

    F, K, s = step(0.1, s)  # loading
    np.testing.assert_allclose([F, K, s["delta_max"], s["loaded"]], [K_n * 0.1, K_n, 0.1, 1.0])
    F, K, s = step(0.2, s)  # still loading
    F_max = K_n * 0.2
    np.testing.assert_allclose([F, K, s["delta_max"], s["loaded"]], [F_max, K_n, 0.2, 1.0])
    delta_p = 0.2 * (1 - K_n / K_u)
    F, K, s = step(0.18, s)  # unloading on the stiffer line
    np.testing.assert_allclose([F, K, s["delta_max"], s["loaded"]],
                               [K_u * (0.18 - delta_p), K_u, 0.2, 0.0])
    F, K, s = step(0.19, s)  # reloading below F_max: same line, still "unloaded"
    np.testing.assert_allclose([F, K, s["loaded"]], [K_u * (0.19 - delta_p), K_u, 0.0])
    F, K, s = step(0.2, s)  # back at δ_max: F_max reached, loaded again
    np.testing.assert_allclose([F, K, s["loaded"]], [F_max, K_n, 1.0])
    F, K, s = step(0.25, s)  # beyond: back on the loading line, δ_max grows
    np.testing.assert_allclose([F, s["delta_max"], s["loaded"]], [K_n * 0.25, 0.25, 1.0])
    F, K, s = step(0.05, s)  # below the plastic overlap: no force, never attractive
    assert F == 0.0 and s["delta_max"] == 0.25 and s["loaded"] == 0.0
    F, K, s = step(-0.01, s)  # geometric separation (D_n > 0): plasticity forgotten
    assert F == 0.0 and s["delta_max"] == 0.0
    F, K, s = step(0.05, s)  # a new contact starts virgin
    np.testing.assert_allclose([F, K, s["loaded"]], [K_n * 0.05, K_n, 1.0])


def test_plastic_with_equal_stiffnesses_is_linear():
    p = dict(P, K_unload=P["K_n"])
    s = dict(delta_max=jnp.asarray(0.2), loaded=jnp.asarray(0.0))
    F, _, _ = contact.plastic(geom(simple(D_n=-0.1)), p, s)
    np.testing.assert_allclose(F, P["K_n"] * 0.1)


def test_viscous_value():
    c = simple(D_n=-0.1, v_i=[0.5, 0.0, 0.0], m_i=2.0, m_j=2.0)  # approaching at 0.5
    g = geom(c)
    F = damping.viscous(g, P, P["K_n"])
    np.testing.assert_allclose(F, P["alpha_n"] * 2 * np.sqrt(1.0 * P["K_n"]) * 0.5)
    assert F > 0  # opposes the approach: repulsive
    assert damping.viscous(dict(g, D_n=jnp.asarray(0.02)), P, P["K_n"]) == 0.0
    assert damping.viscous(geom(dict(c, v_i=-c["v_i"])), P, P["K_n"]) < 0


@pytest.mark.parametrize("allow", [True, False])
def test_viscous_restitution_of_a_linear_contact(allow):
    """Relative motion m_eff D̈_n = F_n through a whole impact: e matches the helpers."""
    model = InteractionModel("linear", Damping(allow_attractive=allow))
    alpha, m, K, dt = 0.2, 1.0, 10.0, 2e-4
    p = dict(K_n=K, alpha_n=alpha)

    def F_n(d, v):  # d = D_n, v = dD_n/dt; i at the origin, j on +x
        z = jnp.zeros(3)
        g = pair_geometry(jnp.array([-1.5 - d, 0.0, 0.0]), 1.0, 0.5, jnp.array([-v, 0.0, 0.0]),
                          z, z, z, 2 * m, 2 * m)
        return model.evaluate(g, p, {}, dt)[0]["F_n"]

    def body(dv, _):
        d, v = dv
        v = v + dt * F_n(d, v) / m
        return (d + dt * v, v), None

    (_, v_out), _ = jax.lax.scan(body, (0.0, -1.0), None, length=6000)
    e_theory = dj.restitution_from_alpha(alpha)
    if allow:
        np.testing.assert_allclose(v_out, e_theory, rtol=2e-3)
    else:
        assert v_out > e_theory + 0.01  # clipped at zero: the contact ends earlier


def test_coulomb_value():
    thr = P["mu"] * F_REP
    g = geom(simple(v_i=[0.0, 0.0, 0.1]))
    F_t, _ = friction.coulomb(g, P, {}, F_REP, DT)  # K_t |v_t| = 0.2 < 0.6
    np.testing.assert_allclose(F_t, [0.0, 0.0, -P["K_t"] * 0.1])
    g = geom(simple(v_i=[0.0, 2.0, 0.0]))
    F_t, _ = friction.coulomb(g, P, {}, F_REP, DT)  # saturated
    np.testing.assert_allclose(F_t, [0.0, -thr, 0.0])
    # the threshold scales with F_rep and vanishes with it
    F_t, _ = friction.coulomb(g, P, {}, 0.0, DT)
    np.testing.assert_allclose(F_t, 0.0)
    # rolling without sliding makes no friction; the normal velocity does not count
    g = geom(simple(v_i=[0.4, 0.0, 0.3], w_i=[0.0, 0.3, 0.0]))
    np.testing.assert_allclose(friction.coulomb(g, P, {}, F_REP, DT)[0], 0.0, atol=1e-15)


def test_coulomb_jacobian_at_rest_is_the_regularization():
    """At v_t = 0 the regularized law is F_t = −K_t v_t: its Jacobian is −K_t on the
    tangent plane (not 0, which would cut the sensitivity of resting contacts)."""
    c = simple()

    def F_t(v):
        return friction.coulomb(geom(dict(c, v_i=v)), P, {}, F_REP, DT)[0]

    v0 = jnp.zeros(3)
    expected = -P["K_t"] * np.diag([0.0, 1.0, 1.0])
    for mode in ("fwd", "rev"):
        np.testing.assert_allclose(jacobian(F_t, v0, mode), expected, atol=1e-14)


def test_no_friction_jacobian_without_a_threshold():
    """Grains at rest and apart (F_rep = 0): no force and no spurious sensitivity."""
    c = simple(D_n=0.2)
    z = jnp.zeros(3)
    zero = jnp.asarray(0.0)
    for mode in ("fwd", "rev"):
        J = jacobian(lambda v: friction.coulomb(geom(dict(c, v_i=v)), P, {}, zero, DT)[0],
                     z, mode)
        np.testing.assert_allclose(J, 0.0)
        J = jacobian(lambda w: friction.rolling(geom(dict(c, w_i=w)), P, {}, zero)[0], z, mode)
        np.testing.assert_allclose(J, 0.0)
        J = jacobian(lambda v: friction.spring_slider(geom(dict(c, v_i=v)), P, dict(xi=z),
                                                      zero, DT)[0], z, mode)
        np.testing.assert_allclose(J, 0.0)


def test_spring_slider_stick_slip_and_reset():
    K_t, thr = P["K_t"], P["mu"] * F_REP
    g = geom(simple(v_i=[0.0, 0.0, 0.3]))
    s = dict(xi=jnp.zeros(3))
    F_t, s = friction.spring_slider(g, P, s, F_REP, DT)  # stick: F = −K_t ξ
    np.testing.assert_allclose(s["xi"], [0.0, 0.0, 0.3 * DT])
    np.testing.assert_allclose(F_t, -K_t * s["xi"])
    F_t, s = friction.spring_slider(g, P, s, F_REP, DT)  # ξ accumulates
    np.testing.assert_allclose(s["xi"], [0.0, 0.0, 0.6 * DT])
    # slip: a trial |K_t ξ| = 2 > μ F_rep
    s = dict(xi=jnp.array([0.0, 0.6, 0.8]))
    F_t, s = friction.spring_slider(geom(simple()), P, s, F_REP, DT)
    np.testing.assert_allclose(np.linalg.norm(F_t), thr)
    np.testing.assert_allclose(F_t, -thr * np.array([0.0, 0.6, 0.8]))
    np.testing.assert_allclose(s["xi"], -F_t / K_t)  # ξ shortened to the threshold
    # separation forgets the history
    F_t, s = friction.spring_slider(geom(simple(D_n=0.01)), P, dict(xi=jnp.ones(3)), F_REP, DT)
    np.testing.assert_allclose(F_t, 0.0)
    np.testing.assert_allclose(s["xi"], 0.0)
    F_t, s = friction.spring_slider(geom(simple(D_n=0.0)), P, dict(xi=jnp.ones(3)), F_REP, DT)
    np.testing.assert_allclose(s["xi"], 0.0)


def test_spring_slider_rotates_xi_into_the_new_tangent_plane():
    xi_old = jnp.array([0.0, 0.05, 0.02])  # tangent to the old normal −x̂
    theta = 0.3  # the pair turned about Z
    x_j = 1.4 * np.array([np.cos(theta), np.sin(theta), 0.0])
    c = dict(simple(), x_j=x_j)
    g = geom(c)
    F_t, s = friction.spring_slider(g, P, dict(xi=xi_old), F_REP, DT)  # v_t = 0
    xi = np.asarray(s["xi"])
    np.testing.assert_allclose(np.dot(xi, g["n"]), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(xi), np.linalg.norm(xi_old))
    np.testing.assert_allclose(F_t, -P["K_t"] * xi)
    # along the projection of the old ξ on the new tangent plane
    proj = np.asarray(xi_old) - np.dot(xi_old, g["n"]) * np.asarray(g["n"])
    np.testing.assert_allclose(xi, proj * np.linalg.norm(xi_old) / np.linalg.norm(proj))


def test_spring_slider_jacobian_at_rest():
    """From ξ = 0 a tangential perturbation δξ gives F_t = −K_t δξ (stick): the Jacobian
    at the reset state is −K_t on the tangent plane."""
    g = geom(simple())
    for mode in ("fwd", "rev"):
        J = jacobian(lambda xi: friction.spring_slider(g, P, dict(xi=xi), F_REP, DT)[0],
                     jnp.zeros(3), mode)
        np.testing.assert_allclose(J, -P["K_t"] * np.diag([0.0, 1.0, 1.0]), atol=1e-14)


def test_norton_hoff_value():
    mu, p_nh = P["mu"], P["p_nh"]
    g = geom(simple(v_i=[0.0, 0.25, 0.0]))
    F_t, _ = friction.norton_hoff(g, P, {}, F_REP, DT)
    np.testing.assert_allclose(F_t, [0.0, -mu * F_REP * 0.25**p_nh, 0.0])
    F_t, _ = friction.norton_hoff(g, dict(P, p_nh=1.0), {}, F_REP, DT)  # p = 1: viscous
    np.testing.assert_allclose(F_t, [0.0, -mu * F_REP * 0.25, 0.0])
    F_t, _ = friction.norton_hoff(geom(simple()), P, {}, F_REP, DT)
    np.testing.assert_allclose(F_t, 0.0)


def test_rolling_value():
    R_i, R_j, thr = 1.0, 0.5, P["mu_roll"] * F_REP
    c = simple(w_i=[0.0, 0.0, 0.5], w_j=[0.0, 0.0, -0.3], R_i=R_i, R_j=R_j)
    M_i, M_j, _ = friction.rolling(geom(c), dict(P, K_roll=0.1), {}, F_REP)  # 0.08 < 0.15
    np.testing.assert_allclose(M_i, [0.0, 0.0, -0.1 * 0.8 * R_i])
    np.testing.assert_allclose(M_j, [0.0, 0.0, 0.1 * 0.8 * R_j])
    M_i, M_j, _ = friction.rolling(geom(c), P, {}, F_REP)  # saturated
    np.testing.assert_allclose(M_i, [0.0, 0.0, -thr * R_i])
    np.testing.assert_allclose(M_j, [0.0, 0.0, thr * R_j])
    # relative spin about the normal (twist) is not rolling
    M_i, M_j, _ = friction.rolling(geom(simple(w_i=[0.7, 0.0, 0.0])), P, {}, F_REP)
    np.testing.assert_allclose(M_i, 0.0)
    np.testing.assert_allclose(M_j, 0.0)
    # 2D: ω about Z
    c2 = simple(dim=2, w_i=[0.5], w_j=[-0.3], R_i=R_i, R_j=R_j)
    M_i, M_j, _ = friction.rolling(geom(c2), P, {}, F_REP)
    np.testing.assert_allclose([M_i[0], M_j[0]], [-thr * R_i, thr * R_j])


def test_rolling_jacobian_at_rest_is_the_regularization():
    c = simple()

    def M_i(w):
        return friction.rolling(geom(dict(c, w_i=w)), P, {}, F_REP)[0]

    expected = -P["K_roll"] * c["R_i"] * np.diag([0.0, 1.0, 1.0])
    for mode in ("fwd", "rev"):
        np.testing.assert_allclose(jacobian(M_i, jnp.zeros(3), mode), expected, atol=1e-14)


# --------------------------------------------------------------------------------------
# (b) gradients away from kinks
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(LAWS))
def test_gradients(name):
    runner, names, over, state0 = LAWS[name]
    c = config()
    p0 = {**P, **over}
    theta = jnp.array([p0[k] for k in names])
    s0 = {k: jnp.asarray(v, float) for k, v in state0(3).items() if k != "loaded"}

    def f(dr, v_i, w_i, theta, F_rep, s):
        p = {**p0, **dict(zip(names, theta))}
        if name.startswith("plastic"):
            s = dict(s, loaded=jnp.asarray(state0(3)["loaded"]))
        g = pair_geometry(dr, c["R_i"], c["R_j"], v_i, jnp.asarray(c["v_j"]), w_i,
                          jnp.asarray(c["w_j"]), c["m_i"], c["m_j"])
        out, s_new = runner(g, p, s, F_rep)
        leaves = [out[k] for k in sorted(out)] + [s_new[k] for k in sorted(s_new)]
        return jnp.concatenate([jnp.ravel(x) for x in leaves])

    args = (jnp.asarray(c["x_i"] - c["x_j"]), jnp.asarray(c["v_i"]), jnp.asarray(c["w_i"]),
            theta, jnp.asarray(F_REP), s0)
    check_grads(f, args, order=1, modes=["fwd", "rev"])


def test_gradient_of_hertz_through_the_moduli():
    c = config()

    def F(E_i, nu_i, E_j, nu_j, R_i):
        p = dict(E_star=contact.hertz_modulus(E_i, nu_i, E_j, nu_j))
        return contact.hertz(geom(dict(c, R_i=R_i)), p, {})[0]

    check_grads(F, tuple(jnp.asarray(a) for a in (2.0, 0.3, 3.0, 0.2, 1.0)), order=1,
                modes=["fwd", "rev"])


# --------------------------------------------------------------------------------------
# (c) invariances
# --------------------------------------------------------------------------------------

def swap_outputs(out):
    res = dict(out)
    if "force" in out:
        res["force"] = -out["force"]  # the force on (new) i is the force on (old) j
    if "M_i" in out:
        res["M_i"], res["M_j"] = out["M_j"], out["M_i"]
    if "xi" in out:
        res["xi"] = -out["xi"]
    return res


def flat(out, s):
    return {**out, **{"state_" + k: v for k, v in s.items()}}


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", sorted(LAWS))
def test_swap_i_j(name, dim):
    c = config(dim)
    s0 = LAWS[name][3](dim)
    out, s = run_law(name, c, s0)
    s_sw = {k: (-v if k == "xi" else v) for k, v in s0.items()}
    out_sw, s2 = run_law(name, swap(c), s_sw)
    expected = swap_outputs({**out, **s})
    assert_close({**out_sw, **s2}, expected)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", sorted(LAWS))
def test_translation_and_common_velocity(name, dim):
    c = config(dim)
    out, s = run_law(name, c)
    shift = np.array([12.5, -3.0, 7.25])[:dim]
    boost = np.array([0.7, 1.1, -0.4])[:dim]
    out2, s2 = run_law(name, moved(c, shift, boost))
    assert_close(flat(out2, s2), flat(out, s), tol=1e-11)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", sorted(LAWS))
def test_rotation(name, dim):
    c = config(dim)
    Q = rotation(dim, seed=3)
    s0 = LAWS[name][3](dim)
    out, s = run_law(name, c, s0)
    s_rot = {k: (Q @ v if k == "xi" else v) for k, v in s0.items()}
    out2, s2 = run_law(name, rotated(c, Q), s_rot)
    expected = {k: rotate_value(k, v, Q) for k, v in flat(out, s).items()}
    got = flat(out2, s2)
    assert_close(got, expected, tol=1e-11)
    for k in got:  # magnitudes are frame independent
        np.testing.assert_allclose(np.linalg.norm(got[k]), np.linalg.norm(flat(out, s)[k]),
                                   rtol=1e-11, atol=1e-14)


# --------------------------------------------------------------------------------------
# InteractionModel.evaluate
# --------------------------------------------------------------------------------------

DAMPINGS = {"none": None, "clipped": Damping(), "attractive": Damping(allow_attractive=True)}
COMBOS = list(itertools.product(sorted(NORMAL_LAWS), sorted(DAMPINGS),
                                [None] + sorted(TANGENTIAL_LAWS), [None] + sorted(ROLLING_LAWS)))


def model_state(model, dim, xi_scale=1.0):
    spec = model.state_spec(dim)
    s = dict(delta_max=jnp.asarray(0.12), loaded=jnp.asarray(0.0),
             xi=jnp.asarray(xi0(dim, xi_scale)), bonded=jnp.asarray(1.0))
    return {k: s[k] for k in spec}


def expected_evaluate(model, g, p, s):
    """The documented order, composed by hand from the (separately tested) laws."""
    F_el, K_eff, s, *F_adh = NORMAL_LAWS[model.normal].fn(g, p, s)  # F_adh: eq. 2.6
    F_n = F_el
    if model.damping is not None:
        F_n = F_el + damping.viscous(g, p, K_eff, DT, 0.25 if model.normal == "hertz" else 0.0,
                                     model.damping.allow_attractive)
        if not model.damping.allow_attractive:
            F_n = max(F_n, 0.0)
    thr = max(F_n, 0.0)
    F_n = F_n + sum(F_adh)  # the adhesive part is F_coh: not in the threshold (eq. 2.16)
    n = np.asarray(g["n"])
    out = dict(F_n=F_n, force=F_n * n)
    R_i, R_j = float(g["R_i"]), float(g["R_j"])
    tq_i = tq_j = np.zeros(3)
    if model.tangential is not None:
        F_t, s = TANGENTIAL_LAWS[model.tangential].fn(g, p, s, thr, DT)
        out["F_t"] = F_t
        out["force"] = out["force"] + F_t
        tq_i = np.cross(-R_i * n, F_t)
        tq_j = np.cross(R_j * n, -np.asarray(F_t))
    if model.rolling is not None:
        M_i, M_j, s = friction.rolling(g, p, s, thr)
        tq_i, tq_j = tq_i + M_i, tq_j + M_j
    if model.has_torque:
        out["torque_i"], out["torque_j"] = tq_i, tq_j
    return out, s


@pytest.mark.parametrize("normal,damp,tangential,rolling", COMBOS)
def test_evaluate_order_keys_and_torques(normal, damp, tangential, rolling):
    model = InteractionModel(normal, DAMPINGS[damp], tangential, rolling)
    c = config()
    g = geom(c)
    s = model_state(model, 3)
    out, s_new = model.evaluate(g, P, s, DT)
    keys = {"F_n", "force"}
    if tangential is not None:
        keys.add("F_t")
    if tangential is not None or rolling is not None:
        keys |= {"torque_i", "torque_j"}
    assert set(out) == keys
    assert set(s_new) == set(model.state_spec(3)) == set(s)
    exp_out, exp_s = expected_evaluate(model, g, P, s)
    assert_close(out, exp_out)
    assert_close(s_new, exp_s)


def test_evaluate_state_specs_and_required_params():
    m = InteractionModel("plastic", Damping(), "spring_slider", "rolling")
    assert m.state_spec(3) == {"delta_max": (), "loaded": (), "xi": (3,)}
    assert m.state_spec(2)["xi"] == (2,)
    assert InteractionModel("linear").state_spec(3) == {}
    assert set(m.required_params()) == {"K_n", "K_unload", "alpha_n", "mu", "K_t",
                                        "mu_roll", "K_roll"}
    assert set(InteractionModel("hertz", None).required_params()) == {"E", "nu"}
    assert not InteractionModel("linear", None, None, None).has_torque


def test_evaluate_threshold_is_the_repulsive_part():
    """An attractive total normal force (damping at the end of a contact) gives no
    friction and no rolling resistance: the threshold is max(F_n − F_coh, 0)."""
    c = simple(D_n=-0.01, v_i=[-3.0, 0.0, 1.0], w_i=[0.0, 0.0, 2.0])  # separating fast
    g = geom(c)
    on = InteractionModel("linear", Damping(allow_attractive=True), "coulomb", "rolling")
    out, _ = on.evaluate(g, P, {}, DT)
    assert out["F_n"] < 0
    np.testing.assert_allclose(out["F_t"], 0.0)
    np.testing.assert_allclose(out["force"], out["F_n"] * g["n"])
    R = c["R_i"]
    np.testing.assert_allclose(out["torque_i"], 0.0)
    np.testing.assert_allclose(out["torque_j"], 0.0)
    clipped = InteractionModel("linear", Damping(), "coulomb", "rolling")
    out, _ = clipped.evaluate(g, P, {}, DT)
    assert out["F_n"] == 0.0
    np.testing.assert_allclose(out["force"], 0.0)
    undamped = InteractionModel("linear", None, "coulomb", "rolling")
    out, _ = undamped.evaluate(g, P, {}, DT)
    F_el = P["K_n"] * 0.01
    np.testing.assert_allclose(out["F_n"], F_el)
    v_t = np.asarray(g["v_t"])
    np.testing.assert_allclose(out["F_t"], -P["mu"] * F_el * v_t / np.linalg.norm(v_t))
    np.testing.assert_allclose(out["torque_i"], np.cross([R, 0.0, 0.0], out["F_t"])
                               + [0.0, 0.0, -P["mu_roll"] * F_el * R])  # both saturated


def test_evaluate_torques_by_hand():
    """i at the origin, j on +x, i slides along +z: F_t = −μF ẑ on i."""
    R_i, R_j = 1.0, 0.5
    c = simple(D_n=-0.1, v_i=[0.0, 0.0, 2.0], R_i=R_i, R_j=R_j)
    out, _ = InteractionModel("linear", None, "coulomb").evaluate(geom(c), P, {}, DT)
    f = P["mu"] * P["K_n"] * 0.1
    np.testing.assert_allclose(out["F_t"], [0.0, 0.0, -f])
    np.testing.assert_allclose(out["force"], [-P["K_n"] * 0.1, 0.0, -f])
    # contact point of i at +R_i x̂: (R_i x̂) × (−f ẑ) = +R_i f ŷ; of j at −R_j x̂ with +f ẑ
    np.testing.assert_allclose(out["torque_i"], [0.0, R_i * f, 0.0])
    np.testing.assert_allclose(out["torque_j"], [0.0, R_j * f, 0.0])


def test_evaluate_jit_vmap_and_grad():
    model = InteractionModel("hertz", Damping(), "spring_slider", "rolling")
    cs = [config(), swap(config()), moved(config(), np.ones(3), np.zeros(3))]
    gs = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[geom(c) for c in cs])
    s = {k: jnp.stack([v] * 3) for k, v in model_state(model, 3).items()}
    out_b, _ = jax.jit(jax.vmap(model.evaluate, in_axes=(0, None, 0, None)))(gs, P, s, DT)
    for k, c in enumerate(cs):
        out, _ = model.evaluate(geom(c), P, model_state(model, 3), DT)
        for key in out:
            np.testing.assert_allclose(out_b[key][k], out[key], rtol=1e-12, atol=1e-14)

    def loss(p):
        out, _ = model.evaluate(geom(config()), p, model_state(model, 3), DT)
        return jnp.sum(out["force"] ** 2) + jnp.sum(out["torque_i"] ** 2)

    grads = jax.grad(loss)(P)
    assert all(np.isfinite(v) for v in grads.values())
    assert grads["E_star"] != 0 and grads["K_t"] != 0 and grads["mu_roll"] != 0


def in_plane(dim, xi_scale=1.0):
    """The same in-plane pair in 2D and in 3D (z = 0, ω along Z)."""
    c2 = config(2)
    c3 = {k: (np.append(v, 0.0) if k[0] in "xv" else v) for k, v in c2.items()}
    c3["w_i"], c3["w_j"] = np.array([0.0, 0.0, c2["w_i"][0]]), np.array([0.0, 0.0, c2["w_j"][0]])
    return c2 if dim == 2 else c3


# every combination; the spring-slider both sticking (ξ scale 1) and slipping (15)
PLANE_COMBOS = [(nl, tl, rl, xs) for nl, tl, rl in itertools.product(
    sorted(NORMAL_LAWS), [None] + sorted(TANGENTIAL_LAWS), [None] + sorted(ROLLING_LAWS))
    for xs in ((1.0, 15.0) if tl == "spring_slider" else (1.0,))]


@pytest.mark.parametrize("normal,tangential,rolling,xi_scale", PLANE_COMBOS)
def test_2d_agrees_with_3d_in_plane(normal, tangential, rolling, xi_scale):
    model = InteractionModel(normal, Damping(), tangential, rolling)
    out2, s2 = model.evaluate(geom(in_plane(2)), P, model_state(model, 2, xi_scale), DT)
    s3 = model_state(model, 3, xi_scale)
    if "xi" in s3:
        s3["xi"] = jnp.append(s3["xi"][:2], 0.0)
    out3, s3 = model.evaluate(geom(in_plane(3)), P, s3, DT)
    assert set(out2) == set(out3)
    np.testing.assert_allclose(out2["F_n"], out3["F_n"], rtol=1e-12)
    for k in out2:
        if k in PSEUDO:
            assert out2[k].shape == (1,)
            np.testing.assert_allclose(out3[k][:2], 0.0, atol=1e-15)
            np.testing.assert_allclose(out2[k], out3[k][2:], rtol=1e-12, atol=1e-15)
        elif k != "F_n":
            assert out2[k].shape == (2,)
            np.testing.assert_allclose(out3[k][2], 0.0, atol=1e-15)
            np.testing.assert_allclose(out2[k], out3[k][:2], rtol=1e-12, atol=1e-15)
    for k in s2:
        np.testing.assert_allclose(np.ravel(s2[k]), np.ravel(s3[k])[:np.size(s2[k])],
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("slot,bad,accepted", [
    ("normal", "hooke", NORMAL_LAWS), ("tangential", "stick", TANGENTIAL_LAWS),
    ("rolling", "spin", ROLLING_LAWS)])
def test_unknown_law_names_raise(slot, bad, accepted):
    with pytest.raises(ValueError) as err:
        InteractionModel(**{slot: bad})
    msg = str(err.value)
    assert bad in msg
    for name in accepted:
        assert name in msg


def test_invalid_slots_raise():
    with pytest.raises(ValueError, match="linear"):
        InteractionModel(normal=None)
    with pytest.raises(ValueError, match="Damping"):
        InteractionModel(damping=0.2)


# --------------------------------------------------------------------------------------
# make_params: validation and mixing
# --------------------------------------------------------------------------------------

LAWS_SS = InteractionModel("linear", Damping(), "spring_slider")
GOOD = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=2857.0)
HERTZ = InteractionModel("hertz", Damping(), "coulomb")
GOOD_H = dict(E=7e7, nu=0.3, alpha_n=0.2, mu=0.5, K_t=0.1)


def test_make_params_accepts_and_broadcasts():
    p = make_params(LAWS_SS, 2, 3, GOOD, dict(mu=[0.1, 0.2, 0.3]), dt=1e-5,
                    gravity=(0.0, -9.81, 0.0))
    assert set(p.species) == set(GOOD)
    assert all(v.shape == (2,) for v in p.species.values())
    np.testing.assert_allclose(p.walls["mu"], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(p.walls["K_n"], [1e4] * 3)  # missing: species 0 value
    assert p.dt.dtype == jnp.float64
    p = make_params(HERTZ, 1, 1, GOOD_H, dict(E=np.inf, nu=0.0))  # a rigid wall
    assert np.isinf(p.walls["E"][0])


@pytest.mark.parametrize("name", sorted(GOOD))
def test_make_params_missing_names_the_parameter(name):
    species = {k: v for k, v in GOOD.items() if k != name}
    with pytest.raises(ValueError, match=re.escape(f"'{name}'")):
        make_params(LAWS_SS, 1, 0, species)


@pytest.mark.parametrize("laws,good,name,value", [
    (LAWS_SS, GOOD, "alpha_n", 1.0), (LAWS_SS, GOOD, "alpha_n", 1.5),
    (LAWS_SS, GOOD, "alpha_n", -0.1), (LAWS_SS, GOOD, "K_n", 0.0),
    (LAWS_SS, GOOD, "K_n", -5.0), (LAWS_SS, GOOD, "K_n", np.nan),
    (LAWS_SS, GOOD, "K_n", np.inf), (LAWS_SS, GOOD, "mu", -0.1),
    (LAWS_SS, GOOD, "mu", np.nan), (LAWS_SS, GOOD, "K_t", -1.0),
    (LAWS_SS, GOOD, "K_n", [1e4, np.nan]), (HERTZ, GOOD_H, "nu", 0.5),
    (HERTZ, GOOD_H, "nu", 0.7), (HERTZ, GOOD_H, "nu", -1.0), (HERTZ, GOOD_H, "E", 0.0),
    (HERTZ, GOOD_H, "E", np.nan)])
def test_make_params_out_of_range(laws, good, name, value):
    species = dict(good, **{name: value})
    with pytest.raises(ValueError, match=re.escape(f"'{name}'")):
        make_params(laws, 2, 0, species)
    with pytest.raises(ValueError, match=re.escape(f"walls['{name}']")):
        make_params(laws, 2, 1, good, {name: value})


@pytest.mark.parametrize("species,walls,name", [
    (dict(GOOD, K_n=[1.0, 2.0, 3.0]), {}, "K_n"),
    (dict(GOOD, mu=np.ones((2, 3))), {}, "mu"),
    (dict(GOOD, K_t=np.ones((2, 2, 2))), {}, "K_t"),
    (dict(GOOD, K_n=[[1.0, 2.0], [3.0, 1.0]]), {}, "K_n"),  # not symmetric
    (GOOD, dict(mu=[0.1, 0.2, 0.3]), "mu"),
    (GOOD, dict(K_n=np.ones((2, 2))), "K_n")])
def test_make_params_wrong_shapes(species, walls, name):
    with pytest.raises(ValueError, match=re.escape(f"'{name}'")):
        make_params(LAWS_SS, 2, 2, species, walls)


def test_make_params_other_checks():
    with pytest.raises(ValueError, match="K_x"):
        make_params(LAWS_SS, 1, 0, dict(GOOD, K_x=1.0))
    with pytest.raises(ValueError, match="K_unload"):
        make_params(InteractionModel("plastic"), 1, 0, dict(K_n=10.0, K_unload=5.0,
                                                            alpha_n=0.1))
    with pytest.raises(ValueError, match="dt"):
        make_params(LAWS_SS, 1, 0, GOOD, dt=0.0)
    with pytest.raises(ValueError, match="gravity"):
        make_params(LAWS_SS, 1, 0, GOOD, gravity=(0.0, -9.81), dim=3)
    with pytest.raises(ValueError, match="mass_factor"):
        make_params(LAWS_SS, 1, 0, GOOD, mass_factor=0.5)


def test_pair_mixing_rules():
    t = dict(K_n=jnp.array([5.0, 5.0, 2.0, 6.0]), mu=jnp.array([0.25, 1.0, 0.0, 0.5]),
             alpha_n=jnp.array([0.1, 0.3, 0.2, 0.2]))
    names = ("K_n", "mu", "alpha_n")
    p = pair_params(names, t, 0, 1)
    np.testing.assert_allclose(p["K_n"], 5.0)  # harmonic of equal values is the value
    np.testing.assert_allclose(p["mu"], 0.5)  # geometric
    np.testing.assert_allclose(p["alpha_n"], 0.2)  # mean
    p = pair_params(names, t, 2, 3)
    np.testing.assert_allclose(p["K_n"], 2 * 2.0 * 6.0 / 8.0)  # springs 2K_i, 2K_j in series
    np.testing.assert_allclose(p["mu"], 0.0)
    # vectorized over pairs, symmetric in i, j
    si, sj = jnp.array([0, 2, 3, 1]), jnp.array([1, 3, 2, 1])
    p = pair_params(names, t, si, sj)
    assert p["K_n"].shape == (4,)
    np.testing.assert_allclose(p["K_n"][1], p["K_n"][2])
    np.testing.assert_allclose(p["K_n"][3], 5.0)


def test_pair_mixing_explicit_tables_used_as_is():
    K = jnp.array([[1.0, 7.0], [7.0, 3.0]])
    p = pair_params(("K_n",), dict(K_n=K), jnp.array([0, 1, 0]), jnp.array([1, 1, 0]))
    np.testing.assert_allclose(p["K_n"], [7.0, 3.0, 1.0])
    # through make_params too
    params = make_params(LAWS_SS, 2, 0, dict(GOOD, K_n=K))
    np.testing.assert_allclose(params.species["K_n"], K)


def test_pair_mixing_hertz_modulus():
    E, nu = jnp.array([7e7, 2e8]), jnp.array([0.3, 0.2])
    p = pair_params(("E", "nu"), dict(E=E, nu=nu), jnp.array([0, 0, 1]), jnp.array([1, 0, 1]))
    assert set(p) == {"E_star"} and p["E_star"].shape == (3,)
    np.testing.assert_allclose(p["E_star"], contact.hertz_modulus(
        E[jnp.array([0, 0, 1])], nu[jnp.array([0, 0, 1])], E[jnp.array([1, 0, 1])],
        nu[jnp.array([1, 0, 1])]))
    # an explicit (S, S) table of E (and ν) is a pair material, used as is
    E2 = jnp.array([[7e7, 1e8], [1e8, 2e8]])
    p2 = pair_params(("E", "nu"), dict(E=E2, nu=nu), jnp.array([0, 0, 1]),
                     jnp.array([1, 0, 1]))
    assert p2["E_star"].shape == (3,)
    np.testing.assert_allclose(p2["E_star"][0], contact.hertz_modulus(1e8, 0.3, 1e8, 0.2))
    np.testing.assert_allclose(p2["E_star"][1:], p["E_star"][1:])
    # walls: the wall's own values, E* mixes grain and wall
    w = wall_params(("E", "nu", "mu"), dict(E=E, nu=nu), dict(E=jnp.array([1e9]),
                    nu=jnp.array([0.25]), mu=jnp.array([0.3])), 1, 0)
    np.testing.assert_allclose(w["mu"], 0.3)
    np.testing.assert_allclose(w["E_star"], contact.hertz_modulus(2e8, 0.2, 1e9, 0.25))


def test_gradient_flows_through_mixing():
    params = make_params(LAWS_SS, 2, 0, dict(GOOD, K_n=[2.0, 6.0], mu=[0.25, 1.0]))
    si, sj = jnp.array([0, 0, 1]), jnp.array([1, 0, 1])

    def loss(K_n, mu):
        species = {**params.species, "K_n": K_n, "mu": mu}
        p = pair_params(LAWS_SS.required_params(),
                        dataclasses.replace(params, species=species).species, si, sj)
        return p["K_n"][0] + p["K_n"][1] + p["mu"][0]

    dK, dmu = jax.grad(loss, argnums=(0, 1))(params.species["K_n"], params.species["mu"])
    a, b = 2.0, 6.0  # harmonic: ∂/∂a 2ab/(a+b) = 2b²/(a+b)²; the (0,0) pair adds 1 to a
    np.testing.assert_allclose(dK, [2 * b**2 / (a + b) ** 2 + 1.0, 2 * a**2 / (a + b) ** 2])
    np.testing.assert_allclose(dmu, [0.5 * np.sqrt(1.0 / 0.25), 0.5 * np.sqrt(0.25 / 1.0)])
    check_grads(lambda K, mu: loss(K, mu), (params.species["K_n"], params.species["mu"]),
                order=1, modes=["fwd", "rev"])


# --------------------------------------------------------------------------------------
# Restitution helpers
# --------------------------------------------------------------------------------------

def test_restitution_helpers():
    np.testing.assert_allclose(dj.alpha_from_restitution(0.5), 0.2155, atol=5e-5)
    np.testing.assert_allclose(dj.alpha_from_restitution(1.0), 0.0)
    e = np.array([0.05, 0.3, 0.5, 0.9, 1.0])
    np.testing.assert_allclose(dj.restitution_from_alpha(dj.alpha_from_restitution(e)), e)
    a = np.array([0.0, 0.1, 0.5, 0.9])
    np.testing.assert_allclose(dj.alpha_from_restitution(dj.restitution_from_alpha(a)), a,
                               atol=1e-14)
    for bad in (0.0, -0.2, 1.2):
        with pytest.raises(ValueError, match="restitution"):
            dj.alpha_from_restitution(bad)
    for bad in (1.0, -0.1, 2.0):
        with pytest.raises(ValueError, match="alpha_n"):
            dj.restitution_from_alpha(bad)


def test_make_params_rejects_pair_tables_of_elastic_moduli():
    laws = InteractionModel("hertz", Damping())
    with pytest.raises(ValueError, match="per species"):
        make_params(laws, 2, 0, dict(E=[[1e8, 2e8], [2e8, 1e8]], nu=0.3, alpha_n=0.1))
