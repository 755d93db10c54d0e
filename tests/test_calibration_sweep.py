"""calibration.sweep and calibration.transforms. Engine: JAX (vmap needs it).

The batched sweep must equal a loop of the same single runs; the single runs of the scene
(Simulation.run) agree with it over a short horizon only: a dense granular run is chaotic and
the two compiled paths differ by round-off, which the contacts amplify (measured: 2e-8
relative after the first 100 steps, 1e-3 after 400)."""

import copy
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import calibration
from calibration import transforms
from calibration.sweep import Runner, shear_sweep, stack_states
from dem_jax import config, prepare
from dem_jax.scenes import direct_shear as ds


def small_cfg(bridge_density=1.0, **shear):
    raw = {"scene": "direct_shear", "sample": {"n": 40},
           "cell": {"diameter": 8e-3}, "liquid": {"bridge_density": bridge_density},
           "shear": dict(dict(velocity=0.05, distance=0.02, window=0.0, frames=3,
                              settle=2e-4), **shear),
           "output": {"engine": "jax", "vtu": False, "plots": False, "progress": False}}
    return config.validate(raw, ds.SCHEMA, "direct_shear")


def lattice_texture(cfg):
    """A texture without dynamics: grains of table 3.3 on a hexagonal lattice in the cell,
    the lid on the top grain (enough for equivalence tests, cheap)."""
    Rc = 0.5 * cfg["cell"]["diameter"]
    d = prepare.TABLE_3_3.sample(cfg["sample"]["n"], 0)
    x, R = prepare.lattice(prepare.Cylinder(radius=Rc), d, seed=1, packing="hexagonal",
                           jitter=0.2)
    x[:, 1] -= (x[:, 1] - R).min()
    return dict(x=x, R=R, floor=0.0, lid=float((x[:, 1] + R).max()), radius=Rc, phi=0.5)


def contact_texture(cfg):
    """The lattice texture with grains grown by 10 % and the cell narrowed to 3.5 mm: 30
    grain–grain and 5 grain–wall overlaps from the first step, so that τ, η and Δh are not
    zero over a short run (the bare lattice has no contact, its τ is 0 throughout)."""
    t = lattice_texture(cfg)
    x, R = t["x"].copy(), 1.1 * t["R"]
    x[:, 1] += (R - t["R"]).max()
    return dict(t, x=x, R=R, radius=3.5e-3, lid=float((x[:, 1] + R).max()))


@pytest.fixture(scope="module")
def case():
    cfg = small_cfg(bridge_density=0.5)
    return cfg, contact_texture(cfg)


def test_transforms_round_trip_and_grad():
    u = calibration.Unconstrained.of("K_n", "mu", "bridge_density")
    vals = dict(K_n=1e3, mu=0.4, bridge_density=0.3)
    z = u.to_unconstrained(vals)
    back = u.to_params(z)
    for k, v in vals.items():
        assert float(back[k]) == pytest.approx(v, rel=1e-12)
    # d θ / d u of each bijection, by JAX, against its closed form
    g = jax.jacfwd(lambda q: jnp.stack(list(u.to_params(q).values())))(z)
    assert float(g[0, 0]) == pytest.approx(1e3, rel=1e-12)               # exp
    assert float(g[1, 1]) == pytest.approx(1 - np.exp(-0.4), rel=1e-12)  # softplus'
    assert float(g[2, 2]) == pytest.approx(0.3 * 0.7, rel=1e-12)         # sigmoid'
    assert float(jnp.abs(g - jnp.diag(jnp.diag(g))).max()) == 0.0


@pytest.mark.parametrize("t, bad", [(transforms.Transform("log"), 0.0),
                                    (transforms.Transform("logit", 0, 1), 1.0),
                                    (transforms.Transform("softplus", 0.1), 0.05)])
def test_transforms_refuse_out_of_range(t, bad):
    with pytest.raises(ValueError, match=t.kind):
        t.inverse(bad)


def test_transform_errors():
    with pytest.raises(ValueError, match="kind must be one of"):
        transforms.Transform("exp")
    with pytest.raises(ValueError, match="no default transform"):
        calibration.Unconstrained.of("gamma")


