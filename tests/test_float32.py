"""Float32 runs under x64 (the tests enable it): float32 grains give a float32 JAX step and
run, every state leaf keeping its dtype, whatever precision the walls, drivers and tables were
built in (their constructors default to float64 under x64)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import integrate as I

D = 1e-3
LAWS = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider", cohesion="uniform")
SPECIES = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=3e3, f0=2e-3, D_form=2e-5, D_rupt=6e-5)
WALLS = dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=3e3)


def _dtypes(tree):
    return {jax.tree_util.keystr(k): a.dtype for k, a in jax.tree_util.tree_flatten_with_path(tree)[0]}


def _grains_and_walls():
    """27 grains (float32 positions) on a loose lattice in a closed box: a fixed floor and
    side walls (float64, the constructors' default under x64), one side wall driven at
    constant velocity, a force-driven lid."""
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = ((g + 0.5) * 1.05 * D + rng.uniform(-0.02, 0.02, g.shape) * D).astype(np.float32)
    L = 3 * 1.05 * D
    walls = dj.box_walls([0, 0, 0], [L, L + 0.3 * D, L], open_top=False)
    assert walls.point.dtype == jnp.float64
    nrm = np.asarray(walls.normal)
    lid, side = int(np.argmin(nrm[:, 1])), int(np.argmax(nrm[:, 0]))
    walls = dj.drivers.drive(walls, lid, y=dj.drivers.force(-1e-3))
    walls = dj.drivers.drive(walls, side, x=dj.drivers.velocity(0.01))
    return x, walls, L


def _check_step_keeps_dtypes(model, params, state):
    out = jax.eval_shape(lambda p, s: I.step(model, p, s), params, state)
    before, after = _dtypes(state), _dtypes(out)
    assert before == after, {k: (before[k], after[k]) for k in before if before[k] != after[k]}
    floats = {k for k, v in before.items() if jnp.issubdtype(v, jnp.floating)}
    assert floats and all(before[k] == jnp.float32 for k in floats), \
        {k: before[k] for k in floats if before[k] != jnp.float32}


def test_float32_positions_give_a_float32_jax_run():
    """Simulation.create from make_particles(float32 positions) (no dtype): float32 grains,
    walls, parameters and state; the step and a run keep every leaf's dtype."""
    x, walls, L = _grains_and_walls()
    P = dj.make_particles(x, D / 2, density=2500.0)
    assert P.x.dtype == jnp.float32 and P.mass.dtype == jnp.float32
    P = dataclasses.replace(P, v=jnp.asarray(np.random.default_rng(1).normal(0, 0.05, x.shape),
                                             jnp.float32))
    sim = dj.Simulation.create(P, laws=LAWS, species=SPECIES, walls=walls, wall_params=WALLS,
                               dt=2e-7, skin=0.2e-3, gravity=[0, -9.81, 0], engine="jax")
    assert all(d == jnp.float32 for d in _dtypes(sim.params).values())
    _check_step_keeps_dtypes(sim.model, sim.params, sim.state)
    before = _dtypes(sim.state)
    y0 = float(sim.state.walls.point[int(np.argmin(np.asarray(walls.normal)[:, 1])), 1])
    r = sim.run(40, every=20, fields=("x", "wall_force"), progress=False)
    assert sim.engine_used() == "jax"
    assert _dtypes(sim.state) == before
    assert r["x"].dtype == np.float32 and np.all(np.isfinite(r["x"]))
    # the drivers acted: the lid moved under its force, the side wall at 0.01 m/s
    lid = int(np.argmin(np.asarray(walls.normal)[:, 1]))
    side = int(np.argmax(np.asarray(walls.normal)[:, 0]))
    assert float(sim.state.walls.point[lid, 1]) < y0
    np.testing.assert_allclose(float(sim.state.walls.point[side, 0]), 0.01 * 40 * 2e-7,
                               rtol=1e-3)


def test_init_state_casts_walls_to_the_grains_precision():
    """Functional set-up: float32 grains and parameters with float64 walls (the default under
    x64) give a float32 state and step; float64 parameters are refused by name."""
    x, walls, L = _grains_and_walls()
    P = dj.make_particles(x, D / 2, density=2500.0, dtype=jnp.float32)
    space = dj.free((-D, -D, -D), (L + D, L + 2 * D, L + D))
    model = dj.Model(space, LAWS, n_walls=walls.n, cutoff=1.1 * D + 6e-5, skin=0.2e-3)
    kw = dict(walls=WALLS, dt=2e-7, gravity=[0, -9.81, 0])
    params = dj.make_params(LAWS, 1, walls.n, SPECIES, dtype=jnp.float32, **kw)
    state = dj.init_state(model, params, P, walls)
    _check_step_keeps_dtypes(model, params, state)
    with pytest.raises(ValueError, match=r"params must be in the particles' precision float32"):
        dj.init_state(model, dj.make_params(LAWS, 1, walls.n, SPECIES, **kw), P, walls)


def test_run_refuses_a_mixed_precision_state():
    """sim.params replaced by float64 ones under float32 grains: a clear error at run, not a
    scan-carry TypeError from inside the compiled loop."""
    x, walls, L = _grains_and_walls()
    P = dj.make_particles(x, D / 2, density=2500.0)
    sim = dj.Simulation.create(P, laws=LAWS, species=SPECIES, walls=walls, wall_params=WALLS,
                               dt=2e-7, skin=0.2e-3, engine="jax")
    sim.params = dataclasses.replace(sim.params, dt=jnp.asarray(2e-7, jnp.float64))
    with pytest.raises(ValueError, match=r"params\.dt \(float64\)"):
        sim.run(20, progress=False)
