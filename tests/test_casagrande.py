"""The Casagrande direct shear scene (scene A, thesis §3.2) from its scene files. Engine: JAX
(``output.engine = "jax"`` pinned: the native engine does not cover shear-box walls yet)."""

import json

import h5py
import numpy as np
import pytest

from dem_jax import config
from dem_jax.config import ConfigError
from dem_jax.scenes import casagrande as cg


def test_shipped_configs_validate():
    full = config.load("casagrande.toml")
    assert full["scene"] == "casagrande" and full["sample"]["n"] == 3600
    # table 3.1
    assert {k: full["contact"][k] for k in ("K_n", "alpha_n", "mu", "mu_wall", "K_t",
                                            "mass_factor")} == \
        dict(K_n=1e6, alpha_n=0.2, mu=0.3, mu_wall=0.15, K_t=0.6e6, mass_factor=150.0)
    assert full["shear"]["driven"] == "lower" and full["sample"]["phi"] == 0.605
    assert [r["shear"]["sigma"] for _, r in config.runs(full)] == [50e3, 86e3, 120e3, 155e3]
    assert cg.consolidation(config.runs(full)[0][1]) == 50e3  # compressed under its test's σ
    laws = config.load("casagrande_laws.toml")
    assert [r["law"]["case"] for _, r in config.runs(laws)] == list(cg.CASES)
    assert laws["shear"]["sigma"] == 120e3 and laws["liquid"]["w"] == 0.0235
    assert laws["law"]["soft_factor"] == 0.01
    quick = config.load("casagrande_quick.toml")
    assert quick["sample"]["n"] < 1000 and len(config.runs(quick)) == 3
    # 1.25 % of the critical step: 5 % was 9 % low in tau (README, Engine); table 3.1's K_t
    assert quick["contact"]["dt_fraction"] == 0.0125 and quick["contact"]["K_t"] == 0.6e6


def test_shipped_time_steps_are_converged():
    """Every run of the shipped files steps at <= 1.25 % of its critical step (5 % was 9 % low
    in tau at 86 kPa and ~30 % at 155 kPa; 1.25 % converged; README, Engine): contact.dt = 0
    hands Simulation.create dt_fraction x Delta t_c, here pi sqrt(kappa_m m_min / (2 K_n))
    (eq. 2.54) for the linear cases, m_min of the smallest bead (d - 3 std): 1.99e-6 s, the
    step the full-size set ran at; CTC2_soft (K_n / 100) keeps CTC2's step (dt_fraction x
    sqrt(1/100)); CTC1 (Hertz) takes the fraction of its impact duration."""
    from dem_jax import timestep
    for name in ("casagrande.toml", "casagrande_laws.toml", "casagrande_quick.toml"):
        for _, run in config.runs(config.load(name)):
            c = cg.case_config(run)
            k, s = c["contact"], c["sample"]
            assert k["dt"] == 0.0, name
            d_min = s["d"] - 3.0 * s["d_std"]
            m = k["mass_factor"] * s["density"] * np.pi / 6.0 * d_min**3
            dt_c = timestep.contact_duration(0.5 * m, k["K_n"])
            frac = 0.0125 * (np.sqrt(c["law"]["soft_factor"])
                             if c["law"]["case"] == "CTC2_soft" else 1.0)
            assert k["dt_fraction"] <= frac * (1 + 1e-12), (name, c["law"]["case"])
            if c["law"]["case"] != "CTC1":
                assert k["dt_fraction"] * dt_c == pytest.approx(1.99e-6, rel=0.01)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"law\.case: expected one of 'CTC2', 'CTC1'"):
        config.load("casagrande_quick.toml", ["law.case=CTC3"])
    with pytest.raises(ConfigError, match=r"contact\.nu: expected a number >= -1 and < 0\.5"):
        config.load("casagrande_quick.toml", ["contact.nu=0.5"])
    with pytest.raises(ConfigError, match=r"sample\.d_std: expected a number >= 0 \[m\]"):
        config.load("casagrande_quick.toml", ["sample.d_std=-1e-5"])
    with pytest.raises(ConfigError, match=r"unknown key 'law\.cas' \(did you mean 'case'\?\)"):
        config.load("casagrande_quick.toml", ["law.cas=CTC1"])
    # the direct-shear key this scene does not use is refused, not ignored
    with pytest.raises(ConfigError, match=r"unknown key 'liquid\.list_volume'"):
        config.load("casagrande_quick.toml", ["liquid.list_volume=2.0"])


