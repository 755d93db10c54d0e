"""2D hopper discharge and angle of repose (thesis §4.2, tables 4.3–4.4, fig. 4.11–4.23;
``../shared/scenes.md`` E).

Disks lie in the upper compartment of a two-compartment box of width ``box.width``; its
floor is a row of fixed disks with a trap of width ``box.trap`` in the middle, closed by a
door. The door opens, the grains flow into the lower compartment, and when everything is at
rest the two residual slopes beside the trap give the angle of repose (:mod:`dem_jax.heap`).

Set-up (every choice the thesis leaves open is a key, with the default stated here):

1. *Texture* (dry, shared by every run of a campaign with the same sample, box and contact
   tables; cached next to the runs): ``sample.n`` disks of diameters uniform in
   [d_min, d_max] on a square lattice of pitch 1.05 d_max filling the width, released under
   gravity with frictional contact. During the first ``deposit.attraction_steps`` steps
   every pair closer than ``deposit.attraction_range`` attracts with a force F = 2 m̄ s/T²
   (a uniform cohesion, eq. 2.4; m̄ the mean grain mass, T the phase's duration), which
   alone would shift a grain by s = ``deposit.attraction`` × d_min: it breaks the lattice
   order (the thesis: "une force attractive à distance pendant les 100
   premiers pas"). Then dry deposition until the mean speed is below ``deposit.v_rest``.
2. *Grains*: ``sample.mass = 'disk'``: unit-length cylinders (m = ρπR²·1 m, thesis §2.3.6.3;
   table 4.3 runs); 'sphere': m = ρ 4πR³/3, I = 2mR²/5 with 3 degrees of freedom (the
   thesis's capillary runs: "les grains sont considérés sphériques").
3. *Floor*: fixed disks of diameter ``box.floor_d`` from each side wall inwards, leaving a
   clear gap ≥ ``box.trap`` centred; the door is a thin segment just below them, wider
   than the gap by one floor disk each side; it opens by sliding along −X at
   ``flow.open_speed`` (driver ``after``). The side walls (planes) bound both
   compartments; the lower compartment's floor is ``box.lower_height`` below the door.
   The fixed disks are grains (cohesive with the others); walls are never cohesive.
4. *Cohesion* (``cohesion.law``): 'uniform' (table 4.3: F° = ``cohesion.f0`` for
   D_n < D° = ``cohesion.D0``, no hysteresis, eq. 2.4); 'capillary' (table 4.4: Soulié's
   force, eqs. 2.9–2.10, bridges form at contact, D_form = 0, and break at the Lian
   distance (1 + θ/2) V^{1/3}, eq. 2.11: hysteresis). The liquid V_ℓ = w m_s / ρ_ℓ
   (eq. 3.10, m_s the grains' mass) is shared equally among the N_c contacts of the texture:
   every bridge has V_b = V_ℓ / N_c (constant-volume bridges; a re-formed bridge takes V_b
   again). F° = 0 or w = 0 is the dry reference run of its series (the same law, no force).
5. *Run*: the cohesion is switched on and the sample stabilised for ``flow.stabilize`` s
   (door closed; η at rest, fig. 4.15), then the door opens. Frames every ``flow.frame`` s
   record the passed grains Q_c(t) (centres below the door), T_g = Q_c/N_g (eq. 4.1), the
   flux Q = ΔQ_c/Δt [grains/s], ⟨v²⟩ = (1/N_g) Σ v_i·v_i (eq. 4.2) and η (eq. 3.9). The run
   stops when ⟨v²⟩ < ``flow.v_rest``² after ``flow.min_time`` s of flow, or at
   ``flow.duration``. η during flow is the mean over the frames up to T_g = 95 % of its
   final value.
6. *Angle of repose*: the residual slopes of the upper compartment, left and right of the
   trap centre (:func:`dem_jax.heap.repose_angle`: each fitted between 20 % and 80 % of its
   height above the floor's top, the toe; each side runs from its wall to a quarter of the
   trap into it, with the grains above the floor's top: a cliff standing at the trap's edge
   is kept, grains falling through the middle are not; :func:`residual_repose`), θ_R their mean and the variability their difference (§4.2.3); the lower heap's
   two flanks are reported too (``theta_lower``). Beside the fitted θ_R, the *equivalent
   angle* θ_eq of each residual heap (:func:`residual_equivalent`): the triangle of the same
   area under the free surface, from the wall to the trap's edge — an integral measure that
   does not depend on which columns a fit keeps (on the reduced scenes a fitted side moves by
   up to ≈ 20° between runs that differ only in δt; the same integral taken over the grains'
   area moved by 1–3°, README). It reads 1–2° low on synthetic heaps (surface roughness).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np

from ..config import (Key, cache_key, check_precision, load_texture, output_keys,
                      progress_bar, save_texture)

RHO_WATER = 1000.0

SCHEMA = {
    "sample": {
        "n": Key(int, 5000, "number of mobile disks (§4.2: 5000)", lo=10),
        "d_min": Key(float, 0.6e-3, "smallest diameter", "m", lo=0, open_lo=True),
        "d_max": Key(float, 1.4e-3, "largest diameter (uniform PSD)", "m", lo=0, open_lo=True),
        "density": Key(float, 2500.0, "grain density ρ_s", "kg/m^3", lo=0, open_lo=True),
        "mass": Key(str, "disk", "grain mass: unit-length disks or spheres (capillary runs)",
                    choices=("disk", "sphere")),
        "seed": Key(int, 0, "seed of the sizes", lo=0),
    },
    "box": {
        "width": Key(float, 0.14, "total width (§4.2: 140 mm)", "m", lo=0, open_lo=True),
        "trap": Key(float, 0.02, "trap width (§4.2: 20 mm)", "m", lo=0, open_lo=True),
        "lower_height": Key(float, 0.06, "depth of the lower compartment", "m", lo=0,
                            open_lo=True),
        "floor_d": Key(float, 1.0e-3, "diameter of the fixed floor disks", "m", lo=0,
                       open_lo=True),
    },
    "contact": {
        "K_n": Key(float, 1e6, "normal stiffness (tables 4.3/4.4: 1e6 / 1e3)", "N/m", lo=0,
                   open_lo=True),
        "alpha_n": Key(float, 0.5, "damping ratio (eq. 2.57)", lo=0, hi=1, open_hi=True),
        "mu": Key(float, 0.3, "grain-grain friction", lo=0),
        "mu_wall": Key(float, 0.3, "grain-wall friction", lo=0),
        "K_t": Key(float, 1e6, "regularized Coulomb viscosity (eq. 2.16)", "N.s/m", lo=0,
                   open_lo=True),
        "dt": Key(float, 1e-6, "time step (0: dt_fraction x critical)", "s", lo=0),
        "dt_fraction": Key(float, 0.05, "dt / critical time step when dt = 0", lo=0, hi=0.2,
                           open_lo=True),
        "gravity": Key(float, 9.81, "gravity", "m/s^2", lo=0, open_lo=True),
    },
    "deposit": {
        "attraction": Key(float, 0.1, "shift of the disorder phase, in d_min", lo=0, hi=0.5),
        "attraction_steps": Key(int, 100, "steps of the attraction phase (thesis: ~100)", lo=0),
        "attraction_range": Key(float, 0.5e-3, "gap below which grains attract", "m", lo=0),
        "v_rest": Key(float, 2e-3, "deposit at rest below this mean speed", "m/s", lo=0,
                      open_lo=True),
        "max_time": Key(float, 1.0, "longest deposition", "s", lo=0, open_lo=True),
        "frame": Key(float, 0.01, "rest check interval", "s", lo=0, open_lo=True),
    },
    "cohesion": {
        "law": Key(str, "uniform", "cohesion law of the series", choices=("uniform", "capillary")),
        "f0": Key(float, 0.0, "uniform law: F° (0: dry)", "N", lo=0),
        "D0": Key(float, 1e-6, "uniform law: D° (table 4.3: 1e-3 mm, 0.4 mm)", "m", lo=0),
        "w": Key(float, 0.0, "capillary law: water content (eq. 3.10; 0: dry)", "-", lo=0,
                 hi=0.06),
        "gamma": Key(float, 0.073, "surface tension", "N/m", lo=0, open_lo=True),
        "theta": Key(float, 0.0, "contact angle", "rad", lo=0, hi=1.5707963267948966),
    },
    "flow": {
        "stabilize": Key(float, 0.02, "rest with the cohesion on, door closed", "s", lo=0),
        "open_speed": Key(float, 1.0, "door opening speed (along -X)", "m/s", lo=0,
                          open_lo=True),
        "frame": Key(float, 0.005, "frame interval", "s", lo=0, open_lo=True),
        "duration": Key(float, 2.0, "longest flow", "s", lo=0, open_lo=True),
        "min_time": Key(float, 0.05, "shortest flow before the rest check", "s", lo=0),
        "v_rest": Key(float, 2e-3, "at rest when sqrt<v^2> is below this", "m/s", lo=0,
                      open_lo=True),
    },
    "output": output_keys(),
}


def check(cfg):
    """Cross-key checks (ValueError naming the keys)."""
    s, b = cfg["sample"], cfg["box"]
    check_precision(cfg)
    if not s["d_max"] >= s["d_min"]:
        raise ValueError(f"sample.d_max ({s['d_max']}) must be >= sample.d_min ({s['d_min']}) m")
    if not b["trap"] < b["width"] - 4 * b["floor_d"]:
        raise ValueError(f"box.trap ({b['trap']} m) must leave at least two floor disks each "
                         f"side in box.width ({b['width']} m)")
    if not b["trap"] > 2 * s["d_max"]:
        raise ValueError(f"box.trap ({b['trap']} m) must exceed 2 sample.d_max ({s['d_max']} m)")
    if b["width"] < 4 * 1.05 * s["d_max"]:
        raise ValueError(f"box.width ({b['width']} m) must hold at least 4 grains across")


# --- geometry ----------------------------------------------------------------------


def floor_disks(cfg):
    """Centres (n, 2) [m] and radius of the fixed floor disks (centres at y = r_f)."""
    b = cfg["box"]
    W, t, d = b["width"], b["trap"], b["floor_d"]
    r = 0.5 * d
    c = 0.5 * W
    n_side = int(np.floor((c - 0.5 * t) / d))
    xl = r + d * np.arange(n_side)
    x = np.concatenate([xl, W - xl[::-1]])
    return np.column_stack([x, np.full(len(x), r)]), r


def geometry(cfg):
    """Dict of the box: width, centre, trap gap (x_lo, x_hi) between floor disks, floor top,
    door height and ends, lower floor height [m]."""
    b = cfg["box"]
    xf, r = floor_disks(cfg)
    W = b["width"]
    left = xf[xf[:, 0] < 0.5 * W, 0].max() + r
    right = xf[xf[:, 0] > 0.5 * W, 0].min() - r
    y_door = -0.05 * b["floor_d"]
    return dict(width=W, centre=0.5 * W, gap=(float(left), float(right)),
                floor_top=2 * r, y_door=y_door,
                door=(float(left - b["floor_d"]), float(right + b["floor_d"])),
                y_lower=y_door - b["lower_height"])


def walls_for(cfg, geo, t_open=None):
    """Side walls, the door (segment) and the lower floor. The door's X driver is
    ``after(-open_speed, t_open)`` (fixed when ``t_open`` is None)."""
    from .. import drivers
    from ..state import plane_walls
    from ..walls import segments
    W = geo["width"]
    w = plane_walls([[0.0, 0.0], [W, 0.0], [0.0, geo["y_lower"]]],
                    [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    door = segments([[geo["door"][0], geo["y_door"]]], [[geo["door"][1], geo["y_door"]]])
    w = w + door
    for k in range(w.n):
        w = drivers.drive(w, k, x="fixed", y="fixed")
    if t_open is not None:
        w = drivers.drive(w, 3, x=drivers.after(-cfg["flow"]["open_speed"], t_open))
    return w


DOOR = 3


def particles(cfg, x, R, fixed):
    """Grains at x (N, 2) of radii R [m] with masses per ``sample.mass``; ``fixed`` (N,)."""
    from ..state import make_particles
    s = cfg["sample"]
    dt = np.dtype(cfg["output"]["precision"])
    if s["mass"] == "disk":
        return make_particles(x, R, density=s["density"], blocked=fixed, dtype=dt)
    m = s["density"] * 4.0 / 3.0 * np.pi * R ** 3
    P = make_particles(x, R, mass=m, blocked=fixed, dtype=dt)
    return dataclasses.replace(P, inertia=P.inertia * 0.8)  # 2/5 m R² instead of 1/2 m R²


def species_for(cfg, law, V_b=0.0, f0=0.0, D0=0.0):
    k, c = cfg["contact"], cfg["cohesion"]
    sp = dict(K_n=k["K_n"], alpha_n=k["alpha_n"], mu=k["mu"], K_t=k["K_t"])
    if law == "uniform":
        sp.update(f0=f0, D_form=D0, D_rupt=D0)
    elif law == "capillary":
        sp.update(theta=c["theta"], gamma=c["gamma"], D_form=0.0, V_b=V_b)
    return sp


def laws(law):
    from ..laws.model import Damping, InteractionModel
    return InteractionModel("linear", Damping(), tangential="coulomb",
                            cohesion={"none": None, "uniform": "uniform",
                                      "capillary": "capillary"}[law])


def make_sim(cfg, P, walls, law, **sp):
    from ..simulation import Simulation
    from ..space import free
    k = cfg["contact"]
    geo = geometry(cfg)
    W = geo["width"]
    x = np.asarray(P.x)
    space = free((-0.01 * W, geo["y_lower"] - 1e-3), (1.01 * W, max(x[:, 1].max(), 0.0) + 2e-3))
    g = np.array([0.0, -k["gravity"]])
    return Simulation.create(P, laws=laws(law), species=species_for(cfg, law, **sp),
                             walls=walls, wall_params=dict(mu=k["mu_wall"]),
                             dt=k["dt"] or None, dt_fraction=k["dt_fraction"], gravity=g,
                             space=space,
                             engine=cfg["output"]["engine"], unused="ignore")


def lattice(cfg):
    """Mobile grain centres (n, 2) on a square lattice above the floor, and radii [m]."""
    s = cfg["sample"]
    geo = geometry(cfg)
    rng = np.random.default_rng(s["seed"])
    R = 0.5 * rng.uniform(s["d_min"], s["d_max"], s["n"])
    a = 1.05 * s["d_max"]
    per_row = int(np.floor(geo["width"] / a))
    k = np.arange(s["n"])
    x0 = 0.5 * (geo["width"] - per_row * a) + 0.5 * a
    x = np.column_stack([x0 + (k % per_row) * a, geo["floor_top"] + 0.5 * a + (k // per_row) * a])
    return x, R


def prepare_texture(cfg, cache_dir=None, progress=True) -> dict:
    """The dry deposit of step 1: dict(x (N, 2), R (N,), fixed (N,) bool, n_contacts,
    time_s, steps), cached in ``cache_dir`` (keyed by the sample, box, contact and deposit
    tables). The first ``sample.n`` grains are the mobile ones, the rest the floor."""
    path = None
    if cache_dir is not None:
        key = cache_key(cfg, ("sample", "box", "contact", "deposit"))
        path = os.path.join(cache_dir, f"hopper_texture_{key}.npz")
        tex = load_texture(path)
        if tex is not None:
            return tex
    t0 = time.perf_counter()
    dp = cfg["deposit"]
    geo = geometry(cfg)
    xm, Rm = lattice(cfg)
    xf, rf = floor_disks(cfg)
    x = np.concatenate([xm, xf])
    R = np.concatenate([Rm, np.full(len(xf), rf)])
    fixed = np.arange(len(x)) >= len(xm)
    P = particles(cfg, x, R, fixed)
    walls = walls_for(cfg, geo)
    steps = 0
    if dp["attraction_steps"] > 0 and dp["attraction"] > 0:
        sim = make_sim(cfg, P, walls, "uniform", f0=1.0, D0=dp["attraction_range"])
        T = dp["attraction_steps"] * float(sim.params.dt)
        F = 2.0 * float(np.mean(np.asarray(P.mass)[~fixed])) \
            * dp["attraction"] * cfg["sample"]["d_min"] / T ** 2
        sp = dict(sim.params.species, f0=sim.params.species["f0"] * F)
        sim.params = dataclasses.replace(sim.params, species=sp)
        sim.run(dp["attraction_steps"], progress=False, fields=("t",))
        P = dataclasses.replace(P, x=sim.state.particles.x, v=sim.state.particles.v,
                                w=sim.state.particles.w)
        steps += dp["attraction_steps"]
    sim = make_sim(cfg, P, walls, "none")
    dt = float(sim.params.dt)
    every = max(1, int(round(dp["frame"] / dt)))
    with progress_bar(progress, int(dp["max_time"] / dt),
                      desc="hopper deposit") as bar:
        while True:
            sim.run(every, every=every, fields=("t",), progress=False)
            steps += every
            v = np.asarray(sim.state.particles.v)[~fixed]
            vm = float(np.mean(np.linalg.norm(v, axis=1)))
            bar.update(every)
            bar.set_postfix(v_mean=f"{vm:.2e}")
            if vm < dp["v_rest"] or steps * dt >= dp["max_time"]:
                break
    from .. import analysis
    st = sim.state
    n_c = len(analysis.contacts(st, sim.model))
    tex = dict(x=np.asarray(st.particles.x, float), R=R, fixed=fixed, n_contacts=n_c,
               time_s=time.perf_counter() - t0, steps=steps, v_mean=vm)
    save_texture(path, tex)
    return tex


def bridge_volume(cfg, tex):
    """V_b = w m_s / (ρ_ℓ N_c) [m³] (step 4)."""
    c = cfg["cohesion"]
    if c["law"] != "capillary" or c["w"] == 0:
        return 0.0
    P = particles(cfg, tex["x"], tex["R"], tex["fixed"])
    m_s = float(np.sum(np.asarray(P.mass)[~tex["fixed"]]))
    return c["w"] * m_s / RHO_WATER / max(int(tex["n_contacts"]), 1)


def build(cfg, tex):
    """The run's Simulation on texture ``tex`` (cohesion on, door closed) and info."""
    c = cfg["cohesion"]
    P = particles(cfg, tex["x"], tex["R"], tex["fixed"])
    V_b = bridge_volume(cfg, tex)
    sp = (dict(f0=c["f0"], D0=c["D0"]) if c["law"] == "uniform" else dict(V_b=V_b))
    geo = geometry(cfg)
    sim = make_sim(cfg, P, walls_for(cfg, geo, t_open=1e9), c["law"], **sp)
    return sim, dict(geo=geo, V_b=V_b, n=int(np.sum(~tex["fixed"])), fixed=tex["fixed"])


