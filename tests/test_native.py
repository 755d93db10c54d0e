"""Native engine (dem_jax/native): same results as the JAX engine, fallbacks, recovery."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import native

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")


def _scene(laws, n=48, seed=0, periodic=False, species2=False, moving_lid=True, skin=0.2e-3,
           engine="jax", dtype=None, capacity_multiplier=1.5, cohesion=None):
    """Grains on a loose lattice in a box (five planes, the lid moving down), random
    velocities, one blocked grain; optional periodic X axis and two species."""
    rng = np.random.default_rng(seed)
    d = 1e-3
    side = int(np.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x = (g + 0.5) * 1.05 * d + rng.uniform(-0.02, 0.02, (n, 3)) * d
    R = d / 2 * rng.uniform(0.9, 1.1, n)
    species = (np.arange(n) % 2) if species2 else None
    P = dj.make_particles(x, R, density=2500.0, species=species, dtype=dtype)
    P = dataclasses.replace(P, v=jnp.asarray(rng.normal(0, 0.05, (n, 3)), P.x.dtype),
                            w=jnp.asarray(rng.normal(0, 20.0, (n, 3)), P.x.dtype),
                            blocked=P.blocked.at[0].set(True))
    L = side * 1.05 * d
    lo, hi = np.array([0.0, 0, 0]), np.array([L, L + 0.3 * d, L])
    walls = dj.box_walls(lo, hi, open_top=False)
    if periodic:  # floor, lid and the Z walls; X is periodic
        walls = dj.plane_walls([[0, lo[1], 0], [0, hi[1], 0], [0, 0, lo[2]], [0, 0, hi[2]]],
                               [[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    if moving_lid:
        top = int(np.argmin(np.asarray(walls.normal)[:, 1]))
        walls = dj.drivers.drive(walls, top, y=dj.drivers.velocity(-0.05))
    sp = dict(K_n=[1e4, 2e4] if species2 else 1e4, alpha_n=0.2, mu=[0.5, 0.3] if species2 else 0.5,
              K_t=[3e3, 5e3] if species2 else 3e3, E=[1e8, 2e8] if species2 else 1e8,
              nu=0.3, mu_roll=0.01, K_roll=1e-4)
    if laws.tangential == "coulomb":  # K_t is a viscosity [N s/m] here: K_t dt/m << 1
        sp["K_t"] = [0.5, 0.3] if species2 else 0.5
    sp.update(cohesion or {})
    sp = {k: v for k, v in sp.items() if k in laws.required_params() or k in ("E", "nu")
          and laws.normal == "hertz"}
    wK_t = 0.5 if laws.tangential == "coulomb" else 3e3
    wp = {k: v for k, v in dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=wK_t, E=1e8, nu=0.3,
                                mu_roll=0.01, K_roll=1e-4).items()
          if k in laws.required_params(walls=True) or k in ("E", "nu") and laws.normal == "hertz"}
    space = dj.Space(3, (0.0, -d, -d), (L, L + 2 * d, L + d), (True, False, False)) if periodic \
        else None
    return dj.Simulation.create(P, laws=laws, species=sp, walls=walls, wall_params=wp,
                                dt=2e-7, skin=skin, space=space, engine=engine,
                                capacity_multiplier=capacity_multiplier)


def _keyed(s, name="xi"):
    idx = np.asarray(s.nbrs.idx)
    N = s.particles.n
    v = np.asarray(s.pair[name])
    return {(int(i), int(j)): v[c] for c, (i, j) in enumerate(idx.T) if i < N}


def _compare(a, b, rtol=1e-9):
    Pa, Pb = a.state.particles, b.state.particles
    for f in ("x", "v", "w", "a"):
        A, B = np.asarray(getattr(Pa, f)), np.asarray(getattr(Pb, f))
        scale = np.max(np.abs(A)) + 1e-30
        assert np.max(np.abs(A - B)) <= rtol * scale, f
    for f in ("wall_force", "wall_torque"):
        A, B = np.asarray(getattr(a.state, f)), np.asarray(getattr(b.state, f))
        assert np.max(np.abs(A - B)) <= rtol * (np.max(np.abs(A)) + 1e-30), f
    np.testing.assert_allclose(np.asarray(a.state.walls.point), np.asarray(b.state.walls.point),
                               rtol=0, atol=1e-15)
    for f in ("step", "since_rebuild", "n_rebuilds", "bad_step"):
        assert int(getattr(a.state, f)) == int(getattr(b.state, f)), f
    assert float(a.state.t) == float(b.state.t)
    if "xi" in a.state.pair:
        ka, kb = _keyed(a.state), _keyed(b.state)
        assert set(ka) == set(kb)
        big = max(np.max(np.abs(v)) for v in ka.values()) + 1e-30
        assert max(np.max(np.abs(ka[k] - kb[k])) for k in ka) <= rtol * big
        wa, wb = np.asarray(a.state.wall_pair["xi"]), np.asarray(b.state.wall_pair["xi"])
        assert np.max(np.abs(wa - wb)) <= rtol * (np.max(np.abs(wa)) + 1e-30)
    # pair outputs by key (contact forces)
    Fa = dict(zip(map(tuple, np.asarray(a.state.nbrs.idx).T.tolist()), np.asarray(a.state.pair_out["F_n"])))
    Fb = dict(zip(map(tuple, np.asarray(b.state.nbrs.idx).T.tolist()), np.asarray(b.state.pair_out["F_n"])))
    N = Pa.n
    big = max(abs(v) for v in Fa.values()) + 1e-30
    for k, v in Fa.items():
        if k[0] < N:
            assert abs(v - Fb[k]) <= rtol * big


LAWS = [
    dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider"),
    dj.InteractionModel("linear", dj.Damping(allow_attractive=True), tangential="coulomb"),
    dj.InteractionModel("linear", None, tangential=None),
    dj.InteractionModel("hertz", dj.Damping(), tangential="spring_slider"),
    dj.InteractionModel("hertz", dj.Damping(allow_attractive=True), tangential=None),
    dj.InteractionModel("hertz", None, tangential="coulomb"),
]


@pytest.mark.parametrize("laws", LAWS, ids=lambda m: f"{m.normal}-{m.damping}-{m.tangential}")
def test_native_matches_jax(laws):
    a, b = _scene(laws, engine="jax"), _scene(laws, engine="native")
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    a.run(600, every=200, progress=False)
    b.run(600, every=200, progress=False)
    assert int(b.state.n_rebuilds) >= 1  # the list was rebuilt inside the native run
    _compare(a, b)


def test_native_periodic_two_species():
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    a = _scene(laws, periodic=True, species2=True, seed=3, engine="jax")
    b = _scene(laws, periodic=True, species2=True, seed=3, engine="native")
    a.run(600, every=300, progress=False)
    b.run(600, every=300, progress=False)
    _compare(a, b)


# bonds that form before contact (D_form > 0), break beyond D_rupt and re-form; two species
# mix f0 (mean) and V_b
COHESIVE = [
    ("uniform", dict(f0=[2e-3, 1e-3], D_form=2e-5, D_rupt=6e-5)),
    ("affine", dict(f0=[2e-3, 1e-3], D_form=0.0, D_rupt=8e-5)),
    ("capillary", dict(theta=0.3, gamma=0.072, D_form=1e-5, V_b=[2e-12, 1e-12])),
]


@pytest.mark.parametrize("law,params", COHESIVE, ids=[c[0] for c in COHESIVE])
def test_native_cohesion_matches_jax(law, params):
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider", cohesion=law)
    kw = dict(species2=True, seed=1, cohesion=params)
    a, b = _scene(laws, engine="jax", **kw), _scene(laws, engine="native", **kw)
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    seen = []
    for _ in range(4):
        a.run(200, every=200, progress=False)
        b.run(200, every=200, progress=False)
        _compare(a, b)
        for name in ("bonded", "V") if law == "capillary" else ("bonded",):
            ka, kb = _keyed(a.state, name), _keyed(b.state, name)
            assert set(ka) == set(kb)
            big = max(abs(float(v)) for v in ka.values()) + 1e-30
            assert max(abs(float(ka[k] - kb[k])) for k in ka) <= 1e-9 * big, name
        bonded = {k for k, v in _keyed(b.state, "bonded").items() if v > 0}
        seen.append(bonded)
        # some bonds act across a gap (D_n > 0): the stretched bridges the kernel must keep
        x, R = np.asarray(b.state.particles.x), np.asarray(b.state.particles.radius)
        gaps = [np.linalg.norm(x[i] - x[j]) - R[i] - R[j] for i, j in bonded]
    assert int(b.state.n_rebuilds) >= 1
    assert all(seen) and any(seen[k] - seen[k + 1] for k in range(3))  # bonds broke
    assert max(gaps) > 0


def test_native_overflow_recovered():
    """A list allocated for a dilute configuration overflows at the first rebuild: the chunk
    is redone with a larger list, as with the JAX engine, and nothing is lost."""
    from _engines import with_dilute_list
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    out = []
    for engine in ("jax", "native"):
        s = _scene(laws, engine=engine)
        C = with_dilute_list(s)
        s.run(400, every=200, progress=False)
        assert s.n_reallocations >= 1 and s.state.nbrs.idx.shape[1] > C
        out.append(s)
    _compare(*out)


def test_native_checkpoint_resume_bit_identical(tmp_path):
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    s = _scene(laws, engine="native")
    s.run(200, every=100, progress=False)
    s.save(tmp_path / "c.h5")
    s.run(200, every=100, progress=False)
    x1 = np.asarray(s.state.particles.x)
    r = _scene(laws, engine="native").load(tmp_path / "c.h5")
    r.run(200, every=100, progress=False)
    assert np.array_equal(np.asarray(r.state.particles.x), x1)


def test_native_float32_close_to_float64():
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    a = _scene(laws, engine="native")
    b = _scene(laws, engine="native", dtype=jnp.float32)
    a.run(300, every=300, progress=False)
    b.run(300, every=300, progress=False)
    xa, xb = np.asarray(a.state.particles.x), np.asarray(b.state.particles.x, float)
    assert np.max(np.abs(xa - xb)) < 1e-3 * 1e-3  # 0.1 % of a diameter


def test_native_reports_non_finite():
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    s = _scene(laws, engine="native")
    P = s.state.particles
    s.state = dataclasses.replace(s.state, particles=dataclasses.replace(
        P, v=P.v.at[5, 1].set(jnp.nan)))
    with pytest.raises(FloatingPointError, match="step 0"):
        s.run(100, every=100, progress=False)


def test_engine_choice_and_fallback():
    sim = _scene(dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider",
                                     rolling="rolling"), engine="auto")
    assert sim.engine_used() == "jax"  # rolling is JAX-only
    assert "rolling" in native.unsupported(sim.model, sim.state)
    sim.engine = "native"
    with pytest.raises(ValueError, match="rolling"):
        sim.run(10, progress=False)
    with pytest.raises(ValueError, match="engine must be one of"):
        sim.engine = "fast"
    dry = _scene(dj.InteractionModel("linear", dj.Damping()), engine="auto")
    assert dry.engine_used() == "native"
    dry.engine = "jax"
    assert dry.engine_used() == "jax"


def test_interface_table_header_and_kernel_agree():
    """One declaration (native/interface.py) makes the C++ header and the call; the kernel
    reports the table it was built from and refuses buffers that do not fit it."""
    import ctypes

    import jax
    from dem_jax.native import interface
    h = interface.header()
    for k, f in enumerate(interface.INPUTS):
        assert f"IN_{f.name.upper()}" in h
    assert f"#define DJ_IO_SIGNATURE \"{interface.signature()}\"" in h
    lib = native.load()
    fn = lib.DemJaxNativeInterface
    fn.restype = ctypes.c_char_p
    assert fn().decode() == interface.signature()

    class Stale:  # a library built from another table is refused at load
        @staticmethod
        def DemJaxNativeInterface():
            return b"0123456789abcdef"
    Stale.DemJaxNativeInterface.restype = None
    with pytest.raises(native.NativeUnavailable, match="rebuild"):
        native.check_interface(Stale)

    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    s = _scene(laws, n=8, engine="native")
    captured = {}
    real_call = native.call_kernel

    def spy(ins, attrs, dims, real):
        captured.update(ins=ins, attrs=attrs, dims=dims, real=real)
        return real_call(ins, attrs, dims, real)
    native.call_kernel = spy
    try:
        native.steps(s.model, s.params, s.state, 1)
    finally:
        native.call_kernel = real_call
    ins, attrs, dims, real = (captured[k] for k in ("ins", "attrs", "dims", "real"))
    # the Python side refuses a missing or misshapen field by name
    with pytest.raises(ValueError, match="missing \\['bond'\\]"):
        native.call_kernel({k: v for k, v in ins.items() if k != "bond"}, attrs, dims, real)
    with pytest.raises(ValueError, match="'radius'"):
        native.call_kernel(dict(ins, radius=ins["radius"][:-1]), attrs, dims, real)
    # the kernel itself refuses buffers in another order (v swapped with radius: same
    # count, other sizes) and an unknown attribute
    names = [f.name for f in interface.INPUTS]
    args = [ins[n] for n in names]
    a, b = names.index("v"), names.index("radius")
    args[a], args[b] = args[b], args[a]
    res = [jax.ShapeDtypeStruct(interface.shape(f, dims), real if f.kind == "T" else jnp.int32)
           for f in interface.OUTPUTS]
    call = jax.ffi.ffi_call(native._TARGET, res)
    with pytest.raises(Exception, match="input '.*' has the wrong dtype or size"):
        jax.block_until_ready(call(*args, **{k: np.int64(v) for k, v in attrs.items()}))
    with pytest.raises(Exception, match="unknown attributes"):
        jax.block_until_ready(call(*[ins[n] for n in names], extra=np.int64(0),
                                   **{k: np.int64(v) for k, v in attrs.items()}))
