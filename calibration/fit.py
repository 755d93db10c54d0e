"""Gradient-based fitting in unconstrained coordinates, with a history on disk.

:func:`fit` minimises a loss L(u), u ∈ R^k the unconstrained coordinates of the parameters
(bounds are the transforms', :mod:`calibration.transforms`: every u is admissible), with an
optax optimiser:

* ``"adam"``: ``optax.adam(lr)``;
* ``"lbfgs"``: ``optax.lbfgs(lr, memory_size, linesearch=None)`` — the L-BFGS direction with a
  fixed step (no line search: every loss evaluation is a set of simulations; it helps on a
  smooth, well-scaled loss such as the synthetic recovery's);
* ``"gauss_newton"``: Levenberg–Marquardt steps u ← u − (JᵀJ + λ diag(JᵀJ))⁻¹ Jᵀ r for a
  least-squares loss L = Σ r_i² (needs ``residuals``; the forward-mode Jacobian of the
  observables gives J at the cost of one gradient), λ halved after a decrease, ×4 and the
  step refused after an increase, every step at most ``max_step`` in each u (trust region).

After each step the history (step, u, θ, loss, gradient, observables, wall time, simulations;
the optimiser's state) is written atomically to ``history`` (an .npz): a killed fit called
again with the same ``history`` resumes from its last saved step and ends where the
uninterrupted fit would have. Early stopping: loss ≤ ``tol``, or no relative decrease
better than ``rtol`` over ``patience`` steps, or |g| ≤ ``gtol``. A non-finite loss or
gradient stops the fit with :class:`NonFiniteError` (clear message; the history up to the
last finite step is kept, the offending record is saved beside it as ``bad_*``).
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import numpy as np
import optax

METHODS = ("adam", "lbfgs", "gauss_newton")


class NonFiniteError(FloatingPointError):
    """The loss or gradient went non-finite; ``.result`` holds the fit up to then."""

    def __init__(self, msg, result):
        super().__init__(msg)
        self.result = result


@dataclasses.dataclass
class FitResult:
    """u (k,) best unconstrained point, theta {name: value} there, loss; history arrays over
    steps: u (n, k), loss (n,), grad (n, k), y (n, m) observables (empty when none), wall_s
    (n,) cumulative, simulations (n,) cumulative; steps done, reason of the stop, path of the
    history file."""

    u: np.ndarray
    theta: dict
    loss: float
    history: dict
    steps: int
    reason: str
    path: str | None


def _save(path, hist, opt_leaves, extra):
    tmp = path + ".tmp.npz"
    arrays = {k: np.asarray(v) for k, v in hist.items()}
    arrays.update({f"opt_{i}": np.asarray(a) for i, a in enumerate(opt_leaves)})
    arrays.update({k: np.asarray(v) for k, v in extra.items()})
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_history(path) -> dict:
    """The history arrays of a fit (u, loss, grad, y, wall_s, simulations, step)."""
    with np.load(path) as d:
        return {k: d[k] for k in d.files if not k.startswith("opt_")}


def fit(fun, u0, *, method="adam", steps=50, lr=0.1, history=None, resume=True,
        tol=0.0, rtol=0.0, patience=10, gtol=0.0, names=None, to_theta=None,
        residuals=None, memory_size=5, damping=1e-2, max_step=0.25, progress=True, callback=None,
        count=None) -> FitResult:
    """Minimise ``fun(u) -> (loss, grad)`` or ``(loss, grad, y)`` from u0 (see the module
    docstring). names / to_theta: the parameter names and u -> {name: θ} for the display and
    the history (e.g. ``objective.names``, ``objective.space.to_params``); residuals:
    ``u -> (r (m,), J (m, k), y)`` for ``"gauss_newton"``; callback(step, u, loss, grad):
    called after each saved step (raising in it interrupts the fit; the history is kept);
    count: a callable returning the number of simulations done so far (for the history)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method == "gauss_newton" and residuals is None:
        raise ValueError("method 'gauss_newton' needs residuals(u) -> (r, J, y)")
    if int(steps) < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if not lr > 0:
        raise ValueError(f"lr must be > 0, got {lr}")
    u = np.asarray(u0, float).copy()
    k = u.size
    names = tuple(names) if names is not None else tuple(f"u{i}" for i in range(k))
    theta_of = (lambda q: {n: float(v) for n, v in to_theta(q).items()}) if to_theta else \
        (lambda q: dict(zip(names, map(float, q))))
    count = count or (lambda: 0)

    if method == "adam":
        opt = optax.adam(lr)
    elif method == "lbfgs":
        opt = optax.lbfgs(lr, memory_size=memory_size, linesearch=None)
    else:
        opt = None
    update = jax.jit(opt.update) if opt is not None else None  # one compile, not op by op
    opt_state = opt.init(u) if opt is not None else dict(
        lam=np.float64(damping), L_best=np.float64(np.inf), u_best=u.copy(), r_best=np.zeros(0),
        J_best=np.zeros((0, k)))
    leaves, treedef = jax.tree_util.tree_flatten(opt_state)

    hist = dict(step=[], u=[], loss=[], grad=[], y=[], wall_s=[], simulations=[])
    t_done, sims0 = 0.0, 0
    if history is not None and resume and os.path.exists(history):
        with np.load(history) as d:
            if d["u"].shape[1:] != (k,) or str(d["method"]) != method:
                raise ValueError(f"history {history} holds a fit of another shape or method "
                                 f"({d['u'].shape[1:]}, {d['method']}); remove it or pass "
                                 "resume=False")
            hist = {kk: list(d[kk]) for kk in hist}
            leaves = [d[f"opt_{i}"] for i in range(len(leaves))]
            u = np.asarray(d["u_next"], float)
        opt_state = jax.tree_util.tree_unflatten(treedef, [np.asarray(a) for a in leaves])
        t_done, sims0 = float(hist["wall_s"][-1]), int(hist["simulations"][-1])
    start = len(hist["step"])

    def evaluate(q):
        if method == "gauss_newton":
            r, J, y = residuals(q)
            r, J = np.asarray(r, float), np.asarray(J, float)
            return float(np.sum(r ** 2)), 2.0 * J.T @ r, np.asarray(y, float), (r, J)
        out = fun(q)
        L, g = float(out[0]), np.asarray(out[1], float)
        y = np.asarray(out[2], float) if len(out) > 2 else np.zeros(0)
        return L, g, y, None

    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=int(steps), initial=start, desc=f"fit ({method})", unit="step")
    reason = "steps"
    t0, c0 = time.perf_counter(), count()
    try:
        for it in range(start, int(steps)):
            L, g, y, rj = evaluate(u)
            if not (np.isfinite(L) and np.all(np.isfinite(g))):
                res = _result(hist, names, theta_of, "non-finite", history)
                if history is not None:
                    _save(history + ".bad.npz", dict(u=u, loss=L, grad=g, y=y), [], {})
                msg = (f"the loss or its gradient is non-finite at step {it} (loss={L}, "
                       f"grad={g}, θ={theta_of(u)}); the fit stops; history of the {it} "
                       f"finite steps kept" + (f" in {history}" if history else ""))
                raise NonFiniteError(msg, res)
            wall = t_done + time.perf_counter() - t0
            sims = sims0 + count() - c0
            for kk, v in dict(step=it, u=u.copy(), loss=L, grad=g, y=y, wall_s=wall,
                              simulations=sims).items():
                hist[kk].append(v)
            # the next point
            if method == "gauss_newton":
                u_next, opt_state = _lm_step(u, L, rj, opt_state, max_step)
            else:
                upd, opt_state = update(g, opt_state, u)
                u_next = np.asarray(optax.apply_updates(u, upd), float)
            if history is not None:
                _save(history, {kk: np.asarray(v) for kk, v in hist.items()},
                      jax.tree_util.tree_leaves(opt_state),
                      dict(u_next=u_next, method=method, names=np.asarray(names)))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{L:.3g}", g=f"{np.linalg.norm(g):.2g}",
                                **{n: f"{v:.4g}" for n, v in theta_of(u).items()})
            if callback is not None:
                callback(it, u, L, g)
            u = u_next
            if L <= tol:
                reason = "tol"
                break
            if gtol > 0 and np.linalg.norm(g) <= gtol:
                reason = "gtol"
                break
            if rtol > 0 and len(hist["loss"]) > patience:
                best_before = min(hist["loss"][:-patience])
                if min(hist["loss"][-patience:]) > best_before * (1.0 - rtol):
                    reason = "patience"
                    break
    finally:
        if bar is not None:
            bar.close()
    return _result(hist, names, theta_of, reason, history)


