"""Unconfined (simple) compression of a wet cylindrical sample (thesis §4.1, tables 4.1 and
4.2, fig. 4.3–4.10): a cylinder of grains held by capillary bridges alone, compressed by a
top wall at constant velocity; the compressive strength σ_rupt is the peak of
σ(t) = F_top / S_0 (S_0 the initial circular section).

Set-up (``../shared/scenes.md`` D; every choice the thesis leaves open is a key of the scene
file, with the default stated here):

1. *Texture* (§4.1.2.1): ``sample.n`` grains of table 4.1 on a lattice in a cylinder of
   diameter ``cell.diameter`` fall under gravity without cohesion (table 4.2 contact
   parameters), then a top wall loaded by ``sample.preload`` [Pa] presses them
   (:func:`dem_jax.prepare.prepare_sample`). The thesis reaches φ ≈ 0.62 by the load alone;
   here, should the load leave φ below ``sample.phi``, μ is lowered towards
   ``sample.mu_min`` until φ = ``sample.phi`` (eq. 3.7) and restored. The texture is dry and
   the same for every water content and liquid model of a campaign (cached next to the runs).
2. *Removal and wetting* (the same instant, t = 0): the compression Simulation is built on
   the texture (positions and velocities) with the floor and the top wall only — the
   cylinder is absent, which removes it — and with capillary cohesion: the water content w
   (eq. 3.10) is distributed among the pairs within the rupture distance (eqs. 2.11,
   3.2–3.3) by the liquid model ``liquid.model`` (the five of §3.1.3), a fraction
   ``liquid.bridge_density`` of them bonded, spread homogeneously (fig. 4.10).
3. *Compression*: the top wall stays where the pre-load left it for ``compression.settle``
   [s] (default 0: it moves at once; the sample's sag of ≈ 0.1 mm under gravity then shows
   as an initial σ ≈ 0 stretch), then moves down at ``compression.velocity`` [m/s] for
   ``compression.duration`` [s] (1 mm/s for 2 s). Recorded per frame: t, the wall
   displacement δ [m], the axial strain δ/h_0, σ = F_y/S_0 [Pa] (F_y the force of the grains
   on the top wall), Z_L and η (eq. 3.9).

Outputs: ``compression.h5`` (the series and the final-state profiles), ``final.vtu`` (the
grains with their displacement since t = 0 and an immobile flag), ``compression.png``
(σ(t), the polar diagrams of fig. 4.5, the barrel profile and the mobility map of
fig. 4.7). The summary gives σ_rupt, the strain at the peak, the counts of tensile and
compressive forces, the bulge of the barrel and the immobile fraction and cone height.

A dry sample (w = 0) has no strength (the thesis sets σ_rupt = 0): it is run (it collapses),
its σ_rupt is reported as measured, and its run is shared by every liquid model of a
campaign (cached next to the runs: the liquid keys do not enter a dry run).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time

import numpy as np

from ..config import Key, cache_key, load_texture, output_keys, progress_bar, save_texture

SCHEMA = {
    "sample": {
        "n": Key(int, 8000, "number of grains (§4.1.2.1: 8000)", lo=10),
        "psd": Key(str, "table_4_1", "size distribution preset",
                   choices=("table_4_1", "table_3_3")),
        "density": Key(float, 2500.0, "grain density ρ_s* (table 4.2)", "kg/m^3", lo=0,
                       open_lo=True),
        "phi": Key(float, 0.62, "target compacity of the texture (eq. 3.7, §4.1.2.1)", lo=0.3,
                   hi=0.74),
        "preload": Key(float, 2e3, "top-wall pressure of the preparation (§4.1.2.1)", "Pa",
                       lo=0, open_lo=True),
        "mu_min": Key(float, 0.0, "lowest grain-grain μ of the compaction, if needed", lo=0),
        "deposit_time": Key(float, 0.4, "longest gravity deposition", "s", lo=0, open_lo=True),
        "hold_time": Key(float, 0.05, "hold of the pre-load at the end of the preparation", "s",
                         lo=0, open_lo=True),
        "seed": Key(int, 0, "seed of sizes, placement and bridge selection", lo=0),
    },
    "cell": {
        "diameter": Key(float, 25e-3, "inner diameter of the mould (§4.1.2.1)", "m", lo=0,
                        open_lo=True),
    },
    "contact": {  # table 4.2
        "K_n": Key(float, 1e3, "normal stiffness (grains and walls)", "N/m", lo=0, open_lo=True),
        "alpha_n": Key(float, 0.5, "damping ratio (eq. 2.57)", lo=0, hi=1, open_hi=True),
        "mu": Key(float, 0.2, "grain-grain friction", lo=0),
        "mu_wall": Key(float, 0.3, "grain-wall friction", lo=0),
        "K_t": Key(float, 1e3, "regularized Coulomb viscosity (eq. 2.16)", "N.s/m", lo=0,
                   open_lo=True),
        "dt": Key(float, 1e-6, "time step (0: dt_fraction x critical)", "s", lo=0),
        "dt_fraction": Key(float, 0.05, "dt / critical time step when dt = 0", lo=0, hi=0.2,
                           open_lo=True),
        "mass_factor": Key(float, 1.0, "inertia factor kappa_m (weight unscaled)", lo=1),
    },
    "liquid": {
        "w": Key(float, 0.02, "water content (eq. 3.10)", "-", lo=0, hi=0.2),
        "model": Key(str, "RAY", "liquid distribution model (§3.1.3)",
                     choices=("RAY", "RES+", "RES0", "GRAV1", "GRAVn")),
        "gamma": Key(float, 0.073, "surface tension γ_L", "N/m", lo=0, open_lo=True),
        "theta": Key(float, 0.0, "contact angle", "rad", lo=0, hi=1.5707963267948966),
        "bridge_density": Key(float, 1.0, "fraction of eligible pairs bonded (fig. 4.10: 0.5)",
                              lo=0, hi=1, open_lo=True),
        "V_max": Key(float, 1.0, "GRAVn largest bridge, in units of the liquid per grain V_l/N",
                     lo=0, open_lo=True),
    },
    "compression": {
        "velocity": Key(float, 1e-3, "top-wall velocity, downwards", "m/s", lo=0, open_lo=True),
        "duration": Key(float, 2.0, "compression time", "s", lo=0, open_lo=True),
        "settle": Key(float, 0.0, "rest after the removal before the wall moves", "s", lo=0),
        "frames": Key(int, 200, "recorded frames", lo=2),
        "immobile": Key(float, 0.1, "immobile: displacement below this many mean diameters",
                        lo=0, open_lo=True),
        "slice": Key(float, 4.0, "thickness of the vertical slice of the polar diagrams, in "
                                 "mean diameters (0: all pairs)", lo=0),
        "bins": Key(int, 18, "angular bins of the polar diagrams over 180°", lo=2),
    },
    "output": output_keys(),
}

G = 9.81  # m/s² (table 4.2 rounds it to 9.8; the library's default gravity)


def laws(wet: bool):
    """Linear contact, viscous damping, regularized Coulomb friction (table 4.2: K_t in
    N·s/m) and, wet, Soulié bridges with volumes managed by a liquid model."""
    from ..laws.model import Damping, InteractionModel
    return InteractionModel("linear", Damping(), tangential="coulomb",
                            cohesion="capillary_liquid" if wet else None)


def _species(k):
    return dict(K_n=k["K_n"], alpha_n=k["alpha_n"], mu=k["mu"], K_t=k["K_t"])


def prepare_texture(cfg, cache_dir=None, progress=True) -> dict:
    """The dry pre-loaded texture of step 1: dict(x, v, R, floor, lid, radius [m], phi,
    time_s), cached in ``cache_dir`` (an .npz keyed by the sample, cell and contact tables)."""
    from .. import prepare
    path = None
    if cache_dir is not None:
        key = cache_key(cfg, ("sample", "cell", "contact"))
        path = os.path.join(cache_dir, f"texture_{key}.npz")
        tex = load_texture(path)
        if tex is not None:
            return tex
    s, c, k = cfg["sample"], cfg["cell"], cfg["contact"]
    Rc = 0.5 * c["diameter"]
    t0 = time.perf_counter()
    smp = prepare.prepare_sample(
        s["n"], s["psd"], prepare.Cylinder(radius=Rc), s["phi"],
        load=s["preload"] * np.pi * Rc**2, density=s["density"], laws=laws(False),
        species=_species(k), wall_params=dict(mu=k["mu_wall"]), dt=k["dt"] or None,
        dt_fraction=k["dt_fraction"], mass_factor=k["mass_factor"], seed=s["seed"],
        deposit_time=s["deposit_time"], compaction=dict(mu_min=min(s["mu_min"], k["mu"]),
                                                       hold_time=s["hold_time"]),
        progress=progress)
    st = smp.sim.state
    lid = smp.compaction.lid
    tex = dict(x=np.asarray(st.particles.x, float), v=np.asarray(st.particles.v, float),
               R=np.asarray(st.particles.radius, float), floor=float(smp.region.floor),
               lid=float(np.asarray(st.walls.point)[lid, 1]), radius=Rc,
               phi=float(smp.phi_held), time_s=time.perf_counter() - t0)
    save_texture(path, tex)
    return tex


FLOOR, TOP = 0, 1


def build(cfg, tex):
    """The compression Simulation on texture ``tex`` (step 2: the cylinder removed, the
    liquid on) and its geometry: (sim, info), info = dict(floor, top (wall indices),
    section S_0 [m²], h0 [m], d_mean [m], V_l [m³])."""
    from .. import drivers, liquid as dliq
    from ..simulation import Simulation
    from ..space import free
    from ..state import make_particles, plane_walls

    s, k, lq, cp = cfg["sample"], cfg["contact"], cfg["liquid"], cfg["compression"]
    dtype = np.dtype(cfg["output"]["precision"])  # float64 needs jax x64 enabled
    x, R = np.asarray(tex["x"], dtype), np.asarray(tex["R"], dtype)
    Rc, floor, top = tex["radius"], tex["floor"], tex["lid"]
    walls = plane_walls([[0.0, floor, 0.0], [0.0, top, 0.0]],
                        [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    walls = drivers.drive(walls, FLOOR, x="fixed", y="fixed", z="fixed")
    walls = drivers.drive(walls, TOP, x="fixed", z="fixed",
                          y=drivers.after(-cp["velocity"], cp["settle"]))
    v = tex.get("v")
    P = make_particles(x, R, density=s["density"],
                       velocity=None if v is None else np.asarray(v, dtype), dtype=dtype)
    wet = lq["w"] > 0
    species = _species(k)
    kw = {}
    V_l = 0.0
    if wet:
        V_l = float(dliq.volume_from_water_content(lq["w"], float(np.sum(np.asarray(P.mass)))))
        V_max = lq["V_max"] * V_l / len(R) if lq["model"] == "GRAVn" else None
        kw = dict(liquid=dliq.Liquid(lq["model"], V_max=V_max), water_content=lq["w"],
                  bridge_density=lq["bridge_density"], seed=s["seed"])
        species.update(theta=lq["theta"], gamma=lq["gamma"], D_form=0.0)
    # room for the barrel, or for a dry sample spreading on the floor
    span = 2.0 * Rc + 4.0 * R.max()
    space = free((-span, floor - 2 * R.max(), -span), (span, top + 4 * R.max(), span))
    sim = Simulation.create(P, laws=laws(wet), species=species, walls=walls,
                            wall_params=dict(mu=k["mu_wall"]), dt=k["dt"] or None,
                            dt_fraction=k["dt_fraction"], mass_factor=k["mass_factor"],
                            space=space, engine=cfg["output"]["engine"], **kw)
    info = dict(floor=FLOOR, top=TOP, section=float(np.pi * Rc**2), h0=float(top - floor),
                y_floor=float(floor), radius=float(Rc), d_mean=2.0 * float(np.mean(R)), V_l=V_l)
    return sim, info


# --- analyses of the final state ----------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PolarDiagram:
    """Frequency of force directions in a vertical section (fig. 4.5).

    edges: (bins + 1,) angle bin edges [rad] over [0, π) (0: along the plane's first axis,
    π/2: along its second, the vertical); compressive, tensile: (bins,) counts of the pairs
    with F_n > 0 (contacts) and F_n < 0 (capillary bridges, across a gap or in contact) by
    the direction of their branch vector projected on the plane; n_compressive, n_tensile:
    their totals."""

    edges: np.ndarray
    compressive: np.ndarray
    tensile: np.ndarray

    @property
    def n_compressive(self) -> int:
        return int(self.compressive.sum())

    @property
    def n_tensile(self) -> int:
        return int(self.tensile.sum())

    @property
    def centers(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    def vertical_fraction(self, which="compressive", within=np.pi / 4) -> float:
        """Fraction of the ``which`` forces whose direction is within ``within`` [rad] of the
        vertical (π/4: the half of the angles nearer the vertical)."""
        c = getattr(self, which)
        near = np.abs(self.centers - np.pi / 2) < within
        return float(c[near].sum() / max(c.sum(), 1))


def force_directions(state, plane=(0, 1), slab=None, bins=18) -> PolarDiagram:
    """Polar diagram of the directions of compressive and tensile forces (fig. 4.5).

    ``state``: a SimState, or a mapping with ``x`` (N, dim) [m], ``radius`` (N,) [m],
    ``pair_idx`` (2, C) (padding N) and ``pair_F_n`` (C,) [N] (> 0 repulsive).
    Each listed pair with F_n ≠ 0 counts once, by the angle α = atan2(ℓ_b, ℓ_a) mod π of its
    branch vector ℓ = x_i − x_j in ``plane`` = (a, b) (default X–Y, Y vertical); ``slab``
    = (center, thickness) [m] keeps the pairs whose midpoint lies within thickness/2 of
    center along the third axis (3D; the thesis's slice ~4⟨D⟩ thick), None keeps all."""
    if isinstance(state, dict):
        x, R = np.asarray(state["x"], float), np.asarray(state["radius"], float)
        idx, F_n = np.asarray(state["pair_idx"]), np.asarray(state["pair_F_n"], float)
    else:
        x, R = np.asarray(state.particles.x, float), np.asarray(state.particles.radius, float)
        idx, F_n = np.asarray(state.nbrs.idx), np.asarray(state.pair_out["F_n"], float)
    N, dim = x.shape
    a, b = (int(p) for p in plane)
    if a == b or not (0 <= a < dim and 0 <= b < dim):
        raise ValueError(f"plane must be two distinct axes in [0, {dim - 1}], got {plane}")
    bins = int(bins)
    if bins < 2:
        raise ValueError(f"bins must be >= 2, got {bins}")
    col = np.nonzero(idx[0] < N)[0]
    i, j, F = idx[0][col], idx[1][col], F_n[col]
    keep = F != 0
    if slab is not None:
        if dim != 3:
            raise ValueError("slab needs 3D grains (the slice is along the third axis)")
        c, t = (float(v) for v in slab)
        if not t > 0:
            raise ValueError(f"slab thickness must be > 0 (m), got {t}")
        ax = 3 - a - b
        keep &= np.abs(0.5 * (x[i, ax] + x[j, ax]) - c) <= 0.5 * t
    ell = x[i] - x[j]
    alpha = np.mod(np.arctan2(ell[:, b], ell[:, a]), np.pi)
    edges = np.linspace(0.0, np.pi, bins + 1)
    hist = lambda m: np.histogram(alpha[keep & m], edges)[0]
    return PolarDiagram(edges, hist(F > 0), hist(F < 0))


@dataclasses.dataclass(frozen=True)
class BarrelProfile:
    """Outer radius of the sample against height (fig. 4.7a): y [m] (layer centres above
    the floor), radius [m] (the ``quantile`` of ρ_i + R_i over the grains of each layer,
    NaN for an empty layer), bulge = largest radius of the middle half of the height over
    the mean radius of the top and bottom layers (1: a cylinder, > 1: a barrel)."""

    y: np.ndarray
    radius: np.ndarray
    bulge: float


def barrel_profile(x, R, floor, height, axis=(0.0, 0.0), layers=None, quantile=0.95):
    """:class:`BarrelProfile` of grains x (N, 3), R (N,) [m] in ``layers`` horizontal layers
    (default one per mean diameter) from ``floor`` to ``floor + height`` [m], ρ measured
    from the vertical line through (x, z) = ``axis``."""
    x, R = np.asarray(x, float), np.asarray(R, float)
    if not height > 0:
        raise ValueError(f"height must be > 0 (m), got {height}")
    n = max(3, int(round(height / (2 * R.mean())))) if layers is None else int(layers)
    rho = np.hypot(x[:, 0] - axis[0], x[:, 2] - axis[1]) + R
    edges = floor + np.linspace(0.0, height, n + 1)
    k = np.digitize(x[:, 1], edges) - 1
    rad = np.array([np.quantile(rho[k == m], quantile) if np.any(k == m) else np.nan
                    for m in range(n)])
    mid = rad[n // 4: n - n // 4]
    ends = np.nanmean([rad[0], rad[-1]])
    bulge = float(np.nanmax(mid) / ends) if np.isfinite(ends) and np.any(np.isfinite(mid)) \
        else float("nan")
    return BarrelProfile(0.5 * (edges[1:] + edges[:-1]) - floor, rad, bulge)


def immobile_cone(x0, x1, R, floor, threshold):
    """Grains whose displacement |x1 − x0| stays below ``threshold`` [m] (fig. 4.7b): returns
    (mask (N,), height of the immobile zone above ``floor`` [m] (the 0.9 quantile of the
    immobile grains' tops; 0 if none), its radius at the floor [m] (the 0.9 quantile of
    their ρ + R in the lowest mean diameter; 0 if none))."""
    x0, x1, R = np.asarray(x0, float), np.asarray(x1, float), np.asarray(R, float)
    still = np.linalg.norm(x1 - x0, axis=1) < threshold
    if not still.any():
        return still, 0.0, 0.0
    h = float(np.quantile(x1[still, 1] + R[still] - floor, 0.9))
    low = still & (x1[:, 1] - floor < 2 * R.mean() + R)
    r = float(np.quantile(np.hypot(x1[low, 0], x1[low, 2]) + R[low], 0.9)) if low.any() else 0.0
    return still, h, r


# --- the run --------------------------------------------------------------------------------


@dataclasses.dataclass
class CompressionResult:
    """Time series of one compression (arrays over frames), final-state analyses, summary."""

    t: np.ndarray           # time since the removal [s]
    delta: np.ndarray       # top-wall displacement (downwards > 0) [m]
    strain: np.ndarray      # δ / h_0
    sigma: np.ndarray       # F_y / S_0 [Pa]
    Z_L: np.ndarray         # bridges per grain
    eta: np.ndarray         # cohesion index (eq. 3.9)
    polar: PolarDiagram
    barrel: BarrelProfile
    barrel_initial: BarrelProfile
    immobile: np.ndarray    # (N,) bool
    x0: np.ndarray
    x1: np.ndarray
    summary: dict


def compress(sim, info, cfg, progress=True) -> CompressionResult:
    """Step 3 on the Simulation of :func:`build`; returns the :class:`CompressionResult`."""
    from .. import analysis

    cp = cfg["compression"]
    dt = float(sim.params.dt)
    n_steps = int(np.ceil((cp["settle"] + cp["duration"]) / dt))
    n_frames = cp["frames"]
    every = max(1, int(np.ceil(n_steps / n_frames)))  # the last frame at or after the end
    S, h0, d_mean = info["section"], info["h0"], info["d_mean"]
    P0 = sim.state.particles
    x0 = np.asarray(P0.x, float)
    y0 = float(np.asarray(sim.state.walls.point)[TOP, 1])
    wet = cfg["liquid"]["w"] > 0
    rows = []
    with progress_bar(progress, n_frames * every,
                      desc=f"compression w={cfg['liquid']['w']:g} {cfg['liquid']['model']}") as bar:
        for _ in range(n_frames):
            sim.run(every, every=every, fields=("t",), progress=False)
            st = sim.state
            dlt = y0 - float(np.asarray(st.walls.point)[TOP, 1])
            sig = float(np.asarray(st.wall_force)[TOP, 1]) / S
            rows.append((float(st.t), dlt, dlt / h0, sig,
                         analysis.liquid_coordination(st) if wet else 0.0,
                         analysis.cohesion_index(st) if wet else 0.0))
            bar.update(every)
            bar.set_postfix(strain=f"{rows[-1][2]:.3f}", sigma=f"{sig:.1f}")
    a = np.array(rows, float)
    st = sim.state
    x1 = np.asarray(st.particles.x, float)
    R = np.asarray(st.particles.radius, float)
    floor = info["y_floor"]
    h1 = h0 - a[-1, 1]
    slab = (0.0, cp["slice"] * d_mean) if cp["slice"] > 0 else None
    polar = force_directions(st, slab=slab, bins=cp["bins"])
    polar_all = force_directions(st, bins=cp["bins"])
    barrel = barrel_profile(x1, R, floor, h1)
    barrel0 = barrel_profile(x0, R, floor, h0)
    still, h_cone, r_cone = immobile_cone(x0, x1, R, floor, cp["immobile"] * d_mean)
    k = int(np.argmax(a[:, 3]))
    summary = dict(
        S_t=float((sim.tangential_stability() or [{"S": 0.0}])[0]["S"]),  # stick S
        w=cfg["liquid"]["w"], model=cfg["liquid"]["model"] if wet else "dry",
        bridge_density=cfg["liquid"]["bridge_density"], sigma_rupt=float(a[k, 3]),
        strain_at_peak=float(a[k, 2]), t_peak=float(a[k, 0]), sigma_final=float(a[-1, 3]),
        Z_L_initial=float(a[0, 4]), Z_L_final=float(a[-1, 4]), eta_initial=float(a[0, 5]),
        n_tensile=polar_all.n_tensile, n_compressive=polar_all.n_compressive,
        tensile_horizontal_fraction=1.0 - polar_all.vertical_fraction("tensile"),
        compressive_vertical_fraction=polar_all.vertical_fraction("compressive"),
        bulge=barrel.bulge, bulge_initial=barrel0.bulge,
        immobile_fraction=float(still.mean()), cone_height=h_cone, cone_radius=r_cone,
        h0=h0, section=S, d_mean=d_mean, V_l=info["V_l"], steps=int(n_frames * every), dt=dt,
        engine=sim.engine_used(), precision=str(st.particles.x.dtype))
    return CompressionResult(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], polar,
                             barrel, barrel0, still, x0, x1, summary)


def run_config(cfg, out, progress=True) -> dict:
    """One compression of a validated scene config into ``out``; returns its summary. A dry
    run (w = 0) is shared by the runs that differ in liquid keys only (cached next to the
    runs)."""
    progress = progress and cfg["output"]["progress"]
    parent = os.path.dirname(os.path.abspath(out))
    dry_ref = None
    if cfg["liquid"]["w"] == 0:
        dry_ref = os.path.join(parent, "dry_" + cache_key(cfg, ("sample", "cell", "contact",
                                                          "compression", "output")))
        done = os.path.join(dry_ref, "summary.json")
        if os.path.exists(done):
            os.makedirs(out, exist_ok=True)
            for f in os.listdir(dry_ref):
                shutil.copy2(os.path.join(dry_ref, f), os.path.join(out, f))
            with open(done) as f:
                return json.load(f)
    t0 = time.perf_counter()
    tex = prepare_texture(cfg, cache_dir=parent, progress=progress)
    sim, info = build(cfg, tex)
    t1 = time.perf_counter()
    res = compress(sim, info, cfg, progress=progress)
    wall = time.perf_counter() - t0
    n = int(sim.state.particles.n)
    res.summary.update(wall_s=wall, compression_s=time.perf_counter() - t1, n=n,
                       particle_steps_per_s=n * res.summary["steps"]
                       / max(time.perf_counter() - t1, 1e-9),
                       texture_phi=tex["phi"], texture_s=tex["time_s"])
    write(res, cfg, out, sim)
    if dry_ref is not None:
        os.makedirs(dry_ref, exist_ok=True)
        for f in os.listdir(out):
            if os.path.isfile(os.path.join(out, f)) and f != "result.json":
                shutil.copy2(os.path.join(out, f), os.path.join(dry_ref, f))
        from ..config import _plain
        with open(os.path.join(dry_ref, "summary.json"), "w") as f:
            json.dump(_plain(res.summary), f, indent=1)
    return res.summary


def write(res: CompressionResult, cfg, out, sim):
    """compression.h5, final.vtu and compression.png of a run into ``out``."""
    import h5py
    from .. import io as dio
    os.makedirs(out, exist_ok=True)
    with h5py.File(os.path.join(out, "compression.h5"), "w") as f:
        for name, u in dict(t="s", delta="m", strain="-", sigma="Pa", Z_L="-", eta="-").items():
            f.create_dataset(name, data=getattr(res, name)).attrs["unit"] = u
        g = f.create_group("polar")
        g.create_dataset("edges", data=res.polar.edges).attrs["unit"] = "rad"
        g.create_dataset("compressive", data=res.polar.compressive)
        g.create_dataset("tensile", data=res.polar.tensile)
        for name, b in (("barrel", res.barrel), ("barrel_initial", res.barrel_initial)):
            g = f.create_group(name)
            g.create_dataset("y", data=b.y).attrs["unit"] = "m"
            g.create_dataset("radius", data=b.radius).attrs["unit"] = "m"
            g.attrs["bulge"] = b.bulge
        f.create_dataset("immobile", data=res.immobile)
        for k, v in res.summary.items():
            f.attrs[k] = v
        f.attrs["config"] = json.dumps(cfg)
    if cfg["output"]["vtu"]:
        P = sim.state.particles
        dio.write_vtu(os.path.join(out, "final"), np.asarray(P.x), np.asarray(P.radius),
                      point_data={"v": np.asarray(P.v),
                                  "displacement": np.linalg.norm(res.x1 - res.x0, axis=1),
                                  "immobile": res.immobile.astype(float)})
    if cfg["output"]["plots"]:
        plot_run(res, os.path.join(out, "compression.png"), cfg["compression"]["slice"])


def plot_run(res: CompressionResult, path, slice_d=4.0):
    """σ(t) (fig. 4.6), the polar diagrams (fig. 4.5), the barrel profile (fig. 4.7a) and the
    mobility map of a vertical slice (fig. 4.7b)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    s = res.summary
    fig = plt.figure(figsize=(13, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    ax.plot(res.strain * 100, res.sigma)
    ax.axhline(s["sigma_rupt"], ls="--", c="k", lw=0.8)
    ax.set(xlabel="axial strain δ/h₀ [%]", ylabel="σ [Pa]",
           title=f"w = {100 * s['w']:g} %, {s['model']}, σ_rupt = {s['sigma_rupt']:.0f} Pa")
    pa = fig.add_subplot(1, 4, 2, projection="polar")
    th = np.concatenate([res.polar.centers, res.polar.centers + np.pi])
    width = res.polar.edges[1] - res.polar.edges[0]
    for counts, c, lab in ((res.polar.tensile, "tab:blue", "tensile"),
                           (res.polar.compressive, "tab:red", "compressive")):
        pa.bar(th, np.concatenate([counts, counts]), width=width, color=c, alpha=0.5, label=lab)
    pa.set_title("force directions (X–Y slice)", fontsize=9)
    pa.legend(fontsize=7, loc="lower left")
    ax = fig.add_subplot(1, 4, 3)
    for b, lab in ((res.barrel_initial, "t = 0"), (res.barrel, "end")):
        ax.plot(b.radius * 1e3, b.y * 1e3, "o-", ms=3, label=lab)
    ax.set(xlabel="outer radius [mm]", ylabel="height [mm]", title=f"bulge {s['bulge']:.3f}")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 4, 4)
    d = s["d_mean"]
    sl = np.abs(res.x1[:, 2]) < 0.5 * slice_d * d if slice_d > 0 else np.ones(len(res.x1), bool)
    disp = np.linalg.norm(res.x1 - res.x0, axis=1)
    sc = ax.scatter(res.x1[sl, 0] * 1e3, res.x1[sl, 1] * 1e3, c=disp[sl] / d, s=6,
                    cmap="viridis")
    fig.colorbar(sc, ax=ax, label="displacement / ⟨D⟩")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", aspect="equal",
           title=f"immobile {100 * s['immobile_fraction']:.0f} %")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summarize(cfg, results, out) -> dict:
    """σ_rupt(w) per liquid model and bridge density of a campaign (fig. 4.8–4.10): writes
    ``strength.json``, ``strength.csv`` and, with ``output.plots``, ``strength.png``."""
    rows = sorted(({k: r[k] for k in ("w", "model", "bridge_density", "sigma_rupt",
                                      "strain_at_peak", "Z_L_initial", "n_tensile",
                                      "n_compressive", "bulge", "immobile_fraction", "wall_s",
                                      "particle_steps_per_s", "run") if k in r}
                   for r in results), key=lambda r: (r["model"], r["bridge_density"], r["w"]))
    with open(os.path.join(out, "strength.json"), "w") as f:
        json.dump(dict(runs=rows), f, indent=1)
    with open(os.path.join(out, "strength.csv"), "w") as f:
        f.write("w,model,bridge_density,sigma_rupt_Pa,strain_at_peak,Z_L,n_tensile,"
                "n_compressive,bulge,immobile_fraction,wall_s\n")
        for r in rows:
            f.write(f"{r['w']:g},{r['model']},{r['bridge_density']:g},{r['sigma_rupt']:.6g},"
                    f"{r['strain_at_peak']:.4g},{r['Z_L_initial']:.4g},{r['n_tensile']},"
                    f"{r['n_compressive']},{r['bulge']:.4g},{r['immobile_fraction']:.4g},"
                    f"{r['wall_s']:.1f}\n")
    if cfg["output"]["plots"]:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 3.6))
        dry = [r for r in rows if r["model"] == "dry"]
        for key in sorted({(r["model"], r["bridge_density"]) for r in rows if r["model"] != "dry"}):
            rs = dry[:1] + [r for r in rows if (r["model"], r["bridge_density"]) == key]
            rs.sort(key=lambda r: r["w"])
            ax.plot([100 * r["w"] for r in rs], [r["sigma_rupt"] for r in rs], "o-",
                    label=f"{key[0]}" + ("" if key[1] == 1 else f", density {key[1]:g}"))
        ax.set(xlabel="w [%]", ylabel="σ_rupt [Pa]", title="unconfined compression strength")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, "strength.png"), dpi=110)
        plt.close(fig)
    return dict(runs=rows)
