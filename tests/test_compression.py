"""The unconfined compression scene (scene D, thesis §4.1) from its scene files, reduced
from the shipped quick config. Engine: JAX (``output.engine = "jax"``)."""

import json
import os

import h5py
import numpy as np
import pytest

from dem_jax import config
from dem_jax.config import ConfigError
from dem_jax.scenes import compression as cp


@pytest.mark.parametrize("name", ["compression.toml", "compression_density.toml",
                                  "compression_quick.toml"])
def test_shipped_configs_validate(name):
    assert name in config.shipped()
    cfg = config.load(name)
    assert cfg["scene"] == "compression"
    runs = config.runs(cfg)
    if name != "compression_quick.toml":  # the thesis campaigns, table 4.2, 8000 grains
        assert cfg["sample"]["n"] == 8000 and cfg["cell"]["diameter"] == 25e-3
        assert cfg["contact"] == dict(K_n=1e3, alpha_n=0.5, mu=0.2, mu_wall=0.3, K_t=1e3,
                                      dt=1e-6, dt_fraction=0.05, mass_factor=1.0)
        assert cfg["compression"]["velocity"] == 1e-3 and cfg["compression"]["duration"] == 2.0
        ws = sorted({r["liquid"]["w"] for _, r in runs})
        assert ws == [0.0, 0.02, 0.04, 0.06]
    if name == "compression.toml":  # fig. 4.9: the five liquid models
        assert len(runs) == 20
        assert {r["liquid"]["model"] for _, r in runs} == {"RAY", "RES+", "RES0", "GRAV1",
                                                           "GRAVn"}
    if name == "compression_density.toml":  # fig. 4.10: RES+, bridge density 1 and 1/2
        assert {r["liquid"]["bridge_density"] for _, r in runs} == {1.0, 0.5}
        assert {r["liquid"]["model"] for _, r in runs} == {"RES+"}


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match=r"compression\.velocity: expected a number > 0 "
                                          r"\[m/s\], got -0\.001"):
        config.load("compression_quick.toml", ["compression.velocity=-0.001"])
    with pytest.raises(ConfigError, match=r"liquid\.model: expected one of 'RAY', 'RES\+', "
                                          r"'RES0', 'GRAV1', 'GRAVn'"):
        config.load("compression_quick.toml", ["liquid.model=GRAV2"])
    with pytest.raises(ConfigError, match=r"liquid\.bridge_density: expected a number > 0 "
                                          r"and <= 1"):
        config.load("compression_quick.toml", ["liquid.bridge_density=0"])
    with pytest.raises(ConfigError, match=r"unknown key 'compression\.velocty' \(did you mean "
                                          r"'velocity'\?\)"):
        config.load("compression_quick.toml", ["compression.velocty=0.01"])
    with pytest.raises(ConfigError, match=r"campaign\.liquid\.w: expected a number >= 0 and "
                                          r"<= 0\.2"):
        config.load("compression_quick.toml", ["campaign.liquid.w=[0.02, 0.5]"])


# --- the removal of the mould ----------------------------------------------------------


