"""The ``dem-jax`` command: one argparse parser with a subcommand per scene.

``dem-jax --help`` lists the subcommands, ``dem-jax SUBCOMMAND --help`` its options,
``dem-jax --version`` the version; a bare ``dem-jax`` prints the help and exits with status 2
without running anything. Arguments are parsed before any scene module is imported, so help
and usage errors never import JAX.

A subcommand is one :func:`register` call: its name, a one-line help, a function adding its
arguments to an ``argparse`` parser (pure argparse, no heavy imports) and the target
``"module:function"`` called with the parsed ``argparse.Namespace``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import numbers
import sys
from typing import Callable

PROG = "dem-jax"


@dataclasses.dataclass(frozen=True)
class Command:
    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    target: str  # "package.module:function", called with the parsed Namespace
    description: str | None = None


COMMANDS: dict[str, Command] = {}


def register(name, help, add_arguments, target, description=None) -> Command:
    """Add (or replace) the subcommand ``name``; see the module docstring."""
    cmd = Command(name, help, add_arguments, target, description)
    COMMANDS[name] = cmd
    return cmd


# ---------------------------------------------------------------- scene arguments (no jax here)
def _positive(kind):
    what = {int: "an integer", float: "a number"}[kind]

    def check(s):
        try:
            v = kind(s)
        except ValueError:
            v = None
        if v is None or not v > 0:
            raise argparse.ArgumentTypeError(f"expected {what} > 0, got {s!r}")
        return v
    return check


def _deposit_args(p):
    p.add_argument("--n", type=_positive(int), default=3000, help="number of grains (default: %(default)s)")
    p.add_argument("--out", default="out/deposit",
                   help="output directory for deposit.h5 and the ParaView series "
                        "(default: %(default)s)")
    p.add_argument("--max-time", type=_positive(float), default=0.4,
                   help="physical time limit [s] (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--no-vtu", action="store_true", help="skip the ParaView output")


def _wet_args(p):
    p.add_argument("out", nargs="?", default="out/wet",
                   help="output directory for wet.png (default: %(default)s)")
    p.add_argument("--n", type=_positive(int), default=600, help="number of grains (default: %(default)s)")


def _impact_args(p):
    p.add_argument("out", nargs="?", default="out/impact",
                   help="output directory for figs. 2.26-2.29 (default: %(default)s)")


def _janssen_args(p):
    p.add_argument("out", nargs="?", default="out/janssen.png",
                   help="output figure (default: %(default)s)")
    p.add_argument("--ns", type=_positive(int), nargs="+", default=[100, 250, 500, 800],
                   help="grain counts, one deposition each (default: %(default)s)")


def _capillary_args(p):
    p.add_argument("out", nargs="?", default="out/capillary_curves.png",
                   help="output figure (default: %(default)s)")


def _run_args(p):
    p.add_argument("config", nargs="?",
                   help="scene file (TOML), or the name of a shipped one (see --list)")
    p.add_argument("--out", default=None,
                   help="output directory (default: out/<file name without .toml>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of the file, e.g. --set shear.sigma=500 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--jobs", type=_positive(int), default=None, metavar="N",
                   help="run a campaign's runs in N worker processes at once, each with "
                        "DEM_JAX_THREADS = cores // N unless set (default: campaign.jobs "
                        "of the file, else 1)")
    p.add_argument("--list", action="store_true", help="list the shipped scene files and exit")


register("run", "run a scene file (TOML) or a campaign of runs; resumes an interrupted campaign",
         _run_args, "dem_jax.config:run_cli")
register("deposit", "gravity deposition of polydisperse spheres in a box (the main job)",
         _deposit_args, "dem_jax.scenes.deposit:run_cli")
register("wet", "Z_L versus water content and the wet/dry column (fig. 3.39, §4.1.2.1)",
         _wet_args, "dem_jax.scenes.wet:run_cli")
register("impact", "thesis stability benchmark: a grain thrown against a wall (figs. 2.26-2.29)",
         _impact_args, "dem_jax.scenes.impact:run_cli")
register("janssen", "Janssen effect in a frictional tube (fig. 3.27)",
         _janssen_args, "dem_jax.scenes.janssen:run_cli")
register("capillary", "Soulié capillary force-distance curves (fig. 2.12)",
         _capillary_args, "dem_jax.scenes.capillary:run_cli")


# ---------------------------------------------------------------- parser
def _version():
    from . import __version__  # the package __init__ imports nothing heavy
    return __version__


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, description="dem_jax: discrete-element scenes of cohesive granular materials.",
        epilog=f"'{PROG} SUBCOMMAND --help' shows the options of a subcommand.")
    ap.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    sub = ap.add_subparsers(dest="command", metavar="SUBCOMMAND", title="subcommands")
    for cmd in COMMANDS.values():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description or cmd.help)
        cmd.add_arguments(p)
    return ap


def parse(argv=None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def run(args: argparse.Namespace):
    """Import the subcommand's module (only now: it imports JAX) and call its target."""
    module, func = COMMANDS[args.command].target.split(":")
    return getattr(importlib.import_module(module), func)(args)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help(sys.stderr)
        return 2
    rc = run(args)
    return rc if isinstance(rc, int) else 0


def scene_main(name, argv=None) -> int:
    """``python -m dem_jax.scenes.NAME ARGS`` = ``dem-jax NAME ARGS``."""
    return main([name, *(sys.argv[1:] if argv is None else argv)])


# ---------------------------------------------------------------- printing
def fmt(value, digits=6) -> str:
    """Plain text for numbers and containers of numbers: ``0.25``, ``[1, 2.5]``,
    ``h0=0.011 h1=0.0109``; numpy scalars and arrays print as Python numbers (never
    ``np.float64(...)``)."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()  # numpy / jax scalar or array -> Python numbers and lists
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return f"{float(value):.{digits}g}"
    if isinstance(value, dict):
        return " ".join(f"{k}={fmt(v, digits)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(fmt(v, digits) for v in value) + "]"
    return str(value)


if __name__ == "__main__":
    sys.exit(main())
