"""dem_jax: differentiable discrete-element method in JAX for cohesive granular materials.

Quick start::

    import dem_jax as dj
    P = dj.make_particles(positions, radius=5e-4, density=2500.0)
    sim = dj.Simulation.create(
        P, laws=dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider"),
        species=dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=2857.0),
        walls=dj.box_walls(lo, hi))
    traj = sim.run(10_000, every=1000)
"""

from . import analysis, io, joints, laws, liquid, timestep
from .joints import create_joints
from .integrate import init_state, refresh_accelerations, rollout, rollout_jit, step, step_jit
from .laws import (Damping, InteractionModel, alpha_from_restitution,
                   restitution_from_alpha)
from .liquid import Liquid
from .model import Model
from .params import PARAMETERS, Params, make_params
from .simulation import FIELDS, IntegrityError, Simulation, observer
from .space import Space, free, mono_periodic, periodic
from .state import (Clumps, Particles, PlaneWalls, SimState, Walls, box_walls, make_clumps,
                    make_particles, no_walls, plane_walls)
from .timestep import check_time_step, contact_duration, critical_time_step, hertz_contact_duration
from . import walls
from .walls import cylinder_wall, polyline, segments, shear_box_half
from . import prepare

__version__ = "0.1.0"

__all__ = [
    "analysis", "io", "laws", "liquid", "Liquid", "timestep", "init_state", "refresh_accelerations", "rollout", "rollout_jit",
    "step", "step_jit", "Damping", "InteractionModel", "alpha_from_restitution",
    "restitution_from_alpha", "Model", "PARAMETERS", "Params", "make_params", "FIELDS",
    "Simulation", "IntegrityError", "observer", "Space", "free", "mono_periodic", "periodic", "Particles",
    "PlaneWalls", "SimState", "box_walls", "make_particles", "no_walls", "plane_walls",
    "check_time_step", "contact_duration", "critical_time_step", "hertz_contact_duration",
    "joints", "create_joints",
    "walls", "cylinder_wall", "shear_box_half", "segments", "polyline",
    "prepare",
]
