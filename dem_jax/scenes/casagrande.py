"""Casagrande direct shear test of 3 mm glass beads (thesis §3.2.1–3.2.5, scene A of
``../shared/scenes.md``): the dry validation at high normal stress, the interaction-law
study of §3.2.4 and the dry yield locus.

The box is that of :mod:`dem_jax.scenes.direct_shear` (two :func:`~dem_jax.walls.shear_box_half`
walls meeting at the shear plane, a floor, a force-driven lid), with the thesis's choices for
this test:

* ≈ 3600 beads of d = 3 mm with a dispersion "of the order of 0.01 mm" (here a normal law of
  standard deviation ``sample.d_std``, truncated at ±3 std), ρ_s = 2500 kg/m³, in a cylinder
  of diameter 60 mm (derived: 3600 beads at φ = 0.6 fill h = 30 mm, scenes.md A), table 3.1
  parameters (K_n = 1e6 N/m, α_n = 0.2, μ = 0.3, μ• = 0.15, K_t = 0.6e6 N·s/m, δt = 1e-6 s,
  κ_m = 150);
* preparation (§3.2.2.2): deposition with friction, compression *under the test's normal
  stress* (``sample.consolidation`` = 0: σ of the run) while μ is lowered to 0 until the
  compacity φ0 = ``sample.phi`` (0.590–0.605; 0.605 closest to experiment, fig. 3.13), μ
  restored; the compaction's lid has the inertia κ_m n^(2/3) m̄ like the shear box's and
  its true weight (:func:`dem_jax.prepare.compact`: unscaled, it was an unstable explicit
  oscillator on the stiff contacts and was thrown off when μ was restored);
* the **lower** half is driven at constant velocity, the upper half is fixed; τ = T/S with T
  the X force of the grains on the upper half, σ = N/S (constant section, no area
  correction); Δh the lid displacement; α_DPM the major principal direction of the contact
  fabric (eq. 3.8) in the vertical shear plane, from the shear direction (fig. 3.17:
  ≈ 80° after the vertical loading, ≈ 40° once shearing).

Interaction laws (``law.case``, §3.2.4, table 3.1; all with regularized Coulomb friction):

======== ==============================================================================
CTC2     linear contact, K_n = ``contact.K_n`` (the reference)
CTC1     Hertz contact (eq. 2.2), E = 62 GPa, ν = 0.25 grains, 200 GPa, 0.3 walls
CTC2_soft CTC2 with K_n × ``law.soft_factor`` (default 1/100, §3.2.4.2), texture included
COH1     CTC2 + Soulié capillary bridges, RAY liquid, w = ``liquid.w`` (V_ℓ = 3 ml ↔ 2.35 %)
COH2     CTC2 + affine cohesion (eq. 2.7) with F° = ``liquid.f0``, D° = ``liquid.D0``
COH3     CTC2 + uniform cohesion (eq. 2.4), same F°, D°
======== ==============================================================================

F°, D° = 0 (default) take "the means of the capillary run": the mean threshold force
F_coh(D_n = 0) and the mean rupture distance (eq. 2.11) of the RAY bridges distributed on
the same texture (:func:`capillary_means`); the table 3.1 values (F° = 4.25e-3 N, D° =
0.7 mm) can be given explicitly (scenes.md §I.1: that F° exceeds the capillary threshold of
3 mm beads, 6e-4 N). Bonds of COH2/COH3 form at contact (D_form = 0) and break beyond D°.

Mass factor and weight (§2.3.6.3): the inertia is multiplied by κ_m; with
``contact.weight_scaled = false`` (default) the weight is the true one, m g (0.44 kPa at the
base of the full sample, negligible against 50–155 kPa); ``true`` takes eq. 2.33 literally
(a = F/(κ_m m) + g, the weight × κ_m: ≈ 66 kPa at the base, 33 kPa at mid-height for the
full sample) during the shear (the texture is prepared with the true weight; the lid's own
weight, κ_m² that of a true lid, is compensated by its load so that σ stays σ at the lid).
:func:`weight_balance` gives the normal stress at the shear plane, lid and floor.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os

import numpy as np

from ..config import Key
from . import direct_shear as ds

CASES = ("CTC2", "CTC1", "CTC2_soft", "COH1", "COH2", "COH3")
PSDS = ("beads_3mm", "table_3_3", "table_4_1")


def _schema():
    sch = copy.deepcopy(ds.SCHEMA)
    r = dataclasses.replace

    def set_(table, key, **kw):
        sch[table][key] = r(sch[table][key], **kw)

    set_("sample", "n", default=3600, doc="number of beads (§3.2.2: about 3600)")
    set_("sample", "psd", default="beads_3mm", choices=PSDS,
         doc="size distribution: 'beads_3mm' (d, d_std) or a preset")
    set_("sample", "phi", default=0.605, doc="initial compacity φ0 (§3.2.3.1: 0.590-0.605)")
    set_("sample", "consolidation", default=0.0, open_lo=False,
         doc="pressure of the frictionless compression (0: the run's shear.sigma)")
    sch["sample"]["d"] = Key(float, 3e-3, "bead diameter", "m", lo=0, open_lo=True)
    sch["sample"]["d_std"] = Key(float, 1e-5, "standard deviation of the diameters", "m", lo=0)
    sch["sample"]["deposit_time"] = Key(
        float, 0.4, "longest gravity deposition (the free fall is at g / kappa_m)", "s",
        lo=0, open_lo=True)
    set_("cell", "diameter", default=60e-3, doc="inner diameter (derived from h = 30 mm)")
    for key, v in dict(K_n=1e6, alpha_n=0.2, mu=0.3, mu_wall=0.15, K_t=0.6e6, dt=1e-6,
                       mass_factor=150.0).items():
        set_("contact", key, default=v)
    set_("contact", "mass_factor", doc="inertia factor κ_m (table 3.1: 150)")
    sch["contact"].update(
        E=Key(float, 62e9, "Young modulus of the beads (CTC1)", "Pa", lo=0, open_lo=True),
        nu=Key(float, 0.25, "Poisson ratio of the beads (CTC1)", lo=-1, hi=0.5, open_hi=True),
        E_wall=Key(float, 200e9, "Young modulus of the walls (CTC1)", "Pa", lo=0,
                   open_lo=True),
        nu_wall=Key(float, 0.3, "Poisson ratio of the walls (CTC1)", lo=-1, hi=0.5,
                    open_hi=True),
        weight_scaled=Key(bool, False, "weight x kappa_m during the shear (eq. 2.33 literal)"))
    set_("liquid", "w", default=0.0235, doc="water content of COH1 (V_l = 3 ml: 2.35 %)")
    set_("liquid", "model", choices=("RAY",), doc="liquid model of COH1 (RAY, §3.2.4)")
    del sch["liquid"]["list_volume"]  # the RAY runs here build the wide list (ds.build)
    sch["liquid"].update(
        f0=Key(float, 0.0, "F of COH2/COH3 (0: mean threshold of the RAY bridges)", "N",
               lo=0),
        D0=Key(float, 0.0, "D of COH2/COH3 (0: mean rupture distance of the RAY bridges)",
               "m", lo=0))
    sch["law"] = {
        "case": Key(str, "CTC2", "interaction laws (§3.2.4, table 3.1)", choices=CASES),
        "soft_factor": Key(float, 0.01, "K_n factor of CTC2_soft", lo=0, hi=1, open_lo=True),
    }
    for key, v in dict(sigma=120e3, velocity=5e-3, distance=4.0, window=1.5, driven="lower",
                       settle=0.01).items():
        set_("shear", key, default=v)
    set_("shear", "velocity", doc="velocity of the lower half (not given; 5 mm/s: fig. 3.16's "
                                  "2.22 s of shear is 11 mm)")
    return sch


SCHEMA = _schema()


def psd(cfg):
    """The size distribution of the scene file."""
    from .. import prepare
    s = cfg["sample"]
    if s["psd"] != "beads_3mm":
        return prepare.PRESETS[s["psd"]]
    d, sd = s["d"], s["d_std"]
    return prepare.normal(d, sd, d - 3.0 * sd, d + 3.0 * sd)


def consolidation(cfg) -> float:
    """Pressure of the preparation's compression [Pa]: ``sample.consolidation`` or, when 0,
    the run's σ (§3.2.2.2: "the test's N")."""
    return cfg["sample"]["consolidation"] or cfg["shear"]["sigma"]