def _texture(n_side=3, d=1e-3):
    """A hand-built pre-loaded texture: a small column of grains on the floor, touching."""
    g = (np.arange(n_side) - (n_side - 1) / 2) * d
    X, Y, Z = np.meshgrid(g, (np.arange(2) + 0.5) * d, g, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    R = np.full(len(x), 0.5 * d)
    return dict(x=x, v=np.zeros_like(x), R=R, floor=0.0, lid=2.0 * d, radius=2.0 * d,
                phi=0.5, time_s=0.0)


@pytest.mark.slow
def test_build_removes_the_mould_and_holds_the_top_wall_until_settle():
    """The compression run has the floor and the top wall only (the cylinder is gone), the
    grains where the texture left them; the top wall stays at the pre-load height for
    ``compression.settle`` and then moves down at ``compression.velocity`` exactly."""
    cfg = config.load("compression_quick.toml", ["output.engine=jax", "liquid.w=0.0",
                                                 "output.precision=float64"])
    cfg["compression"].update(settle=3e-5, velocity=0.02)
    tex = _texture()
    sim, info = cp.build(cfg, tex)
    assert sim.state.walls.kinds == ("plane", "plane")
    assert sim.engine_used() == "jax" and sim.state.particles.x.dtype == np.float64
    np.testing.assert_array_equal(np.asarray(sim.state.particles.x), tex["x"])
    assert info["h0"] == pytest.approx(2e-3) and info["section"] == pytest.approx(np.pi * 4e-6)
    dt = float(sim.params.dt)
    n = int(np.ceil(6e-5 / dt))
    r = sim.run(n, every=1, fields=("t", "wall_point"), progress=False)
    t, ys = np.asarray(r["t"]), np.asarray(r["wall_point"])[:, cp.TOP, 1]
    expect = 2e-3 - 0.02 * np.clip(t - 3e-5, 0.0, None)  # fixed until settle, then v (t - t0)
    np.testing.assert_allclose(ys, expect, rtol=0, atol=1e-12)
    assert ys[0] == 2e-3 and ys[-1] < 2e-3
    np.testing.assert_array_equal(np.asarray(r["wall_point"])[:, cp.FLOOR, 1], 0.0)


# --- analyses on hand-built states -----------------------------------------------------


def test_force_directions_on_a_hand_built_state():
    """Pairs along X tensile, along Y compressive, one at 45°, one with F_n = 0 (ignored),
    one padding column (ignored); the slab keeps pairs whose midpoint is in the slice."""
    x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 5], [1, 0, 5],
                  [2, 2, 0]], float) * 1e-3
    idx = np.array([[0, 2, 0, 0, 4, 3, 7], [1, 3, 2, 3, 5, 6, 7]])
    F_n = np.array([-1.0, -2.0, 3.0, 1.0, -1.0, 0.0, 9.0])
    st = dict(x=x, radius=np.full(7, 0.5e-3), pair_idx=idx, pair_F_n=F_n)
    p = cp.force_directions(st, bins=4)
    assert p.n_tensile == 3 and p.n_compressive == 2
    np.testing.assert_array_equal(p.tensile, [3, 0, 0, 0])       # along X: α = 0
    np.testing.assert_array_equal(p.compressive, [0, 1, 1, 0])   # 45° (bin 1), 90° (bin 2)
    assert p.vertical_fraction("compressive") == 1.0 and p.vertical_fraction("tensile") == 0.0
    s = cp.force_directions(st, bins=4, slab=(0.0, 2e-3))        # z = 5 mm pair left out
    assert s.n_tensile == 2 and s.n_compressive == 2
    # a branch vector of either sign gives the same direction; plane X-Z sees the Y pair
    # end-on (α = 0 too)
    st2 = dict(st, pair_idx=idx[::-1].copy())
    assert np.array_equal(cp.force_directions(st2, bins=4).compressive, p.compressive)
    with pytest.raises(ValueError, match="plane"):
        cp.force_directions(st, plane=(1, 1))


def test_barrel_profile_and_immobile_cone():
    """A cylinder of grains has bulge 1; the same grains pushed out at mid-height by 20 %
    have bulge about 1.2; grains that moved less than the threshold are immobile."""
    rng = np.random.default_rng(0)
    n = 4000
    y = rng.uniform(0, 10e-3, n)
    th = rng.uniform(0, 2 * np.pi, n)
    r = 5e-3 * np.sqrt(rng.uniform(0, 1, n))
    R = np.full(n, 0.5e-3)
    x0 = np.stack([r * np.cos(th), y, r * np.sin(th)], 1)
    b0 = cp.barrel_profile(x0, R, 0.0, 10e-3, layers=10, quantile=1.0)
    assert b0.bulge == pytest.approx(1.0, abs=0.01)
    assert np.all(b0.radius <= 5.5e-3) and np.all(b0.radius > 5.3e-3)
    s = 1 + 0.2 * np.sin(np.pi * y / 10e-3)
    x1 = x0 * np.stack([s, np.ones(n), s], 1)
    b1 = cp.barrel_profile(x1, R, 0.0, 10e-3, layers=10, quantile=1.0)
    assert 1.12 < b1.bulge < 1.25
    # a uniform vertical compression by 10 %: grains below y = 2 mm move less than 0.2 mm
    x2 = x0 * np.array([1.0, 0.9, 1.0])
    still, h, rc = cp.immobile_cone(x0, x2, R, 0.0, 0.2e-3)
    np.testing.assert_array_equal(still, x0[:, 1] < 2e-3)
    assert 0.9 * 1.8e-3 + 0.5e-3 < h < 1.8e-3 + 0.5e-3 and 5.0e-3 < rc <= 5.5e-3


