"""Janssen effect (§3.3.1.1, fig. 3.27): in a narrow frictional tube the force on the base
falls behind the weight of the grains as the filling grows (qualitative)."""

import pytest

from dem_jax.scenes import janssen

pytestmark = pytest.mark.slow


def test_base_force_saturates_with_filling_height():
    low, high = janssen.curve(ns=(100, 500))
    assert high["height"] > 3 * low["height"]
    r_low, r_high = low["base"] / low["weight"], high["base"] / high["weight"]
    assert r_low > 0.8  # a shallow filling weighs nearly fully on the base
    assert r_high < 0.6 * r_low  # the tube wall carries a growing share
    marginal = (high["base"] - low["base"]) / (high["weight"] - low["weight"])
    assert marginal < 0.5  # the base force grows more slowly than the weight poured
