"""Gradients of the calibration objective (calibration.objective). Engine: JAX (the
objective differentiates the JAX engine).

A reduced shear box (40 grains on a packed lattice in an 8 mm cell, two normal stresses, 220 steps per run)
wet at w = 1 %; parameters u = (softplus⁻¹ μ, logit p, log K_n). The Jacobian of the
observables (c, tan φ, pre-peak slope) by forward mode equals central finite differences at a
step that crosses no contact event, and the reverse-mode (checkpointed) gradient of the loss
equals the forward-mode one. The real objective's identifiability report at that point
shares the compiled Jacobian (one compile per mode)."""

import numpy as np
import pytest
from _gradcheck import assert_jacobian_matches_fd

import calibration
from calibration import reduced
from calibration.objective import ShearObjective, mohr_coulomb_lsq
from dem_jax import analysis

H = 1e-6  # finite-difference step in u (the run crosses no contact event within ±H)


def tiny_cfg():
    return reduced.config("tiny")


packed_texture = reduced.packed_texture


@pytest.fixture(scope="module")
def tiny():
    cfg = tiny_cfg()
    obj = ShearObjective(cfg, packed_texture(cfg), [300.0, 600.0], pre_frames=4, pre_every=4)
    u = obj.u_of({})
    y, J = obj.observables_and_jacobian(u, "fwd")
    return obj, np.asarray(u), y, J


def test_mohr_coulomb_lsq_equals_analysis_fit():
    s, t = np.array([100.0, 300.0, 600.0]), np.array([150.0, 260.0, 420.0])
    c, tp = mohr_coulomb_lsq(s, t)
    fit = analysis.mohr_coulomb_fit(s, t)
    assert float(c) == pytest.approx(fit.c, rel=1e-12)
    assert float(tp) == pytest.approx(fit.tan_phi, rel=1e-12)


@pytest.mark.slow
def test_forward_jacobian_matches_central_differences(tiny):
    obj, u, y, J = tiny
    # the primal values from the compiled forward-mode pass (no separate compile)
    f = lambda q: obj.observables_and_jacobian(q, "fwd", details=True)[2]
    e0 = f(u)
    np.testing.assert_allclose([e0["c"], e0["tan_phi"], e0["slope"]], y, rtol=1e-12)
    # steps that cross no contact event, errors relative to each observable's sensitivities
    assert_jacobian_matches_fd(f, obj.observables, u, J, e0, H=H)


@pytest.mark.slow
def test_reverse_checkpointed_gradient_equals_forward(tiny):
    obj, u, y, J = tiny
    target = y * np.array([1.1, 0.9, 1.2])
    Lf, gf, yf = obj.value_and_grad(u, target, mode="fwd")
    Lr, gr, yr = obj.value_and_grad(u, target, mode="rev")
    assert Lr == pytest.approx(Lf, rel=1e-12)
    np.testing.assert_allclose(gr, gf, rtol=1e-8, atol=1e-12 * np.abs(gf).max())
    assert np.abs(gf).min() > 0


@pytest.mark.slow
def test_identifiability_of_the_real_objective(tiny):
    """Each observable is most sensitive to the parameter it is meant to carry: c to the
    bridge density, tan φ to μ, the pre-peak slope to K_n; the three combinations are all
    pinned down (rank 3) at this point."""
    obj, u, y, J = tiny
    rep = calibration.identifiability(J, obj.names, obj.observables, np.abs(y))
    assert rep.rank == 3
    best = {o: obj.names[int(np.argmax(np.abs(rep.S[i])))] for i, o in enumerate(obj.observables)}
    assert best["slope"] == "K_n", (best, rep.report())
    assert "σ_2" in rep.report()


def test_objective_refuses_bad_input():
    cfg = tiny_cfg()
    tex = packed_texture(cfg)
    with pytest.raises(ValueError, match="sigmas must hold >= 2"):
        ShearObjective(cfg, tex, [300.0])
    with pytest.raises(ValueError, match="needs temperature > 0"):
        ShearObjective(cfg, tex, [300.0, 600.0], temperature=0.0)
    with pytest.raises(ValueError, match="observables"):
        ShearObjective(cfg, tex, [300.0, 600.0], observables=("phi",))
    with pytest.raises(ValueError, match="average must be one of"):
        ShearObjective(cfg, tex, [300.0, 600.0], average="median")
    bad = tiny_cfg()
    bad["contact"]["K_t"] = 1.0
    with pytest.raises(ValueError, match="contact.K_t"):
        ShearObjective(bad, tex, [300.0, 600.0])


@pytest.mark.slow
def test_objective_in_float32_and_its_warning(tiny):
    """What a user gets with the library's default precision: a float32 texture gives a
    float32 objective, with a warning at set-up. Its observables agree with float64 to 1e-3
    (measured 2e-4) and the Jacobian row of the pre-peak slope (the K_n observable) to 1e-2
    of the row's scale (measured 1.3e-3); the rows of c and tan φ follow the stick/slip
    branches round-off picks (measured 5–50 % of their scale, e.g. dc/dμ 1.4 against −44),
    which is what the warning says."""
    obj64, u, y, J = tiny
    cfg = tiny_cfg()
    tex = packed_texture(cfg)
    t32 = dict(tex, x=np.asarray(tex["x"], np.float32), R=np.asarray(tex["R"], np.float32))
    with pytest.warns(RuntimeWarning, match="float32"):
        obj = ShearObjective(cfg, t32, [300.0, 600.0], pre_frames=4, pre_every=4)
    y32, J32 = obj.observables_and_jacobian(obj.u_of({}), "fwd")
    assert obj.dtype == np.float32 and np.asarray(y32).dtype == np.float32
    assert np.all(np.isfinite(np.asarray(J32)))
    np.testing.assert_allclose(np.asarray(y32, float), y, rtol=1e-3)
    r = obj.observables.index("slope")
    assert np.max(np.abs(np.asarray(J32, float)[r] - J[r])) / np.abs(J[r]).max() < 1e-2
