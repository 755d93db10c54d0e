"""Section ``throughput``: dem_jax against LAMMPS (and YADE) on the peer scene.

The scene is the peer harness's (``../shared/peers``, read its README): a settled bed of N
monodisperse spheres written by LAMMPS ``in.settle`` (``pack_N.xyzr``), linear spring
k_n = 1e4 N/m, damping γ_n = 5.3e4 1/s, μ = 0.5 with a tangential spring k_t = 2/7 k_n,
five walls, dt = 1e-6 s, skin 0.1 d. dem_jax builds it with ``peer_throughput.build`` and
times it with ``peer_throughput.measure`` (a warm-up chunk that compiles, then the timed
run), in float32 and float64 (separate processes: x64 is process-global), on 1 and 2 cores.
With ``peers=True`` LAMMPS runs on the same packs with 1 and 2 MPI ranks exactly as
``run_all.sh`` calls it (``in.bench``: 300 warm-up steps, then the timed run whose "Loop
time" is reported), and YADE (``bench_yade.py``, scene ``frict``) when ``yade`` is on PATH.

Cores. A child pinned with ``taskset -c 0`` can only use one core, whatever the size of
XLA:CPU's thread pools, and ``taskset -c 0,1`` two (what the harness uses; LAMMPS 2 ranks are
bound with ``--bind-to core``). Every dem_jax row reports ``cpu_util`` = process CPU time /
wall time of the timed run (≈ 1: one core busy, ≈ 2: two). In the full run ``thread_probe``
also measures the alternatives on pack_4000 — no restriction, taskset, and
``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` — so that
``cpu_util`` shows which ones limit XLA to one core (the XLA flags are not guaranteed to
cover every XLA:CPU runtime; taskset is).

Rows: engine, precision, N, cores, steps, wall_s (median of the repeats),
particle_steps_per_s, cpu_util, pairs, ratio_lammps_1 / ratio_lammps_2 (dem_jax throughput
over LAMMPS 1 / 2 ranks at the same N; from this run with ``peers=True``, otherwise from the
stored ``../shared/peers/results.csv``, column lammps_source says which).
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

import bench_common as bc

MD_GROUP = "case"  # results.md: one table per case

NS_FULL = (1000, 4000, 16000, 64000)
NS_QUICK = (1000,)
#: timed steps per N (multiples of the 500-step chunk); quick: 500 at N = 1000
STEPS = {1000: 5000, 4000: 2000, 16000: 1000, 64000: 500}
LAMMPS_STEPS = {1000: 20000, 4000: 10000, 16000: 5000, 64000: 5000}  # as run_all.sh
YADE_STEPS = {1000: 5000, 4000: 2000, 16000: 1000, 64000: 500}


# -- dem_jax (inside a child) -------------------------------------------------------------
def dem_jax_rows(packs, ns, steps, chunk=500, repeats=1, label="", engine="auto", wet=False):
    """Child: time dem_jax on ``packs/pack_N.xyzr`` for each N; yields one row per N.
    ``engine``: the Simulation engine ('native' | 'jax' | 'auto'); ``wet``: YADE's
    viscelcap_wet scene (Soulié bridges formed at contact in the warm-up, then every radius
    shrunk by 3 % so that they are stretched; peer_throughput.shrink)."""
    import jax
    import peer_throughput as pt
    prec = "float64" if jax.config.jax_enable_x64 else "float32"
    for N in ns:
        x, R, lo, hi = pt.read_pack(os.path.join(packs, f"pack_{N}.xyzr"))
        sim = pt.build(x, R, lo, hi, wet=wet)
        sim.engine = engine
        n = int(steps[str(N)] if isinstance(steps, dict) else steps)
        walls, cpus = [], []
        t0 = time.perf_counter()
        sim.run(chunk, every=chunk, fields=("t",), progress=False)  # compile + warm-up
        warm = time.perf_counter() - t0
        extra = {}
        if wet:
            pt.shrink(sim)
            extra["bridges_start"] = pt.bridges(sim)
        for _ in range(repeats):
            w, c = bc.timed_run(sim, n, chunk)
            walls.append(w)
            cpus.append(c / w)
        k = int(np.argsort(walls)[len(walls) // 2])
        pairs = int(np.sum(np.asarray(sim.state.nbrs.idx[0]) < N))
        yield dict(engine="dem_jax", precision=prec, N=N, steps=n, repeats=repeats,
                   wall_s=round(walls[k], 4), wall_min_s=round(min(walls), 4),
                   wall_max_s=round(max(walls), 4),
                   particle_steps_per_s=round(N * n / walls[k], 1), cpu_util=round(cpus[k], 2),
                   pairs=pairs, warmup_s=round(warm, 2), n_rebuilds=int(sim.state.n_rebuilds),
                   threads_method=label, dem_jax_engine=sim.engine_used(), **extra,
                   **({"bridges_end": pt.bridges(sim)} if wet else {}))


def dem_jax_child(packs, ns, steps, x64, cores, repeats=1, engine="auto", wet=False,
                  log=print):
    """Parent side: :func:`dem_jax_rows` in a child pinned to ``cores`` (float64 if
    ``x64``); its rows with ``cores`` and ``idle_before``, or one ``failed`` row."""
    idle = bc.idle_fraction(1.0)
    got, status = bc.child("throughput", "dem_jax_rows",
                           dict(packs=str(Path(packs).resolve()), ns=list(ns), steps=steps,
                                repeats=repeats, label=f"taskset -c {bc.CORE_SETS[cores]}",
                                engine=engine, wet=wet),
                           x64=x64, cores=cores, timeout=1800)
    for r in got:
        r.update(cores=cores, idle_before=idle)
        log(f"  dem_jax{' wet' if wet else ''} {r['dem_jax_engine']} {r['precision']} "
            f"N={r['N']} cores={cores}: {r['particle_steps_per_s'] / 1e6:.3f} M ps/s "
            f"(cpu_util {r['cpu_util']})"
            + (f", {r['bridges_start']} → {r['bridges_end']} bridges" if wet else ""))
    if status != "ok":
        log(f"  dem_jax{' wet' if wet else ''} {engine} x64={x64} cores={cores}: {status}")
        got.append(dict(engine="dem_jax", precision="float64" if x64 else "float32",
                        cores=cores, case="failed", note=status, dem_jax_engine=engine))
    return got


# -- peers (parent side) ------------------------------------------------------------------
def lammps_rows(packs, ns, quick, repeats, log=print):
    """LAMMPS 1 and 2 ranks on the packs, as run_all.sh (median of ``repeats``)."""
    if not shutil.which("lmp"):
        log("  LAMMPS (lmp) not installed: skipped")
        return []
    ver = bc.lammps_version()
    mpirun = shutil.which("mpirun.openmpi") or shutil.which("mpirun")
    env = dict(os.environ, OMPI_MCA_mca_base_component_show_load_errors="0")
    rows = []
    for N in ns:
        steps = 2000 if quick else LAMMPS_STEPS[N]
        for npr in (1, 2):
            if npr == 2 and not mpirun:
                continue
            walls, idle = [], bc.idle_fraction(1.0)
            for r in range(repeats):
                logf = f"bench_lammps_{N}_np{npr}_r{r + 1}.log"
                base = ["lmp", "-in", str(bc.PEERS / "lammps" / "in.bench"), "-var", "IN",
                        f"pack_{N}", "-var", "NSTEPS", str(steps), "-log", logf, "-screen", "none"]
                cmd = base if npr == 1 else [mpirun, "--allow-run-as-root", "-np", "2",
                                              "--bind-to", "core"] + base
                p = subprocess.run(cmd, cwd=str(packs), env=env, capture_output=True, text=True)
                txt = (Path(packs) / logf).read_text() if (Path(packs) / logf).exists() else ""
                loops = re.findall(r"Loop time of ([0-9.eE+-]+)", txt)
                if p.returncode != 0 or len(loops) < 2:
                    log(f"  LAMMPS N={N} np={npr} failed (rc={p.returncode}): "
                        f"{(p.stderr or p.stdout)[-300:]}")
                    break
                walls.append(float(loops[-1]))
            if not walls:
                continue
            w = bc.median(walls)
            rows.append(dict(engine="lammps", precision="float64", N=N, cores=npr, steps=steps,
                             repeats=len(walls), wall_s=round(w, 4), wall_min_s=min(walls),
                             wall_max_s=max(walls),
                             particle_steps_per_s=round(N * steps / w, 1), idle_before=idle,
                             version=ver, threads_method="MPI ranks (--bind-to core)"))
            log(f"  LAMMPS N={N} np={npr}: {N * steps / w / 1e6:.2f} M particle-steps/s")
    return rows


def yade_run(packs, N, scene, steps, cores):
    """One ``bench_yade.py`` run (through ``yade_cpu.py``, which adds the CPU time of the timed
    window) with ``-j cores``, pinned by ``taskset -c`` to :data:`bench_common.CORE_SETS`:
    (wall_s, cpu_s, load1 before the timed window, {bridges_start, bridges_end}), or the
    tail of its output (a string) when it failed."""
    cmd = ["yade", "-j", str(cores), "-n", "-x", str(Path(__file__).resolve().parent / "yade_cpu.py"),
           str(bc.PEERS / "yade" / "bench_yade.py"), f"pack_{N}.xyzr", scene, str(steps)]
    if shutil.which("taskset") and len(os.sched_getaffinity(0)) >= cores:
        cmd = ["taskset", "-c", bc.CORE_SETS[cores]] + cmd
    p = subprocess.run(cmd, cwd=str(packs), capture_output=True, text=True)
    m = re.search(r"^RESULT .*wall_s=(\S+)", p.stdout, re.M)
    c = re.search(r"^CPU cpu_s=(\S+) load1=(\S+)", p.stdout, re.M)
    if not (m and c):
        return (p.stderr or p.stdout)[-300:]
    extra = {}
    for k, name in (("bridges_at_start", "bridges_start"), ("active_bridges", "bridges_end")):
        b = re.search(rf"{k}=(\d+)", p.stdout)
        if b:
            extra[name] = int(b.group(1))
    return float(m.group(1)), float(c.group(1)), float(c.group(2)), extra


def yade_rows(packs, ns, quick, scene="frict", log=print):
    """YADE ``scene`` (bench_yade.py: 'frict' dry, 'viscelcap_wet' Soulié bridges) with
    -j1 / -j2 (taskset -c 0 / 0,1) when ``yade`` is on PATH."""
    if not shutil.which("yade"):
        return []
    rows = []
    for N in ns:
        steps = 500 if quick else YADE_STEPS[N]
        for j in (1, 2):
            got = yade_run(packs, N, scene, steps, j)
            if isinstance(got, str):
                log(f"  YADE {scene} N={N} -j{j} failed: {got}")
                continue
            w, cpu, load, extra = got
            row = dict(engine="yade", precision="float64", N=N, cores=j, steps=steps,
                       repeats=1, wall_s=w, particle_steps_per_s=round(N * steps / w, 1),
                       cpu_util=round(cpu / w, 2), load1=load,
                       threads_method=f"-j threads, taskset -c {bc.CORE_SETS[j]}", scene=scene,
                       **extra)
            rows.append(row)
            log(f"  YADE {scene} N={N} -j{j}: {N * steps / w / 1e6:.2f} M particle-steps/s "
                f"(cpu_util {cpu / w:.2f})")
    return rows


def stored_lammps():
    """{(N, ranks): particle_steps_per_s} from ../shared/peers/results.csv."""
    out = {}
    path = bc.PEERS / "results.csv"
    if path.exists():
        for r in csv.DictReader(open(path)):
            if r["engine"] == "lammps":
                out[(int(r["N"]), int(r["threads"]))] = float(r["particle_steps_per_s"])
    return out


# -- thread restriction probe ---------------------------------------------------------------
PROBES = {
    "none": dict(cores=None, env={}),
    "taskset -c 0": dict(cores=1, env={}),
    "XLA_FLAGS one thread": dict(cores=None, env={
        "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false "
                      "intra_op_parallelism_threads=1").strip()}),
    "taskset -c 0,1": dict(cores=2, env={}),
}


def thread_probe(packs, N, steps, log=print):
    """Throughput and CPU utilisation of dem_jax float32 under each way of limiting cores."""
    rows = []
    for name, how in PROBES.items():
        got, status = bc.child("throughput", "dem_jax_rows",
                               dict(packs=str(packs), ns=[N], steps=steps, chunk=min(500, steps),
                                    label=name), cores=how["cores"], env=how["env"], timeout=900)
        for r in got:
            r.update(case="thread_probe", cores=how["cores"] or "all")
            rows.append(r)
            log(f"  probe {name:24s}: {r['particle_steps_per_s'] / 1e6:.2f} M ps/s, "
                f"cpu_util {r['cpu_util']}")
        if status != "ok":
            log(f"  probe {name}: {status}")
    return rows


# -- section ------------------------------------------------------------------------------
def run(quick: bool, *, out="out/bench", peers=False, log=print, **_) -> list[dict]:
    ns = NS_QUICK if quick else NS_FULL
    packs = bc.ensure_packs(ns, Path(out) / "packs", log=log)
    if packs is None:
        log("  throughput: packs missing and LAMMPS not installed: section skipped")
        return [dict(case="skipped", note="no pack_N.xyzr and no lmp to make them")]
    steps = {str(N): (500 if quick else STEPS[N]) for N in ns}
    repeats = 1 if quick else 3
    # the probe costs four compilations: full run only (every row reports cpu_util anyway)
    rows = [] if quick else thread_probe(packs, 4000, 2000, log=log)
    peer_rows = []
    if peers:
        peer_rows = lammps_rows(packs, ns, quick, repeats, log=log) + yade_rows(packs, ns, quick,
                                                                                  log=log)
    dj_rows = []
    # the native engine (the default where it applies) on 1 and 2 cores; the JAX engine on
    # one core, once (it does not use a second core: cpu_util ≈ 1)
    configs = [("native", x64, cores, repeats) for x64 in (False, True) for cores in (1, 2)]
    configs += [("jax", x64, 1, 1) for x64 in (False, True)]
    for engine, x64, cores, rep in configs:
        dj_rows += dem_jax_child(packs, ns, steps, x64, cores, repeats=rep, engine=engine,
                                 log=log)
    here = {(r["N"], r["cores"]): r["particle_steps_per_s"] for r in peer_rows
            if r["engine"] == "lammps"}
    stored = stored_lammps()
    for r in dj_rows + peer_rows:
        if "N" not in r:
            continue
        r.setdefault("case", "peer_scene")
        for k in (1, 2):
            ref, src = (here[(r["N"], k)], "this run") if (r["N"], k) in here else (
                stored.get((r["N"], k)), "shared/peers/results.csv")
            if ref:
                r[f"ratio_lammps_{k}"] = round(r["particle_steps_per_s"] / ref, 4)
                r["lammps_source"] = src
    return rows + peer_rows + dj_rows  # (the wet scene: section wet_scene)


WET_NS_FULL, WET_NS_QUICK = (4000, 16000), (1000,)


def wet_rows(packs, quick, peers, log=print):
    """Case ``wet_scene``: YADE's viscelcap_wet (Soulié bridges, V_b = 1e-12 m³, γ = 0.072
    N/m, θ = 0, formed at contact during the warm-up, radii then shrunk by 3 % so that they
    are stretched) against dem_jax's copy of it (``peer_throughput --wet``: capillary law
    'capillary', the same bridge volume, formation at contact, the same shrink), one timed
    window right after the shrink for each (the bed then collapses by 0.03 d)."""
    ns = WET_NS_QUICK if quick else WET_NS_FULL
    steps = {str(N): (500 if quick else YADE_STEPS[N]) for N in ns}
    yade = yade_rows(packs, ns, quick, scene="viscelcap_wet", log=log) if peers else []
    rows = [r for x64 in (False, True) for cores in (1, 2)
            for r in dem_jax_child(packs, ns, steps, x64, cores, wet=True, log=log)]
    ref = {(r["N"], r["cores"]): r["particle_steps_per_s"] for r in yade}
    for r in rows + yade:
        r["case"] = "wet_scene"
        for k in (1, 2):
            if "N" in r and (r["N"], k) in ref:
                r[f"ratio_yade_{k}"] = round(r["particle_steps_per_s"] / ref[(r["N"], k)], 4)
    return yade + rows


def plot(rows, out_dir):
    """Bar chart of particle-steps/s per N and engine/precision/cores (log scale)."""
    plt = bc.pyplot()
    rs = [r for r in rows if r.get("case") == "peer_scene" and "particle_steps_per_s" in r]
    if not rs:
        return []
    ns = sorted({r["N"] for r in rs})
    def eng(r):  # dem_jax rows are labelled with their engine
        e = r.get("dem_jax_engine")
        return f"dem_jax/{e}" if r["engine"] == "dem_jax" and e else r["engine"]

    keys = sorted({(eng(r), r["precision"], r["cores"]) for r in rs})
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    width = 0.8 / len(keys)
    for k, key in enumerate(keys):
        vals = [next((r["particle_steps_per_s"] for r in rs
                      if (eng(r), r["precision"], r["cores"]) == key and r["N"] == N), 0)
                for N in ns]
        ax.bar(np.arange(len(ns)) + (k - (len(keys) - 1) / 2) * width, vals, width,
               label=(f"LAMMPS {key[2]} rank{'s' if key[2] != 1 else ''}" if key[0] == "lammps"
                      else f"{key[0]} {key[1]} {key[2]} core{'s' if key[2] != 1 else ''}"))
    ax.set_xticks(np.arange(len(ns)), [f"N = {N}" for N in ns])
    ax.set_yscale("log")
    ax.set_ylabel("particle-steps / s")
    ax.set_title("Peer scene throughput (settled bed, 5 walls, dt = 1e-6 s)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    path = bc.save_figure(fig, out_dir, "throughput.png")
    return [path]
