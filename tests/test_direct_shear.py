"""The direct shear scene (scene B set-up) from its scene files. Engine: JAX (the native
engine does not cover shear-box walls yet; the scene's 'auto' picks the JAX engine)."""

import json
import os

import h5py
import numpy as np
import pytest

from dem_jax import analysis as an
from dem_jax import config
from dem_jax.config import ConfigError
from dem_jax.scenes import direct_shear as ds
from test_analysis import chain_state


@pytest.mark.parametrize("name", ["low_stress_shear.toml", "low_stress_shear_quick.toml",
                                  "low_stress_shear_half_bridges.toml",
                                  "low_stress_shear_quasistatic.toml",
                                  "low_stress_shear_medium.toml"])
def test_shipped_configs_validate(name):
    assert name in config.shipped()
    cfg = config.load(name)
    assert cfg["scene"] == "direct_shear"
    runs = config.runs(cfg)
    if name == "low_stress_shear.toml":  # the thesis campaign: 3 sigma x 5 w, table 3.4
        assert len(runs) == 15 and cfg["sample"]["n"] == 7307
        # K_t: table 3.4's 1 N.s/m is beyond the stick branch's explicit bound at dt = 1e-6 s
        assert cfg["contact"] == dict(K_n=1e3, alpha_n=0.8, mu=0.4, mu_wall=0.0, K_t=0.25,
                                      dt=1e-6, dt_fraction=0.05, mass_factor=1.0)
        assert sorted({r["liquid"]["w"] for _, r in runs})[1] == pytest.approx(0.001)
    if name == "low_stress_shear_half_bridges.toml":  # fig. 3.40: w = 1 %, 300 Pa, RES+
        assert [(r["liquid"]["w"], r["shear"]["sigma"], r["liquid"]["model"],
                 r["liquid"]["bridge_density"]) for _, r in runs] == \
            [(0.01, 300.0, "RES+", 0.5), (0.01, 300.0, "RES+", 1.0)]
        assert cfg["sample"]["n"] == 7307 and cfg["contact"]["K_n"] == 1e3
    if name == "low_stress_shear_medium.toml":  # w is the outer loop: each locus in turn
        assert len(runs) == 15 and cfg["contact"]["dt"] == 1e-6
        assert cfg["contact"]["K_t"] == 0.25
        assert [r["shear"]["sigma"] for _, r in runs[:3]] == [300.0, 500.0, 700.0]
        assert {r["liquid"]["w"] for _, r in runs[:3]} == {0.0}
    assert cfg["shear"]["half_velocity_check"] == (name == "low_stress_shear_quasistatic.toml")


