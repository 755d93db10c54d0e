"""Native engine, 2D scenes (disks in the XY plane, spin about Z): every test here validates
the native engine (dem_jax/native, the 2D scene lifted to z = 0) against the JAX engine's
2D code paths, on one 42-disk scene (:func:`_scene`): a miniature hopper (side planes, a
floor, a door segment driven by 'after', blocked disks, gravity in the plane) with, above
it, disks against every segment feature (both faces, free ends, a capsule, a polyline's
vertex wedge and the foreign start next to it) and a 2D 'cylinder' (a bar).

* stage by stage (one step; test_contract's JAX stage functions, op by op, against the
  kernel's probes): the hopper's laws (linear, clipped damping, Coulomb; dry, uniform,
  capillary) and Hertz + attractive damping + spring-slider + affine cohesion (the 2D
  history vectors, grain-grain and grain-wall); float64 to 1e-9 and float32 to 2e-4 of each
  field's scale (test_contract.TOL_STEP); the segment cases one by one (float64);
* whole runs through Simulation.run (600 steps in three chunks): list rebuilds, the door
  opening at step 200, blocked disks, gravity, uniform cohesion (float64) and the capillary
  law (float32): every grain and wall field, counters and pair state, float64 to 1e-9 and
  float32 to 1e-3 of the field's scale.

Default: the cases that cover each path in each precision once (the test-time budget);
``DEM_JAX_NATIVE2D_FULL=1``: every law set in both precisions, both runs in both.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import native
from test_contract import (DAMPING, TOL_STEP, _close, _compare_runs, _compare_stages, _floats,
                           _jax_stages, _native_stages, randomized)

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")

D = 1e-3  # grain diameter [m]
DTYPES = {"float64": jnp.float64, "float32": jnp.float32}
TOL_RUN = {"float64": 1e-9, "float32": 1e-3}
SPECIES = dict(K_n=[1e3, 2e3], alpha_n=0.2, mu=[0.5, 0.3], K_t=[0.5, 0.3], E=[1e8, 2e8],
               nu=0.3, f0=[2e-4, 1e-4], D_form=2e-5, D_rupt=6e-5, theta=0.3, gamma=0.072,
               V_b=[2e-12, 1e-12])
WALLS = dict(K_n=1e3, alpha_n=0.3, mu=0.4, K_t=0.5, E=1e8, nu=0.3)
HOPPER = ("linear", "clipped", "coulomb")  # scenes/hopper.py laws()
FULL = os.environ.get("DEM_JAX_NATIVE2D_FULL") == "1"  # every case (see STAGE_CASES, RUNS)


def _laws(normal, damping, tangential, cohesion):
    return dj.InteractionModel(normal, DAMPING[damping], tangential=tangential,
                               cohesion=cohesion)


def _params(laws, tangential):
    spring = tangential == "spring_slider"
    hertz = ("E", "nu") if laws.normal == "hertz" else ()
    sp = {k: v for k, v in SPECIES.items() if k in laws.required_params() or k in hertz}
    wp = {k: v for k, v in WALLS.items() if k in laws.required_params(walls=True) or k in hertz}
    if spring:  # a stiffness [N/m] here
        sp["K_t"], wp["K_t"] = [3e2, 5e2], 3e2
    return sp, wp


def _scene(dtype=jnp.float64, t_open=0.0, seed=3):
    """A 2D hopper in miniature with every segment feature above it. Returns (particles,
    walls).

    Below: 24 disks on a lattice between two side planes (walls 0, 1), over a door segment
    (wall 3, driven along X by 'after'(-0.05 m/s, t_open)) flanked by four blocked disks, a
    floor plane (wall 2). Above: disks placed against a V polyline (walls 4, 5: both faces,
    its free ends, the vertex wedge below the joint, and a disk on the first arm's face next
    to the vertex, the second arm's foreign start), a capsule segment (wall 6, h = 0.1 D:
    both faces, both ends) and a 2D 'cylinder' of finite height (wall 7, a bar 0.8 D wide
    from y = 7 D to 9 D: both sides, its top face); listed in FEATURES."""
    rng = np.random.default_rng(seed)
    a, n_cols, n_rows = 0.985 * D, 8, 3
    g = np.stack(np.meshgrid(np.arange(n_cols), np.arange(n_rows), indexing="ij"), -1)
    xm = (g.reshape(-1, 2) + 0.5) * a
    W = n_cols * a
    xf = np.array([[0.5 * a, -0.5 * a], [1.5 * a, -0.5 * a], [W - 0.5 * a, -0.5 * a],
                   [W - 1.5 * a, -0.5 * a]])
    s2, d = np.sqrt(0.5), 0.45 * D  # centre distance to the feature (overlap ~0.05 D)
    xa = np.array([
        [2.0 * D - d * s2, 5.0 * D - d * s2],  # first arm, outer face
        [2.0 * D + d * s2, 5.0 * D + d * s2],  # first arm, inner face
        [4.0 * D + d * s2, 5.0 * D - d * s2],  # second arm, outer face
        [3.0 * D, 4.0 * D - d],                # vertex wedge (owned by the second arm)
        [2.3 * D, 4.064 * D],                  # first arm face; second arm's foreign start
        [1.0 * D - d * s2, 6.0 * D + d * s2],  # free start
        [5.0 * D + d * s2, 6.0 * D + d * s2],  # free end
        [2.5 * D, 8.1 * D + d],                # capsule, face above
        [3.0 * D, 7.9 * D - d],                # capsule, face below
        [1.4 * D - d, 8.0 * D],                # capsule, start
        [3.6 * D + d * s2, 8.0 * D + d * s2],  # capsule, end
        [5.8 * D - d, 8.0 * D],                # bar, left side
        [6.6 * D + d, 7.5 * D],                # bar, right side
        [6.2 * D, 9.0 * D + d],                # bar, top face
    ])
    x = np.concatenate([xm + rng.uniform(-0.01, 0.01, xm.shape) * D, xf,
                        xa + rng.uniform(-0.02, 0.02, xa.shape) * D])
    n = len(x)
    R = D / 2 * rng.uniform(0.95, 1.03, n)
    fixed = (np.arange(n) >= len(xm)) & (np.arange(n) < len(xm) + len(xf))
    P = dj.make_particles(x, R, density=2500.0, species=np.arange(n) % 2, blocked=fixed,
                          dtype=dtype)
    P = dataclasses.replace(
        P, v=jnp.asarray(np.where(fixed[:, None], 0.0, rng.normal(0, 0.05, (n, 2))), P.x.dtype),
        w=jnp.asarray(np.where(fixed[:, None], 0.0, rng.normal(0, 20.0, (n, 1))), P.x.dtype))
    walls = dj.plane_walls([[0.02 * D, 0.0], [W - 0.02 * D, 0.0], [0.0, -a + 0.03 * D]],
                           [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    walls = (walls + dj.segments([[1.6 * a, 0.03 * D]], [[W - 1.6 * a, 0.03 * D]])
             + dj.polyline([[1.0 * D, 6.0 * D], [3.0 * D, 4.0 * D], [5.0 * D, 6.0 * D]])
             + dj.segments([[1.5 * D, 8.0 * D]], [[3.5 * D, 8.0 * D]], thickness=0.2 * D)
             + dj.cylinder_wall([6.2 * D, 7.0 * D], [0.0, 1.0], 0.4 * D, height=2.0 * D,
                                inside=False))
    for k in range(walls.n):
        walls = dj.drivers.drive(walls, k, x="fixed", y="fixed")
    walls = dj.drivers.drive(walls, 3, x=dj.drivers.after(-0.05, t_open))
    return P, walls


# the walls each placed disk touches (the first FEATURES[0] disks: the hopper's)
FEATURES = (28, [[4], [4], [5], [5], [4], [4], [5], [6], [6], [6], [6], [7], [7], [7]])


def _sim(P, walls, laws, sp, wp, engine="jax", dt=2e-6, skin=0.1e-3):
    return dj.Simulation.create(P, laws=laws, species=sp, walls=walls, wall_params=wp, dt=dt,
                                skin=skin, gravity=np.array([0.0, -9.81]), engine=engine,
                                unused="ignore")


# jitted: the 2D shapes share no op-by-op compilation with test_contract's 3D cases, and one
# compiled step per case costs less than compiling each op of the first case
_jax_stages_jit = jax.jit(_jax_stages, static_argnums=0)
_BASE = {}


def _setup(combo, dtype):
    """(model, params, state) of a combination on a 2D base scene: random history on every
    listed pair and grain-wall pair (spring-slider), random bonds and bridge volumes
    (cohesion), random accelerations and angular accelerations (the drift)."""
    key = dtype
    if key not in _BASE:
        P, walls = _scene(dtype=DTYPES[dtype])
        laws = _laws("linear", "clipped", "spring_slider", "uniform")
        sp, wp = _params(laws, "spring_slider")
        _BASE[key] = _sim(P, walls, laws, sp, wp)
    base = _BASE[key]
    laws = _laws(*combo)
    sp, wp = _params(laws, combo[2])
    return randomized(base, laws, sp, wp, combo)


# the hopper's laws (scenes/hopper.py laws()), then the 2D history vectors; (combo, dtypes
# run by default, dtypes run with DEM_JAX_NATIVE2D_FULL=1): every case compiles a JAX step
# (~5 s of CPU), so the default set is the least that covers each new path in each precision
STAGE_CASES = [
    (HOPPER + (None,), (), ("float64", "float32")),
    (HOPPER + ("uniform",), (), ("float64", "float32")),
    (HOPPER + ("capillary",), ("float64", "float32"), ("float64", "float32")),
    (("hertz", "attractive", "spring_slider", "affine"), ("float64",), ("float64", "float32")),
]
_STAGE = [(c, d) for c, ds, full in STAGE_CASES for d in (full if FULL else ds)]


@pytest.mark.parametrize("combo,dtype", _STAGE, ids=["-".join(map(str, c)) + f"-{d}"
                                                     for c, d in _STAGE])
def test_stage_native_vs_jax_2d(combo, dtype):
    """engine: native (2D) against jax (2D), one step, every stage field by field."""
    model, params, state = _setup(combo, dtype)
    assert model.dim == 2 and native.unsupported(model, state) is None
    assert "orientation" in native.unsupported(dataclasses.replace(model, orientation=True),
                                               state)
    ref = jax.device_get(_jax_stages_jit(model, params, state))
    nat = jax.device_get(_native_stages(model, params, state))
    assert np.sum(np.asarray(ref["pair_geometry"]["D_n"]) < 0) >= 20
    wf = np.asarray(ref["wall_contacts"]["wall_force"])
    assert np.all(np.any(wf != 0, axis=1)), wf  # every wall carries a grain
    _compare_stages(nat, ref, state.particles.n, TOL_STEP[dtype], model.laws)


def test_segment_cases_native_vs_jax():
    """engine: native (2D) against jax: each placed disk touches the feature it was placed
    on and no other (walls.distances, the JAX geometry: at the polyline's joint one contact,
    not two), and the kernel's wall force on each is the JAX engine's (the segment geometry
    case by case, float64; the undamped laws: no force clipped to zero)."""
    model, params, state = _setup(("hertz", "attractive", "spring_slider", "affine"), "float64")
    P, walls = state.particles, state.walls
    D_n, _ = dj.walls.distances(walls, P.x, P.radius)
    k0, want = FEATURES
    touching = np.asarray(D_n)[k0:] < 0
    assert [list(np.flatnonzero(r)) for r in touching] == want
    ref = jax.device_get(_jax_stages_jit(model, params, state))
    nat = jax.device_get(_native_stages(model, params, state))
    Fw = lambda s: (np.asarray(s["wall_contacts"]["F"]) - np.asarray(s["scatter"]["F"]))[k0:]
    assert np.all(np.linalg.norm(Fw(ref), axis=1) > 0)
    _close("wall share of F", Fw(nat), Fw(ref), 1e-9)


# --- whole runs --------------------------------------------------------------------------

def _run_sim(cohesion, dtype, engine):
    """The scene of :func:`_scene` with the door opening at t = 0.4 ms (step 200 of 600),
    the disks 4x faster: the list is rebuilt."""
    P, walls = _scene(dtype=DTYPES[dtype], t_open=4e-4)
    laws = _laws(*HOPPER, cohesion)
    sp, wp = _params(laws, "coulomb")
    if cohesion == "uniform":
        sp.update(D_form=6e-5, D_rupt=6e-5)  # hopper.species_for: no hysteresis
    P = dataclasses.replace(P, v=P.v * 4.0)  # faster: rebuilds within the run
    return _sim(P, walls, laws, sp, wp, engine=engine)


# (cohesion, dtype); the others with DEM_JAX_NATIVE2D_FULL=1 (each compiles a JAX run)
RUNS = [("uniform", "float64"), ("capillary", "float32")]
if FULL:
    RUNS += [("uniform", "float32"), ("capillary", "float64")]


@pytest.mark.parametrize("cohesion,dtype", RUNS, ids=[f"{c}-{d}" for c, d in RUNS])
def test_run_native_vs_jax_2d(cohesion, dtype):
    """engine: native (2D) against jax (2D), 600 steps in three chunks through
    Simulation.run: positions, velocities, spins, accelerations, wall loads, the door's
    position, counters and pair state."""
    a, b = _run_sim(cohesion, dtype, "jax"), _run_sim(cohesion, dtype, "native")
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    tol = TOL_RUN[dtype]
    dtypes = _floats(a)
    door0 = float(b.state.walls.point[3, 0])
    x0 = np.asarray(b.state.particles.x)
    for _ in range(3):
        a.run(200, every=200, progress=False)
        b.run(200, every=200, progress=False)
        assert _floats(a) == dtypes and _floats(b) == dtypes
        _compare_runs(a, b, tol)  # test_contract's: x, v, w, a, wall loads, counters, pairs
        _close("dw", b.state.particles.dw, a.state.particles.dw, tol)
        for f in ("point", "velocity"):
            _close(f"walls.{f}", getattr(b.state.walls, f), getattr(a.state.walls, f), tol)
    assert int(b.state.n_rebuilds) >= 1
    assert float(b.state.walls.point[3, 0]) < door0  # the door opened
    fixed = np.asarray(b.state.particles.blocked)  # the blocked disks stayed put
    np.testing.assert_array_equal(np.asarray(b.state.particles.x)[fixed], x0[fixed])
    if cohesion == "capillary":
        assert np.sum(np.asarray(b.state.pair["bonded"]) > 0) >= 10
