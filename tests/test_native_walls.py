"""Native engine, walls and drivers: whole runs in a shear-box cell (two 'shear_box' halves,
floor, force-driven lid) agree with the JAX engine, and the dry direct shear scene of the
shipped quick config runs on the native engine with the JAX engine's results.

engine: native against jax (each test runs both on the same scene).
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import native

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")

D = 1e-3  # grain diameter [m]


def shear_cell(engine, dtype=None, n=48, seed=3, laws=None, skin=0.02e-3, v_shear=0.2,
               F_lid=-0.05):
    """``n`` grains (two species, random velocities and spins) on a loose lattice in a
    cylindrical shear box of radius 2.7 mm split at mid-height: a fixed lower half, an upper
    half and a lid driven along X at ``v_shear`` [m/s], the lid pushed down along Y by
    ``F_lid`` [N] (force driver, default mass), a fixed floor; a small skin so that the list
    is rebuilt during a run."""
    rng = np.random.default_rng(seed)
    side = 4
    g = np.stack(np.meshgrid(np.arange(side), np.arange(3), np.arange(side), indexing="ij"),
                 -1).reshape(-1, 3)[:n]
    c = 0.5 * (side - 1) * 1.05 * D
    x = g * 1.05 * D + np.array([-c, 0.48 * D, -c]) + rng.uniform(-0.02, 0.02, (n, 3)) * D
    R = D / 2 * rng.uniform(0.9, 1.05, n)
    P = dj.make_particles(x, R, density=2500.0, species=np.arange(n) % 2, dtype=dtype)
    P = dataclasses.replace(P, v=jnp.asarray(rng.normal(0, 0.1, (n, 3)), P.x.dtype),
                            w=jnp.asarray(rng.normal(0, 50.0, (n, 3)), P.x.dtype))
    top = float(np.max(x[:, 1] + R)) - 0.01 * D
    y_s = 0.5 * top
    walls = (dj.shear_box_half((0.0, y_s, 0.0), 2.7e-3, up=False)
             + dj.shear_box_half((0.0, y_s, 0.0), 2.7e-3, up=True)
             + dj.plane_walls([[0.0, 0.0, 0.0], [0.0, top, 0.0]], [[0, 1, 0], [0, -1, 0]]))
    for k in range(4):
        walls = dj.drivers.drive(walls, k, x=dj.drivers.velocity(v_shear) if k in (1, 3)
                                 else "fixed", y="fixed", z="fixed")
    walls = dj.drivers.drive(walls, 3, y=dj.drivers.force(F_lid))
    laws = laws or dj.InteractionModel("linear", dj.Damping(), tangential="coulomb")
    coulomb = laws.tangential == "coulomb"
    sp = dict(K_n=[1e4, 2e4], alpha_n=0.2, mu=[0.5, 0.3], K_t=[0.5, 0.3] if coulomb else [3e3, 5e3])
    wp = dict(K_n=1.5e4, alpha_n=0.3, mu=0.2, K_t=0.4 if coulomb else 3e3)
    return dj.Simulation.create(P, laws=laws, species=sp, walls=walls, wall_params=wp,
                                dt=2e-7, skin=skin, engine=engine)


def _close(name, a, b, tol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    err, scale = np.max(np.abs(a - b)), np.max(np.abs(b))
    assert err <= tol * scale or err == 0.0, f"{name}: max |native - jax| = {err:.3g}, " \
                                             f"scale {scale:.3g}, tol {tol}"


def compare(nat, ref, tol):
    """Every grain and wall field of two Simulations at tol x each field's scale."""
    for f in ("x", "v", "w", "a"):
        _close(f, getattr(nat.state.particles, f), getattr(ref.state.particles, f), tol)
    for f in ("point", "velocity", "accel"):
        _close(f"walls.{f}", getattr(nat.state.walls, f), getattr(ref.state.walls, f), tol)
    for f in ("wall_force", "wall_torque"):
        _close(f, getattr(nat.state, f), getattr(ref.state, f), tol)
    for f in ("step", "since_rebuild", "n_rebuilds", "bad_step"):
        assert int(getattr(nat.state, f)) == int(getattr(ref.state, f)), f


@pytest.fixture(scope="module")
def runs_f64():
    """The shear cell, 900 steps in three chunks on each engine (float64)."""
    a, b = shear_cell("jax"), shear_cell("native")
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    y0 = float(a.state.walls.point[3, 1])
    out = []
    for _ in range(3):
        a.run(300, every=300, progress=False)
        b.run(300, every=300, progress=False)
        out.append((float(b.state.walls.point[3, 1]), int(b.state.n_rebuilds),
                    np.linalg.norm(np.asarray(b.state.wall_force), axis=1)))
    return a, b, y0, out