def lattice_texture(d=3e-3, radius=6e-3, layers=4):
    """Beads of diameter d touching on a cubic lattice inside a cylinder (a texture as
    prepare_texture returns, without the preparation)."""
    a = d
    g = np.arange(-3, 4) * a
    X, Z = np.meshgrid(g, g)
    inside = np.hypot(X, Z) < radius - 0.5 * d
    pts = [np.stack([X[inside], np.full(inside.sum(), (k + 0.5) * a), Z[inside]], 1)
           for k in range(layers)]
    x = np.concatenate(pts)
    R = np.full(len(x), 0.5 * d)
    V_s = np.sum(4 / 3 * np.pi * R**3)
    return dict(x=x, R=R, floor=0.0, lid=layers * a, radius=radius,
                phi=V_s / (np.pi * radius**2 * layers * a), time_s=0.0)


@pytest.mark.slow
def test_law_cases_build_their_laws(monkeypatch):
    """Each law.case hands the box its model and tables of table 3.1 (recorded, not built);
    COH2/COH3 take the means of the RAY bridges that COH1 distributes on the same texture
    (one real build): F° ≈ κ√(R1R2) (κ = 0.4 N/m, 1.5 mm beads: 6e-4 N), D° = ⟨V^{1/3}⟩;
    the weight convention only changes gravity."""
    tex = lattice_texture()
    base = config.load("casagrande_quick.toml", ["output.engine=jax"])
    means = cg.capillary_means(base, tex)  # a real COH1 build on the lattice
    assert means["bridges"] > 0 and means["Z_L"] > 3.0
    assert means["f0"] == pytest.approx(0.4 * 1.5e-3, rel=0.05)
    assert 1e-4 < means["D0"] < 1e-3

    calls = []
    monkeypatch.setattr(cg, "capillary_means", lambda cfg, tex: dict(means))
    monkeypatch.setattr(cg.ds, "build", lambda cfg, tex, **kw: calls.append((cfg, kw)))
    for case in cg.CASES:
        c = json.loads(json.dumps(base))
        c["law"]["case"] = case
        cg.build(cg.resolve(c, tex), tex)
    got = {case: (cfg, kw) for case, (cfg, kw) in zip(cg.CASES, calls)}
    assert [(kw["model"].normal, kw["model"].cohesion, kw["model"].tangential)
            for _, kw in calls] == [
        ("linear", None, "coulomb"), ("hertz", None, "coulomb"), ("linear", None, "coulomb"),
        ("linear", "capillary_liquid", "coulomb"), ("linear", "affine", "coulomb"),
        ("linear", "uniform", "coulomb")]
    sp = {case: kw["species"] for case, (_, kw) in got.items()}
    assert sp["CTC2"]["K_n"] == 1e6 and sp["CTC2_soft"]["K_n"] == pytest.approx(1e4)
    assert got["CTC2_soft"][0]["shear"]["settle"] == pytest.approx(10 * base["shear"]["settle"])
    assert "K_n" not in sp["CTC1"] and (sp["CTC1"]["E"], sp["CTC1"]["nu"]) == (62e9, 0.25)
    assert got["CTC1"][1]["wall_params"] == dict(mu=0.15, E=200e9, nu=0.3)
    for case in ("COH2", "COH3"):
        assert (sp[case]["f0"], sp[case]["D_rupt"], sp[case]["D_form"]) == \
            (means["f0"], means["D0"], 0.0)
    assert got["COH1"][1]["wet_kw"]["water_content"] == 0.0235
    assert got["COH1"][0]["liquid"]["w"] == 0.0235 and got["CTC2"][0]["liquid"]["w"] == 0.0
    assert all(kw["wet_kw"] == {} for case, (_, kw) in got.items() if case != "COH1")
    assert {sp[k]["mu"] for k in sp} == {0.3} and {sp[k]["K_t"] for k in sp} == {0.6e6}
    assert got["CTC2"][1]["gravity"][1] == -9.81
    heavy = config.load("casagrande_quick.toml", ["contact.weight_scaled=true"])
    assert cg._gravity(heavy)[1] == pytest.approx(-9.81 * 150)
    c = json.loads(json.dumps(base))
    c["law"]["case"] = "COH3"
    with pytest.raises(ValueError, match="liquid.f0 > 0 and liquid.D0 > 0"):
        cg.build(c, tex)


