"""Direct-shear analyses (thesis §3.2–3.3, App B): stress tensor (eq. 3.15), wall stresses,
fabric tensor (eq. 3.8), Mohr–Coulomb fit, theoretical cohesion (eqs. 3.25–3.27, table 3.5)
and partial coordinations over a run (App B fig. 11), on exact hand-built states."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import analysis as an
from dem_jax import prepare

# --- table 3.5 (= App B table I) ---------------------------------------------------------
# (sample, <D> [m], s, Z_L, phi, tan phi, c_m [Pa], printed c_th [Pa], size distribution)
TABLE_3_5 = [
    ("S", 0.16e-3, 0.50, 6, 0.6, 0.66, 600, 709, None),  # PSD only in fig. 3.28
    ("BV45", 0.45e-3, 0.99, 6, 0.6, 0.58, 350, 438, prepare.uniform(0.4e-3, 0.5e-3)),
    ("BV48", 0.60e-3, 0.91, 6, 0.6, 0.58, 300, 302, prepare.uniform(0.4e-3, 0.8e-3)),
    ("BV1", 1.00e-3, 1.00, 6, 0.6, 0.46, 150, 158, prepare.uniform(1e-3, 1e-3)),
    ("sim", 1.65e-3, 0.79, 9, 0.6, 0.48, 120, 118, prepare.TABLE_3_3),
]


@pytest.mark.parametrize("row", TABLE_3_5, ids=[r[0] for r in TABLE_3_5])
def test_table_3_5_from_printed_inputs(row):
    """Eq. 3.27 with κ = 0.4 N/m on the printed (2-digit) inputs: every c_th within 1 Pa."""
    name, D, s, Z, phi, tan, c_m, c_th, _ = row
    c = an.theoretical_cohesion(an.KAPPA_WATER, phi, Z, tan, D, s)
    assert abs(c - c_th) < 1.0, (name, c, c_th)


@pytest.mark.parametrize("row", TABLE_3_5[1:4], ids=[r[0] for r in TABLE_3_5[1:4]])
def test_table_3_5_glass_beads_with_s_from_the_psd(row):
    """The printed s of the bead samples are eq. 3.26 on their PSDs rounded to 2 digits;
    with the unrounded s, c_th rounds to the printed integer (438, 302, 158): BV45's 438
    (not 439 from s = 0.99) comes from s = 0.9888."""
    name, D, s_printed, Z, phi, tan, c_m, c_th, psd = row
    s = an.size_factor(psd)
    assert round(s, 2) == s_printed
    assert an.size_factor(np.float32(psd.d_min), None) == pytest.approx(1.0)  # float32, one size
    assert an.mean_diameter(psd) == pytest.approx(D)
    c = an.theoretical_cohesion(an.KAPPA_WATER, phi, Z, tan, D, s)
    assert round(float(c)) == c_th, (name, s, c)


def test_table_3_5_simulation_s_is_not_table_3_3():
    """scenes.md §I.2: the simulation row's s = 0.79 cannot be recomputed from table 3.3.

    By number (as table 3.3 states, ⟨D⟩ = 1.65 mm) s = 0.874, giving c_th = 131 Pa; read as
    volume fractions s = 0.796 (but then ⟨D⟩ = 1.30 mm). The printed 118 Pa with the other
    printed inputs needs 0.785 ≤ s < 0.7897, i.e. the printed 0.79 itself (118.5 Pa)."""
    psd = prepare.TABLE_3_3
    assert an.mean_diameter(psd) == pytest.approx(1.65e-3)
    s_n = an.size_factor(psd)
    assert s_n == pytest.approx(0.87361, abs=1e-5)
    c_n = an.theoretical_cohesion(0.4, 0.6, 9, 0.48, 1.65e-3, s_n)
    assert c_n == pytest.approx(131.05, abs=0.01)
    assert an.size_factor(psd.diameters, psd.fractions, by="volume") == pytest.approx(0.79640, abs=1e-5)
    assert an.mean_diameter(psd.diameters, psd.fractions, by="volume") == pytest.approx(1.3043e-3, rel=1e-4)
    assert an.theoretical_cohesion(0.4, 0.6, 9, 0.48, 1.65e-3, 0.79) == pytest.approx(118.51, abs=0.01)


def test_size_factor_limits_and_forms():
    # monodisperse: 1; uniform [0, b]: 8/15 (the limit of the thesis)
    assert an.size_factor([1e-3, 1e-3, 1e-3]) == pytest.approx(1.0)
    assert an.size_factor(prepare.uniform(1e-12, 1e-3)) == pytest.approx(8 / 15, rel=1e-6)
    # closed form for uniform [a, b] = the mean over a fine sample of it
    d = 0.4e-3 + 0.4e-3 * (np.arange(100000) + 0.5) / 100000  # midpoint rule
    assert an.size_factor(prepare.uniform(0.4e-3, 0.8e-3)) == pytest.approx(an.size_factor(d), rel=1e-8)
    # classes: by hand for two classes, by number
    dd, ff = np.array([1.0, 3.0]), np.array([0.25, 0.75])
    m = lambda p: np.dot(ff, dd**p)
    assert an.size_factor(dd, ff) == pytest.approx(m(.5) * m(1) * m(1.5) / m(3))
    # scale-free; a normal law of zero width is monodisperse
    assert an.size_factor(dd * 1e-3, ff) == pytest.approx(an.size_factor(dd, ff))
    assert an.size_factor(prepare.normal(1e-3, 0.0, 5e-4, 2e-3)) == pytest.approx(1.0)
    nrm = prepare.normal(1e-3, 2e-4, 5e-4, 1.5e-3)
    assert an.size_factor(nrm) == pytest.approx(an.size_factor(nrm.sample(2_000_000, seed=1)), abs=1e-3)
    with pytest.raises(ValueError, match="fractions"):
        an.size_factor([1e-3, 2e-3], [0.5])
    with pytest.raises(ValueError, match="by"):
        an.size_factor([1e-3], by="mass")
    with pytest.raises(ValueError, match="diameters"):
        an.size_factor([-1e-3, 1e-3])


def test_theoretical_cohesion_equation_and_errors():
    # eq. 3.27 = tan phi * eq. 3.25, and eq. 3.25 = eq. 3.24 for independent radii
    d, f = np.array([1e-3, 2e-3]), np.array([0.4, 0.6])
    R = d / 2
    pair = sum(f[a] * f[b] * (R[a] + R[b]) * np.sqrt(R[a] * R[b]) for a in range(2) for b in range(2))
    sig_324 = 3 / (2 * np.pi) * 0.4 * 0.6 * 7 * pair / np.dot(f, d**3)
    sig = an.theoretical_tensile_strength(0.4, 0.6, 7, np.dot(f, d), an.size_factor(d, f))
    assert sig == pytest.approx(sig_324, rel=1e-12)
    assert an.theoretical_cohesion(0.4, 0.6, 7, 0.5, np.dot(f, d), an.size_factor(d, f)) == pytest.approx(0.5 * sig)
    for bad in (dict(kappa=-1), dict(phi_solid=1.5), dict(d_mean=0), dict(Z_L=-1)):
        kw = dict(kappa=0.4, phi_solid=0.6, Z_L=6, tan_phi=0.5, d_mean=1e-3, s=1.0) | bad
        with pytest.raises(ValueError, match=list(bad)[0]):
            an.theoretical_cohesion(**kw)


# --- Mohr–Coulomb fit ----------------------------------------------------------------------


def test_mohr_coulomb_exact_line():
    sigma = np.array([200.0, 400.0, 600.0, 800.0])
    tau = 120.0 + 0.48 * sigma
    fit = an.mohr_coulomb_fit(sigma, tau)
    assert fit.c == pytest.approx(120.0) and fit.tan_phi == pytest.approx(0.48)
    assert fit.phi_deg == pytest.approx(np.degrees(np.arctan(0.48)))
    assert fit.c_se == pytest.approx(0.0, abs=1e-9) and fit.n == 4
    np.testing.assert_allclose(fit.residuals, 0.0, atol=1e-9)
    f32 = an.mohr_coulomb_fit(sigma.astype(np.float32), tau.astype(np.float32))  # user data
    assert f32.c == pytest.approx(120.0, rel=1e-5) and f32.tan_phi == pytest.approx(0.48, rel=1e-6)
    two = an.mohr_coulomb_fit(sigma[:2], tau[:2])  # exact, no standard errors
    assert two.c == pytest.approx(120.0) and np.isnan(two.c_se) and np.isnan(two.tan_phi_se)
    with pytest.raises(ValueError, match="at least 2 points"):
        an.mohr_coulomb_fit([300.0], [200.0])
    with pytest.raises(ValueError, match="distinct"):
        an.mohr_coulomb_fit([300.0, 300.0], [200.0, 210.0])
    with pytest.raises(ValueError, match="same length"):
        an.mohr_coulomb_fit([300.0, 400.0], [200.0])


@pytest.mark.parametrize("weighted", [False, True])
def test_mohr_coulomb_matches_polyfit_covariance(weighted):
    rng = np.random.default_rng(3)
    sigma = np.repeat([200.0, 400.0, 600.0], 4) + rng.uniform(-10, 10, 12)
    tau = 150.0 + 0.58 * sigma + rng.normal(0, 15.0, 12)
    w = rng.uniform(0.5, 2.0, 12) if weighted else None
    fit = an.mohr_coulomb_fit(sigma, tau, weights=w)
    (b, a), cov = np.polyfit(sigma, tau, 1, w=w, cov=True)
    assert fit.c == pytest.approx(a, rel=1e-10) and fit.tan_phi == pytest.approx(b, rel=1e-10)
    assert fit.c_se == pytest.approx(np.sqrt(cov[1, 1]), rel=1e-8)
    assert fit.tan_phi_se == pytest.approx(np.sqrt(cov[0, 0]), rel=1e-8)
    assert fit.phi_se == pytest.approx(fit.tan_phi_se / (1 + b * b))
    np.testing.assert_allclose(fit.residuals, tau - fit.predict(sigma))
    assert abs(fit.c - 150.0) < 4 * fit.c_se  # the truth within the stated error


# --- hand-built states ---------------------------------------------------------------------

R = 1e-3
K = 1e4
DELTA = 1e-5
DRY = dict(K_n=K, alpha_n=0.0)
WET = dict(K_n=K, alpha_n=0.0, theta=0.0, gamma=0.072, D_form=0.0, V_b=1e-12)


def create(x, dtype=None, space=None, walls=None, wet=False, **kw):
    P = dj.make_particles(np.asarray(x, float), radius=R, density=2500.0, dtype=dtype)
    laws = dj.InteractionModel("linear", dj.Damping(), cohesion="capillary" if wet else None)
    dim = P.dim
    return dj.Simulation.create(P, laws=laws, species=WET if wet else DRY, dt=1e-6,
                                gravity=(0.0,) * dim, space=space, walls=walls, **kw)


def set_pairs(sim, table):
    """Hand-set the force on i, F_n, bonded and V of listed pairs {(i, j): (F, F_n, b, V)};
    other listed pairs get zero force; padding columns garbage (must be ignored)."""
    st = sim.state
    idx = np.asarray(st.nbrs.idx)
    N, C = st.particles.n, idx.shape[1]
    d = st.particles.dim
    F, Fn, b, V = np.full((C, d), 99.0), np.full(C, 99.0), np.ones(C), np.ones(C)
    for c in range(C):
        i, j = idx[:, c]
        if i >= N:
            continue
        f, fn, bb, vv = table.get((int(i), int(j)), (np.zeros(d), 0.0, 0.0, 0.0))
        F[c], Fn[c], b[c], V[c] = f, fn, bb, vv
    dt = st.particles.x.dtype
    pair = dict(st.pair)
    if "bonded" in pair:
        pair.update(bonded=jnp.asarray(b, dt), V=jnp.asarray(V, dt))
    return dataclasses.replace(st, pair_out=dict(F_n=jnp.asarray(Fn, dt), force=jnp.asarray(F, dt)),
                               pair=pair)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_stress_of_a_compressed_pair_is_analytic(dtype):
    """Two grains pressed together along X by the linear law: F = K δ, ℓ = 2R − δ, so
    σ_XX = K δ (2R − δ)/V > 0 (compression positive), all other components 0."""
    sim = create([[0, 0, 0], [2 * R - DELTA, 0, 0]], dtype=dtype)
    st = sim.state
    assert float(np.asarray(st.pair_out["F_n"]).max()) == pytest.approx(K * DELTA, rel=1e-5)
    V = 1e-8
    s = an.stress_tensor(st, volume=V)
    expect = np.zeros((3, 3))
    expect[0, 0] = K * DELTA * (2 * R - DELTA) / V
    np.testing.assert_allclose(s, expect, rtol=1e-5, atol=1e-6 * expect[0, 0])
    # default volume: the grains' bounding box (4R − δ) × 2R × 2R
    box = (4 * R - DELTA) * (2 * R) ** 2
    assert an.stress_tensor(st)[0, 0] == pytest.approx(expect[0, 0] * V / box, rel=1e-5)
    with pytest.raises(ValueError, match="volume"):
        an.stress_tensor(st, volume=-1.0)


def test_stress_of_a_periodic_chain_uses_the_minimum_image():
    """N grains at spacing a = 2R − δ around a periodic X box of length N a: N contacts
    (one through the boundary), σ_XX = N K δ a / V with V the box volume (the default)."""
    n, a = 4, 2 * R - DELTA
    L = n * a
    space = dj.periodic((0.0, 0.0, 0.0), (L, 6 * R, 6 * R))
    x = [[(k + 0.5) * a, 3 * R, 3 * R] for k in range(n)]
    sim = create(x, space=space)
    V = L * 36 * R * R
    s = an.stress_tensor(sim.state, model=sim.model)
    assert s[0, 0] == pytest.approx(n * K * DELTA * a / V, rel=1e-9)
    np.testing.assert_allclose(np.delete(s.ravel(), 0), 0.0, atol=1e-9 * s[0, 0])
    # without the periodic image the boundary pair's branch vector is wrong (3a, not −a)
    assert an.stress_tensor(sim.state, volume=V)[0, 0] != pytest.approx(s[0, 0], rel=1e-3)


def test_stress_includes_bridges_with_their_sign():
    """A compressive contact and a tensile capillary bridge across a gap, hand-set: the
    bridge (F = −f on i along ℓ) adds −f ℓ to σ_XX; bridges=False drops it."""
    g = 2e-5
    x = [[0, 0, 0], [2 * R - DELTA, 0, 0], [4 * R - DELTA + g, 0, 0]]
    sim = create(x, wet=True)
    f1, f2 = 3.0, 0.2
    st = set_pairs(sim, {(0, 1): ([-f1, 0, 0], f1, 1.0, 1e-12),    # on 0, pushed towards −X
                         (1, 2): ([f2, 0, 0], -f2, 1.0, 1e-12)})   # on 1, pulled towards 2
    V = 1e-8
    s = an.stress_tensor(st, volume=V)
    assert s[0, 0] == pytest.approx((f1 * (2 * R - DELTA) - f2 * (2 * R + g)) / V, rel=1e-12)
    assert an.stress_tensor(st, volume=V, bridges=False)[0, 0] == pytest.approx(
        f1 * (2 * R - DELTA) / V, rel=1e-12)
    # a tangential component on a contact: F = (F_x, F_y) on i, ℓ = −a e_x: σ_YX = F_y ℓ_x/V
    st2 = set_pairs(sim, {(0, 1): ([-f1, 0.5, 0], f1, 1.0, 1e-12)})
    s2 = an.stress_tensor(st2, volume=V)
    assert s2[1, 0] == pytest.approx(-0.5 * (2 * R - DELTA) / V) and s2[0, 1] == 0.0


def test_stress_with_wall_contacts_balances_the_boundary():
    """A column of two grains between a floor and a top plate, every overlap δ: the grain–
    grain term K δ (2R − δ) plus the two wall terms R K δ each, and σ V equals the
    boundary term Σ_walls (force of the grains on the wall) ⊗ (contact point)."""
    y0 = R - DELTA
    y1 = y0 + 2 * R - DELTA
    top = y1 + R - DELTA
    walls = dj.plane_walls([[0, 0, 0], [0, top, 0]], [[0, 1, 0], [0, -1, 0]])
    sim = create([[0, y0, 0], [0, y1, 0]], walls=walls)
    st = sim.state
    f = K * DELTA
    fw = np.zeros((2, 2, 3))
    fw[0, 0, 1], fw[1, 1, 1] = f, -f  # floor pushes grain 0 up, the plate pushes grain 1 down
    np.testing.assert_allclose(-fw.sum(0), np.asarray(st.wall_force), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(an.wall_contact_forces(sim), fw, rtol=1e-9, atol=1e-9 * f)
    V = 1e-8
    s = an.stress_tensor(st, volume=V, wall_forces=fw)
    assert s[1, 1] == pytest.approx(f * (2 * R - DELTA + 2 * R) / V, rel=1e-9)
    boundary = -f * (y0 - R) + f * (y1 + R)  # contact points x_i − R n on the two walls
    assert s[1, 1] * V == pytest.approx(boundary, rel=1e-9)
    assert an.stress_tensor(st, volume=V)[1, 1] == pytest.approx(f * (2 * R - DELTA) / V, rel=1e-9)
    with pytest.raises(ValueError, match="wall_forces"):
        an.stress_tensor(st, volume=V, wall_forces=np.zeros((2, 3)))

    # wall stresses on the top plate: N = K δ pushing up, σ = N/S
    S = 1.662e-3
    sig, tau = an.wall_stresses(st, 1, S, normal=1, shear=0)
    assert sig == pytest.approx(f / S, rel=1e-9) and tau == pytest.approx(0.0, abs=1e-12)
    sig_f, _ = an.wall_stresses(st, 0, S, normal=[0, -1, 0])  # the floor, pushed down
    assert sig_f == pytest.approx(f / S, rel=1e-9)


def test_wall_stresses_of_a_trajectory_and_a_wall_set():
    # frames × walls × dim: the upper half made of walls 1 and 2, shear along X
    Fw = np.zeros((3, 3, 3))
    Fw[:, 1] = [[1.0, 2.0, 0.0], [2.0, 2.0, 0.0], [3.0, 2.0, 0.0]]
    Fw[:, 2] = [[0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]
    Fw[:, 0] = 100.0  # another wall, not summed
    sig, tau = an.wall_stresses(Fw, [1, 2], 2.0, normal=1, shear=0)
    np.testing.assert_allclose(sig, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(tau, [0.75, 1.25, 1.75])
    _, tau_v = an.wall_stresses(Fw, [1, 2], 2.0, shear=[1, 1, 0])
    np.testing.assert_allclose(tau_v, (np.array([1.5, 2.5, 3.5]) + 2.0) / np.sqrt(2) / 2.0)
    with pytest.raises(ValueError, match="walls"):
        an.wall_stresses(Fw, [3], 2.0)
    with pytest.raises(ValueError, match="section"):
        an.wall_stresses(Fw, 1, 0.0)
    with pytest.raises(ValueError, match="normal"):
        an.wall_stresses(Fw, 1, 1.0, normal=5)


def _star(dtype=None):
    """2D: grain 0 at the origin with contacts at 40°, 130°, 220° and a bridge across a gap
    at 300°; hand-set forces: strong 5 N, weak 1 N, tensile contact −0.5 N, bridge −0.2 N."""
    angles = {1: 40.0, 2: 130.0, 3: 220.0, 4: 300.0}
    x = [[0.0, 0.0]]
    for k, a in angles.items():
        dist = 2 * R - DELTA if k < 4 else 2 * R + 2e-5
        x.append([dist * np.cos(np.radians(a)), dist * np.sin(np.radians(a))])
    sim = create(x, dtype=dtype, wet=True)
    Fn = {1: 5.0, 2: 1.0, 3: -0.5, 4: -0.2}
    table = {(0, k): (np.zeros(2), Fn[k], 1.0, 1e-12) for k in angles}
    return sim, set_pairs(sim, table), angles


def nn(a):
    n = np.array([np.cos(np.radians(a)), np.sin(np.radians(a))])
    return np.outer(n, n)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_fabric_tensor_of_a_hand_built_contact_set(dtype):
    sim, st, ang = _star(dtype)
    tol = 1e-5 if dtype == jnp.float32 else 1e-9
    F = an.fabric_tensor(st)
    np.testing.assert_allclose(F, (nn(40) + nn(130) + nn(220)) / 3, atol=tol)
    assert np.trace(F) == pytest.approx(1.0)
    # n and −n are the same direction: contacts at 40° and 220° make 40° the major one
    assert an.principal_direction(F) == pytest.approx(40.0, abs=1e-3)
    assert an.principal_direction(F, degrees=False) == pytest.approx(np.radians(40.0), abs=1e-5)
    Fb = an.fabric_tensor(st, bridges=True)
    np.testing.assert_allclose(Fb, (nn(40) + nn(130) + nn(220) + nn(300)) / 4, atol=tol)
    # classes: ⟨F_n⟩ over compressive contacts = 3 N -> strong {40°}, weak {130°}
    np.testing.assert_allclose(an.fabric_tensor(st, force_class="strong"), nn(40), atol=tol)
    np.testing.assert_allclose(an.fabric_tensor(st, force_class="weak"), nn(130), atol=tol)
    np.testing.assert_allclose(an.fabric_tensor(st, bridges=True, force_class="tensile"),
                               (nn(220) + nn(300)) / 2, atol=tol)
    with pytest.raises(ValueError, match="force_class"):
        an.fabric_tensor(st, force_class="big")


def test_principal_direction_of_rotated_tensors():
    for alpha in (0.0, 40.0, 80.0, 90.0, 135.0, 179.0):
        c, s = np.cos(np.radians(alpha)), np.sin(np.radians(alpha))
        Rm = np.array([[c, -s], [s, c]])
        F2 = Rm @ np.diag([0.7, 0.3]) @ Rm.T
        assert an.principal_direction(F2) == pytest.approx(alpha % 180.0, abs=1e-9)
        F3 = np.zeros((3, 3))  # the same in the vertical XY plane of a 3D tensor
        F3[:2, :2] = 0.8 * F2
        F3[2, 2] = 0.2
        assert an.principal_direction(F3, plane=(0, 1)) == pytest.approx(alpha % 180.0, abs=1e-9)
    # plane (Y, X): measured from Y towards X
    assert an.principal_direction(np.diag([0.2, 0.8, 0.0]), plane=(1, 0)) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="plane"):
        an.principal_direction(np.eye(3), plane=(1, 1))


# --- partial coordinations over a run ------------------------------------------------------

# a chain along X: (gap D_n [m], F_n [N], bonded, V [m³]) of each consecutive pair
CHAIN_A = [(-DELTA, 3.0, 1.0, 1e-12),   # c+ wet contact
           (-DELTA, -1.0, 1.0, 1e-12),  # c− tensile contact
           (2e-5, -0.5, 1.0, 1e-12),    # −  bridge across a gap
           (4e-5, 0.0, 0.0, 0.0),       # listed, nothing
           (-DELTA, 1.0, 1.0, 0.0)]     # c+ dry contact (bonded, no liquid: not a bridge)
# the next frame: the tensile contact turned compressive, the gap bridge broke
CHAIN_B = [(-DELTA, 3.0, 1.0, 1e-12), (-DELTA, 2.0, 1.0, 1e-12), (2e-5, 0.0, 0.0, 0.0),
           (4e-5, 0.0, 0.0, 0.0), (-DELTA, 1.0, 1.0, 0.0)]
FIELDS = ("t", "x", "pair_idx", "pair_F_n", "pair_bonded", "pair_V")


def chain_frames():
    x = np.zeros((len(CHAIN_A) + 1, 3))
    for k, (D, *_) in enumerate(CHAIN_A):
        x[k + 1, 0] = x[k, 0] + 2 * R + D
    sim = create(x, wet=True)
    states = []
    for chain in (CHAIN_A, CHAIN_B):
        table = {(k, k + 1): (np.zeros(3), fn, b, v) for k, (_, fn, b, v) in enumerate(chain)}
        states.append(set_pairs(sim, table))
    obs = dj.observer(FIELDS)  # what Simulation.run records, frame by frame
    traj = {f: np.stack([np.asarray(obs(s)[f]) for s in states]) for f in FIELDS}
    return sim, states, traj


def test_partial_coordinations_over_frames_are_exact():
    sim, states, traj = chain_frames()
    N = 6
    pc = an.partial_coordinations(traj, sim)
    np.testing.assert_array_equal(pc.z_c_plus, [2 * 2 / N, 2 * 3 / N])
    np.testing.assert_array_equal(pc.z_c_minus, [2 * 1 / N, 0.0])
    np.testing.assert_array_equal(pc.z_minus, [2 * 1 / N, 0.0])
    np.testing.assert_array_equal(pc.Z_L, [2 * 3 / N, 2 * 2 / N])
    np.testing.assert_allclose(pc.gap_fraction, [1 / 3, 0.0])
    np.testing.assert_allclose(pc.z, [8 / N, 6 / N])
    # the same from the states, and frame by frame = interaction_classes / liquid_coordination
    ps = an.partial_coordinations(states, sim.state.particles.radius)
    for k, st in enumerate(states):
        c = an.interaction_classes(st)
        assert (ps.z_c_plus[k], ps.z_c_minus[k], ps.z_minus[k]) == (c.z_c_plus, c.z_c_minus, c.z_minus)
        assert ps.Z_L[k] == an.liquid_coordination(st)
    # a dry record: no Z_L
    dry = {k: v for k, v in traj.items() if k not in ("pair_bonded", "pair_V")}
    pd = an.partial_coordinations(dry, sim)
    assert pd.Z_L is None and pd.gap_fraction is None
    np.testing.assert_array_equal(pd.z_c_plus, pc.z_c_plus)
    with pytest.raises(ValueError, match="pair_F_n"):
        an.partial_coordinations({"x": traj["x"], "pair_idx": traj["pair_idx"]}, sim)
    with pytest.raises(ValueError, match="radius"):
        an.partial_coordinations(traj, np.ones(3))


def test_fabric_and_stress_series_match_the_state_functions():
    sim, states, _ = chain_frames()
    # give the contacts of frame 1 a force vector so that the stress differs between frames
    st1 = states[1]
    idx = np.asarray(st1.nbrs.idx)
    force = np.where((idx[0] < 6)[:, None], [[-2.0, 0.3, 0.0]], 0.0)
    states[1] = dataclasses.replace(st1, pair_out=dict(st1.pair_out, force=jnp.asarray(force)))
    fields = FIELDS + ("pair_force",)
    obs = dj.observer(fields)
    traj = {f: np.stack([np.asarray(obs(s)[f]) for s in states]) for f in fields}
    V = 1e-8
    ss = an.stress_series(traj, sim, V)
    fs = an.fabric_series(traj, sim, bridges=True)
    assert ss.shape == (2, 3, 3) and fs.shape == (2, 3, 3)
    for k, st in enumerate(states):
        np.testing.assert_allclose(ss[k], an.stress_tensor(st, volume=V), rtol=1e-12)
        np.testing.assert_allclose(fs[k], an.fabric_tensor(st, bridges=True), rtol=1e-12)
    assert np.any(ss[0] != ss[1])
    np.testing.assert_allclose(an.stress_series(states, sim, [V, 2 * V])[1], ss[1] / 2)
    # all along X: α = 0
    assert [an.principal_direction(f) for f in fs] == [0.0, 0.0]
    with pytest.raises(ValueError, match="pair_force"):
        an.stress_series({k: v for k, v in traj.items() if k != "pair_force"}, sim, V)
    with pytest.raises(ValueError, match="volume"):
        an.stress_series(traj, sim, 0.0)


def test_wall_contact_forces_under_gravity_and_refusals():
    """The recovered per-wall forces do not depend on gravity or κ_m (the weight and the
    inertia are removed exactly); a grain in two walls' contact is refused."""
    walls = dj.plane_walls([[0, 0, 0], [-R + DELTA, 0, 0]], [[0, 1, 0], [1, 0, 0]])
    P = dj.make_particles([[0, R - DELTA, 0], [4 * R, R - 2 * DELTA, 0]], radius=R, density=2500.0)
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()), species=DRY,
                               dt=1e-6, walls=walls, mass_factor=3.0)
    with pytest.raises(ValueError, match=r"grains \[0\] touch several walls"):
        an.wall_contact_forces(sim)
    P2 = dj.make_particles([[4 * R, R - 2 * DELTA, 0]], radius=R, density=2500.0)
    sim2 = dj.Simulation.create(P2, laws=dj.InteractionModel("linear", dj.Damping()), species=DRY,
                                dt=1e-6, walls=walls, mass_factor=3.0)
    fw = an.wall_contact_forces(sim2)
    np.testing.assert_allclose(fw[0, 0], [0, 2 * K * DELTA, 0], rtol=1e-9)
    np.testing.assert_allclose(fw[0, 1], 0.0)
    with pytest.raises(ValueError, match="params and model"):
        an.wall_contact_forces(sim2.state)
    np.testing.assert_allclose(an.wall_contact_forces(sim2.state, sim2.params, sim2.model), fw)


