"""Throughput of a 2D scene, the hopper (``hopper_quick.toml``) or the trafficability cell
(``--scene traffic``: ``traffic_quick.toml``), on the native and the JAX engine side by
side, in particle-steps per CPU second of the process.

hopper: :func:`dem_jax.scenes.hopper.build` of each run of the file's campaign (dry, then
wet: capillary bridges, w = 0.5 %) on its deposit texture (``prepare_texture``, cached in
``--cache DIR``; made first when absent, by the engine 'auto' picks: native), the door
opened at the start of the timed steps (``open_door``), as ``discharge`` runs it.
traffic: :func:`dem_jax.scenes.traffic.build` of each run (F° = 0, 10, 20 N; ``--runs 1``:
the first) on its dry texture (``--stack K``: the soil copied K times on top of itself, a
cell of K times the grains without a deposit of its own), the shoe (a clump) set moving at
``shoe.velocity`` at the start of the warm-up steps, as ``drive`` runs it after settling. Each engine runs the
same state: ``--warm`` steps (compilation), then ``--steps`` timed steps in
calls of ``--every`` steps (``Simulation.run``, recording the clock only). Particle-steps
count every grain (the blocked floor disks included). CPU time is the process's
(``time.process_time``: all threads, XLA's included); the load average is printed with it
(a shared machine: compare the ratio, taken in one run).

Usage: DEM_JAX_THREADS=1 python benchmarks/native_2d.py [--scene hopper|traffic]
       [--config FILE] [--cache DIR] [--steps 2000] [--warm 200] [--every 200]
       [--jax-steps K] [--runs K]
Prints one CSV line per (run, engine): run,engine,N,steps,cpu_s,wall_s,Mps_cpu,Mps_wall,
listed_pairs,bonded,load1, then the native/JAX ratio per run.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

COLS = "run,engine,N,steps,cpu_s,wall_s,Mps_cpu,Mps_wall,listed_pairs,bonded,load1"


def timed(sim, steps, every):
    c0, w0 = time.process_time(), time.perf_counter()
    sim.run(steps, every=every, fields=("t",), progress=False)
    float(sim.state.t)  # (synchronised)
    return time.process_time() - c0, time.perf_counter() - w0


def _hopper(c, cache):
    from dem_jax.scenes import hopper
    tex = hopper.prepare_texture(c, cache_dir=cache, progress=False)

    def make():
        sim, _ = hopper.build(c, tex)
        hopper.open_door(sim, c, float(sim.state.t))
        return sim
    return make


def _traffic(c, cache, stack=1):
    from dem_jax.scenes import traffic
    tex = traffic.prepare_texture(c, cache_dir=cache, progress=False)
    if stack > 1:  # the soil copied `stack` times on top of itself (the base row once)
        x, R, fixed = tex["x"], tex["R"], tex["fixed"]
        top = float(np.max(x[fixed, 1] + R[fixed]))
        dh = tex["h0"] - top + 1e-4
        soil = ~fixed
        xs = [x] + [x[soil] + [0.0, k * dh] for k in range(1, stack)]
        tex = dict(tex, x=np.concatenate(xs), R=np.concatenate([R] + [R[soil]] * (stack - 1)),
                   fixed=np.concatenate([fixed] + [fixed[soil]] * (stack - 1)),
                   h0=tex["h0"] + (stack - 1) * dh)

    def make():
        sim, _ = traffic.build(c, tex)
        traffic.set_shoe_velocity(sim, c["shoe"]["velocity"])
        return sim
    return make


SCENES = {"hopper": _hopper, "traffic": _traffic}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="hopper", choices=sorted(SCENES))
    ap.add_argument("--config", default=None, help="default: SCENE_quick.toml")
    ap.add_argument("--cache", default=None,
                    help="texture cache (default ~/.cache/dem_jax/SCENE_textures)")
    ap.add_argument("--runs", type=int, default=None, help="the first K runs of the campaign")
    ap.add_argument("--stack", type=int, default=1,
                    help="traffic: the soil stacked K times (N of a larger cell without its "
                         "deposit, e.g. 4: ~900 soil disks, 46 cm, as traffic.toml)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--jax-steps", type=int, default=None,
                    help="timed steps of the JAX engine (default --steps)")
    ap.add_argument("--warm", type=int, default=200)
    ap.add_argument("--every", type=int, default=200)
    a = ap.parse_args()
    from dem_jax import config
    cfg = config.load(a.config or f"{a.scene}_quick.toml")
    cache = a.cache or os.path.join(os.path.expanduser("~"), ".cache", "dem_jax",
                                    f"{a.scene}_textures")
    os.makedirs(cache, exist_ok=True)
    print(COLS)
    rows = []
    for name, c in config.runs(cfg)[:a.runs]:
        make = (_traffic(c, cache, a.stack) if a.scene == "traffic"
                else SCENES[a.scene](c, cache))
        for engine in ("native", "jax"):
            sim = make()
            sim.engine = engine
            assert sim.engine_used() == engine, (engine, sim.engine_used())
            sim.run(a.warm, every=a.warm, fields=("t",), progress=False)
            n = a.steps if engine == "native" or a.jax_steps is None else a.jax_steps
            cpu, wall = timed(sim, n, min(a.every, n))
            st = sim.state
            N = st.particles.n
            listed = int(np.sum(np.asarray(st.nbrs.idx[0]) < N))
            bonded = int(np.sum(np.asarray(st.pair.get("bonded", np.zeros(1))) > 0))
            row = dict(run=name or "-", engine=engine, N=N, steps=n, cpu_s=cpu, wall_s=wall,
                       Mps_cpu=N * n / cpu / 1e6, Mps_wall=N * n / wall / 1e6,
                       listed_pairs=listed, bonded=bonded, load1=os.getloadavg()[0])
            rows.append(row)
            print(",".join(f"{row[k]:.4g}" if isinstance(row[k], float) else str(row[k])
                           for k in COLS.split(",")), flush=True)
    for name in dict.fromkeys(r["run"] for r in rows):
        r = {x["engine"]: x for x in rows if x["run"] == name}
        print(f"{name}: native / jax = {r['native']['Mps_cpu'] / r['jax']['Mps_cpu']:.1f}x "
              f"(CPU), {r['native']['Mps_wall'] / r['jax']['Mps_wall']:.1f}x (wall)")


if __name__ == "__main__":
    main()
