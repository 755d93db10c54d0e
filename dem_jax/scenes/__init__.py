"""Benchmark and reproduction scenes of the thesis (each module is runnable with
``python -m dem_jax.scenes.<name>``).

Scenes are imported on first access (``dem_jax.scenes.impact``), so that running one of
them with ``python -m`` does not import it twice.
"""

import importlib

__all__ = ["capillary", "deposit", "direct_shear", "hopper", "impact", "janssen", "traffic", "wet"]

#: scenes that run from a scene file (``dem-jax run CONFIG.toml``): each defines SCHEMA and
#: run_config (see :mod:`dem_jax.config`)
CONFIG_SCENES = ("direct_shear", "hopper", "traffic")


def __getattr__(name):
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