def open_door(sim, cfg, t_open):
    """The door's 'after' driver set to start at t_open [s] (a traced value: no recompile)."""
    W = sim.state.walls
    drv = W.drive.at[DOOR, 0, 1].set(t_open)
    sim.state = dataclasses.replace(sim.state, walls=dataclasses.replace(W, drive=drv))


def residual_repose(x, R, geo):
    """θ_R of the residual heaps (step 6) from the mobile grains x (N, 2), R (N,) [m]: the
    grains above the floor's top, each side from its wall to a quarter of the trap into it
    (a cliff at the trap's edge is kept, grains still falling through the middle are not)."""
    from .. import heap
    up = x[:, 1] > geo["floor_top"]
    (g0, g1), W = geo["gap"], geo["width"]
    q = 0.25 * (g1 - g0)
    return heap.repose_angle(x[up], R[up], ((0.0, g0 + q), (g1 - q, W)), toe=geo["floor_top"])


def residual_equivalent(x, R, geo):
    """θ_eq of the residual heaps (:func:`dem_jax.heap.equivalent_angle`): the triangle of
    the same area under the free surface of the grains above the floor's top, over each
    side from its wall to the trap's edge (base: the floor's top)."""
    from .. import heap
    up = x[:, 1] > geo["floor_top"]
    (g0, g1), W = geo["gap"], geo["width"]
    return heap.equivalent_angle(x[up], R[up], ((0.0, g0), (g1, W)), base=geo["floor_top"])