def case_config(cfg) -> dict:
    """A copy of the scene file ``cfg`` with the contact table and rest of its ``law.case``:
    ``liquid.w`` = 0 unless COH1; for CTC2_soft ``contact.K_n`` × ``law.soft_factor`` (the
    texture is made with the soft contacts too), ``contact.dt_fraction`` × √soft_factor (with
    ``contact.dt`` = 0: CTC2's step, the critical step of a linear contact being ∝ K_n^-1/2;
    the thesis keeps δt = 1e-6 s for both) and ``shear.settle`` / √soft_factor (the rest
    lasts as many contact times as CTC2's). Apply once, to the scene file's config."""
    c = json.loads(json.dumps(cfg))
    case = c["law"]["case"]
    if case != "COH1":
        c["liquid"]["w"] = 0.0
    if case == "CTC2_soft":
        f = c["law"]["soft_factor"]
        c["contact"]["K_n"] = c["contact"]["K_n"] * f
        c["contact"]["dt_fraction"] = c["contact"]["dt_fraction"] * np.sqrt(f)
        c["shear"]["settle"] = c["shear"]["settle"] / np.sqrt(f)
    return c


def prepare_texture(cfg, cache_dir=None, progress=True) -> dict:
    """The dry texture (see :func:`dem_jax.scenes.direct_shear.prepare_texture`) of the beads
    compressed under :func:`consolidation` to φ0, made with the contact table of
    :func:`case_config` (CTC2_soft: the soft K_n) and always the true weight m g (both
    ``contact.weight_scaled`` conventions share one texture)."""
    c = case_config(cfg)
    c["contact"]["weight_scaled"] = False
    return ds.prepare_texture(c, cache_dir, progress, psd=psd(c), load=consolidation(c),
                              deposit_time=c["sample"]["deposit_time"])


