"""Start-up cost: ``import dem_jax``, the whole library loaded, and ``dem-jax --help``.

Run: ``python benchmarks/import_time.py [--repeats 3]``. Each figure is the median wall
time of fresh interpreters (seconds); the machine's load changes them, so compare runs made
side by side. Issue 12 asks for ``import dem_jax`` under 3 s and the CLI help under 1 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CASES = {
    "import dem_jax": [sys.executable, "-c", "import dem_jax"],
    "import dem_jax + library loaded": [sys.executable, "-c",
                                        "import dem_jax as dj; dj.Simulation; dj.rollout; dj.io"],
    "import jax (reference)": [sys.executable, "-c", "import jax"],
    "dem-jax --help": [sys.executable, "-m", "dem_jax.cli", "--help"],
    "dem-jax deposit --help": [sys.executable, "-m", "dem_jax.cli", "deposit", "--help"],
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    env = dict(os.environ, JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    for name, cmd in CASES.items():
        ts = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
            ts.append(time.perf_counter() - t0)
        print(f"{name:34s} median {statistics.median(ts):6.2f} s  "
              f"(runs {', '.join(f'{t:.2f}' for t in ts)})")


if __name__ == "__main__":
    main()
