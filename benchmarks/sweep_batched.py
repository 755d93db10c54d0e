"""One batched call of the direct-shear sweep (``calibration.sweep``: 8 water contents in one
jitted call, ``mode='vmap'`` and ``mode='map'``) against the same 8 runs one after the other
(one jitted single run, called 8 times), on the CPU and, when one is present, on a GPU.

The scene is a reduced direct shear (``--n`` grains of table 3.3 on a hexagonal lattice, grown
by 10 % so that they touch from the first step, in a cell scaled to hold them; σ = 300 Pa,
RAY bridges, the shear of ``--distance`` mean diameters), float32 by default (``--x64`` for
float64). Compile and run are timed apart: the first call compiles (and runs), the second
only runs. Prints one CSV line per device:

    device,precision,n,runs,steps,vmap_compile_s,vmap_run_s,map_compile_s,map_run_s,
    seq_compile_s,seq_run_s,ratio_vmap,ratio_map

ratio_X = seq_run_s / X_run_s (> 1: the batched call is faster than the loop). A device other
than the CPU is skipped with a note when absent (exit 0).

Usage: python benchmarks/sweep_batched.py [--n 200] [--runs 8] [--distance 0.3] [--x64]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def scene(n, distance, frames, x64):
    """(cfg, texture) of the reduced shear test."""
    from dem_jax import config, prepare
    from dem_jax.scenes import direct_shear as ds
    d = prepare.TABLE_3_3.sample(n, 0)
    Rc = 1.6e-3 * (n / 0.6) ** (1.0 / 3.0) * 0.5  # cell ≈ as wide as the sample is high
    x, R = prepare.lattice(prepare.Cylinder(radius=Rc), d, seed=1, packing="hexagonal",
                           jitter=0.2)
    x[:, 1] -= (x[:, 1] - R).min()
    R = 1.1 * R
    x[:, 1] += 0.1 * R.max() / 1.1
    r_out = float((np.hypot(x[:, 0], x[:, 2]) + R).max())
    dt = np.float64 if x64 else np.float32
    tex = dict(x=x.astype(dt), R=R.astype(dt), floor=0.0, lid=float((x[:, 1] + R).max()),
               radius=r_out - 0.02 * float(R.min()), phi=0.5)
    raw = {"scene": "direct_shear", "sample": {"n": n}, "cell": {"diameter": 2 * tex["radius"]},
           "shear": dict(velocity=0.05, distance=distance, window=0.0, frames=frames,
                         settle=2e-4),
           "output": {"engine": "jax", "vtu": False, "plots": False, "progress": False}}
    return config.validate(raw, ds.SCHEMA, "direct_shear"), tex


def measure(cfg, tex, runs, device):
    import jax
    from calibration.sweep import Runner, batched, stack_states
    ws = np.linspace(0.0, 0.02, runs)
    with jax.default_device(device):
        r = Runner(cfg, tex, ws.max())
        states = [jax.device_put(r.state(w, 300.0), device) for w in ws]
        batch = jax.device_put(stack_states(states), device)
        g = jax.jit(r.one)

        def block(out):
            jax.block_until_ready(out)
            return out

        res, overflow = {}, False
        for mode in ("vmap", "map"):
            f = batched(r.one, mode, 1)
            t = time.perf_counter()
            out = block(f(batch))
            first = time.perf_counter() - t
            t = time.perf_counter()
            out = block(f(batch))
            run = time.perf_counter() - t
            res[f"{mode}_compile_s"], res[f"{mode}_run_s"] = first - run, run
            overflow |= bool(np.any(np.asarray(out[0].nbrs.did_buffer_overflow)))
        t = time.perf_counter()
        block(g(states[0]))
        s_first = time.perf_counter() - t
        t = time.perf_counter()
        for s in states:
            o = block(g(s))
            overflow |= bool(np.asarray(o[0].nbrs.did_buffer_overflow))
        s_run = time.perf_counter() - t
    steps = r.n_settle + r.n_frames * r.every
    return dict(res, seq_compile_s=s_first - s_run / runs, seq_run_s=s_run, steps=steps,
                overflow=overflow)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="grains")
    ap.add_argument("--runs", type=int, default=8, help="water contents in the batch")
    ap.add_argument("--distance", type=float, default=0.3, help="shear distance / <D>")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)  # the grains' arrays carry the precision
    cfg, tex = scene(a.n, a.distance, a.frames, a.x64)
    prec = "float64" if a.x64 else "float32"
    cols = ("vmap_compile_s", "vmap_run_s", "map_compile_s", "map_run_s", "seq_compile_s",
            "seq_run_s")
    print("device,precision,n,runs,steps," + ",".join(cols) + ",ratio_vmap,ratio_map",
          flush=True)
    targets = [("cpu", jax.devices("cpu")[0])]
    try:
        targets.append(("gpu", jax.devices("gpu")[0]))
    except RuntimeError:
        print("# no GPU: GPU part skipped", flush=True)
    for name, dev in targets:
        m = measure(cfg, tex, a.runs, dev)
        kind = getattr(dev, "device_kind", name).replace(",", " ")
        print(f"{kind},{prec},{a.n},{a.runs},{m['steps']},"
              + ",".join(f"{m[c]:.3f}" for c in cols)
              + f",{m['seq_run_s'] / m['vmap_run_s']:.2f},{m['seq_run_s'] / m['map_run_s']:.2f}"
              + ("  # neighbour list overflowed: raise the capacity" if m["overflow"] else ""),
              flush=True)


if __name__ == "__main__":
    main()
