"""Synthetic recovery (issue 14, item 2): targets produced by the simulator at known μ, p,
K_n on the reduced shear scene (:mod:`calibration.reduced`), a start ±40 % away, a
gradient-based fit (forward-mode Jacobian; Levenberg–Marquardt by default, or Adam / L-BFGS)
and a gradient-free baseline (scipy's Nelder–Mead) on the same simulation budget.

``python -m calibration.recover [--size small] [--method gauss_newton] [--steps 50]
[--out DIR]``; also :func:`recover` (used by notebooks/fit_cohesion.ipynb). Prints and
writes ``recovery.json`` (and the fit's ``history.npz``) in ``out``.

Measured (size small, 40 grains, 1068 steps per run, float64, 2-core CPU under heavy load):
NOT recovered. Levenberg–Marquardt stalled after 11 steps at loss 0.078 (μ +42 %, p −31 %,
K_n +41 %; 50 steps, 102 runs, 967 s); Nelder–Mead on the same 102 runs ended at loss 0.089
(μ +40 %, p −41 %, K_n +44 %, 354 s). The Jacobian there has rank 2 (σ = 11.5, 0.46,
0.0015): −0.56 μ + 0.83 p is not identified, and the loss is rugged at Δu ≈ 0.1 (loss 0.08 →
6 between neighbouring steps): on this reduced scene the shear (0.12 ⟨D⟩) is too short for a
steady state and the derivative of the runs is dominated by their chaos
(:mod:`calibration.chaos`).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

TRUE = dict(mu=0.4, bridge_density=0.6, K_n=1e3)
START = dict(mu=0.4 * 1.4, bridge_density=0.6 * 0.6, K_n=1e3 * 1.4)  # ±40 %
SIGMAS = (300.0, 600.0)


def recover(size="small", method="gauss_newton", steps=50, out=None, baseline=True,
            progress=True, lr=None, true=TRUE, start=START):
    """Run the recovery; returns a dict of the results (see the module docstring)."""
    import jax
    from . import identify, reduced
    from .fit import fit
    from .objective import ShearObjective

    cfg = reduced.config(size)
    tex = reduced.texture(cfg, size, cache_dir=out, progress=progress)
    obj = ShearObjective(cfg, tex, SIGMAS)
    t0 = time.perf_counter()
    e = obj.observe(obj.u_of(true))
    target = np.array([float(e[k]) for k in obj.observables])
    scale = np.abs(target)

    def residuals(u):
        y, J = obj.observables_and_jacobian(u, "fwd")
        return (y - target) / scale, J / scale[:, None], y

    def fun(u):
        return obj.value_and_grad(u, target, mode="fwd")

    hist = os.path.join(out, "history.npz") if out else None
    if out:
        os.makedirs(out, exist_ok=True)
    sims0 = obj.n_simulations
    t1 = time.perf_counter()
    r = fit(fun, np.asarray(obj.u_of(start)), method=method, steps=steps,
            lr=lr or dict(adam=0.05, lbfgs=0.5).get(method, 1.0), history=hist, tol=1e-10,
            names=obj.names, to_theta=obj.space.to_params, residuals=residuals,
            progress=progress, count=lambda: obj.n_simulations)
    wall = time.perf_counter() - t1
    rel = {n: r.theta[n] / true[n] - 1.0 for n in obj.names}
    ok = abs(rel["mu"]) <= 0.05 and abs(rel["bridge_density"]) <= 0.05 and abs(rel["K_n"]) <= 0.1
    rep = identify.identify(obj, r.u)
    res = dict(size=size, steps_per_run=obj.steps, sigmas=list(SIGMAS), true=true, start=start,
               target=dict(zip(obj.observables, target.tolist())), method=method,
               fitted=r.theta, relative_error=rel, success=bool(ok), loss=r.loss,
               optimiser_steps=r.steps, stop=r.reason, wall_s=wall,
               simulations=obj.n_simulations - sims0, setup_s=t1 - t0,
               singular_values=rep.singular_values.tolist(), combinations=rep.V.tolist(),
               identifiability=rep.report(), device=str(jax.devices()[0]))
    if baseline:
        res["baseline"] = nelder_mead(obj, target, scale, start, true,
                                      budget=res["simulations"])
    if out:
        with open(os.path.join(out, "recovery.json"), "w") as f:
            json.dump(res, f, indent=1, default=float)
    return res


def nelder_mead(obj, target, scale, start, true, budget):
    """scipy's Nelder–Mead on the same loss and the same number of simulations (runs)."""
    from scipy.optimize import minimize
    ev = obj.observe
    per = len(obj.sigmas)
    t = time.perf_counter()

    def loss(u):
        e = ev(u)
        y = np.array([float(e[k]) for k in obj.observables])
        return float(np.sum(((y - target) / scale) ** 2))

    m = minimize(loss, np.asarray(obj.u_of(start)), method="Nelder-Mead",
                 options=dict(maxfev=max(1, budget // per), xatol=1e-8, fatol=1e-14))
    th = {n: float(v) for n, v in obj.space.to_params(m.x).items()}
    return dict(method="Nelder-Mead", fitted=th, loss=float(m.fun), evaluations=int(m.nfev),
                simulations=int(m.nfev) * per, wall_s=time.perf_counter() - t,
                relative_error={n: th[n] / true[n] - 1.0 for n in obj.names})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default=os.environ.get("DEM_JAX_NOTEBOOK_SIZE", "small"),
                    choices=("tiny", "small"))
    ap.add_argument("--method", default="gauss_newton", choices=("gauss_newton", "adam", "lbfgs"))
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--out", default="recovery_out")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", not a.float32)
    res = recover(a.size, a.method, a.steps, a.out, baseline=not a.no_baseline)
    print(res["identifiability"])
    print(json.dumps({k: v for k, v in res.items() if k not in ("identifiability", "combinations")},
                     indent=1, default=float))


if __name__ == "__main__":
    main()
