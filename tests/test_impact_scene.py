"""Wall-impact stability benchmark of the thesis (§2.3.6, table 2.5, figs. 2.26–2.30).

Reference numbers (float64, K_n set by Δt_c = π√(m/K_n) = 2e-5 s): D_e = 6.1e-7 m at
dt = 5e-7 s, 1.5e-5 m at 1e-6 s, 1.0e-2 m at 1e-5 s; e measured at dt = 1e-8 s within
0.15 % of exp(−απ/√(1−α²)) for α ≤ 0.5 with the attractive convention.

Engine: JAX (the scene steps ``dj.step`` in its own jitted loop, not ``Simulation.run``;
tests/test_physics.py runs impacts and restitution on both engines).
"""

import functools
import math

import numpy as np
import pytest

import dem_jax as dj
from dem_jax.scenes import impact

DT_C = impact.CONTACT_DURATION

# the same runs serve several tests (read-only results): each is simulated once per session
wall_impact = functools.cache(impact.wall_impact)


def test_scene_constants_match_table_2_5():
    # X_w = v_x v_y/g + R: the printed 112.040816e-3 m is that formula with g = 9.8
    assert impact.wall_position() == pytest.approx(111.936799e-3, abs=1e-9)
    assert impact.wall_position(g=9.8) == pytest.approx(impact.WALL_X_TABLE, abs=1e-9)
    m = impact.grain_mass()
    assert m == pytest.approx(2500.0 * 4.0 / 3.0 * math.pi * 1e-6)
    K = impact.default_stiffness()
    assert dj.contact_duration(m, K) == pytest.approx(DT_C, rel=1e-12)


def test_analytic_trajectory_returns_to_start():
    """Exact elastic reference: back at x = 0 at T = 2 t_choc + Δt_c, continuous."""
    t_choc = 1.0 / 9.81
    x, y = impact.analytic_trajectory(2 * t_choc + DT_C)
    assert x == pytest.approx(0.0, abs=1e-12)
    xi, _ = impact.analytic_trajectory(2 * t_choc, finite_contact=False)
    assert xi == pytest.approx(0.0, abs=1e-12)
    for tc in (t_choc, t_choc + DT_C):  # continuity at both ends of the contact
        a, _ = impact.analytic_trajectory(tc - 1e-12)
        b, _ = impact.analytic_trajectory(tc + 1e-12)
        assert abs(a - b) < 1e-9


@pytest.mark.slow
def test_de_jumps_above_thesis_dt_max():
    """Fig. 2.27: small D_e below δt_max ≈ 2e-6 s, three to four decades more at 1e-5 s."""
    fine = wall_impact(1e-6)
    finer = wall_impact(5e-7, flight="analytic")
    coarse = wall_impact(1e-5)
    for r in (fine, finer, coarse):
        assert r["touched"]
    assert fine["D_e"] < 1e-4  # measured 1.5e-5 m
    assert finer["D_e"] < 1e-5  # measured 6.1e-7 m
    assert coarse["D_e"] > 1e-3  # measured 1.0e-2 m
    assert coarse["D_e"] > 1e3 * finer["D_e"]
    # the elastic grain is back near its start position
    assert np.linalg.norm(fine["final_position"]) < 1e-4


def test_thesis_floor_is_the_contact_duration():
    """With the thesis's reference (instantaneous bounce), D_e levels off at v_x Δt_c."""
    r = wall_impact(1e-7, flight="analytic")
    assert r["D_e"] < 1e-6
    assert r["D_e_instant"] == pytest.approx(1.0 * DT_C, rel=0.01)


def test_printed_wall_position_gives_the_same_picture():
    """With the table's X_w the impact is 1e-4 s after the apex; nothing else changes."""
    fine = wall_impact(1e-6, wall_x=impact.WALL_X_TABLE, flight="analytic")
    coarse = wall_impact(1e-5, wall_x=impact.WALL_X_TABLE, flight="analytic")
    assert fine["t_choc"] == pytest.approx(impact.WALL_X_TABLE - 1e-2)
    assert fine["contact_start"] == pytest.approx(fine["t_choc"], abs=1e-9)
    assert fine["final_position"][0] == pytest.approx(0.0, abs=1e-4)
    assert fine["D_e"] < 1e-4 < 1e-3 < coarse["D_e"]


