"""Native engine, clumps: every test here validates the native engine (dem_jax/native) against
the JAX engine (dem_jax/integrate.py: _clump_members, _clump_reaction, the drivers' halves
applied to state.Clumps) on one small 2D scene (:func:`_scene`), a trafficability cell in
miniature: disks on a fixed row in a cell periodic along X, under a rigid "shoe" (a clump:
a plate of disks spanning the period plus one grouser disk) driven along X at constant
velocity and along Y by a constant force, its plate against a fixed ceiling plane.

* stage by stage (one step; test_contract's JAX stage functions against the kernel's
  probes), the trafficability laws (linear, clipped damping, Coulomb, uniform cohesion,
  scenes/traffic.py laws()): the members placed from the clump in the drift (one crosses the
  periodic boundary in this step), the clump's resultant force after the force pass (pairs
  and the wall), its drivers' second half, the members' velocities in the kick; float64 to
  1e-9 and float32 to 2e-4 of each field's scale (test_contract.TOL_STEP);
* a whole run through Simulation.run (600 steps in three chunks, float64, 1e-9 of each
  field's scale): list rebuilds, the members wrapping around the period, every grain field,
  the clump's point, velocity, acceleration and load, counters and pair state.
"""

import dataclasses
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import native
from test_contract import (TOL_STEP, _close, _compare_runs, _compare_stages, _jax_stages,
                           _native_stages, randomized)

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")

D = 1e-3  # disk diameter [m]
NX = 8  # disks across the period
L = NX * D  # period along X [m]
V_SHOE, F_SHOE = 0.1, -0.05  # the clump's X velocity [m/s] and Y force [N]
LAWS = ("linear", "clipped", "coulomb", "uniform")  # scenes/traffic.py laws()
SPECIES = dict(K_n=[1e3, 2e3], alpha_n=0.3, mu=[0.5, 0.4], K_t=[0.5, 0.3],
               f0=[[2e-4, 0.0], [0.0, 0.0]], D_form=2e-5, D_rupt=2e-5)
WALLS = dict(K_n=1e3, alpha_n=0.3, mu=0.4, K_t=0.5)
DTYPES = {"float64": jnp.float64, "float32": jnp.float32}


def _laws():
    return dj.InteractionModel("linear", dj.Damping(), tangential="coulomb", cohesion="uniform")


def _scene(dtype="float64", engine="jax", seed=5):
    """A fixed row of NX disks, two rows of soil disks (random sizes, velocities and spins),
    the shoe (species 1: a plate of NX disks spanning the period, its last disk 0.5 um short
    of the boundary, and a grouser disk below the plate's middle, touching the soil) driven
    at V_SHOE along X and F_SHOE along Y, and a fixed ceiling plane pressing on the plate."""
    rng = np.random.default_rng(seed)
    a = 0.985 * D
    k = np.arange(NX)
    base = np.column_stack([(k + 0.5) * D, np.full(NX, 0.5 * D)])
    soil = np.concatenate([np.column_stack([(k + 0.5 + 0.5 * r) % NX * D,
                                            np.full(NX, 0.5 * D + a * (r + 1))])
                           for r in range(2)])
    soil += rng.uniform(-0.01, 0.01, soil.shape) * D
    y_top = 0.5 * D + 2 * a
    y_plate = y_top + 2 * a
    plate = np.column_stack([(k + 1.0) * D - 0.5e-6, np.full(NX, y_plate)])
    grouser = np.array([[4.5 * D, y_top + a]])
    x = np.concatenate([base, soil, plate, grouser])
    n, n_shoe = len(x), NX + 1
    R = 0.5 * D * np.concatenate([np.ones(NX), rng.uniform(0.95, 1.03, len(soil)),
                                  np.full(n_shoe, 0.999)])
    fixed = np.arange(n) < NX
    shoe = np.arange(n) >= n - n_shoe
    P = dj.make_particles(x, R, density=2500.0, species=shoe.astype(int), blocked=fixed,
                          dtype=DTYPES[dtype])
    free = ~fixed & ~shoe
    P = dataclasses.replace(
        P, v=jnp.asarray(np.where(free[:, None], rng.normal(0, 0.1, (n, 2)), 0.0), P.x.dtype),
        w=jnp.asarray(np.where(free[:, None], rng.normal(0, 50.0, (n, 1)), 0.0), P.x.dtype))
    P, cl = dj.make_clumps(P, [np.flatnonzero(shoe)])
    cl = dj.drivers.drive(cl, 0, x=dj.drivers.velocity(V_SHOE), y=dj.drivers.force(F_SHOE))
    ceiling = dj.plane_walls([[0.0, y_plate + 0.48 * D]], [[0.0, -1.0]])
    ceiling = dj.drivers.drive(ceiling, 0, x="fixed", y="fixed")
    space = dj.mono_periodic((0.0, 0.0), (L, y_plate + 2 * D), axis=0)
    return dj.Simulation.create(P, laws=_laws(), species=SPECIES, walls=ceiling,
                                wall_params=WALLS, space=space, clumps=cl, dt=1e-5,
                                skin=0.1e-3, engine=engine, unused="ignore")


