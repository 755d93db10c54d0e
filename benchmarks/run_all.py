"""dem_jax benchmark harness: one command for every section of the benchmark issue.

    make bench                       # = python benchmarks/run_all.py --out out/bench
    python benchmarks/run_all.py --out out/bench [--quick] [--peers] [--only NAME ...]

Sections (one module each in this folder, ``run(quick) -> list[dict]``; the heavy work runs
in child processes, see ``bench_common.child``):

  throughput        the peer scene (LAMMPS-settled beds pack_N.xyzr): dem_jax float32/float64
                    on 1 and 2 cores; with --peers LAMMPS 1 and 2 ranks (and YADE if on PATH)
  wet_scene         YADE's viscelcap_wet (Soulié bridges; with --peers, YADE on PATH) against
                    dem_jax's copy of it, native float32/float64 on 1 and 2 cores
  stability         largest stable dt/Δt_c (linear, Hertz), energy drift, size ratio 10,
                    initial overlaps, coincident centres, very fast impacts
  unused_physics    absent versus present-but-zero rolling / cohesion / orientation
  compile_time      compile time per model and size
  time_to_accuracy  error versus wall time (wall impact, Hertz pair, settled bed)
  scaling           cost per particle-step and memory per particle up to the largest N

Outputs in --out: results.csv (one line per row, a ``section`` column, the union of the
sections' columns), results.md (machine description, one table per section, highlights),
results.json (rows with the series behind the plots), PNG plots, bench.log, and packs/
(the settled beds written by LAMMPS ``in.settle`` when missing, cached).

--quick is a smoke run (tiny N, few steps: about 6 minutes on a busy 2-core machine); the
full run is estimated at 1.5–2 hours on 2 cores and is meant for an otherwise idle machine
(the idle fraction before each timed child is recorded). Never part of the test suite.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common as bc  # noqa: E402

SECTIONS = ("throughput", "wet_scene", "stability", "unused_physics", "compile_time",
            "time_to_accuracy", "scaling")


class Log:
    def __init__(self, path):
        self.f = open(path, "a")

    def __call__(self, msg):
        print(msg, flush=True)
        self.f.write(msg + "\n")
        self.f.flush()


def _fmt(v):
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if v == 0:
            return "0"
        a = abs(v)
        return f"{v:.4g}" if 1e-3 <= a < 1e6 else f"{v:.3e}"
    if v is None:
        return ""
    return str(v).replace("|", "\\|").replace("\n", " ")


def _columns(rows):
    cols = {}
    for r in rows:
        for k in r:
            if not k.startswith("_"):
                cols.setdefault(k, None)
    return list(cols)


def write_csv(path, rows):
    cols = ["section"] + [c for c in _columns(rows) if c != "section"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items() if not k.startswith("_")})


def md_table(rows):
    cols = [c for c in _columns(rows) if c != "section"]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |")
    return "\n".join(out)


def highlights(rows):
    """Lines for the top of results.md: ratios to LAMMPS, best settings, engine problems."""
    out = []
    for r in rows:
        s = r.get("section")
        if s == "throughput" and r.get("engine") == "dem_jax" and r.get("case") == "peer_scene":
            rat = " ".join(f"{r[k]:.3f}× LAMMPS {k[-1]} rank{'s' if k[-1] == '2' else ''}"
                           for k in ("ratio_lammps_1", "ratio_lammps_2") if k in r)
            out.append(f"- throughput: dem_jax {r['precision']} N = {r['N']}, {r['cores']} "
                       f"core(s): {r['particle_steps_per_s'] / 1e6:.3f} M particle-steps/s"
                       + (f" = {rat} ({r.get('lammps_source', '')})" if rat else ""))
        if s == "time_to_accuracy" and r.get("case") == "best":
            out.append(f"- time to accuracy, {r['scene']} {r['precision']}: {r['verdict']}")
        if s == "unused_physics" and "ratio_to_absent" in r and r["case"] != "absent":
            out.append(f"- unused physics: {r['case']} (present but zero) runs at "
                       f"{r['ratio_to_absent']:.3f}× the throughput of absent: {r['verdict']}; "
                       f"max |Δx| = {r['max_dx_vs_absent']:.2e} m")
        v = str(r.get("verdict", ""))
        if s == "stability" and ("SILENT" in v or "UNDETECTED" in v or "stopped" in v
                                 or r.get("test") in ("dt_max", "nan_report")):
            out.append(f"- stability {r.get('test')} {r.get('case')} {r.get('precision')}: {v}")
    return out


def write_md(path, rows, mach, args, durations, plots):
    lines = ["# dem_jax benchmarks", "",
             f"Command: `python benchmarks/run_all.py {' '.join(args)}`", "",
             "## Machine", "", "| key | value |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in mach.items()]
    lines += ["", "Timings on a shared machine are noisy: compare numbers measured in the same "
              "run (ratios), see `idle_before` (idle CPU fraction before a timed child).", ""]
    hl = highlights(rows)
    if hl:
        lines += ["## Highlights", ""] + hl + [""]
    for s in SECTIONS:
        rs = [r for r in rows if r.get("section") == s]
        if not rs:
            continue
        mod = importlib.import_module(s)
        doc = (mod.__doc__ or "").strip().split("\n\n")[0]
        lines += [f"## {s}", "", doc, "", f"Section wall time: {durations.get(s, 0):.0f} s", ""]
        key = getattr(mod, "MD_GROUP", None)  # one table per value of this column
        groups = {}
        for r in rs:
            groups.setdefault(r.get(key, "") if key else "", []).append(r)
        for g, grs in groups.items():
            if key and len(groups) > 1:
                lines += [f"### {s}: {g}", ""]
            lines += [md_table(grs), ""]
        for p in plots.get(s, []):
            lines += [f"![{s}]({Path(p).name})", ""]
    Path(path).write_text("\n".join(lines))


def main(argv=None):
    ap = argparse.ArgumentParser(description="dem_jax benchmark harness (see module docstring)")
    ap.add_argument("--out", default="out/bench", help="output folder (default out/bench)")
    ap.add_argument("--quick", action="store_true", help="smoke run: tiny N, few steps")
    ap.add_argument("--peers", action="store_true",
                    help="also run LAMMPS (1 and 2 ranks; YADE if on PATH) in the throughput section")
    ap.add_argument("--only", nargs="+", choices=SECTIONS, metavar="NAME",
                    help=f"run only these sections ({', '.join(SECTIONS)})")
    ap.add_argument("--target", type=float, default=1e-3,
                    help="relative accuracy for time_to_accuracy's 'best' rows (default 1e-3)")
    ap.add_argument("--max-n", type=int, default=None, help="largest N of the scaling section")
    ap.add_argument("--merge", action="store_true",
                    help="keep the other sections' rows of an earlier run in --out (rerun "
                         "some sections with --only into an existing results folder)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    log = Log(out / "bench.log")
    mach = bc.machine()
    mach["idle_fraction_at_start"] = bc.idle_fraction(2.0)
    mach["mode"] = "quick (smoke)" if a.quick else "full"
    log(f"dem_jax benchmarks -> {out}  ({mach['mode']}); {mach['cpu']}, {mach['cores']} cores, "
        f"{mach['memory_GiB']} GiB, jax {mach['jax']}; idle {mach['idle_fraction_at_start']}")
    if mach["idle_fraction_at_start"] < 0.8:
        log("  warning: the machine is busy (idle < 80 %): timings will be noisy")
    rows, durations, plots = [], {}, {}
    if a.merge and (out / "results.json").exists():
        again = set(a.only or SECTIONS)
        old = json.loads((out / "results.json").read_text())
        rows = [r for r in old["rows"] if r.get("section") not in again]
        durations = {k: v for k, v in old.get("durations", {}).items() if k not in again}
        plots = {k: v for k, v in old.get("plots", {}).items() if k not in again}
        mach["merged"] = (f"rows of {sorted({r.get('section') for r in rows})} kept from an "
                          f"earlier run into this folder")
        log(f"  --merge: kept {len(rows)} rows of the other sections")
    t_all = time.perf_counter()
    for s in (a.only or SECTIONS):
        log(f"== {s}")
        t0 = time.perf_counter()
        mod = importlib.import_module(s)
        try:
            got = mod.run(a.quick, out=str(out), peers=a.peers, log=log, target=a.target,
                          max_n=a.max_n)
        except Exception:  # noqa: BLE001 - a failing section must not lose the others
            log(traceback.format_exc())
            got = [dict(case="section failed", note=traceback.format_exc(limit=1)[-300:])]
        durations[s] = time.perf_counter() - t0
        for r in got:
            r["section"] = s
        rows += got
        try:
            plots[s] = [str(p) for p in (mod.plot(got, out) if hasattr(mod, "plot") else [])]
        except Exception:  # noqa: BLE001
            log("  plot failed: " + traceback.format_exc(limit=2))
        log(f"   {s}: {len(got)} rows in {durations[s]:.0f} s")
        # write after every section, so an interrupted run keeps what it measured
        write_csv(out / "results.csv", rows)
        (out / "results.json").write_text(json.dumps(
            dict(machine=mach, rows=rows, durations=durations, plots=plots), indent=1,
            default=bc._json_default))
        write_md(out / "results.md", rows, mach, sys.argv[1:] if argv is None else argv,
                 durations, plots)
    log(f"done in {time.perf_counter() - t_all:.0f} s: {out / 'results.csv'}, "
        f"{out / 'results.md'}, {sum(len(p) for p in plots.values())} plots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
