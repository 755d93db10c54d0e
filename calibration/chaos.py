"""How chaotic is the gradient of the steady shear stress? (issue 14, the chaos item.)

One forward-mode pass (``jax.jacfwd`` of the whole τ(frame) series of every run) gives
∂τ_f/∂u_k for every frame f; a window mean τ̄(f0, f1) = mean τ_f over [f0, f1) is linear in
the series, so the gradient of τ̄ for every averaging window and horizon comes from that one
pass. Runs differ by their bridge-selection seed (same texture, vmapped): the spread of
∂τ̄/∂u over seeds is the gradient's variance. Beside it, the secant
(τ̄(u + Δ) − τ̄(u − Δ)) / 2Δ at a finite Δ (default 0.05 in u, i.e. 5 % in K_n), averaged
over the same seeds: the slope of the seed-averaged loss landscape that descent actually
follows. The remedy measured: averaging over seeds (and over the window) — the relative
spread of the seed-mean gradient falls as 1/√seeds where the per-seed gradients are
independent; where the tangent has grown exponentially (long horizon), the per-seed
derivative is dominated by the Lyapunov growth and the mean is not the secant.

``python -m calibration.chaos [--size small] [--seeds 4] [--distance 0.3]``.

:func:`tangents` (``python -m calibration.chaos --tangents [--kt 0.1]``): the size of the
forward-mode tangents ∂y_lid/∂u and ∂T/∂u of one dry run (σ = 600 Pa) of the recovery scene
(:mod:`calibration.recover`, native engine) block by block through the rest and the shear, at
a given K_t [N·s/m] — the regularized Coulomb stick branch F_t = −K_t v_t is explicit in v
and its tangent dynamics diverge before the primal does.
Measured (``--tangents --size recovery_200_long --n 120 --diameter 0.01``: 120 grains, 10 mm
cell, relaxed texture, 444 rest steps then 0.3 ⟨D⟩ of shear, blocks of 4 steps,
|∂y_lid/∂log K_n| [m]): K_t = 0.1: 5.5e-6 at block 60, 2.8e-4 at the end of
the rest (block 110), 7e-2 at block 400 — for a compression of 4 µm, i.e. exponential growth
×100 within the rest; K_t = 0.03: 6.4e-6, 7.2e-6, 1.9e-5 at the same blocks (bounded, the size
of the observable), and |∂T/∂u| ≤ 3e-2 N over the whole shear (T ≈ 1e-2 N).

Measured (size tiny, shear 0.2 ⟨D⟩ = 964 steps per run, 10 frames, 4 bridge seeds, σ = 300 Pa,
∂τ̄/∂log K_n [Pa]): the largest tangent grows from 58 (frame 1) to 8.1e3 (frame 10); over the
first 2–5 frames the seed-mean gradient (−29 ± 37, −8 ± 39) agrees with the secant (−18 ± 26,
+2 ± 19) within the spread; over all 10 frames the gradient (+120 ± 180, window 5–10:
+248 ± 358) has the opposite sign of the secant (−78 ± 94, −158 ± 190). The per-seed spread
exceeds the mean in every window: short windows restarted from the steady state and many
vmapped seeds are needed (not done here).
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def study(size="small", seeds=4, distance=None, param="K_n", delta=0.05, sigma=300.0):
    import jax
    import jax.numpy as jnp
    from . import reduced
    from .objective import ShearObjective

    cfg = reduced.config(size)
    if distance is not None:
        cfg["shear"]["distance"] = float(distance)
        cfg["shear"]["frames"] = max(4, int(round(distance / 0.02)))
    tex = reduced.packed_texture(cfg)
    # two σ are needed by the objective's Mohr–Coulomb fit; the study uses the first
    obj = ShearObjective(cfg, tex, [sigma, 2 * sigma], seeds=tuple(range(seeds)))
    u = jnp.asarray(obj.u_of({}))
    k = obj.names.index(param)
    P = obj.pre_frames

    def series(q):
        return obj.evaluate(q)["tau"][::2, P:]  # (seeds, frames) at sigma

    tau, dtau = jax.jit(lambda q: jax.jvp(series, (q,), (jnp.eye(len(u))[k],)))(u)
    e = jnp.eye(len(u))[k] * delta
    f = jax.jit(series)
    sec = (np.asarray(f(u + e)) - np.asarray(f(u - e))) / (2 * delta)
    tau, dtau = np.asarray(tau), np.asarray(dtau)
    F = tau.shape[1]
    rows = []
    for h in sorted({max(2, F // 4), max(2, F // 2), F}):
        for w0 in sorted({0, h // 2}):
            g = dtau[:, w0:h].mean(axis=1)          # per seed
            s = sec[:, w0:h].mean(axis=1)
            rows.append(dict(horizon_frames=h, window_from=w0, tau_mean=float(tau[:, w0:h].mean()),
                             grad_per_seed=g.tolist(), grad_mean=float(g.mean()),
                             grad_std=float(g.std(ddof=1)) if len(g) > 1 else 0.0,
                             secant_mean=float(s.mean()),
                             secant_std=float(s.std(ddof=1)) if len(s) > 1 else 0.0))
    growth = np.abs(dtau).max(axis=0)
    return dict(size=size, param=param, seeds=seeds, frames=F, steps_per_run=obj.steps,
                delta_u=delta, tangent_max_per_frame=growth.tolist(), windows=rows)


def tangents(size="recovery", kt=0.03, sigma_index=1, blocks=(10, 30, 60, 110, 200, 300, 400),
             n=None, diameter=None):
    """{parameter: {"lid": |∂y_lid/∂u| [m], "T": |∂T/∂u| [N]} at the given blocks} for the
    dry run at ``sigmas[sigma_index]`` of the recovery objective at ``size`` with
    contact.K_t = kt [N·s/m] (see the module docstring); n, diameter [m]: overrides of the
    grain count and the cell."""
    import jax
    import jax.numpy as jnp
    from . import recover, reduced
    from .objective import ShearObjective

    cfg = reduced.config(size)
    cfg["contact"]["K_t"] = float(kt)
    if n is not None:
        cfg["sample"]["n"] = int(n)
    if diameter is not None:
        cfg["cell"]["diameter"] = float(diameter)
    su = recover.SETUPS[size]
    tex = reduced.relaxed_texture(cfg, sigma=recover.SIGMAS[0], duration=su["relax"])
    obj = ShearObjective(cfg, tex, recover.SIGMAS, engine="native", seeds=su["seeds"],
                         observables=("compression",), pre_frames=4, pre_every=4)
    u0 = jnp.asarray(obj.u_of({}))
    run = len(obj.seeds) * len(obj.sigmas) + int(sigma_index)  # a dry run

    def series(u):
        th = obj.theta(u)
        params = obj._params(th)
        obs, _ = jax.vmap(lambda s: obj._run_one(params, s))(obj._initial(th, params))
        return obs["y"][run], obs["T"][run]

    n = len(obj._held)
    b = [k for k in blocks if k < n]
    out = dict(K_t=float(kt), blocks=b, rest_blocks=int(obj._n_settle_blocks))
    for k, name in enumerate(obj.names):
        _, (dy, dT) = jax.jit(lambda q: jax.jvp(series, (q,), (jnp.eye(len(u0))[k],)))(u0)
        out[name] = dict(lid=np.abs(np.asarray(dy)[b]).tolist(),
                         T=np.abs(np.asarray(dT)[b]).tolist())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description="gradient of the steady τ vs window and horizon")
    ap.add_argument("--size", default="small",
                    choices=("tiny", "small", "recovery", "recovery_200", "recovery_200_long"))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--distance", type=float, default=None, help="shear distance [⟨D⟩]")
    ap.add_argument("--param", default="K_n", choices=("mu", "bridge_density", "K_n"))
    ap.add_argument("--tangents", action="store_true",
                    help="tangent growth of the recovery scene at --kt (size recovery*)")
    ap.add_argument("--kt", type=float, default=0.03, help="contact.K_t [N.s/m] (--tangents)")
    ap.add_argument("--n", type=int, default=None, help="grains (--tangents)")
    ap.add_argument("--diameter", type=float, default=None, help="cell diameter [m] (--tangents)")
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    if a.tangents:
        size = a.size if a.size.startswith("recovery") else "recovery"
        print(json.dumps(tangents(size, a.kt, n=a.n, diameter=a.diameter), indent=1))
        return
    print(json.dumps(study(a.size, a.seeds, a.distance, a.param), indent=1))


if __name__ == "__main__":
    main()
