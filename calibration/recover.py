"""Synthetic recovery (issue 14, item 2): targets produced by the simulator at known μ = 0.4,
p = 0.6, K_n = 1000 N/m on a reduced shear scene (:mod:`calibration.reduced`), a start ±40 %
away, a gradient-based fit (forward-mode Jacobian; Levenberg–Marquardt by default, or Adam /
L-BFGS) and a gradient-free baseline (scipy's Nelder–Mead) on the same number of simulations.

``python -m calibration.recover [--size recovery] [--method gauss_newton] [--steps 50]
[--start 1.4,0.6,1.4] [--sigmas 300,600] [--observables ...] [--no-staged] [--out DIR]
[--baseline nm|cma] [--budget N|Fx] [--simplex STEP] [--average frames|blocks]
[--seeds 0,1,...]``;
also :func:`recover`. Prints and writes ``recovery.json`` (and the fit's ``history.npz``) in
``out``. ``--corners``: from all 8 corners of the ±40 % box (:func:`corners`, one objective,
one compilation), prints the table (:func:`table`) and writes ``out/corners.json``.
The gradient-free baseline (:func:`gradient_free`): Nelder–Mead (scipy; ``--simplex``: its
initial step in u instead of scipy's 5 % simplex) or CMA-ES (:func:`cma_es`), on the same
loss, within ``--budget`` simulations (default: as many as the fit used); the result
reports after how many simulations its best point first held the tolerances (measured at
5× and 20× the LM's simulations: README, *Calibration*).

The scene (size ``recovery``, the default): 60 grains of diameters 1.08–1.2 mm relaxed under
the lid in an 8 mm cell (:func:`calibration.reduced.relaxed_texture`), 1 ms of rest under σ
then 0.06 ⟨D⟩ of shear at 5 cm/s (544 steps per run), on the native engine (forward mode,
float64) at σ = 300 and 600 Pa, wet (w = 1 %, bridge seed 0) and dry
(:class:`calibration.objective.ShearObjective` with ``dry=True``): 4 runs per evaluation.
Observables (:data:`OBSERVABLES`): the mean dry steady stress ``tau_dry`` = ⟨τ_ss,dry(σ_k)⟩
(μ), the capillary shear excess ⟨τ_wet − τ_dry⟩ (p and μ), the dry lid compression under σ
(K_n) and the capillary settlement ``pull`` (wet minus dry compression: p, K_n). Common
random numbers: one texture and fixed bridge seeds for every evaluation, so the loss is a
deterministic function of θ and is zero at the truth.

Levenberg–Marquardt (:func:`calibration.fit.fit`, stop at loss ≤ 1e-12), *staged* by default:
first (μ, K_n) to the dry observables (``tau_dry``, ``compression``: no p in them) with p held
at its start, to a loss ≤ 1e-8, then all three to all four; both stages count in the 50-step
budget, the simulations and the wall time.

Measured (2-core machine shared with other jobs, load 6–8, 1 thread, ``--corners``): all 8
corners within 5/5/10 % from step 10–13, stopped at loss ≤ 1e-12 after 14–17 steps (errors
≤ 2e-4 %), 60–72 simulations, 6–13 s each (48 s for the first, with the Jacobian's
compilation; 184 s for the whole command, 90 s CPU); Nelder–Mead on the same simulations
stays 36–43 % off in μ and p from every corner (it moves K_n only). Unstaged
(``--no-staged``): 8/8 in 10–14 steps, 44–60 simulations; 10 random starts inside the box:
10/10 in 6–10 steps. At 4 normal stresses (``--sigmas 300,400,500,600``, 8 runs per
evaluation) staged 8/8 in 13–17 steps (112–144 simulations); unstaged 6/8.

Why (the diagnosis; loss scans along μ at the true p, K_n): the former μ observable, the dry
Mohr–Coulomb slope tan φ_dry of the two σ, is not monotone in μ — each τ_ss,dry(σ_k) grows
with μ, but the intercept c_dry takes up the rise (1.8 → 33 Pa over μ = 0.2–1.2) and tan φ_dry
rises to μ ≈ 0.48, falls by 5 % to 0.62 and stays flat. With it LM ended in two corners in
true minima of the rugged loss: from (+40, −40, −40) % at μ +47 %, p +2.8 % (loss 0.0019: a
jump of τ_ss,dry at 300 Pa near μ = 0.58 with tan φ_dry flat beyond; the loss rises to 0.007
at μ = 0.56 on the same line), from (+40, +40, −40) % at μ +122 %, p +6 % (loss 0.0012, the
plateau); 6/8 corners (the (−40, −40, −40) % corner, which ended at μ −23 % with an earlier
build, was recovered in 17 steps on this one: outcome on the edge of such minima depends on
round-off). The mean dry τ is monotone over μ = 0.2–1.2 (−10 % … +17 %) and the loss along μ
with it has its one minimum at the truth. Staging guards against jumps of the wet runs: at
4 σ, unstaged, two corners ended at μ −36 / −40 %, p −9 / −8 % (loss 0.005) where the wet
τ_ss at 400 Pa jumps by −42 Pa (−19 %) at μ ≈ 0.255, a spurious minimum of ``excess``; the
dry-only first stage brings μ to the truth before the wet rows enter. Not the cause: the LM
damping (the minima are minima of the primal loss) or the softplus scale of μ
(dμ/du = 1 − e^−μ = 0.21–0.43 over the box). Staging alone does not suffice: with tan φ_dry
it recovered 5/8 — from the three μ +40 % corners its first stage lands on other roots of
tan φ_dry(μ) = target, μ = 0.505 (dry loss 8e-10) and 0.554 (stalled at 4e-7).

At the truth the scaled Jacobian's singular vectors are nearly the parameters themselves:
K_n (σ = 3.32), p (0.63), μ (0.19); condition 17 (22 with tan φ_dry: μ 0.15).

What did not work (measured, same machine; earlier runs, with tan φ_dry as the μ observable and
unstaged):

* without ``pull`` (tan φ_dry, excess, compression, wet c and tan φ): recovered from
  +40/−40/+40 (15 steps, 64 runs) but not from −40/+40/−40 (LM stalls at μ −21 %, p +45 %,
  K_n −0.5 %, loss 0.010): at p ≈ 0.87 the shear observables no longer depend on p
  (∂excess/∂u_p = −0.03 against 0.45 at p = 0.6: the water volume is fixed, more bridges share
  it). Adding ``pull`` but keeping c and tan φ: one start recovered (μ −3.4 %), the other
  stalled at μ +7.5 %, p −6.5 % (the wet c, a two-point intercept, is the noisiest row).
* 200 grains, 12 mm (sizes ``recovery_200`` / ``recovery_200_long``, seeds 0 and 1, 6 runs per
  evaluation, the observables without ``pull``): not recovered from +40/−40/+40. Over
  0.3 ⟨D⟩ (1960 steps) LM stalls from step 11 at μ +15 %, p −30 %, K_n +7 % (loss 0.030,
  306 runs, 777 s; Nelder–Mead on 306 runs +40 %, −42 %, −0.9 %, loss 0.0082): the shear rows
  of the Jacobian are 20–35 (relative) where the secants are ≈ 0.5, the tangents have grown
  again. Over 0.1 ⟨D⟩ the tangents stay bounded but LM stalls at μ +10 %, p −53 %, K_n −2 %
  (loss 0.13 after 24 steps): the pre-peak dry τ hardly depends on μ
  (∂ ln tan φ_dry/∂u_μ = −0.14), the excess and c move along μ − p.

K_n is identified in every case (the lid compression: its Jacobian equals its secants to
1 %, independent of p and within 2 % of μ).

Why K_t = 0.03 N·s/m (not the 0.1 of the gradient tests): the regularized Coulomb law's stick
branch F_t = −K_t v_t is explicit in v; counting the grains' rotation (1/m + R²/I = 3.5/m per
grain) and several contacts per grain, K_t dt / m is close to its stability limit at 0.1, and
the tangents of a run grow although the primal stays bounded (the "chaos" of the earlier
40-grain fit). Measured by :func:`calibration.chaos.tangents` (120 grains, 10 mm cell,
444 rest steps then 0.3 ⟨D⟩): |∂y_lid/∂log K_n| grows ×50 within the rest at K_t = 0.1
(5.5e-6 → 2.8e-4 m for a 4 µm compression) and stays 6e-6–2e-5 m at 0.03.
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
OBSERVABLES = ("tau_dry", "excess", "compression", "pull")
#: per size: bridge seeds of the wet runs, relaxation time of the texture [s]
SETUPS = {"recovery": dict(seeds=(0,), relax=0.1),
          "recovery_200": dict(seeds=(0, 1), relax=0.4),
          "recovery_200_long": dict(seeds=(0, 1), relax=0.4)}


def objective(size="recovery", cache_dir=None, observables=OBSERVABLES, sigmas=SIGMAS,
              average="frames", seeds=None):
    """The ShearObjective of the recovery at ``size`` (native engine, dry + wet runs at the
    normal stresses ``sigmas`` [Pa]; the texture is relaxed at the first); average: how τ_ss
    averages the steady window (:class:`calibration.objective.ShearObjective`); seeds: the
    wet runs' bridge seeds (None: the size's)."""
    from . import reduced
    from .objective import ShearObjective
    if size not in SETUPS:
        raise ValueError(f"size must be one of {sorted(SETUPS)}, got {size!r}")
    su = SETUPS[size]
    cfg = reduced.config(size)
    tex = reduced.relaxed_texture(cfg, sigma=sigmas[0], duration=su["relax"],
                                  cache_dir=cache_dir)
    return ShearObjective(cfg, tex, sigmas, engine="native", observables=observables,
                          seeds=su["seeds"] if seeds is None else tuple(seeds), pre_frames=4,
                          pre_every=4, average=average)


#: the observables of the dry runs alone (no bridge density in them): the first stage of a
#: ``staged`` recovery fits (μ, K_n) to these
DRY_ONLY = ("tau_dry", "tan_phi_dry", "c_dry", "compression")


def recover(size="recovery", method="gauss_newton", steps=50, out=None, baseline=True,
            progress=True, lr=None, true=TRUE, start=START, obj=None, sigmas=SIGMAS,
            staged=True, stage_tol=1e-8, budget=None, simplex=None):
    """Run the recovery; returns a dict of the results (see the module docstring).

    baseline: False, True or ``"nm"`` (Nelder–Mead), ``"cma"`` (CMA-ES): the gradient-free
    baseline (:func:`gradient_free`) from the same start on the same loss, within ``budget``
    simulations (None: as many as the gradient-based fit used; an int: that many; a string
    ``"5x"``: that multiple of the fit's); simplex: Nelder–Mead's initial step in u (None:
    scipy's default simplex).

    staged (Levenberg–Marquardt only; ignored by the other methods): first fit the
    parameters other than the bridge density (μ, K_n) to the dry-run observables of the
    objective (:data:`DRY_ONLY`: they do not depend on p) with p held at its start, until
    their loss is ≤ ``stage_tol`` (or ``steps // 2`` steps), then all parameters to all
    observables from there; both stages count in ``steps`` (the budget), the simulations
    and the wall time (the Jacobian is triangular, dry → (μ, K_n), wet → p given μ: the
    first stage keeps a jump of a wet run's τ from pulling μ into its basin)."""
    import jax
    from . import identify
    from .fit import fit

    t0 = time.perf_counter()
    obj = obj if obj is not None else objective(size, cache_dir=out, sigmas=sigmas)
    e = obj.observe(obj.u_of(true))
    target = np.array([float(e[k]) for k in obj.observables])
    scale = np.abs(target)

    residuals = obj.relative_residuals(target)

    def fun(u):
        return obj.value_and_grad(u, target, mode="fwd")

    hist = os.path.join(out, "history.npz") if out else None
    if out:
        os.makedirs(out, exist_ok=True)
        if hist and os.path.exists(hist):
            os.remove(hist)  # a fresh fit (the wall time is part of the result)
    sims0 = obj.n_simulations
    t1 = time.perf_counter()
    u0 = np.asarray(obj.u_of(start), float)
    stage1 = None
    staged = bool(staged) and method == "gauss_newton"
    if staged:
        rows = [i for i, o in enumerate(obj.observables) if o in DRY_ONLY]
        free = [i for i, n in enumerate(obj.names) if n != "bridge_density"]
        if not rows or len(free) == len(obj.names):
            raise ValueError("staged needs dry observables (calibration.recover.DRY_ONLY) "
                             "and bridge_density among the parameters")

        def full(v):
            u = u0.copy()
            u[free] = np.asarray(v, float)
            return u

        def res1(v):
            r_, J_, y_ = residuals(full(v))
            return r_[rows], J_[np.ix_(rows, free)], y_

        h1 = os.path.join(out, "history_stage1.npz") if out else None
        if h1 and os.path.exists(h1):
            os.remove(h1)
        stage1 = fit(None, u0[free], method="gauss_newton", steps=max(1, steps // 2),
                     history=h1, tol=stage_tol, names=[obj.names[i] for i in free],
                     to_theta=lambda v: obj.space.to_params(full(v)), residuals=res1,
                     progress=progress, count=lambda: obj.n_simulations)
        u0 = full(stage1.u)
    r = fit(fun, u0, method=method, steps=steps - (stage1.steps if stage1 else 0),
            lr=lr or dict(adam=0.05, lbfgs=0.5).get(method, 1.0), history=hist, tol=1e-12,
            names=obj.names, to_theta=obj.space.to_params, residuals=residuals,
            progress=progress, count=lambda: obj.n_simulations)
    wall = time.perf_counter() - t1
    rel = {n: r.theta[n] / true[n] - 1.0 for n in obj.names}
    # first step at which all three tolerances hold (μ, p within 5 %, K_n within 10 %), over
    # both stages
    us = ([full(v) for v in stage1.history["u"]] if stage1 else []) + list(r.history["u"])
    th_hist = [{n: float(v) for n, v in obj.space.to_params(u).items()} for u in us]
    ok_at = next((k for k, th in enumerate(th_hist) if _ok(th, true)), None)
    ok = _ok(r.theta, true)
    rep = identify.identify(obj, r.u)
    res = dict(size=size, grains=int(obj.base.particles.n), steps_per_run=obj.steps,
               sigmas=list(obj.sigmas), seeds=list(obj.seeds),
               runs_per_evaluation=obj.runs_per_evaluation, true=true, start=start,
               target=dict(zip(obj.observables, target.tolist())), method=method,
               fitted=r.theta, relative_error=rel, success=bool(ok), loss=r.loss,
               optimiser_steps=r.steps + (stage1.steps if stage1 else 0),
               staged=bool(staged), stage1_steps=stage1.steps if stage1 else 0,
               stage1_loss_history=(np.asarray(stage1.history["loss"]).tolist() if stage1
                                    else []),
               stage1_loss=stage1.loss if stage1 else None,
               first_step_within_tolerance=ok_at, stop=r.reason,
               wall_s=wall, simulations=obj.n_simulations - sims0, setup_s=t1 - t0,
               singular_values=rep.singular_values.tolist(), combinations=rep.V.tolist(),
               identifiability=rep.report(), device=str(jax.devices()[0]),
               loss_history=np.asarray(r.history["loss"]).tolist())
    if baseline:
        res["baseline"] = gradient_free(obj, target, scale, start, true,
                                        _budget(budget, res["simulations"]),
                                        "nm" if baseline is True else baseline,
                                        simplex=simplex)
    if out:
        with open(os.path.join(out, "recovery.json"), "w") as f:
            json.dump(res, f, indent=1, default=float)
    return res


#: the 8 corners of the ±40 % box, as multipliers of the truth (μ, p, K_n)
CORNERS = tuple((a, b, c) for a in (0.6, 1.4) for b in (0.6, 1.4) for c in (0.6, 1.4))


def corners(size="recovery", steps=50, out=None, obj=None, true=TRUE, factors=CORNERS,
            progress=False, baseline=True, sigmas=SIGMAS, observables=OBSERVABLES,
            staged=True, budget=None, simplex=None, average="frames", seeds=None):
    """:func:`recover` from every start of ``factors`` (default: the 8 corners of the ±40 %
    box, :data:`CORNERS`) on one objective (one compilation; ``progress``: print each row of
    :func:`table` as it comes); ``out/<corner>/`` holds each
    fit's ``recovery.json`` and ``history.npz``, ``out/corners.json`` the list of results.
    Returns that list (each :func:`recover`'s dict with ``factors`` added)."""
    t = time.perf_counter()
    obj = obj if obj is not None else objective(size, cache_dir=out, sigmas=sigmas,
                                                observables=observables, average=average,
                                                seeds=seeds)
    setup = time.perf_counter() - t
    rows = []
    for f in factors:
        start = {n: true[n] * q for n, q in zip(("mu", "bridge_density", "K_n"), f)}
        d = os.path.join(out, "start_" + "_".join(f"{q:g}" for q in f)) if out else None
        r = recover(size, steps=steps, out=d, baseline=baseline, progress=False,
                    true=true, start=start, obj=obj, staged=staged, budget=budget,
                    simplex=simplex)
        r["factors"] = list(f)
        r["objective_setup_s"] = setup
        rows.append(r)
        if progress:
            print(table(rows[-1:], header=not rows[:-1]), flush=True)
    if out:
        with open(os.path.join(out, "corners.json"), "w") as fh:
            json.dump(rows, fh, indent=1, default=float)
    return rows


def table(rows, header=True) -> str:
    """A markdown table of :func:`recover` results (start, first step within tolerance, steps,
    simulations, wall, final errors, the Nelder–Mead baseline on the same simulations)."""
    pc = lambda x: f"{100 * x:+.2g} %" if abs(x) >= 1e-4 else f"{100 * x:+.0e} %"
    lines = ["| start (μ, p, K_n) | within 5/5/10 % from step | steps | simulations | wall s "
             "| errors μ, p, K_n (loss) | gradient-free baseline |",
             "|---|---|---|---|---|---|---|"] if header else []
    for r in rows:
        f = r.get("factors") or [r["start"][n] / r["true"][n] for n in ("mu", "bridge_density",
                                                                        "K_n")]
        e, b = r["relative_error"], r.get("baseline")
        err = ", ".join(pc(e[n]) for n in ("mu", "bridge_density", "K_n"))
        bf = b and b.get("first_simulations_within_tolerance")
        nm = "—" if not b else (", ".join(pc(b["relative_error"][n]) for n in
                                          ("mu", "bridge_density", "K_n"))
                                + f" (loss {b['loss']:.2g}, {b['simulations']} sims, "
                                  f"{b['wall_s']:.0f} s; within tolerance after "
                                  f"{'never' if bf is None else bf})")
        ok = r["first_step_within_tolerance"]
        lines.append(f"| {', '.join(f'{100 * (q - 1):+.0f} %' for q in f)} | "
                     f"{'**never**' if ok is None else ok} | {r['optimiser_steps']} | "
                     f"{r['simulations']} | {r['wall_s']:.0f} | {err} (loss {r['loss']:.1g}) "
                     f"| {nm} |")
    return "\n".join(lines)


def _budget(budget, sims):
    """Simulations of the baseline: ``sims`` (None), an int, or ``"<f>x"`` × ``sims``."""
    if budget is None:
        return int(sims)
    if isinstance(budget, str) and budget.endswith("x"):
        f = float(budget[:-1])
        if not f > 0:
            raise ValueError(f"budget: a multiple must be > 0, got {budget!r}")
        return int(round(f * sims))
    try:
        n = int(budget)
    except ValueError:
        n = 0
    if not n >= 1:
        raise ValueError(f"budget must be >= 1 simulations (or '<f>x'), got {budget!r}")
    return n


def _ok(th, true):
    return (abs(th["mu"] / true["mu"] - 1) <= 0.05
            and abs(th["bridge_density"] / true["bridge_density"] - 1) <= 0.05
            and abs(th["K_n"] / true["K_n"] - 1) <= 0.10)


BASELINES = ("nm", "cma")


def gradient_free(obj, target, scale, start, true, budget, method="nm", simplex=None,
                  sigma0=0.25, seed=0):
    """A gradient-free minimisation of the recovery's loss L(u) = Σ((y − y*)/|y*|)² in the
    unconstrained coordinates u, from ``start`` {name: θ}, within ``budget`` simulations
    (runs; one evaluation = ``obj.runs_per_evaluation`` of them), primal runs only.

    method ``"nm"``: scipy's Nelder–Mead; ``simplex``: None for scipy's initial simplex
    (5 % of each nonzero u: 0.025–0.35 in u here, so it hardly moves μ and p within a small
    budget) or a step in u for every vertex (u0 + simplex e_k; 0.25 = LM's trust region).
    ``"cma"``: CMA-ES (Hansen's (μ/μ_w, λ) weighted recombination with rank-one and rank-μ
    updates of the covariance and cumulative step-size adaptation, λ = 4 + ⌊3 ln k⌋), initial
    step ``sigma0`` in u, ``seed`` of its sampling.

    Returns dict(method, fitted θ, loss, evaluations, simulations, wall_s, cpu_s,
    relative_error, success, loss_history, u_history (every evaluated u);
    first_simulations_within_tolerance: the
    simulations after which the best point so far — what the method would return if
    stopped there — holds μ, p within 5 % and K_n within 10 % (None: never))."""
    if method not in BASELINES:
        raise ValueError(f"method must be one of {BASELINES}, got {method!r}")
    per = obj.runs_per_evaluation
    n_eval = max(1, int(budget) // per)
    t, c = time.perf_counter(), os.times()
    trace, us, best = [], [], dict(L=np.inf, u=None)
    improved = []  # (evaluations so far, u) at every new best point

    def loss(u):
        if len(trace) >= n_eval:
            raise _Budget
        e = obj.observe(u)
        y = np.array([float(e[k]) for k in obj.observables])
        L = float(np.sum(((y - target) / scale) ** 2))
        if not np.isfinite(L):
            L = np.inf
        trace.append(L)
        us.append(np.array(u, float).tolist())
        if L < best["L"]:
            best.update(L=L, u=np.array(u, float))
            improved.append((len(trace), best["u"]))
        return L

    u0 = np.asarray(obj.u_of(start), float)
    try:
        if method == "nm":
            from scipy.optimize import minimize
            opts = dict(maxfev=n_eval, xatol=1e-10, fatol=1e-16)
            if simplex is not None:
                opts["initial_simplex"] = np.vstack([u0, u0 + float(simplex) * np.eye(len(u0))])
            minimize(loss, u0, method="Nelder-Mead", options=opts)
        else:
            cma_es(loss, u0, sigma0, n_eval, seed=seed)
    except _Budget:
        pass
    th = {n: float(v) for n, v in obj.space.to_params(best["u"]).items()}
    # the first best-so-far point within tolerance after which every later best stays so
    first = None
    if improved:
        U = np.array([q[1] for q in improved])
        U = np.concatenate([U, np.repeat(U[-1:], (1 << (len(U) - 1).bit_length()) - len(U), 0)])
        T = obj.space.to_params(U.T)  # one vectorised call (padded: few shapes to compile)
        for i, (n, _) in enumerate(improved):
            ok = _ok({k: float(np.asarray(v)[i]) for k, v in T.items()}, true)
            first = (n * per if first is None else first) if ok else None
    c1 = os.times()
    return dict(method={"nm": "Nelder-Mead", "cma": "CMA-ES"}[method], fitted=th,
                loss=float(best["L"]), evaluations=len(trace), simulations=len(trace) * per,
                budget=int(budget), simplex=simplex, sigma0=sigma0 if method == "cma" else None,
                wall_s=time.perf_counter() - t,
                cpu_s=(c1.user - c.user) + (c1.system - c.system),
                relative_error={n: th[n] / true[n] - 1.0 for n in obj.names},
                success=bool(_ok(th, true)),
                first_simulations_within_tolerance=first, loss_history=trace,
                u_history=us)


class _Budget(Exception):
    """The evaluation budget of a gradient-free baseline is spent."""


def cma_es(f, x0, sigma0, n_eval, seed=0):
    """Minimise f: R^k → R by CMA-ES (N. Hansen, "The CMA evolution strategy: a tutorial",
    default strategy parameters) from the mean x0 with step σ0, within n_eval evaluations of
    f (f may also stop it by raising). Returns (best x, best f)."""
    rng = np.random.default_rng(seed)
    k = len(x0)
    lam = 4 + int(3 * np.log(k))
    mu = lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / np.sum(w ** 2)
    cc = (4 + mueff / k) / (k + 4 + 2 * mueff / k)
    cs = (mueff + 2) / (k + mueff + 5)
    c1 = 2 / ((k + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((k + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0.0, np.sqrt((mueff - 1) / (k + 1)) - 1) + cs
    chiN = np.sqrt(k) * (1 - 1 / (4 * k) + 1 / (21 * k ** 2))
    m, sigma = np.asarray(x0, float).copy(), float(sigma0)
    C, pc, ps = np.eye(k), np.zeros(k), np.zeros(k)
    xb, fb, n, g = m.copy(), np.inf, 0, 0
    while n + lam <= n_eval:
        vals, B = np.linalg.eigh(C)
        D = np.sqrt(np.maximum(vals, 1e-30))
        z = rng.standard_normal((lam, k))
        y = (z * D) @ B.T
        X = m + sigma * y
        F = np.array([f(x) for x in X])
        n += lam
        g += 1
        order = np.argsort(F)
        if F[order[0]] < fb:
            fb, xb = float(F[order[0]]), X[order[0]].copy()
        yw = w @ y[order[:mu]]
        m = m + sigma * yw
        Cmh = B @ np.diag(1 / D) @ B.T
        ps = (1 - cs) * ps + np.sqrt(cs * (2 - cs) * mueff) * (Cmh @ yw)
        hs = (np.linalg.norm(ps) / np.sqrt(1 - (1 - cs) ** (2 * g)) / chiN
              < 1.4 + 2 / (k + 1))
        pc = (1 - cc) * pc + hs * np.sqrt(cc * (2 - cc) * mueff) * yw
        Y = y[order[:mu]]
        C = ((1 - c1 - cmu) * C + c1 * (np.outer(pc, pc) + (1 - hs) * cc * (2 - cc) * C)
             + cmu * (Y.T * w) @ Y)
        sigma *= np.exp((cs / damps) * (np.linalg.norm(ps) / chiN - 1))
    return xb, fb


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="recovery", choices=sorted(SETUPS))
    ap.add_argument("--method", default="gauss_newton", choices=("gauss_newton", "adam", "lbfgs"))
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--out", default="recovery_out")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--baseline", default="nm", choices=BASELINES,
                    help="the gradient-free baseline: nm (Nelder-Mead, scipy) or cma (CMA-ES)")
    ap.add_argument("--budget", default=None,
                    help="the baseline's simulations: N, or Fx (F times the fit's; default 1x)")
    ap.add_argument("--average", default="frames", choices=("frames", "blocks"),
                    help="tau_ss over the steady frames (default) or over every block of 4 "
                         "steps in the window (ShearObjective(average=...))")
    ap.add_argument("--seeds", default=None,
                    help="bridge seeds of the wet runs, comma-separated (default: the size's)")
    ap.add_argument("--simplex", type=float, default=None,
                    help="Nelder-Mead's initial step in u (default: scipy's 5 %% simplex)")
    ap.add_argument("--sigmas", default=",".join(f"{q:g}" for q in SIGMAS),
                    help="normal stresses [Pa], comma-separated (>= 2)")
    ap.add_argument("--corners", action="store_true",
                    help="run from all 8 corners of the +-40 %% box (one objective) and print "
                         "the table; writes OUT/corners.json")
    ap.add_argument("--no-staged", dest="staged", action="store_false",
                    help="one LM fit of all parameters from the start (default: first fit "
                         "(mu, K_n) to the dry observables, then all, both in --steps)")
    ap.add_argument("--observables", default=",".join(OBSERVABLES),
                    help="the recovery's observables, comma-separated (calibration.objective."
                         "OBSERVABLES)")
    ap.add_argument("--start", default="1.4,0.6,1.4",
                    help="start / truth for mu, bridge_density, K_n "
                         "(default +40 %%, -40 %%, +40 %%)")
    a = ap.parse_args(argv)
    f = [float(q) for q in a.start.split(",")]
    if len(f) != 3 or not all(q > 0 for q in f):
        raise SystemExit("--start needs three factors > 0 (mu, bridge_density, K_n), "
                         f"got {a.start}")
    start = {n: TRUE[n] * q for n, q in zip(("mu", "bridge_density", "K_n"), f)}
    import jax
    jax.config.update("jax_enable_x64", True)  # the native forward mode is float64 only
    sig = tuple(float(q) for q in a.sigmas.split(","))
    ob = tuple(a.observables.split(","))
    seeds = None if a.seeds is None else tuple(int(q) for q in a.seeds.split(","))
    if a.corners:
        bl = False if a.no_baseline else a.baseline
        rows = corners(a.size, a.steps, a.out, baseline=bl, sigmas=sig,
                       observables=ob, progress=True, staged=a.staged, budget=a.budget,
                       simplex=a.simplex, average=a.average, seeds=seeds)
        print(table(rows))
        return
    obj = objective(a.size, cache_dir=a.out, sigmas=sig, observables=ob, average=a.average,
                    seeds=seeds)
    res = recover(a.size, a.method, a.steps, a.out,
                  baseline=False if a.no_baseline else a.baseline, start=start, sigmas=sig,
                  obj=obj, staged=a.staged,
                  budget=a.budget, simplex=a.simplex)
    print(res["identifiability"])
    print(json.dumps({k: v for k, v in res.items()
                      if k not in ("identifiability", "combinations")}, indent=1, default=float))


if __name__ == "__main__":
    main()
