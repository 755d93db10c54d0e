"""Engine tests: neighbour lists, pair-state history, periodicity, rollout, grad, vmap,
compile-once, overflow recovery, bad input, NaN reporting, checkpoints.

The JAX engine throughout (``engine="jax"``; tests/test_native.py covers the native
engine's list, checkpoints and float32), except the pair-history test, which runs on both."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from _engines import both_engines, used
from _gradcheck import assert_value_and_grad_matches_fd
from dem_jax import neighbor

D = 1e-3
LAWS = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
SPECIES = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=2857.0)
# how the shear_setup runs record (every 500 steps, these fields): one compiled host chunk
# (per model and list size) serves every such run in this file
REC = dict(every=500, fields=("t", "x", "v", "w", "wall_force"))


def random_pack(n, box, rng, d=D):
    """n non-overlapping-ish random positions in a box (rejection sampling)."""
    pts = []
    while len(pts) < n:
        p = rng.uniform(0.5 * d, np.asarray(box) - 0.5 * d)
        if all(np.linalg.norm(p - q) > 0.9 * d for q in pts):
            pts.append(p)
    return np.array(pts)


def all_pairs_within(x, r, space):
    out = set()
    for i, j in itertools.combinations(range(len(x)), 2):
        d = np.asarray(space.displacement(jnp.asarray(x[i]), jnp.asarray(x[j])))
        if np.linalg.norm(d) < r:
            out.add((i, j))
    return out


def list_pairs(nbrs, N):
    idx = np.asarray(nbrs.idx)
    return {(int(a), int(b)) for a, b in idx.T if a < N}


@pytest.mark.parametrize("kind", ["free", "mono", "periodic", "2d"])
def test_neighbor_list_equals_all_pairs(kind):
    rng = np.random.default_rng(1)
    dim = 2 if kind == "2d" else 3
    box = np.full(dim, 6 * D)
    x = rng.uniform(0, box, (60, dim))
    space = {"free": dj.free, "2d": dj.free, "mono": lambda lo, hi: dj.mono_periodic(lo, hi, 0),
             "periodic": dj.periodic}[kind](tuple(np.zeros(dim)), tuple(box))
    model = dj.Model(space, LAWS, cutoff=1.0 * D, skin=0.2 * D)
    nbrs = neighbor.allocate(model, jnp.asarray(x))
    got = list_pairs(nbrs, len(x))
    want = all_pairs_within(x, 1.2 * D, space)
    assert got == want
    if kind in ("mono", "periodic"):
        # at least one pair only exists through a periodic image
        assert any(abs(x[i, 0] - x[j, 0]) > 1.2 * D for i, j in got)


def test_remap_carries_state_by_key():
    from dem_jax import history
    N = 10
    old = jnp.array([[0, 2, 1, 3, N], [5, 3, 4, 9, N]])
    new = jnp.array([[1, 0, 7, 3, N, N], [4, 5, 8, 9, N, N]])
    state = {"xi": jnp.arange(15.0).reshape(5, 3), "s": jnp.arange(5.0)}
    out = history.remap(old, new, state, N)
    np.testing.assert_array_equal(out["s"], [2.0, 0.0, 0.0, 3.0, 0.0, 0.0])
    np.testing.assert_array_equal(out["xi"][0], [6.0, 7.0, 8.0])
    np.testing.assert_array_equal(out["xi"][2], [0.0, 0.0, 0.0])


def shear_setup(n_regen=None, skin=0.1 * D, capacity_multiplier=1.5, dim=3, engine="jax"):
    """A loose lattice collapsing under gravity: contacts form, slide and persist."""
    rng = np.random.default_rng(3)
    shape = (4, 3, 4)[:dim]
    g = np.stack(np.meshgrid(*[np.arange(k) for k in shape], indexing="ij"), -1).reshape(-1, dim)
    x = (g + 0.5) * 1.02 * D + rng.normal(0, 0.005 * D, g.shape)
    box = np.array(shape) * 1.02 * D + np.array([0, 3 * D, 0])[:dim]
    v = rng.normal(0, 0.02, x.shape)
    P = dj.make_particles(x, radius=rng.uniform(0.45, 0.5, len(x)) * D, density=2500.0, velocity=v)
    return dj.Simulation.create(P, laws=LAWS, species=SPECIES, walls=dj.box_walls(np.zeros(dim), box),
                                dt=1e-6, skin=skin, n_regen=n_regen,
                                capacity_multiplier=capacity_multiplier, engine=engine)


@pytest.mark.slow
@both_engines
def test_trajectory_independent_of_rebuild_frequency(engine):
    a = used(shear_setup(engine=engine), engine)
    b = used(shear_setup(n_regen=1, engine=engine), engine)
    # the collapsing lattice bounces: few grain pairs hold a friction history at a given
    # instant (0 to 2 of them), so it is looked for at the end of every 500 steps
    ra, rb, history = {"x": [], "w": []}, {"x": [], "w": []}, False
    for _ in range(12):
        for sim, rec in ((a, ra), (b, rb)):
            r = sim.run(500, **REC, progress=False)
            for k in rec:
                rec[k].append(r[k][-1])
        history |= bool(np.any(np.abs(np.asarray(a.state.pair["xi"])) > 0))
    assert int(b.state.n_rebuilds) >= 6000 > 10 * int(a.state.n_rebuilds)
    # friction history is carried: same trajectory to round-off
    np.testing.assert_allclose(ra["x"], rb["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ra["w"], rb["w"], rtol=1e-8, atol=1e-8)
    assert history


@pytest.mark.slow
def test_overflow_is_recovered_and_physics_unchanged():
    # no spare capacity: the settling bed gains pairs, the list overflows (near step 3000)
    # and is re-allocated (the JAX engine's list; tests/test_native.py covers the native
    # one). The reference keeps the default spare capacity (1.5) and never overflows; it is
    # the model of the rebuild-frequency test, recorded the same way (REC), so within this
    # file its compiled chunk is reused
    a = shear_setup(engine="jax")
    b = shear_setup(capacity_multiplier=1.0, engine="jax")
    assert b.state.nbrs.idx.shape[1] < a.state.nbrs.idx.shape[1]
    ra = a.run(4000, **REC, progress=False)
    rb = b.run(4000, **REC, progress=False)
    assert a.n_reallocations == 0 and b.n_reallocations >= 1
    np.testing.assert_allclose(ra["x"], rb["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ra["w"], rb["w"], rtol=1e-8, atol=1e-8)


def test_mono_periodic_images_and_wrap():
    L = 4 * D
    space = dj.mono_periodic((0.0, 0.0, 0.0), (L, 4 * D, 4 * D), axis=0)
    # two grains touching only through the X image, approaching each other
    x = np.array([[0.3 * D, 2 * D, 2 * D], [L - 0.75 * D, 2 * D, 2 * D]])
    v = np.array([[-0.1, 0, 0], [0.1, 0, 0]])
    P = dj.make_particles(x, radius=0.5 * D, density=2500.0, velocity=v)
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", None), species=dict(K_n=1e4),
                               dt=1e-6, space=space, gravity=(0, 0, 0), engine="jax")
    r = sim.run(2000, every=100, fields=("x", "v"), progress=False)
    # the pair collided through the boundary (gap 0.05 mm closing at 0.2 m/s): velocities reversed
    assert r["v"][-1][0, 0] > 0.09 and r["v"][-1][1, 0] < -0.09
    # positions always stay inside [0, L) along X
    assert np.all(r["x"][..., 0] >= 0) and np.all(r["x"][..., 0] < L)
    # a grain crossing the boundary is wrapped
    P2 = dj.make_particles(np.array([[L - 0.1 * D, 2 * D, 2 * D]]), radius=0.5 * D, density=2500.0,
                           velocity=np.array([[1.0, 0, 0]]))
    s2 = dj.Simulation.create(P2, laws=dj.InteractionModel("linear", None), species=dict(K_n=1e4),
                              dt=1e-6, space=space, gravity=(0, 0, 0), engine="jax")
    r2 = s2.run(200, every=200, fields=("x",), progress=False)
    np.testing.assert_allclose(r2["x"][-1][0, 0], 0.1 * D, rtol=1e-9)


def small_scene(dim=3):
    """Six grains sliding on the floor of a box and colliding (friction and damping act)."""
    rng = np.random.default_rng(7)
    box = np.array([4 * D, 4 * D, 4 * D])[:dim]
    x = np.array([[1, 0, 1], [1, 0, 2.05], [2, 0, 1], [2.2, 0, 2.6], [3, 0, 1.2], [3, 0, 3]])[:, :dim] * D
    x[:, 1] = 0.45 * D - 9e-10  # resting on the floor (static overlap m g / K_n)
    v = rng.normal(0, 0.2, x.shape)
    v[:, 1] = 0.0
    P = dj.make_particles(x, radius=0.45 * D, density=2500.0, velocity=v)
    walls = dj.box_walls(np.zeros(dim), box)
    space = dj.free(tuple(-D * np.ones(dim)), tuple(box + D))
    model = dj.Model(space, LAWS, n_walls=walls.n, cutoff=0.9 * D, skin=0.2 * D)
    params = dj.make_params(LAWS, 1, walls.n, SPECIES, dt=2e-6, gravity=np.eye(dim)[1] * -9.81, dim=dim)
    return model, params, dj.init_state(model, params, P, walls)


def with_species(params, **kw):
    """The same values for the grains and the walls (broadcast to their tables)."""
    sp = {k: jnp.broadcast_to(v, params.species[k].shape) for k, v in kw.items()}
    wl = {k: jnp.broadcast_to(v, params.walls[k].shape) for k, v in kw.items() if k in params.walls}
    return dataclasses.replace(params, species={**params.species, **sp}, walls={**params.walls, **wl})


@pytest.fixture(scope="module")
def scene_rollout():
    """small_scene's 1000-step rollout (10 frames of 100 steps) as a function of the grains'
    and walls' (K_n, mu, alpha_n), and its value_and_grad, compiled once for this file:
    ``vg(K_n, mu, alpha_n) -> ((observable, final x), (∂/∂K_n, ∂/∂mu, ∂/∂alpha_n))``.
    The observable Σ_i i x_i + 1e-3 Σ v² (SI) weighs every grain's position and speed."""
    model, params, state = small_scene()

    def observable(K_n, mu, alpha_n):
        p = with_species(params, K_n=K_n, mu=mu, alpha_n=alpha_n)
        final, _ = dj.rollout(model, p, state, 10, 100, observe=lambda s: s.t)  # 1000 steps
        P = final.particles
        return jnp.sum(P.x[:, 0] * jnp.arange(1, P.n + 1)) + 1e-3 * jnp.sum(P.v**2), P.x

    vg = jax.value_and_grad(observable, argnums=(0, 1, 2), has_aux=True)
    return vg, jax.jit(vg), [params.species[k][0] for k in ("K_n", "mu", "alpha_n")]