GRID = dict(water_contents=[0.0, 0.01], sigmas=[200.0, 400.0], seeds=[0, 1])


@pytest.fixture(scope="module")
def batched(case):
    """One batched call over GRID (8 runs), shared by the tests below (one compile)."""
    cfg, tex = case
    return shear_sweep(cfg, texture=tex, devices=1, **GRID)


@pytest.mark.slow
def test_sweep_equals_loop_of_single_runs(case, batched):
    """2 w × 2 σ × 2 bridge seeds (bridge density 0.5) in one batched call equal the 8 single
    runs of Runner.one, every recorded series (τ, Z_L, η, Δh)."""
    cfg, tex = case
    ws, ss, qs = GRID["water_contents"], GRID["sigmas"], GRID["seeds"]
    sw = batched
    assert list(zip(sw.w, sw.sigma, sw.seed)) == [(w, s, q) for w in ws for s in ss for q in qs]
    r = Runner(cfg, tex, max(ws))
    one = jax.jit(r.one)
    for k, (w, s, q) in enumerate(zip(sw.w, sw.sigma, sw.seed)):
        _, obs, y0 = one(r.state(w, s, q))
        T = np.asarray(obs["T"])
        np.testing.assert_allclose(-T / r.info["section"], sw.tau[k], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(obs["Z_L"]), sw.Z_L[k], rtol=0, atol=0)
        np.testing.assert_allclose(np.asarray(obs["eta"]), sw.eta[k], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.asarray(obs["y_lid"]) - float(y0), sw.dh[k], rtol=1e-9,
                                   atol=1e-12)
    # the runs are not trivial: the grains touch, the walls carry load, water adds cohesion
    assert np.all(np.abs(sw.tau).max(axis=1) > 50.0)
    assert np.all(sw.dh[:, -1] < 0)
    dry, wet = sw.w == 0.0, sw.w == 0.01
    assert np.all(sw.eta[dry] == 0.0) and np.all(sw.Z_L[dry] == 0.0)
    assert np.all((sw.eta[wet] > 0) & np.isfinite(sw.eta[wet])) and np.all(sw.Z_L[wet] > 0.5)
    # bridge density 0.5: the seed picks different bonded pairs
    z0 = sw.Z_L[wet & (sw.seed == 0)][:, 0]
    z1 = sw.Z_L[wet & (sw.seed == 1)][:, 0]
    assert not np.array_equal(z0, z1)
    assert sw.c.shape == sw.tan_phi.shape == sw.Z_L_mean.shape == sw.eta_mean.shape == (2,)
    assert np.all(np.isfinite(sw.c)) and sw.eta_mean[0] == 0.0 and sw.eta_mean[1] > 0
    np.testing.assert_allclose(sw.Z_L_mean[1], sw.Z_L[wet].mean(), rtol=1e-12)  # window 0


@pytest.mark.slow
def test_sweep_first_frame_matches_the_scene_run(case, batched):
    """The batched run follows the scene's schedule: its first frame (95 steps) equals the
    Simulation.run of direct_shear.shear to round-off amplified by the contacts."""
    cfg, tex = case
    sw = batched
    k = int(np.nonzero((sw.w == 0.01) & (sw.sigma == 200.0)
                       & (sw.seed == cfg["sample"]["seed"]))[0][0])
    c = copy.deepcopy(cfg)
    c["liquid"]["w"], c["shear"]["sigma"] = 0.01, 200.0
    sim, info = ds.build(c, tex)
    res = ds.shear(sim, info, c, progress=False)
    np.testing.assert_allclose(res.dl, sw.dl[k], rtol=1e-12)
    np.testing.assert_allclose(res.tau[0], sw.tau[k, 0], rtol=1e-6)
    np.testing.assert_allclose(res.Z_L[0], sw.Z_L[k, 0])
    # the traced η of the batch is analysis.cohesion_index of the scene's frame state
    assert res.eta[0] > 0
    np.testing.assert_allclose(res.eta[0], sw.eta[k, 0], rtol=1e-6)