def _linear():
    from ..laws.model import Damping, InteractionModel
    return InteractionModel("linear", Damping(), tangential="coulomb")


def _gravity(cfg):
    k = cfg["contact"]
    return np.array([0.0, -9.81 * (k["mass_factor"] if k["weight_scaled"] else 1.0), 0.0])


def _wet_kw(cfg):
    from .. import liquid as dliq
    lq = cfg["liquid"]
    return dict(liquid=dliq.Liquid(lq["model"]), water_content=lq["w"],
                bridge_density=lq["bridge_density"], seed=cfg["sample"]["seed"])


def capillary_means(cfg, tex) -> dict:
    """Means over the RAY bridges that the COH1 run distributes on ``tex``: f0 = ⟨F_coh(D_n
    = 0)⟩ (Soulié threshold, eq. 2.9) [N] and D0 = ⟨D_rupt⟩ = ⟨(1 + θ/2) V^{1/3}⟩ (eq. 2.11)
    [m], with the bridge count and Z_L."""
    from ..laws.cohesion import capillary_force, capillary_rupture_distance
    c = json.loads(json.dumps(cfg))
    c["law"]["case"] = "COH1"
    c["output"]["engine"] = "jax"
    sim, _ = build(c, tex)
    st = sim.state
    N = st.particles.n
    idx = np.asarray(st.nbrs.idx)
    V = np.asarray(st.pair["V"])
    b = (idx[0] < N) & (np.asarray(st.pair["bonded"]) > 0) & (V > 0)
    if not b.any():
        raise ValueError("liquid.w gives no bridge on the texture: cannot take the means of "
                         "the capillary run for liquid.f0 / liquid.D0; give them explicitly")
    R = np.asarray(st.particles.radius, float)
    i, j, V = idx[0][b], idx[1][b], V[b].astype(float)
    lq = cfg["liquid"]
    F = -np.asarray(capillary_force(np.zeros_like(V), R[i], R[j], V, lq["theta"], lq["gamma"]))
    D = np.asarray(capillary_rupture_distance(V, lq["theta"]))
    return dict(f0=float(F.mean()), D0=float(D.mean()), bridges=int(b.sum()),
                Z_L=2.0 * float(b.sum()) / N)


