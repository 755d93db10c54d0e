"""Native engine: many velocity-Verlet steps of a 3D or 2D scene in one compiled call.

XLA:CPU runs the JAX engine's gathers, scatters and small per-pair kernels at a few
hundred ns per particle-step, an order of magnitude behind hand-written DEM codes. For the
scenes that need none of the JAX-only physics, :func:`run_frames` advances the same state
pytree with a C++ kernel (``engine.cc``, an XLA FFI custom call, OpenMP threads) that
applies the same laws in the same order, rebuilds the same pair list with a cell list and
carries the pair history by pair key. It is a drop-in replacement of
:func:`dem_jax.integrate.run_frames` used by :meth:`dem_jax.Simulation.run`; ``rollout``
(differentiable, vmappable) always uses the JAX engine; :func:`rollout` here is its native
twin, differentiable in forward mode (``jax.jvp``, ``jax.jacfwd``: the kernel on dual
numbers, see :func:`steps`).

Covered: 3D, and 2D (disks in the XY plane, spin about Z, the masses and inertias the scene
set: lifted to z = 0 and spin (0, 0, ω) for the kernel, the results projected back; the 3D
expressions then reduce to the JAX engine's 2D ones, see engine.cc); normal 'linear' |
'hertz'; damping (clipped or attractive) or none; tangential None | 'coulomb' |
'spring_slider'; cohesion None | 'uniform' | 'affine' | 'capillary' (Soulié bridges of volume
V_b, eqs. 2.9–2.11; grain–grain only, as in the JAX engine) | 'capillary_liquid' (Soulié
bridges whose volumes the liquid models RAY, RES+, RES0 manage: the liquid exchange of
dem_jax/liquid.py runs in the kernel, the liquid conserved as there; 3D only); no
rolling, joints, GRAV1/GRAVn or orientation; walls of kinds 'plane', 'cylinder' and
'shear_box' (3D), 'plane', 'segment' and 'cylinder' (2D), whose axes have any driver
('fixed', 'velocity', 'cyclic', 'after', 'force', 'ramp'); rigid clumps of grains
(:class:`dem_jax.state.Clumps`: translation only, the same drivers as the walls, e.g. the
track shoe of the trafficability scene; 2D, not with a liquid model: the kernel's code is
the same in 3D, but only the 2D scenes are checked against the JAX engine); any periodic
axes.
:func:`unsupported` names what keeps a scene on the JAX engine.

The kernel is compiled on first use with the system C++ compiler (``$CXX``, default g++)
into ``$DEM_JAX_CACHE`` (default ``~/.cache/dem_jax``), keyed by a hash of the source,
the jaxlib version and the flags. Threads: ``$DEM_JAX_THREADS``; by default one per
6 000 listed pairs, at most the CPUs this process may use (OpenMP's count): on small scenes
the per-step synchronisation costs more than a second thread saves. Results agree with the
JAX engine to rounding (the sums of forces are taken in another order, libm's exp/log/pow
differ from XLA's in the last bit); they are deterministic for a given thread count.

Interface: the kernel's inputs, outputs, packed scalar slots and attributes are declared
once, by name, in :mod:`.interface`; the build writes them as the C++ header the kernel
includes, :func:`call_kernel` builds the call from the same tables, and a library built from
another table is refused at load (its signature differs).

Development: ``$DEM_JAX_NATIVE_LIB`` loads a library built by hand instead, e.g. with
``-DDJ_PROF`` added to the flags of :func:`build`, which prints the time per step of each
phase (contact test, kernel, scatter, walls, kick, drift) to stderr after every call;
``$DEM_JAX_NATIVE_JVP_LIB`` the same for the forward-mode library (``-DDJ_JVP``).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import os
import platform
import subprocess
import sys
import tempfile
import threading

import jax
import jax.custom_batching
import jax.numpy as jnp
import numpy as np

from ..laws import COHESION_LAWS, NORMAL_LAWS, TANGENTIAL_LAWS
from . import interface

_SRC = os.path.join(os.path.dirname(__file__), "engine.cc")
_TARGET = "dem_jax_native_steps"
_TARGET_JVP = "dem_jax_native_steps_jvp"
_FLAGS = ["-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math",
          "-fopenmp", "-fPIC", "-shared",
          "-std=c++17", "-w"]
_lock = threading.Lock()
_state = {"lib": None, "error": None}


class NativeUnavailable(RuntimeError):
    """The native kernel could not be built or loaded (no compiler, ...)."""


def _cache_dir():
    d = os.environ.get("DEM_JAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                          "dem_jax")
    os.makedirs(d, exist_ok=True)
    return d


def _cpu_name():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def build(verbose=False, jvp=False) -> str:
    """Compile the kernel if needed; returns the path of the shared library.

    jvp: the forward-mode library instead (``-DDJ_JVP``: the kernel on dual numbers, see
    :func:`steps`; a separate build, made on the first ``jax.jvp`` of a native run)."""
    import jaxlib
    env = "DEM_JAX_NATIVE_JVP_LIB" if jvp else "DEM_JAX_NATIVE_LIB"
    if os.environ.get(env):  # a prebuilt library (development)
        return os.environ[env]
    flags = _FLAGS + ["-DDJ_JVP"] if jvp else _FLAGS
    cxx = os.environ.get("CXX", "g++")
    with open(_SRC, "rb") as f:
        src = f.read()
    hdr = interface.header().encode()  # the interface table, as C++ (engine_io.h)
    key = hashlib.sha256(b"\0".join([src, hdr, jaxlib.__version__.encode(), cxx.encode(),
                                     " ".join(flags).encode(), platform.machine().encode(),
                                     _cpu_name().encode()])).hexdigest()[:16]
    out = os.path.join(_cache_dir(), f"native_{'jvp_' if jvp else ''}{key}.so")
    if os.path.exists(out):
        return out
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=os.path.dirname(out))
    os.close(fd)
    inc = tempfile.mkdtemp(dir=os.path.dirname(out))
    with open(os.path.join(inc, "engine_io.h"), "wb") as f:
        f.write(hdr)
    cmd = [cxx, *flags, "-I", inc, "-I", jax.ffi.include_dir(), _SRC, "-o", tmp]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        os.unlink(tmp)
        raise NativeUnavailable(f"cannot run the C++ compiler {cxx!r}: {e}") from e
    finally:
        os.unlink(os.path.join(inc, "engine_io.h"))
        os.rmdir(inc)
    if r.returncode:
        os.unlink(tmp)
        raise NativeUnavailable(f"compiling the native kernel failed ({' '.join(cmd)}):\n"
                                f"{r.stderr[-2000:]}")
    os.replace(tmp, out)  # atomic: concurrent processes see a complete library or none
    if verbose:
        print(f"dem_jax native kernel built: {out}", file=sys.stderr)
    return out


def _load(jvp: bool):
    """Build (if needed), load and register one of the two kernels once per process: the
    float kernel (``DemJaxNativeSteps``) or the forward-mode one (``DemJaxNativeStepsJvp``)."""
    key, err = ("jvp", "jvp_error") if jvp else ("lib", "error")
    target, symbol = ((_TARGET_JVP, "DemJaxNativeStepsJvp") if jvp
                      else (_TARGET, "DemJaxNativeSteps"))
    with _lock:
        if _state.get(key) is not None:
            return _state[key]
        if _state.get(err) is not None:
            raise NativeUnavailable(_state[err])
        try:
            lib = ctypes.cdll.LoadLibrary(build(jvp=True) if jvp else build())
            check_interface(lib)
            jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(lib, symbol)),
                                        platform="cpu")
        except (NativeUnavailable, OSError) as e:
            _state[err] = str(e)
            raise NativeUnavailable(str(e)) from e
        _state[key] = lib
        return lib


def load():
    """Build (if needed), load and register the kernel once per process."""
    return _load(False)


def load_jvp():
    """Build (if needed), load and register the forward-mode kernel once per process."""
    return _load(True)


def check_interface(lib):
    """Refuse a library built from another interface table than :mod:`.interface`."""
    try:
        fn = lib.DemJaxNativeInterface
    except AttributeError:
        raise NativeUnavailable("the native library reports no interface signature (built "
                                "before dem_jax/native/interface.py): rebuild it") from None
    fn.restype = ctypes.c_char_p
    got, want = fn().decode(), interface.signature()
    if got != want:
        raise NativeUnavailable(f"the native library was built from interface {got}, this "
                                f"dem_jax declares {want}: rebuild it")


def available() -> bool:
    try:
        load()
        return True
    except NativeUnavailable:
        return False


def _lift(a):
    """(..., 2) in-plane vectors to (..., 3) with z = 0."""
    return jnp.concatenate([a, jnp.zeros(a.shape[:-1] + (1,), a.dtype)], -1)


def _lift_spin(w):
    """(..., 1) spins about Z to (..., 3) = (0, 0, ω)."""
    return jnp.concatenate([jnp.zeros(w.shape[:-1] + (2,), w.dtype), w], -1)


def unsupported(model, state) -> str | None:
    """Why this scene needs the JAX engine (None when the native engine covers it)."""
    laws = model.laws
    why = []
    if jax.default_backend() != "cpu":
        why.append(f"the default JAX backend is {jax.default_backend()!r} (the kernel is CPU-only)")
    for slot, law in laws.slots().items():  # the registry rows say what the kernel covers
        if law.native is None:
            why.append(f"{slot}={getattr(laws, slot)!r}")
    if model.dim == 2 and model.liquid is not None:
        why.append("2D liquid models (not checked against the JAX engine in 2D)")
    elif model.liquid is not None and model.liquid.model not in LIQUID_MODELS:
        why.append(f"the liquid model {model.liquid.model!r} (native: {list(LIQUID_MODELS)})")
    if model.orientation:
        why.append("orientation=True")
    cl = state.clumps
    if cl is not None:  # rigid, translation-only clumps (state.Clumps), driven as the walls
        drv = {a for dr in cl.drivers for a in dr} - set(interface.WALL_DRIVERS)
        if drv:
            why.append(f"clump drivers {sorted(drv)}")
        if model.dim == 3:
            why.append("3D clumps (the kernel's clumps are checked against the JAX engine in "
                       "2D only: tests/test_native_clumps.py)")
        if model.liquid is not None:
            why.append("clumps with a liquid model (not checked against the JAX engine)")
    walls = state.walls
    if walls.n:  # the kinds and drivers the kernel has a code for (interface.py)
        kinds = set(walls.kinds or ("plane",)) - set(_WALL_KINDS[model.dim])
        if kinds:
            why.append(f"wall kinds {sorted(kinds)}")
        drv = {a for dr in walls.drivers for a in dr} if walls.drivers else set()
        if drv - set(interface.WALL_DRIVERS):
            why.append(f"wall drivers {sorted(drv - set(interface.WALL_DRIVERS))}")
    return ", ".join(why) if why else None


# the wall kinds the kernel covers (interface.WALL_KINDS) by dimension: 'segment' is 2D only
# (the JAX engine refuses it in 3D); in 2D those checked against the JAX engine's 2D geometry
# (tests/test_native_2d.py)
_WALL_KINDS = {3: ("plane", "cylinder", "shear_box"), 2: ("plane", "segment", "cylinder")}

# liquid model -> the kernel's code (attribute ``liquid``); GRAV1/GRAVn stay on the JAX engine
LIQUID_MODELS = {"RAY": 1, "RES+": 2, "RES0": 3}


def _COLS(laws):
    """The kernel's pair-table columns [K_n | E*, α_n, μ, K_t] for ``laws``: the normal
    row's ``native_cols``, α_n, the tangential row's (None: a zero column)."""
    t = laws.tangential
    return (NORMAL_LAWS[laws.normal].native_cols + ("alpha_n",)
            + (TANGENTIAL_LAWS[t].native_cols if t else (None, None)))


# cohesion law -> (kernel code, its parameter columns), from the registry rows; None: a zero
# column
_COHESION = {None: (0, ()), **{name: (law.native, law.native_cols)
                               for name, law in COHESION_LAWS.items() if law.native is not None}}


def _table(p, cols, shape, dtype):
    """Columns ``cols`` of the mixed parameters ``p`` stacked last, shape + (len(cols),);
    a column absent from ``p`` (or None) is zero."""
    zero = jnp.zeros(shape, dtype)
    return jnp.stack([jnp.broadcast_to(p[c], shape).astype(dtype) if c in p else zero
                      for c in cols], -1)


def _tables(model, params, dtype):
    """Per-(species, species) and per-(species, wall) parameter tables (S, S|W, 4) in the
    kernel's column order [K_n | E*, α_n, μ, K_t], mixed exactly as the JAX engine does,
    and the cohesion table (S, S, 4) (columns of :data:`_COHESION`)."""
    from ..params import pair_params, wall_params
    laws = model.laws
    S = int(next(iter(params.species.values())).shape[0])
    si, sj = np.meshgrid(np.arange(S), np.arange(S), indexing="ij")
    p = pair_params(laws.required_params(), params.species, jnp.asarray(si), jnp.asarray(sj))
    cols = _COLS(laws)
    pp = _table(p, cols, (S, S), dtype)
    cq = _table(p, _COHESION[laws.cohesion][1] or (None,) * 4, (S, S), dtype)
    W = model.n_walls
    if not W:
        return pp, jnp.zeros((S, 0, 4), dtype), cq
    q = wall_params(laws.required_params(walls=True), params.species, params.walls,
                    jnp.arange(S)[:, None], jnp.arange(W)[None, :])
    return pp, _table(q, cols, (S, W), dtype), cq


def call_kernel(ins: dict, attrs: dict, dims: dict, real) -> dict:
    """One FFI call of the kernel from named inputs and attributes (the tables of
    :mod:`.interface`); returns the outputs by name. Refuses a missing, unknown or misshapen
    field before calling."""
    names = [f.name for f in interface.INPUTS]
    if set(ins) != set(names):
        raise ValueError(f"native kernel inputs: missing {sorted(set(names) - set(ins))}, "
                         f"unknown {sorted(set(ins) - set(names))}")
    if set(attrs) != {a for a, _ in interface.ATTRS}:
        raise ValueError(f"native kernel attributes {sorted(attrs)} are not "
                         f"{sorted(a for a, _ in interface.ATTRS)}")
    kind = {"T": real, "I": jnp.int32}
    for fd in interface.INPUTS:
        a = ins[fd.name]
        want = interface.shape(fd, dims)
        if tuple(a.shape) != want or a.dtype != kind[fd.kind]:
            raise ValueError(f"native kernel input {fd.name!r}: {a.dtype}{tuple(a.shape)}, "
                             f"expected {jnp.dtype(kind[fd.kind])}{want}")
    static = _Call(tuple(sorted((k, int(v)) for k, v in attrs.items())),
                   tuple((interface.shape(fd, dims), jnp.dtype(kind[fd.kind]).name)
                         for fd in interface.OUTPUTS))
    out = _kernel(static, *[ins[n] for n in names])
    return dict(zip([fd.name for fd in interface.OUTPUTS], out))


# --- forward mode: jax.jvp / jax.jacfwd of the kernel call ------------------------------
# The call is a jax.custom_jvp whose rule runs the kernel on dual numbers (engine.cc Dual,
# the library built with -DDJ_JVP): the tangents of the real ('T') inputs in, those of the
# real outputs out, branches following the value as in jax.jvp of the JAX engine. Under
# jax.vmap over the tangents only (jax.jacfwd), one dual run carries up to 4 directions
# (custom_vmap); batched primals (vmapped scenes) run one after another.

class _Call(tuple):
    """Static description of one kernel call: (attributes, output (shape, dtype) rows)."""

    def __new__(cls, attrs, res):
        return super().__new__(cls, (attrs, res))

    attrs = property(lambda self: self[0])
    res = property(lambda self: self[1])


_REAL_IN = tuple(k for k, fd in enumerate(interface.INPUTS) if fd.kind == "T")
_REAL_OUT = tuple(k for k, fd in enumerate(interface.OUTPUTS) if fd.kind == "T")
MAX_TANGENTS = 4  # directions per dual run (engine.cc run_dual)


def _ffi(static, target, extra=()):
    res = [jax.ShapeDtypeStruct(sh, dt) for sh, dt in static.res] + list(extra)
    call = jax.ffi.ffi_call(target, res, vmap_method="sequential")
    return lambda *a: call(*a, **{k: np.int64(v) for k, v in static.attrs})


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _kernel(static, *args):
    return tuple(_ffi(static, _TARGET)(*args))


@_kernel.defjvp
def _kernel_jvp(static, primals, tangents):
    if primals[0].dtype != jnp.float64:
        raise NotImplementedError(
            f"forward mode through the native engine needs float64 grains (got "
            f"{primals[0].dtype}): enable x64 and pass float64 arrays, or use engine='jax'")
    load_jvp()
    outs, touts = _dual(static)(list(primals), [tangents[k][None] for k in _REAL_IN])
    it = iter(touts)
    tan = [next(it)[0] if fd.kind == "T"
           else np.zeros(sh, jax.dtypes.float0)
           for fd, (sh, _) in zip(interface.OUTPUTS, static.res)]
    return tuple(outs), tuple(tan)


def _dual_call(static, primals, tans):
    """The dual kernel on primals and tangents (D, *shape) of the real inputs: (outputs,
    tangents (D, *shape) of the real outputs); D > 4 in runs of at most 4 directions."""
    D = int(tans[0].shape[0])
    outs, touts = None, [[] for _ in _REAL_OUT]
    for a in range(0, D, MAX_TANGENTS):
        n = min(MAX_TANGENTS, D - a)
        extra = [jax.ShapeDtypeStruct(tuple(static.res[k][0]) + (n,), jnp.float64)
                 for k in _REAL_OUT]
        r = _ffi(static, _TARGET_JVP, extra)(
            *primals, *[jnp.moveaxis(t[a:a + n], 0, -1).astype(jnp.float64) for t in tans])
        outs = list(r[:len(interface.OUTPUTS)])  # the same primal for every run
        for m, t in enumerate(r[len(interface.OUTPUTS):]):
            touts[m].append(jnp.moveaxis(t, -1, 0))
    return outs, [t[0] if len(t) == 1 else jnp.concatenate(t) for t in touts]


@functools.lru_cache(maxsize=None)
def _dual(static):
    @jax.custom_batching.custom_vmap
    def dual(primals, tans):
        return _dual_call(static, primals, tans)

    @dual.def_vmap
    def _rule(axis_size, in_batched, primals, tans):
        pb, tb = in_batched
        bc = lambda a, b: a if b else jnp.broadcast_to(a, (axis_size,) + a.shape)
        if any(pb):  # batched scenes: one dual run each (an outer jacfwd: see below)
            o, t = jax.lax.map(lambda pt: dual(*pt),
                               ([bc(a, b) for a, b in zip(primals, pb)],
                                [bc(a, b) for a, b in zip(tans, tb)]))
            return (o, t), ([True] * len(o), [True] * len(t))
        # batched directions (jax.jacfwd): one dual run carries them all
        D = int(bc(tans[0], tb[0]).shape[1])  # directions per batch element
        T = [t.reshape((axis_size * D,) + t.shape[2:]) for t in map(bc, tans, tb)]
        o, t = _dual_call(static, primals, T)
        t = [x.reshape((axis_size, D) + x.shape[1:]) for x in t]
        return (o, t), ([False] * len(o), [True] * len(t))

    return dual


def steps(model, params, state, n_steps: int, threads: int | None = None, probe=False):
    """``n_steps`` steps of ``state`` with the native kernel (inside or outside jit).

    Forward mode: under ``jax.jvp`` / ``jax.jacfwd`` (float64 grains) the kernel runs on
    dual numbers carrying the tangents of every real input (the parameter tables, dt,
    gravity, x, v, w, a, the pair and wall histories, bridge volumes, walls) to those of
    every real output, up to 4 directions per run (more: several runs); contact, Coulomb cap,
    bond and list-rebuild branches follow the value, as ``jax.jvp`` of the JAX engine does.
    The first use builds a second library (``build(jvp=True)``). Reverse mode
    (``jax.grad``) is not defined: use the JAX engine (:func:`dem_jax.rollout`).

    probe: also return the last step's intermediate fields by stage (the ``probe_*``
    outputs of :mod:`.interface`, prefix dropped): ``D_n`` (C,), ``n`` (C, 3)
    (pair_geometry), ``torque_i``, ``torque_j`` (C, 3) (pair_laws), ``pair_sum`` (N, 6)
    (scatter: [F, T] per grain), ``total_sum`` (N, 6) (after wall_contacts), in the order of
    the returned list; in 2D n (C, 2), the moments (C, 1) and the sums (N, 3) = [F (2), M_z].

    2D scenes (``model.dim == 2``) go to the kernel lifted to z = 0 (vectors (…, 2) →
    (…, 3), spins (…, 1) → (0, 0, ω), walls' z axes 'fixed', a free z axis) and come back
    projected; the state keeps its 2D layout."""
    from jax_md.partition import PartitionErrorCode
    load()
    P, walls, nbrs = state.particles, state.walls, state.nbrs
    dt_ = P.x.dtype
    N, W = P.n, walls.n
    C = nbrs.idx.shape[1]
    i32 = jnp.int32
    laws = model.laws
    spring = laws.tangential == "spring_slider"
    two = model.dim == 2  # disks: lifted to z = 0, spin (0, 0, ω) (engine.cc, 2D scenes)
    up = _lift if two else (lambda a: a)
    upw = _lift_spin if two else (lambda a: a)
    xi = up(state.pair["xi"]) if spring else jnp.zeros((C, 3), dt_)
    wxi = up(state.wall_pair["xi"]) if spring and W else jnp.zeros((N, W, 3), dt_)
    pp, wp, cq = _tables(model, params, dt_)
    f_ = lambda a: jnp.asarray(a).astype(dt_)  # every real input in the grains' precision
    coh, ps = _COHESION[laws.cohesion][0], state.pair
    bond = (jnp.stack([ps["bonded"], ps["V"] if "V" in ps else jnp.zeros_like(ps["bonded"])],
                      -1).astype(dt_) if coh else jnp.zeros((C, 2), dt_))
    # liquid: bridge weights, the grains' reserves
    lm = model.liquid
    weight = f_(ps["weight"]) if "weight" in ps else jnp.zeros((C,), dt_)
    reserve = (f_(state.liquid["reserve"]) if lm is not None else jnp.zeros((N,), dt_))
    space = model.space
    lo, length, periodic = space.lo, space.length, space.periodic
    if two:  # one free layer in z
        lo, length, periodic = (*lo, 0.0), (*length, 1.0), (*periodic, False)
    sc = jnp.concatenate([
        jnp.stack([params.dt, state.t, state.t_err]).astype(dt_),
        up(jnp.asarray(params.gravity)).astype(dt_),
        jnp.reshape(params.mass_factor, (1,)).astype(dt_),
        jnp.asarray(lo, dt_), jnp.asarray(length, dt_),
        jnp.asarray([model.skin, model.cutoff + model.skin], dt_), jnp.zeros((1,), dt_)])
    alarm = state.alarm if state.alarm is not None else jnp.full((2,), -1, i32)
    ints = jnp.concatenate([jnp.stack([state.step, state.since_rebuild, state.n_rebuilds,
                                       state.bad_step]).astype(i32), alarm.astype(i32)])
    drivers = [tuple(dr) + (("fixed",) if two else ()) for dr in walls.drivers]
    drv = np.array([[interface.WALL_DRIVERS.index(a) for a in dr] for dr in drivers],
                   np.int32).reshape(W, 3) if W else np.zeros((0, 3), np.int32)
    wkind = np.array([interface.WALL_KINDS.index(k) for k in (walls.kinds or ("plane",) * W)],
                     np.int32)
    if two:
        w, dw = upw(P.w), upw(P.dw)
    else:
        w = P.w if P.w.shape[1] == 3 else jnp.zeros((N, 3), dt_)
        dw = P.dw if P.dw.shape[1] == 3 else jnp.zeros((N, 3), dt_)
    f = f_
    wf = lambda a: f(up(a))  # a wall's (W, dim) vector, lifted
    drive = (jnp.concatenate([walls.drive, jnp.zeros((W, 1, 3), walls.drive.dtype)], 1)
             if two else walls.drive)
    ins = dict(x=up(P.x), v=f(up(P.v)), w=f(w), a=f(up(P.a)), dw=f(dw), radius=f(P.radius),
               mass=f(P.mass), inertia=f(P.inertia), species=P.species.astype(i32),
               blocked=P.blocked.astype(i32), idx=nbrs.idx.astype(i32),
               ref=f(up(nbrs.reference_position)), xi=f(xi), wall_point=wf(walls.point),
               wall_normal=wf(walls.normal), wall_velocity=wf(walls.velocity),
               wall_driver=jnp.asarray(drv), wall_xi=f(wxi), wall_kind=jnp.asarray(wkind),
               wall_size=f(walls.size), wall_edge=wf(walls.edge), wall_origin=wf(walls.origin),
               wall_accel=wf(walls.accel), wall_drive=f(drive), wall_mass=f(walls.mass),
               pair_table=pp, wall_table=wp, scalars=sc, ints=ints, cohesion_table=cq,
               bond=bond, weight=weight, reserve=reserve, **_clump_inputs(state, two, dt_))
    attrs = dict(n_steps=n_steps, dim=model.dim, normal=int(NORMAL_LAWS[laws.normal].native),
                 damping=0 if laws.damping is None else (2 if laws.damping.allow_attractive
                                                         else 1),
                 tangential=0 if laws.tangential is None
                 else int(TANGENTIAL_LAWS[laws.tangential].native),
                 periodic=sum(1 << k for k, p in enumerate(periodic) if p),
                 n_regen=model.n_regen or 0,
                 threads=int(os.environ.get("DEM_JAX_THREADS") or 0) if threads is None
                 else int(threads), cohesion=coh, probe=int(probe),
                 liquid=0 if lm is None else LIQUID_MODELS[lm.model],
                 liquid_every=0 if lm is None or lm.every is None else int(lm.every))
    S = int(pp.shape[0])
    cl = state.clumps
    K = 0 if cl is None else cl.n
    o = call_kernel(ins, attrs, dict(N=N, C=C, W=W, S=S, Q=C if probe else 0,
                                     M=N if probe else 0, K=K), dt_)
    if two:  # back to the plane: (x, y) components, the spin's z
        down, downw = (lambda a: a[..., :2]), (lambda a: a[..., 2:])
        for k in ("x", "v", "a", "ref", "xi", "wall_point", "wall_velocity", "wall_xi",
                  "wall_accel", "wall_force", "pair_force", "probe_n", "clump_point",
                  "clump_velocity", "clump_accel", "clump_force"):
            o[k] = down(o[k])
        for k in ("w", "dw", "wall_torque", "probe_torque_i", "probe_torque_j"):
            o[k] = downw(o[k])
        for k in ("probe_pair_sum", "probe_total_sum"):  # [F (2), M_z]
            o[k] = o[k][:, jnp.array([0, 1, 5])]
    x, v, w_, a, dw_ = (o[k] for k in ("x", "v", "w", "a", "dw"))
    sco, io = o["scalars"], o["ints"]
    slot = lambda slots, name: [n for n, _ in slots].index(name)  # one-long slots
    io_ = lambda name: io[slot(interface.INTS_OUT, name)]
    overflow = io_("overflow") > 0
    nbrs = dataclasses.replace(
        nbrs, idx=o["idx"].astype(nbrs.idx.dtype), reference_position=o["ref"],
        error=nbrs.error.update(PartitionErrorCode.NEIGHBOR_LIST_OVERFLOW, overflow))
    if not two and P.w.shape[1] != 3:
        w_, dw_ = P.w, P.dw
    P = dataclasses.replace(P, x=x, v=v, w=w_, a=a, dw=dw_)
    walls = (dataclasses.replace(walls, point=o["wall_point"], velocity=o["wall_velocity"],
                                 accel=o["wall_accel"]) if W else walls)
    pair = dict(state.pair, xi=o["xi"]) if spring else dict(state.pair)
    if coh:
        pair["bonded"] = o["bond"][:, 0]
        if "V" in pair:
            pair["V"] = o["bond"][:, 1]
        if "weight" in pair:
            pair["weight"] = o["weight"]
    new = dataclasses.replace(
        state, particles=P, walls=walls, nbrs=nbrs, pair=pair,
        wall_pair=dict(state.wall_pair, xi=o["wall_xi"]) if spring and W else state.wall_pair,
        pair_out={"F_n": o["pair_F_n"], "force": o["pair_force"]}, wall_force=o["wall_force"],
        wall_torque=o["wall_torque"], t=sco[slot(interface.SCALARS_OUT, "t")],
        t_err=sco[slot(interface.SCALARS_OUT, "t_err")], step=io_("step"),
        since_rebuild=io_("since_rebuild"), n_rebuilds=io_("n_rebuilds"),
        bad_step=io_("bad_step"),
        liquid=state.liquid if lm is None else dict(state.liquid, reserve=o["reserve"]),
        clumps=cl if cl is None else dataclasses.replace(
            cl, point=o["clump_point"], velocity=o["clump_velocity"], accel=o["clump_accel"]),
        clump_force=state.clump_force if cl is None or not n_steps else o["clump_force"],
        alarm=None if state.alarm is None else jnp.stack([io_("overlap_step"),
                                                          io_("hop_step")]))
    # each leaf keeps its dtype (e.g. a float64 clock or reference with float32 grains)
    new = jax.tree_util.tree_map(lambda n, o: n.astype(o.dtype), new, state)
    if probe:
        return new, {k[len("probe_"):]: v for k, v in o.items() if k.startswith("probe_")}
    return new


def _clump_inputs(state, two, dt_):
    """The kernel's clump inputs (interface ``clump_*``; K = 0 rows without clumps), lifted to
    z = 0 in 2D (the z axis 'fixed')."""
    cl, N = state.clumps, state.particles.n
    if cl is None:
        z = lambda *sh: jnp.zeros(sh, dt_)
        return dict(clump_point=z(0, 3), clump_velocity=z(0, 3), clump_origin=z(0, 3),
                    clump_accel=z(0, 3), clump_drive=z(0, 3, 3), clump_mass=z(0),
                    clump_driver=jnp.zeros((0, 3), jnp.int32),
                    clump_member=jnp.full((N,), -1, jnp.int32), clump_offset=z(N, 3))
    up = (lambda a: _lift(jnp.asarray(a).astype(dt_))) if two else (
        lambda a: jnp.asarray(a).astype(dt_))
    drive = cl.drive.astype(dt_)
    if two:
        drive = jnp.concatenate([drive, jnp.zeros((cl.n, 1, 3), dt_)], 1)
    drv = np.array([[interface.WALL_DRIVERS.index(a) for a in tuple(dr) + (("fixed",) if two
                                                                           else ())]
                    for dr in cl.drivers], np.int32).reshape(cl.n, 3)
    return dict(clump_point=up(cl.point), clump_velocity=up(cl.velocity),
                clump_origin=up(cl.origin), clump_accel=up(cl.accel), clump_drive=drive,
                clump_mass=cl.mass.astype(dt_), clump_driver=jnp.asarray(drv),
                clump_member=cl.member.astype(jnp.int32), clump_offset=up(cl.offset))


def rollout(model, params, state, n_frames: int, steps_per_frame: int, observe=None):
    """:func:`dem_jax.integrate.rollout` on the native engine: (final state, stacked
    observations after each frame; default positions). Forward-differentiable: ``jax.jvp``
    and ``jax.jacfwd`` with respect to the parameter tables (``params.species``,
    ``params.walls``, dt, gravity) and the state's real fields (x, v, w, pair history, ...)
    run the kernel on dual numbers (float64 grains; see :func:`steps`). Not reverse mode."""
    observe = observe or (lambda s: s.particles.x)

    def outer(s, _):
        s = steps(model, params, s, steps_per_frame)
        return s, observe(s)

    return jax.lax.scan(outer, state, None, length=n_frames)


@functools.partial(jax.jit, static_argnames=("model", "max_frames", "steps_per_frame", "observe"))
def run_frames(model, params, state, n_frames, max_frames, steps_per_frame, observe):
    """Same contract as :func:`dem_jax.integrate.run_frames`, native steps."""
    obs0 = observe(state)
    buf = jax.tree_util.tree_map(lambda o: jnp.zeros((max_frames,) + o.shape, o.dtype), obs0)

    def frame(k, carry):
        s, b = carry
        s = steps(model, params, s, steps_per_frame)
        b = jax.tree_util.tree_map(lambda B, o: B.at[k].set(o), b, observe(s))
        return s, b

    return jax.lax.fori_loop(0, n_frames, frame, (state, buf))
