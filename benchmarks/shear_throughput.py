"""Throughput of the direct shear scene (two shear-box halves, floor, force-driven lid, the
upper half and the lid driven along X; dry or wet with RAY bridges), native engine, in
million particle-steps per second; optionally two builds of the kernel side by side.

The scene is :func:`dem_jax.scenes.direct_shear.build` of a shipped config (the run of
``sample`` / ``cell`` of the file, σ = its first ``shear.sigma``) on its prepared texture
when ``--cache DIR`` holds it (``prepare_texture``'s cache file; ``--prepare`` makes it
there first: about 800 s for the 7307 grains of ``low_stress_shear.toml`` on one idle core),
else on a loose lattice texture (tests/test_native_walls.py ``lattice_texture``: no
contacts at the start, fewer listed pairs than a dense sample; ``--settle K`` runs K steps
first). Every configuration (water content w, thread count, kernel library) runs in its own
child process (the thread count and the library are fixed per process): build, ``--warm``
steps (compilation, the driven half already moving), then ``--steps`` timed steps in native
calls of ``--every`` steps (default the scene's own frame length, capped by ``--steps``: as
``direct_shear.shear`` calls the engine). ``--rounds R`` repeats the whole set R times,
configurations interleaved (a slow minute of a shared machine then hits all of them); the
summary gives the median per configuration.

``--libs A.so B.so``: each configuration with each prebuilt kernel library
(``$DEM_JAX_NATIVE_LIB``, see dem_jax/native ``build``; e.g. the parent commit's and this
one's), labelled by file name: a before/after measurement under the same load. A library
built with ``-DDJ_PROF`` prints its phase times (ms/step of thread 0) per call: the last
one of the timed calls is shown.

Usage: python benchmarks/shear_throughput.py [--config low_stress_shear.toml] [--cache DIR]
       [--prepare] [--w 0 0.01] [--threads 1 2] [--steps 2000] [--warm 500] [--every K]
       [--rounds 1] [--libs A.so B.so] [--x64] [--engine native|jax] [--settle K]
       [--list-volume 0 2] [--concurrent 2]
Prints one CSV line per child: lib,engine,precision,w,N,threads,steps,every,wall_s,
Mps_wall,cpu_s,Mps_cpu,listed_per_grain,touching_per_grain,bonded_per_grain,rebuilds,
texture (Mps_cpu: particle-steps per CPU second of the process, less sensitive than the
wall time to other processes on one thread), then the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
COLS = ("lib,engine,precision,w,N,threads,steps,every,wall_s,Mps_wall,cpu_s,Mps_cpu,"
        "listed_per_grain,touching_per_grain,bonded_per_grain,rebuilds,texture")


def _config(name, w):
    from dem_jax import config
    cfg = config.load(name)
    runs = [c for _, c in config.runs(cfg)]
    base = [c for c in runs if c["liquid"]["w"] == 0.0] or runs
    c = json.loads(json.dumps(base[0]))
    c["liquid"]["w"] = float(w)
    return c


def texture(cfg, cache, prepare=False):
    """(texture dict, kind): the cached prepared texture, or the loose lattice one."""
    from dem_jax.scenes import direct_shear as ds
    if cache:
        from dem_jax.config import cache_key
        key = cache_key(cfg, ("sample", "cell", "contact"),
                        dict(psd=repr(cfg["sample"]["psd"]), load=float(cfg["sample"]["consolidation"])))
        path = os.path.join(cache, f"texture_{key}.npz")
        if os.path.exists(path) or prepare:
            return ds.prepare_texture(cfg, cache, progress=prepare), "prepared"
    sys.path.insert(0, os.path.join(HERE, "..", "tests"))
    from test_native_walls import lattice_texture
    return lattice_texture(cfg), "lattice"


def child(a):
    """One configuration: prints its CSV line."""
    import jax
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    from dem_jax.scenes import direct_shear as ds
    cfg = _config(a.config, a.w[0])
    tex, kind = texture(cfg, a.cache)
    if not a.x64:
        tex = dict(tex, x=np.asarray(tex["x"], np.float32), R=np.asarray(tex["R"], np.float32))
    N = len(tex["R"])
    c = dict(cfg, output=dict(cfg["output"], engine=a.engine))
    if a.list_volume is not None:
        c["liquid"] = dict(c["liquid"], list_volume=a.list_volume[0])
    sim, info = ds.build(c, tex, tight_list=True)  # as the scene's runs
    if a.settle:
        sim.run(a.settle, every=min(a.settle, 1000), fields=("t",), progress=False)
        kind += f"+{a.settle} settle"
    _, frame, _ = ds.schedule(cfg, info, float(sim.params.dt))
    every = min(a.every or frame, a.steps)
    steps = a.steps - a.steps % every
    if a.warm:
        wk = min(a.warm, every)
        sim.run(a.warm - a.warm % wk, every=wk, fields=("t",), progress=False)
    sim.run(every, every=every, fields=("t",), progress=False)  # compile this call length
    reb0 = int(sim.state.n_rebuilds)
    c0, t0 = time.process_time(), time.perf_counter()
    sim.run(steps, every=every, fields=("t",), progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    st = sim.state
    idx = np.asarray(st.nbrs.idx)
    listed = int(np.sum(idx[0] < N))
    touching = int(np.sum(np.asarray(st.pair_out["F_n"])[:listed] != 0))
    bonded = int(np.sum(np.asarray(st.pair["bonded"]) > 0)) if "bonded" in st.pair else 0
    lib = os.path.basename(os.environ.get("DEM_JAX_NATIVE_LIB", "default"))
    if a.list_volume is not None:
        lib += f"|list_volume={a.list_volume[0]:g}"
    print(f"{lib},{sim.engine_used()},{'float64' if a.x64 else 'float32'},{a.w[0]:g},{N},"
          f"{os.environ.get('DEM_JAX_THREADS', 'auto')},{steps},{every},{wall:.3f},"
          f"{N * steps / wall / 1e6:.3f},{cpu:.3f},{N * steps / cpu / 1e6:.3f},"
          f"{listed / N:.2f},{touching / N:.2f},{bonded / N:.2f},"
          f"{int(st.n_rebuilds) - reb0},{kind}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="low_stress_shear.toml")
    ap.add_argument("--cache", default=None, help="texture cache of prepare_texture")
    ap.add_argument("--prepare", action="store_true", help="prepare the texture into --cache")
    ap.add_argument("--w", type=float, nargs="+", default=[0.0, 0.01], help="water contents")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warm", type=int, default=500)
    ap.add_argument("--every", type=int, default=0, help="steps per native call (0: frame)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--libs", nargs="+", default=None, help="prebuilt kernel libraries")
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--engine", default="native", choices=("native", "jax"))
    ap.add_argument("--settle", type=int, default=0, help="steps before the warm-up")
    ap.add_argument("--list-volume", type=float, nargs="+", default=None,
                    help="liquid.list_volume values, each a configuration (default: the "
                         "config's)")
    ap.add_argument("--concurrent", type=int, default=1,
                    help="run this many copies of each configuration at the same time "
                         "(e.g. --concurrent 2 --threads 1 against --threads 2: two campaign "
                         "workers against one 2-thread run); the summary then gives their "
                         "summed throughput")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.steps < 1:
        raise SystemExit(f"--steps must be >= 1, got {a.steps}")
    if a.child:
        return child(a)
    if a.prepare:
        if not a.cache:
            raise SystemExit("--prepare needs --cache DIR")
        os.makedirs(a.cache, exist_ok=True)
        t0 = time.perf_counter()
        tex, _ = texture(_config(a.config, 0.0), a.cache, prepare=True)
        print(f"# texture: {len(tex['R'])} grains, phi {tex['phi']:.4f}, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    libs = [os.path.abspath(p) for p in a.libs] if a.libs else [None]
    for p in libs:
        if p is not None and not os.path.exists(p):
            raise SystemExit(f"--libs: no such file {p}")
    print(f"# load {os.getloadavg()[0]:.2f} at the start", flush=True)
    print(COLS, flush=True)
    rows = {}
    for _ in range(a.rounds):
        for w in a.w:
            for th in a.threads:
                for lib, lv in [(p, v) for p in libs for v in (a.list_volume or [None])]:
                    env = dict(os.environ, DEM_JAX_THREADS=str(th))
                    if lib is not None:
                        env["DEM_JAX_NATIVE_LIB"] = lib
                    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--config",
                           a.config, "--w", str(w), "--steps", str(a.steps), "--warm",
                           str(a.warm), "--every", str(a.every), "--engine", a.engine,
                           "--settle", str(a.settle)]
                    cmd += (["--cache", a.cache] if a.cache else []) + (["--x64"] if a.x64 else [])
                    cmd += ["--list-volume", str(lv)] if lv is not None else []
                    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                              stderr=subprocess.PIPE, text=True)
                             for _ in range(a.concurrent)]
                    outs = [p.communicate() for p in procs]
                    both = []
                    for p, (out, err) in zip(procs, outs):
                        if p.returncode:
                            sys.stderr.write(err[-3000:])
                            raise SystemExit(f"child failed: {' '.join(cmd)}")
                        line = out.strip().splitlines()[-1]
                        print(line, flush=True)
                        prof = [s for s in err.splitlines() if "ms/step" in s]
                        if prof:
                            print("#   prof: " + prof[-1].strip(), flush=True)
                        f = line.split(",")
                        both.append((float(f[9]), float(f[11])))
                    label = f[0] + (f" x{a.concurrent} concurrent" if a.concurrent > 1 else "")
                    rows.setdefault((label, f[3], f[5]), []).append(
                        (sum(x for x, _ in both), sum(y for _, y in both) / len(both)))
    print(f"# load {os.getloadavg()[0]:.2f} at the end", flush=True)
    print("# medians: lib,w,threads,Mps_wall (summed over concurrent copies),Mps_cpu "
          "(per process),runs")
    for (lib, w, th), v in rows.items():
        print(f"# {lib},{w},{th},{statistics.median(x for x, _ in v):.3f},"
              f"{statistics.median(y for _, y in v):.3f},{len(v)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
