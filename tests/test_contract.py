"""Contract of the native engine: for every law combination and wall kind it claims, each
stage of one step agrees with the JAX engine field by field, in float32 and float64; then
whole runs (list rebuilds, overflow recovery, bonds breaking) agree.

The JAX side runs its stage functions (dem_jax.integrate: drift, pair_geometry, pair_laws,
scatter, wall_contacts, kick); the native side one kernel step with ``probe=True``, which
returns the same step's intermediate fields (native/interface.py, probe_*). Pairs are
compared by key (i, j): the kernel returns its list sorted by row.

Tolerance of a field: max |native - jax| <= tol * max |jax| (the field's scale), tol 1e-9 in
float64 and 2e-4 in float32 for one step (the force sums are taken in another order and
libm's exp/log/pow/cbrt differ from XLA's in the last bit; in float32 a pair's force is a
difference of two nearly equal distances, D_n = |dr| - R_i - R_j); whole runs (600 steps) 1e-7 in
float64 and 1e-3 in float32, every field, against the JAX engine in the same precision
(rounding differences grow through hundreds of contacts: measured at most 9e-5, in a, over
the five RUNS scenes; the JAX engine's float32 run differs from its float64 run by up to
1e-2 in a and the wall forces, so a float64 reference could not resolve this).

A new native feature is not done until it is in this test: ``COMBOS`` follows what
``native.unsupported`` admits (checked by test_combos_are_what_the_kernel_admits).
"""

import dataclasses
import itertools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import integrate as I
from dem_jax import native
from dem_jax.params import make_params

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the kernel")

NORMAL = ("linear", "hertz")
DAMPING = {"none": None, "clipped": dj.Damping(), "attractive": dj.Damping(allow_attractive=True)}
TANGENTIAL = (None, "coulomb", "spring_slider")
COHESION = (None, "uniform", "affine", "capillary")
COMBOS = list(itertools.product(NORMAL, DAMPING, TANGENTIAL, COHESION))
# geometries: 'mixed' = X periodic, Y and Z free, a fixed floor, a lid moving at constant
# velocity and two fixed Z walls (every combination runs on it); 'box' = six walls, all axes
# free; 'free' = no walls, free axes; 'periodic' = no walls, every axis periodic.
GEOMETRIES = ("mixed", "box", "free", "periodic")
# wall geometries (the kinds and drivers besides planes at fixed / constant velocity):
# 'cylinder' = an inner cylinder wall of finite height round the grains (the bottom corners
# on its surface, the top ones on its rim) moving along X ('after'), a fixed floor, a lid
# under a 'ramp' force along Y and 'cyclic' along X; 'shear_box' = two shear-box halves
# split just above the middle layer (its corner grains on the upper half's rim), the upper
# one driven along X, a fixed floor, a lid under a constant force along Y and driven along X
# with the upper half (the direct shear set-up). Each runs its WALL_COMBOS entry (every
# combination with DEM_JAX_CONTRACT_FULL=1): the laws meet the walls on 'mixed' and 'box'.
WALL_GEOMETRIES = ("cylinder", "shear_box")
WALL_COMBOS = {"cylinder": [("hertz", "attractive", "spring_slider", "capillary")],
               "shear_box": [("linear", "clipped", "coulomb", None)]}  # the direct shear laws
DTYPES = {"float64": jnp.float64, "float32": jnp.float32}
TOL_STEP = {"float64": 1e-9, "float32": 2e-4}
TOL_RUN = {"float64": 1e-7, "float32": 1e-3}
FULL = os.environ.get("DEM_JAX_CONTRACT_FULL") == "1"  # every geometry for every combination

SPECIES = dict(K_n=[1e4, 2e4], alpha_n=0.2, mu=[0.5, 0.3], K_t=[3e3, 5e3], E=[1e8, 2e8],
               nu=0.3, f0=[2e-3, 1e-3], D_form=2e-5, D_rupt=6e-5, theta=0.3, gamma=0.072,
               V_b=[2e-12, 1e-12])
WALLS = dict(K_n=1e4, alpha_n=0.3, mu=0.4, K_t=3e3, E=1e8, nu=0.3)
D = 1e-3  # grain diameter [m]


def _laws(normal, damping, tangential, cohesion):
    return dj.InteractionModel(normal, DAMPING[damping], tangential=tangential,
                               cohesion=cohesion)


