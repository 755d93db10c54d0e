"""Cost of one 3-parameter forward-mode pass (jax.jacfwd in K_n, μ, K_t: one dual run
carrying 3 tangents) and of one jax.jvp (1 tangent) relative to one forward run, on the
native engine, and the same on the JAX engine (jax.jacfwd of dem_jax.rollout), side by side
in one process.

Scene: a dense jittered lattice of grains in a closed box with a lid driven down
(linear contacts, damping, Coulomb friction; float64), ``steps`` steps; ``--wet``: the
capillary box (spring-slider friction, Soulié bridges of volume V_b forming and acting:
501 bridges at the end of the default run; jacfwd in K_n, μ, γ). Times are the best of
``repeat`` rounds (forward, jvp, jacfwd called in turn) after a warm-up (compile apart),
wall clock and the process's CPU time; the load average is printed with them (the machine
is shared: compare the ratios, taken in the same run; under load the CPU-time ratios are
the steadier ones). ``--base LIB``: a second forward-mode library (e.g. built by hand from
an earlier engine.cc, see ``dem_jax.native``), timed in the same rounds ("native_base"), and
the largest difference of its tangents from the current ones.

Run once: ``python benchmarks/native_jvp.py [n_grains] [steps] [--wet] [--base LIB]
[--native-only]`` (default 343 grains, 400 steps).

Measured (``DEM_JAX_THREADS=1``, 343 grains, 400 steps, float64, 2-core AVX2 CPU at load
average 8.9-9.3, ratios to the native forward run of the same run, CPU time (wall)):

* dry box: native forward 15.4 ms (25.8 ms); jacfwd3 3.17x (3.46x), jvp1 2.82x (2.73x);
  the dual kernel before the vector tangent lanes (``--base``, the same rounds): jacfwd3
  5.67x (6.41x), jvp1 2.75x (3.32x); tangents equal to 1.2e-15. JAX engine: forward
  272 ms, jacfwd3 5.62x, jvp1 2.54x; its jacfwd3 is 33x the native one, and the native
  jacfwd3 costs 0.16 JAX forward runs.
* wet box (``--wet --native-only``): native forward 20.8 ms (36.9 ms); jacfwd3 2.84x
  (3.17x), jvp1 2.28x (2.43x); before: jacfwd3 4.18x (4.45x), jvp1 2.35x (2.36x).

Earlier (the scalar dual kernel, load 9.5, wall clock): jacfwd3 6.5x, jvp1 5.6x.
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
NAMES_WET = ("K_n", "mu", "gamma")


def scene(n, seed=0, d=1e-3, wet=False):
    """n grains on a jittered lattice in a closed box, the lid driven down at 5 cm/s.
    wet: Soulié capillary bridges of volume V_b and spring-slider friction (the jittered
    lattice at 1.02 d: the bridges form and break during the run)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    a = 1.02 if wet else 1.0
    x = (g + 0.5) * a * d + rng.uniform(-0.02, 0.02, (n, 3)) * d
    R = d / 2 * rng.uniform(0.95, 1.05, n)
    P = dj.make_particles(x, R, density=2500.0, dtype=jnp.float64)
    P = dataclasses.replace(P, v=jnp.asarray(rng.normal(0, 0.05, (n, 3))))
    L = side * a * d
    walls = dj.box_walls((0.0, 0.0, 0.0), (L, L + 0.1 * d, L), open_top=False)
    top = int(np.argmin(np.asarray(walls.normal)[:, 1]))
    walls = dj.drivers.drive(walls, top, y=dj.drivers.velocity(-0.05))
    if wet:
        laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider",
                                   cohesion="capillary")
        sp = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=3e3, theta=0.3, gamma=0.072,
                  D_form=1e-5, V_b=2e-12)
        wp = dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=3e3)
    else:
        laws = dj.InteractionModel("linear", dj.Damping(), tangential="coulomb")
        sp = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=0.5)
        wp = dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=0.5)
    return dj.Simulation.create(P, laws=laws, species=sp, walls=walls, wall_params=wp,
                                dt=2e-7, skin=0.1e-3, engine="native", capacity_multiplier=2.0)


def best(fs, *a, repeat=5):
    """Best time of each function of ``fs`` over ``repeat`` rounds, the functions called in
    turn within a round (a load change hits all of them alike): [(wall s, CPU s)], the CPU
    time of this process (the kernel runs on one thread: on a shared machine the CPU time
    counts none of the time the process waits for a core)."""
    for f in fs:
        jax.block_until_ready(f(*a))  # compile + warm
    ts = [[] for _ in fs]
    for _ in range(repeat):
        for f, t_ in zip(fs, ts):
            t, c = time.perf_counter(), time.process_time()
            jax.block_until_ready(f(*a))
            t_.append((time.perf_counter() - t, time.process_time() - c))
    return [(min(w for w, _ in t_), min(c for _, c in t_)) for t_ in ts]


