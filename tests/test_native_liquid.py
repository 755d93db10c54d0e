"""Native engine with liquid models (RAY, RES+, RES0): the contract of test_contract for
wet scenes. engine: native against jax.

* one step, stage by stage, field by field (float64 1e-7, float32 1e-3 of each field's
  scale), on a wet sheared bed whose state makes every event happen in that step: bridges
  break (beyond rupture) and form (at contact), a bonded pair leaves the list at the rebuild
  (its liquid released), reserves feed RES+ formations, RAY redistributes at the rebuild;
* whole runs (float64, 1e-9 relative) where bridges break and re-form and the list is
  rebuilt; the native engine conserves the liquid (bridges + reserves) to rounding;
* a small wet box with a lid driven at constant velocity (the shear-box walls are not
  native on this branch), float64, 1e-9 relative.
"""

import copy
import dataclasses
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import integrate as I
from dem_jax import liquid, native

sys.path.insert(0, os.path.dirname(__file__))
from test_contract import _by_key, _close  # noqa: E402
from test_liquid import LAWS, SP, lattice  # noqa: E402

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")

DTYPES = {"float64": jnp.float64, "float32": jnp.float32}
TOL_STEP = {"float64": 1e-7, "float32": 1e-3}


_BED = {}


def bed(model, dtype="float64", n_regen=None, engine="jax", every=None):
    """test_liquid's wet bed (108 grains, w = 1 %) sheared between a fixed rough base and a
    rough top layer moving along the periodic X axis, in the grains' precision ``dtype``;
    list capacity large enough that no engine re-allocates (a host re-allocation is not a
    rebuild: RAY would not redistribute there). Built once per dtype (the initial bridges do
    not depend on the model); each call gets its own copy with this liquid model."""
    if dtype not in _BED:
        _BED[dtype] = _make_bed(dtype)
    sim = copy.copy(_BED[dtype])
    sim.model = dataclasses.replace(sim.model, liquid=dj.Liquid(model, every=every),
                                    n_regen=n_regen)
    sim.engine = engine
    return sim


def _make_bed(dtype):
    x, R = lattice(n=(6, 6, 3), jitter=3e-5, seed=3, rmin=0.45e-3, rmax=0.5e-3)
    y = x[:, 1]
    base, top = y < 1e-3, y > 5e-3
    v = np.zeros_like(x)
    v[top, 0] = 0.3
    P = dj.make_particles(x, R, density=2500.0, blocked=base | top, velocity=v,
                          dtype=DTYPES[dtype])
    space = dj.mono_periodic((0, -2e-3, -1e-3), (6e-3, 8e-3, 4e-3), axis=0)
    walls = dj.plane_walls([[0, 0, 0], [0, 0, 3e-3]], [[0, 0, 1], [0, 0, -1]])
    return dj.Simulation.create(P, LAWS, SP, walls=walls, space=space,
                                liquid=dj.Liquid("RES+"), water_content=0.01,
                                capacity_multiplier=3.0)


# --- one step, stage by stage --------------------------------------------------------------


def _setup(model, dtype, every=None):
    """(model, params, state) of the bed with a random wet pair state: bonds on 60 % of the
    listed pairs (some beyond rupture), volumes 2–6e-12 m³, weights in (0.5, 1), random
    reserves, and one extra bonded pair of distant grains that the (forced) rebuild drops."""
    sim = bed(model, dtype, n_regen=1, every=every)
    st = sim.state
    rdt = st.particles.x.dtype
    N = st.particles.n
    idx = np.asarray(st.nbrs.idx).copy()
    C = idx.shape[1]
    valid = idx[0] < N
    free = np.nonzero(~valid)[0]
    idx[:, free[0]] = (0, N - 1)  # far apart: dropped from the rebuilt list
    valid[free[0]] = True
    rng = np.random.default_rng(11)
    bonded = np.where(valid, rng.uniform(size=C) < 0.6, False)
    bonded[free[0]] = True
    pair = dict(bonded=np.where(bonded, 1.0, 0.0),
                V=np.where(bonded, rng.uniform(2e-12, 6e-12, C), 0.0),
                weight=np.where(valid, rng.uniform(0.5, 1.0, C), 0.0))
    pair = {k: jnp.asarray(v, rdt) for k, v in pair.items()}
    P = st.particles
    P = dataclasses.replace(P, a=jnp.asarray(rng.normal(0, 5.0, (N, 3)), rdt))
    lq = dict(st.liquid, reserve=jnp.asarray(rng.uniform(0, 2e-12, N), rdt))
    nbrs = dataclasses.replace(st.nbrs, idx=jnp.asarray(idx, st.nbrs.idx.dtype))
    state = dataclasses.replace(st, particles=P, pair=pair, liquid=lq, nbrs=nbrs)
    return sim.model, sim.params, state


