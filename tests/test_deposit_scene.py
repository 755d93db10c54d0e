"""The main job (gravity deposition) on a small sample: outputs and sane measures."""

import numpy as np
import pytest

import dem_jax as dj
from dem_jax import analysis
from dem_jax.scenes import deposit


@pytest.mark.slow
def test_small_deposit_writes_outputs_and_settles(tmp_path):
    res = deposit.deposit(n=150, max_time=0.12, out=str(tmp_path), progress=False,
                          width=6 * 1.05 * 1.2e-3)
    tr = dj.io.read_trajectory(res["h5"])
    assert tr["frames"]["x"].shape[1:] == (150, 3)
    assert (tmp_path / "deposit.pvd").exists()
    assert 0.45 < res["compacity"] < 0.7
    assert 3.0 < res["z"] < 7.0
    # the floor carries (most of) the weight once settled; the side walls take the rest
    assert 0.5 < res["floor_force_over_weight"] < 1.05


def test_compacity_of_a_known_arrangement():
    # simple cubic packing of touching spheres: phi = pi/6 in any slab of whole layers
    R = 0.5
    g = np.stack(np.meshgrid(np.arange(4), np.arange(6), np.arange(4), indexing="ij"), -1)
    x = (g.reshape(-1, 3) + 0.5) * 2 * R
    phi = analysis.compacity_slab(x, np.full(len(x), R), 1.0, 5.0, 16.0)
    np.testing.assert_allclose(phi, np.pi / 6, rtol=1e-12)
    # a slab cutting through sphere middles has the same mean fraction over a period
    np.testing.assert_allclose(analysis.compacity_slab(x, np.full(len(x), R), 1.5, 4.5, 16.0),
                               np.pi / 6, rtol=1e-12)