@dataclasses.dataclass
class HopperResult:
    t: np.ndarray        # time since the door opened [s]
    Q_c: np.ndarray      # grains passed
    T_g: np.ndarray      # Q_c / N_g (eq. 4.1)
    Q: np.ndarray        # flux [grains/s]
    v2: np.ndarray       # ⟨v²⟩ [m²/s²] (eq. 4.2)
    eta: np.ndarray      # cohesion index (eq. 3.9)
    repose: object       # dem_jax.heap.ReposeAngle of the residual slopes
    lower: object        # the lower heap's
    summary: dict


def discharge(sim, info, cfg, progress=True) -> HopperResult:
    """Stabilise, open the trap, record frames until rest; returns the HopperResult."""
    from .. import analysis, heap
    f = cfg["flow"]
    dt = float(sim.params.dt)
    mobile = ~info["fixed"]
    geo = info["geo"]
    every = max(1, int(round(f["frame"] / dt)))
    if f["stabilize"] > 0:
        n = max(every, int(round(f["stabilize"] / dt / every)) * every)
        sim.run(n, every=every, fields=("t",), progress=False)
    eta_rest = analysis.cohesion_index(sim.state)
    Z_rest = float(analysis.coordination(sim.state, sim.model))
    t_open = float(sim.state.t)
    open_door(sim, cfg, t_open)
    n_max = int(np.ceil(f["duration"] / (every * dt)))
    rows = []
    still = 0
    with progress_bar(progress, n_max * every,
                      desc=f"hopper {cfg['cohesion']['law']} f0={cfg['cohesion']['f0']:g} "
                           f"w={cfg['cohesion']['w']:g}") as bar:
        for _ in range(n_max):
            sim.run(every, every=every, fields=("t",), progress=False)
            st = sim.state
            x = np.asarray(st.particles.x)[mobile]
            v = np.asarray(st.particles.v)[mobile]
            Qc = int(np.sum(x[:, 1] < geo["y_door"]))
            v2 = float(np.mean(np.sum(v * v, 1)))
            rows.append((float(st.t) - t_open, Qc, v2, analysis.cohesion_index(st)))
            bar.update(every)
            bar.set_postfix(T_g=f"{Qc / info['n']:.3f}", v=f"{np.sqrt(v2):.1e}")
            still = still + 1 if np.sqrt(v2) < f["v_rest"] else 0
            if rows[-1][0] >= f["min_time"] and still >= 2:
                break
    a = np.array(rows, float)
    t, Qc, v2, eta = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    Q = np.diff(np.concatenate([[0.0], Qc])) / (every * dt)
    Tg = Qc / info["n"]
    x = np.asarray(sim.state.particles.x)[mobile]
    R = np.asarray(sim.state.particles.radius)[mobile]
    rep = residual_repose(x, R, geo)
    eq = residual_equivalent(x, R, geo)
    up = x[:, 1] > geo["y_door"]
    W = geo["width"]
    low = ~up
    lower = None
    if low.sum() >= 10:
        lower = heap.repose_angle(x[low], R[low], heap.cone_sides(x[low], R[low], 0.0, W))
    flowing = Tg <= 0.95 * Tg[-1] if Tg[-1] > 0 else np.zeros(len(Tg), bool)
    flowing[0] = True
    c = cfg["cohesion"]
    summary = dict(
        S_t=float((sim.tangential_stability() or [{"S": 0.0}])[0]["S"]),  # stick S
        law=c["law"], f0=c["f0"], D0=c["D0"], w=c["w"], V_b=info["V_b"],
        theta_R=rep.theta, theta_variability=rep.variability,
        theta_left=rep.sides[0].angle, theta_right=rep.sides[1].angle,
        theta_eq=eq.theta, theta_eq_left=eq.angles[0], theta_eq_right=eq.angles[1],
        theta_lower=np.nan if lower is None else lower.theta,
        theta_lower_variability=np.nan if lower is None else lower.variability,
        T_g_final=float(Tg[-1]), t_flow=float(t[np.argmax(Tg >= 0.95 * Tg[-1])]) if Tg[-1] > 0
        else 0.0, Q_mean=float(Q[flowing].mean()), Q_max=float(Q.max()),
        eta_rest=eta_rest, eta_flow=float(np.mean(eta[flowing])), Z_rest=Z_rest,
        at_rest=bool(still >= 2), t_end=float(t[-1]), steps=int(len(t) * every), dt=dt,
        engine=sim.engine_used())
    return HopperResult(t, Qc, Tg, Q, v2, eta, rep, lower, summary)


