"""GPU throughput of the peer-scene model at N = 16 000, 256 000 and 1 000 000 grains.

For the device machine (one short prepared run): the peer model of
``peer_throughput.build`` (linear spring k_n = 1e4 N/m, damping, spring–slider μ = 0.5, five
walls, dt = 1e-6 s, skin 0.1 d) on a bed of 1 mm spheres placed on a jittered cubic lattice
in a box with a square base (a lattice, not the LAMMPS-settled packs, which exist only up to
64 000 grains), timed over ``--steps`` steps after a warm-up chunk that compiles, in
float32 and float64 (one child process each: x64 is process-global). The JAX engine runs
on the GPU (the native engine is CPU-only). Prints one CSV line per (precision, N):
device,precision,N,steps,wall_s,particle_steps_per_s,pairs — and exits 0 with a note when
no GPU is present (``--allow-cpu`` runs anyway, for a smoke test).

Usage: python benchmarks/gpu_throughput.py [--ns 16000 256000 1000000] [--steps 1000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def bed(N, d=1e-3, seed=0):
    """(x, R, lo, hi): N grains on a jittered cubic lattice, square base, Y up."""
    import dem_jax as dj
    side = int(np.ceil((N / 10.0) ** 0.5))  # ten layers or more, as the peer packs
    a = 1.05 * d
    layers = int(np.ceil(N / side**2))
    box = dj.prepare.Box((0.0, 0.0, 0.0), (side * a, (layers + 1) * a, side * a))
    x, R = dj.prepare.lattice(box, np.full(N, d), seed=seed, spacing=a, jitter=0.3)
    return x, R, np.array(box.lo), np.array(box.hi)


def child(ns, steps, allow_cpu):
    import jax
    dev = jax.devices()[0]
    if dev.platform == "cpu" and not allow_cpu:
        print("no GPU: skipped", flush=True)
        return
    sys.path.insert(0, HERE)
    import peer_throughput as pt
    prec = "float64" if jax.config.jax_enable_x64 else "float32"
    name = getattr(dev, "device_kind", dev.platform)
    for N in ns:
        x, R, lo, hi = bed(N)
        sim = pt.build(x, R, lo, hi)
        sim.engine = "jax"
        chunk = min(500, steps)
        try:
            wall = pt.measure(sim, steps, chunk=chunk)
        except Exception as e:  # noqa: BLE001 - e.g. out of memory: report and go on
            print(f"{name},{prec},{N},{steps},nan,nan,nan  # {type(e).__name__}: {e}"[:300],
                  flush=True)
            continue
        pairs = int(np.sum(np.asarray(sim.state.nbrs.idx[0]) < N))
        print(f"{name},{prec},{N},{steps},{wall:.3f},{N * steps / wall:.1f},{pairs}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ns", type=int, nargs="+", default=[16000, 256000, 1000000])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--allow-cpu", action="store_true", help="run even without a GPU")
    ap.add_argument("--child", choices=("float32", "float64"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        if a.child == "float64":
            import jax
            jax.config.update("jax_enable_x64", True)
        child(a.ns, a.steps, a.allow_cpu)
        return 0
    print("device,precision,N,steps,wall_s,particle_steps_per_s,pairs", flush=True)
    for prec in ("float32", "float64"):
        cmd = [sys.executable, os.path.abspath(__file__), "--child", prec, "--steps",
               str(a.steps), "--ns", *map(str, a.ns)] + (["--allow-cpu"] if a.allow_cpu else [])
        subprocess.run(cmd, check=False)
    return 0


if __name__ == "__main__":
    t0 = time.perf_counter()
    rc = main()
    print(f"# total {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    sys.exit(rc)
