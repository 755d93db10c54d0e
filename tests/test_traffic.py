"""2D trafficability under a track shoe (thesis §4.3, ../shared/scenes.md F), reduced from
the shipped traffic_quick.toml (engine="auto", as users run it: the native engine, the
shoe a clump; one kernel thread): 100 soil disks
6–12 mm (≈ 7 cm of soil) under the 1000 N shoe over 3 cm of travel, F° = 0 and 100 N
(at this size and travel, F° = 20 N raises ⟨R_h⟩ by 30 N, within 1σ of its fluctuations;
100 N, a strongly cemented soil, stands out of them)."""

import numpy as np
import pytest

from dem_jax.scenes import traffic

QUICK = [("soil.n", 100), ("soil.max_time", 0.5), ("shoe.travel", 0.03), ("shoe.steady", 0.01),
         ("shoe.settle", 0.02), ("output.engine", "auto"), ("output.vtu", False),
         ("output.progress", False),
         # half the default cost at the same tangential step number S ~ 1 (the default
         # K_t = 2.5e3 at dt_fraction 0.025): the test checks the machinery, not K
         ("contact.K_t", 1.25e3), ("contact.dt_fraction", 0.05)]


@pytest.fixture(scope="module")
def traffic_runs(tmp_path_factory):
    from dem_jax import config
    out = tmp_path_factory.mktemp("traffic")
    # one kernel thread: the runs are chaotic and the native kernel's sums depend on the
    # thread count, so the resistances asserted below are one reproducible sample
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEM_JAX_THREADS", "1")
        res = config.run("traffic_quick.toml", out=str(out),
                         overrides=QUICK + [("campaign", {"cohesion.f0": [0.0, 100.0]})],
                         progress=False)
    return {r["f0"]: r for r in res}, out


@pytest.mark.slow
def test_resistance_grows_with_cohesion(traffic_runs):
    import h5py
    runs, out = traffic_runs
    dry, coh = runs[0.0], runs[100.0]
    assert dry["engine"] == "native" and coh["engine"] == "native"
    # the shoe carries N: the soil pushes it up by N on average (weight included)
    with h5py.File(out / "f0=0" / "traffic.h5") as f:
        x, Rh, dh = f["travel"][()], f["R_h"][()], f["dh"][()]
    assert x[-1] == pytest.approx(0.03, rel=0.05)
    assert dry["R_h_mean"] > 0.1 * 1000.0       # friction under N = 1000 N resists
    sem = np.hypot(dry["R_h_sem"], coh["R_h_sem"])
    assert coh["R_h_mean"] > dry["R_h_mean"] + 2 * sem   # R_h grows with F°
    assert dry["eta"] == 0.0 < coh["eta"]
    assert np.all(np.isfinite(dh))
    s = traffic.summarize(  # K and R_0 of eq. 4.3 from the two runs
        {"output": {"plots": False}}, list(runs.values()), str(out))
    row = s["series"][0]
    assert row["K"] == pytest.approx((coh["R_h_mean"] - dry["R_h_mean"]) / 100.0)
    assert row["R_0"] == pytest.approx(dry["R_h_mean"])