def _cases():
    """(geometry, combination) pairs: every combination on 'mixed'; every other geometry
    with one combination in four (cycling, so every law of every slot meets every
    geometry), or all with DEM_JAX_CONTRACT_FULL=1."""
    out = []
    for k, c in enumerate(COMBOS):
        out.append(("mixed", c))
        for g in GEOMETRIES[1:]:
            if FULL or k % 4 == GEOMETRIES.index(g):
                out.append((g, c))
    for g in WALL_GEOMETRIES:
        out += [(g, c) for c in (COMBOS if FULL else WALL_COMBOS[g])]
    return out


def _name(c):
    return "-".join(str(v) for v in c)


_BASE = {}


def _base(geometry, dtype):
    """A 27-grain scene (two species, random velocities and spins, one blocked grain,
    overlapping neighbours) built once per geometry and dtype; each combination reuses it
    with its own laws, parameters and pair state."""
    key = (geometry, dtype)
    if key in _BASE:
        return _BASE[key]
    rng = np.random.default_rng(7)
    side, n = 3, 27
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * 0.985 * D + rng.uniform(-0.01, 0.01, (n, 3)) * D
    R = D / 2 * rng.uniform(0.97, 1.03, n)
    P = dj.make_particles(x, R, density=2500.0, species=np.arange(n) % 2, dtype=DTYPES[dtype])
    P = dataclasses.replace(P, v=jnp.asarray(rng.normal(0, 0.05, (n, 3)), P.x.dtype),
                            w=jnp.asarray(rng.normal(0, 20.0, (n, 3)), P.x.dtype),
                            blocked=P.blocked.at[0].set(True))
    L = side * 0.985 * D
    lo, hi = np.zeros(3), np.array([L, L, L])
    space, walls = None, None
    if geometry == "mixed":
        walls = dj.plane_walls([[0, -0.01 * D, 0], [0, L, 0], [0, 0, 0], [0, 0, L]],
                               [[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
        space = dj.Space(3, (0.0, -D, -D), (L, L + 2 * D, L + D), (True, False, False))
    elif geometry == "box":
        walls = dj.box_walls(lo - 0.01 * D, hi, open_top=False)
    elif geometry == "periodic":
        space = dj.Space(3, (0.0, 0.0, 0.0), (L, L, L), (True, True, True))
    elif geometry in WALL_GEOMETRIES:
        c = 0.5 * L  # the axis (along Y) through the centre of the cube
        planes = dj.plane_walls([[0, -0.01 * D, 0], [0, L, 0]], [[0, 1, 0], [0, -1, 0]])
        if geometry == "cylinder":
            walls = dj.cylinder_wall((c, -0.01 * D, c), (0, 1, 0), 1.85e-3, height=2.3e-3) + planes
            walls = dj.drivers.drive(walls, 0, x=dj.drivers.after(0.05, 0.0), y="fixed", z="fixed")
            walls = dj.drivers.drive(walls, 2, x=dj.drivers.cyclic(2e-5, 3e3, 0.4),
                                     y=dj.drivers.ramp(-2e3, -0.05), z="fixed")
        else:
            y_s = c + 0.1e-3
            walls = (dj.shear_box_half((c, y_s, c), 1.85e-3, up=False)
                     + dj.shear_box_half((c, y_s, c), 1.85e-3, up=True) + planes)
            for w in range(4):
                walls = dj.drivers.drive(walls, w, x=dj.drivers.velocity(0.05) if w in (1, 3)
                                         else "fixed", y="fixed", z="fixed")
            walls = dj.drivers.drive(walls, 3, y=dj.drivers.force(-0.02))
        walls = dj.drivers.drive(walls, 2 if geometry == "cylinder" else 3, mass=2e-5)
    if walls is not None and geometry not in WALL_GEOMETRIES:
        top = int(np.argmin(np.asarray(walls.normal)[:, 1]))
        walls = dj.drivers.drive(walls, top, y=dj.drivers.velocity(-0.05))
    laws = _laws("linear", "clipped", "spring_slider", "uniform")  # D_form, D_rupt in range
    sim = dj.Simulation.create(P, laws=laws, species={k: SPECIES[k] for k in
                                                      laws.required_params()},
                               walls=walls, wall_params={k: WALLS[k] for k in ("K_n", "alpha_n",
                                                                            "mu", "K_t")},
                               dt=2e-7, skin=0.2e-3, space=space, engine="jax")
    _BASE[key] = sim
    return sim


def _setup(geometry, combo, dtype):
    """(model, params, state) of a combination on the base scene: random history on every
    listed pair (spring-slider), random bonds and bridge volumes (cohesion), random
    accelerations (so that the drift is tested)."""
    base = _base(geometry, dtype)
    laws = _laws(*combo)
    coulomb = laws.tangential == "coulomb"
    hertz = ("E", "nu") if laws.normal == "hertz" else ()
    sp = {k: v for k, v in SPECIES.items() if k in laws.required_params() or k in hertz}
    if coulomb:  # a viscosity [N s/m] here
        sp["K_t"] = [0.5, 0.3]
    wp = {k: v for k, v in WALLS.items() if k in laws.required_params(walls=True) or k in hertz}
    if coulomb:
        wp["K_t"] = 0.5
    return randomized(base, laws, sp, wp, combo)


def randomized(base, laws, sp, wp, combo):
    """(model, params, state) of ``base`` (a Simulation, 2D or 3D) with ``laws`` and the
    species / wall tables ``sp`` / ``wp``: random history on every listed pair and
    grain-wall pair, random bonds and bridge volumes, random accelerations (the drift)."""
    model = dataclasses.replace(base.model, laws=laws)
    d, nr = model.dim, 3 if model.dim == 3 else 1  # translations, rotations
    st = base.state
    rdt = st.particles.x.dtype
    prm = make_params(laws, 2, model.n_walls, sp, wp, dt=float(base.params.dt), dtype=rdt)
    params = dataclasses.replace(base.params, species=prm.species, walls=prm.walls)
    rng = np.random.default_rng(hash(combo) % 2**32)
    C = st.nbrs.idx.shape[1]
    N, W = st.particles.n, st.walls.n
    valid = np.asarray(st.nbrs.idx[0]) < N
    pair = {}
    for k, shp in laws.state_spec(d).items():
        if k == "xi":
            v = rng.normal(0, 2e-6, (C, d))
        elif k == "bonded":
            v = (rng.uniform(size=C) < 0.6).astype(float)
        elif k == "V":
            v = np.where(rng.uniform(size=C) < 0.5, 1.5e-12, 0.0)
        else:
            raise AssertionError(f"pair state {k!r}: add it to the contract test")
        pair[k] = jnp.asarray(np.where(valid.reshape((C,) + (1,) * len(shp)), v, 0.0), rdt)
    wpair = {k: jnp.asarray(rng.normal(0, 2e-6, (N, W) + tuple(shp)), rdt)
             for k, shp in laws.state_spec(d, walls=True).items()}
    P = st.particles
    P = dataclasses.replace(P, a=jnp.asarray(rng.normal(0, 5.0, (N, d)), rdt),
                            dw=jnp.asarray(rng.normal(0, 500.0, (N, nr)), rdt))
    return model, params, dataclasses.replace(st, particles=P, pair=pair, wall_pair=wpair)


_update_list_jit = jax.jit(I.update_list, static_argnums=0)
_NO_LAWS = dj.InteractionModel("linear", None)


def _update_list(model, params, state, d):
    """I.update_list, jitted with the model's laws replaced by one fixed set: the neighbour
    update reads the space, cutoff, skin and rebuild period, not the laws, so one compilation
    serves every combination of a geometry and precision with the same pair-state layout (op
    by op its cond would compile at every case)."""
    return _update_list_jit(dataclasses.replace(model, laws=_NO_LAWS), params, state, d)


def _jax_stages(model, params, state):
    """One step by the JAX engine's stage functions, every intermediate field kept."""
    d = I.drift(model, params, state)
    lst = _update_list(model, params, state, d)
    k = I.kinematics(model, params, state.particles, d.x, d.v, d.w, lst.nbrs, d.walls,
                     I.predictor_acceleration(model, state))
    st = dataclasses.replace(state, nbrs=lst.nbrs, pair=lst.pair, walls=d.walls)
    geo = I.pair_geometry(model, params, st, k)
    lw = I.pair_laws(model, params, st, geo, lst.pair)
    sp = I.scatter(model, params, st, k, geo, lw)
    sw = I.wall_contacts(model, params, st, k, sp)
    b = I.bodies(model, params, st, d, sw)
    kk = I.kick(model, params, st, k, sw, b)
    chk = I.checks(model, params, state, d, kk, sw)
    zero = jnp.zeros_like(sp.F)
    return dict(
        drift=dict(x=d.x, t=d.t),
        update_list=dict(idx=lst.nbrs.idx, rebuilt=lst.rebuilt),
        pair_geometry=dict(D_n=geo.g["D_n"], n=geo.g["n"]),
        pair_laws=dict(F_n=lw.out["F_n"], force=lw.out["force"],
                       torque_i=lw.out.get("torque_i", zero[:0]),
                       torque_j=lw.out.get("torque_j", zero[:0]), **lw.pair),
        scatter=dict(F=sp.F, T=sp.T if sp.T is not None else zero),
        wall_contacts=dict(F=sw.F, T=sw.T if sw.T is not None else zero,
                           wall_force=sw.wall_force, wall_torque=sw.wall_torque,
                           **{f"wall_{k}": v for k, v in sw.wall_pair.items()}),
        bodies=dict(point=b.walls.point, velocity=b.walls.velocity, accel=b.walls.accel,
                    **_clump_fields(b.clumps, b.clump_force)),
        kick=dict(a=kk.a, dw=kk.dw, v=kk.v, w=kk.w),
        checks=dict(bad_step=chk.bad_step, alarm=chk.alarm),
    )


def _clump_fields(clumps, force):
    """The bodies stage's clump fields (none without clumps)."""
    if clumps is None:
        return {}
    return dict(clump_point=clumps.point, clump_velocity=clumps.velocity,
                clump_accel=clumps.accel, clump_force=force)


# The stage functions run op by op (eager XLA), not as one jitted program: every op is
# compiled once per shape and dtype and reused by every later case, whereas a jitted
# _jax_stages compiles a whole program per (combination, geometry, precision) case (~2-4 s
# of CPU each, ~2/3 of this file's time); the neighbour update alone is jitted
# (_update_list). The jitted (fused) engine against the kernel: test_run_native_vs_jax,
# test_run_walls_native_vs_jax; DEM_JAX_CONTRACT_JIT=1 runs the stages jitted here too.
_jax_stages_jit = (jax.jit(_jax_stages, static_argnums=0)
                   if os.environ.get("DEM_JAX_CONTRACT_JIT") == "1" else _jax_stages)


def _native_stages(model, params, state):
    """One kernel step with its probes, in the layout of :func:`_jax_stages` (2D or 3D: the
    per-grain sums are [F (dim), M (1 or 3)])."""
    new, pr = native.steps(model, params, state, 1, probe=True)
    d = model.dim
    pair = {k: new.pair[k] for k in model.laws.state_spec(d)}
    return dict(
        drift=dict(x=new.particles.x, t=new.t),
        update_list=dict(idx=new.nbrs.idx, rebuilt=new.n_rebuilds - state.n_rebuilds),
        pair_geometry=dict(D_n=pr["D_n"], n=pr["n"]),
        pair_laws=dict(F_n=new.pair_out["F_n"], force=new.pair_out["force"],
                       torque_i=pr["torque_i"], torque_j=pr["torque_j"], **pair),
        scatter=dict(F=pr["pair_sum"][:, :d], T=pr["pair_sum"][:, d:]),
        wall_contacts=dict(F=pr["total_sum"][:, :d], T=pr["total_sum"][:, d:],
                           wall_force=new.wall_force, wall_torque=new.wall_torque,
                           **{f"wall_{k}": v for k, v in new.wall_pair.items()}),
        bodies=dict(point=new.walls.point, velocity=new.walls.velocity,
                    accel=new.walls.accel, **_clump_fields(new.clumps, new.clump_force)),
        kick=dict(a=new.particles.a, dw=new.particles.dw, v=new.particles.v,
                  w=new.particles.w),
        checks=dict(bad_step=new.bad_step, alarm=new.alarm),
    )


def _by_key(idx, v, N):
    idx = np.asarray(idx)
    v = np.asarray(v, float)
    return {(int(i), int(j)): v[c] for c, (i, j) in enumerate(idx.T) if i < N}


def _close(name, a, b, tol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (name, a.shape, b.shape)
    if not a.size:
        return
    err = np.max(np.abs(a - b))
    scale = np.max(np.abs(b))
    assert err <= tol * scale or err == 0.0, f"{name}: max |native - jax| = {err:.3g}, " \
                                             f"scale {scale:.3g}, tol {tol}"


def _compare_stages(nat, ref, N, tol, laws):
    """Field by field, stage by stage (pair fields by key)."""
    assert set(nat) == set(ref)
    # pair list: the same pairs (order may differ)
    ka = set(_by_key(nat["update_list"]["idx"], np.zeros(nat["update_list"]["idx"].shape[1]), N))
    kb = set(_by_key(ref["update_list"]["idx"], np.zeros(ref["update_list"]["idx"].shape[1]), N))
    assert ka == kb, "update_list: pair sets differ"
    assert int(nat["update_list"]["rebuilt"]) == int(ref["update_list"]["rebuilt"])
    for stage in ("pair_geometry", "pair_laws"):
        for f, rv in ref[stage].items():
            nv = nat[stage][f]
            if f.startswith("torque") and not laws.has_torque:
                assert np.all(np.asarray(nv) == 0), f"{stage}.{f}"
                continue
            A = _by_key(nat["update_list"]["idx"], nv, N)
            B = _by_key(ref["update_list"]["idx"], rv, N)
            keys = sorted(B)
            if stage == "pair_geometry":  # the kernel's probe covers every listed pair
                _close(f"{stage}.{f}", [A[k] for k in keys], [B[k] for k in keys], tol)
            else:
                _close(f"{stage}.{f}", [A[k] for k in keys], [B[k] for k in keys], tol)
    for stage in ("drift", "scatter", "wall_contacts", "bodies", "kick", "checks"):
        for f, rv in ref[stage].items():
            if rv is None:
                assert nat[stage][f] is None
                continue
            if stage == "checks":
                assert np.array_equal(np.asarray(nat[stage][f]), np.asarray(rv)), f
            else:
                _close(f"{stage}.{f}", nat[stage][f], rv, tol)


def test_combos_are_what_the_kernel_admits():
    """COMBOS is exactly the law set native.unsupported admits (a new native law must be
    added here), and laws outside it are refused."""
    sim = _base("mixed", "float64")
    for c in COMBOS:
        model = dataclasses.replace(sim.model, laws=_laws(*c))
        assert native.unsupported(model, sim.state) is None, c
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider",
                               rolling="rolling")
    assert "rolling" in native.unsupported(dataclasses.replace(sim.model, laws=laws), sim.state)


@pytest.mark.parametrize("dtype", list(DTYPES))
@pytest.mark.parametrize("geometry,combo", _cases(),
                         ids=[f"{g}-{_name(c)}" for g, c in _cases()])
def test_stage_native_vs_jax(geometry, combo, dtype):
    """engine: native against jax, one step, every stage field by field."""
    model, params, state = _setup(geometry, combo, dtype)
    assert native.unsupported(model, state) is None
    ref = jax.device_get(_jax_stages_jit(model, params, state))
    nat = jax.device_get(_native_stages(model, params, state))
    # the scene exercises the laws: contacts, bonds at a gap, grains on the walls
    D_n = np.asarray(ref["pair_geometry"]["D_n"])
    assert np.sum(D_n < 0) >= 10
    if model.n_walls:
        assert np.any(np.asarray(ref["wall_contacts"]["wall_force"]) != 0)
    _compare_stages(nat, ref, state.particles.n, TOL_STEP[dtype], model.laws)


# --- whole runs --------------------------------------------------------------------------

RUNS = [
    # (id, combo, geometry, cohesion parameters): rebuilds in every run; bonds form before
    # contact, break beyond rupture and re-form in the cohesive ones
    ("spring-mixed", ("linear", "clipped", "spring_slider", None), "mixed"),
    ("hertz-coulomb-box", ("hertz", "attractive", "coulomb", None), "box"),
    ("uniform-mixed", ("linear", "clipped", "spring_slider", "uniform"), "mixed"),
    ("capillary-box", ("hertz", "clipped", "spring_slider", "capillary"), "box"),
    ("affine-periodic", ("linear", "attractive", "coulomb", "affine"), "periodic"),
]


def _run_scene(combo, geometry, dtype, engine):
    """The test_native scene (48 grains, loose lattice, moving lid), with these laws."""
    from test_native import _scene
    laws = _laws(*combo)
    periodic = geometry in ("mixed", "periodic")
    coh = dict(uniform=dict(f0=[2e-3, 1e-3], D_form=2e-5, D_rupt=6e-5),
               affine=dict(f0=[2e-3, 1e-3], D_form=0.0, D_rupt=8e-5),
               capillary=dict(theta=0.3, gamma=0.072, D_form=1e-5, V_b=[2e-12, 1e-12])
               ).get(combo[3])
    sim = _scene(laws, periodic=periodic, species2=True, seed=1, engine=engine,
                 dtype=DTYPES[dtype], cohesion=coh)
    # the walls (float64 by default under x64), their loads and the parameters follow the
    # grains' precision (Simulation.create): nothing promotes the JAX engine's float32 step
    assert set(_floats(sim).values()) == {jnp.dtype(DTYPES[dtype])}
    return sim


def _floats(sim):
    """Dtype of every floating-point leaf of sim.state and sim.params, by path."""
    tree = {"state": sim.state, "params": sim.params}
    return {jax.tree_util.keystr(k): a.dtype for k, a in
            jax.tree_util.tree_flatten_with_path(tree)[0] if jnp.issubdtype(a.dtype, jnp.floating)}


def _compare_runs(a, b, tol):
    Pa, Pb = a.state.particles, b.state.particles
    for f in ("x", "v", "w", "a"):
        _close(f, getattr(Pb, f), getattr(Pa, f), tol)
    for f in ("wall_force", "wall_torque"):
        _close(f, getattr(b.state, f), getattr(a.state, f), tol)
    for f in ("step", "since_rebuild", "n_rebuilds", "bad_step"):
        assert int(getattr(a.state, f)) == int(getattr(b.state, f)), f
    N = Pa.n
    for name in a.state.pair:
        A = _by_key(a.state.nbrs.idx, a.state.pair[name], N)
        B = _by_key(b.state.nbrs.idx, b.state.pair[name], N)
        assert set(A) == set(B)
        keys = sorted(A)
        if name == "bonded":  # a status: equal but at most a bond at its threshold
            diff = sum(A[k] != B[k] for k in keys)
            assert diff <= (0 if tol < 1e-6 else 1), name
        else:
            _close(name, [B[k] for k in keys], [A[k] for k in keys], tol)


@pytest.mark.parametrize("dtype", list(DTYPES))
@pytest.mark.parametrize("case", RUNS, ids=[r[0] for r in RUNS])
def test_run_native_vs_jax(case, dtype):
    """engine: native against jax, 600 steps in three chunks through Simulation.run."""
    _, combo, geometry = case
    a = _run_scene(combo, geometry, dtype, "jax")
    b = _run_scene(combo, geometry, dtype, "native")
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    dtypes = _floats(a)
    seen = []
    for _ in range(3):
        a.run(200, every=200, progress=False)
        b.run(200, every=200, progress=False)
        assert _floats(a) == dtypes and _floats(b) == dtypes  # no leaf changed precision
        _compare_runs(a, b, TOL_RUN[dtype])
        if "bonded" in b.state.pair:
            seen.append({k for k, v in _by_key(b.state.nbrs.idx, b.state.pair["bonded"],
                                               b.state.particles.n).items() if v > 0})
    assert int(b.state.n_rebuilds) >= 1
    if seen:
        assert all(seen) and any(seen[k] - seen[k + 1] for k in range(2))  # bonds broke


@pytest.mark.parametrize("dtype", list(DTYPES))
def test_run_walls_native_vs_jax(dtype):
    """engine: native against jax, the shear cell of test_native_walls (two shear-box halves,
    the upper one and the lid driven along X, the lid under a constant force along Y, list
    rebuilds), 600 steps in two chunks: every grain and wall field, counters, pair state."""
    from test_native_walls import compare, shear_cell
    a, b = shear_cell("jax", DTYPES[dtype]), shear_cell("native", DTYPES[dtype])
    assert a.engine_used() == "jax" and b.engine_used() == "native"
    dtypes = _floats(a)
    y0 = float(b.state.walls.point[3, 1])
    for _ in range(2):
        a.run(300, every=300, progress=False)
        b.run(300, every=300, progress=False)
        assert _floats(a) == dtypes and _floats(b) == dtypes
        _compare_runs(a, b, TOL_RUN[dtype])
        compare(b, a, TOL_RUN[dtype])  # with the walls' point, velocity, acceleration
    assert int(b.state.n_rebuilds) >= 1 and float(b.state.walls.point[3, 1]) != y0


@pytest.mark.parametrize("dtype", list(DTYPES))
def test_run_overflow_native_vs_jax(dtype):
    """engine: native against jax; a list too small for the first rebuild overflows, the
    chunk is redone with a larger one (Simulation.run), nothing is lost."""
    from _engines import with_dilute_list
    out = []
    for engine in ("jax", "native"):
        s = _run_scene(("linear", "clipped", "spring_slider", "uniform"), "box", dtype, engine)
        C = with_dilute_list(s)
        s.run(400, every=200, progress=False)
        assert s.n_reallocations >= 1 and s.state.nbrs.idx.shape[1] > C
        out.append(s)
    assert _floats(out[0]) == _floats(out[1])
    _compare_runs(*out, TOL_RUN[dtype])
