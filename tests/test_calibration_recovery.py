"""The synthetic recovery (calibration.recover) at its default size ``recovery``. Engine:
native (forward mode, float64).

60 grains relaxed under the lid, dry and wet runs at σ = 300 and 600 Pa (4 runs of 544 steps
per evaluation). The forward-mode Jacobian of the recovery's observables (the mean dry τ, the
capillary excess, the lid compression, the capillary settlement ``pull``) equals central
finite differences at steps that cross no contact or bond event; the μ observable tau_dry
(the mean dry τ) is monotone in μ where tan φ_dry is not; Levenberg–Marquardt from the ±40 %
corner (+40, −40, −40) %, which tan φ_dry did not recover, recovers μ, p within 5 % and K_n
within 10 % in ≤ 15 steps, and the result reports
the Nelder–Mead baseline on the same number of simulations. One objective (one compile per
entry point) for the file."""

import json

import jax
import numpy as np
import pytest
from _gradcheck import assert_jacobian_matches_fd

from dem_jax import native

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not native.available(), reason="native kernel unavailable")]


@pytest.fixture(scope="module")
def obj(tmp_path_factory):
    from calibration import recover
    jax.config.update("jax_enable_x64", True)
    return recover.objective("recovery", cache_dir=str(tmp_path_factory.mktemp("tex")))


def test_dry_and_wet_observables(obj):
    assert obj.dry and obj.runs_per_evaluation == 4
    e = obj.observe(obj.u_of({}))
    # the dry runs carry no bridge; the wet ones do
    assert e["tau_ss_dry"].shape == (2,) and e["tau_ss"].shape == (2,)
    assert 0 < e["tan_phi_dry"] < 1.5 and e["excess"] > 0
    assert e["tau_dry"] == pytest.approx(np.mean(e["tau_ss_dry"]))      # bridges add shear strength
    assert np.all(e["compression_k"][1] > e["compression_k"][0])  # more load, more settlement
    assert np.all(e["pull_k"] > 0)  # the bridges pull the wet sample down further
    # the per-block series: the frames are some of its blocks; the block mean of the steady
    # window (ShearObjective(average="blocks")) is over the blocks whose driven-wall
    # displacement has reached shear.window ⟨D⟩
    np.testing.assert_array_equal(e["tau"], e["tau_blocks"][:, obj._frames])
    np.testing.assert_array_equal(e["dl"], e["dl_blocks"][:, obj._frames])
    w = e["dl_blocks"][0] >= obj.cfg["shear"]["window"] * obj.info["d_mean"] * (1 - 1e-9)
    assert 10 < w.sum() < len(w) - obj._n_settle_blocks
    np.testing.assert_allclose(e["tau_run_blocks"], e["tau_blocks"][:, w].mean(axis=1),
                               rtol=1e-12)


def test_recovery_jacobian_matches_central_differences(obj):
    u = np.asarray(obj.u_of({}))
    y, J, e0 = obj.observables_and_jacobian(u, "fwd", details=True)
    assert_jacobian_matches_fd(obj.observe, obj.observables, u, J, e0)
    # the dry observables do not depend on the bridge density
    i = [obj.observables.index(o) for o in ("tau_dry", "compression")]  # dry runs only
    assert np.all(J[i, obj.names.index("bridge_density")] == 0)


def test_tau_dry_is_monotone_in_mu_where_tan_phi_dry_is_not(obj):
    """The μ observable: the mean dry steady stress grows with μ; the dry Mohr–Coulomb slope
    of the same runs (two σ) rises to μ ≈ 0.48 and falls back above (its intercept takes up
    the rise), which left LM in spurious minima at μ +47 % / +122 % from two corners."""
    e = [obj.observe(obj.u_of({"mu": m})) for m in (0.3, 0.4, 0.48, 0.65, 0.9)]
    tau = [float(q["tau_dry"]) for q in e]
    tp = [float(q["tan_phi_dry"]) for q in e]
    assert np.all(np.diff(tau) > 0), tau
    assert tp[3] < tp[2] and tp[4] < tp[2], tp  # tan φ_dry not monotone


def test_recovery_from_40_percent(obj, tmp_path):
    """The corner (+40 %, −40 %, −40 %) of the ±40 % box: with tan φ_dry as the μ
    observable LM ended after 50 steps in a true local minimum at μ +47 %, p +2.8 % (loss
    0.0019: a jump of the dry τ at σ = 300 Pa near μ = 0.58, with tan φ_dry flat beyond);
    with tau_dry (staged: (μ, K_n) to the dry observables first) it is recovered in 14
    steps, within tolerance from step 10 (all 8 corners: NOTES / calibration.recover)."""
    factors = (1.4, 0.6, 0.6)
    from calibration import recover
    start = {n: recover.TRUE[n] * q for n, q in zip(("mu", "bridge_density", "K_n"), factors)}
    res = recover.recover("recovery", steps=20, out=str(tmp_path), progress=False,
                          obj=obj, start=start)
    assert res["staged"] and 1 <= res["stage1_steps"] < res["optimiser_steps"]
    assert res["success"], res["relative_error"]
    assert res["first_step_within_tolerance"] <= 15
    assert abs(res["relative_error"]["mu"]) <= 0.05
    assert abs(res["relative_error"]["bridge_density"]) <= 0.05
    assert abs(res["relative_error"]["K_n"]) <= 0.10
    b = res["baseline"]
    assert b["method"] == "Nelder-Mead" and b["simulations"] <= res["simulations"]
    with open(tmp_path / "recovery.json") as f:
        assert json.load(f)["simulations"] == res["simulations"]
    assert "| +40 %" in recover.table([res])