@pytest.mark.slow
def test_grad_through_rollout_matches_finite_differences(scene_rollout):
    # reverse-mode gradient w.r.t. each of (K_n, mu, alpha_n) equals the central difference
    # (f(a + h) − f(a − h)) / 2h, h = 1e-6 a, rtol 1e-4 (the rule of tests/_gradcheck.py);
    # f(a ± h) from the same compiled value_and_grad (one compilation, not two)
    vg_fn, vg, args = scene_rollout
    assert_value_and_grad_matches_fd(vg_fn, args, vg=vg)


@pytest.mark.slow
def test_vmap_over_params_equals_loop_and_grad_commutes(scene_rollout):
    # one batched compilation, vmap(value_and_grad) over K_n, against the file's compiled
    # unbatched value_and_grad called per K_n: the final positions (vmap of the rollout)
    # and the gradients w.r.t. (K_n, mu, alpha_n) (vmap commutes with grad) are equal
    vg_fn, vg, (_, mu, alpha_n) = scene_rollout
    Ks = jnp.array([5e3, 1e4, 2e4])
    (_, xb), gb = jax.jit(jax.vmap(vg_fn, in_axes=(0, None, None)))(Ks, mu, alpha_n)
    looped = [vg(K, mu, alpha_n) for K in Ks]  # compiled once, outside the loop
    xl = jnp.stack([r[0][1] for r in looped])
    np.testing.assert_allclose(xb, xl, rtol=0, atol=1e-13)
    assert not np.allclose(xl[0], xl[2])  # K_n matters: a batch of copies would not pass
    for k in range(3):
        gl = jnp.stack([r[1][k] for r in looped])
        assert float(jnp.min(jnp.abs(gl))) > 0
        np.testing.assert_allclose(gb[k], gl, rtol=1e-9, atol=1e-14)


