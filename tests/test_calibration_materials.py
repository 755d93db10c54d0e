"""The thesis materials (calibration.materials): the targets of tables 3.2 and 3.5, eq. 3.27 on
table 3.5's inputs, the capillary scaling, and one Levenberg–Marquardt fit of (μ, p) on the
native engine (forward mode, float64) at the tiny size (40 packed grains, 2 steps)."""

import math

import jax
import numpy as np
import pytest

from calibration import materials as mt
from dem_jax import native


def test_targets_c_th_and_scaling():
    m = mt.MATERIALS
    assert [m[k].c_m for k in ("S", "BV45", "BV48", "BV1", "sim")] == [600, 350, 300, 150, 120]
    assert [round(m[k].phi_deg, 1) for k in ("S", "BV45", "BV48", "BV1")] == [33, 30, 30, 25]
    assert m["sim"].tan_phi == 0.48 and m["sim"].Z_L == 9 and m["sim"].d_mean == 1.65e-3
    for k, v in m.items():  # eq. 3.27 reproduces table 3.5's c_th to 1 Pa (scenes.md §C)
        assert abs(v.c_th() - v.c_th_35) <= 1.0, (k, v.c_th())
    sc = mt.scaling("S", 1.14e-3)
    assert math.isclose(sc["factor"], 1.14 / 0.16)
    assert math.isclose(sc["gamma_sim"], 0.073 * 1.14 / 0.16)
    # the capillary group c <D> / kappa is the same in the scene and the material
    assert math.isclose(sc["c_target"] * sc["d_sim"] / sc["kappa_sim"], sc["c_number"])
    assert sc["c_target"] == 600 and sc["tan_phi_target"] == m["S"].tan_phi
    with pytest.raises(ValueError, match="material must be one of"):
        mt.scaling("glass", 1e-3)
    with pytest.raises(ValueError, match="d_sim"):
        mt.scaling("S", 0.0)


def test_grid_start_picks_the_least_loss():
    class Stub:  # observables c = 100 p, tan phi = mu
        observables = ("c", "tan_phi")

        def u_of(self, th):
            return th

        def observe(self, th):
            return dict(c=100.0 * th["bridge_density"], tan_phi=th["mu"])

    start, rows = mt.grid_start(Stub(), np.array([60.0, 0.4]))
    assert start == dict(mu=0.4, bridge_density=0.6) and len(rows) == 12
    assert min(r[2] for r in rows) == 0.0


@pytest.mark.skipif(not native.available(), reason="native kernel unavailable")
def test_material_fit_step_reduces_the_loss(tmp_path):
    jax.config.update("jax_enable_x64", True)
    obj = mt.objective("BV1", "tiny")
    assert math.isclose(obj.cfg["liquid"]["gamma"], obj.scaling["gamma_sim"])
    # a start from which the first step lowers the loss on this (rugged) tiny scene
    res = mt.fit_material("BV1", "tiny", steps=2, out=str(tmp_path), obj=obj, progress=False,
                          start=dict(mu=0.1, bridge_density=0.6))
    L = res["loss_history"]
    assert len(L) == 2 and L[1] < L[0], L
    assert res["simulations"] == 2 * obj.runs_per_evaluation
    q = res["measured"]
    assert q["Z_L"] > 0 and 0.3 < q["packing"] < 0.75 and res["c_th_fitted"] > 0
    assert (tmp_path / "history_BV1.npz").exists()
    assert np.isfinite(res["singular_values"]).all()

    # restarted tangent windows (ShearObjective(restart=r)): the state's tangents are cut,
    # the bridge weights' kept; the primal is unchanged
    import dataclasses

    import jax.numpy as jnp

    from calibration.objective import _restart_tangents

    def f(q, flag):
        s = obj.base
        P = dataclasses.replace(s.particles, x=s.particles.x * q)
        s = dataclasses.replace(s, particles=P, pair=dict(s.pair, weight=s.pair["weight"] + q))
        out = _restart_tangents(s, flag)
        return out.particles.x, out.pair["weight"]

    one = jnp.asarray(1.0)
    (x, w), (dx, dw) = jax.jvp(lambda q: f(q, jnp.asarray(True)), (one,), (one,))
    assert np.all(np.asarray(dx) == 0) and np.all(np.asarray(dw) == 1)
    assert np.array_equal(np.asarray(x), np.asarray(obj.base.particles.x))
    _, (dx, _) = jax.jvp(lambda q: f(q, jnp.asarray(False)), (one,), (one,))
    assert np.array_equal(np.asarray(dx), np.asarray(obj.base.particles.x))