def run_config(cfg, out, progress=True) -> dict:
    """One hopper run of a validated config into ``out``; returns its summary."""
    from .. import io as dio
    check(cfg)
    progress = progress and cfg["output"]["progress"]
    t0 = time.perf_counter()
    tex = prepare_texture(cfg, cache_dir=os.path.dirname(os.path.abspath(out)), progress=progress)
    t1 = time.perf_counter()
    sim, info = build(cfg, tex)
    res = discharge(sim, info, cfg, progress=progress)
    wall = time.perf_counter() - t1
    N = int(sim.state.particles.n)
    res.summary.update(n=info["n"], n_total=N, wall_s=wall, texture_s=float(tex["time_s"]),
                       texture_steps=int(tex["steps"]), total_s=time.perf_counter() - t0,
                       particle_steps_per_s=N * res.summary["steps"] / max(wall, 1e-9))
    os.makedirs(out, exist_ok=True)
    import h5py
    with h5py.File(os.path.join(out, "hopper.h5"), "w") as f:
        for name, u in dict(t="s", Q_c="-", T_g="-", Q="1/s", v2="m^2/s^2", eta="-").items():
            f.create_dataset(name, data=getattr(res, name)).attrs["unit"] = u
        f.create_dataset("surface_x", data=res.repose.xc).attrs["unit"] = "m"
        f.create_dataset("surface_h", data=res.repose.h).attrs["unit"] = "m"
        f.create_dataset("x_final", data=np.asarray(sim.state.particles.x)).attrs["unit"] = "m"
        for k, v in res.summary.items():
            f.attrs[k] = v
        f.attrs["config"] = json.dumps(cfg)
    if cfg["output"]["vtu"]:
        P = sim.state.particles
        x = np.asarray(P.x)
        dio.write_vtu(os.path.join(out, "final"), x, np.asarray(P.radius),
                      point_data={"v": np.asarray(P.v)})
    if cfg["output"]["plots"]:
        plot_run(res, np.asarray(sim.state.particles.x), np.asarray(sim.state.particles.radius),
                 info, os.path.join(out, "hopper.png"))
    return res.summary


