"""Child process of the benchmark harness: ``python benchmarks/_worker.py MODULE FUNC JSON [--x64]``.

Imports ``MODULE`` from this folder, calls ``FUNC(**json.loads(JSON))`` and prints every row
it yields (a generator) or returns (a list) as an ``@@ROW {json}`` line (bench_common.emit),
so that the parent keeps the rows measured before a timeout or a crash. ``--x64`` enables
float64 before JAX is used (it is process-global). Each row gets ``cpu_util`` only if the
function sets it; nothing else is added.
"""

import json
import os
import sys


def main():
    args = sys.argv[1:]
    x64 = "--x64" in args
    args = [a for a in args if a != "--x64"]
    module, func, kwargs = args[0], args[1], json.loads(args[2])
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, here)
    import jax
    if x64:
        jax.config.update("jax_enable_x64", True)
    import importlib
    from bench_common import emit
    out = getattr(importlib.import_module(module), func)(**kwargs)
    for row in (out or []):
        emit(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
