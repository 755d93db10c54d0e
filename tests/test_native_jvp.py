"""Forward mode through the native engine (dem_jax/native: jax.custom_jvp on the kernel call,
the kernel on dual numbers). engine: native against jax — ``jax.jvp`` / ``jax.jacfwd`` of a
native rollout against the same of the JAX-engine rollout, float64, 1e-9 relative:

* a dry box (linear contacts, damping, Coulomb friction, five walls and a lid driven down),
  300 steps with list rebuilds; four directions in one dual run (jacfwd): K_n, μ, K_t of
  the grains, and a direction in the initial positions and velocities together;
* a wet box (Soulié capillary bridges of volume V_b, spring-slider friction), 300 steps in
  which bridges form: one direction (jvp) in γ, the liquid's surface tension;
* the primal of the dual run equals the plain native run; float32 grains are refused with a
  message that names the remedy.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _gradcheck import assert_jacobian_matches_fd

import dem_jax as dj
from dem_jax import integrate as I
from dem_jax import native

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")

N_FRAMES, EVERY = 3, 100  # 300 steps


def _box(laws, sp, n=27, seed=0, dtype=None, d=1e-3):
    """n grains on a jittered lattice in a closed box whose lid moves down at 5 cm/s,
    random velocities and spins, gravity; dt = 2e-7 s."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x = (g + 0.5) * 1.02 * d + rng.uniform(-0.02, 0.02, (n, 3)) * d
    R = d / 2 * rng.uniform(0.9, 1.1, n)
    P = dj.make_particles(x, R, density=2500.0, dtype=dtype)
    P = dataclasses.replace(P, v=jnp.asarray(rng.normal(0, 0.05, (n, 3)), P.x.dtype),
                            w=jnp.asarray(rng.normal(0, 20.0, (n, 3)), P.x.dtype))
    L = side * 1.02 * d
    walls = dj.box_walls((0.0, 0.0, 0.0), (L, L + 0.2 * d, L), open_top=False)
    top = int(np.argmin(np.asarray(walls.normal)[:, 1]))
    walls = dj.drivers.drive(walls, top, y=dj.drivers.velocity(-0.05))
    wp = {k: v for k, v in dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=sp["K_t"]).items()
          if k in laws.required_params(walls=True)}
    return dj.Simulation.create(P, laws=laws, species=sp, walls=walls, wall_params=wp,
                                dt=2e-7, skin=0.1e-3, engine="native", capacity_multiplier=3.0)


def _rollout(engine, sim, names):
    """f(theta, x0, v0) -> (x, v) after the run, theta the species values of ``names``."""
    roll = native.rollout if engine == "native" else I.rollout

    def f(theta, x0, v0):
        sp = dict(sim.params.species)
        for k, name in enumerate(names):
            sp[name] = jnp.broadcast_to(theta[k], sp[name].shape)
        p = dataclasses.replace(sim.params, species=sp)
        P = dataclasses.replace(sim.state.particles, x=x0, v=v0)
        s, _ = roll(sim.model, p, dataclasses.replace(sim.state, particles=P), N_FRAMES, EVERY,
                    lambda s: s.wall_force)
        return s.particles.x, s.particles.v, s.wall_force, s.n_rebuilds

    return f


def _assert_close(a, b, rtol=1e-9, what=""):
    a, b = np.asarray(a), np.asarray(b)
    scale = np.max(np.abs(b))
    assert scale > 0, what
    err = np.max(np.abs(a - b)) / scale
    assert err <= rtol, f"{what}: relative difference {err:.2e}"


DRY = dj.InteractionModel("linear", dj.Damping(), tangential="coulomb")
DRY_SP = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=0.5)  # K_t: a viscosity [N s/m] (coulomb)


@pytest.fixture(scope="module")
def dry():
    sim = _box(DRY, DRY_SP)
    names = ("K_n", "mu", "K_t")
    theta = jnp.asarray([DRY_SP[k] for k in names], jnp.float64)
    x0, v0 = sim.state.particles.x, sim.state.particles.v
    rng = np.random.default_rng(7)
    dx = jnp.asarray(rng.normal(0, 1e-6, x0.shape))  # a direction in (x0, v0) [m, m/s]
    dv = jnp.asarray(rng.normal(0, 1e-2, v0.shape))

    def g(engine):
        f = _rollout(engine, sim, names)

        def h(u):  # u[:3]: steps in K_n, mu, K_t; u[3]: along (dx, dv)
            x, v, F, nreb = f(theta + u[:3], x0 + u[3] * dx, v0 + u[3] * dv)
            return x, v, F

        return h, f

    return sim, theta, x0, v0, g


def test_dry_box_jacfwd_native_matches_jax(dry):
    """engine: native against jax. The 4 columns of jacfwd (one dual run carrying 4
    tangents) of x, v and the wall forces after 300 steps with list rebuilds."""
    sim, theta, x0, v0, g = dry
    u = jnp.zeros(4)
    hn, fn = g("native")
    hj, _ = g("jax")
    Jn = jax.jit(jax.jacfwd(hn))(u)
    Jj = jax.jit(jax.jacfwd(hj))(u)
    assert int(fn(theta, x0, v0)[3]) >= 2  # the list was rebuilt during the run
    for name, a, b in zip(("x", "v", "wall_force"), Jn, Jj):
        for k, col in enumerate(("K_n", "mu", "K_t", "(x0, v0)")):
            _assert_close(a[..., k], b[..., k], what=f"d{name}/d{col}")
    # the contacts did respond to each parameter (a test that can fail)
    assert all(np.max(np.abs(np.asarray(Jn[1][..., k]))) > 0 for k in range(4))


