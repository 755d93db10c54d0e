"""Wet scenes: Z_L rises then saturates with the water content (fig. 3.39); a wet column
stands when its container opens, a dry one collapses (§4.1.2.1)."""

import numpy as np
import pytest

from dem_jax.scenes import wet

pytestmark = pytest.mark.slow


def test_liquid_coordination_rises_then_saturates():
    c = wet.liquid_coordination_curve(n=300, ws=(1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 6e-2))
    Z = c["Z_L"]
    assert np.all(np.diff(Z) >= 0)
    assert Z[0] >= c["z"]  # every contact holds a bridge
    # on a linear axis of w (as in fig. 3.39): a steep rise at low w, then a plateau
    slope_low = (Z[2] - Z[0]) / (c["w"][2] - c["w"][0])
    slope_high = (Z[5] - Z[3]) / (c["w"][5] - c["w"][3])
    assert slope_high < 0.1 * slope_low
    assert Z[-1] < 12  # bounded by the first shell of neighbours


def test_wet_column_stands_dry_column_collapses():
    r = wet.column(n=200, Rc=2.5e-3, free_time=0.06)
    w, d = r["wet"], r["dry"]
    assert w["bridges0"] > 200
    assert w["h1"] > 0.95 * w["h0"] and w["r1"] < 1.1 * w["r0"]
    assert d["h1"] < 0.5 * d["h0"] and d["r1"] > 2.0 * d["r0"]