def build(cfg, tex):
    """The shear Simulation of ``law.case`` on ``tex`` (see the module docstring) from a
    config resolved by :func:`resolve` (the case's contact table of :func:`case_config`;
    ``liquid.f0`` / ``liquid.D0`` > 0 for COH2/COH3)."""
    from ..laws.model import Damping, InteractionModel
    k, lq, case = cfg["contact"], cfg["liquid"], cfg["law"]["case"]
    base = dict(alpha_n=k["alpha_n"], mu=k["mu"], K_t=k["K_t"])
    wall = dict(mu=k["mu_wall"])
    wet_kw = {}
    K_n = k["K_n"]  # CTC2_soft: already × law.soft_factor (case_config)
    if case == "CTC1":
        model = InteractionModel("hertz", Damping(), tangential="coulomb")
        species = dict(base, E=k["E"], nu=k["nu"])
        wall.update(E=k["E_wall"], nu=k["nu_wall"])
    elif case == "COH1":
        model = InteractionModel("linear", Damping(), tangential="coulomb",
                                 cohesion="capillary_liquid")
        species = dict(base, K_n=K_n, theta=lq["theta"], gamma=lq["gamma"], D_form=0.0)
        wet_kw = _wet_kw(cfg)
    elif case in ("COH2", "COH3"):
        if not (lq["f0"] > 0 and lq["D0"] > 0):
            raise ValueError(f"law.case = {case!r} needs liquid.f0 > 0 and liquid.D0 > 0 "
                             f"(resolve them first), got {lq['f0']}, {lq['D0']}")
        model = InteractionModel("linear", Damping(), tangential="coulomb",
                                 cohesion="affine" if case == "COH2" else "uniform")
        species = dict(base, K_n=K_n, f0=lq["f0"], D_form=0.0, D_rupt=lq["D0"])
    else:
        model = _linear()
        species = dict(base, K_n=K_n)
    if not k["weight_scaled"]:
        return ds.build(cfg, tex, model=model, species=species, wall_params=wall,
                        gravity=_gravity(cfg), wet_kw=wet_kw)
    # eq. 2.33 literal: a = F/(κ_m m) + g for the grains (gravity × κ_m in the engine's
    # a = (F + m g)/(κ_m m)); the lid's mass already carries κ_m and its weight (150 × a
    # true lid's, more than σ S) is compensated by the load: built with the true g, then
    # the gravity and the load are set for the scaled weight.
    import dataclasses as dc
    import jax.numpy as jnp
    from ..integrate import refresh_accelerations
    sim, info = ds.build(cfg, tex, model=model, species=species, wall_params=wall,
                         gravity=np.array([0.0, -9.81, 0.0]), wet_kw=wet_kw)
    g = _gravity(cfg)
    sim.params = dc.replace(sim.params, gravity=jnp.asarray(g, sim.params.gravity.dtype))
    info["g"] = float(-g[1])
    sim.state = refresh_accelerations(sim.model, sim.params,
                                      _set_load(sim.state, info, cfg["shear"]["sigma"]))
    return sim, info


def _set_load(state, info, sigma):
    """The lid's applied Y force −F, F = σ S − m_lid g [N] (σ at the lid; F < 0, an upward
    force, where the lid's weight m_lid g exceeds σ S, as with the weight × κ_m)."""
    import dataclasses as dc
    F = sigma * info["section"] - info["m_lid"] * info["g"]
    W = state.walls
    return dc.replace(state, walls=dc.replace(W, drive=W.drive.at[..., info["lid"], 1, 0].set(-F)))


def plane_stress(state, y, section) -> float:
    """Normal stress the grains transmit through the horizontal plane at height ``y`` [m]:
    σ_p = Σ F_y / S [Pa] (compression > 0) over the listed pairs whose centres lie on both
    sides of the plane, F_y the Y force on the upper grain of the pair (contacts and bonds,
    the last total pair force), S = ``section`` [m²]. In equilibrium, without wall friction,
    σ_p = σ_lid + m_above g_w / S with g_w the weight's acceleration (g, or κ_m g with
    ``contact.weight_scaled``)."""
    P = state.particles
    N = P.n
    idx = np.asarray(state.nbrs.idx)
    col = np.nonzero(idx[0] < N)[0]
    i, j = idx[0][col], idx[1][col]
    yy = np.asarray(P.x, float)[:, 1]
    Fy = np.asarray(state.pair_out["force"], float)[col, 1]  # on grain i
    up_i, up_j = yy[i] > y, yy[j] > y
    across = up_i != up_j
    return float(np.sum(np.where(up_i, Fy, -Fy)[across]) / section)