def _reduced_run():
    """The run of the shipped quick file at a reduced size (200 beads, 16 mm box, φ0 =
    0.54, 0.5 ⟨D⟩ of shear, σ = 120 kPa, seed 0) at the file's former time step, 5 % of the
    critical step (a quarter of its steps: the test's time)."""
    cfg = config.load("casagrande_quick.toml", [
        "contact.dt_fraction=0.05",
        "sample.n=200", "cell.diameter=16e-3", "sample.phi=0.54", "sample.deposit_time=0.05",
        "shear.distance=0.5", "shear.window=0.25", "shear.frames=10", "shear.settle=0.001",
        "output.progress=false", "output.engine=jax", "sample.seed=0"])
    (_, run), *_ = config.runs(cfg)
    run["shear"]["sigma"] = 120e3
    return run


@pytest.fixture(scope="module")
def reduced_texture(tmp_path_factory):
    """The reduced run's texture (native preparation, float64), cached in a directory the
    shear test reuses, with the :class:`~dem_jax.prepare.Compaction` of its preparation."""
    import dem_jax.prepare.sample as smp
    d = tmp_path_factory.mktemp("casagrande_reduced")
    got, compact = [], smp.compact
    smp.compact = lambda *a, **kw: got.append(compact(*a, **kw)) or got[-1]
    try:
        tex = cg.prepare_texture(_reduced_run(), cache_dir=str(d), progress=False)
    finally:
        smp.compact = compact
    return d, tex, got[0]


def test_preparation_restores_friction_quietly(reduced_texture):
    """The preparation's last phase (μ restored under the 120 kPa consolidation) stays
    bounded for seed 0 at 200 beads: the lid's inertia is scaled by κ_m like the grains'
    (its weight the true one, the applied force making up the difference). With the
    unscaled lid (m̄ n^(2/3), lighter than one grain's κ_m m) the lid–grain dashpots were
    beyond their explicit bound (n_c ν_n δt/m_lid ≈ 3 > 2): the lid was thrown off when μ
    was restored (φ 0.54 → 0.22, grains at 2.5 m/s, float32), or chattered on it (lid
    force 0.1–1.3 × the load). Now (seeds 0–2, float32 and float64) φ rises by ≤ 0.0025
    over that phase and the grains, still moving from the frictionless collapse
    (≤ 0.35 m/s), only slow down (≤ 0.17 m/s, 0.01 m/s at the end)."""
    _, tex, c = reduced_texture
    P = c.sim.state.particles
    m_true = P.n ** (2.0 / 3.0) * float(np.mean(np.asarray(P.mass)))
    assert float(np.asarray(c.sim.state.walls.mass)[c.lid]) == pytest.approx(150.0 * m_true)
    assert c.lid_weight == pytest.approx(m_true * 9.81)
    assert c.lid_force == pytest.approx(c.load + c.lid_weight, rel=0.03)
    assert c.load == pytest.approx(120e3 * np.pi * 8e-3**2)
    last = c.phase == 2
    before = c.phi[~last][-1]
    assert c.reached and abs(c.phi[last][-1] - before) < 0.01
    assert c.phi[last].min() > before - 0.01  # the lid never lifts off
    assert c.v_max[last].max() < 0.3 and c.v_max[-1] < 0.05  # m/s
    assert tex["phi"] == pytest.approx(0.54, abs=0.01)


