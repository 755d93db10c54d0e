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