@pytest.mark.parametrize("dt,alpha", [(1e-5, 0.0), (3e-6, 0.0), (3e-6, 0.3)])
def test_analytic_flight_equals_simulated_flight(dt, alpha):
    """Velocity Verlet is exact in free flight: the short-cut gives the same run."""
    a = wall_impact(dt, alpha_n=alpha)
    b = wall_impact(dt, alpha_n=alpha, flight="analytic")
    assert a["n_steps"] == b["n_steps"]
    np.testing.assert_allclose(a["t"], b["t"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(a["x"], b["x"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(a["y"], b["y"], rtol=0, atol=1e-8)
    assert a["e_n"] == pytest.approx(b["e_n"], abs=1e-7)


def test_elastic_restitution_is_one():
    assert wall_impact(1e-6)["e_n"] == pytest.approx(1.0, abs=1e-3)  # 1.00015
    assert wall_impact(1e-8, flight="analytic")["e_n"] == pytest.approx(1.0, abs=1e-6)


ALPHAS = (0.1, 0.215, 0.5)


@pytest.fixture(scope="module")
def restitution():
    return impact.restitution_versus_alpha(ALPHAS, dt=1e-8)


def test_attractive_damping_matches_eq_2_58(restitution):
    r = restitution
    np.testing.assert_allclose(r["e_attractive"], np.exp(-r["alpha_n"] * np.pi / np.sqrt(1 - r["alpha_n"] ** 2)),
                               rtol=0.01)
    np.testing.assert_allclose(r["e_attractive"], r["e_theory"], rtol=5e-3)  # measured ≤ 0.13 %
    np.testing.assert_allclose(r["alpha_eq_2_58_attractive"], ALPHAS, rtol=5e-3)
    assert float(dj.alpha_from_restitution(0.5)) == pytest.approx(0.215, abs=1e-3)
    assert r["e_attractive"][1] == pytest.approx(0.5, abs=5e-3)  # α = 0.215 ↔ e = 0.5


def test_clipped_damping_restitutes_more(restitution):
    r = restitution
    assert np.all(r["e_clipped"] > 1.01 * r["e_attractive"])
    assert np.all(np.diff(r["e_clipped"]) < 0)
    assert r["e_clipped"][2] > 1.5 * r["e_theory"][2]  # α = 0.5: 0.298 vs 0.163
    assert np.all(r["e_clipped"] < 1.0)


def test_contact_duration_matches_oscillating_mass():
    """Eq. 2.54: Δt_c = π√(m/K_n); damped (attractive): π/(ω√(1−α²))."""
    r = wall_impact(1e-6)
    assert r["contact_duration"] == pytest.approx(DT_C, rel=0.02)  # measured −0.1 %
    assert r["contact_start"] == pytest.approx(r["t_choc"], abs=1e-9)
    assert r["max_overlap"] == pytest.approx(1.0 * DT_C / math.pi, rel=0.02)  # v/ω
    r = wall_impact(1e-8, flight="analytic")
    assert r["contact_duration"] == pytest.approx(DT_C, rel=1e-3)
    r = wall_impact(1e-8, alpha_n=0.5, allow_attractive=True, flight="analytic")
    assert r["contact_duration"] == pytest.approx(DT_C / math.sqrt(0.75), rel=0.01)


def test_sweeps_and_figures(tmp_path):
    d = impact.de_versus_dt([1e-6, 1e-5], flight="analytic")
    assert d["D_e"].shape == (2,) and d["D_e"][1] > d["D_e"][0]
    p27 = tmp_path / "fig_2_27.png"
    impact.plot_fig_2_27(p27, data=d)
    r = impact.restitution_versus_alpha([0.0, 0.3], dt=1e-7)
    assert r["e_attractive"][0] == pytest.approx(1.0, abs=1e-5)
    p29 = tmp_path / "fig_2_29.png"
    impact.plot_fig_2_29(p29, data=r)
    for p in (p27, p29):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_input():
    with pytest.raises(ValueError, match="dt"):
        impact.wall_impact(0.0)
    with pytest.raises(ValueError, match="alpha_n"):
        impact.wall_impact(1e-6, alpha_n=1.0)
    with pytest.raises(ValueError, match="flight"):
        impact.wall_impact(1e-5, flight="skip")