@pytest.mark.slow  # (test_contract's test_run_walls_native_vs_jax runs this scene, fast tier)
def test_shear_cell_run_native_vs_jax_1e9(runs_f64):
    """engine: native against jax, float64, 900 steps with list rebuilds, the force-driven
    lid moving, the sheared half carrying grains: every field within 1e-9 of its scale."""
    a, b, y0, out = runs_f64
    compare(b, a, 1e-9)
    assert int(b.state.n_rebuilds) >= 2
    assert [r for _, r, _ in out] == sorted({r for _, r, _ in out})  # rebuilt in every chunk
    assert len({y0} | {y for y, _, _ in out}) == 4  # the force-driven lid moves
    # the grains load both halves, the floor and the lid (at the end of some chunk)
    assert np.all(np.max([f for _, _, f in out], axis=0) > 0)


# --- the dry direct shear scene of the shipped quick config --------------------------------


def lattice_texture(cfg, seed=0):
    """A loose texture for :func:`dem_jax.scenes.direct_shear.build` (in place of the
    prepared one, minutes to make): ``sample.n`` grains of the table 3.3 diameters (by
    number) on a square lattice of pitch 1.03 x the largest diameter in the cell, the lid
    just above the top layer."""
    from dem_jax.prepare.sizes import TABLE_3_3
    n, Rc = cfg["sample"]["n"], 0.5 * cfg["cell"]["diameter"]
    rng = np.random.default_rng(seed)
    d = rng.choice(TABLE_3_3.diameters, size=n, p=TABLE_3_3.fractions)
    h = 1.03 * max(TABLE_3_3.diameters)
    u = np.arange(-Rc, Rc + h, h)
    xz = np.array([(a, b) for a in u for b in u if np.hypot(a, b) < Rc - 0.55 * h])
    layers = int(np.ceil(n / len(xz)))
    pts = np.array([(a, 0.5 * h + k * h, b) for k in range(layers) for a, b in xz])[:n]
    pts = pts + rng.uniform(-0.01, 0.01, pts.shape) * h
    return dict(x=pts, R=0.5 * d, floor=0.0, lid=float(np.max(pts[:, 1])) + 0.5 * h, radius=Rc)


@pytest.fixture(scope="module")
def dry_shear():
    """The dry run (w = 0) of low_stress_shear_quick.toml built on each engine, the driven
    half and lid moving; 2 x 150 steps at the file's former time step (5 % of the critical
    step, K_t = 1 N·s/m: 300 steps bring the grains onto the lid; at the file's 1e-6 s they
    do not reach it)."""
    from dem_jax import config
    from dem_jax.scenes import direct_shear as ds
    cfg = config.load("low_stress_shear_quick.toml", ["contact.dt=0.0", "contact.K_t=1.0"])
    (_, cfg), = [r for r in config.runs(cfg) if r[1]["liquid"]["w"] == 0.0]
    tex = lattice_texture(cfg)
    sims = {}
    for engine in ("jax", "native"):
        c = dict(cfg, output=dict(cfg["output"], engine=engine))
        sim, info = ds.build(c, tex)
        sims[engine] = sim
    return sims, info


def test_dry_direct_shear_is_native(dry_shear):
    """engine: native; the dry direct shear scene needs nothing of the JAX engine."""
    sims, _ = dry_shear
    sim = sims["native"]
    assert native.unsupported(sim.model, sim.state) is None
    assert sim.engine_used() == "native" and sims["jax"].engine_used() == "jax"
    assert set(sim.state.walls.kinds) == {"shear_box", "plane"}
    assert "force" in sim.state.walls.drivers[3]
    # what stays on the JAX engine is still named: a wall kind without a kernel code
    seg = dataclasses.replace(sim.state, walls=dj.walls.segments([[0.0, 0.0]], [[1e-3, 0.0]]))
    assert "wall kinds ['segment']" in native.unsupported(sim.model, seg)


@pytest.mark.slow
def test_dry_direct_shear_native_vs_jax(dry_shear):
    """engine: native against jax, the dry direct shear scene (quick config, lattice
    texture), 300 steps of the grains falling onto the floor under the loaded lid while the
    upper half and the lid move along X: every field within 1e-9 of its scale (float64)."""
    sims, info = dry_shear
    a, b = sims["jax"], sims["native"]
    for _ in range(2):
        a.run(150, every=150, progress=False)
        b.run(150, every=150, progress=False)
        compare(b, a, 1e-9)
    W = np.asarray(b.state.walls.point)
    assert W[info["upper"], 0] > 0 and W[info["lower"], 0] == 0
    assert np.any(np.asarray(b.state.wall_force)[info["lid"]] != 0)
