"""calibration.fit (optimisers, history, resume, non-finite stop) and calibration.identify
(Jacobian SVD) on toy problems with known answers. No engine (pure optimisation; the real
objective's identifiability is in test_calibration_grad.py, sharing its compiled Jacobian)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import calibration
from calibration.fit import NonFiniteError, fit, load_history
from calibration.transforms import Unconstrained

SPACE = Unconstrained.of("mu", "bridge_density", "K_n")
TRUE = dict(mu=0.4, bridge_density=0.6, K_n=1e3)


def toy_obs(u):
    """A smooth stand-in for the shear observables: tan φ ~ μ, c ~ p, slope ~ K_n^0.8,
    weakly coupled."""
    th = SPACE.to_params(u)
    return jnp.stack([0.1 + 0.9 * th["mu"] + 0.05 * th["bridge_density"],
                      80.0 * th["bridge_density"] * (1 + 0.1 * th["mu"]),
                      1e4 * (th["K_n"] / 1e3) ** 0.8 * (1 + 0.05 * th["bridge_density"])])


TARGET = np.asarray(toy_obs(SPACE.to_unconstrained(TRUE)))
U0 = np.asarray(SPACE.to_unconstrained(dict(mu=0.56, bridge_density=0.36, K_n=1.4e3)))


def toy_loss(u):
    return jnp.sum(((toy_obs(u) - TARGET) / TARGET) ** 2)


_vg = jax.jit(jax.value_and_grad(toy_loss))
_res = jax.jit(lambda u: ((toy_obs(u) - TARGET) / TARGET, jax.jacfwd(toy_obs)(u) / TARGET[:, None],
                          toy_obs(u)))


def fun(u):
    L, g = _vg(jnp.asarray(u))
    return L, g, toy_obs(jnp.asarray(u))


def test_resume_after_interruption_equals_uninterrupted(tmp_path):
    full = fit(fun, U0, method="adam", steps=12, lr=0.05, history=str(tmp_path / "a.npz"),
               progress=False)

    def kill(step, *a):
        if step == 4:
            raise KeyboardInterrupt

    path = str(tmp_path / "b.npz")
    with pytest.raises(KeyboardInterrupt):
        fit(fun, U0, method="adam", steps=12, lr=0.05, history=path, callback=kill,
            progress=False)
    assert len(load_history(path)["loss"]) == 5  # steps 0..4 saved before the kill
    resumed = fit(fun, U0, method="adam", steps=12, lr=0.05, history=path, progress=False)
    np.testing.assert_array_equal(resumed.history["u"], full.history["u"])
    np.testing.assert_array_equal(resumed.history["loss"], full.history["loss"])
    np.testing.assert_array_equal(resumed.u, full.u)
    assert resumed.steps == 12


def test_non_finite_stops_with_message_and_keeps_history(tmp_path):
    calls = []

    def bad(u):
        calls.append(1)
        L, g, y = fun(u)
        return (np.nan if len(calls) == 4 else L), g, y

    path = str(tmp_path / "h.npz")
    with pytest.raises(NonFiniteError, match="non-finite at step 3") as e:
        fit(bad, U0, steps=10, lr=0.05, history=path, progress=False)
    h = load_history(path)
    assert len(h["loss"]) == 3 and np.all(np.isfinite(h["loss"]))
    assert e.value.result.steps == 3 and os.path.exists(path + ".bad.npz")


@pytest.mark.parametrize("method, steps", [("adam", 50), ("lbfgs", 50), ("gauss_newton", 12)])
def test_methods_recover_the_toy_parameters(method, steps):
    r = fit(fun, U0, method=method, steps=steps, lr={"adam": 0.1, "lbfgs": 0.5}.get(method, 1),
            residuals=_res, to_theta=SPACE.to_params, tol=1e-12, progress=False)
    for n, v in TRUE.items():
        assert r.theta[n] == pytest.approx(v, rel=0.05), (method, r.theta)
    if method == "gauss_newton":
        assert r.reason == "tol" and r.steps < 12  # early stop at the tolerance


def test_early_stop_on_stagnation():
    r = fit(lambda u: (1.0, np.ones(3)), U0, steps=40, rtol=1e-3, patience=5, progress=False)
    assert r.reason == "patience" and r.steps == 6


def test_identifiability_of_a_known_linear_toy():
    """y = A u with the first two parameters entering only through u0 + u1: rank 2, the
    unidentified combination is (u0 − u1)/√2, the others pinned."""
    A = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 3.0], [1.0, 1.0, 1.0]])
    rep = calibration.identifiability(A, ("a", "b", "c"), ("y0", "y1", "y2", "y3"))
    assert rep.rank == 2 and rep.singular_values[-1] < 1e-12
    np.testing.assert_allclose(np.abs(rep.V[-1]), [2 ** -0.5, 2 ** -0.5, 0.0], atol=1e-12)
    assert rep.V[-1, 0] * rep.V[-1, 1] < 0
    np.testing.assert_allclose(rep.singular_values ** 2, np.sort(np.linalg.eigvalsh(A.T @ A))[::-1],
                               atol=1e-12)
    assert "NOT identified" in rep.report()


def test_identifiability_of_the_toy_observables():
    J = np.asarray(jax.jacfwd(toy_obs)(jnp.asarray(U0)))
    rep = calibration.identifiability(J, SPACE.names, ("tan_phi", "c", "slope"), TARGET)
    assert rep.rank == 3
    assert [rep.dominant(n)[0] for n in range(3)] != []
    best = [SPACE.names[int(np.argmax(np.abs(rep.S[i])))] for i in range(3)]
    assert best == ["mu", "bridge_density", "K_n"]


def test_fit_and_identify_refuse_bad_input(tmp_path):
    with pytest.raises(ValueError, match="method must be one of"):
        fit(fun, U0, method="sgd")
    with pytest.raises(ValueError, match="needs residuals"):
        fit(fun, U0, method="gauss_newton")
    with pytest.raises(ValueError, match="steps must be >= 1"):
        fit(fun, U0, steps=0)
    p = str(tmp_path / "h.npz")
    fit(fun, U0, steps=2, history=p, progress=False)
    with pytest.raises(ValueError, match="another shape or method"):
        fit(fun, U0, steps=3, history=p, method="lbfgs", progress=False)
    with pytest.raises(ValueError, match="must match"):
        calibration.identifiability(np.ones((2, 3)), ("a", "b"), ("y0", "y1"))


class _ToyObjective:
    """The toy observables behind the interface calibration.recover.gradient_free uses."""
    observables = ("tan_phi", "c", "slope")
    runs_per_evaluation = 4
    space = SPACE
    names = SPACE.names

    def u_of(self, values):
        return SPACE.to_unconstrained(values)

    def observe(self, u):  # toy_obs in numpy (no compilation): softplus μ, logit p, log K_n
        mu, p, K = np.logaddexp(0.0, u[0]), 1 / (1 + np.exp(-u[1])), np.exp(u[2])
        y = (0.1 + 0.9 * mu + 0.05 * p, 80.0 * p * (1 + 0.1 * mu),
             1e4 * (K / 1e3) ** 0.8 * (1 + 0.05 * p))
        return dict(zip(self.observables, y))


def test_gradient_free_baseline_recovers_the_toy_and_keeps_the_budget():
    """CMA-ES (calibration.recover's larger-budget baseline, numpy) reaches the toy truth
    within the recovery's tolerance, never exceeds the simulation budget, and reports when
    the best point first came within tolerance. (The Nelder–Mead path, scipy's, runs in
    test_calibration_recovery.py::test_recovery_from_40_percent; importing scipy.optimize
    here would cost seconds.)"""
    from calibration import recover
    method, simplex = "cma", None
    obj = _ToyObjective()
    assert obj.observe(np.asarray(obj.u_of(TRUE)))["c"] == pytest.approx(TARGET[1])
    start = dict(mu=0.56, bridge_density=0.36, K_n=1.4e3)
    b = recover.gradient_free(obj, TARGET, np.abs(TARGET), start, TRUE, 1200, method,
                              simplex=simplex)
    assert b["simulations"] <= 1200 and b["simulations"] == 4 * b["evaluations"]
    assert b["success"] and b["loss"] < 1e-6, b["relative_error"]
    first = b["first_simulations_within_tolerance"]
    assert first is not None and first <= b["simulations"]
    L = np.minimum.accumulate(b["loss_history"])
    assert L[-1] == pytest.approx(b["loss"]) and L[0] > 1e-2
    small = recover.gradient_free(obj, TARGET, np.abs(TARGET), start, TRUE, 40, method,
                                  simplex=simplex)
    assert small["evaluations"] <= 10 and not small["success"]  # CMA-ES: whole generations
    with pytest.raises(ValueError, match="method"):
        recover.gradient_free(obj, TARGET, np.abs(TARGET), start, TRUE, 40, "bfgs")
    with pytest.raises(ValueError, match="budget"):
        recover._budget("0x", 60)
    assert recover._budget("5x", 64) == 320 and recover._budget("300", 64) == 300


def test_ensemble_averages_its_members():
    """calibration.objective.Ensemble: the mean of its members' observables and Jacobians
    (two toy members differing by a factor), the residuals of the mean, the members'
    simulations summed; members with other observables refused. Numpy only."""
    from calibration.objective import Ensemble
    A = np.arange(9.0).reshape(3, 3)

    class M(_ToyObjective):
        def __init__(self, f):
            self.f, self.n_simulations = f, 0

        def observe(self, u):
            self.n_simulations += self.runs_per_evaluation
            return {k: self.f * v for k, v in super().observe(u).items()}

        def observables_and_jacobian(self, u, mode="fwd", details=False):
            y = np.array(list(super().observe(u).values()))
            self.n_simulations += self.runs_per_evaluation
            return self.f * y, self.f * A

    ens = Ensemble([M(1.0), M(3.0)])
    assert ens.names == SPACE.names and ens.runs_per_evaluation == 8
    e1 = _ToyObjective().observe(U0)
    assert ens.observe(U0)["c"] == pytest.approx(2.0 * e1["c"])
    y, J = ens.observables_and_jacobian(U0)
    np.testing.assert_allclose(J, 2.0 * A)
    r, Jr, _ = ens.relative_residuals(TARGET)(U0)
    np.testing.assert_allclose(r, (y - TARGET) / TARGET)
    np.testing.assert_allclose(Jr, 2.0 * A / TARGET[:, None])
    assert ens.n_simulations == 3 * 8
    with pytest.raises(ValueError, match="mode must be 'fwd'"):
        ens.value_and_grad(U0, TARGET, mode="rev")
    with pytest.raises(AttributeError, match="evaluate"):
        ens.evaluate(U0)
    other = M(1.0)
    other.observables = ("c", "tan_phi", "dh")
    with pytest.raises(ValueError, match="share names and observables"):
        Ensemble([M(1.0), other])
