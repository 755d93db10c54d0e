"""Section ``compile_time``: compilation time per contact model and size.

Scenes: a dense simple-cubic lattice bed (``bench_common.lattice_bed``: touching 1 mm
spheres, 10 layers, five walls; no LAMMPS pack needed) of N = 1000, 4000, 16000 (quick:
1000), float32. Models:

* ``dry_linear``     — linear + damping + regularized Coulomb (no pair state);
* ``hertz``          — Hertz + damping + spring–slider;
* ``spring_slider``  — linear + damping + spring–slider (the peer model);
* ``wet_capillary``  — spring–slider + Soulié capillary bridges with a fixed volume V_b;
* ``liquid_RES+``    — spring–slider + capillary bridges managed by the RES+ liquid model.

compile_s = wall time of the first ``sim.run(200, every=200)`` minus that of a second,
identical call (the first traces and compiles the chunk, the second only runs it);
``create_s`` is ``Simulation.create`` (list allocation and the jitted a(0)), ``run_s`` the
second call. One process per model (quick: one for all), sizes in increasing order. A
persistent compilation cache (``JAX_COMPILATION_CACHE_DIR``) would turn these into cache
loads: its setting is reported in the machine description (XLA_FLAGS) and should be unset.
"""

from __future__ import annotations

import time

import numpy as np

import bench_common as bc

MODELS = ("dry_linear", "hertz", "spring_slider", "wet_capillary", "liquid_RES+")
NS_FULL = (1000, 4000, 16000)
NS_QUICK = (1000,)


def _sim(model, N):
    import warnings
    import dem_jax as dj
    x, R, lo, hi = bc.lattice_bed(N)
    P = dj.make_particles(x, R, density=2500.0)
    sp, wp = bc.peer_species(R)
    tang = "coulomb" if model == "dry_linear" else "spring_slider"
    normal = "hertz" if model == "hertz" else "linear"
    cohesion = {"wet_capillary": "capillary", "liquid_RES+": "capillary_liquid"}.get(model)
    if normal == "hertz":
        sp = {k: v for k, v in sp.items() if k != "K_n"}
        sp.update(E=1e8, nu=0.3)
    if cohesion:
        sp.update(theta=0.0, gamma=0.072, D_form=0.0)
    if cohesion == "capillary":
        sp["V_b"] = 1e-12
    kw = {}
    if model == "liquid_RES+":
        kw = dict(liquid=dj.Liquid("RES+"), liquid_volume=1e-12 * len(x), max_bridge_volume=2e-12)
    laws = dj.InteractionModel(normal, dj.Damping(allow_attractive=True), tangential=tang,
                               cohesion=cohesion)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return dj.Simulation.create(P, laws=laws, species=sp, wall_params=wp,
                                    walls=dj.box_walls(lo, hi), dt=1e-6, skin=0.1e-3, **kw), len(x)


def compile_rows(models, ns, steps=200):
    """Child: yields one row per (model, N)."""
    import jax
    prec = "float64" if jax.config.jax_enable_x64 else "float32"
    for model in models:
        for N in ns:
            t0 = time.perf_counter()
            sim, n = _sim(model, N)
            t1 = time.perf_counter()
            sim.run(steps, every=steps, fields=("t",), progress=False)
            t2 = time.perf_counter()
            sim.run(steps, every=steps, fields=("t",), progress=False)
            t3 = time.perf_counter()
            yield dict(case=model, precision=prec, N=n, steps=steps,
                       create_s=round(t1 - t0, 3), first_run_s=round(t2 - t1, 3),
                       run_s=round(t3 - t2, 3), compile_s=round((t2 - t1) - (t3 - t2), 3),
                       pairs=int(np.sum(np.asarray(sim.state.nbrs.idx[0]) < n)),
                       peak_rss_MB=round(bc.peak_rss_bytes() / 2**20, 1))


def run(quick: bool, *, out="out/bench", log=print, **_) -> list[dict]:
    ns = NS_QUICK if quick else NS_FULL
    groups = [MODELS] if quick else [(m,) for m in MODELS]
    rows = []
    for models in groups:
        got, status = bc.child("compile_time", "compile_rows",
                               dict(models=list(models), ns=list(ns)), cores=2,
                               timeout=900 if quick else 1800)
        for r in got:
            log(f"  {r['case']:14s} N={r['N']:6d}: compile {r['compile_s']:6.2f} s "
                f"(create {r['create_s']:.2f} s, run {r['run_s']:.2f} s)")
        rows += got
        if status != "ok":
            log(f"  compile_time {models}: {status}")
            rows.append(dict(case=",".join(models), note=status))
    return rows


def plot(rows, out_dir):
    plt = bc.pyplot()
    rs = [r for r in rows if "compile_s" in r]
    if not rs:
        return []
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for m in dict.fromkeys(r["case"] for r in rs):
        pts = sorted((r["N"], r["compile_s"]) for r in rs if r["case"] == m)
        ax.plot(*zip(*pts), "o-", label=m)
    ax.set_xscale("log")
    ax.set_xlabel("N")
    ax.set_ylabel("compile time [s]")
    ax.set_title("First sim.run minus second identical run")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    p = bc.save_figure(fig, out_dir, "compile_time.png")
    return [p]
