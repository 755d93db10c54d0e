"""In-run integrity checks: a run that stays finite but leaves the range of the contact
model (grains passing through each other, interpenetrating beyond a radius) stops with a
clear error instead of returning wrong numbers."""

import numpy as np
import pytest

import dem_jax as dj
from _engines import both_engines, used


def _pair(v, K_n=1e4, dt=1e-6, engine="jax"):
    """Two 1 mm grains approaching head-on at ±v [m/s], no gravity."""
    R = 0.5e-3
    x = np.array([[0.0, 0, 0], [3 * R, 0, 0]])
    P = dj.make_particles(x, np.full(2, R), density=2500.0,
                          velocity=np.array([[v, 0, 0], [-v, 0, 0]]))
    return used(dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                                     species=dict(K_n=K_n, alpha_n=0.1), dt=dt,
                                     gravity=np.zeros(3), dt_warn_fraction=1e9,
                                     v_max=max(v, 1.0), engine=engine), engine)


@both_engines
def test_grains_passing_through_each_other_stop_the_run(engine):
    sim = _pair(300.0, engine=engine)  # 0.3 mm per step: more than R/2
    with pytest.raises(dj.IntegrityError, match="half its radius in one step at step 0"):
        sim.run(20, every=10, progress=False)


@both_engines
def test_overlap_beyond_a_radius_stops_the_run(engine):
    sim = _pair(1.0, K_n=1e-2, dt=1e-5, engine=engine)  # far too soft: deep interpenetration
    with pytest.raises(dj.IntegrityError, match="by more than the smaller radius at step"):
        sim.run(2000, every=500, progress=False)
    assert int(sim.state.alarm[0]) < 0  # the failing chunk is not kept


@both_engines
def test_checks_can_be_switched_off_and_steps_agree(engine):
    sim = _pair(1.0, K_n=1e-2, dt=1e-5, engine=engine)
    sim.checks = False
    sim.run(2000, every=500, progress=False)
    ov, hop = np.asarray(sim.state.alarm)
    ref = _pair(1.0, K_n=1e-2, dt=1e-5, engine="jax")
    ref.checks = False
    ref.run(2000, every=500, progress=False)
    assert ov >= 0 and hop < 0
    assert np.array_equal(np.asarray(sim.state.alarm), np.asarray(ref.state.alarm))


@pytest.mark.slow
def test_normal_runs_raise_nothing():
    sim = _pair(0.1)
    sim.run(2000, every=1000, progress=False)
    assert np.all(np.asarray(sim.state.alarm) < 0)