# jitted: one compiled program per precision (op by op, every op of these shapes would
# compile once: slower for one case)
_jax_stages_jit = jax.jit(_jax_stages, static_argnums=0)
_native_stages_jit = jax.jit(_native_stages, static_argnums=0)
_BASE = {}


def _base(dtype):
    """The float64 scene, once per module (its set-up compiles the neighbour allocation);
    float32: the same state and parameters cast (every floating-point leaf)."""
    if "float64" not in _BASE:
        _BASE["float64"] = _scene("float64")
    b = _BASE["float64"]
    if dtype == "float64":
        return b
    cast = lambda t: jax.tree_util.tree_map(
        lambda a: a.astype(DTYPES[dtype]) if jnp.issubdtype(a.dtype, jnp.floating) else a, t)
    return SimpleNamespace(model=b.model, state=cast(b.state), params=cast(b.params))


@pytest.mark.parametrize("dtype", list(DTYPES))
def test_stage_clumps_native_vs_jax(dtype):
    """engine: native (2D, clumps) against jax, one step, every stage field by field, the
    bodies stage with the clump's point, velocity, acceleration and load."""
    model, params, state = randomized(_base(dtype), _laws(), SPECIES, WALLS, LAWS)
    assert state.particles.x.dtype == DTYPES[dtype]
    assert native.unsupported(model, state) is None
    ref = jax.device_get(_jax_stages_jit(model, params, state))
    nat = jax.device_get(_native_stages_jit(model, params, state))
    cl = state.clumps
    mem = np.flatnonzero(np.asarray(cl.member) >= 0)
    # the scene exercises the clump: both axes loaded, the ceiling touched, a member wrapped
    F = np.asarray(ref["bodies"]["clump_force"])[0]
    assert np.all(np.abs(F) > 0) and np.asarray(ref["wall_contacts"]["wall_force"])[0, 1] > 0
    unwrapped = np.asarray(cl.point)[0, 0] + np.asarray(cl.offset)[mem, 0] + V_SHOE * 1e-5
    assert np.any(unwrapped > L) and np.all(np.asarray(ref["drift"]["x"])[mem, 0] < L)
    _compare_stages(nat, ref, state.particles.n, TOL_STEP[dtype], model.laws)


def test_run_clumps_native_vs_jax():
    """engine: native (2D, clumps) against jax, 600 steps in three chunks through
    Simulation.run (float64): every grain field, the clump and its load, counters, pairs."""
    a, b = _scene(engine="jax"), _scene(engine="native")
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    tol = 1e-9
    y0 = float(b.state.clumps.point[0, 1])
    for _ in range(3):
        a.run(200, every=200, progress=False)
        b.run(200, every=200, progress=False)
        _compare_runs(a, b, tol)  # test_contract's: x, v, w, a, wall loads, counters, pairs
        _close("dw", b.state.particles.dw, a.state.particles.dw, tol)
        for f in ("point", "velocity", "accel"):
            _close(f"clumps.{f}", getattr(b.state.clumps, f), getattr(a.state.clumps, f), tol)
        _close("clump_force", b.state.clump_force, a.state.clump_force, tol)
    st = b.state
    assert int(st.n_rebuilds) >= 1
    assert float(st.clumps.point[0, 0] - st.clumps.origin[0, 0]) == pytest.approx(
        V_SHOE * 600 * 1e-5, rel=1e-9)
    assert float(st.clumps.point[0, 1]) != y0  # the force-driven axis moved
    mem = np.asarray(st.clumps.member) >= 0
    x = np.asarray(st.particles.x)[mem]
    np.testing.assert_allclose(x[:, 1], np.asarray(st.clumps.point)[0, 1]
                               + np.asarray(st.clumps.offset)[mem, 1], rtol=1e-12)
    assert np.all((x[:, 0] >= 0) & (x[:, 0] < L)) and np.any(
        np.asarray(st.clumps.point)[0, 0] + np.asarray(st.clumps.offset)[mem, 0] > L)
    np.testing.assert_allclose(np.asarray(st.particles.v)[mem],
                               np.broadcast_to(np.asarray(st.clumps.velocity)[0], x.shape))


def test_unsupported_clumps():
    """The kernel refuses, by name, clumps with a liquid model and 3D clumps (not checked)."""
    sim = _base("float64")
    model = dataclasses.replace(sim.model, liquid=dj.Liquid("RAY"), laws=dj.InteractionModel(
        "linear", dj.Damping(), tangential="coulomb", cohesion="capillary_liquid"))
    assert "clumps with a liquid model" in native.unsupported(model, sim.state)
    model3 = SimpleNamespace(dim=3, laws=sim.model.laws, liquid=None, orientation=False)
    assert "3D clumps" in native.unsupported(model3, sim.state)
