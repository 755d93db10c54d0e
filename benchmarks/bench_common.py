"""Shared helpers of the benchmark harness (``benchmarks/run_all.py``).

* :func:`child` runs one measurement in a fresh Python process (``_worker.py``): float64 is
  process-global in JAX (``jax_enable_x64``), XLA:CPU sizes its thread pool at start-up, and a
  run that exhausts the memory must not take the harness down. The child may be pinned to
  some cores with ``taskset -c`` (see :data:`CORE_SETS`); it streams its result rows back as
  ``@@ROW {json}`` lines, so the rows measured before a timeout or a crash are kept.
* :func:`machine` describes the machine (CPU model, cores, memory, versions, date).
* :func:`ensure_packs` writes the peer harness's settled beds ``pack_N.xyzr`` with LAMMPS
  (``../shared/peers/lammps/in.settle``) when they are missing, cached in the output folder.
* :func:`lattice_bed`: a dense simple-cubic bed in a box (scenes that need no LAMMPS pack).
* :func:`peak_rss_bytes` (VmHWM), :func:`live_buffer_bytes` (JAX arrays alive).

Paths are computed from this file (repository root = its parent's parent); nothing here is
imported by the library or by the test suite.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: the peer harness (``shared/peers`` beside the checkout; a git worktree one level further
#: down finds the same folder; ``$DEM_JAX_PEERS`` overrides)
PEERS = Path(os.environ.get("DEM_JAX_PEERS") or next(
    (p / "shared" / "peers" for p in (ROOT.parent, ROOT.parent.parent)
     if (p / "shared" / "peers").is_dir()), ROOT.parent / "shared" / "peers"))
WORKER = HERE / "_worker.py"

#: lateral lattice size NXY of the peer harness per N (run_all.sh: N = NXY² × 10)
PACK_NXY = {1000: 10, 4000: 20, 16000: 40, 64000: 80}

#: ``taskset -c`` core lists for "1 core" and "2 cores" (None: no restriction). Pinning the
#: process is what limits XLA:CPU reliably; see throughput.thread_probe for the measurement.
CORE_SETS = {1: "0", 2: "0,1"}

ROW_TAG = "@@ROW "


# -- child processes ----------------------------------------------------------------------
def child(module, func, kwargs=None, *, x64=False, cores=None, timeout=600, env=None,
          log=None):
    """Run ``module.func(**kwargs)`` (a benchmark module of this folder) in a new process.

    x64: enable float64 before anything imports JAX. cores: 1 or 2 (pinned with
    ``taskset -c`` to :data:`CORE_SETS`), or None. env: extra environment variables.
    Returns ``(rows, status)``: the rows the child printed, and "ok", "timeout after T s",
    "killed (signal 9: out of memory?)" or "error rc=K: <last stderr line>".
    """
    cmd = [sys.executable, str(WORKER), module, func, json.dumps(kwargs or {})]
    if x64:
        cmd.append("--x64")
    if cores is not None and shutil.which("taskset") and len(os.sched_getaffinity(0)) >= cores:
        cmd = ["taskset", "-c", CORE_SETS[cores]] + cmd
    e = dict(os.environ)
    e.update({k: str(v) for k, v in (env or {}).items()})
    e.setdefault("PYTHONUNBUFFERED", "1")
    rows, err_tail = [], []
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=e, cwd=str(ROOT), start_new_session=True)

    def read_out():
        for line in proc.stdout:
            if line.startswith(ROW_TAG):
                rows.append(json.loads(line[len(ROW_TAG):]))
            if log is not None:
                log.write(line)

    def read_err():
        for line in proc.stderr:
            err_tail.append(line.rstrip())
            del err_tail[:-40]
            if log is not None:
                log.write(line)

    readers = [threading.Thread(target=f, daemon=True) for f in (read_out, read_err)]
    for r in readers:
        r.start()
    status = None
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        status = f"timeout after {timeout} s"
        os.killpg(proc.pid, signal.SIGKILL)  # the child's own session (start_new_session)
    rc = proc.wait()
    for r in readers:
        r.join(timeout=10)
    if status is None:
        if rc == 0:
            status = "ok"
        elif rc in (-9, 137):
            status = "killed (signal 9: out of memory?)"
        else:
            errs = [l for l in err_tail if l and not l.startswith(" ") and ("Error" in l or "Exception" in l)]
            last = errs[-1] if errs else next((l for l in reversed(err_tail) if l.strip()), "")
            status = f"error rc={rc}: {last[:300]}"
    return rows, status


def emit(row):
    """Print one result row for the parent (inside a child)."""
    print(ROW_TAG + json.dumps(row, default=_json_default), flush=True)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# -- machine ------------------------------------------------------------------------------
def _cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mem_total_gib():
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("nan")


def _version(cmd):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def lammps_version():
    if not shutil.which("lmp"):
        return None
    v = _version(["dpkg-query", "-W", "-f=${Version}", "lammps"])
    return v or "lmp (version unknown)"


def machine():
    """A dict describing this machine and the software versions."""
    import importlib.metadata as md
    vers = {}
    for pkg in ("jax", "jaxlib", "jax-md", "numpy"):
        try:
            vers[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            vers[pkg] = "absent"
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "host": platform.node(),
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)),
        "memory_GiB": round(_mem_total_gib(), 1),
        "os": platform.platform(),
        "python": platform.python_version(),
        **{k: v for k, v in vers.items()},
        "lammps": lammps_version() or "not installed",
        "yade": (_version(["dpkg-query", "-W", "-f=${Version}", "yade"]) or "on PATH")
        if shutil.which("yade") else "not installed",
        "load_average": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
    }


def idle_fraction(seconds=1.0):
    """Fraction of idle CPU time over ``seconds`` (from /proc/stat); nan if unavailable."""
    def rd():
        v = list(map(int, open("/proc/stat").readline().split()[1:]))
        return v[3] + v[4], sum(v)
    try:
        i0, t0 = rd()
        time.sleep(seconds)
        i1, t1 = rd()
        return round((i1 - i0) / max(1, t1 - t0), 3)
    except OSError:
        return float("nan")


# -- memory -------------------------------------------------------------------------------
def proc_kib_field(path, key):
    """A ``key: N kB`` line of a /proc file in bytes, or None when unreadable."""
    try:
        for line in open(path):
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def peak_rss_bytes():
    """Peak resident set size of this process (VmHWM of /proc/self/status) [bytes]."""
    v = proc_kib_field("/proc/self/status", "VmHWM")
    return -1 if v is None else v


def live_buffer_bytes():
    """Bytes held by live JAX arrays of this process."""
    import jax
    return int(sum(a.nbytes for a in jax.live_arrays()))


# -- scenes -------------------------------------------------------------------------------
def ensure_packs(ns, out_dir, log=None):
    """Directory holding ``pack_N.xyzr`` for every N of ``ns`` (peer harness beds).

    Looks in ``out_dir`` first, then in the peer harness's own ``../shared/peers/out``;
    missing packs are written into ``out_dir`` by LAMMPS ``in.settle`` with the variables of
    ``run_all.sh`` (NXY from :data:`PACK_NXY`, NZ = 10, OUT = pack_N). Returns None when a
    pack is missing and ``lmp`` is not installed.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    peer_out = PEERS / "out"
    for N in ns:
        if (out_dir / f"pack_{N}.xyzr").exists():
            continue
        if (peer_out / f"pack_{N}.xyzr").exists() and (peer_out / f"pack_{N}.data").exists():
            shutil.copy(peer_out / f"pack_{N}.xyzr", out_dir)
            shutil.copy(peer_out / f"pack_{N}.data", out_dir)
            continue
        if not shutil.which("lmp"):
            return None
        if N not in PACK_NXY:
            raise ValueError(f"no peer pack size for N={N}; accepted: {sorted(PACK_NXY)}")
        cmd = ["lmp", "-in", str(PEERS / "lammps" / "in.settle"), "-var", "NXY",
               str(PACK_NXY[N]), "-var", "NZ", "10", "-var", "OUT", f"pack_{N}",
               "-log", f"settle_{N}.log", "-screen", "none"]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=str(out_dir), check=True,
                       env=dict(os.environ, OMPI_MCA_mca_base_component_show_load_errors="0"))
        if log:
            log(f"  settled pack_{N} with LAMMPS in {time.perf_counter() - t0:.1f} s")
    return out_dir


