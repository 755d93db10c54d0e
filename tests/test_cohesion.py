"""Cohesion laws (thesis §2.2.2): Soulié capillary force (eqs. 2.9–2.11), κ of eq. 3.23,
uniform (2.4) / affine (2.7) / capillary status laws with hysteresis, pull-off (2.5) and the
simplified JKR law (2.6)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from dem_jax.laws import cohesion as coh


def soulie_np(D, R1, R2, V, th, gam):
    """Independent numpy transcription of eqs. 2.9–2.10 (R2 = larger radius)."""
    r1, r2 = min(R1, R2), max(R1, R2)
    vs = V / r2**3
    L = np.log(vs)
    a = -1.1 * vs ** (-0.53)
    b = (-0.148 * L - 0.96) * th * th - 0.0082 * L + 0.48
    c = 0.0018 * L + 0.078
    d = max(D, 0.0)
    return -np.pi * gam * np.sqrt(r1 * r2) * (c + np.exp(a * d / r2 + b))


# (D_n, R1, R2, V, theta, gamma) in SI: mm grains, nl–µl bridges, water
POINTS = [
    (0.0, 1e-3, 1e-3, 1e-12, 0.0, 0.072),
    (2e-5, 1e-3, 1e-3, 1e-12, 0.0, 0.072),
    (5e-5, 0.5e-3, 1.5e-3, 3e-11, 0.5, 0.073),
    (1e-4, 2e-3, 0.7e-3, 5e-10, np.deg2rad(50.0), 0.072),
    (-3e-5, 1e-3, 2e-3, 1e-11, 0.2, 0.06),
    (3e-6, 40e-6, 60e-6, 1e-16, 0.1, 0.072),
]


@pytest.mark.parametrize("pt", POINTS)
def test_capillary_force_analytic(pt):
    F = float(coh.capillary_force(*pt))
    assert F == pytest.approx(soulie_np(*pt), rel=1e-13)
    assert F < 0


def test_capillary_force_hand_value():
    # D=0, R1=R2=1 mm, V=1e-12 m³ → V*=1e-3, θ=0, γ=0.072:
    # B = 0.0082·6.907755 + 0.48 = 0.536644, C = 0.078 − 0.0018·6.907755 = 0.065566
    L = np.log(1e-3)
    B = -0.0082 * L + 0.48
    C = 0.0018 * L + 0.078
    assert B == pytest.approx(0.5366436, abs=1e-7) and C == pytest.approx(0.0655660, abs=1e-7)
    expect = -np.pi * 0.072 * 1e-3 * (np.exp(B) + C)
    assert float(coh.capillary_force(0.0, 1e-3, 1e-3, 1e-12, 0.0, 0.072)) == pytest.approx(
        expect, rel=1e-14)
    # with D > 0 the exponent gets A·D/R2, A = −1.1·(1e-3)^−0.53
    A = -1.1 * 1e-3 ** -0.53
    expect = -np.pi * 0.072 * 1e-3 * (np.exp(A * 0.02 + B) + C)
    assert float(coh.capillary_force(2e-5, 1e-3, 1e-3, 1e-12, 0.0, 0.072)) == pytest.approx(
        expect, rel=1e-14)


def test_capillary_force_symmetric_and_broadcast():
    D = np.linspace(-1e-5, 2e-4, 7)
    Fa = coh.capillary_force(D, 0.4e-3, 1.3e-3, 2e-11, 0.3, 0.072)
    Fb = coh.capillary_force(D, 1.3e-3, 0.4e-3, 2e-11, 0.3, 0.072)
    np.testing.assert_array_equal(np.asarray(Fa), np.asarray(Fb))
    assert Fa.shape == (7,)
    # full broadcasting over several arguments
    F = coh.capillary_force(D[:, None], 1e-3, np.array([0.5e-3, 1e-3, 2e-3]), 1e-11, 0.0, 0.072)
    assert F.shape == (7, 3)
    for k, l in itertools.product(range(7), range(3)):
        assert float(F[k, l]) == pytest.approx(
            soulie_np(D[k], 1e-3, [0.5e-3, 1e-3, 2e-3][l], 1e-11, 0.0, 0.072), rel=1e-13)


def test_capillary_force_constant_in_overlap():
    args = (0.8e-3, 1.2e-3, 3e-11, 0.4, 0.072)
    F0 = float(coh.capillary_force(0.0, *args))
    for D in (-1e-9, -1e-6, -1e-4):
        assert float(coh.capillary_force(D, *args)) == F0


@pytest.mark.parametrize("gamma", [0.072, 0.073])
def test_kappa_eq_3_23(gamma):
    """F(D_n = 0, θ = 0) = −κ√(R1R2), κ ≈ 0.4 N/m for water, nearly independent of V."""
    kappas = []
    for R1, R2 in [(1e-3, 1e-3), (0.5e-3, 1e-3), (0.2e-3, 0.3e-3)]:
        for vs in np.logspace(-4, -1, 7):
            V = vs * max(R1, R2) ** 3
            F = float(coh.capillary_force(0.0, R1, R2, V, 0.0, gamma))
            kappas.append(-F / np.sqrt(R1 * R2))
    kappas = np.array(kappas)
    assert np.all(np.abs(kappas - 0.4) < 0.02), kappas
    # fig. 3.38: three decades of V change F(0) by less than 6 %
    assert kappas.max() / kappas.min() < 1.06


def test_capillary_force_monotone_in_distance():
    D = np.linspace(0.0, 3e-4, 200)
    for V, th in [(1e-12, 0.0), (1e-11, 0.6), (5e-10, 0.2)]:
        F = np.asarray(coh.capillary_force(D, 0.7e-3, 1e-3, V, th, 0.072))
        assert np.all(np.diff(np.abs(F)) < 0)
        assert np.all(F < 0)


def test_rupture_distance():
    assert float(coh.capillary_rupture_distance(1e-12, 0.0)) == pytest.approx(1e-4, rel=1e-14)
    assert float(coh.capillary_rupture_distance(8e-9, np.pi / 2)) == pytest.approx(
        (1 + np.pi / 4) * 2e-3, rel=1e-14)
    th = np.deg2rad(50.0)
    assert float(coh.capillary_rupture_distance(2.7e-11, th)) == pytest.approx(
        (1 + th / 2) * 3e-4, rel=1e-13)
    assert float(coh.capillary_rupture_distance(0.0, 0.3)) == 0.0


def _grad_all(D):
    f = lambda *a: coh.capillary_force(*a)
    return jax.grad(f, argnums=tuple(range(6)))(D, 0.8e-3, 1.1e-3, 2e-11, 0.3, 0.072)


@pytest.mark.parametrize("D", [0.0, 1e-15, -1e-15, 1e-9, -1e-9])
def test_capillary_force_gradients_finite_at_contact(D):
    g = _grad_all(jnp.float64(D))
    assert all(np.isfinite(float(x)) for x in g)
    if D < 0 or D == 0:
        assert float(g[0]) == 0.0            # constant branch
    else:                                  # dF/dD = −πγ√(R1R2) (A/R2) e^{…} > 0 (|F| falls)
        assert float(g[0]) > 0


def test_gradients_finite_dry_bridge():
    """V = 0 (no liquid): force 0, all gradients finite (no log/cbrt NaN leaks)."""
    g = jax.grad(lambda *a: coh.capillary_force(*a), argnums=tuple(range(6)))(
        0.0, 1e-3, 1e-3, 0.0, 0.2, 0.072)
    assert all(float(x) == 0.0 for x in g)
    gr = jax.grad(coh.capillary_rupture_distance, argnums=(0, 1))(0.0, 0.2)
    assert all(float(x) == 0.0 for x in gr)


@pytest.mark.slow
def test_check_grads_capillary_all_args():
    # dimensionless O(1) values, away from the kink D_n = 0
    for D in (0.05, -0.1):
        args = (D, 0.8, 1.0, 0.1, 0.3, 0.5)
        check_grads(coh.capillary_force, args, order=2, modes=("fwd", "rev"), rtol=1e-4,
                    atol=1e-4)  # 2nd-order FD truncation ~2e-5
    check_grads(coh.capillary_rupture_distance, (0.5, 0.4), order=2, modes=("fwd", "rev"))


def _run(law, p, Ds, s0):
    s, out = s0, []
    for D in Ds:
        g = dict(D_n=jnp.float64(D), R_i=jnp.float64(1e-3), R_j=jnp.float64(0.8e-3),
                 R_eff=jnp.float64(1e-3 * 0.8e-3 / 1.8e-3))
        F, s = law(g, p, s)
        out.append((float(s["bonded"]), float(F)))
    return out


# scripted approach – separation – re-approach, D_form = 1, D_rupt = 3 (units of 1e-5 m)
# (exact literals: D_n = D_rupt = 3e-5 must keep the bond, D_n = D_form = 1e-5 must form it)
SEQ = [5e-5, 2e-5, 1.5e-5, 1e-5, 0.0, -0.5e-5, 0.5e-5, 2e-5, 3e-5, 3.2e-5, 2.5e-5, 1.5e-5,
       1e-5, 2.5e-5, 3.5e-5]
BOND = [0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 1, 1, 0]


def test_uniform_hysteresis():
    p = dict(f0=0.3, D_form=1e-5, D_rupt=3e-5)
    out = _run(coh.uniform, p, SEQ, {"bonded": jnp.float64(0.0)})
    assert [b for b, _ in out] == BOND
    assert [F for _, F in out] == [-0.3 * b for b in BOND]
    assert coh.uniform_state(3) == {"bonded": ()}


def test_uniform_reversible():
    p = dict(f0=0.3, D_form=2e-5, D_rupt=2e-5)
    Ds = [3e-5, 2.5e-5, 2e-5, 1e-5, 2e-5, 2.01e-5, 1.99e-5, 3e-5]
    out = _run(coh.uniform, p, Ds, {"bonded": jnp.float64(0.0)})
    assert [b for b, _ in out] == [0, 0, 1, 1, 1, 0, 1, 0]


def test_affine_values_and_hysteresis():
    f0, Dr = 0.3, 3e-5
    p = dict(f0=f0, D_form=1e-5, D_rupt=Dr)
    out = _run(coh.affine, p, SEQ, {"bonded": jnp.float64(0.0)})
    assert [b for b, _ in out] == BOND
    for D, b, (_, F) in zip(SEQ, BOND, out):
        expect = 0.0 if not b else (-f0 if D <= 0 else (f0 / Dr) * D - f0)   # eq. 2.7
        assert F == pytest.approx(expect, abs=1e-15)
    # continuous at rupture, −F° in overlap
    g = lambda D: dict(D_n=jnp.float64(D))
    assert float(coh.affine(g(Dr), p, {"bonded": 1.0})[0]) == pytest.approx(0.0, abs=1e-16)
    assert float(coh.affine(g(-1e-6), p, {"bonded": 1.0})[0]) == -f0
    check_grads(lambda D, f, r: coh.affine(dict(D_n=D), dict(f0=f, D_form=0.1, D_rupt=r),
                                           {"bonded": 1.0})[0], (0.4, 0.3, 1.0), order=1)


def test_capillary_law_hysteresis():
    V, th, gam = 1e-12, 0.0, 0.072             # D_rupt = 1e-4 m
    p = dict(theta=th, gamma=gam, D_form=0.0)
    Ds = np.array([2e-4, 5e-5, 1e-6, 0.0, -1e-6, 5e-5, 1e-4, 1.01e-4, 5e-5, 1e-6, 0.0, 2e-5])
    bond = [0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 1, 1]
    s = {"bonded": jnp.float64(0.0), "V": jnp.float64(V)}
    for D, b in zip(Ds, bond):
        g = dict(D_n=jnp.float64(D), R_i=jnp.float64(1e-3), R_j=jnp.float64(1.5e-3))
        F, s = coh.capillary(g, p, s)
        assert float(s["bonded"]) == b
        assert float(s["V"]) == V               # the law never changes the volume
        expect = soulie_np(D, 1e-3, 1.5e-3, V, th, gam) if b else 0.0
        assert float(F) == pytest.approx(expect, rel=1e-13)
    assert coh.capillary_state(2) == {"bonded": (), "V": ()}


def test_capillary_law_vmap_jit_and_grad():
    p = dict(theta=0.2, gamma=0.072, D_form=1e-6)
    D = jnp.array([-1e-6, 0.0, 3e-5, 2e-4])
    g = dict(D_n=D, R_i=jnp.full(4, 1e-3), R_j=jnp.full(4, 0.6e-3))
    s = {"bonded": jnp.array([0.0, 1.0, 1.0, 1.0]), "V": jnp.full(4, 1e-12)}
    F, s2 = jax.jit(jax.vmap(coh.capillary, in_axes=(0, None, 0)))(g, p, s)
    np.testing.assert_array_equal(np.asarray(s2["bonded"]), [1.0, 1.0, 1.0, 0.0])
    assert float(F[3]) == 0.0 and np.all(np.asarray(F[:3]) < 0)
    grads = jax.grad(lambda V: jnp.sum(jax.vmap(coh.capillary, in_axes=(0, None, 0))(
        g, p, dict(s, V=V))[0]))(s["V"])
    assert np.all(np.isfinite(np.asarray(grads)))


def test_pull_off():
    assert float(coh.pull_off(0.5e-3, 0.05, 2.0)) == pytest.approx(-2 * np.pi * 0.5e-3 * 0.05)
    assert float(coh.pull_off(0.5e-3, 0.05, 1.5)) == pytest.approx(-1.5 * np.pi * 0.5e-3 * 0.05)


def test_jkr_simplified():
    R, w, K = 0.5, 0.2, 3.0                       # dimensionless
    p = dict(K_jkr=K, w_adh=w)
    Dr = (R * (6 * np.pi * w) ** 2 / (4 * K**2)) ** (1 / 3)
    assert float(coh.jkr_rupture_distance(R, w, K)) == pytest.approx(Dr, rel=1e-14)

    def F_at(D, bonded=1.0):
        return coh.jkr_simplified(dict(D_n=jnp.float64(D), R_eff=jnp.float64(R)), p,
                                  {"bonded": jnp.float64(bonded)})

    for D in (-0.3, 0.0, 0.5 * Dr):
        d = Dr - D
        expect = K * R**0.5 * d**1.5 - np.sqrt(6 * np.pi * w * K) * R**0.75 * d**0.75
        assert float(F_at(D)[0]) == pytest.approx(expect, rel=1e-13)
    # as printed: F(0) = (3 − 3√2) π R γ (not 0, see the docstring)
    assert float(F_at(0.0)[0]) == pytest.approx((3 - 3 * np.sqrt(2)) * np.pi * R * w, rel=1e-12)
    # minimum = JKR pull-off (eq. 2.5, f = 1.5)
    Ds = np.linspace(-1.0, Dr, 20001)
    Fs = np.array([float(F_at(D)[0]) for D in Ds[::20]])
    assert Fs.min() == pytest.approx(float(coh.pull_off(R, w, 1.5)), rel=1e-4)
    # status: not formed before touching, holds until D_rupt, breaks beyond
    F, s = F_at(0.5 * Dr, bonded=0.0)
    assert float(s["bonded"]) == 0.0 and float(F) == 0.0
    F, s = F_at(0.0, bonded=0.0)
    assert float(s["bonded"]) == 1.0
    F, s = F_at(1.001 * Dr, bonded=1.0)
    assert float(s["bonded"]) == 0.0 and float(F) == 0.0
    g = jax.grad(lambda D: F_at(D)[0])(jnp.float64(Dr))
    assert np.isfinite(float(g))
    assert coh.jkr_simplified_state(3) == {"bonded": ()}