def _lm_step(u, L, rj, state, max_step):
    """Levenberg–Marquardt: accept u if it lowers the best loss (λ / 2), else refuse it
    (λ × 4); then δ solves (JᵀJ + λ diag JᵀJ) δ = −Jᵀ r at the best point, shortened to
    |δ|_∞ ≤ max_step (a trust region in u: the DEM map is only piecewise smooth)."""
    lam, Lb = float(state["lam"]), float(state["L_best"])
    r, J = rj
    if L < Lb:
        state = dict(lam=np.float64(lam * 0.5 if np.isfinite(Lb) else lam), L_best=np.float64(L),
                     u_best=u.copy(), r_best=r, J_best=J)
    else:
        state = dict(state, lam=np.float64(lam * 4.0))
    A = state["J_best"].T @ state["J_best"]
    d = np.linalg.solve(A + float(state["lam"]) * np.diag(np.maximum(np.diag(A), 1e-300)),
                        -state["J_best"].T @ state["r_best"])
    d = d * min(1.0, max_step / max(float(np.abs(d).max()), 1e-300))
    return np.asarray(state["u_best"], float) + d, state


def _result(hist, names, theta_of, reason, path):
    H = {k: np.asarray(v) for k, v in hist.items()}
    if len(H["loss"]):
        b = int(np.argmin(H["loss"]))
        u, L = np.asarray(H["u"][b], float), float(H["loss"][b])
    else:
        u, L = np.zeros(len(names)), float("nan")
    return FitResult(u=u, theta=theta_of(u), loss=L, history=H, steps=len(H["loss"]),
                     reason=reason, path=path)