def lattice_bed(N, d=1e-3, nz=10, spacing=1.0, jitter=0.0, seed=0):
    """A dense bed of ~N spheres of diameter d [m] on a simple-cubic lattice.

    nz layers (Y vertical) on a square base of nxy × nxy, nxy = round(√(N/nz)) (N is
    rounded to nxy² nz); lattice spacing ``spacing`` × d (1.0: touching), optional uniform
    ``jitter`` × d. Returns (x (N, 3), radius, lo, hi) with a box [lo, hi] around the bed
    (open-top box: hi[1] is the bed height + 2 d).
    """
    nz = max(1, min(nz, N))
    nxy = max(1, int(round(np.sqrt(N / nz))))
    a = spacing * d
    g = np.stack(np.meshgrid(np.arange(nxy), np.arange(nz), np.arange(nxy), indexing="ij"),
                 -1).reshape(-1, 3).astype(float)
    x = (g + 0.5) * a
    x[:, 1] = g[:, 1] * a + 0.5 * d  # bottom layer touches the floor
    if jitter:
        x += np.random.default_rng(seed).uniform(-jitter * d, jitter * d, x.shape)
    lo = np.zeros(3)
    hi = np.array([nxy * a, nz * a + 2 * d, nxy * a])
    return x, 0.5 * d, lo, hi