def weight_balance(sim, info, cfg) -> dict:
    """The weight at the shear plane in the state of ``sim`` [Pa]: ``sigma_plane``
    (:func:`plane_stress` at the shear plane), ``sigma_lid`` and ``sigma_floor`` (the
    grains' normal force on the lid and on the floor / S), ``weight_above`` = m_above g_w / S
    (grains with centres above the plane, g_w of the convention), and
    ``weight_added_analytic`` = (κ_m − 1) m_above g / S, what ``contact.weight_scaled`` adds
    at the plane."""
    st = sim.state
    S, y = info["section"], info["y_shear"]
    wf = np.asarray(st.wall_force, float)
    m = np.asarray(st.particles.mass, float)
    m_above = float(m[np.asarray(st.particles.x, float)[:, 1] > y].sum())
    kap = cfg["contact"]["mass_factor"]
    g_w = 9.81 * (kap if cfg["contact"]["weight_scaled"] else 1.0)
    return dict(sigma_plane=plane_stress(st, y, S), sigma_lid=float(wf[info["lid"], 1] / S),
                sigma_floor=float(-wf[info["floor"], 1] / S),
                weight_above=m_above * g_w / S,
                weight_added_analytic=(kap - 1.0) * m_above * 9.81 / S)


def resolve(cfg, tex) -> dict:
    """A copy of the scene file ``cfg`` with what the run uses: :func:`case_config` and, for
    COH2/COH3, ``liquid.f0`` / ``liquid.D0`` = :func:`capillary_means` where they are 0."""
    c = case_config(cfg)
    case = c["law"]["case"]
    if case in ("COH2", "COH3") and not (c["liquid"]["f0"] > 0 and c["liquid"]["D0"] > 0):
        m = capillary_means(cfg, tex)
        c["liquid"]["f0"] = c["liquid"]["f0"] or m["f0"]
        c["liquid"]["D0"] = c["liquid"]["D0"] or m["D0"]
    return c


def run_config(cfg, out, progress=True) -> dict:
    """One Casagrande run of a validated scene file into ``out`` (the outputs of
    :func:`dem_jax.scenes.direct_shear.run_config`); returns its summary (plus ``case``,
    ``f0``, ``D0``, ``consolidation``, ``weight_scaled`` and the :func:`weight_balance` of
    the final state, keys ``*_final``)."""
    progress = progress and cfg["output"]["progress"]
    tex = prepare_texture(cfg, cache_dir=os.path.dirname(os.path.abspath(out)),
                          progress=progress)
    c = resolve(cfg, tex)
    built = []

    def build_fn(cf, tx):
        built.append(build(cf, tx))
        return built[-1]

    summary = ds.run_config(c, out, progress=progress, tex=tex, build_fn=build_fn)
    summary.update(case=c["law"]["case"], f0=c["liquid"]["f0"], D0=c["liquid"]["D0"],
                   consolidation=consolidation(c), phi0=cfg["sample"]["phi"],
                   seed=cfg["sample"]["seed"], weight_scaled=c["contact"]["weight_scaled"],
                   **{f"{k}_final": v for k, v in weight_balance(*built[0], c).items()})
    return summary