# --- a reduced run of the scene ----------------------------------------------------------


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Dry and wet (w = 2 %, RAY) compressions of one 150-grain texture, run from the
    shipped quick config with reduced size, as a user runs a campaign (the texture in the
    tests' float64, the compressions in the scene's default float32)."""
    out = tmp_path_factory.mktemp("compression")
    over = ["sample.n=150", "cell.diameter=6.5e-3", "sample.hold_time=0.01",
            "compression.duration=0.02",
            "compression.frames=10", "output.engine=\"jax\"", "output.progress=false",
            "output.vtu=false", "campaign.liquid.w=[0.0, 0.02]",
            "campaign.liquid.model=[\"RAY\"]"]
    res = config.run("compression_quick.toml", out=str(out), overrides=over, progress=False)
    return out, {r["w"]: r for r in res}, over


@pytest.mark.slow
def test_wet_sample_is_stronger_than_dry(runs):
    """The dry sample collapses (σ_rupt ≈ 0); the wet one stands and bulges; its
    tensile forces are lateral and its contact forces axial (fig. 4.5)."""
    out, r, _ = runs
    dry, wet = r[0.0], r[0.02]
    assert dry["engine"] == wet["engine"] == "jax"
    assert dry["precision"] == wet["precision"] == "float32"
    assert wet["S_t"] > 2.0 and dry["S_t"] == wet["S_t"]  # table 4.2's K_t: recorded, chatters
    assert wet["sigma_rupt"] > 100.0 and dry["sigma_rupt"] < 0.1 * wet["sigma_rupt"]
    assert wet["Z_L_initial"] > 3.0 and wet["n_tensile"] > 0
    # bridges lateral, contacts more axial than bridges (the fabric of so small a sample is
    # weak: no bound on the contacts alone)
    th, cv = wet["tensile_horizontal_fraction"], wet["compressive_vertical_fraction"]
    assert th > 0.5 and cv > 1.0 - th, (th, cv)
    assert wet["bulge"] > 1.0   # a barrel
    with h5py.File(os.path.join(out, "w=0.02_model=RAY", "compression.h5")) as f:
        sig, t = f["sigma"][:], f["t"][:]
        assert f["sigma"].attrs["unit"] == "Pa" and len(t) == 10
        assert sig.max() == pytest.approx(wet["sigma_rupt"])
        np.testing.assert_allclose(f["delta"][:], 0.02 * t, rtol=1e-4)  # 20 mm/s from t = 0
        assert t[-1] >= 0.02 > t[-2]  # 20 mm/s from t = 0
    assert os.path.exists(os.path.join(out, "w=0.02_model=RAY", "compression.png"))
    with open(os.path.join(out, "strength.json")) as f:
        assert len(json.load(f)["runs"]) == 2


@pytest.mark.slow
def test_dry_run_is_shared_and_campaign_resumes(runs):
    """A second dry run differing in liquid keys only reuses the first (no new run), and a
    finished campaign resumes without running again."""
    out, r, over = runs
    res = config.run("compression_quick.toml", out=str(out),
                     overrides=over[:-2] + ["campaign.liquid.w=[0.0]",
                                            "campaign.liquid.model=[\"RES+\"]"],
                     progress=False)
    assert res[0]["run"] == "w=0_model=RES+"
    assert res[0]["sigma_rupt"] == r[0.0]["sigma_rupt"]
    assert res[0]["wall_s"] == r[0.0]["wall_s"]  # the same run's record, not a new run
    again = config.run("compression_quick.toml", out=str(out), overrides=over, progress=False)
    assert [x["wall_s"] for x in again] == [r[0.0]["wall_s"], r[0.02]["wall_s"]]  # resumed