def peer_sim(x, R, lo, hi, dt=1e-6, skin=None, rolling=None, cohesion=None, orientation=False,
             species=None, engine="auto"):
    """The peer model of ``peer_throughput.build`` (linear + damping with attraction +
    spring–slider, five walls) with a chosen dt [s], skin [m] (default 0.1 d) and optional
    present-but-zero rolling (μ_roll = K_roll = 0) / cohesion ('uniform', f0 = 0) /
    orientation; ``species`` overrides entries of the species table; ``engine`` the
    Simulation engine."""
    import dem_jax as dj
    R = np.asarray(R, float)
    sp, wp = peer_species(float(np.mean(R)))
    if rolling:
        sp.update(mu_roll=0.0, K_roll=0.0)
    if cohesion:
        sp.update(f0=0.0, D_form=0.0, D_rupt=0.0)
    sp.update(species or {})
    laws = dj.InteractionModel("linear", dj.Damping(allow_attractive=True),
                               tangential="spring_slider", rolling=rolling, cohesion=cohesion)
    P = dj.make_particles(x, R, density=2500.0)
    return dj.Simulation.create(P, laws=laws, species=sp, wall_params=wp,
                                walls=dj.box_walls(lo, hi), dt=dt,
                                skin=0.1 * 2 * R.max() if skin is None else skin,
                                orientation=orientation, engine=engine)


def peer_species(R, rho=2500.0, k_n=1e4, gamma_n=5.3e4):
    """Species/wall tables of the peer model (same conversion as peer_throughput.build)."""
    m = rho * 4.0 / 3.0 * np.pi * R**3
    a_pair = gamma_n * np.sqrt(m / 2) / (2 * np.sqrt(k_n))
    a_wall = gamma_n * np.sqrt(m) / (2 * np.sqrt(k_n))
    return dict(K_n=k_n, alpha_n=a_pair, mu=0.5, K_t=2.0 / 7.0 * k_n), dict(alpha_n=a_wall)


def timed_run(sim, steps, chunk):
    """(wall [s], CPU time [s]) of ``sim.run(steps, every=chunk)`` (already compiled)."""
    c0, t0 = time.process_time(), time.perf_counter()
    sim.run(steps, every=chunk, fields=("t",), progress=False)
    return time.perf_counter() - t0, time.process_time() - c0


def median(v):
    return float(np.median(np.asarray(v, float))) if len(v) else float("nan")


# -- plots ----------------------------------------------------------------------------------------
def pyplot():
    """matplotlib.pyplot with the non-interactive Agg backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, out_dir, name):
    """Lay out, write ``out_dir/name`` (120 dpi), close; returns the path."""
    import matplotlib.pyplot as plt
    from pathlib import Path
    fig.tight_layout()
    p = Path(out_dir) / name
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p