def summarize(cfg, results, out) -> dict:
    """A campaign's tables: per law case, φ0 and weight convention with ≥ 2 applied (lid)
    normal stresses, the Mohr–Coulomb fit of the steady τ (the dry yield locus for CTC2)
    against the normal stress on the shear plane σ_p = σ + σ_w (the lid's σ plus the
    weight of the grains above the plane, ``sigma_weight`` of each run, as eq. 3.12 counts
    it and as :func:`dem_jax.scenes.direct_shear.summarize` does; ``c``, ``tan_phi``) and
    against the lid's σ alone (``c_lid``, ``tan_phi_lid``). A weight σ_w the same for every
    run shifts only the intercept, c = c_lid − σ_w tan φ: with the true weight σ_w ≈
    0.22 kPa at mid-height of the full sample (0.2–0.4 % of 50–155 kPa); with
    ``contact.weight_scaled`` it is κ_m times that, ≈ 33 kPa; per normal stress with several cases, the
    law-insensitivity table (steady τ, its window scatter, Δh, α_DPM at the start and in the
    steady state, and the change of τ against the reference compared with the scatter; the
    reference: CTC2 with the true weight on the same texture, i.e. the same ``seed`` and φ0);
    per normal stress, case, φ0 and weight convention with several textures (seeds), the
    means (``law_means``: τ ± its standard error over the textures, the mean window scatter,
    the change against the reference, mean ± standard error of the paired differences, Δh,
    α_DPM, and the stress at the shear plane with its paired change). Writes
    ``casagrande.json``, ``casagrande.csv`` and, with ``output.plots``, ``casagrande.png``
    (τ, Δh and α_DPM against δℓ for every run, and the loci)."""
    loci, laws_ = [], []
    ws = lambda r: bool(r.get("weight_scaled", False))
    for case, heavy in [(c, h) for c in CASES for h in (False, True)]:
        rs = [r for r in results if r.get("case") == case and ws(r) == heavy]
        sig = np.array([r["sigma"] for r in rs])
        if len(set(sig.tolist())) >= 2:
            phi0 = sorted({r["phi0"] for r in rs})
            for p0 in phi0:
                lo = ds.locus([r for r in rs if r["phi0"] == p0])  # against the plane's σ
                if "c" in lo:  # two applied stresses at least
                    loci.append(dict(case=case, phi0=p0, weight_scaled=heavy, **lo))
    for sigma in sorted({r["sigma"] for r in results}):
        rs = [r for r in results if r["sigma"] == sigma]
        if len({(r.get("case"), r.get("phi0"), ws(r)) for r in rs}) < 2:
            continue
        first = next((r for r in rs if r.get("case") == "CTC2"), rs[0])
        for r in rs:
            ref = next((q for q in rs if q.get("case") == "CTC2" and not ws(q)
                        and q.get("seed") == r.get("seed") and q.get("phi0") == r.get("phi0")),
                       first)
            d = r["tau_steady"] - ref["tau_steady"]
            sc = max(r["tau_scatter"], ref["tau_scatter"])
            laws_.append(dict(run=r.get("run", ""), case=r.get("case"), phi0=r.get("phi0"),
                              seed=r.get("seed"), weight_scaled=ws(r), ref=ref.get("run", ""),
                              sigma=sigma, tau_steady=r["tau_steady"],
                              tau_scatter=r["tau_scatter"], tau_change=d,
                              tau_change_rel=d / ref["tau_steady"],
                              within_scatter=bool(abs(d) <= sc), dh_final=r["dh_final"],
                              alpha_before_shear=r.get("alpha_before_shear"),
                              alpha_initial=r["alpha_initial"],
                              alpha_steady=r["alpha_steady"], eta=r["eta"], Z_L=r["Z_L"],
                              inertial_number=r["inertial_number"],
                              sigma_plane=r.get("sigma_plane_final"),
                              sigma_plane_change=_diff(r, ref, "sigma_plane_final"),
                              weight_added_analytic=r.get("weight_added_analytic_final")))
    summary = dict(loci=loci, laws=laws_, law_means=law_means(laws_))
    with open(os.path.join(out, "casagrande.json"), "w") as f:
        json.dump(summary, f, indent=1)
    cols = ("run", "case", "phi0", "sigma", "tau_steady", "tau_scatter", "tau_change_rel",
            "within_scatter", "dh_final", "alpha_before_shear", "alpha_initial", "alpha_steady",
            "eta")
    with open(os.path.join(out, "casagrande.csv"), "w") as f:
        f.write("# yield loci against the normal stress on the shear plane (lid + weight "
                "above): case,phi0,weight_scaled,c_Pa,c_se_Pa,tan_phi,tan_phi_se,c_se_tau_Pa,"
                "tan_phi_se_tau (errors from the fit's residuals, then from each tau's),"
                "c_lid_Pa,tan_phi_lid (against the lid's sigma)\n")
        for r in loci:
            f.write(f"# {r['case']},{r['phi0']:g},{r['weight_scaled']},{r['c']:.6g},"
                    f"{r['c_se']:.6g},{r['tan_phi']:.6g},{r['tan_phi_se']:.6g},"
                    f"{r['c_se_tau']:.6g},{r['tan_phi_se_tau']:.6g},{r['c_lid']:.6g},"
                    f"{r['tan_phi_lid']:.6g}\n")
        mcols = ("sigma", "case", "phi0", "weight_scaled", "n", "tau", "tau_se", "tau_scatter",
                 "tau_change", "tau_change_se", "dh", "dh_std", "alpha_initial", "alpha_steady",
                 "sigma_plane", "sigma_plane_change", "sigma_plane_change_se",
                 "weight_added_analytic")
        if summary["law_means"]:
            f.write("# means over the textures (seeds): " + ",".join(mcols) + "\n")
            for r in summary["law_means"]:
                f.write("# " + ",".join(_cell(r.get(k)) for k in mcols) + "\n")
        f.write(",".join(cols) + "\n")
        for r in (laws_ or [dict(r, tau_change_rel=float("nan"), within_scatter="")
                            for r in results]):
            f.write(",".join(_cell(r.get(k)) for k in cols) + "\n")
    if cfg["output"]["plots"]:
        _plot(results, loci, out)
    return summary