def plot_run(res: HopperResult, x, R, info, path):
    """T_g(t), Q(t) and ⟨v²⟩(t) (fig. 4.18–4.21), and the final state with the fitted
    slopes."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    ax[0].plot(res.t, res.T_g, label="T_g")
    a2 = ax[0].twinx()
    a2.plot(res.t, res.v2, "r", lw=0.8, label="⟨v²⟩")
    ax[0].set(xlabel="t [s]", ylabel="T_g", title=f"θ_R = {res.summary['theta_R']:.1f}° "
              f"± {res.summary['theta_variability']:.1f}°")
    a2.set_ylabel("⟨v²⟩ [m²/s²]", color="r")
    fixed = info["fixed"]
    ax[1].scatter(x[~fixed, 0] * 1e3, x[~fixed, 1] * 1e3, s=0.5, c="k")
    ax[1].scatter(x[fixed, 0] * 1e3, x[fixed, 1] * 1e3, s=0.5, c="b")
    for sd in res.repose.sides:
        if np.isfinite(sd.angle):
            xs = np.array([(sd.h_lo - sd.intercept) / sd.slope, (sd.h_hi - sd.intercept) / sd.slope])
            ax[1].plot(xs * 1e3, (sd.intercept + sd.slope * xs) * 1e3, "r-", lw=1.5)
    ax[1].set(xlabel="x [mm]", ylabel="y [mm]", aspect="equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summarize(cfg, results, out) -> dict:
    """θ_R of a campaign against the cohesion (w or F°) and against η during flow
    (fig. 4.22–4.23). Writes ``repose.json``, ``repose.csv`` and, with plots, ``repose.png``."""
    keys = ("law", "f0", "D0", "w", "theta_R", "theta_variability", "theta_eq", "theta_lower",
            "eta_rest", "eta_flow", "T_g_final", "t_flow", "Q_mean", "wall_s", "particle_steps_per_s")
    rows = [{k: r.get(k) for k in keys} for r in results]
    with open(os.path.join(out, "repose.json"), "w") as f:
        json.dump(rows, f, indent=1)
    with open(os.path.join(out, "repose.csv"), "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(str(r[k]) if isinstance(r[k], str) else f"{r[k]:.6g}" for k in keys)
                    + "\n")
    if cfg["output"]["plots"]:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
        for law, xk in (("capillary", "w"), ("uniform", "f0")):
            rs = [r for r in rows if r["law"] == law]
            for D0 in sorted({r["D0"] for r in rs}) if law == "uniform" else [None]:
                sel = [r for r in rs if D0 is None or r["D0"] == D0]
                if not sel:
                    continue
                lab = law if D0 is None else f"uniform D°={D0 * 1e3:g} mm"
                ax[0].errorbar([r[xk] for r in sel], [r["theta_R"] for r in sel],
                               [r["theta_variability"] for r in sel], fmt="o-", label=lab)
                ax[1].plot([r["eta_flow"] for r in sel], [r["theta_R"] for r in sel], "o",
                           label=lab)
        ax[0].set(xlabel="w (capillary) or F° [N] (uniform)", ylabel="θ_R [deg]")
        ax[1].set(xlabel="η during flow", ylabel="θ_R [deg]")
        ax[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, "repose.png"), dpi=110)
        plt.close(fig)
    return dict(runs=rows)