@pytest.mark.slow
def test_quick_config_reduced(reduced_texture):
    """The shipped quick file at a reduced size (200 beads, 16 mm box, φ0 = 0.54, 0.5 ⟨D⟩
    of shear, one σ, seed 0): the box resists (τ > 0), the lid holds σ, the outputs are
    written."""
    d, _, _ = reduced_texture
    run = _reduced_run()
    out = d / "run"
    r = cg.run_config(run, str(out), progress=False)
    assert r["engine"] == "jax" and r["case"] == "CTC2" and r["consolidation"] == 120e3
    assert r["tau_steady"] > 0.1 * r["sigma"]
    assert abs(r["sigma_measured"] - 120e3) < 0.15 * 120e3
    # the fabric's rotation (fig. 3.17, 80° → 40°) is not resolved at this size: over six
    # 400-bead textures α_DPM goes 75° → 74° (README law study); one 200-bead texture
    # rotated 93° → 57° (seed 0, before the lid fix), another 63° → 83° (seed 1). Only a
    # valid direction here.
    assert 0.0 <= r["alpha_initial"] <= 180.0 and 0.0 <= r["alpha_steady"] <= 180.0
    assert 0 < r["inertial_number"] < 0.05
    with h5py.File(out / "shear.h5") as f:
        assert f["alpha_dpm"].attrs["unit"] == "deg" and f["alpha_dpm"].shape == (10,)
        assert f["dl_over_D"][-1] == pytest.approx(0.5, rel=0.1)
        assert "compressive_density" in f["force_pdf"]
    assert (out / "shear.png").exists() and (out / "final.vtu").exists()



def column_texture(d=3e-3, radius=1.6e-3, layers=4, dtype=np.float64):
    """A column of ``layers`` beads of diameter d touching one above the other on the axis
    of a tube of radius ``radius`` (just wider than the beads): every vertical force goes
    through the column. ``dtype``: the run's precision (that of the positions)."""
    x = np.stack([np.zeros(layers), (np.arange(layers) + 0.5) * d, np.zeros(layers)], 1)
    return dict(x=x.astype(dtype), R=np.full(layers, 0.5 * d), floor=0.0, lid=layers * d, radius=radius,
                phi=layers * d**3 / (6 * radius**2 * layers * d), time_s=0.0)


@pytest.fixture(scope="module", params=["float64", "float32"])
def weight_runs(request):
    """A column of 4 beads of 3 mm in the box at rest under σ = 50 kPa (the driven half
    held, frictionless walls; 5 % of the critical step, the quick file's former one), one
    build per weight convention; native engine, in both
    precisions (float32: what ``dem-jax run`` runs)."""
    tex = column_texture(dtype=np.dtype(request.param))
    out = {}
    for scaled in (False, True):
        cfg = config.load("casagrande_quick.toml", [
            f"contact.weight_scaled={str(scaled).lower()}", "contact.mu_wall=0.0",
            "contact.dt_fraction=0.05",
            "shear.sigma=50e3", "output.engine=native"])
        c = cg.resolve(cfg, tex)
        sim, info = cg.build(c, tex)
        sim.state, _ = cg.ds.hold(sim.state)
        sim.run(10000, every=10000, fields=("t",), progress=False)
        assert sim.engine_used() == "native"
        assert sim.state.particles.x.dtype == np.dtype(request.param)
        out[scaled] = (cg.weight_balance(sim, info, c), info, sim)
    return out