@pytest.mark.slow
def test_sweep_float32(case, batched):
    """float32 grains give a float32 batched run (the user's default precision); its first
    frame agrees with the float64 run. Run in mode='map' (lax.map over the batch), which the
    float64 batch (vmap) checks too."""
    cfg, tex = case
    t32 = dict(tex, x=tex["x"].astype(np.float32), R=tex["R"].astype(np.float32))
    a = shear_sweep(cfg, [0.01], [400.0], texture=t32, devices=1, seeds=[0, 1], mode="map")
    b = batched
    assert a.tau.dtype == a.eta.dtype == np.float32 and b.tau.dtype == np.float64
    for j, q in enumerate(a.seed):
        k = int(np.nonzero((b.w == 0.01) & (b.sigma == 400.0) & (b.seed == q))[0][0])
        np.testing.assert_allclose(a.tau[j, 0], b.tau[k, 0], rtol=1e-3)
        np.testing.assert_allclose(a.eta[j, 0], b.eta[k, 0], rtol=1e-3)
        np.testing.assert_array_equal(a.Z_L[j, 0], b.Z_L[k, 0])


def test_sweep_bad_input(case):
    cfg, tex = case
    with pytest.raises(ValueError, match="water_contents must be in"):
        shear_sweep(cfg, [0.5], [300.0], texture=tex)
    with pytest.raises(ValueError, match="sigmas must be > 0"):
        shear_sweep(cfg, [0.0], [-1.0], texture=tex)
    with pytest.raises(ValueError, match="devices must be in"):
        shear_sweep(cfg, [0.0], [300.0], texture=tex, devices=99)
    with pytest.raises(ValueError, match="mode must be one of"):
        shear_sweep(cfg, [0.0], [300.0], texture=tex, mode="pmap")
    with pytest.raises(ValueError, match="seeds must be whole numbers"):
        shear_sweep(cfg, [0.0], [300.0], texture=tex, seeds=[-1])


def test_cohesion_index_traced_matches_analysis():
    """sweep.cohesion_index (traced, per list column) against its definition (eq. 3.9)."""
    from calibration.sweep import cohesion_index
    F = jnp.array([2.0, -0.5, 4.0, -1.5, 0.0, -9.0])
    listed = jnp.array([True, True, True, True, True, False])  # the last column is padding
    assert float(cohesion_index(F, listed)) == pytest.approx(((0.5 + 1.5) / 2) / 3.0)
    assert float(cohesion_index(jnp.abs(F), listed)) == 0.0
    assert float(cohesion_index(-jnp.abs(F), listed)) == np.inf


def test_stack_states_shapes(case):
    cfg, tex = case
    r = Runner(cfg, tex, 0.01)
    b = stack_states([r.state(0.0, 300.0), r.state(0.01, 300.0)])
    assert b.particles.x.shape == (2,) + r.base.particles.x.shape
    with pytest.raises(ValueError, match="runner was built for w <= 0.01"):
        shear_sweep(cfg, [0.02], [300.0], runner=r)



@pytest.mark.slow
def test_sweep_shards_over_two_devices(tmp_path):
    """The batch split over 2 (forced host) devices gives the 1-device result, in mode 'vmap'
    (sharded vmap) and 'map' (shard_map of lax.map)."""
    code = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np
        from test_calibration_sweep import small_cfg, contact_texture
        from calibration import shear_sweep
        assert len(jax.devices()) == 2, jax.devices()
        cfg = small_cfg(frames=2)
        tex = contact_texture(cfg)
        a = shear_sweep(cfg, [0.0, 0.01], [300.0], texture=tex, devices=2)
        b = shear_sweep(cfg, [0.0, 0.01], [300.0], texture=tex, devices=1)
        assert a.n_devices == 2
        np.testing.assert_allclose(a.tau, b.tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(a.eta, b.eta, rtol=1e-9, atol=1e-12)
        assert np.abs(a.tau).max() > 50.0
        m = shear_sweep(cfg, [0.0, 0.01], [300.0], texture=tex, devices=2, mode="map")
        np.testing.assert_allclose(m.tau, b.tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(m.eta, b.eta, rtol=1e-9, atol=1e-12)
        print("OK")
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr[-3000:]
