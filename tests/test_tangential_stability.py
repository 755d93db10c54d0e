"""The explicit bound of the tangential laws' stick branch (dem_jax.timestep.tangential_stability):
S = K_t dt (c_1 + c_2) for the regularized Coulomb law, S = dt sqrt(K_t (c_1 + c_2)) for the
spring slider, c = (1/m + R^2/I)/kappa per grain (3.5/m spheres, 3/m disks, 0 for a wall
that does not yield); Simulation.create warns above S = 2. Set-up only (no run)."""

import warnings

import numpy as np
import pytest

import dem_jax as dj
from dem_jax import config, drivers, timestep
from dem_jax.scenes import direct_shear, traffic


def _stick_warnings(record):
    return [w for w in record if "stick branch" in str(w.message)]


def test_compliance_and_stick_number_by_hand():
    """Hand-computed: a 1 mm sphere (m = 1.309e-6 kg) has c = 3.5/m, a 6 mm disk (per metre,
    m = 0.0707 kg) c = 3/m; blocked grains and position-driven walls 0, a force-driven wall
    1/M; the mass factor divides c."""
    m_s = 2500.0 * np.pi / 6.0 * 1e-9
    P3 = dj.make_particles(np.array([[0.0, 0, 0], [5e-3, 0, 0]]), 0.5e-3, density=2500.0,
                           blocked=np.array([False, True]), dtype=np.float64)
    np.testing.assert_allclose(timestep.grain_compliance(P3), [3.5 / m_s, 0.0], rtol=1e-12)
    np.testing.assert_allclose(timestep.grain_compliance(P3, 4.0)[0], 3.5 / m_s / 4.0)
    m_d = 2500.0 * np.pi * 0.003 ** 2
    P2 = dj.make_particles(np.array([[0.0, 0]]), 3e-3, density=2500.0, dtype=np.float64)
    np.testing.assert_allclose(timestep.grain_compliance(P2), [3.0 / m_d], rtol=1e-12)
    W = dj.plane_walls(np.zeros((2, 2)), np.array([[0.0, 1.0], [0.0, -1.0]]))
    W = drivers.drive(W, 1, y=drivers.force(-1.0), mass=0.5)
    np.testing.assert_allclose(timestep.wall_compliance(W), [0.0, 2.0])
    # the low-stress table 3.4: two 1 mm spheres, K_t = 1 N.s/m, dt = 1e-6 s
    S = timestep.stick_number("viscous", 1.0, 1e-6, 3.5 / m_s, 3.5 / m_s)
    assert S == pytest.approx(7.0e-6 / m_s) and S == pytest.approx(5.348, abs=1e-3)
    # a sphere on a fixed wall: half of that; disks (traffic defaults, S = 0.99 at 2.5 %)
    assert timestep.stick_number("viscous", 1.0, 1e-6, 3.5 / m_s, 0.0) == pytest.approx(S / 2)
    dt = 0.025 * np.pi * np.sqrt(0.5 * m_d / 1e7)
    assert timestep.stick_number("viscous", 2.5e3, dt, 3 / m_d, 3 / m_d) == pytest.approx(
        traffic.tangential_stability(2.5e3, dt, m_d, m_d)) == pytest.approx(0.99, abs=0.01)
    # spring: S = omega dt; the limits give S = 2
    Ss = timestep.stick_number("spring", 1e3, 1e-5, 3.5 / m_s, 0.0)
    assert Ss == pytest.approx(1e-5 * np.sqrt(3.5e3 / m_s))
    for branch, K, c1, c2 in (("viscous", 1.0, 3.5 / m_s, 3.5 / m_s), ("spring", 1e3, 3 / m_d, 0)):
        K_max, dt_max = timestep.stable_limits(branch, K, 1e-6, c1, c2)
        assert timestep.stick_number(branch, K_max, 1e-6, c1, c2) == pytest.approx(2.0)
        assert timestep.stick_number(branch, K, dt_max, c1, c2) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="branch"):
        timestep.stick_number("creep", 1.0, 1e-6, 1.0, 1.0)


