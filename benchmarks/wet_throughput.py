"""Wet throughput of the native engine: particle-steps/s of a bed of Soulié bridges.

Scene (as YADE's ``viscelcap_wet``, see peer_throughput.py ``build``): N spheres of
d = 1 mm on a cubic lattice of spacing 0.995 d (each grain touches its six neighbours) in a
box of five plane walls, linear spring + viscous damping + spring-slider, Soulié bridges
(θ = 0, γ = 0.072 N/m) formed at contact during a warm-up chunk, after which every radius
shrinks by 3 % so that the bridges are stretched (gap 0.025 d < D_rupt) and their force acts.
Two cohesion set-ups: ``capillary`` (constant bridge volume V_b = 1e-12 m³, YADE's) and
``RES+`` (``capillary_liquid``: the volumes managed by the RES+ liquid model, the same total
liquid). One configuration per child process (the thread count is fixed at trace time).

Usage: python benchmarks/wet_throughput.py [--n 16000] [--steps 1000] [--threads 1 2]
       [--cases capillary RES+] [--x64]
Prints one CSV line per configuration:
case,precision,N,threads,steps,wall_s,particle_steps_per_s,cpu_s,bridges
(cpu_s: the process's CPU time over the timed steps, less sensitive than the wall time to
other processes on a shared machine; ``$DEM_JAX_NATIVE_LIB`` times another build of the kernel, e.g. an older one.)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def lattice_bed(n, d=1e-3, spacing=0.995, seed=0):
    """About n grain centres on a cubic lattice (spacing × d), 1 % jitter-free, and the box."""
    side = int(round(n ** (1.0 / 3.0)))
    nz = int(np.ceil(n / (side * side)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(nz), np.arange(side), indexing="ij"),
                 -1).reshape(-1, 3)[:n]
    x = (g + 0.5) * spacing * d
    R = np.full(len(x), d / 2)
    lo = np.zeros(3)
    hi = np.array([side, nz + 2, side]) * spacing * d
    return x, R, lo, hi


def one(case, n, steps, x64):
    import jax
    if x64:
        jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, HERE)
    from peer_throughput import bridges, build, shrink
    x, R, lo, hi = lattice_bed(n)
    sim = build(x, R, lo, hi, wet=case == "capillary", liquid=None if case == "capillary"
                else case)
    sim.engine = "native"
    chunk = min(500, steps)
    sim.run(chunk, every=chunk, fields=("t",), progress=False)  # warm-up: bridges form
    shrink(sim)
    c0, t0 = time.process_time(), time.perf_counter()
    sim.run(steps, every=chunk, fields=("t",), progress=False)
    return time.perf_counter() - t0, time.process_time() - c0, bridges(sim)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--cases", nargs="+", default=["capillary", "RES+"])
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "THREADS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    prec = "float64" if a.x64 else "float32"
    if a.one:
        wall, cpu, nb = one(a.one[0], a.n, a.steps, a.x64)
        print(f"{a.one[0]},{prec},{a.n},{a.one[1]},{a.steps},{wall:.3f},"
              f"{a.n * a.steps / wall:.1f},{cpu:.3f},{nb}", flush=True)
        return 0
    print("case,precision,N,threads,steps,wall_s,particle_steps_per_s,cpu_s,bridges",
          flush=True)
    for case in a.cases:
        for th in a.threads:
            env = dict(os.environ, DEM_JAX_THREADS=str(th))
            cmd = [sys.executable, os.path.abspath(__file__), "--n", str(a.n), "--steps",
                   str(a.steps), "--one", case, str(th)] + (["--x64"] if a.x64 else [])
            subprocess.run(cmd, env=env, check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
