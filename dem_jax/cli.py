"""The ``dem-jax`` command.

    dem-jax deposit [--n 3000] [--out out/deposit]   gravity deposition (default job)
    dem-jax impact OUTDIR                             thesis wall-impact figures 2.26-2.29
    dem-jax wet OUTDIR                                Z_L(w) and wet/dry column (fig. 3.39)
"""

from __future__ import annotations

import sys


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = argv.pop(0) if argv and not argv[0].startswith("-") else "deposit"
    if cmd == "deposit":
        from .scenes import deposit
        deposit.main(argv)
    elif cmd == "wet":
        from .scenes import wet
        wet.main(argv)
    elif cmd == "impact":
        from .scenes import impact
        impact.main(argv)
    else:
        print(__doc__)
        raise SystemExit(f"unknown command {cmd!r}; accepted: deposit, impact, wet")


if __name__ == "__main__":
    main()
