"""Cost of one 3-parameter forward-mode pass (jax.jacfwd in K_n, μ, K_t: one dual run
carrying 3 tangents) and of one jax.jvp (1 tangent) relative to one forward run, on the
native engine, and the same on the JAX engine (jax.jacfwd of dem_jax.rollout), side by side
in one process.

Scene: a dense jittered lattice of grains in a closed box with a lid driven down
(linear contacts, damping, Coulomb friction; float64), ``steps`` steps. Times are the best
of ``repeat`` rounds (forward, jvp, jacfwd called in turn) after a warm-up (compile
apart); the load average is printed with them
(the machine is shared: compare the ratios, taken in the same run).

Run once: ``python benchmarks/native_jvp.py [n_grains] [steps]`` (default 343 grains,
400 steps).

Measured once (``DEM_JAX_THREADS=1``, 343 grains, 400 steps, float64, 2-core CPU at load
average 9.5, so absolute times are inflated): native forward 30 ms, jvp 168 ms (5.6×),
jacfwd3 197 ms (6.5×); JAX engine forward 173 ms, jvp 450 ms (2.6×), jacfwd3 1.52 s (8.8×).
Native jacfwd3 / JAX jacfwd3 = 1/7.7; native jacfwd3 / JAX forward = 1.14. A first run
(3 calls, not interleaved) gave 15.6× for the native jacfwd3 under the same load: the
spread of this machine.
"""

import dataclasses
import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import dem_jax as dj  # noqa: E402
from dem_jax import integrate as I  # noqa: E402
from dem_jax import native  # noqa: E402

NAMES = ("K_n", "mu", "K_t")


def scene(n, seed=0, d=1e-3):
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x = (g + 0.5) * 1.0 * d + rng.uniform(-0.02, 0.02, (n, 3)) * d
    R = d / 2 * rng.uniform(0.95, 1.05, n)
    P = dj.make_particles(x, R, density=2500.0, dtype=jnp.float64)
    P = dataclasses.replace(P, v=jnp.asarray(rng.normal(0, 0.05, (n, 3))))
    L = side * d
    walls = dj.box_walls((0.0, 0.0, 0.0), (L, L + 0.1 * d, L), open_top=False)
    top = int(np.argmin(np.asarray(walls.normal)[:, 1]))
    walls = dj.drivers.drive(walls, top, y=dj.drivers.velocity(-0.05))
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="coulomb")
    sp = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=0.5)
    return dj.Simulation.create(P, laws=laws, species=sp, walls=walls,
                                wall_params=dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=0.5),
                                dt=2e-7, skin=0.1e-3, engine="native", capacity_multiplier=2.0)


def best(fs, *a, repeat=5):
    """Best time of each function of ``fs`` over ``repeat`` rounds, the functions called in
    turn within a round (a load change hits all of them alike)."""
    for f in fs:
        jax.block_until_ready(f(*a))  # compile + warm
    ts = [[] for _ in fs]
    for _ in range(repeat):
        for f, t_ in zip(fs, ts):
            t = time.perf_counter()
            jax.block_until_ready(f(*a))
            t_.append(time.perf_counter() - t)
    return [min(t_) for t_ in ts]


def main(n=343, steps=400, repeat=5):
    sim = scene(n)
    theta = jnp.asarray([float(sim.params.species[k][0]) for k in NAMES])
    rows = {"n_grains": n, "steps": steps, "threads": os.environ.get("DEM_JAX_THREADS", "auto"),
            "load_before": os.getloadavg()[0]}
    for engine, roll in (("native", native.rollout), ("jax", I.rollout)):
        def f(t, roll=roll):
            sp = dict(sim.params.species)
            for k, name in enumerate(NAMES):
                sp[name] = jnp.broadcast_to(t[k], sp[name].shape)
            p = dataclasses.replace(sim.params, species=sp)
            s, _ = roll(sim.model, p, sim.state, 1, steps, lambda s: s.t)
            return s.particles.v

        e0 = jnp.asarray([1.0, 0.0, 0.0])
        fwd, jvp, jac = best([jax.jit(f), jax.jit(lambda t, f=f: jax.jvp(f, (t,), (e0,))[1]),
                              jax.jit(jax.jacfwd(f))], theta, repeat=repeat)
        rows[engine] = {"forward_s": fwd, "jvp1_s": jvp, "jacfwd3_s": jac,
                        "jvp1_ratio": jvp / fwd, "ratio": jac / fwd}
        print(engine, rows[engine], flush=True)
    rows["native_jacfwd3_vs_jax_forward"] = rows["native"]["jacfwd3_s"] / rows["jax"]["forward_s"]
    rows["jax_jacfwd3_vs_native_jacfwd3"] = rows["jax"]["jacfwd3_s"] / rows["native"]["jacfwd3_s"]
    rows["load_after"] = os.getloadavg()[0]
    print(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main(*map(int, sys.argv[1:3]))