@pytest.mark.slow
def test_step_compiles_once_per_model():
    model, params, state = small_scene()
    traces = []

    def counted(model, params, state):
        traces.append(1)
        return dj.step(model, params, state)

    f = jax.jit(counted, static_argnames="model")
    s = state
    for _ in range(5):
        s = f(model, params, s)
    p2 = with_species(params, K_n=params.species["K_n"] * 2, mu=params.species["mu"] * 0.5)
    s = f(model, p2, s)
    assert len(traces) == 1
    # the host driver reuses its compiled chunk too (recorded as in the rebuild-frequency
    # test, so within this file that test's chunk serves here)
    from dem_jax.integrate import run_frames
    sim = shear_setup()
    sim.run(500, **REC, progress=False)
    n0 = run_frames._cache_size()
    sim.run(1500, **REC, progress=False)  # another length: same compiled chunk
    sim.run(5000, **REC, progress=False)  # several chunks
    assert run_frames._cache_size() == n0


@pytest.mark.slow
def test_2d_runs_and_spins_about_z():
    sim = shear_setup(dim=2)
    r = sim.run(2000, every=1000, fields=("x", "w"), progress=False)
    assert r["x"].shape[-1] == 2 and r["w"].shape[-1] == 1
    assert np.all(np.isfinite(r["x"])) and np.any(np.abs(r["w"]) > 0)