def test_fit_K_and_validation():
    K, R0 = traffic.fit_K([0, 1, 10, 20], [500 + 15 * f for f in (0, 1, 10, 20)])
    assert K == pytest.approx(15.0) and R0 == pytest.approx(500.0)
    # weighted by 1/sem²: a point with a huge error hardly moves the line; errors from the
    # covariance (two points of sem 1 at F° = 0, 10: K_se = sqrt(2)/10, R_0_se = 1)
    K, R0, K_se, R0_se = traffic.fit_K([0, 10, 20], [500, 650, 0], [1, 1, 1e9], errors=True)
    assert K == pytest.approx(15.0) and R0 == pytest.approx(500.0)
    assert K_se == pytest.approx(np.sqrt(2) / 10) and R0_se == pytest.approx(1.0)
    assert np.isnan(traffic.fit_K([0, 10], [500, 650], errors=True)[2])  # no residual
    with pytest.raises(ValueError, match="two different"):
        traffic.fit_K([10, 10], [1, 2])
    from dem_jax import config
    with pytest.raises(config.ConfigError, match="shoe.velocity"):
        config.load("traffic_quick.toml", [("shoe.velocity", -1.0)])
    np.testing.assert_allclose(traffic.moving_average([0, 0, 3, 0, 0], 3), [0, 1, 1, 1, 0])
    # blocks [1, 3] (the trailing 5 left out): std 1.414 / sqrt(2)
    assert traffic.block_sem([1, 1, 3, 3, 5], 2) == pytest.approx(1.0)
    assert np.isnan(traffic.block_sem([1, 2, 3], 2))


@pytest.mark.parametrize("name, n_runs", [("traffic.toml", 12), ("traffic_quick.toml", 3),
                                          ("traffic_sens.toml", 2), ("traffic_thickness.toml", 3)])
def test_shipped_traffic_configs_validate(name, n_runs):
    from dem_jax import config
    cfg = config.load(name)
    assert cfg["scene"] == "traffic"
    runs = config.runs(cfg)
    assert len(runs) == n_runs
    for _, c in runs:
        traffic.check(c)
    assert cfg["shoe"]["N"] == 1000.0 and cfg["shoe"]["velocity"] == 0.1


def test_shoe_cohesion_key():
    """cohesion.shoe: F° between the shoe (species 1) and the soil (species 0), never
    between the shoe's own disks; off by default; a non-boolean is refused by name."""
    from dem_jax import config
    cfg = config.load("traffic_quick.toml", [("cohesion.f0", 10.0)])
    assert cfg["cohesion"]["shoe"] is False
    np.testing.assert_allclose(traffic.species(cfg, 10.0)["f0"], [[10.0, 0.0], [0.0, 0.0]])
    cfg = config.load("traffic_quick.toml", [("cohesion.shoe", True)])
    np.testing.assert_allclose(traffic.species(cfg, 10.0)["f0"], [[10.0, 10.0], [10.0, 0.0]])
    assert traffic.species(cfg, 10.0, shoe=False)["f0"] == 10.0
    with pytest.raises(config.ConfigError, match="cohesion.shoe"):
        config.load("traffic_quick.toml", [("cohesion.shoe", 3)])


def test_tangential_stability():
    """S = 3 K_t dt (1/m1 + 1/m2) for disks: the lightest pair of the defaults (two 6 mm
    disks, 70.7 g each; dt = dt_fraction x 1.876e-4 s, the critical step pi sqrt(m/2/K_n))
    is monotone (S < 1); the former K_t = 5e3 N.s/m at 5 % was beyond the bound 2."""
    m = 2500.0 * np.pi * 0.003**2
    dt_c = np.pi * np.sqrt(0.5 * m / 1e7)
    assert traffic.tangential_stability(5e3, 0.05 * dt_c, m, m) == pytest.approx(3.96, abs=0.02)
    c = traffic.SCHEMA["contact"]
    S = traffic.tangential_stability(c["K_t"].default, c["dt_fraction"].default * dt_c, m, m)
    assert S < 1.0
    with pytest.raises(ValueError, match="K_t"):
        traffic.tangential_stability(0.0, 1e-6, m, m)


def test_texture_key_ignores_fixed_fraction():
    """The runs of a thickness campaign share one dry deposit (fixed_fraction is applied
    after it); a soil or contact key changes the deposit's key."""
    from dem_jax import config
    runs = config.runs(config.load("traffic_thickness.toml"))
    assert len({traffic.texture_key(c) for _, c in runs}) == 1
    other = config.load("traffic_thickness.toml", [("contact.mu", 0.3)])
    assert traffic.texture_key(config.runs(other)[0][1]) != traffic.texture_key(runs[0][1])