def _diff(r, ref, key):
    a, b = r.get(key), ref.get(key)
    return None if a is None or b is None else a - b


def law_means(rows) -> list:
    """Per (σ, case, φ0, weight convention) of the law table ``rows`` with ≥ 2 textures: n,
    ``tau`` ± ``tau_se`` (mean and standard error over the textures) [Pa], ``tau_scatter``
    (mean window scatter), ``tau_change`` ± ``tau_change_se`` (the paired differences from
    the reference of each texture), ``dh`` ± ``dh_std`` [m], α_DPM means [deg],
    ``sigma_plane`` and ``sigma_plane_change`` ± se [Pa] where the runs give them."""
    def ms(v):
        v = np.asarray([x for x in v if x is not None], float)
        if v.size < 2:
            return (float(v.mean()) if v.size else None), None
        return float(v.mean()), float(v.std(ddof=1) / np.sqrt(v.size))
    out = []
    keys = sorted({(r["sigma"], r["case"], r["phi0"], r["weight_scaled"]) for r in rows},
                  key=lambda k: (k[0], CASES.index(k[1]) if k[1] in CASES else 99, k[2], k[3]))
    for k in keys:
        g = [r for r in rows if (r["sigma"], r["case"], r["phi0"], r["weight_scaled"]) == k]
        if len(g) < 2:
            continue
        col = lambda name: [r.get(name) for r in g]
        (t, t_se), (d, d_se) = ms(col("tau_steady")), ms(col("tau_change"))
        (p, p_se), (dp, dp_se) = ms(col("sigma_plane")), ms(col("sigma_plane_change"))
        dh = np.asarray(col("dh_final"), float)
        out.append(dict(sigma=k[0], case=k[1], phi0=k[2], weight_scaled=k[3], n=len(g),
                        tau=t, tau_se=t_se, tau_scatter=float(np.mean(col("tau_scatter"))),
                        tau_change=d, tau_change_se=d_se, dh=float(dh.mean()),
                        dh_std=float(dh.std(ddof=1)),
                        alpha_initial=float(np.mean(col("alpha_initial"))),
                        alpha_steady=float(np.mean(col("alpha_steady"))),
                        sigma_plane=p, sigma_plane_se=p_se, sigma_plane_change=dp,
                        sigma_plane_change_se=dp_se,
                        weight_added_analytic=ms(col("weight_added_analytic"))[0]))
    return out


def _cell(v):
    """A CSV cell: strings and booleans as written, numbers to 6 digits, missing as nan."""
    if isinstance(v, (str, bool)):
        return str(v)
    return "nan" if v is None else f"{v:.6g}"


def _plot(results, loci, out):
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 4, figsize=(16, 3.6))
    for r in results:
        p = os.path.join(out, r.get("run", ""), "shear.h5")
        if not os.path.exists(p):
            continue
        with h5py.File(p) as f:
            x = f["dl"][:] * 1e3
            lab = f"{r.get('case')} σ={r['sigma'] / 1e3:g} kPa φ0={r.get('phi0')}"
            ax[0].plot(x, f["tau"][:] / 1e3, label=lab)
            ax[1].plot(x, f["dh"][:] * 1e3)
            ax[2].plot(x, f["alpha_dpm"][:])
    ax[0].set(xlabel="δℓ [mm]", ylabel="τ [kPa]")
    ax[0].legend(fontsize=6)
    ax[1].set(xlabel="δℓ [mm]", ylabel="Δh [mm]")
    ax[2].set(xlabel="δℓ [mm]", ylabel="α_DPM [°]", ylim=(0, 180))
    for r in loci:
        sg = np.asarray(r["sigma"]) / 1e3
        ax[3].plot(sg, np.asarray(r["tau"]) / 1e3, "o")
        s = np.linspace(0, sg.max() * 1.1, 10)
        ax[3].plot(s, (r["c"] + r["tan_phi"] * s * 1e3) / 1e3, "-", lw=0.8,
                   c=ax[3].lines[-1].get_color(), label=f"{r['case']} φ0={r['phi0']:g}")
    ax[3].set(xlabel="σ on the shear plane (lid + weight above) [kPa]",
              ylabel="steady τ [kPa]", title="yield locus")
    if loci:
        ax[3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "casagrande.png"), dpi=110)
    plt.close(fig)