def test_orientation_is_integrated_only_when_asked():
    P = dj.make_particles(np.array([[0.0, 0.0, 0.0]]), radius=D, density=2500.0,
                          angular_velocity=np.array([[0.0, 0.0, 10.0]]))
    kw = dict(laws=dj.InteractionModel("linear", None), species=dict(K_n=1e2), dt=1e-4,
              gravity=(0, 0, 0), engine="jax")
    sim = dj.Simulation.create(P, orientation=True, **kw)
    r = sim.run(1000, every=1000, fields=("q",), progress=False)
    q = r["q"][-1][0]
    ang = 10.0 * 0.1  # rad about Z
    np.testing.assert_allclose(q, [np.cos(ang / 2), 0, 0, np.sin(ang / 2)], atol=1e-10)
    sim2 = dj.Simulation.create(P, **kw)
    assert sim2.state.particles.q is None


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(radius=-1.0), "radius"),
        (dict(positions=np.array([[np.nan, 0, 0]])), "positions"),
        (dict(density=0.0), "density"),
    ],
)
def test_bad_particles(kwargs, match):
    base = dict(positions=np.zeros((1, 3)), radius=D, density=2500.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        dj.make_particles(**base)


def test_bad_model_and_params():
    with pytest.raises(ValueError, match="tangential"):
        dj.InteractionModel("linear", tangential="sticky")
    with pytest.raises(ValueError, match="normal"):
        dj.InteractionModel("springy")
    P = dj.make_particles(np.zeros((1, 3)), radius=D, density=2500.0)
    with pytest.raises(ValueError, match="dt"):
        dj.Simulation.create(P, species=dict(K_n=1e4, alpha_n=0.1), dt=0.0)
    with pytest.raises(ValueError, match="alpha_n"):
        dj.Simulation.create(P, species=dict(K_n=1e4))
    with pytest.raises(ValueError, match="alpha_n"):
        dj.Simulation.create(P, species=dict(K_n=1e4, alpha_n=1.5))
    with pytest.raises(ValueError, match="mu"):
        dj.Simulation.create(P, laws=LAWS, species=dict(K_n=1e4, alpha_n=0.1, K_t=1.0))
    with pytest.raises(ValueError, match="unknown parameter"):
        dj.Simulation.create(P, species=dict(K_n=1e4, alpha_n=0.1, K_nn=3.0))
    with pytest.raises(ValueError, match="multiple"):
        dj.Simulation.create(P, species=dict(K_n=1e4, alpha_n=0.1), dt=1e-6).run(10, every=3)


def test_large_dt_warns():
    P = dj.make_particles(np.zeros((2, 3)) + [[0, 0, 0], [3 * D, 0, 0]], radius=D, density=2500.0)
    with pytest.warns(RuntimeWarning, match="contact duration"):
        dj.Simulation.create(P, species=dict(K_n=1e4, alpha_n=0.1), dt=1e-3)


def test_default_dt_fraction_by_law():
    """Defaults from benchmarks/time_to_accuracy.py: 5 % of Δt_c for linear contacts, 2 % of
    the Hertz impact duration (1e-3 accuracy with margin in both)."""
    P = dj.make_particles(np.zeros((2, 3)) + [[0, 0, 0], [3 * D, 0, 0]], radius=D, density=2500.0)
    lin = dj.Simulation.create(P, species=dict(K_n=1e4, alpha_n=0.1))
    dt_c = dj.critical_time_step(lin.model.laws, lin.params, P)
    assert float(lin.params.dt) == pytest.approx(0.05 * dt_c, rel=1e-12)
    hz = dj.Simulation.create(P, laws=dj.InteractionModel("hertz", None),
                              species=dict(E=1e8, nu=0.3))
    dt_h = dj.critical_time_step(hz.model.laws, hz.params, P)
    assert float(hz.params.dt) == pytest.approx(0.02 * dt_h, rel=1e-12)
    custom = dj.Simulation.create(P, laws=dj.InteractionModel("hertz", None),
                                  species=dict(E=1e8, nu=0.3), dt_fraction=0.05)
    assert float(custom.params.dt) == pytest.approx(0.05 * dt_h, rel=1e-12)


def test_nan_is_reported_with_step_and_particles():
    x = np.array([[0.0, 0, 0], [0.5 * D, 0, 0], [5 * D, 0, 0]])
    P = dj.make_particles(x, radius=0.5 * D, density=2500.0)
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", None), species=dict(K_n=1e4),
                               dt=1e-6, gravity=(0, 0, 0), max_overlap=None, engine="jax")
    # inject a NaN velocity into particle 2 to emulate a blow-up
    v = sim.state.particles.v.at[2, 0].set(jnp.nan)
    sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(sim.state.particles, v=v))
    with pytest.raises(FloatingPointError, match=r"step 0 \(particles \[2\]"):
        sim.run(100, every=50, progress=False)


