"""2D trafficability under a track shoe (thesis §4.3, fig. 4.24–4.28; ``../shared/scenes.md``
F): a rigid shoe with a grouser, repeated periodically, driven horizontally at constant
velocity under a constant vertical force over a cohesive soil; the horizontal resistance
R_h and the sinkage Δh against the travel, and ⟨R_h⟩ = K F° (eq. 4.3, K ≈ 15).

Set-up (the thesis gives no grain or contact parameters here; every choice is a key, with
the default and its reason stated):

1. *Soil* (dry texture, cached next to the runs): ``soil.n`` disks (unit length, 1 m,
   §2.3.6.3) of diameters uniform in [d_min, d_max] (default 6–12 mm: ~1000 grains fill
   the thesis's 16 cm × 46 cm cell, so that a run takes minutes) on a square lattice in a
   cell periodic along X of width ``soil.width``, above a fixed row of disks of diameter
   ``soil.base_d`` (the rough base), deposited under gravity with frictional contact until
   the mean speed is below ``soil.v_rest``. The soil height h0 is the top of the deposit.
   The grains below ``soil.fixed_fraction`` × h0 are then fixed (fig. 4.27–4.28: mobile
   thickness 46, 23, 12 cm for fractions 0, ½, ¾).
2. *Contact* (defaults): linear K_n = 1e7 N/m (overlap ≈ 1e−3 d under the ≈ 60 N contact
   forces of a 6 kPa load on 9 mm grains), α_n = 0.5 (tables 4.3–4.4), μ = 0.5 (a sand-like
   friction; grain–shoe the same), regularized Coulomb K_t = 2.5e3 N·s/m, δt = 2.5 % of the
   critical step: the explicit-step number S = 3 K_t δt (1/m_1 + 1/m_2) of the lightest pair
   (:func:`tangential_stability`) is then ≈ 1 (monotone); the earlier K_t = 5e3 at 5 % gave
   S ≈ 4, beyond the bound 2, and the small grains' contacts chattered (one texture's
   ⟨R_h⟩ at F° = 20 N fell from 455 N to 109 N). Slip regularisation: contacts of ≈ 56 N
   creep below μF/K_t ≈ 1.1 cm/s (11 % of the shoe's speed); K = d⟨R_h⟩/dF° is then near
   its Coulomb limit (K_t = 5e3 at δt/4 gives the same within its error; K_t = 1.25e3 at
   5 % gives K 5× lower). Uniform cohesion F° = ``cohesion.f0`` for D_n < D° = ``cohesion.D0``
   (default 0.1 mm ≈ 1 % of d, no hysteresis, eq. 2.4) between soil grains and with the
   base; the shoe is not cohesive (its grains are a second species with F° = 0) unless
   ``cohesion.shoe`` (then F° acts between the shoe and the soil too).
3. *Shoe* (a clump of disks of diameter ``shoe.d``, rigid and translating only, so its
   rotation is blocked): a plate of touching disks spanning the period (the periodic images
   make a continuous track) with one grouser of ``shoe.grouser`` disks below its middle.
   It is placed on the soil surface and driven along Y by a constant force so that the
   total vertical load, shoe weight included, is ``shoe.N`` [N] (per metre of disk length),
   along X at 0 velocity while it settles for ``shoe.settle`` s with the cohesion on, then
   at ``shoe.velocity`` (10 cm/s) over ``shoe.travel`` [m].
4. *Outputs* per frame (every ``shoe.frame`` s): travel x, R_h = the X force of the grains
   on the shoe (sign: > 0 resists the motion), its moving average over ``shoe.window`` [m]
   of travel, Δh = the shoe's vertical displacement since the travel began (> 0 up), η.
   ⟨R_h⟩ is the mean of R_h over the travel beyond ``shoe.steady`` [m], with two standard
   errors: over frames (``R_h_sem``, frames taken as independent) and over blocks of
   ``shoe.window`` of travel (``R_h_sem_block``, for correlated frames).
   The campaign summary fits ⟨R_h⟩ = K F° + R_0 (slope K, intercept R_0 [N]).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np

from ..config import (Key, cache_key, check_precision, load_texture, output_keys,
                      progress_bar, save_texture)

SCHEMA = {
    "soil": {
        "n": Key(int, 1000, "number of soil disks", lo=10),
        "d_min": Key(float, 6e-3, "smallest diameter", "m", lo=0, open_lo=True),
        "d_max": Key(float, 12e-3, "largest diameter (uniform PSD)", "m", lo=0, open_lo=True),
        "density": Key(float, 2500.0, "grain density", "kg/m^3", lo=0, open_lo=True),
        "width": Key(float, 0.16, "period along X (thesis: 16 cm)", "m", lo=0, open_lo=True),
        "base_d": Key(float, 8e-3, "diameter of the fixed base disks", "m", lo=0, open_lo=True),
        "fixed_fraction": Key(float, 0.0, "fraction of h0 fixed from below (fig. 4.27)", lo=0,
                              hi=0.9),
        "v_rest": Key(float, 5e-3, "deposit at rest below this mean speed", "m/s", lo=0,
                      open_lo=True),
        "max_time": Key(float, 2.0, "longest deposition", "s", lo=0, open_lo=True),
        "seed": Key(int, 0, "seed of the sizes", lo=0),
    },
    "contact": {
        "K_n": Key(float, 1e7, "normal stiffness", "N/m", lo=0, open_lo=True),
        "alpha_n": Key(float, 0.5, "damping ratio (eq. 2.57)", lo=0, hi=1, open_hi=True),
        "mu": Key(float, 0.5, "friction (grains and shoe)", lo=0),
        "K_t": Key(float, 2.5e3, "regularized Coulomb viscosity (eq. 2.16)", "N.s/m", lo=0,
                   open_lo=True),
        "dt_fraction": Key(float, 0.025, "dt / critical time step", lo=0, hi=0.2, open_lo=True),
    },
    "cohesion": {
        "f0": Key(float, 0.0, "uniform cohesion F° (thesis: 0, 1, 10, 20 N)", "N", lo=0),
        "D0": Key(float, 1e-4, "cohesion distance D°", "m", lo=0),
        "shoe": Key(bool, False, "F° also between the shoe's disks and the soil (default: "
                    "the shoe is not cohesive)"),
    },
    "shoe": {
        "N": Key(float, 1000.0, "vertical load incl. the shoe's weight (thesis: 1000 N)", "N",
                 lo=0, open_lo=True),
        "velocity": Key(float, 0.1, "horizontal velocity (thesis: 10 cm/s)", "m/s", lo=0,
                        open_lo=True),
        "d": Key(float, 8e-3, "diameter of the shoe's disks", "m", lo=0, open_lo=True),
        "grouser": Key(int, 3, "grouser depth in shoe disks", lo=0),
        "settle": Key(float, 0.05, "settling under the load before travel", "s", lo=0),
        "travel": Key(float, 0.32, "travel distance", "m", lo=0, open_lo=True),
        "frame": Key(float, 0.005, "frame interval", "s", lo=0, open_lo=True),
        "window": Key(float, 0.02, "moving-average window of R_h", "m", lo=0),
        "steady": Key(float, 0.04, "<R_h> over the travel beyond this", "m", lo=0),
    },
    "output": output_keys(),
}


def check(cfg):
    s, sh = cfg["soil"], cfg["shoe"]
    check_precision(cfg)
    if not s["d_max"] >= s["d_min"]:
        raise ValueError(f"soil.d_max ({s['d_max']}) must be >= soil.d_min ({s['d_min']}) m")
    if s["width"] < 4 * 1.05 * s["d_max"]:
        raise ValueError(f"soil.width ({s['width']} m) must hold at least 4 grains across")
    if sh["steady"] >= sh["travel"]:
        raise ValueError(f"shoe.steady ({sh['steady']} m) must be below shoe.travel "
                         f"({sh['travel']} m)")


def laws():
    from ..laws.model import Damping, InteractionModel
    return InteractionModel("linear", Damping(), tangential="coulomb", cohesion="uniform")


def species(cfg, f0, shoe=True):
    """Species 0 soil (and base), 1 shoe: F° [N] between soil grains, and between the shoe
    and the soil if ``cohesion.shoe`` (never between the shoe's own disks)."""
    k, c = cfg["contact"], cfg["cohesion"]
    fs = f0 if c.get("shoe", False) else 0.0
    F = np.array([[f0, fs], [fs, 0.0]]) if shoe else f0
    return dict(K_n=k["K_n"], alpha_n=k["alpha_n"], mu=k["mu"], K_t=k["K_t"], f0=F,
                D_form=c["D0"], D_rupt=c["D0"])


def space(cfg, top):
    from ..space import mono_periodic
    L = cfg["soil"]["width"]
    return mono_periodic((0.0, -0.01), (L, top), axis=0)


def texture_key(cfg) -> str:
    """Cache key of the dry deposit: the soil and contact keys, less soil.fixed_fraction
    (applied after the deposit, in :func:`build`: the runs of a thickness campaign share one
    deposit)."""
    soil = {k: v for k, v in cfg["soil"].items() if k != "fixed_fraction"}
    return cache_key(dict(cfg, soil=soil), ("soil", "contact"))


def prepare_texture(cfg, cache_dir=None, progress=True) -> dict:
    """The dry soil of step 1: dict(x, R, fixed, h0 [m], time_s, steps), cached."""
    from ..simulation import Simulation
    from ..state import make_particles
    path = None
    if cache_dir is not None:
        path = os.path.join(cache_dir, f"traffic_texture_{texture_key(cfg)}.npz")
        tex = load_texture(path)
        if tex is not None:
            return tex
    t0 = time.perf_counter()
    s = cfg["soil"]
    L = s["width"]
    rng = np.random.default_rng(s["seed"])
    R = 0.5 * rng.uniform(s["d_min"], s["d_max"], s["n"])
    a = 1.05 * s["d_max"]
    per_row = int(np.floor(L / a))
    k = np.arange(s["n"])
    rb = 0.5 * s["base_d"]
    nb = int(np.floor(L / s["base_d"]))
    xb = np.column_stack([(np.arange(nb) + 0.5) * L / nb, np.full(nb, rb)])
    x = np.column_stack([(k % per_row + 0.5) * L / per_row,
                         2 * rb + 0.5 * a + (k // per_row) * a])
    x = np.concatenate([x, xb])
    R = np.concatenate([R, np.full(nb, rb)])
    fixed = np.arange(len(x)) >= s["n"]
    P = make_particles(x, R, density=s["density"], blocked=fixed,
                       dtype=np.dtype(cfg["output"]["precision"]))
    kc = cfg["contact"]
    sim = Simulation.create(P, laws=laws(), species=species(cfg, 0.0, shoe=False),
                            space=space(cfg, x[:, 1].max() + a),
                            dt_fraction=kc["dt_fraction"], engine=cfg["output"]["engine"])
    dt = float(sim.params.dt)
    every = max(1, int(round(0.01 / dt)))
    steps = 0
    with progress_bar(progress, int(s["max_time"] / dt),
                      desc="soil deposit") as bar:
        while True:
            sim.run(every, every=every, fields=("t",), progress=False)
            steps += every
            v = np.asarray(sim.state.particles.v)[~fixed]
            vm = float(np.mean(np.linalg.norm(v, axis=1)))
            bar.update(every)
            bar.set_postfix(v_mean=f"{vm:.2e}")
            if (vm < s["v_rest"] and steps * dt > 0.05) or steps * dt >= s["max_time"]:
                break
    xs = np.asarray(sim.state.particles.x, float)
    h0 = float(np.max(xs[~fixed, 1] + R[~fixed]))
    tex = dict(x=xs, R=R, fixed=fixed, h0=h0, time_s=time.perf_counter() - t0, steps=steps,
               v_mean=vm)
    save_texture(path, tex)
    return tex


def shoe_disks(cfg, y0):
    """Centres (n, 2) of the shoe's disks: a plate at y0 spanning the period and a grouser
    below its middle; radius."""
    sh, L = cfg["shoe"], cfg["soil"]["width"]
    n = int(np.floor(L / sh["d"]))
    r = 0.5 * L / n
    plate = np.column_stack([(np.arange(n) + 0.5) * L / n, np.full(n, y0)])
    g = np.column_stack([np.full(sh["grouser"], plate[n // 2, 0]),
                         y0 - 2 * r * (1 + np.arange(sh["grouser"]))])
    return np.concatenate([plate, g]), r


def build(cfg, tex):
    """The shoe-and-soil Simulation (cohesion on, shoe at rest on the surface) and info."""
    from .. import drivers
    from ..simulation import Simulation
    from ..state import make_clumps, make_particles
    s, sh = cfg["soil"], cfg["shoe"]
    x, R, fixed = tex["x"], tex["R"], tex["fixed"].copy()
    h0 = tex["h0"]
    base_top = float(np.max(x[fixed, 1] + R[fixed]))
    fixed |= x[:, 1] < base_top + s["fixed_fraction"] * (h0 - base_top)
    # grains the grouser would overlap are removed
    xs, rs = shoe_disks(cfg, h0 + 0.5 * sh["d"] + 1e-4)
    from ..space import mono_periodic  # noqa: F401
    L = s["width"]
    dx = x[None, :, 0] - xs[:, None, 0]
    dx -= L * np.round(dx / L)
    dist = np.hypot(dx, x[None, :, 1] - xs[:, None, 1])
    keep = np.all(dist >= R[None, :] + rs, axis=0) | fixed
    x, R, fixed = x[keep], R[keep], fixed[keep]
    n_soil = len(x)
    X = np.concatenate([x, xs])
    RR = np.concatenate([R, np.full(len(xs), rs)])
    sp = np.concatenate([np.zeros(n_soil, int), np.ones(len(xs), int)])
    P = make_particles(X, RR, density=s["density"], blocked=np.concatenate(
        [fixed, np.zeros(len(xs), bool)]), species=sp, dtype=np.dtype(cfg["output"]["precision"]))
    P, cl = make_clumps(P, [np.arange(n_soil, len(X))])
    M = float(cl.mass[0])
    F_applied = sh["N"] - M * 9.81
    if not F_applied > 0:
        raise ValueError(f"shoe.N = {sh['N']} N is below the shoe's weight ({M * 9.81:.3g} N)")
    cl = drivers.drive(cl, 0, x=drivers.velocity(0.0), y=drivers.force(-F_applied))
    kc = cfg["contact"]
    sim = Simulation.create(P, laws=laws(), species=species(cfg, cfg["cohesion"]["f0"]),
                            space=space(cfg, h0 + 0.1 * h0 + 2 * sh["d"]), clumps=cl,
                            dt_fraction=kc["dt_fraction"], engine=cfg["output"]["engine"])
    # the stick branch's explicit bound: Simulation.create warns above S = 2, naming K_t and
    # dt (here contact.K_t and contact.dt_fraction); S_t is the largest S of its pairs
    stab = sim.tangential_stability()
    S_t = float(stab[0]["S"]) if stab else 0.0
    return sim, dict(n_soil=int(np.sum(~fixed)), n_fixed=int(fixed.sum()), h0=h0, S_t=S_t,
                     base_top=base_top, shoe_mass=M, removed=int(np.sum(~keep)),
                     n=int(P.n))


def tangential_stability(K_t, dt, m1, m2):
    """Explicit-step number of the regularized Coulomb law (eq. 2.16) on a pair of disks:

    S = K_t δt (1/m_1 + 1/m_2 + R_1²/I_1 + R_2²/I_2) = 3 K_t δt (1/m_1 + 1/m_2)

    (disks, I = m R²/2: the rotations triple the tangential compliance); stable for S < 2.
    A thin wrapper of :func:`dem_jax.timestep.stick_number` (what ``Simulation.create``
    checks for every species pair). K_t [N·s/m], δt [s], masses [kg]; S [-]."""
    from ..timestep import stick_number

    for name, v in (("K_t", K_t), ("dt", dt), ("m1", m1), ("m2", m2)):
        if not v > 0:
            raise ValueError(f"tangential_stability: {name} must be > 0, got {v!r}")
    return float(stick_number("viscous", K_t, dt, 3.0 / m1, 3.0 / m2))


def set_shoe_velocity(sim, v):
    st = sim.state
    cl = dataclasses.replace(st.clumps, velocity=st.clumps.velocity.at[0, 0].set(v))
    sim.state = dataclasses.replace(st, clumps=cl)


@dataclasses.dataclass
class TrafficResult:
    travel: np.ndarray   # [m]
    R_h: np.ndarray      # [N], > 0 resists the motion
    R_h_avg: np.ndarray  # moving average over shoe.window [N]
    dh: np.ndarray       # shoe vertical displacement since the travel began [m]
    eta: np.ndarray
    summary: dict


def moving_average(y, n):
    """Centred moving average over n samples (shrinking at the ends)."""
    if n <= 1:
        return np.asarray(y, float).copy()
    y = np.asarray(y, float)
    c = np.concatenate([[0.0], np.cumsum(y)])
    k = np.arange(len(y))
    lo, hi = np.maximum(k - n // 2, 0), np.minimum(k + n - n // 2, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


def block_sem(y, n):
    """Standard error of the mean of correlated samples y from the means of consecutive
    blocks of n samples: std(block means, ddof=1) / sqrt(n_blocks) (a trailing partial
    block is left out); nan with fewer than 2 blocks."""
    y = np.asarray(y, float)
    n = max(1, int(n))
    nb = len(y) // n
    if nb < 2:
        return float("nan")
    b = y[:nb * n].reshape(nb, n).mean(axis=1)
    return float(b.std(ddof=1) / np.sqrt(nb))


def drive(sim, info, cfg, progress=True) -> TrafficResult:
    from .. import analysis
    sh = cfg["shoe"]
    dt = float(sim.params.dt)
    every = max(1, int(round(sh["frame"] / dt)))
    if sh["settle"] > 0:
        n = max(1, int(round(sh["settle"] / dt / every))) * every
        sim.run(n, every=every, fields=("t",), progress=False)
    set_shoe_velocity(sim, sh["velocity"])
    y0 = float(sim.state.clumps.point[0, 1])
    n_frames = int(np.ceil(sh["travel"] / sh["velocity"] / (every * dt)))
    rows = []
    with progress_bar(progress, n_frames * every,
                      desc=f"shoe F0={cfg['cohesion']['f0']:g}") as bar:
        for k in range(n_frames):
            sim.run(every, every=every, fields=("t",), progress=False)
            st = sim.state
            rows.append(((k + 1) * every * dt * sh["velocity"],
                         -float(st.clump_force[0, 0]), float(st.clumps.point[0, 1]) - y0,
                         analysis.cohesion_index(st)))
            bar.update(every)
            bar.set_postfix(R_h=f"{rows[-1][1]:.0f}", dh=f"{rows[-1][2] * 1e3:.2f}mm")
    a = np.array(rows, float)
    xt, Rh, dh, eta = a.T
    step_x = every * dt * sh["velocity"]
    n_win = int(round(sh["window"] / step_x))
    avg = moving_average(Rh, n_win)
    steady = xt >= sh["steady"]
    c = cfg["cohesion"]
    summary = dict(f0=c["f0"], D0=c["D0"], fixed_fraction=cfg["soil"]["fixed_fraction"],
                   R_h_mean=float(Rh[steady].mean()), R_h_std=float(Rh[steady].std()),
                   R_h_sem=float(Rh[steady].std() / np.sqrt(steady.sum())),
                   R_h_sem_block=block_sem(Rh[steady], n_win),
                   dh_final=float(dh[-1]), eta=float(eta[steady].mean()),
                   mobile_height=float(info["h0"] - info["base_top"])
                   * (1 - cfg["soil"]["fixed_fraction"]), h0=info["h0"],
                   steps=int(len(xt) * every), dt=dt, engine=sim.engine_used())
    return TrafficResult(xt, Rh, avg, dh, eta, summary)


def run_config(cfg, out, progress=True) -> dict:
    from .. import io as dio
    check(cfg)
    progress = progress and cfg["output"]["progress"]
    t0 = time.perf_counter()
    tex = prepare_texture(cfg, cache_dir=os.path.dirname(os.path.abspath(out)), progress=progress)
    t1 = time.perf_counter()
    sim, info = build(cfg, tex)
    res = drive(sim, info, cfg, progress=progress)
    wall = time.perf_counter() - t1
    res.summary.update(n=info["n"], n_soil=info["n_soil"], wall_s=wall, S_t=info["S_t"],
                       texture_s=float(tex["time_s"]), total_s=time.perf_counter() - t0,
                       particle_steps_per_s=info["n"] * res.summary["steps"] / max(wall, 1e-9))
    os.makedirs(out, exist_ok=True)
    import h5py
    with h5py.File(os.path.join(out, "traffic.h5"), "w") as f:
        for name, u in dict(travel="m", R_h="N", R_h_avg="N", dh="m", eta="-").items():
            f.create_dataset(name, data=getattr(res, name)).attrs["unit"] = u
        for k, v in res.summary.items():
            f.attrs[k] = v
        f.attrs["config"] = json.dumps(cfg)
    if cfg["output"]["vtu"]:
        P = sim.state.particles
        dio.write_vtu(os.path.join(out, "final"), np.asarray(P.x), np.asarray(P.radius),
                      point_data={"v": np.asarray(P.v)})
    if cfg["output"]["plots"]:
        plot_run(res, os.path.join(out, "traffic.png"))
    return res.summary


def plot_run(res, path):
    """R_h and Δh against the travel (fig. 4.25a, 4.26)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].plot(res.travel * 100, res.R_h, lw=0.5, c="0.6")
    ax[0].plot(res.travel * 100, res.R_h_avg)
    ax[0].set(xlabel="travel [cm]", ylabel="R_h [N]", title=f"F° = {res.summary['f0']:g} N")
    ax[1].plot(res.travel * 100, res.dh * 1e3)
    ax[1].set(xlabel="travel [cm]", ylabel="Δh [mm]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fit_K(f0, R, sem=None, errors=False):
    """Least-squares ⟨R_h⟩ = K F° + R_0 (eq. 4.3): (K [-], R_0 [N]). ``sem``: the standard
    error of each ⟨R_h⟩ [N]; where every one is finite and > 0 the fit is weighted by
    1/sem². ``errors=True`` also returns the standard errors (K_se, R_0_se) from the
    covariance (weighted: from the given sem; unweighted: from the residuals, NaN for
    two points)."""
    f0, R = np.asarray(f0, float), np.asarray(R, float)
    if len(set(f0.tolist())) < 2:
        raise ValueError("fit_K needs at least two different F°")
    A = np.stack([f0, np.ones_like(f0)], axis=1)
    s = None if sem is None else np.asarray(sem, float)
    weighted = s is not None and bool(np.all(np.isfinite(s) & (s > 0)))
    w = 1.0 / s**2 if weighted else np.ones_like(R)
    C = np.linalg.inv(A.T @ (A * w[:, None]))
    K, R0 = C @ (A.T @ (w * R))
    if not errors:
        return float(K), float(R0)
    if not weighted:
        dof = len(R) - 2
        C = C * (np.sum((R - A @ [K, R0]) ** 2) / dof if dof > 0 else np.nan)
    return float(K), float(R0), float(np.sqrt(C[0, 0])), float(np.sqrt(C[1, 1]))


def summarize(cfg, results, out) -> dict:
    """⟨R_h⟩ against F° with the fit ⟨R_h⟩ = K F° + R_0 per mobile thickness (fig. 4.25b,
    4.27); writes ``traffic.json``, ``traffic.csv`` and ``traffic.png``."""
    fr = sorted({r["fixed_fraction"] for r in results})
    series = []
    for q in fr:
        rs = sorted((r for r in results if r["fixed_fraction"] == q), key=lambda r: r["f0"])
        row = dict(fixed_fraction=q, f0=[r["f0"] for r in rs],
                   R_h_mean=[r["R_h_mean"] for r in rs], R_h_sem=[r["R_h_sem"] for r in rs],
                   R_h_sem_block=[r.get("R_h_sem_block", float("nan")) for r in rs],
                   dh_final=[r["dh_final"] for r in rs],
                   mobile_height=float(np.mean([r["mobile_height"] for r in rs])))
        if len(set(row["f0"])) >= 2:
            # weighted by the block errors (frames are correlated: R_h_sem is too small)
            row["K"], row["R_0"], row["K_se"], row["R_0_se"] = fit_K(
                row["f0"], row["R_h_mean"], row["R_h_sem_block"], errors=True)
        series.append(row)
    with open(os.path.join(out, "traffic.json"), "w") as f:
        json.dump(series, f, indent=1)
    with open(os.path.join(out, "traffic.csv"), "w") as f:
        f.write("fixed_fraction,f0_N,R_h_mean_N,R_h_sem_N,R_h_sem_block_N,dh_final_m\n")
        for row in series:
            for k in range(len(row["f0"])):
                f.write(f"{row['fixed_fraction']:g},{row['f0'][k]:g},{row['R_h_mean'][k]:.6g},"
                        f"{row['R_h_sem'][k]:.6g},{row['R_h_sem_block'][k]:.6g},"
                        f"{row['dh_final'][k]:.6g}\n")
    if cfg["output"]["plots"]:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(4.5, 3.6))
        for row in series:
            ax.errorbar(row["f0"], row["R_h_mean"], row["R_h_sem_block"], fmt="o",
                        label=f"mobile {row['mobile_height'] * 100:.0f} cm")
            if "K" in row:
                f0 = np.linspace(0, max(row["f0"]), 10)
                ax.plot(f0, row["K"] * f0 + row["R_0"], "-", lw=0.8,
                        c=ax.lines[-1].get_color() if ax.lines else None)
        ax.set(xlabel="F° [N]", ylabel="⟨R_h⟩ [N]")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, "traffic.png"), dpi=110)
        plt.close(fig)
    return dict(series=series)