def test_weight_convention_at_the_shear_plane(weight_runs):
    """contact.weight_scaled (§2.3.6.3) at rest: the grains' weight × κ_m adds (κ_m − 1)
    m_above g / S at the shear plane (2 beads of 3 mm above it in a 3.2 mm tube, κ_m = 150:
    12.8 kPa); the lid holds σ in both conventions (with the weight scaled, its own weight,
    κ_m² that of a true lid, exceeds σ S and is compensated by the load); the floor carries
    σ plus the weight of all the grains."""
    (wf, info, sim), (wt, _, _) = weight_runs[False], weight_runs[True]
    S = info["section"]
    m = np.asarray(sim.state.particles.mass, float)
    m_above = m[np.asarray(sim.state.particles.x)[:, 1] > info["y_shear"]].sum()
    added = 149.0 * m_above * 9.81 / S
    assert m_above == pytest.approx(m.sum() / 2) and added == pytest.approx(12.85e3, rel=1e-3)
    assert info["m_lid"] * 9.81 * 150 > 50e3 * S  # the lid outweighs the load, scaled
    assert wt["weight_added_analytic"] == pytest.approx(added)
    for w, g_w in ((wf, 9.81), (wt, 9.81 * 150)):
        assert w["weight_above"] == pytest.approx(m_above * g_w / S)
        assert w["sigma_lid"] == pytest.approx(50e3, abs=20.0)
        assert w["sigma_plane"] == pytest.approx(50e3 + m_above * g_w / S, abs=20.0)
        assert w["sigma_floor"] == pytest.approx(50e3 + m.sum() * g_w / S, abs=20.0)
    assert wt["sigma_plane"] - wf["sigma_plane"] == pytest.approx(added, rel=3e-3)


def test_soft_case_makes_its_own_texture(monkeypatch):
    """CTC2_soft (K_n / 100, §3.2.4.2) is prepared with the soft contacts (its own texture,
    its own cache key) at CTC2's time step (the critical step ∝ K_n^-1/2: dt_fraction ×
    √(1/100)); both weight conventions share one texture (made with the true weight)."""
    seen = []
    monkeypatch.setattr(cg.ds, "prepare_texture",
                        lambda cfg, *a, **kw: seen.append(cfg) or {})
    base = config.load("casagrande_quick.toml")
    for case, scaled in (("CTC2", "false"), ("CTC2_soft", "false"), ("CTC2", "true")):
        cg.prepare_texture(config.load("casagrande_quick.toml",
                                       [f"law.case={case}", f"contact.weight_scaled={scaled}"]))
    stiff, soft, heavy = seen
    assert stiff["contact"]["K_n"] == 1e6 and soft["contact"]["K_n"] == pytest.approx(1e4)
    assert soft["contact"]["dt_fraction"] == pytest.approx(0.1 * base["contact"]["dt_fraction"])
    assert stiff["contact"]["dt_fraction"] == base["contact"]["dt_fraction"]
    assert heavy == stiff and not heavy["contact"]["weight_scaled"]
    key = lambda c: config.cache_key(c, ("sample", "cell", "contact"))
    assert key(soft) != key(stiff)
    r = cg.resolve(config.load("casagrande_quick.toml", ["law.case=CTC2_soft"]), {})
    assert r["contact"] == soft["contact"]  # the shear uses the texture's contacts


def _result(case, seed, tau, scaled=False, sigma=120e3, plane=None):
    return dict(run=f"{case}_{seed}_{scaled}", case=case, seed=seed, phi0=0.57, sigma=sigma,
                weight_scaled=scaled, tau_steady=tau, tau_scatter=5e3, tau_se_blocks=2.5e3,
                dh_final=1e-3 * (seed + 1), alpha_before_shear=80.0, alpha_initial=70.0 + seed,
                alpha_steady=50.0, eta=0.0, Z_L=0.0, inertial_number=3e-3,
                sigma_plane_final=plane, weight_added_analytic_final=33e3)


