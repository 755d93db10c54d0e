"""Which engine a physics test validates.

``both_engines``: parametrise a test over the JAX and the native engine (``engine``
argument, the engine in the test id), for scenes the native engine covers; the native case
is skipped, with the reason, where the kernel cannot be built. ``both_engines_jax_slow``:
the same with the JAX case marked ``slow`` (compiling its scene costs several seconds; the
native case stays in ``make test-fast``). ``on_both(*values)``: the two rows of a
multi-argument parametrisation (``engine`` last). A test pins ``engine="jax"`` otherwise.
"""

import pytest

from dem_jax import native

_NEEDS_NATIVE = pytest.mark.skipif(not native.available(),
                                   reason="native engine unavailable (no C++ compiler)")


def on_both(*values, jax_slow=False):
    """Two parametrisation rows: ``(*values, "jax")`` and ``(*values, "native")``."""
    return [pytest.param(*values, "jax", marks=pytest.mark.slow if jax_slow else ()),
            pytest.param(*values, "native", marks=_NEEDS_NATIVE)]


both_engines = pytest.mark.parametrize("engine", on_both())
both_engines_jax_slow = pytest.mark.parametrize("engine", on_both(jax_slow=True))


def used(sim, engine):
    """Assert that ``sim.run`` really uses ``engine`` (no silent fall-back); returns sim."""
    assert sim.engine_used() == engine, f"{engine} engine requested, {sim.engine_used()} used"
    return sim