def _jax_stages(model, params, state):
    """One step by the JAX engine's stages, with the liquid exchange (integrate.step)."""
    d = I.drift(model, params, state)
    lst = I.update_list(model, params, state, d)
    k = I.kinematics(model, params, state.particles, d.x, d.v, d.w, lst.nbrs, d.walls,
                     I.predictor_acceleration(model, state))
    st = dataclasses.replace(state, nbrs=lst.nbrs, pair=lst.pair, walls=d.walls)
    geo = I.pair_geometry(model, params, st, k)
    lw = I.pair_laws(model, params, st, geo, lst.pair)
    sp = I.scatter(model, params, st, k, geo, lw)
    sw = I.wall_contacts(model, params, st, k, sp)
    kk = I.kick(model, params, st, k, sw, I.bodies(model, params, st, d, sw))
    pair, lq = I._liquid_exchange(model, state, d, lst, lw.pair)
    return dict(
        drift=dict(x=d.x),
        update_list=dict(idx=lst.nbrs.idx, rebuilt=lst.rebuilt, before=lst.pair["bonded"],
                         law=lw.pair["bonded"]),
        pair_geometry=dict(D_n=geo.g["D_n"], n=geo.g["n"]),
        pair_laws=dict(F_n=lw.out["F_n"], force=lw.out["force"]),
        scatter=dict(F=sp.F),
        wall_contacts=dict(F=sw.F, wall_force=sw.wall_force),
        kick=dict(a=kk.a, v=kk.v),
        liquid=dict(bonded=pair["bonded"], V=pair["V"], weight=pair["weight"],
                    reserve=lq["reserve"]),
    )


_jax_stages_jit = jax.jit(_jax_stages, static_argnums=0)


def _native_stages(model, params, state):
    new, pr = native.steps(model, params, state, 1, probe=True)
    return dict(
        drift=dict(x=new.particles.x),
        update_list=dict(idx=new.nbrs.idx, rebuilt=new.n_rebuilds - state.n_rebuilds),
        pair_geometry=dict(D_n=pr["D_n"], n=pr["n"]),
        pair_laws=dict(F_n=new.pair_out["F_n"], force=new.pair_out["force"]),
        scatter=dict(F=pr["pair_sum"][:, :3]),
        wall_contacts=dict(F=pr["total_sum"][:, :3], wall_force=new.wall_force),
        kick=dict(a=new.particles.a, v=new.particles.v),
        liquid=dict(bonded=new.pair["bonded"], V=new.pair["V"], weight=new.pair["weight"],
                    reserve=new.liquid["reserve"]),
    )


# (model, dtype, RAY period): RAY redistributes at the rebuild (None) or by its period (1)
STAGE_CASES = [("RAY", "float64", None), ("RES+", "float64", None), ("RES0", "float64", None),
               ("RAY", "float32", 1), ("RES+", "float32", None)]


@pytest.mark.parametrize("model,dtype,every", STAGE_CASES,
                         ids=[f"{m}-{d}" for m, d, _ in STAGE_CASES])
def test_stage_native_vs_jax(model, dtype, every):
    """engine: native against jax, one step, every stage field by field (pair fields by key):
    ruptures, formations, a dropped bridge and (RAY) the redistribution in the same step."""
    mdl, params, state = _setup(model, dtype, every)
    assert native.unsupported(mdl, state) is None
    ref = jax.device_get(_jax_stages_jit(mdl, params, state))
    nat = jax.device_get(_native_stages(mdl, params, state))
    N = state.particles.n
    tol = TOL_STEP[dtype]
    ul = ref["update_list"]
    A = _by_key(nat["update_list"]["idx"], np.zeros(nat["update_list"]["idx"].shape[1]), N)
    assert set(A) == set(_by_key(ul["idx"], np.zeros(ul["idx"].shape[1]), N)), \
        "update_list: pair sets differ"
    assert int(nat["update_list"]["rebuilt"]) == int(ul["rebuilt"]) == 1
    assert (0, N - 1) not in A  # the distant bridge was dropped
    # the step has every event: ruptures and formations by the law
    before, law = np.asarray(ul["before"]) > 0, np.asarray(ul["law"]) > 0
    assert np.sum(before & ~law) >= 3 and np.sum(~before & law) >= 3
    keys = sorted(_by_key(ul["idx"], np.zeros(ul["idx"].shape[1]), N))
    for stage in ("pair_geometry", "pair_laws", "liquid"):
        for f, rv in ref[stage].items():
            if f == "reserve":
                continue
            a = _by_key(nat["update_list"]["idx"], nat[stage][f], N)
            b = _by_key(ul["idx"], rv, N)
            if f == "bonded":
                assert all(a[k] == b[k] for k in keys), f"{stage}.{f}"
            else:
                _close(f"{stage}.{f}", [a[k] for k in keys], [b[k] for k in keys], tol)
    for stage in ("drift", "scatter", "wall_contacts", "kick"):
        for f, rv in ref[stage].items():
            _close(f"{stage}.{f}", nat[stage][f], rv, tol)
    res_ref = np.asarray(ref["liquid"]["reserve"], float)
    res_nat = np.asarray(nat["liquid"]["reserve"], float)
    _close("liquid.reserve", res_nat, res_ref, tol)
    if model == "RAY":  # everything went into the bridges
        assert np.all(res_ref == 0) and np.all(res_nat == 0)
    else:
        assert np.any(res_ref > 0)