def test_summary_pairs_each_texture_with_its_reference(tmp_path):
    """The law table of a campaign over textures (seeds): each run against CTC2 with the
    true weight on the same texture, the means over the textures with the standard error
    of the paired differences (which the textures' scatter does not enter); the weight
    convention is a group of its own (not mixed into the loci or the means)."""
    base = {0: 100e3, 1: 130e3, 2: 115e3}  # a texture-to-texture scatter of 15 kPa
    rs = [_result("CTC2", s, t, plane=t + 1e3) for s, t in base.items()]
    rs += [_result("CTC2_soft", s, t - d, plane=None)
           for (s, t), d in zip(base.items(), (20e3, 22e3, 24e3))]
    rs += [_result("CTC2", s, t + 30e3, scaled=True, plane=t + 31e3)
           for s, t in base.items()]
    rs += [_result("CTC2", s, t / 2, sigma=50e3) for s, t in base.items()]
    cfg = config.load("casagrande_quick.toml", ["output.plots=false"])
    out = cg.summarize(cfg, rs, str(tmp_path))
    soft = next(r for r in out["law_means"] if r["case"] == "CTC2_soft")
    assert soft["n"] == 3 and soft["tau_change"] == pytest.approx(-22e3)
    assert soft["tau_change_se"] == pytest.approx(2e3 / np.sqrt(3))  # sd 2 kPa, not 15
    assert soft["tau_se"] == pytest.approx(np.std([80e3, 108e3, 91e3], ddof=1) / np.sqrt(3))
    assert soft["dh"] == pytest.approx(2e-3) and soft["alpha_initial"] == pytest.approx(71.0)
    heavy = next(r for r in out["law_means"] if r["weight_scaled"])
    assert heavy["tau_change"] == pytest.approx(30e3) and heavy["tau_change_se"] == 0.0
    assert heavy["sigma_plane_change"] == pytest.approx(30e3)
    assert heavy["weight_added_analytic"] == 33e3
    rows = {r["run"]: r for r in out["laws"]}
    assert rows["CTC2_soft_1_False"]["ref"] == "CTC2_1_False"
    assert not rows["CTC2_soft_1_False"]["within_scatter"]  # 22 kPa > 5 kPa
    assert {(r["case"], r["weight_scaled"]) for r in out["loci"]} == {("CTC2", False)}
    locus = out["loci"][0]
    assert locus["tan_phi"] == pytest.approx(115e3 / 2 / 70e3)  # means 57.5, 115 kPa
    text = (tmp_path / "casagrande.csv").read_text()
    assert "# means over the textures" in text and "CTC2_soft" in text


def test_loci_against_the_shear_plane_stress(tmp_path):
    """The yield loci are fitted against the normal stress on the shear plane, the lid's σ
    plus the weight of the grains above it (``sigma_weight``, eq. 3.12), as the low-stress
    scene's: exact points τ = c + tan φ (σ + σ_w) give c and tan φ back; against the lid's
    σ the intercept is c + σ_w tan φ (``c_lid``), the slope unchanged. With the weight ×
    κ_m (``contact.weight_scaled``, σ_w ≈ 150 × larger) the locus is a group of its own and
    the shift of c_lid is 150 × larger."""
    c, t = 10e3, 0.6
    sig = [50e3, 86e3, 120e3, 155e3]
    rs = []
    for heavy, W in ((False, 221.0), (True, 221.0 * 150)):
        rs += [dict(_result("CTC2", 0, c + t * (s + W), scaled=heavy, sigma=s), run=f"{s}_{heavy}",
                    sigma_weight=W) for s in sig]
    cfg = config.load("casagrande_quick.toml", ["output.plots=false"])
    out = cg.summarize(cfg, rs, str(tmp_path))
    loci = {r["weight_scaled"]: r for r in out["loci"]}
    for heavy, W in ((False, 221.0), (True, 221.0 * 150)):
        L = loci[heavy]
        assert L["c"] == pytest.approx(c, abs=1e-6) and L["tan_phi"] == pytest.approx(t)
        assert L["c_lid"] == pytest.approx(c + t * W) and L["tan_phi_lid"] == pytest.approx(t)
        assert L["sigma"] == pytest.approx([s + W for s in sig])
        assert L["sigma_lid"] == sig
    assert loci[True]["c_lid"] - c == pytest.approx(150 * (loci[False]["c_lid"] - c))
    assert "c_lid_Pa,tan_phi_lid" in (tmp_path / "casagrande.csv").read_text()