def test_series_read_a_real_run_record():
    """The fields Simulation.run records feed the series; the last frame agrees with the
    state functions on the final state (whichever engine ran)."""
    x = [[0, R, 0], [2 * R - DELTA, R, 0], [4 * R + DELTA, R, 0]]
    walls = dj.plane_walls([[0, 0, 0]], [[0, 1, 0]])
    sim = create(x, wet=True, walls=walls)
    tr = sim.run(20, every=10, fields=FIELDS + ("pair_force", "wall_force"), progress=False)
    st = sim.state
    pc = an.partial_coordinations(tr, sim)
    c = an.interaction_classes(st)
    assert (pc.z_c_plus[-1], pc.z_c_minus[-1], pc.z_minus[-1]) == (c.z_c_plus, c.z_c_minus, c.z_minus)
    assert pc.Z_L[-1] == an.liquid_coordination(st)
    np.testing.assert_allclose(an.stress_series(tr, sim, 1e-8)[-1], an.stress_tensor(st, volume=1e-8))
    np.testing.assert_allclose(an.fabric_series(tr, sim)[-1], an.fabric_tensor(st))
    sig, _ = an.wall_stresses(tr["wall_force"], 0, 1e-4, normal=[0, -1, 0])
    assert sig.shape == (2,) and sig[-1] == pytest.approx(-float(st.wall_force[0, 1]) / 1e-4)