# --- whole runs -----------------------------------------------------------------------------


def _bridges(sim):
    return {k for k, v in _by_key(sim.state.nbrs.idx, sim.state.pair["bonded"],
                                  sim.state.particles.n).items() if v > 0}


def _compare(a, b, tol):
    Pa, Pb = a.state.particles, b.state.particles
    for f in ("x", "v", "a"):
        _close(f, getattr(Pb, f), getattr(Pa, f), tol)
    _close("wall_force", b.state.wall_force, a.state.wall_force, tol)
    for f in ("step", "n_rebuilds"):
        assert int(getattr(a.state, f)) == int(getattr(b.state, f)), f
    N = Pa.n
    for name in ("bonded", "V", "weight"):
        A = _by_key(a.state.nbrs.idx, a.state.pair[name], N)
        B = _by_key(b.state.nbrs.idx, b.state.pair[name], N)
        assert set(A) == set(B)
        keys = sorted(A)
        if name == "bonded":
            assert sum(A[k] != B[k] for k in keys) <= (0 if tol < 1e-6 else 1), name
        else:
            _close(name, [B[k] for k in keys], [A[k] for k in keys], tol)
    _close("reserve", b.state.liquid["reserve"], a.state.liquid["reserve"], tol)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["RES+", "RAY"])
def test_run_native_vs_jax_float64(model):
    """engine: native against jax, 900 steps in three chunks: bridges break and re-form, the
    list is rebuilt; 1e-9 relative. The native engine conserves the liquid at every frame."""
    a = bed(model, engine="jax")
    b = bed(model, engine="native")  # the same initial state
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    V = b.liquid_volume
    seen = [_bridges(b)]
    res_max = 0.0
    for _ in range(3):
        a.run(300, every=300, progress=False)
        r = b.run(300, every=10, fields=("liquid_total", "reserve"), progress=False)
        np.testing.assert_allclose(r["liquid_total"], V, rtol=1e-13)
        res_max = max(res_max, float(np.max(r["reserve"].sum(1))))
        _compare(a, b, 1e-9)
        seen.append(_bridges(b))
    assert a.n_reallocations == b.n_reallocations == 0
    assert int(b.state.n_rebuilds) >= 10
    assert any(seen[k] - seen[k + 1] for k in range(3))  # bridges broke
    assert any(seen[k + 1] - seen[k] for k in range(3))  # and formed
    if model == "RES+":
        assert res_max > 0  # liquid went through the reserves


def test_native_conserves_liquid_float32():
    """engine: native; float32 RES+ run: bridges + reserves stay V_l to float32 rounding."""
    b = bed("RES+", "float32", engine="native")
    V = b.liquid_volume
    r = b.run(600, every=20, fields=("liquid_total", "pair_bonded"), progress=False)
    np.testing.assert_allclose(r["liquid_total"], V, rtol=1e-5)
    nb = (r["pair_bonded"] > 0).sum(1)
    assert nb.min() < nb[0]  # bridges broke


def wet_box(dtype, engine):
    """80 wet grains (w = 0.5 %, RES+) in a box of six plane walls, the lid driven down at
    2 cm/s (shear-box walls are not native on this branch)."""
    x, R = lattice(n=(4, 5, 4), jitter=4e-5, seed=5, rmin=0.44e-3, rmax=0.5e-3)
    P = dj.make_particles(x, R, density=2500.0, dtype=DTYPES[dtype])
    lo, hi = x.min(0) - 0.5e-3, x.max(0) + 0.5e-3
    walls = dj.box_walls(lo, hi, open_top=False)
    top = int(np.argmin(np.asarray(walls.normal)[:, 1]))
    walls = dj.drivers.drive(walls, top, y=dj.drivers.velocity(-0.02))
    return dj.Simulation.create(P, LAWS, SP, walls=walls, wall_params=dict(
        K_n=1e3, alpha_n=0.3, mu=0.3, K_t=1e-3), liquid=dj.Liquid("RES+"),
        water_content=0.005, capacity_multiplier=3.0, engine=engine)


@pytest.mark.slow
def test_wet_box_native_vs_jax_float64():
    """engine: native against jax, a lid moving at constant velocity, 600 steps in two
    chunks, 1e-9 relative (in float32 the accelerations of this stiff compressed box differ
    by 2e-3 of their scale after 600 steps: float32 rounding grows along the run)."""
    a = wet_box("float64", "jax")
    b = copy.copy(a)
    b.engine = "native"
    assert b.engine_used() == "native"
    for _ in range(2):
        a.run(300, every=300, progress=False)
        b.run(300, every=300, progress=False)
        _compare(a, b, 1e-9)
    assert np.any(np.asarray(b.state.wall_force) != 0)
    assert int(b.state.n_rebuilds) >= 1
    assert float(liquid.total(b.state)) == pytest.approx(b.liquid_volume, rel=1e-13)
