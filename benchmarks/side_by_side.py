"""Interleaved re-measurement of one N of the peer scene: a peer and dem_jax take turns.

The throughput section times every LAMMPS run first and every dem_jax configuration after
it, so a slow minute on a shared machine lands on one configuration only. This script
alternates them: for each round, the peer on 1 and 2 cores, then dem_jax (native engine)
float32 and float64 on 1 and 2 cores, and reports the median of the rounds and the ratios.

The dry scene (default): LAMMPS 1 and 2 ranks (``in.bench``). ``--wet``: YADE's
``viscelcap_wet`` (Soulié bridges, V_b = 1e-12 m³, γ = 0.072 N/m, θ = 0, formed at contact in
the warm-up, then every radius shrunk by 3 %) with ``-j1`` / ``-j2`` pinned by ``taskset -c 0``
/ ``0,1``, against dem_jax's copy of it (``peer_throughput --wet``), the same bed and timed
steps; each row also gives M particle-steps per CPU second of the timed window (YADE's through
``yade_cpu.py``; CPU s of all the process's threads) and the 1-min load average before it.

Usage: python benchmarks/side_by_side.py --packs DIR [--n 16000] [--rounds 3] [--wet]
(DIR holds the harness's pack_N.xyzr; LAMMPS ``lmp`` and ``mpirun``, or ``yade``, on PATH).
Prints one line per configuration: name, median M particle-steps/s, the rounds, the ratios
to the peer on 1 and 2 cores, and (``--wet``) the median per CPU second.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import bench_common as bc
import throughput as tp


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packs", required=True)
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--wet", action="store_true", help="YADE viscelcap_wet against dem_jax's copy")
    a = ap.parse_args(argv)
    packs = Path(a.packs).resolve()
    N = a.n
    nsteps = tp.YADE_STEPS.get(N, 1000) if a.wet else tp.STEPS.get(N, 1000)
    steps = {str(N): nsteps}
    got, cpu, load, nb = {}, {}, {}, {}
    peer = "yade" if a.wet else "lammps"

    def add(name, v, c=None, ld=None, b=None):
        print(f"# round {k + 1}: {name}: {v / 1e6:.3f} M particle-steps/s"
              + (f", {c / 1e6:.3f} per CPU-s, load {ld:.1f}, bridges {b}" if c else ""),
              flush=True)
        got.setdefault(name, []).append(v)
        if c is not None:
            cpu.setdefault(name, []).append(c)
        if ld is not None:
            load.setdefault(name, []).append(ld)
        if b is not None:
            nb.setdefault(name, []).append(b)

    for k in range(a.rounds):
        if a.wet:
            for cores in (1, 2):
                r = tp.yade_run(packs, N, "viscelcap_wet", nsteps, cores)
                if isinstance(r, str):
                    print(f"YADE -j{cores} failed: {r}", file=sys.stderr)
                    continue
                wall, c, ld, extra = r
                add(f"yade {cores} core(s)", N * nsteps / wall, N * nsteps / c, ld,
                    extra.get("bridges_end", -1))
        else:
            for r in tp.lammps_rows(packs, [N], False, 1, log=lambda m: None):
                add(f"lammps {r['cores']} core(s)", r["particle_steps_per_s"])
        for x64 in (False, True):
            for cores in (1, 2):
                ld = os.getloadavg()[0]
                for r in tp.dem_jax_child(packs, [N], steps, x64, cores, engine="native",
                                          wet=a.wet, log=lambda m: print(m, file=sys.stderr)):
                    if "particle_steps_per_s" in r:
                        ps = r["particle_steps_per_s"]
                        add(f"dem_jax {r['precision']} {cores} core(s)", ps,
                            ps / r["cpu_util"], ld, r.get("bridges_end"))
        print(f"round {k + 1} done", file=sys.stderr, flush=True)
    med = {name: bc.median(v) for name, v in got.items()}
    ref = {c: med.get(f"{peer} {c} core(s)") for c in (1, 2)}
    print(f"N = {N}, {nsteps} timed steps, {a.rounds} interleaved rounds, M particle-steps/s "
          f"(median; rounds){'; per CPU-s (median); load before; bridges at the end' if a.wet else ''}:")
    for name, v in got.items():
        rat = "".join(f", {med[name] / r:.2f}x {peer} {c}" for c, r in ref.items() if r)
        extra = ""
        if name in cpu:
            rc = "".join(f" = {bc.median(cpu[name]) / bc.median(cpu[f'{peer} {c} core(s)']):.2f}x"
                         f" {peer} {c}" for c in (1, 2) if f"{peer} {c} core(s)" in cpu)
            extra = (f"; {bc.median(cpu[name]) / 1e6:.2f} per CPU-s{rc}; load "
                     f"{', '.join(f'{x:.1f}' for x in load.get(name, []))}; bridges "
                     f"{int(bc.median(nb[name])) if name in nb else '-'}")
        print(f"  {name:26s} {med[name] / 1e6:7.2f}  ({', '.join(f'{x / 1e6:.2f}' for x in v)})"
              f"{rat}{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
