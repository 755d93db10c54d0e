"""Wet throughput of the native engine: particle-steps/s of a bed of Soulié bridges.

Scene (as YADE's ``viscelcap_wet``, see peer_throughput.py ``build``): N spheres of
d = 1 mm on a cubic lattice of spacing 0.995 d (each grain touches its six neighbours) in a
box of five plane walls, linear spring + viscous damping + spring-slider, Soulié bridges
(θ = 0, γ = 0.072 N/m) formed at contact during a warm-up chunk, after which every radius
shrinks by 3 % so that the bridges are stretched (gap 0.025 d < D_rupt) and their force acts.
``--pack FILE``: the peer harness's settled bed (``pack_N.xyzr``, the very bed YADE's
``viscelcap_wet`` reads) instead of the lattice. Two cohesion set-ups: ``capillary``
(constant bridge volume V_b = 1e-12 m³, YADE's) and ``RES+`` (``capillary_liquid``: the
volumes managed by the RES+ liquid model, the same total liquid). One configuration per
child process (the thread count and the kernel library are fixed per process).

``--libs A.so B.so``: each configuration with each prebuilt kernel library
(``$DEM_JAX_NATIVE_LIB``), ``--rounds R`` times, interleaved, with the medians at the end: a
before → after measurement under the same load. A library built with ``-DDJ_PROF`` prints its
phase times (ms/step of thread 0); the last timed call's are shown. ``--build OUT.so [--src
engine.cc] [--prof | --cpu-prof]`` compiles such a library (the flags of dem_jax/native
``build``, with ``-DDJ_PROF``, ``--cpu-prof`` also ``-DDJ_PROF_CPU``: the phases' CPU time of
thread 0 instead of wall time, steadier on a shared machine; ``--src`` e.g. the parent
commit's engine.cc from ``git show``).

Usage: python benchmarks/wet_throughput.py [--n 16000 | --pack DIR/pack_16000.xyzr]
       [--steps 1000] [--threads 1 2] [--cases capillary RES+] [--x64] [--libs A.so B.so]
       [--rounds 1]
Prints one CSV line per configuration:
lib,case,precision,N,threads,steps,wall_s,particle_steps_per_s,cpu_s,Mps_cpu,bridges,load1
(cpu_s: the process's CPU time over the timed steps, less sensitive than the wall time to
other processes on a shared machine; load1: the 1-min load average before the timed steps).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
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


def one(case, n, steps, x64, pack=None):
    import jax
    if x64:
        jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, HERE)
    from peer_throughput import bridges, build, read_pack, shrink
    x, R, lo, hi = read_pack(pack) if pack else lattice_bed(n)
    sim = build(x, R, lo, hi, wet=case == "capillary", liquid=None if case == "capillary"
                else case)
    sim.engine = "native"
    chunk = min(500, steps)
    sim.run(chunk, every=chunk, fields=("t",), progress=False)  # warm-up: bridges form
    shrink(sim)
    load = os.getloadavg()[0]
    c0, t0 = time.process_time(), time.perf_counter()
    sim.run(steps, every=chunk, fields=("t",), progress=False)
    return len(x), time.perf_counter() - t0, time.process_time() - c0, bridges(sim), load


def build_lib(out, src=None, prof=False, cpu=False):
    """Compile engine.cc (``src``, default this checkout's) with dem_jax/native's flags (and
    ``-DDJ_PROF``; ``cpu``: with ``-DDJ_PROF_CPU``, the phases' thread CPU time) into ``out``."""
    sys.path.insert(0, os.path.dirname(HERE))
    import tempfile
    import dem_jax.native as nat
    with tempfile.TemporaryDirectory() as d:
        os.environ["DEM_JAX_CACHE"] = d
        os.environ.pop("DEM_JAX_NATIVE_LIB", None)
        if src:
            nat._SRC = os.path.abspath(src)
        if prof or cpu:
            nat._FLAGS = nat._FLAGS + ["-DDJ_PROF"] + (["-DDJ_PROF_CPU"] if cpu else [])
        shutil.copy(nat.build(), out)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--pack", default=None, help="a peer bed pack_N.xyzr instead of the lattice")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--cases", nargs="+", default=["capillary", "RES+"])
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--libs", nargs="+", default=None, help="prebuilt kernel libraries")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--build", default=None, metavar="OUT.so", help="compile a library and exit")
    ap.add_argument("--src", default=None, help="--build: the engine.cc to compile")
    ap.add_argument("--prof", action="store_true", help="--build: with -DDJ_PROF")
    ap.add_argument("--cpu-prof", action="store_true",
                    help="--build: with -DDJ_PROF -DDJ_PROF_CPU (phase CPU times)")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "THREADS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.steps < 1:
        raise SystemExit(f"--steps must be >= 1, got {a.steps}")
    if a.build:
        print(build_lib(a.build, a.src, a.prof, a.cpu_prof))
        return 0
    prec = "float64" if a.x64 else "float32"
    if a.one:
        n, wall, cpu, nb, load = one(a.one[0], a.n, a.steps, a.x64, a.pack)
        lib = os.path.basename(os.environ.get("DEM_JAX_NATIVE_LIB", "default"))
        print(f"{lib},{a.one[0]},{prec},{n},{a.one[1]},{a.steps},{wall:.3f},"
              f"{n * a.steps / wall:.1f},{cpu:.3f},{n * a.steps / cpu / 1e6:.3f},{nb},"
              f"{load:.2f}", flush=True)
        return 0
    libs = [os.path.abspath(p) for p in a.libs] if a.libs else [None]
    for p in libs:
        if p is not None and not os.path.exists(p):
            raise SystemExit(f"--libs: no such file {p}")
    print("lib,case,precision,N,threads,steps,wall_s,particle_steps_per_s,cpu_s,Mps_cpu,"
          "bridges,load1", flush=True)
    rows = {}
    for _ in range(a.rounds):
        for case in a.cases:
            for th in a.threads:
                for lib in libs:
                    env = dict(os.environ, DEM_JAX_THREADS=str(th))
                    if lib is not None:
                        env["DEM_JAX_NATIVE_LIB"] = lib
                    cmd = [sys.executable, os.path.abspath(__file__), "--n", str(a.n),
                           "--steps", str(a.steps), "--one", case, str(th)]
                    cmd += (["--x64"] if a.x64 else []) + (["--pack", a.pack] if a.pack else [])
                    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
                    if p.returncode:
                        sys.stderr.write(p.stderr[-3000:])
                        raise SystemExit(f"child failed: {' '.join(cmd)}")
                    line = p.stdout.strip().splitlines()[-1]
                    print(line, flush=True)
                    prof = [s for s in p.stderr.splitlines() if "ms/step" in s]
                    if prof:
                        print("#   prof: " + prof[-1].strip(), flush=True)
                    f = line.split(",")
                    rows.setdefault((f[0], case, th), []).append((float(f[7]), float(f[9])))
    if a.rounds > 1 or len(libs) > 1:
        print("# medians: lib,case,threads,M particle-steps/s (wall),M per CPU-s,runs")
        for (lib, case, th), v in rows.items():
            print(f"# {lib},{case},{th},{statistics.median(x for x, _ in v) / 1e6:.3f},"
                  f"{statistics.median(y for _, y in v):.3f},{len(v)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