def test_rows_per_species_pair_and_wall():
    """Two species of disks (2D), the lightest grain of each, harmonic K_t mixing, the
    wall's own K_t and mu; a frictionless wall is left out; spring_slider's branch."""
    x = np.array([[0.0, 0.01], [0.01, 0.01], [0.02, 0.01], [0.03, 0.01]])
    R = np.array([1e-3, 2e-3, 2e-3, 4e-3])
    sp = np.array([0, 0, 1, 1])
    P = dj.make_particles(x, R, density=1000.0, species=sp, dtype=np.float64)
    m = 1000.0 * np.pi * R ** 2
    W = dj.plane_walls(np.zeros((2, 2)), np.array([[0.0, 1.0], [0.0, 1.0]]))
    laws = dj.InteractionModel("linear", tangential="coulomb")

    def stab(laws, species, walls=None, wall_params=None):  # set-up tables only, no compile
        prm = dj.make_params(laws, 2, 0 if walls is None else walls.n, species, wall_params,
                             dt=1e-5, dim=2, dtype=np.float64)
        return timestep.tangential_stability(laws, prm, P, walls)

    got = stab(laws, dict(K_n=1e3, alpha_n=0.1, mu=0.5, K_t=[1.0, 3.0]), W,
               dict(K_t=[2.0, 2.0], mu=[0.3, 0.0]))
    rows = {r["pair"]: r for r in got}
    assert set(rows) == {"species 0-species 0", "species 0-species 1", "species 1-species 1",
                         "species 0-wall 0", "species 1-wall 0"}
    c0, c1 = 3.0 / m[0], 3.0 / m[2]
    K01 = 2 * 1.0 * 3.0 / 4.0
    for pair, K, c, mm in (("species 0-species 0", 1.0, 2 * c0, m[0]),
                           ("species 0-species 1", K01, c0 + c1, m[0]),
                           ("species 1-species 1", 3.0, 2 * c1, m[2]),
                           ("species 0-wall 0", 2.0, c0, m[0]), ("species 1-wall 0", 2.0, c1, m[2])):
        r = rows[pair]
        assert r["K_t"] == pytest.approx(K) and r["m_1"] == pytest.approx(mm)
        assert r["S"] == pytest.approx(K * 1e-5 * c, rel=1e-12)
        assert r["K_t_max"] == pytest.approx(2.0 / (1e-5 * c))
        assert r["dt_max"] == pytest.approx(2.0 / (K * c))
    assert got[0]["S"] == max(r["S"] for r in rows.values())
    spring = dj.InteractionModel("linear", tangential="spring_slider")
    r = stab(spring, dict(K_n=1e3, alpha_n=0.1, mu=0.5, K_t=1e3))[0]
    assert r["pair"] == "species 0-species 0" and r["branch"] == "spring"
    assert r["S"] == pytest.approx(1e-5 * np.sqrt(1e3 * 2 * c0))
    assert stab(dj.InteractionModel("linear"), dict(K_n=1e3, alpha_n=0.1)) == []


def _low_stress(**kw):
    """Table 3.4 (low_stress_shear.toml with the table's K_t = 1 N·s/m: the file ships 0.25,
    within the bound) on the three grain sizes of table 3.3."""
    cfg = config.load("low_stress_shear.toml", ["contact.K_t=1.0"])
    k = cfg["contact"]
    assert (k["K_t"], k["dt"]) == (1.0, 1e-6)
    x = np.array([[0.0, 0, 0], [5e-3, 0, 0], [10e-3, 0, 0]])
    P = dj.make_particles(x, np.array([0.5e-3, 0.75e-3, 1e-3]),
                          density=cfg["sample"]["density"])
    return dj.Simulation.create(P, laws=direct_shear.laws(False), dt=k["dt"],
                                species=dict(K_n=k["K_n"], alpha_n=k["alpha_n"], mu=k["mu"],
                                             K_t=k["K_t"]), **kw)


def test_create_warns_for_the_low_stress_table_3_4():
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        sim = _low_stress()
    (w,) = _stick_warnings(rec)
    assert w.category is RuntimeWarning and w.filename == __file__
    msg = str(w.message)
    for part in ("'coulomb'", "species 0-species 0", "K_t = 1 N.s/m", "dt = 1e-06 s",
                 "S = 5.35", "K_t < 0.374 N.s/m", "dt < 3.74e-07 s", "unstable='ignore'"):
        assert part in msg, (part, msg)
    assert sim.tangential_stability()[0]["S"] == pytest.approx(5.35, abs=0.01)
    assert sim._stability_attrs() == {"tangential_S": pytest.approx(5.35, abs=0.01),
                                      "tangential_S_pair": "species 0-species 0"}
    with pytest.raises(ValueError, match="S = 5.35"):
        _low_stress(unstable="raise")
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        _low_stress(unstable="ignore")
    assert not _stick_warnings(rec)
    with pytest.raises(ValueError, match="unstable must be"):
        _low_stress(unstable="error")


def test_create_is_quiet_for_the_traffic_defaults():
    """Two 6 mm soil disks (the lightest pair), a fixed base disk and a one-disk shoe clump
    force-driven along Y, at the shipped K_t = 2.5e3 N.s/m and dt = 2.5 % of the critical
    step: S = 0.99 for the soil pair, no warning; the force-driven shoe counts 1/M."""
    cfg = config.load("traffic.toml")
    kc = cfg["contact"]
    assert (kc["K_t"], kc["dt_fraction"]) == (2.5e3, 0.025)
    x = np.array([[0.0, 0.02], [0.02, 0.02], [0.04, 0.0], [0.06, 0.04]])
    R = np.array([3e-3, 3e-3, 4e-3, 4e-3])
    P = dj.make_particles(x, R, density=cfg["soil"]["density"], species=[0, 0, 0, 1],
                          blocked=[False, False, True, False])
    P, cl = dj.make_clumps(P, [[3]])
    cl = drivers.drive(cl, 0, x=drivers.velocity(0.0), y=drivers.force(-1.0))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        sim = dj.Simulation.create(P, laws=traffic.laws(), species=traffic.species(cfg, 0.0),
                                   clumps=cl, dt_fraction=kc["dt_fraction"])
    assert not _stick_warnings(rec)
    rows = {r["pair"]: r for r in sim.tangential_stability()}
    m = 2500.0 * np.pi * 0.003 ** 2
    dt = float(sim.params.dt)
    assert rows["species 0-species 0"]["S"] == pytest.approx(3 * 2.5e3 * dt * 2 / m, rel=1e-5)
    assert rows["species 0-species 0"]["S"] == pytest.approx(0.99, abs=0.01)
    M = 2500.0 * np.pi * 0.004 ** 2
    assert rows["species 0-species 1"]["c_2"] == pytest.approx(1.0 / M, rel=1e-5)