def register_base(path):
    """Load a second forward-mode library ``path`` (e.g. one built from an earlier
    engine.cc) under its own FFI target: the "before" of a side-by-side run."""
    import ctypes
    lib = ctypes.cdll.LoadLibrary(path)
    native.check_interface(lib)
    target = native._TARGET_JVP + "_base"
    jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(lib.DemJaxNativeStepsJvp),
                                platform="cpu")
    return target


def compiled(f, theta, target=None):
    """jax.jit(f) compiled for ``theta``; target: trace the forward-mode calls against that
    FFI target instead of the default one (the "before" library of register_base)."""
    native.load_jvp()
    saved = native._TARGET_JVP
    native._TARGET_JVP = target or saved
    native._dual.cache_clear()  # (its custom_vmap keeps the jaxpr it traced: retrace)
    try:  # (a new function: jax.jit's trace cache is keyed on the function itself)
        return jax.jit(lambda t: f(t)).lower(theta).compile()
    finally:
        native._TARGET_JVP = saved
        native._dual.cache_clear()


def main(n=343, steps=400, repeat=5, wet=False, base=None, engines=("native", "jax")):
    """wet: the capillary box instead of the dry one (jacfwd in K_n, μ, γ); base: the path
    of a "before" forward-mode library, timed in the same rounds (``native_base`` rows)."""
    sim = scene(n, wet=wet)
    names = NAMES_WET if wet else NAMES
    theta = jnp.asarray([float(sim.params.species[k][0]) for k in names])
    rows = {"n_grains": n, "steps": steps, "scene": "wet" if wet else "dry",
            "threads": os.environ.get("DEM_JAX_THREADS", "auto"),
            "load_before": os.getloadavg()[0]}
    e0 = jnp.asarray([1.0, 0.0, 0.0])
    base_t = register_base(base) if base else None
    for engine in engines:
        roll = I.rollout if engine == "jax" else native.rollout

        def f(t, roll=roll):
            sp = dict(sim.params.species)
            for k, name in enumerate(names):
                sp[name] = jnp.broadcast_to(t[k], sp[name].shape)
            p = dataclasses.replace(sim.params, species=sp)
            s, _ = roll(sim.model, p, sim.state, 1, steps, lambda s: s.t)
            return s.particles.v

        jvp = lambda t, f=f: jax.jvp(f, (t,), (e0,))[1]
        fs = [compiled(f, theta), compiled(jvp, theta), compiled(jax.jacfwd(f), theta)]
        if engine == "native" and base_t:  # the "before" library, in the same rounds
            fs += [compiled(jvp, theta, base_t), compiled(jax.jacfwd(f), theta, base_t)]
            d = [np.max(np.abs(np.asarray(a(theta)) - np.asarray(b(theta))))
                 / np.max(np.abs(np.asarray(b(theta)))) for a, b in ((fs[1], fs[3]),
                                                                      (fs[2], fs[4]))]
            rows["native_vs_base_max_rel_diff"] = {"jvp1": float(d[0]), "jacfwd3": float(d[1])}
        ts = best(fs, theta, repeat=repeat)
        (fwd, cf), (jv, cv), (jac, cj) = ts[:3]
        rows[engine] = {"forward_s": fwd, "jvp1_s": jv, "jacfwd3_s": jac,
                        "jvp1_ratio": jv / fwd, "ratio": jac / fwd,
                        "cpu": {"forward_s": cf, "jvp1_s": cv, "jacfwd3_s": cj,
                                "jvp1_ratio": cv / cf, "ratio": cj / cf}}
        if len(ts) > 3:
            (bv, cbv), (bj, cbj) = ts[3:]
            rows["native_base"] = {"jvp1_s": bv, "jacfwd3_s": bj,
                                   "jvp1_ratio": bv / fwd, "ratio": bj / fwd,
                                   "cpu": {"jvp1_s": cbv, "jacfwd3_s": cbj,
                                           "jvp1_ratio": cbv / cf, "ratio": cbj / cf}}
            print("native_base", rows["native_base"], flush=True)
        print(engine, rows[engine], flush=True)
    if "native" in rows and "jax" in rows:
        rows["native_jacfwd3_vs_jax_forward"] = (rows["native"]["jacfwd3_s"]
                                                 / rows["jax"]["forward_s"])
        rows["jax_jacfwd3_vs_native_jacfwd3"] = (rows["jax"]["jacfwd3_s"]
                                                 / rows["native"]["jacfwd3_s"])
    rows["load_after"] = os.getloadavg()[0]
    print(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("n_grains", nargs="?", type=int, default=343)
    ap.add_argument("steps", nargs="?", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--wet", action="store_true", help="the capillary box (K_n, mu, gamma)")
    ap.add_argument("--base", help="a 'before' forward-mode library (.so), timed alongside")
    ap.add_argument("--native-only", action="store_true", help="skip the JAX engine")
    a = ap.parse_args()
    main(a.n_grains, a.steps, a.repeat, a.wet, a.base,
         ("native",) if a.native_only else ("native", "jax"))