def test_config_errors_name_the_key(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('scene = "direct_shear"\n[shear]\nsigma = -300.0\n')
    with pytest.raises(ConfigError, match=r"shear\.sigma: expected a number > 0 \[Pa\]"):
        config.load(p)
    with pytest.raises(ConfigError, match=r"liquid\.model: expected one of 'RAY'"):
        config.load("low_stress_shear_quick.toml", ["liquid.model=RAYS"])
    p.write_text('scene = "direct_shea"\n')
    with pytest.raises(ConfigError, match="unknown scene 'direct_shea'"):
        config.load(p)


@pytest.mark.slow
def test_wet_box_is_stronger_than_dry_and_campaign_resumes(tmp_path, monkeypatch):
    """A small shear box run from a scene file as a user runs it: dry and w = 1 % at
    σ = 300 Pa on the same texture; the wet steady τ exceeds the dry one; outputs are
    written; running the campaign again skips the finished runs (resume)."""
    p = tmp_path / "small.toml"
    p.write_text("""scene = "direct_shear"
[sample]
n = 120
[cell]
diameter = 10e-3
[shear]
sigma = 300.0
velocity = 0.05
distance = 1.2
window = 0.3
frames = 24
settle = 0.002
[output]
progress = false
[campaign]
"liquid.w" = [0.0, 0.01]
""")
    out = tmp_path / "out"
    res = config.run(p, out=str(out), progress=False)
    dry, wet = res
    # engine "auto" picks the native kernel (shear-box walls, force-driven lid, RAY liquid)
    assert dry["w"] == 0.0 and wet["w"] == 0.01 and dry["engine"] == wet["engine"] == "native"
    assert wet["Z_L"] > 2.0 and dry["Z_L"] == 0.0
    # two standard errors of the difference of two independent means
    assert wet["tau_steady"] > dry["tau_steady"] + 2 * np.hypot(wet["tau_sem"], dry["tau_sem"])
    assert abs(dry["sigma_measured"] - 300.0) < 60.0  # the lid carries the load
    run = out / "w=0.01"
    with h5py.File(run / "shear.h5") as f:
        assert f["tau"].attrs["unit"] == "Pa" and f["tau"].shape == (24,)
        assert json.loads(f.attrs["config"])["liquid"]["w"] == 0.01
    assert (run / "shear.png").exists() and (run / "final.vtu").exists()
    assert any(n.startswith("texture_") for n in os.listdir(out))  # one texture, shared
    mtime = os.path.getmtime(run / "result.json")
    again = config.run(p, out=str(out), progress=False)
    assert os.path.getmtime(run / "result.json") == mtime
    assert [r["tau_steady"] for r in again] == [r["tau_steady"] for r in res]
    # the wet run's list covered 2 x its largest initial bridge (liquid.list_volume) and no
    # bridge of its frames grew beyond that volume
    assert 0.0 < wet["bridge_volume_over_range"] < 1.0
    _tight_list_is_exact(p, out, monkeypatch)


def _tight_list_is_exact(p, out, monkeypatch):
    """liquid.list_volume = 2 (the tight list) against 0 (8 x the mean liquid per grain) on
    the campaign's texture, 1 thread, native engine: the tight list holds fewer pairs but
    every pair within the rupture distance of 2 V_big, the same initial bridges, and 1500
    steps of shear with bridges breaking and forming and the list rebuilt give the same
    state bit for bit (a missed pair would change it)."""
    (tex_file,) = [f for f in os.listdir(out) if f.startswith("texture_")]
    tex = config.load_texture(os.path.join(out, tex_file))
    cfg = config.load(p)
    (_, c), = [r for r in config.runs(cfg) if r[1]["liquid"]["w"] > 0]
    sims = {}
    for lv in (0.0, 2.0):
        sim, _ = ds.build(dict(c, liquid=dict(c["liquid"], list_volume=lv)), tex,
                          tight_list=True)
        sims[lv] = sim
    wide, tight = sims[0.0], sims[2.0]
    assert tight.engine_used() == "native"
    assert not hasattr(wide, "list_bridge_volume")
    assert ds.bridges(tight.state) == ds.bridges(wide.state)
    n_tight, n_wide = (int(np.sum(np.asarray(s.state.nbrs.idx)[0] < s.state.particles.n))
                       for s in (tight, wide))
    assert n_tight < 0.8 * n_wide
    # every pair of the wide list within D_r(2 V_big) + skin of contact is in the tight list
    x, R = np.asarray(wide.state.particles.x, float), np.asarray(wide.state.particles.radius)
    theta = c["liquid"]["theta"]
    D_r = (1 + 0.5 * theta) * tight.list_bridge_volume ** (1 / 3)
    keys = lambda s: {(int(i), int(j)) for i, j in np.asarray(s.state.nbrs.idx).T  # noqa: E731
                      if i < s.state.particles.n}
    near = {(i, j) for i, j in keys(wide)
            if np.linalg.norm(x[i] - x[j]) - R[i] - R[j] < D_r + tight.model.skin}
    assert near <= keys(tight)
    for f in ("x", "a", "dw"):  # the accelerations of the default list's force sums
        np.testing.assert_array_equal(np.asarray(getattr(wide.state.particles, f)),
                                      np.asarray(getattr(tight.state.particles, f)))
    monkeypatch.setenv("DEM_JAX_THREADS", "1")
    b0 = ds.bridges(tight.state)
    for sim in (wide, tight):
        sim.run(1500, every=500, fields=("t",), progress=False)
    assert int(tight.state.n_rebuilds) > 0 and set(ds.bridges(tight.state)) != set(b0)
    a, b = wide.state, tight.state
    for f in ("x", "v", "w"):
        np.testing.assert_array_equal(np.asarray(getattr(a.particles, f)),
                                      np.asarray(getattr(b.particles, f)))
    assert ds.bridges(a) == ds.bridges(b)
    np.testing.assert_array_equal(np.asarray(a.liquid["reserve"]), np.asarray(b.liquid["reserve"]))


def test_schedule_and_load():
    cfg = config.load("low_stress_shear_quick.toml")
    info = dict(d_mean=1.65e-3, section=np.pi * 8e-3**2, m_lid=1e-3, lid=3)
    n_settle, every, frames = ds.schedule(cfg, info, 4e-6)
    assert n_settle == round(0.005 / 4e-6) and frames == 30
    assert every * frames * 4e-6 * 0.02 == pytest.approx(1.5 * 1.65e-3, rel=0.05)


# --- analyses of the shear outputs on exact inputs -----------------------------------


def test_gap_bridge_fraction_is_exact():
    """The chain of test_analysis: bridges (bonded, V > 0) on pairs 0, 1 (contacts) and
    2 (gap); pair 4 is bonded but dry, pair 3 has no bond: 1 of 3 bridges at a gap."""
    _, st = chain_state()
    assert an.gap_bridge_fraction(st) == pytest.approx(1 / 3)
    import dataclasses
    assert np.isnan(an.gap_bridge_fraction(dataclasses.replace(st, pair={})))


def _draw_eq6(n, alpha, beta, a, P0, f0, seed=0):
    """Forces f = F/⟨F+⟩ from the piecewise density of App B eq. 6: P = a (f + f0) + P0 on
    (−f0, 0), ∝ f^−α on (f_c, 1), ∝ e^{−βf} on (1, 12) (weights of the two compressive
    parts making P continuous at f = 1), drawn by inverse transform."""
    rng = np.random.default_rng(seed)
    f_c = 1e-3
    w_t = a * f0**2 / 2 + P0 * f0           # mass of the tensile part
    # compressive: A f^−α on (f_c, 1), A e^{β} e^{−βf} on (1, 12) (continuous at 1)
    m_w = (1 - f_c ** (1 - alpha)) / (1 - alpha)
    m_s = (1 - np.exp(-11 * beta)) / beta
    A = (1 - w_t) / (m_w + m_s)
    n_t, n_w = int(n * w_t), int(n * A * m_w)
    u = rng.random(n_t)  # tensile: CDF of P0 + a x on (0, f0), x = f + f0
    x = (-P0 + np.sqrt(P0**2 + 2 * a * u * w_t)) / a
    u = rng.random(n_w)
    weak = (f_c ** (1 - alpha) + u * (1 - f_c ** (1 - alpha))) ** (1 / (1 - alpha))
    u = rng.random(n - n_t - n_w)
    strong = 1 - np.log(1 - u * (1 - np.exp(-11 * beta))) / beta
    return np.concatenate([x - f0, weak, strong])


def test_fit_force_pdf_recovers_eq_6():
    """Forces drawn from the thesis shape (α = 0.4, β = 0.5, γ = 0.15): the fit
    returns the three parameters within sampling error; shapes outside one part fail."""
    alpha, beta, a, P0, f0 = 0.4, 0.5, 0.15, 0.2, 0.6
    f = _draw_eq6(400_000, alpha, beta, a, P0, f0)
    fit = an.fit_force_pdf(f * 2.5, bins=12, mean=2.5)  # forces in N, unit 2.5 N
    assert fit.count == f.size and fit.f0 == pytest.approx(f0, rel=1e-3)
    assert fit.alpha == pytest.approx(alpha, abs=0.03)
    assert fit.beta == pytest.approx(beta, rel=0.05)
    assert fit.gamma == pytest.approx(a, rel=0.1)
    assert fit.P0 == pytest.approx(P0, rel=0.05)
    assert fit.f_max == pytest.approx(f.max())
    scale = np.mean(f[f > 0])  # default unit: the mean compressive force
    fit = an.fit_force_pdf(f * 2.5)
    assert fit.f0 == pytest.approx(-f.min() / scale) and fit.f_max == pytest.approx(f.max() / scale)
    flat = an.fit_force_pdf(np.random.default_rng(1).uniform(0, 2, 100_000))
    assert abs(flat.alpha) < 0.05 and abs(flat.beta) < 0.05 and np.isnan(flat.gamma)


def test_steady_mean_windows():
    y = np.array([1.0, 1.0, 3.0, 3.0, 2.0, 2.0, 6.0, 6.0])
    m = an.steady_mean(y, blocks=4)
    assert m.mean == 3.0 and m.blocks == 4
    assert m.scatter == pytest.approx(np.std([1, 3, 2, 6], ddof=1))
    assert m.se == pytest.approx(m.scatter / 2)
    assert np.isnan(an.steady_mean([5.0]).scatter)
    with pytest.raises(ValueError, match="at least one"):
        an.steady_mean([])


def test_inertial_number():
    # I = (v/h) <D> sqrt(kappa rho / sigma)
    assert ds.inertial_number(0.01, 0.02, 1.65e-3, 2500.0, 300.0) == pytest.approx(
        0.5 * 1.65e-3 * np.sqrt(2500 / 300))
    assert ds.inertial_number(5e-3, 0.03, 3e-3, 2500.0, 120e3, 150.0) == pytest.approx(
        5e-3 / 0.03 * 3e-3 * np.sqrt(150 * 2500 / 120e3))


def test_half_velocity_check_compares_with_the_scatter(monkeypatch):
    """shear.half_velocity_check runs the same texture again at v/2 and states whether the
    steady τ moved by less than the larger window-to-window scatter (no simulation: build
    and shear are recorded stand-ins)."""
    cfg = config.load("low_stress_shear_quick.toml", ["shear.half_velocity_check=true"])
    built = []

    def fake_shear(sim, info, c, progress=True):
        v = c["shear"]["velocity"]
        tau = {0.02: 100.0, 0.01: 104.0}[v]
        return ds.ShearResult(*([np.zeros(2)] * 12), summary=dict(
            tau_steady=tau, tau_scatter=5.0 if v == 0.02 else 3.0, inertial_number=v,
            steps=10 if v == 0.02 else 20))

    monkeypatch.setattr(ds, "shear", fake_shear)
    _, res = ds.run_shear(cfg, {}, build_fn=lambda c, t: (built.append(c), None),
                          progress=False)
    assert [c["shear"]["velocity"] for c in built] == [0.02, 0.01]
    s = res.summary
    assert (s["tau_steady_half_v"], s["tau_change"], s["tau_scatter_max"]) == (104.0, 4.0, 5.0)
    assert s["quasi_static"] is True and s["steps_half_v"] == 20
    monkeypatch.setattr(ds, "shear", lambda *a, **k: dataclasses_replace_tau(fake_shear(*a)))
    _, res = ds.run_shear(cfg, {}, build_fn=lambda c, t: (None, None), progress=False)
    assert res.summary["tau_change"] == 14.0 and res.summary["quasi_static"] is False


def dataclasses_replace_tau(r):
    if r.summary["inertial_number"] == 0.01:
        r.summary["tau_steady"] = 114.0
    return r


def test_propagated_se_of_the_locus():
    """Errors of c and tan φ from the τ errors: two points, exact (c = (σ2 τ1 − σ1 τ2)/Δσ)."""
    c_se, t_se = ds.propagated_se([100.0, 300.0], [3.0, 4.0])
    assert t_se == pytest.approx(np.hypot(3.0, 4.0) / 200.0)
    assert c_se == pytest.approx(np.hypot(300 * 3.0, 100 * 4.0) / 200.0)


def test_yield_locus_counts_the_weight_above_the_shear_plane(tmp_path):
    """The campaign's locus is fitted against σ on the shear plane, σ_lid + σ_weight (eq.
    3.12): exact points τ = c + tan φ (σ_lid + W) give back c and tan φ, while the fit
    against the lid's σ alone moves the intercept by tan φ W."""
    cfg = config.load("low_stress_shear_medium.toml")
    W, c, t = 99.5, 12.0, 0.55
    results = [dict(w=w, sigma=s, sigma_weight=W, tau_steady=c * (w > 0) + t * (s + W),
                    tau_se_blocks=5.0, Z_L=5.0 * (w > 0), eta=0.0, inertial_number=1e-3,
                    d_mean=1.7e-3, texture_phi=0.6)
               for w in (0.0, 0.01) for s in (300.0, 500.0, 700.0)]
    loci = ds.summarize(cfg, results, str(tmp_path))["loci"]
    dry, wet = loci
    assert dry["c"] == pytest.approx(0.0, abs=1e-9) and dry["tan_phi"] == pytest.approx(t)
    assert wet["c"] == pytest.approx(c) and wet["tan_phi"] == pytest.approx(t)
    assert wet["c_lid"] == pytest.approx(c + t * W)
    assert wet["sigma"] == pytest.approx([s + W for s in (300.0, 500.0, 700.0)])
    assert wet["c_th"] > 0 and dry["c_th"] == 0
    assert (tmp_path / "yield_loci.csv").read_text().splitlines()[0].endswith("c_lid_Pa,tan_phi_lid")
    assert (tmp_path / "yield_loci.png").exists() and (tmp_path / "shear_curves.png").exists()
    # one applied σ (e.g. two bridge densities at 300 Pa): weights differ a little, no locus
    one = [dict(results[3], sigma_weight=W + k) for k in (0.0, 1.5)]
    (row,) = ds.summarize(cfg, one, str(tmp_path))["loci"]
    assert "c" not in row and row["n"] == 2


@pytest.mark.slow
def test_dry_yield_locus_goes_through_the_origin(tmp_path):
    """Engine: native ('auto'; float64 in this x64 test process). The quick box (400 grains)
    sheared dry over 3 ⟨D⟩ at σ = 300, 500, 700 Pa: the Mohr–Coulomb line of the steady τ
    against the shear plane's σ passes through the origin within the standard error of c
    propagated from the τ windows (`dem-jax run`, float32: −3.6 ± 44 Pa and 28.5 ± 44 Pa
    for seeds 0, 1 at the quick file's former δt = 4.02e-6 s and K_t = 1 N·s/m;
    a spurious dry cohesion, e.g. an attractive force left in a dry law, fails it), with a
    friction coefficient of a granular packing. Run at the quick file's former setting
    (5 % of the critical step, 4.02e-6 s: a quarter of the file's steps; K_t = 1 N·s/m, S =
    21.5, it warns) to keep the test's time: on common textures its dry τ at 300 Pa is within
    2.3 ± 4.9 Pa of the file's δt = 1e-6 s, K_t = 0.25 (README, Engine, the tangential bound). A stable K_t = 0.09
    at that δt makes friction viscous below a slip velocity μF_n/K_t that grows with σ,
    which lowers τ most at the highest σ: c = 62 ± 32 Pa, tan φ = 0.43 (seed 0; it fails)."""
    over = ['campaign.liquid.w=[0.0]', 'campaign.shear.sigma=[300.0, 500.0, 700.0]',
            "shear.distance=3.0", "shear.window=1.0", "output.vtu=false", "output.plots=false",
            "contact.dt=0.0", "contact.K_t=1.0"]
    res = config.run("low_stress_shear_quick.toml", out=str(tmp_path), overrides=over,
                     progress=False)
    assert [r["engine"] for r in res] == ["native"] * 3
    (dry,) = json.loads((tmp_path / "yield_loci.json").read_text())["loci"]
    assert abs(dry["c"]) < dry["c_se_tau"], dry
    assert 0.35 < dry["tan_phi"] < 0.75