def test_dry_box_dual_primal_is_the_native_run(dry):
    """engine: native. The primal of jax.jvp (the value part of the dual run) equals the
    plain native run: the dual arithmetic does the same operations on the value; and each
    direction's tangent does not depend on how many directions the run carries (jvp: 1,
    jacfwd over the 3 parameters: 3)."""
    sim, theta, x0, v0, g = dry
    f = _rollout("native", sim, ("K_n", "mu", "K_t"))
    plain = jax.jit(f)(theta, x0, v0)
    prim, tan = jax.jit(lambda t: jax.jvp(f, (t, x0, v0), (jnp.asarray([1.0, 0, 0]),
                                                           jnp.zeros_like(x0),
                                                           jnp.zeros_like(v0))))(theta)
    for a, b in zip(plain[:3], prim[:3]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.max(np.abs(np.asarray(tan[0]))) > 0
    J = jax.jit(jax.jacfwd(lambda t: f(t, x0, v0)[:3]))(theta)
    for a, b in zip(J, tan[:3]):
        np.testing.assert_allclose(np.asarray(a[..., 0]), np.asarray(b), rtol=0,
                                   atol=1e-12 * np.max(np.abs(np.asarray(b))))


def test_vmapped_scenes_jvp_equals_a_loop(dry):
    """engine: native. jax.vmap over two parameter sets of jax.jacfwd (batched primals: one
    dual run per scene, each carrying the directions) equals the loop of single calls."""
    sim, theta, x0, v0, g = dry
    f = _rollout("native", sim, ("K_n", "mu", "K_t"))
    J = lambda t: jax.jacfwd(lambda u: f(u, x0, v0)[1])(t)
    thetas = jnp.stack([theta, theta * jnp.asarray([1.2, 0.8, 1.0])])
    batched = jax.jit(jax.vmap(J))(thetas)
    for k in range(2):
        np.testing.assert_allclose(np.asarray(batched[k]), np.asarray(jax.jit(J)(thetas[k])),
                                   rtol=0, atol=1e-12 * np.max(np.abs(np.asarray(batched[k]))))
    assert not np.allclose(np.asarray(batched[0]), np.asarray(batched[1]))


def test_float32_is_refused():
    """engine: native. float32 grains: forward mode is float64 only, the error says so."""
    sim = _box(DRY, DRY_SP, n=8, dtype=jnp.float32)
    f = _rollout("native", sim, ("K_n",))
    t = jnp.asarray([1e4], jnp.float32)
    x0, v0 = sim.state.particles.x, sim.state.particles.v
    with pytest.raises(NotImplementedError, match="float64"):
        jax.jvp(f, (t, x0, v0), (jnp.ones_like(t), jnp.zeros_like(x0), jnp.zeros_like(v0)))


WET = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider",
                          cohesion="capillary")
WET_SP = dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=3e3, theta=0.3, gamma=0.072, D_form=1e-5,
              V_b=2e-12)


@pytest.mark.slow  # ~45 s on the loaded 2-core machine (the JAX engine's jvp compile)
def test_wet_box_jvp_native_matches_jax():
    """engine: native against jax. jax.jvp in γ (capillary bridges forming and acting over
    300 steps) of x, v and the wall forces."""
    sim = _box(WET, WET_SP, n=27, seed=1)
    f = {e: _rollout(e, sim, ("gamma",)) for e in ("native", "jax")}
    x0, v0 = sim.state.particles.x, sim.state.particles.v
    t0 = jnp.asarray([WET_SP["gamma"]])
    out = {e: jax.jit(lambda t, f=f[e]: jax.jvp(f, (t, x0, v0), (jnp.ones_like(t),
                                                                  jnp.zeros_like(x0),
                                                                  jnp.zeros_like(v0))))(t0)
           for e in f}
    (pn, tn), (pj, tj) = out["native"], out["jax"]
    for name, a, b in zip(("x", "v", "wall_force"), tn, tj):
        _assert_close(a, b, what=f"d{name}/dgamma")
    _assert_close(pn[0], pj[0], what="x")


@pytest.mark.slow  # ~60 s on the loaded 2-core machine
def test_shear_objective_native_forward_jacobian_matches_central_differences():
    """engine: native. calibration.ShearObjective(engine="native"): the forward-mode
    Jacobian of (c, tan φ, slope) in u = (softplus⁻¹ μ, logit p, log K_n) — through the
    kernel's dual numbers, the bridge density through the RAY weights — equals central
    finite differences of the native objective (steps crossing no contact or bond event),
    ≤ 1e-4 relative to each observable's largest sensitivity; reverse mode is refused."""
    from calibration import reduced
    from calibration.objective import ShearObjective
    cfg = reduced.config("tiny")
    obj = ShearObjective(cfg, reduced.packed_texture(cfg), [300.0, 600.0], pre_frames=4,
                         pre_every=4, engine="native")
    u = np.asarray(obj.u_of({}))
    y, J, e0 = obj.observables_and_jacobian(u, "fwd", details=True)
    assert_jacobian_matches_fd(obj.observe, obj.observables, u, J, e0)
    with pytest.raises(ValueError, match="mode='rev' needs engine='jax'"):
        obj.value_and_grad(u, y, mode="rev")
    with pytest.raises(ValueError, match="engine must be"):
        ShearObjective(cfg, reduced.packed_texture(cfg), [300.0, 600.0], engine="cuda")
