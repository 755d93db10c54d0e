"""Cost and memory of the calibration objective's gradient: forward mode (jax.jacfwd, 3
tangents) against reverse mode (jax.value_and_grad) with and without jax.checkpoint on the
scan blocks, on the same objective (calibration.reduced, size "tiny" by default); and the
bias of the bridge temperature against the discrete bridge choice.

Run once: ``python benchmarks/calibration_gradients.py [tiny|small]`` (float64; CPU by
default). Memory is XLA's compiled temporary allocation (``memory_analysis().temp_size_in_bytes``),
deterministic, rather than a process RSS; times are the best of two calls (compile apart).

Measured once (tiny: 40 grains, 228 steps per run, 2 runs per evaluation, float64, 2-core CPU
shared by 8 sessions, load ≈ 20, so times are inflated and noisy): forward run 0.20 s,
0.8 MiB; jacfwd (3 tangents) 3.6 s (18×), 1.4 MiB, compile 143 s; reverse, checkpointed
blocks 1.2 s (6.2×), 6.1 MiB, compile 501 s; reverse without checkpoint 1.7 s (8.7×),
174 MiB, compile 308 s. Bridge temperature (p = 0.6, 128 eligible pairs, 77 discrete
bridges): Σ weights 76.93 / 76.98 / 76.75 at T = 0.02 / 0.05 / 0.1 (bias −0.09 %, −0.02 %,
−0.33 %), dΣw/dp 127.9 / 129.5 / 125.8 (the count of eligible pairs, 128, expected);
observables at T = 0.05 against the discrete choice: c −6.8 vs 3.7 Pa, tan φ 0.169 vs 0.146,
slope 1.359e7 vs 1.345e7 Pa/m (+1 %).
"""

import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from calibration import reduced  # noqa: E402
from calibration.objective import ShearObjective, bridge_temperature_bias  # noqa: E402


def timed(f, *a):
    t = time.perf_counter()
    out = jax.block_until_ready(f(*a))
    return out, time.perf_counter() - t


def main(size="tiny"):
    cfg = reduced.config(size)
    tex = reduced.packed_texture(cfg)
    rows = {}
    objs = {ck: ShearObjective(cfg, tex, [300.0, 600.0], checkpoint=ck) for ck in (True, False)}
    obj = objs[True]
    u = jnp.asarray(obj.u_of({}))
    ev = jax.jit(obj.vector)
    target = None

    def loss_of(o):
        def f(q, t):
            y = o.vector(q)
            return jnp.sum(((y - t) / t) ** 2)
        return f

    cases = {
        "forward run": (lambda: jax.jit(obj.vector), lambda f: f(u)),  # a fresh compile
        "fwd jacfwd (3 tangents)": (lambda: jax.jit(jax.jacfwd(obj.vector)), lambda f: f(u)),
        "rev grad, checkpointed": (lambda: jax.jit(jax.grad(loss_of(obj))), lambda f: f(u, target)),
        "rev grad, no checkpoint": (lambda: jax.jit(jax.grad(loss_of(objs[False]))),
                                    lambda f: f(u, target)),
    }
    for name, (make, call) in cases.items():
        f = make()
        if target is None:
            y, _ = timed(ev, u)
            target = jnp.asarray(np.asarray(y) * np.array([1.1, 0.9, 1.2]))
        args = (u,) if name in ("forward run", "fwd jacfwd (3 tangents)") else (u, target)
        t0 = time.perf_counter()
        comp = f.lower(*args).compile()
        t_comp = time.perf_counter() - t0
        mem = comp.memory_analysis()
        _, t1 = timed(comp, *args)
        _, t2 = timed(comp, *args)
        rows[name] = dict(compile_s=round(t_comp, 2), run_s=round(min(t1, t2), 3),
                          temp_MiB=round(mem.temp_size_in_bytes / 2 ** 20, 2))
        print(name, rows[name], flush=True)
    base = rows["forward run"]["run_s"]
    for r in rows.values():
        r["x_forward"] = round(r["run_s"] / base, 2)
    st = obj.base
    bias = {str(T): bridge_temperature_bias(obj.model, st, obj.V_total, 0.6, T,
                                            seed=cfg["sample"]["seed"])
            for T in (0.02, 0.05, 0.1)}
    # the observables at T against the discrete model (T -> 0 is not differentiable in p)
    disc = ShearObjective(cfg, tex, [300.0, 600.0], names=("mu", "K_n"), temperature=0.0)
    yd = np.asarray(jax.jit(disc.vector)(jnp.asarray(disc.u_of({}))))
    yT = np.asarray(ev(u))
    out = dict(size=size, steps_per_run=obj.steps, runs_per_eval=len(obj.sigmas),
               n=int(st.particles.n), device=str(jax.devices()[0]), gradients=rows,
               temperature_bias=bias,
               observables_T005=dict(zip(obj.observables, yT.tolist())),
               observables_discrete=dict(zip(obj.observables, yd.tolist())))
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main(*(sys.argv[1:2] or ["tiny"]))
