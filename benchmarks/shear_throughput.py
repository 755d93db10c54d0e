"""Throughput of the dry direct shear scene (two shear-box halves, floor, force-driven lid,
the upper half and the lid driven along X): native against JAX engine.

The scene is :func:`dem_jax.scenes.direct_shear.build` of a shipped config (w = 0) on its
prepared texture when ``--cache`` holds it (``prepare_texture``'s cache), else on a loose
lattice texture (tests/test_native_walls.py ``lattice_texture``: no contacts at the start,
fewer listed pairs than a dense sample, so a lower bound on the work per grain). Each engine
runs a warm-up chunk (compilation), then ``--steps`` steps are timed. ``--settle K``: both
engines start from the state after K native steps (the lattice grains fallen onto the
floor under the loaded lid: a bed with contacts).

Usage: python benchmarks/shear_throughput.py [--config low_stress_shear_quick.toml]
       [--steps 300] [--cache DIR] [--settle K] [--x64] [--engines jax native]
Prints one CSV line per engine: engine,precision,N,steps,wall_s,particle_steps_per_s,pairs,
texture.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="low_stress_shear_quick.toml")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--cache", default=None, help="texture cache of prepare_texture")
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--engines", nargs="+", default=["jax", "native"])
    ap.add_argument("--settle", type=int, default=0, help="native steps before timing")
    a = ap.parse_args(argv)
    import jax
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    from dem_jax import config
    from dem_jax.scenes import direct_shear as ds
    cfg = config.load(a.config)
    cfg = [c for _, c in config.runs(cfg) if c["liquid"]["w"] == 0.0][0]  # the first dry run
    path = a.cache and os.path.join(a.cache, f"texture_{ds._texture_key(cfg)}.npz")
    if path and os.path.exists(path):
        tex, kind = ds.prepare_texture(cfg, a.cache, progress=False), "prepared"
    else:
        sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
        from test_native_walls import lattice_texture
        tex, kind = lattice_texture(cfg), "lattice"
    if not a.x64:
        tex = dict(tex, x=np.asarray(tex["x"], np.float32), R=np.asarray(tex["R"], np.float32))
    N = len(tex["R"])
    prec = "float64" if a.x64 else "float32"
    settled = None
    if a.settle:
        sim, _ = ds.build(dict(cfg, output=dict(cfg["output"], engine="native")), tex)
        sim.run(a.settle, every=min(a.settle, 1000), fields=("t",), progress=False)
        settled, kind = sim.state, f"{kind}+{a.settle} settle"
    for engine in a.engines:
        c = dict(cfg, output=dict(cfg["output"], engine=engine))
        sim, _ = ds.build(c, tex)
        if settled is not None:
            sim.state = settled
        chunk = min(a.steps, 100)
        sim.run(chunk, every=chunk, fields=("t",), progress=False)  # compile, warm up
        t0 = time.perf_counter()
        sim.run(a.steps, every=chunk, fields=("t",), progress=False)
        wall = time.perf_counter() - t0
        pairs = int(np.sum(np.asarray(sim.state.nbrs.idx[0]) < N))
        print(f"{sim.engine_used()},{prec},{N},{a.steps},{wall:.3f},{N * a.steps / wall:.1f},"
              f"{pairs},{kind}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