@pytest.mark.slow
def test_checkpoint_resume_is_bit_identical(tmp_path):
    # all runs recorded as REC: the file's compiled chunk serves them all
    a = shear_setup()
    a.run(1000, **REC, progress=False)
    a.save(tmp_path / "ck.h5")
    ra = a.run(1000, **REC, progress=False)
    b = shear_setup()
    b.run(1000, **REC, progress=False)  # same structure (and capacity) as a at save time
    b.load(tmp_path / "ck.h5")
    rb = b.run(1000, **REC, progress=False)
    for f in ("t", "x", "v", "w"):
        np.testing.assert_array_equal(ra[f], rb[f])


def test_hdf5_output_is_written_per_frame(tmp_path):
    sim = shear_setup()
    sim.run(2000, **REC, progress=False, output=tmp_path / "t.h5")  # the file's chunk
    tr = dj.io.read_trajectory(tmp_path / "t.h5")
    assert tr["frames"]["x"].shape == (4, 48, 3) and tr["frames"]["wall_force"].shape[0] == 4
    assert tr["static"]["radius"].shape == (48,)
    np.testing.assert_allclose(tr["frames"]["t"], np.arange(1, 5) * 500 * 1e-6)


@pytest.mark.slow
def test_float32_runs_keep_float32():
    with jax.enable_x64(False):
        sim = shear_setup()
        r = sim.run(200, every=100, fields=("t", "x", "v", "wall_force"), progress=False)
        leaves = jax.tree_util.tree_leaves(sim.state)
        floats = [l.dtype for l in leaves if jnp.issubdtype(l.dtype, jnp.floating)]
        assert floats and all(d == jnp.float32 for d in floats)
        assert r["x"].dtype == np.float32 and np.all(np.isfinite(r["x"]))
        np.testing.assert_allclose(r["t"][-1], 200e-6, rtol=1e-6)


def _n_eqns(jaxpr):
    """Number of equations in a jaxpr, sub-jaxprs (scan, cond, pjit) included."""
    n = 0
    for e in jaxpr.eqns:
        n += 1
        for v in e.params.values():
            for u in (v if isinstance(v, (tuple, list)) else (v,)):
                inner = getattr(u, "jaxpr", u)
                if hasattr(inner, "eqns"):
                    n += _n_eqns(inner)
    return n


def test_unused_physics_is_absent_from_the_trace():
    """Each law slot adds equations only when switched on; no pair state for stateless laws."""
    P = dj.make_particles(np.array([[0.0, 0, 0], [0.9 * D, 0, 0]]), radius=0.5 * D, density=2500.0)
    sizes = {}
    variants = {
        "bare": dj.InteractionModel("linear", None),
        "damped": dj.InteractionModel("linear", dj.Damping()),
        "friction": dj.InteractionModel("linear", dj.Damping(), tangential="coulomb"),
        "rolling": dj.InteractionModel("linear", dj.Damping(), tangential="coulomb", rolling="rolling"),
    }
    for name, laws in variants.items():
        sim = dj.Simulation.create(P, laws=laws, species=dict(SPECIES, mu_roll=0.1, K_roll=1.0),
                                   dt=1e-6, gravity=(0, 0, 0))
        assert sim.state.pair == {} and sim.state.particles.q is None
        jaxpr = jax.make_jaxpr(lambda p, s: dj.step(sim.model, p, s))(sim.params, sim.state)
        sizes[name] = _n_eqns(jaxpr.jaxpr)
    assert sizes["bare"] < sizes["damped"] < sizes["friction"] < sizes["rolling"]


def test_coincident_centres_are_refused_at_set_up():
    x = np.array([[0.0, 0.0, 0.0], [2e-3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    P = dj.make_particles(x, 5e-4, density=2500.0)
    with pytest.raises(ValueError, match=r"coincident centres.*\[\[0, 2\]\]"):
        dj.Simulation.create(P, dj.InteractionModel(), dict(K_n=1e3, alpha_n=0.1))
