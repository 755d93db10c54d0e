"""Section ``scaling``: cost per particle-step and memory per particle versus N.

Scene: a dense simple-cubic lattice bed (``bench_common.lattice_bed``: touching 1 mm
spheres, 10 layers on a square base, five walls; ≈ 3 listed pairs per grain) with the peer
model (``bench_common.peer_sim``: linear + damping + spring–slider, dt = 1e-6 s, skin
0.1 d), run by the default engine (the native one for this model). N = 1000 × 4^k up to 4 096 000 (quick: up to 16 000), float32 (full run: float32
and float64), each N in its own child process with a timeout, so a size that does not fit
stops the series gracefully (MemoryError, OOM kill or timeout are reported, larger N are
skipped). Before starting a size the harness predicts its peak memory from the previous
one (bytes per particle × N) and skips it when that exceeds 80 % of MemAvailable, so that
the OOM killer is not invoked on a shared machine.

Rows: ns_per_particle_step (wall time / (N × steps), after a compiling warm-up chunk),
particle_steps_per_s, peak_rss_MB (VmHWM of the child), baseline_rss_MB (VmHWM after
importing dem_jax and JAX's first computation), bytes_per_particle = (peak − baseline)/N
(dominated at small N by the compiler's own memory, a few hundred MB),
marginal_bytes_per_particle = Δpeak/ΔN between consecutive sizes (the memory a particle
really costs), live_bytes_per_particle (JAX arrays alive after the run / N: the state),
pairs_per_particle, create_s (host-side list allocation and a(0)), warmup_s (compile + first
chunk), status.
"""

from __future__ import annotations

import time

import numpy as np

import bench_common as bc

NS_FULL = tuple(1000 * 4**k for k in range(7))  # 1000 ... 4 096 000
NS_QUICK = (1000, 4000, 16000)


def _mem_available():
    return bc.proc_kib_field("/proc/meminfo", "MemAvailable")


def scaling_row(N, budget):
    """Child: one size; returns a one-row list."""
    import jax
    import jax.numpy as jnp
    jnp.zeros(3).block_until_ready()
    import dem_jax  # noqa: F401  (imported before the baseline)
    base = bc.peak_rss_bytes()
    prec = "float64" if jax.config.jax_enable_x64 else "float32"
    t0 = time.perf_counter()
    x, R, lo, hi = bc.lattice_bed(N)
    n = len(x)
    try:
        sim = bc.peer_sim(x, R, lo, hi)
    except MemoryError as e:
        return [dict(N=n, precision=prec, status=f"MemoryError at create: {e}"[:200])]
    t1 = time.perf_counter()
    steps = int(max(20, min(2000, budget // n)))
    chunk = min(500, steps)
    steps -= steps % chunk
    sim.run(chunk, every=chunk, fields=("t",), progress=False)
    t2 = time.perf_counter()
    wall, cpu = bc.timed_run(sim, steps, chunk)
    peak = bc.peak_rss_bytes()
    live = bc.live_buffer_bytes()
    pairs = int(np.sum(np.asarray(sim.state.nbrs.idx[0]) < n))
    return [dict(N=n, precision=prec, steps=steps, wall_s=round(wall, 4),
                 ns_per_particle_step=round(1e9 * wall / (n * steps), 2),
                 particle_steps_per_s=round(n * steps / wall, 1), cpu_util=round(cpu / wall, 2),
                 pairs_per_particle=round(pairs / n, 3),
                 capacity_per_particle=round(sim.state.nbrs.idx.shape[1] / n, 3),
                 peak_rss_MB=round(peak / 2**20, 1), baseline_rss_MB=round(base / 2**20, 1),
                 bytes_per_particle=round((peak - base) / n, 1),
                 live_bytes_per_particle=round(live / n, 1), create_s=round(t1 - t0, 2),
                 warmup_s=round(t2 - t1, 2), n_rebuilds=int(sim.state.n_rebuilds),
                 status="ok")]


def run(quick: bool, *, out="out/bench", log=print, max_n=None, **_) -> list[dict]:
    ns = NS_QUICK if quick else NS_FULL
    if max_n:
        ns = tuple(n for n in ns if n <= max_n)
    budget = 2e6 if quick else 2e7  # particle-steps per size
    rows = []
    for x64 in ((False,) if quick else (False, True)):
        prec = "float64" if x64 else "float32"
        prev = None  # (N, peak RSS [bytes]) of the last size that ran
        slope = None  # marginal bytes per particle between the last two sizes
        stop = None
        for N in ns:
            if stop:
                rows.append(dict(N=N, precision=prec, status=f"skipped ({stop})"))
                continue
            avail = _mem_available()
            guess = None
            if prev is not None:
                per = max(slope or 0.0, prev[1] / prev[0] if slope is None else 0.0, 1e3)
                guess = prev[1] + 1.3 * per * (N - prev[0])
            if guess and avail and guess > 0.8 * avail:
                stop = (f"predicted {guess / 2**30:.1f} GiB > 80 % of "
                        f"MemAvailable {avail / 2**30:.1f} GiB")
                rows.append(dict(N=N, precision=prec, status=f"skipped ({stop})"))
                log(f"  scaling {prec} N={N}: {stop}")
                continue
            got, status = bc.child("scaling", "scaling_row", dict(N=N, budget=budget), x64=x64,
                                   cores=2, timeout=300 if quick else 1500)
            if got and got[0].get("status") == "ok" and status == "ok":
                r = got[0]
                peak = r["peak_rss_MB"] * 2**20
                if prev is not None:
                    slope = (peak - prev[1]) / (r["N"] - prev[0])
                    r["marginal_bytes_per_particle"] = round(slope, 1)
                prev = (r["N"], peak)
                log(f"  scaling {prec} N={r['N']:8d}: {r['ns_per_particle_step']:8.1f} ns/particle-"
                    f"step, {r.get('marginal_bytes_per_particle', float('nan')):8.0f} B/particle "
                    f"(marginal RSS), "
                    f"{r['live_bytes_per_particle']:6.0f} B/particle (live arrays)")
                rows.append(r)
            else:
                stop = got[0]["status"] if got else status
                rows.append(dict(N=N, precision=prec, status=stop))
                log(f"  scaling {prec} N={N}: {stop}; larger sizes skipped")
    return rows


def plot(rows, out_dir):
    plt = bc.pyplot()
    rs = [r for r in rows if r.get("status") == "ok"]
    if not rs:
        return []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for prec, mk in (("float32", "s-"), ("float64", "o-")):
        pts = sorted((r["N"], r["ns_per_particle_step"], r.get("marginal_bytes_per_particle", np.nan),
                      r["live_bytes_per_particle"]) for r in rs if r["precision"] == prec)
        if not pts:
            continue
        N, c, b, lv = map(np.asarray, zip(*pts))
        axes[0].loglog(N, c, mk, label=prec)
        axes[1].loglog(N, b, mk, label=f"{prec} marginal peak RSS (ΔRSS/ΔN)")
        axes[1].loglog(N, lv, mk.replace("-", ":"), mfc="none", label=f"{prec} live JAX arrays")
    axes[0].set_xlabel("N")
    axes[0].set_ylabel("ns per particle-step")
    axes[0].set_title("Cost per particle-step (lattice bed)")
    axes[1].set_xlabel("N")
    axes[1].set_ylabel("bytes per particle")
    axes[1].set_title("Memory per particle")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    p = bc.save_figure(fig, out_dir, "scaling.png")
    return [p]
