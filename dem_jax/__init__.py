"""dem_jax: differentiable discrete-element method in JAX for cohesive granular materials.

Quick start::

    import dem_jax as dj
    P = dj.make_particles(positions, radius=5e-4, density=2500.0)
    sim = dj.Simulation.create(
        P, laws=dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider"),
        species=dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=2857.0),
        walls=dj.box_walls(lo, hi))
    traj = sim.run(10_000, every=1000)

The public names below are imported on first access (PEP 562), so that ``import dem_jax``
and the ``dem-jax`` command's ``--help`` do not pay for JAX; every submodule
(``dj.drivers``, ``dj.io``, ...) is reachable as an attribute.
"""

import importlib
import importlib.util

__version__ = "0.1.0"

# public name -> submodule that defines it
_EXPORTS = {
    "create_joints": "joints",
    **dict.fromkeys(("init_state", "refresh_accelerations", "rollout", "rollout_jit", "step",
                     "step_jit"), "integrate"),
    **dict.fromkeys(("Damping", "InteractionModel", "alpha_from_restitution",
                     "restitution_from_alpha"), "laws"),
    "Liquid": "liquid",
    "Model": "model",
    **dict.fromkeys(("PARAMETERS", "Params", "make_params"), "params"),
    **dict.fromkeys(("FIELDS", "IntegrityError", "Simulation", "observer"), "simulation"),
    **dict.fromkeys(("Space", "free", "mono_periodic", "periodic"), "space"),
    **dict.fromkeys(("Clumps", "Particles", "PlaneWalls", "SimState", "Walls", "box_walls",
                     "make_clumps", "make_particles", "no_walls", "plane_walls"), "state"),
    **dict.fromkeys(("check_time_step", "contact_duration", "critical_time_step",
                     "hertz_contact_duration"), "timestep"),
    **dict.fromkeys(("cylinder_wall", "polyline", "segments", "shear_box_half"), "walls"),
}

_SUBMODULES = ("analysis", "io", "joints", "laws", "liquid", "timestep", "walls", "prepare")

__all__ = [*_SUBMODULES, *_EXPORTS]


def __getattr__(name):
    mod = _EXPORTS.get(name)
    if mod is not None:
        value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
        globals()[name] = value
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")  # also binds the attribute
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
