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

:func:`ladder` (``python -m calibration.chaos --ladder [--mu 0.3] [--param mu]
[--bridge-seeds 0,1,2,3] [--texture 2] [--distance D]``): on the synthetic recovery's
objective (:func:`recovery_objective`) the forward-mode tangent of the capillary ``excess``
⟨τ_wet − τ_dry⟩ (and of ⟨τ_dry⟩, ⟨τ_wet⟩) along one parameter against central differences
over a ladder of steps 1e-8 … 1e-2 in u and secants 0.02 … 0.2, for the objective's own
average (its 3 steady frames) and for block averages (every 4 steps) from the window start
to several horizons, all from the per-block series of one set of runs
(:func:`block_series`); per step, whether a contact or bond count changed in some block.
Findings (the README's *Calibration* has the numbers): at μ = 0.3 the tangent is the exact derivative
of the run — native dual numbers equal the JAX engine's ``jax.jvp`` to 2e-12 per block, the
central differences equal it to 3e-5 for h ≤ 1e-6 (no count changes), then leave it as the
steps straddle contact / Coulomb / bridge events (h = 1e-3: the first counted event,
−17 against −29.6 Pa; secants +1 … +7.6 at h = 0.02 … 0.2): the run is piecewise smooth and
its tangent reads one branch. The frame average (3 instants) is the worst estimator of the
smoothed slope; the time average over every block of the window with 4 bridge seeds
(``ShearObjective(average="blocks", seeds=...)``) brings the wet runs' tangent to the
large-step secants (mean of 4 textures 27.0 ± 4.3 against 28.1 Pa); the dry runs (one per
σ) keep heavy-tailed outliers (a block near an event), which only more textures
(:class:`calibration.objective.Ensemble`) or shorter windows average out.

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


def block_series(obj, u, direction=None):
    """Per block of ``obj.pre_every`` steps, every run of the objective ``obj`` at u: the shear
    stress τ [Pa] (runs × blocks, the objective's sign), the driven wall's displacement
    since the start of the shear δℓ [m], the contact and bond counts (integers, for
    checking that a finite step crosses no event). With ``direction`` (k,): also the
    forward-mode tangent of τ along it (``jax.jvp``; the native engine's dual numbers where
    ``obj.engine == "native"``). Compiled once per objective (kept in ``obj._jit``)."""
    import jax
    import jax.numpy as jnp

    S = obj.info["section"]
    sign = -1.0 if obj.info["driven"] == obj.info["upper"] else 1.0
    k0 = obj._n_settle_blocks - 1

    def f(q):
        th = obj.theta(q)
        params = obj._params(th)
        o, _ = jax.vmap(lambda s: obj._run_one(params, s))(obj._initial(th, params))
        return sign * o["T"] / S, (o["x"] - o["x"][:, k0:k0 + 1], o["contacts"], o["bonds"])

    uq = jnp.asarray(u, obj.dtype)
    if direction is None:
        g = obj._compiled("blocks", lambda: f)
        tau, (dl, c, b) = g(uq)
        obj.n_simulations += obj.runs_per_evaluation
        return dict(tau=np.asarray(tau), dl=np.asarray(dl), contacts=np.asarray(c),
                    bonds=np.asarray(b))

    def make():
        def j(q, d):
            tau, dtau, aux = jax.jvp(lambda z: f(z), (q,), (d,), has_aux=True)
            return tau, dtau, aux
        return j

    tau, dtau, (dl, c, b) = obj._compiled("blocks_jvp", make)(uq, jnp.asarray(direction,
                                                                          obj.dtype))
    obj.n_simulations += obj.runs_per_evaluation
    return dict(tau=np.asarray(tau), dtau=np.asarray(dtau), dl=np.asarray(dl),
                contacts=np.asarray(c), bonds=np.asarray(b))


def excess_windows(obj, tau, horizons, which="excess"):
    """The capillary excess ⟨τ_wet − τ_dry⟩ (mean over σ and the wet seeds; ``which``:
    ``"dry"`` / ``"wet"`` for ⟨τ_dry⟩ / ⟨τ_wet⟩ alone) of ``tau`` (runs × blocks,
    :func:`block_series`): first over the objective's own steady frames (its ``excess``),
    then averaged over the blocks from the steady window's start (``shear.window``) to each
    horizon [blocks after the start of the shear]; a horizon before the window's start gives
    the single block at the horizon (τ at that instant). Returns (1 + len(horizons),)."""
    nS = len(obj.sigmas)
    nw = len(obj.seeds) * nS
    wet = tau[:nw].reshape(len(obj.seeds), nS, -1).mean(axis=0)
    d = dict(excess=wet - tau[nw:nw + nS], dry=tau[nw:nw + nS], wet=wet)[which].mean(axis=0)
    own = obj._frames[obj.pre_frames:][obj.steady]
    k0 = obj._n_settle_blocks + obj.pre_frames
    v, dt, D = obj.cfg["shear"]["velocity"], float(obj.params.dt), obj.info["d_mean"]
    b0 = obj._n_settle_blocks - 1 + int(np.ceil(obj.cfg["shear"]["window"] * D
                                                / (v * dt * obj.pre_every)))
    return np.array([d[own].mean()] + [d[min(b0, k0 + h - 1):k0 + h].mean()
                                       for h in horizons])


def recovery_objective(distance=None, texture=2, seeds=(0,), restart=None, cache_dir=None,
                       average="frames"):
    """The synthetic recovery's objective (:func:`calibration.recover.objective`, size
    ``recovery``) with the shear over ``distance`` ⟨D⟩ (None: its 0.06, 4 frames; else one
    frame per 0.015 ⟨D⟩), the relaxed texture of seed ``texture``, wet runs at the bridge
    seeds ``seeds``, tangent restarts every ``restart`` frames, τ_ss averaged over
    ``average`` (ShearObjective's)."""
    from . import recover, reduced
    from .objective import ShearObjective
    cfg = reduced.config("recovery")
    if distance is not None:
        cfg["shear"]["distance"] = float(distance)
        cfg["shear"]["frames"] = max(4, int(round(distance / 0.015)))
    tex = reduced.relaxed_texture(cfg, sigma=recover.SIGMAS[0],
                                  duration=recover.SETUPS["recovery"]["relax"],
                                  seed=int(texture), cache_dir=cache_dir)
    return ShearObjective(cfg, tex, recover.SIGMAS, engine="native",
                          observables=recover.OBSERVABLES, seeds=seeds, pre_frames=4,
                          pre_every=4, restart=restart, average=average)


def ladder(obj, u, param="mu", steps=(1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2),
           secants=(0.02, 0.05, 0.1, 0.2), horizons=None):
    """The forward-mode tangent of the capillary ``excess`` (and of the per-block τ) along
    the unconstrained parameter ``param`` at u against central differences
    (f(u + h) − f(u − h)) / 2h over a ladder of steps h (in u; u_μ ≈ −1 at μ = 0.3, so
    ≈ relative) and larger secants, for several horizons (blocks of shear averaged from the
    window start: the run horizon) — all from ONE set of runs (the per-block series).
    Per step: whether the perturbed runs cross a contact or bond event (any block's count
    differs from u's). Returns a dict (see :func:`main`, ``--ladder``)."""
    k = obj.names.index(param)
    e = np.eye(len(u))[k]
    n_sh = len(obj._held) - obj._n_settle_blocks - obj.pre_frames
    if horizons is None:
        horizons = sorted({max(1, n_sh // 8), n_sh // 4, n_sh // 2, 3 * n_sh // 4, n_sh})
    base = block_series(obj, u, e)
    ev0 = np.stack([base["contacts"], base["bonds"]])
    tan_b = base["dtau"]
    W = ("excess", "dry", "wet")
    tan = {w: excess_windows(obj, tan_b, horizons, w) for w in W}
    x0 = {w: excess_windows(obj, base["tau"], horizons, w) for w in W}
    rows = []
    for h in tuple(steps) + tuple(secants):
        up, dn = block_series(obj, u + h * e), block_series(obj, u - h * e)
        fd_b = (up["tau"] - dn["tau"]) / (2 * h)
        cross = [int(np.sum(np.stack([q["contacts"], q["bonds"]]) != ev0)) for q in (up, dn)]
        # first block at which any run's counts differ (either side)
        diff = np.any(np.stack([up["contacts"], up["bonds"], dn["contacts"], dn["bonds"]])
                      != np.concatenate([ev0, ev0]), axis=(0, 1))
        first = int(np.argmax(diff)) if diff.any() else None
        fd = {w: excess_windows(obj, fd_b, horizons, w) for w in W}
        rows.append(dict(h=float(h), fd_excess=fd["excess"].tolist(),
                         fd_dry=fd["dry"].tolist(), fd_wet=fd["wet"].tolist(),
                         rel_err=(np.abs(fd["excess"] - tan["excess"])
                                  / np.maximum(np.abs(tan["excess"]), 1e-300)).tolist(),
                         tau_block_max_err=float(np.max(np.abs(fd_b - tan_b))),
                         event_blocks_differing=cross, first_event_block=first))
    sh0 = obj._n_settle_blocks
    return dict(param=param, u=np.asarray(u).tolist(), theta=obj.space.to_params(u),
                horizons_blocks=["objective"] + list(horizons),
                horizons_D=[None] + (np.asarray(horizons)
                * obj.pre_every * float(obj.params.dt) * obj.cfg["shear"]["velocity"]
                / obj.info["d_mean"]).tolist(), shear_start_block=sh0,
                excess=x0["excess"].tolist(), tau_dry=x0["dry"].tolist(),
                tangent_excess=tan["excess"].tolist(), tangent_dry=tan["dry"].tolist(),
                tangent_wet=tan["wet"].tolist(),
                tangent_tau_max_per_block=np.abs(tan_b).max(axis=0).tolist(), rows=rows)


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
    ap.add_argument("--ladder", action="store_true",
                    help="the recovery objective's tangent of excess along --param at --mu "
                         "against central differences over a ladder of steps (ladder())")
    ap.add_argument("--mu", type=float, default=0.3, help="mu of the point (--ladder)")
    ap.add_argument("--texture", type=int, default=2,
                    help="seed of the relaxed texture (--ladder; 2 = the recovery's)")
    ap.add_argument("--bridge-seeds", default="0", help="wet runs' bridge seeds (--ladder)")
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)
    if a.ladder:
        obj = recovery_objective(a.distance, a.texture,
                                 tuple(int(q) for q in a.bridge_seeds.split(",")))
        print(json.dumps(ladder(obj, np.asarray(obj.u_of({"mu": a.mu})), a.param), indent=1,
                         default=float))
        return
    if a.tangents:
        size = a.size if a.size.startswith("recovery") else "recovery"
        print(json.dumps(tangents(size, a.kt, n=a.n, diameter=a.diameter), indent=1))
        return
    print(json.dumps(study(a.size, a.seeds, a.distance, a.param), indent=1))


if __name__ == "__main__":
    main()
