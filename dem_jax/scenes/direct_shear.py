"""Direct shear tests (thesis §3.2 and §3.3, App B §III): a cylindrical sample in a box split
in two halves at the shear plane, one half driven horizontally at constant velocity, a lid
loaded by a constant normal force; the steady shear stress at several normal stresses gives
the Mohr–Coulomb yield locus τ = c + σ tan φ of a dry or wet sample.

Set-up (``../shared/scenes.md`` B; every choice the thesis leaves open is a key of the scene
file, with the default stated here):

1. *Texture* (§3.3.2.1): grains of the size distribution (table 3.3 by default) on a lattice
   in the cylinder of diameter ``cell.diameter`` fall under gravity with friction, then a lid
   loaded by ``sample.consolidation`` [Pa] compacts them while the grain–grain μ is lowered
   to 0 until φ = ``sample.phi`` (eq. 3.7), after which μ is restored
   (:func:`dem_jax.prepare.prepare_sample`). The texture is dry and is the same for every
   water content and normal stress of a campaign (cached next to the runs).
2. *Box*: the container becomes two :func:`~dem_jax.walls.shear_box_half` walls meeting at
   the shear plane (height ``cell.shear_plane`` × the sample height above the floor; default
   mid-height), a floor and the lid. The lid is force-driven along Y so that the normal stress
   at the lid is σ = (F + m_lid g)/S [Pa]; it moves with the driven half along X.
3. *Liquid* (§3.1.1, RAY by default): the water content w (eq. 3.10) is distributed on the
   dry texture among the pairs within the rupture distance (eqs. 2.11, 3.2–3.3), with a
   fraction ``liquid.bridge_density`` of them bonded.
4. *Shear*: the driven half moves at ``shear.velocity`` [m/s] over ``shear.distance`` × ⟨D⟩.
   Recorded per frame (:data:`SERIES`): δℓ [m], τ = T/S (T the X force of the grains on the
   upper half, sign such that τ > 0 resists the motion), σ, Δh (lid displacement), φ, Z_L,
   η, z^{c+}, z^{c−}, z^− (App B fig. 11), α_DPM (eq. 3.8, fig. 3.17) and the share of gap
   bridges. The steady τ is the mean over δℓ ≥ ``shear.window`` ⟨D⟩ (the thesis reaches the
   steady state from δℓ ≈ ⟨D⟩, no peak), with its scatter over 4 consecutive windows
   (:func:`dem_jax.analysis.steady_mean`); the inertial number
   I = γ̇ ⟨D⟩ √(κ_m ρ_s/σ), γ̇ = v / h (h the sample height), and the final normal-force PDF
   with its fit (App B eq. 6, :func:`dem_jax.analysis.fit_force_pdf`) are in the summary.
   ``shear.half_velocity_check`` repeats the run at v/2 on the same texture
   (:func:`run_shear`: quasi-static when τ changes by less than the scatter).

Stresses are those of the walls (τ = T/S, σ = N/S with S the constant section, as the thesis
reports; no area correction). Weight of the grains above the shear plane: reported per run
as ``sigma_weight`` [Pa] beside the lid's σ; the yield loci of a campaign (:func:`summarize`)
are fitted against the normal stress on the shear plane, σ + ``sigma_weight``, as the
experiment's eq. 3.12 counts it (``../shared/scenes.md`` B.2 [?]: the thesis does not say
which its simulations use), and against the lid's σ alone (``c_lid``, ``tan_phi_lid``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np

from ..config import Key, cache_key, load_texture, output_keys, progress_bar, save_texture

RHO_WATER = 1000.0

SCHEMA = {
    "sample": {
        "n": Key(int, 7307, "number of grains (table 3.3 sample: 7307)", lo=10),
        "psd": Key(str, "table_3_3", "size distribution preset", choices=("table_3_3", "table_4_1")),
        "density": Key(float, 2500.0, "grain density ρ_s", "kg/m^3", lo=0, open_lo=True),
        "phi": Key(float, 0.60, "target compacity of the texture (eq. 3.7)", lo=0.3, hi=0.74),
        "consolidation": Key(float, 300.0, "lid pressure of the consolidation", "Pa", lo=0,
                             open_lo=True),
        "seed": Key(int, 0, "seed of sizes, placement and bridge selection", lo=0),
    },
    "cell": {
        "diameter": Key(float, 46e-3, "inner diameter of the cell", "m", lo=0, open_lo=True),
        "shear_plane": Key(float, 0.5, "shear plane height / sample height", lo=0.1, hi=0.9),
    },
    "contact": {
        "K_n": Key(float, 1e3, "normal stiffness (table 3.4)", "N/m", lo=0, open_lo=True),
        "alpha_n": Key(float, 0.8, "damping ratio (eq. 2.57)", lo=0, hi=1, open_hi=True),
        "mu": Key(float, 0.4, "grain-grain friction", lo=0),
        "mu_wall": Key(float, 0.0, "grain-wall friction", lo=0),
        "K_t": Key(float, 1.0, "regularized Coulomb viscosity (eq. 2.16)", "N.s/m", lo=0,
                   open_lo=True),
        "dt": Key(float, 0.0, "time step (0: dt_fraction x critical)", "s", lo=0),
        "dt_fraction": Key(float, 0.05, "dt / critical time step", lo=0, hi=0.2, open_lo=True),
        "mass_factor": Key(float, 1.0, "inertia factor kappa_m (weight unscaled)", lo=1),
    },
    "liquid": {
        "w": Key(float, 0.0, "water content (eq. 3.10)", "-", lo=0, hi=0.2),
        "model": Key(str, "RAY", "liquid distribution model (§3.1)",
                     choices=("RAY", "RES+", "RES0")),
        "gamma": Key(float, 0.073, "surface tension", "N/m", lo=0, open_lo=True),
        "theta": Key(float, 0.0, "contact angle", "rad", lo=0, hi=1.5707963267948966),
        "bridge_density": Key(float, 1.0, "fraction of eligible pairs bonded", lo=0, hi=1),
        "list_volume": Key(float, 2.0, "the neighbour list covers the rupture distance "
                           "(eq. 2.11) of this many times the largest initial bridge volume "
                           "(0: the engine's default, 8 x the mean liquid per grain)", lo=0),
    },
    "shear": {
        "sigma": Key(float, 300.0, "normal stress at the lid", "Pa", lo=0, open_lo=True),
        "velocity": Key(float, 0.01, "velocity of the driven half", "m/s", lo=0, open_lo=True),
        "distance": Key(float, 3.0, "shear distance in mean diameters", lo=0, open_lo=True),
        "window": Key(float, 1.0, "steady state from this many mean diameters", lo=0),
        "driven": Key(str, "upper", "which half moves", choices=("upper", "lower")),
        "settle": Key(float, 0.02, "rest under the normal load before shear", "s", lo=0),
        "frames": Key(int, 100, "recorded frames over the shear", lo=2),
        "half_velocity_check": Key(bool, False, "repeat the run at half the velocity "
                                   "(quasi-static evidence)"),
    },
    "output": output_keys(precision=False),
}


def laws(wet: bool):
    """Linear contact, viscous damping, regularized Coulomb friction (table 3.4) and, wet,
    Soulié bridges with volumes managed by a liquid model."""
    from ..laws.model import Damping, InteractionModel
    return InteractionModel("linear", Damping(), tangential="coulomb",
                            cohesion="capillary_liquid" if wet else None)


def prepare_texture(cfg, cache_dir=None, progress=True, psd=None, load=None,
                    deposit_time=0.4) -> dict:
    """The dry texture of step 1: dict(x, R, floor, lid, radius [m], phi, time_s), cached in
    ``cache_dir`` (an .npz keyed by the sample, cell and contact tables, ``psd`` and
    ``load``). ``psd``: a :class:`~dem_jax.prepare.SizeDistribution` (default the preset
    ``sample.psd``); ``load``: the consolidation pressure [Pa] (default
    ``sample.consolidation``); ``deposit_time`` [s]: the longest gravity deposition
    (:func:`~dem_jax.prepare.prepare_sample`)."""
    from .. import prepare
    s, c, k = cfg["sample"], cfg["cell"], cfg["contact"]
    psd = s["psd"] if psd is None else psd
    load = s["consolidation"] if load is None else float(load)
    path = None
    if cache_dir is not None:
        extra = dict(psd=repr(psd), load=load)
        if deposit_time != 0.4:
            extra["deposit_time"] = deposit_time
        if cfg["contact"].get("mass_factor", 1.0) != 1.0:
            # the compaction lid carries κ_m since 2026-12-22: older caches are not reused
            extra["lid"] = "kappa_m"
        key = cache_key(cfg, ("sample", "cell", "contact"), extra)
        path = os.path.join(cache_dir, f"texture_{key}.npz")
        tex = load_texture(path)
        if tex is not None:
            return tex
    Rc = 0.5 * c["diameter"]
    t0 = time.perf_counter()
    smp = prepare.prepare_sample(
        s["n"], psd, prepare.Cylinder(radius=Rc), s["phi"],
        load=load * np.pi * Rc**2, density=s["density"], laws=laws(False),
        species=dict(K_n=k["K_n"], alpha_n=k["alpha_n"], mu=k["mu"], K_t=k["K_t"]),
        wall_params=dict(mu=k["mu_wall"]), dt=k["dt"] or None, dt_fraction=k["dt_fraction"],
        mass_factor=k["mass_factor"], seed=s["seed"], compaction=dict(mu_min=0.0),
        deposit_time=deposit_time, progress=progress)
    st = smp.sim.state
    lid = smp.compaction.lid
    tex = dict(x=np.asarray(st.particles.x, float), R=np.asarray(st.particles.radius, float),
               floor=float(smp.region.floor), lid=float(np.asarray(st.walls.point)[lid, 1]),
               radius=Rc, phi=float(smp.phi_held), time_s=time.perf_counter() - t0)
    save_texture(path, tex)
    return tex


def build(cfg, tex, model=None, species=None, wall_params=None, gravity=None, wet_kw=None,
          K_n_factor=1.0, tight_list=False):
    """The shear Simulation on texture ``tex`` and its geometry: (sim, info) with info the
    wall indices (lower, upper, floor, lid), section S [m²], shear-plane height, ⟨D⟩.

    Defaults from the scene file (table 3.4 laws, :func:`laws`); a scene built on this one
    (:mod:`dem_jax.scenes.casagrande`) passes its own ``model`` (InteractionModel),
    ``species`` / ``wall_params`` tables, ``gravity`` (dim,) [m/s²] and ``wet_kw`` (the
    liquid keywords of :meth:`~dem_jax.Simulation.create`; {} for a dry run).
    ``tight_list``: with the scene's own liquid, the list range of ``liquid.list_volume``
    (:func:`with_tight_list`; the scene's runs, :func:`run_shear`); off by default, for callers
    that distribute other volumes on the built sample (calibration). The lid's
    mass is n^(2/3) × the mean grain mass × κ_m (its inertia scaled like the grains')."""
    from .. import drivers, liquid as dliq
    from ..integrate import refresh_accelerations
    from ..simulation import Simulation
    from ..state import make_particles, plane_walls
    from ..walls import shear_box_half

    s, c, k, lq, sh = cfg["sample"], cfg["cell"], cfg["contact"], cfg["liquid"], cfg["shear"]
    x, R = tex["x"], tex["R"]
    Rc, floor, top = tex["radius"], tex["floor"], tex["lid"]
    y_s = floor + c["shear_plane"] * (top - floor)
    centre = (0.0, y_s, 0.0)
    lower = shear_box_half(centre, Rc, up=False)
    upper = shear_box_half(centre, Rc, up=True)
    walls = lower + upper + plane_walls([[0.0, floor, 0.0], [0.0, top, 0.0]],
                                        [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    LOWER, UPPER, FLOOR, LID = 0, 1, 2, 3
    v = sh["velocity"]
    moving = [UPPER, LID] if sh["driven"] == "upper" else [LOWER, FLOOR]
    P = make_particles(x, R, density=s["density"])
    m_lid = (float(P.n) ** (2.0 / 3.0) * float(np.mean(np.asarray(P.mass)))
             * k["mass_factor"])
    for w in range(4):
        walls = drivers.drive(walls, w, x=drivers.velocity(v) if w in moving else "fixed",
                              y="fixed", z="fixed")
    walls = drivers.drive(walls, LID, y=drivers.force(0.0), mass=m_lid)
    S = float(np.pi * Rc**2)
    own_liquid = wet_kw is None
    if wet_kw is None:
        wet = lq["w"] > 0
        wet_kw = {}
        if wet:
            wet_kw = dict(liquid=dliq.Liquid(lq["model"]), water_content=lq["w"],
                          bridge_density=lq["bridge_density"], seed=s["seed"])
    else:
        wet = bool(wet_kw)
    if species is None:
        species = dict(K_n=k["K_n"] * K_n_factor, alpha_n=k["alpha_n"], mu=k["mu"],
                       K_t=k["K_t"])
        if wet:
            species.update(theta=lq["theta"], gamma=lq["gamma"], D_form=0.0)
    g = np.array([0.0, -9.81, 0.0]) if gravity is None else np.asarray(gravity, float)

    def create(**kw):
        return Simulation.create(P, laws=laws(wet) if model is None else model,
                                 species=species, walls=walls,
                                 wall_params=dict(mu=k["mu_wall"]) if wall_params is None
                                 else wall_params, dt=k["dt"] or None, gravity=g,
                                 dt_fraction=k["dt_fraction"], mass_factor=k["mass_factor"],
                                 engine=cfg["output"]["engine"], **wet_kw, **kw)
    sim = base = create()
    list_volume = lq.get("list_volume", 0.0) if own_liquid and tight_list else 0.0
    if wet and list_volume > 0:
        sim = with_tight_list(base, create, list_volume)
    d_mean = 2.0 * float(np.mean(R))
    info = dict(lower=LOWER, upper=UPPER, floor=FLOOR, lid=LID, section=S, y_shear=y_s,
                d_mean=d_mean, m_lid=m_lid, solid_mass=float(np.sum(np.asarray(P.mass))),
                V_s=float(np.sum(4.0 / 3.0 * np.pi * R**3)), driven=moving[0],
                g=float(-g[1]))
    sim.state = refresh_accelerations(sim.model, sim.params,
                                      set_load(sim.state, info, sh["sigma"]))
    if sim is not base:
        # the JAX engine's force sums run over the list slots: their float rounding depends on
        # the list, so the grains' and walls' accelerations come from the default list's sums
        # (the tight run then starts from the default run's state, bit for bit)
        import dataclasses
        ref = refresh_accelerations(base.model, base.params,
                                    set_load(base.state, info, sh["sigma"]))
        sim.state = dataclasses.replace(
            sim.state, particles=ref.particles, wall_force=ref.wall_force,
            wall_torque=ref.wall_torque, walls=ref.walls, clumps=ref.clumps,
            clump_force=ref.clump_force)
    return sim, info


def bridges(state) -> dict:
    """{(i, j): V [m³]} of the bonded pairs of ``state``."""
    idx = np.asarray(state.nbrs.idx)
    b = np.asarray(state.pair["bonded"]) > 0
    V = np.asarray(state.pair["V"], float)
    return {(int(i), int(j)): float(v) for i, j, v in zip(idx[0, b], idx[1, b], V[b])}


def with_tight_list(sim, create, factor):
    """The wet Simulation again with a neighbour list that covers the rupture distance
    D_r = (1 + θ/2) V^(1/3) (eq. 2.11) of ``factor`` × the largest initial bridge volume
    V_big instead of the engine's default 8 × the mean liquid per grain (a 7307-grain,
    w = 1 % RAY sample: V_big = 2.4e-11 m³, D_r = 0.37 mm at factor 2 instead of 0.82 mm,
    half the listed pairs). ``create(**kw)``: Simulation.create of the scene. The tighter
    sample is used only when its initial bridges are the pairs of ``sim``; it then takes the
    pair state and the reserves of ``sim`` (:func:`restricted_pair_state`), else ``sim`` is
    returned. Nothing else changes: a pair outside the list
    range has a gap beyond the rupture distance of every bridge up to ``factor`` V_big; a
    bridge that grows beyond (RAY redistributes at each rebuild, RES+ re-forms from the
    reserves) would break at the list range, which the run reports as
    ``bridge_volume_over_range`` > 1 (the largest bridge of the frames / the covered volume)."""
    b0 = bridges(sim.state)
    if not b0:
        return sim
    V_list = factor * max(b0.values())
    tight = create(max_bridge_volume=V_list)
    if set(bridges(tight.state)) != set(b0):
        return sim
    state = restricted_pair_state(sim.state, tight.state)
    if state is None:
        return sim
    tight.state = state
    tight.list_bridge_volume = V_list
    return tight


def restricted_pair_state(wide, tight):
    """``tight`` with the pair state (bridges, volumes, weights, histories) and the liquid
    reserves of ``wide``, pair by pair key (the distribution on the other list gives the same
    bridges, but in float32 volumes that differ by an ulp: the sums run in another order);
    None when a pair of ``wide`` with a non-zero state is not in the tight list."""
    import dataclasses
    import jax.numpy as jnp
    N = int(wide.particles.n)

    def keys(st):
        idx = np.asarray(st.nbrs.idx).astype(np.int64)
        ok = idx[0] < N
        return np.where(ok, idx[0] * N + idx[1], -1)
    kw, kt = keys(wide), keys(tight)
    order = np.argsort(kw)
    pos = np.clip(np.searchsorted(kw[order], kt), 0, len(kw) - 1)
    src = order[pos]
    found = (kt >= 0) & (kw[src] == kt)
    in_tight = np.zeros(len(kw), bool)
    in_tight[src[found]] = True
    pair = {}
    for f, a in wide.pair.items():
        a = np.asarray(a)
        live = np.any(a.reshape(len(a), -1) != 0, axis=1) & (kw >= 0)
        if np.any(live & ~in_tight):
            return None
        b = np.array(tight.pair[f])
        b[found] = a[src[found]]
        pair[f] = jnp.asarray(b, a.dtype)
    return dataclasses.replace(tight, pair=pair, liquid=wide.liquid)


#: per-frame series of a run: name -> (unit, description); the HDF5 datasets of shear.h5
SERIES = {
    "dl": ("m", "shear displacement δℓ of the driven half"),
    "tau": ("Pa", "τ = T/S, T the X force of the grains on the upper half"),
    "sigma": ("Pa", "N/S at the lid, from the grains' force on it"),
    "dh": ("m", "lid displacement since the start of shear (Δh > 0: dilation)"),
    "phi": ("-", "compacity V_s / (S h) (eq. 3.7)"),
    "Z_L": ("-", "liquid bridges per grain"),
    "eta": ("-", "cohesion index (eq. 3.9)"),
    "z_c_plus": ("-", "compressive contacts per grain z^{c+}"),
    "z_c_minus": ("-", "tensile contacts per grain z^{c-}"),
    "z_minus": ("-", "tensile gap interactions per grain z^-"),
    "alpha_dpm": ("deg", "major principal direction of the contact fabric in the XY plane, "
                         "from +X towards +Y (eq. 3.8, fig. 3.17)"),
    "gap_fraction": ("-", "share of the bridges at a gap D_n >= 0 (App B fig. 11)"),
}


@dataclasses.dataclass
class ShearResult:
    """Time series of one shear run (arrays over frames, :data:`SERIES`) and its summary;
    ``pdf``: the normal-force PDF of the final state (:func:`dem_jax.analysis.force_pdf`,
    normalised by the mean compressive force) and its fit (App B eq. 6)."""

    dl: np.ndarray
    tau: np.ndarray
    sigma: np.ndarray
    dh: np.ndarray
    phi: np.ndarray
    Z_L: np.ndarray
    eta: np.ndarray
    z_c_plus: np.ndarray
    z_c_minus: np.ndarray
    z_minus: np.ndarray
    alpha_dpm: np.ndarray
    gap_fraction: np.ndarray
    summary: dict
    pdf: dict = dataclasses.field(default_factory=dict)


def schedule(cfg, info, dt):
    """(settle steps, steps per frame, frames) of a run at time step dt [s]."""
    sh = cfg["shear"]
    n_settle = int(round(sh["settle"] / dt)) if sh["settle"] > 0 else 0
    n_steps = int(np.ceil(sh["distance"] * info["d_mean"] / sh["velocity"] / dt))
    every = max(1, n_steps // sh["frames"])
    return n_settle, every, n_steps // every


def hold(state):
    """The state with every wall's X velocity zero (the driven half held); returns
    (state, X velocities to give back with :func:`release`)."""
    import dataclasses as dc
    W = state.walls
    return dc.replace(state, walls=dc.replace(W, velocity=W.velocity.at[..., 0].set(0.0))), \
        W.velocity[..., 0]


def release(state, vx):
    import dataclasses as dc
    W = state.walls
    return dc.replace(state, walls=dc.replace(W, velocity=W.velocity.at[..., 0].set(vx)))


def set_load(state, info, sigma):
    """The state with the lid's applied force giving σ [Pa] at the lid: F = σ S − m_lid g."""
    import dataclasses as dc
    g = info.get("g", 9.81)
    F = sigma * info["section"] - info["m_lid"] * g
    if not F > 0:
        raise ValueError(f"shear.sigma = {sigma} Pa is below the lid's own weight "
                         f"({info['m_lid'] * g / info['section']:.3g} Pa)")
    W = state.walls
    return dc.replace(state, walls=dc.replace(W, drive=W.drive.at[..., info["lid"], 1, 0].set(-F)))


def inertial_number(velocity, h, d_mean, density, sigma, mass_factor=1.0):
    """I = γ̇ ⟨D⟩ √(κ_m ρ_s / σ) with γ̇ = v / h (h the sample height) [–]; κ_m enters as the
    inertia is κ_m times the true one (§2.3.6.3). I ≲ 1e-3 is quasi-static."""
    return velocity / h * d_mean * np.sqrt(mass_factor * density / sigma)


def shear(sim, info, cfg, progress=True) -> ShearResult:
    """Settle under the normal load, then shear; returns the :class:`ShearResult`."""
    from .. import analysis

    sh = cfg["shear"]
    dt = float(sim.params.dt)
    n_settle, every, n_frames = schedule(cfg, info, dt)
    d_mean, S = info["d_mean"], info["section"]
    if n_settle:  # rest under the load with the driven half held
        sim.state, vx = hold(sim.state)
        sim.run(n_settle, every=n_settle, fields=("t",), progress=False)
        sim.state = release(sim.state, vx)
    alpha0 = analysis.principal_direction(analysis.fabric_tensor(sim.state, sim.model))
    x0 = float(np.asarray(sim.state.walls.point)[info["driven"], 0])
    y0 = float(np.asarray(sim.state.walls.point)[info["lid"], 1])
    floor = float(np.asarray(sim.state.walls.point)[info["floor"], 1])
    upper_driven = info["driven"] == info["upper"]
    rows = []
    V_list = getattr(sim, "list_bridge_volume", None)
    V_seen = 0.0
    with progress_bar(progress, n_frames * every,
                      desc=f"shear sigma={sh['sigma']:g} Pa w={cfg['liquid']['w']:g}") as bar:
        for _ in range(n_frames):
            sim.run(every, every=every, fields=("t",), progress=False)
            st = sim.state
            wp = np.asarray(st.walls.point)
            wf = np.asarray(st.wall_force)
            cls = analysis.interaction_classes(st, sim.model)
            h = wp[info["lid"], 1] - floor
            # τ > 0: the grains drag the fixed upper half along +X (lower driven) or hold
            # the driven upper half back (−X force on it)
            T = wf[info["upper"], 0]
            rows.append((wp[info["driven"], 0] - x0, -T / S if upper_driven else T / S,
                         wf[info["lid"], 1] / S, wp[info["lid"], 1] - y0,
                         info["V_s"] / (S * h), analysis.liquid_coordination(st),
                         analysis.cohesion_index(st), cls.z_c_plus, cls.z_c_minus, cls.z_minus,
                         analysis.principal_direction(analysis.fabric_tensor(st, sim.model)),
                         analysis.gap_bridge_fraction(st, sim.model)))
            if V_list is not None:
                V_seen = max(V_seen, float(np.max(np.where(np.asarray(st.pair["bonded"]) > 0,
                                                           np.asarray(st.pair["V"]), 0.0))))
            bar.update(every)
            bar.set_postfix(dl_D=f"{rows[-1][0] / d_mean:.2f}", tau=f"{rows[-1][1]:.1f}")
    a = np.array(rows, float)
    dl, tau = a[:, 0], a[:, 1]
    steady = dl >= sh["window"] * d_mean
    if steady.sum() < 2:
        raise ValueError(f"shear.window = {sh['window']} mean diameters leaves fewer than 2 "
                         f"frames in the steady window (distance {sh['distance']})")
    st_tau = analysis.steady_mean(tau[steady])
    h = float(np.asarray(sim.state.walls.point)[info["lid"], 1] - floor)
    I = inertial_number(sh["velocity"], h, d_mean, cfg["sample"]["density"], sh["sigma"],
                        cfg["contact"]["mass_factor"])
    above = info["solid_mass"] * info.get("g", 9.81) / S * (h - (info["y_shear"] - floor)) / h
    pdf = analysis.force_pdf(sim.state, bins=40, normalize="compressive")
    fit = analysis.fit_force_pdf(sim.state)
    gap = a[steady, 11]
    summary = dict(
        sigma=sh["sigma"], w=cfg["liquid"]["w"], tau_steady=float(tau[steady].mean()),
        tau_std=float(tau[steady].std()), tau_sem=float(tau[steady].std()
                                                        / np.sqrt(steady.sum())),
        tau_scatter=st_tau.scatter, tau_se_blocks=st_tau.se,
        sigma_measured=float(a[steady, 2].mean()), dh_final=float(a[-1, 3]),
        phi_final=float(a[-1, 4]), Z_L=float(a[steady, 5].mean()), Z_L_initial=float(a[0, 5]),
        eta=float(a[steady, 6].mean()), z_c_plus=float(a[steady, 7].mean()),
        z_c_minus=float(a[steady, 8].mean()), z_minus=float(a[steady, 9].mean()),
        alpha_before_shear=float(alpha0), alpha_initial=float(a[0, 10]),
        alpha_steady=float(a[steady, 10].mean()),
        gap_fraction=float(np.nanmean(gap)) if np.isfinite(gap).any() else float("nan"),
        pdf_alpha=fit.alpha, pdf_beta=fit.beta, pdf_gamma=fit.gamma, pdf_f_max=fit.f_max,
        velocity=sh["velocity"], inertial_number=float(I), sigma_weight=float(above),
        d_mean=d_mean, steps=int(n_frames * every), dt=dt, engine=sim.engine_used(),
        tau_peak=float(tau.max()))
    if V_list is not None:
        summary.update(list_bridge_volume=V_list, bridge_volume_over_range=V_seen / V_list)
        if V_seen > V_list:
            import warnings
            warnings.warn(f"a bridge of {V_seen:.3g} m^3 exceeded the list range's volume "
                          f"{V_list:.3g} m^3 (liquid.list_volume = "
                          f"{cfg['liquid']['list_volume']:g}): such a bridge breaks at the "
                          f"list range; set liquid.list_volume larger or 0", RuntimeWarning,
                          stacklevel=2)
    return ShearResult(*(a[:, k] for k in range(a.shape[1])), summary=summary,
                       pdf=dict(pdf, fit=fit))


def run_shear(cfg, tex, build_fn=None, progress=True):
    """Build (``build_fn(cfg, tex)``, default :func:`build`) and shear one run; with
    ``shear.half_velocity_check``, the same run again at half the shear velocity on the same
    texture: the summary then gives ``tau_steady_half_v``, ``tau_change`` = |τ(v) − τ(v/2)|
    [Pa], ``tau_scatter`` (the larger window-to-window scatter of the two runs, see
    :func:`dem_jax.analysis.steady_mean`) and ``quasi_static`` = change < scatter.
    Returns (sim, res)."""
    if build_fn is None:
        def build_fn(c, t):  # the scene's own run: the list range of liquid.list_volume
            return build(c, t, tight_list=True)
    sim, info = build_fn(cfg, tex)
    res = shear(sim, info, cfg, progress=progress)
    if cfg["shear"]["half_velocity_check"]:
        slow = json.loads(json.dumps(cfg))
        slow["shear"]["velocity"] = 0.5 * cfg["shear"]["velocity"]
        sim2, info2 = build_fn(slow, tex)
        r2 = shear(sim2, info2, slow, progress=progress)
        s1, s2 = res.summary, r2.summary
        change = abs(s1["tau_steady"] - s2["tau_steady"])
        scatter = max(s1["tau_scatter"], s2["tau_scatter"])
        s1.update(tau_steady_half_v=s2["tau_steady"], tau_scatter_half_v=s2["tau_scatter"],
                  inertial_number_half_v=s2["inertial_number"], tau_change=change,
                  tau_scatter_max=scatter, quasi_static=bool(change < scatter),
                  steps_half_v=s2["steps"])
    return sim, res


def run_config(cfg, out, progress=True, tex=None, build_fn=None) -> dict:
    """One shear run of a validated scene config into ``out``; returns its summary.
    ``tex``/``build_fn``: a texture and build function of a scene built on this one."""
    progress = progress and cfg["output"]["progress"]
    t0 = time.perf_counter()
    if tex is None:
        tex = prepare_texture(cfg, cache_dir=os.path.dirname(os.path.abspath(out)),
                              progress=progress)
    sim, res = run_shear(cfg, tex, build_fn, progress=progress)
    wall = time.perf_counter() - t0
    n_steps = res.summary["steps"] + res.summary.get("steps_half_v", 0)
    res.summary.update(wall_s=wall, n=int(sim.state.particles.n),
                       particle_steps_per_s=sim.state.particles.n * n_steps / max(wall, 1e-9),
                       texture_phi=tex["phi"], texture_s=float(tex.get("time_s", 0.0)))
    write_run(cfg, sim, res, out)
    return res.summary


def write_run(cfg, sim, res: ShearResult, out):
    """``shear.h5`` (the :data:`SERIES` against δℓ and δℓ/⟨D⟩, units as attributes, the
    summary and config as file attributes, the final force PDF in group ``force_pdf``),
    ``final.vtu`` and ``shear.png`` as the output table asks."""
    from .. import io as dio
    import h5py
    os.makedirs(out, exist_ok=True)
    with h5py.File(os.path.join(out, "shear.h5"), "w") as f:
        for name, (unit, doc) in SERIES.items():
            f.create_dataset(name, data=getattr(res, name))
            f[name].attrs["unit"] = unit
            f[name].attrs["doc"] = doc
        f.create_dataset("dl_over_D", data=res.dl / res.summary["d_mean"])
        f["dl_over_D"].attrs["unit"] = "-"
        for k, v in res.summary.items():
            f.attrs[k] = v
        f.attrs["config"] = json.dumps(cfg)
        g = f.create_group("force_pdf")
        g.attrs["normalisation"] = "F_n / <F_n^+> (mean compressive normal force)"
        for cls in ("compressive", "tensile"):
            pd = res.pdf.get(cls)
            if pd is not None:
                g.create_dataset(f"{cls}_centres", data=pd.centres)
                g.create_dataset(f"{cls}_density", data=pd.density)
                g.attrs[f"{cls}_count"] = pd.count
        fit = res.pdf.get("fit")
        if fit is not None:
            for k, v in dataclasses.asdict(fit).items():
                g.attrs[k] = v
    if cfg["output"]["vtu"]:
        P = sim.state.particles
        dio.write_vtu(os.path.join(out, "final"), np.asarray(P.x), np.asarray(P.radius),
                      point_data={"v": np.asarray(P.v)})
    if cfg["output"]["plots"]:
        plot_run(res, os.path.join(out, "shear.png"))


def plot_run(res: ShearResult, path):
    """τ, Δh and α_DPM against δℓ/⟨D⟩ (figs. 3.13, 3.15, 3.17, 3.35) and the final
    normal-force PDF (fig. 3.34)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = res.summary["d_mean"]
    fig, ax = plt.subplots(1, 4, figsize=(15, 3.5))
    ax[0].plot(res.dl / d, res.tau)
    ax[0].axhline(res.summary["tau_steady"], ls="--", c="k", lw=0.8)
    ax[0].set(xlabel="δℓ / ⟨D⟩", ylabel="τ [Pa]",
              title=f"σ = {res.summary['sigma']:g} Pa, w = {res.summary['w']:g}")
    ax[1].plot(res.dl / d, res.dh * 1e3)
    ax[1].set(xlabel="δℓ / ⟨D⟩", ylabel="Δh [mm]")
    ax[2].plot(res.dl / d, res.alpha_dpm)
    ax[2].set(xlabel="δℓ / ⟨D⟩", ylabel="α_DPM [°]", ylim=(0, 180))
    for cls in ("tensile", "compressive"):
        pd = res.pdf.get(cls)
        if pd is not None and pd.count:
            ax[3].semilogy(pd.centres, np.where(pd.density > 0, pd.density, np.nan), ".-",
                           label=cls)
    ax[3].set(xlabel="F_n / ⟨F_n^+⟩", ylabel="P (per class)", title="final force PDF")
    ax[3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def propagated_se(sigma, tau_se):
    """Standard errors of (c, tan φ) of the unweighted least-squares line τ = c + σ tan φ
    propagated from the standard errors ``tau_se`` [Pa] of each steady τ (independent):
    with few points nearly on a line the residual-based errors of
    :func:`dem_jax.analysis.mohr_coulomb_fit` understate the uncertainty."""
    sigma, tau_se = np.asarray(sigma, float), np.asarray(tau_se, float)
    A = np.linalg.pinv(np.stack([np.ones_like(sigma), sigma], 1))
    cov = A @ np.diag(tau_se**2) @ A.T
    return float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))


def locus(runs) -> dict:
    """The yield locus of ``runs`` (result dicts with ``sigma``, ``sigma_weight``,
    ``tau_steady``, ``tau_se_blocks``): the Mohr–Coulomb fit of the steady τ against the
    normal stress on the shear plane σ_p = σ + σ_weight [Pa] (eq. 3.12; ``c``, ``c_se``,
    ``tan_phi``, ``tan_phi_se``, ``phi_deg``, and ``c_se_tau``, ``tan_phi_se_tau``
    propagated from the τ windows) and against the lid's σ alone (``c_lid``, ``c_lid_se``,
    ``tan_phi_lid``), beside the points (``sigma``, ``sigma_lid``, ``sigma_weight``,
    ``tau``). Without two distinct lid stresses only the points are returned."""
    from .. import analysis
    sig_lid = np.array([r["sigma"] for r in runs], float)
    weight = np.array([r.get("sigma_weight", 0.0) for r in runs], float)
    sig = sig_lid + weight
    tau = np.array([r["tau_steady"] for r in runs], float)
    out = dict(sigma=sig.tolist(), sigma_lid=sig_lid.tolist(), sigma_weight=weight.tolist(),
               tau=tau.tolist())
    if len(set(sig_lid.tolist())) < 2:  # a locus needs two applied stresses
        return out
    fit = analysis.mohr_coulomb_fit(sig, tau)
    lid = analysis.mohr_coulomb_fit(sig_lid, tau)
    c_se_tau, t_se_tau = propagated_se(sig, [r.get("tau_se_blocks", np.nan) for r in runs])
    out.update(c=fit.c, c_se=fit.c_se, tan_phi=fit.tan_phi, tan_phi_se=fit.tan_phi_se,
               phi_deg=fit.phi_deg, c_se_tau=c_se_tau, tan_phi_se_tau=t_se_tau,
               c_lid=lid.c, c_lid_se=lid.c_se, tan_phi_lid=lid.tan_phi)
    return out


def summarize(cfg, results, out) -> dict:
    """Yield loci of a campaign: per water content the Mohr–Coulomb fit of the steady τ
    against the normal stress on the shear plane σ_p = σ + σ_weight (the lid's σ plus the
    weight of the grains above the plane, as eq. 3.12; ``c``, ``tan_phi``) and against the
    lid's σ alone (``c_lid``, ``tan_phi_lid``) (:func:`dem_jax.analysis.mohr_coulomb_fit`),
    c(w), tan φ(w), and the theoretical
    cohesion c_th (eq. 3.27) from each w's measured Z_L (the mean over its runs), the texture's
    compacity, its fitted tan φ and the sample's ⟨D⟩ and s (eq. 3.26). Writes
    ``yield_loci.json``, ``yield_loci.csv`` and, with ``output.plots``, ``yield_loci.png``."""
    from .. import analysis, prepare
    ws = sorted({r["w"] for r in results})
    psd = prepare.PRESETS[cfg["sample"]["psd"]]
    s = float(analysis.size_factor(psd))
    rows = []
    for w in ws:
        rs = [r for r in results if r["w"] == w]
        row = dict(w=w, n=len(rs), **locus(rs),
                   Z_L=float(np.mean([r["Z_L"] for r in rs])),
                   eta=float(np.mean([r["eta"] for r in rs])),
                   inertial_number=float(np.max([r["inertial_number"] for r in rs])))
        if "c" in row:
            d_mean = float(np.mean([r["d_mean"] for r in rs]))
            phi_s = float(np.mean([r.get("texture_phi", cfg["sample"]["phi"]) for r in rs]))
            row["c_th"] = float(analysis.theoretical_cohesion(
                analysis.KAPPA_WATER, phi_s, row["Z_L"], max(row["tan_phi"], 0.0), d_mean, s))
        rows.append(row)
    summary = dict(s=s, loci=rows)
    with open(os.path.join(out, "yield_loci.json"), "w") as f:
        json.dump(summary, f, indent=1)
    with open(os.path.join(out, "yield_loci.csv"), "w") as f:
        f.write("w,c_Pa,c_se_Pa,tan_phi,tan_phi_se,c_se_tau_Pa,tan_phi_se_tau,Z_L,c_th_Pa,eta,"
                "c_lid_Pa,tan_phi_lid\n")
        for r in rows:
            f.write(",".join(f"{r.get(k, float('nan')):.6g}" for k in
                             ("w", "c", "c_se", "tan_phi", "tan_phi_se", "c_se_tau",
                              "tan_phi_se_tau", "Z_L", "c_th", "eta", "c_lid", "tan_phi_lid"))
                    + "\n")
    if cfg["output"]["plots"]:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
        for r in rows:
            ax[0].plot(r["sigma"], r["tau"], "o", label=f"w = {r['w']:g}")
            if "c" in r:
                sg = np.linspace(0, max(r["sigma"]) * 1.1, 10)
                ax[0].plot(sg, r["c"] + r["tan_phi"] * sg, "-", lw=0.8,
                           c=ax[0].lines[-1].get_color())
        ax[0].set(xlabel="σ on the shear plane (lid + weight above) [Pa]",
                  ylabel="steady τ [Pa]", title="yield loci")
        ax[0].legend(fontsize=7)
        fitted = [r for r in rows if "c" in r]
        if fitted:
            ax[1].errorbar([100 * r["w"] for r in fitted], [r["c"] for r in fitted],
                           [r["c_se"] for r in fitted], fmt="o-", label="c (fit)")
            ax[1].plot([100 * r["w"] for r in fitted], [r["c_th"] for r in fitted], "s--",
                       label="c_th (eq. 3.27)")
            ax[1].legend(fontsize=7)
        ax[1].set(xlabel="w [%]", ylabel="c [Pa]", title="cohesion")
        fig.tight_layout()
        fig.savefig(os.path.join(out, "yield_loci.png"), dpi=110)
        plt.close(fig)
        plot_curves(results, out, os.path.join(out, "shear_curves.png"))
    return summary


def plot_curves(results, out, path):
    """τ(δℓ) and Δh(δℓ) of every run of a campaign (read from ``out/<run>/shear.h5``), one
    column per σ, one line per w; δℓ in mean diameters. Runs without a series are skipped."""
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sigmas = sorted({r["sigma"] for r in results})
    ws = sorted({r["w"] for r in results})
    fig, ax = plt.subplots(2, len(sigmas), figsize=(4.2 * len(sigmas), 6), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for r in results:
        h5 = os.path.join(out, str(r.get("run", "")), "shear.h5")
        if not os.path.exists(h5):
            continue
        with h5py.File(h5, "r") as f:
            x, tau, dh = f["dl_over_D"][:], f["tau"][:], f["dh"][:]
        j = sigmas.index(r["sigma"])
        col = cmap(ws.index(r["w"]) / max(len(ws) - 1, 1))
        ax[0, j].plot(x, tau, c=col, lw=1, label=f"w = {100 * r['w']:g} %")
        ax[1, j].plot(x, dh * 1e3, c=col, lw=1)
    for j, sg in enumerate(sigmas):
        ax[0, j].set(title=f"σ = {sg:g} Pa", ylabel="τ [Pa]")
        ax[1, j].set(xlabel="δℓ / ⟨D⟩", ylabel="Δh [mm]")
    if ax[0, 0].lines:
        ax[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
