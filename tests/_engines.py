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


def with_dilute_list(sim):
    """``sim`` with a neighbour list allocated (multiplier 1) for the grains spread to twice
    their distance from the centre: too small for the real configuration, so the first
    rebuild overflows (overflow-recovery tests). Pair state and outputs start empty."""
    import dataclasses

    import jax.numpy as jnp
    import numpy as np

    from dem_jax import neighbor
    st = sim.state
    x = st.particles.x
    nb = neighbor.allocate(sim.model, x.mean(0) + 2.0 * (x - x.mean(0)), capacity_multiplier=1.0)
    C = nb.idx.shape[1]
    assert C < int(np.sum(np.asarray(st.nbrs.idx[0]) < st.particles.n))
    zeros = lambda d: {k: jnp.zeros((C,) + v.shape[1:], v.dtype) for k, v in d.items()}
    sim.state = dataclasses.replace(st, nbrs=nb, pair=zeros(st.pair), pair_out=zeros(st.pair_out))
    return C
