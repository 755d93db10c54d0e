"""Section ``unused_physics``: the cost of physics that is present but does nothing.

The dry peer scene (``pack_N.xyzr``, N = 4000; 1000 in quick; model of
``peer_throughput.build``: linear spring, damping, spring–slider friction) is built five
times in one process (float32, 2 cores):

* ``absent``      — no rolling law, no cohesion law, no orientation (the peer model);
* ``rolling0``    — ``rolling="rolling"`` with μ_roll = 0, K_roll = 0 (zero moment);
* ``cohesion0``   — ``cohesion="uniform"`` with f0 = 0, D_form = D_rupt = 0 (zero force,
  no extra list range);
* ``orientation`` — ``orientation=True`` (quaternions integrated, nothing uses them);
* ``all0``        — the three together;
* ``absent_native`` — ``absent`` on the native engine (``dem_jax.native``, what
  ``Simulation.run`` uses for it by default; the other variants need the JAX engine).

The five first variants run on the JAX engine, so that their ratios measure the cost of
the laws in its trace; ``absent_native`` shows what leaving them out buys in practice.

Each variant is compiled and warmed up, then the timed runs alternate between variants
(absent, rolling0, ..., absent, rolling0, ...) ``repeats`` = 3 times, so that a slow phase of
this noisy machine hits every variant alike. Rows: particle-steps/s (median, min, max),
``ratio_to_absent`` (median throughput over that of ``absent``: < 1 means the present-but-
zero law costs time; ``absent`` itself is 1 by construction, and "absent costs nothing"
means ``absent`` is not slower than any variant beyond the spread), ``max_dx_vs_absent``
(largest position difference after the same steps: a zero law must not change the physics
beyond rounding) and the size of the per-pair state.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

import bench_common as bc

VARIANTS = {
    "absent": dict(rolling=None, cohesion=None, orientation=False, engine="jax"),
    "rolling0": dict(rolling="rolling", cohesion=None, orientation=False, engine="jax"),
    "cohesion0": dict(rolling=None, cohesion="uniform", orientation=False, engine="jax"),
    "orientation": dict(rolling=None, cohesion=None, orientation=True, engine="jax"),
    "all0": dict(rolling="rolling", cohesion="uniform", orientation=True, engine="jax"),
    "absent_native": dict(rolling=None, cohesion=None, orientation=False, engine="native"),
}


def unused_rows(packs, N, steps, chunk=500, repeats=3):
    """Child: build, warm up and time the variants alternately; yields one row each."""
    import jax
    import peer_throughput as pt
    x, R, lo, hi = pt.read_pack(os.path.join(packs, f"pack_{N}.xyzr"))
    sims, warm = {}, {}
    for name, kw in VARIANTS.items():
        t0 = time.perf_counter()
        sims[name] = bc.peer_sim(x, R, lo, hi, **kw)
        sims[name].run(chunk, every=chunk, fields=("t",), progress=False)
        warm[name] = time.perf_counter() - t0
    walls = {k: [] for k in sims}
    for _ in range(repeats):
        for name, sim in sims.items():
            walls[name].append(bc.timed_run(sim, steps, chunk)[0])
    x_ref = np.asarray(sims["absent"].state.particles.x, float)
    base = N * steps / bc.median(walls["absent"])
    prec = "float64" if jax.config.jax_enable_x64 else "float32"
    def spread(w):
        return (max(w) - min(w)) / bc.median(w)

    for name, sim in sims.items():
        med = N * steps / bc.median(walls[name])
        noise = max(spread(walls[name]), spread(walls["absent"]))
        cost = 1.0 - med / base
        verdict = ("reference" if name == "absent" else
                   f"native engine: {med / base:.1f}x the JAX engine" if name == "absent_native"
                   else
                   f"costs {100 * cost:.1f} % (beyond the spread {100 * noise:.1f} %)"
                   if cost > noise else
                   f"within noise ({100 * cost:+.1f} %, spread {100 * noise:.1f} %)")
        yield dict(case=name, precision=prec, N=N, steps=steps, repeats=repeats,
                   particle_steps_per_s=round(med, 1),
                   particle_steps_per_s_min=round(N * steps / max(walls[name]), 1),
                   particle_steps_per_s_max=round(N * steps / min(walls[name]), 1),
                   ratio_to_absent=round(med / base, 4),
                   spread=round(spread(walls[name]), 4),
                   max_dx_vs_absent=float(np.max(np.abs(np.asarray(sim.state.particles.x, float)
                                                        - x_ref))),
                   pair_state=",".join(sorted(sim.state.pair)) or "-",
                   compile_and_warmup_s=round(warm[name], 2), verdict=verdict,
                   **VARIANTS[name])


def run(quick: bool, *, out="out/bench", log=print, **_) -> list[dict]:
    N = 1000 if quick else 4000
    packs = bc.ensure_packs([N], Path(out) / "packs", log=log)
    if packs is None:
        return [dict(case="skipped", note="no pack and no lmp")]
    rows, status = bc.child("unused_physics", "unused_rows",
                            dict(packs=str(packs), N=N, steps=500 if quick else 2000),
                            cores=2, timeout=900 if quick else 2400)
    for r in rows:
        log(f"  {r['case']:12s} {r['particle_steps_per_s'] / 1e6:.3f} M ps/s  ratio "
            f"{r['ratio_to_absent']:.3f}  spread {r['spread']:.3f}  max|dx| "
            f"{r['max_dx_vs_absent']:.2e} m")
    if status != "ok":
        log(f"  unused_physics: {status}")
        rows.append(dict(case="failed", note=status))
    return rows


def plot(rows, out_dir):
    plt = bc.pyplot()
    rs = [r for r in rows if "ratio_to_absent" in r]
    if not rs:
        return []
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    names = [r["case"] for r in rs]
    med = np.array([r["particle_steps_per_s"] for r in rs]) / 1e6
    lo = med - np.array([r["particle_steps_per_s_min"] for r in rs]) / 1e6
    hi = np.array([r["particle_steps_per_s_max"] for r in rs]) / 1e6 - med
    ax.bar(names, med, yerr=[lo, hi], capsize=4, color=["C0"] + ["C1"] * (len(rs) - 1))
    for k, r in enumerate(rs):
        ax.text(k, med[k] * 0.5, f"{r['ratio_to_absent']:.3f}", ha="center", color="w")
    ax.set_ylabel("M particle-steps / s")
    ax.set_title(f"Absent vs present-but-zero physics (N = {rs[0]['N']}, "
                 f"{rs[0]['precision']}, 3 alternating repeats)", fontsize=9)
    p = bc.save_figure(fig, out_dir, "unused_physics.png")
    return [p]
