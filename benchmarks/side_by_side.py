"""Interleaved re-measurement of one N of the peer scene: LAMMPS and dem_jax take turns.

The throughput section times every LAMMPS run first and every dem_jax configuration after
it, so a slow minute on a shared machine lands on one configuration only. This script
alternates them: for each round, LAMMPS 1 and 2 ranks, then dem_jax (native engine) float32
and float64 on 1 and 2 cores, and reports the median of the rounds and the ratios.

Usage: python benchmarks/side_by_side.py --packs DIR [--n 16000] [--rounds 3]
(DIR holds the harness's pack_N.xyzr; LAMMPS ``lmp`` and ``mpirun`` must be on PATH).
Prints one line per configuration: name, median M particle-steps/s, the rounds, and the
ratios to LAMMPS 1 and 2 ranks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bench_common as bc
import throughput as tp


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packs", required=True)
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)
    packs = Path(a.packs).resolve()
    N = a.n
    steps = {str(N): tp.STEPS.get(N, 1000)}
    got = {}
    for k in range(a.rounds):
        for r in tp.lammps_rows(packs, [N], False, 1, log=lambda m: None):
            got.setdefault(f"lammps {r['cores']} rank(s)", []).append(r["particle_steps_per_s"])
        for x64 in (False, True):
            for cores in (1, 2):
                for r in tp.dem_jax_child(packs, [N], steps, x64, cores, engine="native",
                                          log=lambda m: print(m, file=sys.stderr)):
                    if "particle_steps_per_s" in r:
                        got.setdefault(f"dem_jax {r['precision']} {cores} core(s)", []).append(
                            r["particle_steps_per_s"])
        print(f"round {k + 1} done", file=sys.stderr, flush=True)
    med = {name: bc.median(v) for name, v in got.items()}
    l1, l2 = med.get("lammps 1 rank(s)"), med.get("lammps 2 rank(s)")
    print(f"N = {N}, {a.rounds} interleaved rounds, M particle-steps/s (median; rounds):")
    for name, v in got.items():
        rat = "".join(f", {med[name] / ref:.2f}x LAMMPS {k}" for k, ref in ((1, l1), (2, l2))
                      if ref)
        print(f"  {name:26s} {med[name] / 1e6:7.2f}  ({', '.join(f'{x / 1e6:.2f}' for x in v)})"
              f"{rat}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
