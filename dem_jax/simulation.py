"""Host-side driver: chunks of jitted rollouts, overflow recovery, NaN detection, progress,
HDF5/VTU output and checkpoints.

Between chunks (never inside one) the driver
  * checks the neighbour-list overflow flag: on overflow the chunk is discarded, the list
    is re-allocated with more capacity at the chunk's start state (pair state carried by
    key) and the chunk is redone, so the physics never depends on the capacity;
  * checks for non-finite values and raises ``FloatingPointError`` with the step index and
    the offending particles;
  * writes frames, updates the progress bar and optionally checkpoints.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from . import io as dio
from . import native, neighbor
from .integrate import init_state, run_frames
from .laws.model import InteractionModel
from .model import Model
from .params import make_params
from .space import Space, free
from .state import Particles, PlaneWalls, no_walls
from .timestep import check_time_step, critical_time_step

FIELDS = {
    "x": lambda s: s.particles.x,
    "v": lambda s: s.particles.v,
    "w": lambda s: s.particles.w,
    "q": lambda s: s.particles.q,
    "t": lambda s: s.t,
    "wall_force": lambda s: s.wall_force,
    "wall_point": lambda s: s.walls.point,
    "wall_velocity": lambda s: s.walls.velocity,
    "wall_torque": lambda s: s.wall_torque,
    "clump_point": lambda s: None if s.clumps is None else s.clumps.point,
    "clump_force": lambda s: s.clump_force,
    "pair_idx": lambda s: s.nbrs.idx,
    "pair_force": lambda s: s.pair_out["force"],
    "pair_F_n": lambda s: s.pair_out["F_n"],
    "pair_bonded": lambda s: s.pair.get("bonded"),
    "pair_V": lambda s: s.pair.get("V"),
    "pair_joint": lambda s: s.pair.get("joint"),  # 1.0: intact solid joint
    "reserve": lambda s: s.liquid.get("reserve"),
    "liquid_total": lambda s: _liquid_total(s),
}


def _liquid_total(s):
    from .liquid import total
    return total(s) if s.liquid else None
DEFAULT_FIELDS = ("t", "x", "v", "w", "wall_force")


@functools.lru_cache(maxsize=None)
def observer(fields: tuple):
    """A hashable observe function returning {name: value} for names of :data:`FIELDS`."""
    bad = [f for f in fields if f not in FIELDS]
    if bad:
        raise ValueError(f"unknown output fields {bad}; accepted: {sorted(FIELDS)}")

    def observe(s):
        return {f: FIELDS[f](s) for f in fields}

    return observe


def interaction_range(laws, species, bridge_volume=None, R_max=None) -> float:
    """Largest gap D_n [m] at which a law of ``laws`` can act (0 for contact laws): the
    rupture or formation distance of the cohesion law (eq. 2.11 for capillary bridges;
    ``bridge_volume`` [m³] is the largest bridge expected with a liquid model); for
    normal='jkr_simplified' the largest JKR rupture distance (eq. 2.6, R_eff = R_max/2 [m],
    largest w_adh, smallest K_jkr), so a stretched bond stays listed; with a solid joint
    the traction stretch at rupture, max Fn_rupt / min Psi_n_trac (eqs. 2.12–2.13)."""
    mx = lambda k: float(np.max(np.asarray(species.get(k, 0.0), float)))
    r_n = 0.0
    if laws.normal == "jkr_simplified":
        if R_max is None:
            raise ValueError("interaction_range needs R_max (m) for normal='jkr_simplified'")
        K_min = float(np.min(np.asarray(species.get("K_jkr", np.inf), float)))
        if K_min > 0:  # (bad values are reported by make_params)
            r_n = float((0.5 * R_max * (6 * np.pi * mx("w_adh")) ** 2 / (4 * K_min**2)) ** (1 / 3))
    if laws.joint is not None:  # a solid joint stretched from D_0 = 0 breaks at Fn_rupt/Psi_n_trac
        P_min = float(np.min(np.asarray(species.get("Psi_n_trac", np.inf), float)))
        if P_min > 0:  # (bad values are reported by make_params)
            r_n = max(r_n, mx("Fn_rupt") / P_min)
    if laws.cohesion is None:
        return r_n
    if laws.cohesion == "capillary":
        V = mx("V_b")
        return max(r_n, mx("D_form"), (1.0 + 0.5 * mx("theta")) * V ** (1.0 / 3.0))
    if laws.cohesion == "capillary_liquid":
        V = float(bridge_volume or 0.0)
        return max(r_n, mx("D_form"), (1.0 + 0.5 * mx("theta")) * V ** (1.0 / 3.0))
    return max(r_n, mx("D_form"), mx("D_rupt"))


ENGINES = ("auto", "jax", "native")


class IntegrityError(RuntimeError):
    """The run left the range where the contact model means anything (finite values, but
    wrong physics): grains interpenetrating beyond a radius, or moving so far in one step
    that contacts can be missed."""


def _check_alarm(state, params):
    ov, hop = (int(a) for a in np.asarray(state.alarm))
    dt = float(params.dt)
    if ov >= 0 and (hop < 0 or ov < hop):  # the earliest of the two
        raise IntegrityError(
            f"a grain overlapped another grain or a wall by more than the smaller radius at "
            f"step {ov}: the time "
            f"step (dt = {dt:.3g} s) is too large for the stiffness or the impact speed, or "
            "the initial overlaps are too large; reduce dt (dj.critical_time_step) "
            "(set sim.checks = False to run on regardless)")
    if hop >= 0:
        raise IntegrityError(
            f"a grain moved more than half its radius in one step at step {hop} (dt = "
            f"{dt:.3g} s): contacts can be missed (grains passing through each other or "
            "through walls); reduce dt (set sim.checks = False to run on regardless)")
_WARNED = []


def _pair_fill(name, n):
    """Value of an empty slot of a per-pair field: the list's own sentinel index N for
    ``pair_idx``, 0 otherwise."""
    return n if name == "pair_idx" else 0


def _pad_pairs(name, a, n, shape):
    """Pad the per-pair field ``a`` (a frame or a block of frames) with empty slots up to
    ``shape`` (the capacity of the neighbour list only grows during a run)."""
    if not name.startswith("pair_") or shape is None or a.shape == tuple(shape):
        return a
    pad = [(0, int(t) - int(c)) for c, t in zip(a.shape, shape)]
    return np.pad(a, pad, constant_values=_pair_fill(name, n))


def _concat_frames(name, chunks, n):
    """Frames of the chunks of one run as one array; per-pair fields recorded before and
    after a list re-allocation are padded to the largest capacity with empty slots."""
    if not chunks or chunks[0] is None:
        return None
    if name.startswith("pair_"):
        shape = np.max([c.shape for c in chunks], axis=0)
        chunks = [_pad_pairs(name, c, n, (c.shape[0], *shape[1:])) for c in chunks]
    return np.concatenate(chunks)


def writer_shapes(writer, name):
    """Frame shape of ``name`` in an HDF5 trajectory writer (None before its first frame)."""
    shapes = getattr(writer, "_shapes", None)
    return None if not shapes or name not in shapes else shapes[name]


def _check_writer_widths(writer, obs, n):
    """The HDF5 frames of a per-pair field have the width of the first frame: a list grown
    beyond it cannot be written in that layout; stop before the state advances."""
    for f, v in obs.items():
        want = writer_shapes(writer, f)
        if v is None or want is None or not f.startswith("pair_"):
            continue
        if any(c > w for c, w in zip(v.shape[1:], want)):
            raise ValueError(
                f"output: the neighbour list grew to {v.shape[1:]} during the run, beyond the "
                f"{tuple(want)} of the HDF5 field {f!r} (first frame); the frames written so "
                "far are in the file and the simulation stopped before the lost chunk. Size "
                "the list first (dj.prepare.reserve_neighbors, or a larger "
                "capacity_multiplier), or record per-pair fields without output=")


class Simulation:
    """A run: static :class:`Model`, traced :class:`Params` and the current state.

    Low-level use: ``Simulation(model, params, state)``. Common set-ups: :meth:`create`.
    """

    def __init__(self, model: Model, params, state):
        self.model, self.params, self.state = model, params, state
        self.capacity_multiplier = model.capacity_multiplier
        self.n_reallocations = 0
        self.engine = os.environ.get("DEM_JAX_ENGINE", "auto")
        #: stop with IntegrityError when grains interpenetrate beyond the smaller radius or
        #: a grain moves more than half its radius in one step (see SimState.alarm)
        self.checks = True
        self.liquid_volume = None  # V_ℓ [m³] of a wet sample made by create()

    @classmethod
    def create(cls, particles: Particles, laws: InteractionModel | None = None, species=None,
               walls: PlaneWalls | None = None, wall_params=None, dt=None, gravity=None,
               space: Space | None = None, skin=None, n_regen=None, orientation=False,
               mass_factor=1.0, dt_fraction=None, dt_warn_fraction=0.1, v_max=1.0,
               capacity_multiplier=1.5, liquid=None, liquid_volume=None, water_content=None,
               bridge_density=1.0, seed=0, wet=None, bridge_temperature=0.0,
               max_bridge_volume=None, clumps=None, engine=None):
        """Build a simulation from particles, laws, parameter tables and walls.

        species / wall_params: parameter tables (see :func:`dem_jax.params.make_params`).
        dt [s]: default ``dt_fraction`` × Δt_c (:func:`~dem_jax.critical_time_step`; for
        Hertz-like laws the impact duration at ``v_max`` [m/s]); ``dt_fraction`` defaults to
        0.05 (linear, plastic laws) and 0.02 (Hertz, simplified JKR): the cheapest settings
        that reach 1e-3 relative accuracy with margin in benchmarks/time_to_accuracy.py (wall
        impact 1.5e-4 at 0.05 Δt_c; a Hertz impact at v_max 1.3e-3 at 0.05 t_c, 1.8e-4 at
        0.02). A warning is issued when dt exceeds ``dt_warn_fraction`` × Δt_c. gravity: default (0, −9.81[, 0]) m/s² (Y vertical).
        space: default a free domain bounding the grains and walls. skin: default 0.1 × the
        largest diameter. n_regen: optional forced rebuild period (steps). clumps: rigid
        clumps of grains (:func:`dem_jax.make_clumps`). engine: 'auto' | 'jax' | 'native'
        (see :attr:`engine`).

        Wet samples (§3.1): ``liquid`` a :class:`~dem_jax.liquid.Liquid` model with
        ``laws.cohesion == 'capillary_liquid'``, and exactly one of ``liquid_volume`` V_ℓ
        [m³] or ``water_content`` w (eq. 3.10, over the mass of the ``wet`` grains, all
        by default). The liquid is distributed by :func:`dem_jax.liquid.distribute`
        (``bridge_density``, ``seed``, ``bridge_temperature``, ``wet``). The list range
        covers the rupture distance of ``max_bridge_volume`` [m³] (default: twice the
        largest initial bridge, or V_max for GRAVn); a bridge stretched beyond the list
        range breaks there, its liquid going to the reserves (never lost).
        """
        laws = laws or InteractionModel()
        dim = particles.dim
        walls = walls if walls is not None else no_walls(dim, particles.x.dtype)
        if walls.point.shape[-1] != dim:
            raise ValueError(f"walls are {walls.point.shape[-1]}D but particles are {dim}D")
        R_max = float(np.max(np.asarray(particles.radius)))
        skin = 0.2 * R_max if skin is None else float(skin)
        if space is None:
            x = np.asarray(particles.x)
            wp = np.asarray(walls.point)
            pts = np.concatenate([x, wp, wp + np.asarray(walls.edge)]) if walls.n else x
            lo, hi = pts.min(0) - 2 * R_max, pts.max(0) + 2 * R_max
            space = free(tuple(lo), tuple(hi))
        if gravity is None:
            gravity = np.zeros(dim)
            gravity[1] = -9.81
        n_species = int(np.max(np.asarray(particles.species))) + 1
        V_total = None
        if liquid is not None:
            mass = np.asarray(particles.mass, float)
            wet_mask = np.ones(particles.n, bool) if wet is None else np.asarray(wet, bool)
            if (liquid_volume is None) == (water_content is None):
                raise ValueError("a wet sample needs exactly one of liquid_volume (m^3) or "
                                 "water_content (-)")
            if liquid_volume is not None:
                V_total = float(liquid_volume)
                if not V_total >= 0:
                    raise ValueError(f"liquid_volume must be >= 0 (m^3), got {liquid_volume}")
            else:
                from .liquid import volume_from_water_content
                V_total = float(volume_from_water_content(water_content, mass[wet_mask].sum()))

        def build(V_range):
            return Model(space=space, laws=laws, n_walls=walls.n, orientation=orientation,
                         cutoff=2.0 * R_max + interaction_range(laws, species or {}, V_range,
                                                                R_max=R_max),
                         skin=skin, n_regen=n_regen, capacity_multiplier=capacity_multiplier,
                         liquid=liquid)

        V_range = max_bridge_volume
        if liquid is not None and V_range is None:
            V_range = liquid.V_max if liquid.V_max else 8.0 * V_total / max(particles.n, 1)
        model = build(V_range)
        params = make_params(laws, n_species, walls.n, species or {}, wall_params, dt=1.0,
                             gravity=gravity, mass_factor=mass_factor, dim=dim,
                             dtype=particles.x.dtype)
        dt_c = critical_time_step(laws, params, particles, v_max=v_max)
        if dt_fraction is None:
            dt_fraction = 0.02 if laws.normal in ("hertz", "jkr_simplified") else 0.05
        dt = dt_fraction * dt_c if dt is None else dt
        if not float(dt) > 0:
            raise ValueError(f"dt must be > 0 (s), got {dt}")
        check_time_step(float(dt), dt_c, dt_warn_fraction)
        params = dataclasses.replace(params, dt=jnp.asarray(float(dt), particles.x.dtype))
        state = init_state(model, params, particles, walls, clumps=clumps)
        if liquid is None:
            sim = cls(model, params, state)
            if engine is not None:
                sim.engine = engine
            return sim
        from . import liquid as dliq
        theta = float(np.max(np.asarray(params.species["theta"])))
        wetting = dict(bridge_density=bridge_density, seed=seed, temperature=bridge_temperature,
                       theta=theta, wet=wet)
        state = dliq.distribute(model, state, V_total, **wetting)
        if max_bridge_volume is None and not liquid.V_max:
            V_big = 2.0 * float(np.max(np.asarray(state.pair["V"]), initial=0.0))
            if V_big > V_range:  # widen the list to the bridges actually present
                model = build(V_big)
                state = dliq.distribute(model, init_state(model, params, particles, walls,
                                                          clumps=clumps), V_total, **wetting)
        sim = cls(model, params, state)
        sim.liquid_volume = V_total
        if engine is not None:
            sim.engine = engine
        return sim

    # -- running ---------------------------------------------------------------------
    @property
    def engine(self) -> str:
        """'auto' (default; also ``$DEM_JAX_ENGINE``): the native engine
        (:mod:`dem_jax.native`) when it covers the scene and can be built, else the JAX
        engine; 'jax'; 'native' (an error when it does not cover the scene)."""
        return self._engine

    @engine.setter
    def engine(self, value):
        if value not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {value!r}")
        self._engine = value

    def engine_used(self) -> str:
        """The engine :meth:`run` uses for this scene: 'native' or 'jax'."""
        if self._engine == "jax":
            return "jax"
        why = native.unsupported(self.model, self.state)
        if why is not None:
            if self._engine == "native":
                raise ValueError(f"engine='native' does not cover this scene ({why}); use "
                                 "engine='jax' or 'auto'")
            return "jax"
        try:
            native.load()
        except native.NativeUnavailable as e:
            if self._engine == "native":
                raise
            if not _WARNED:
                _WARNED.append(True)
                warnings.warn(f"native engine unavailable, using the JAX engine: {e}",
                              RuntimeWarning, stacklevel=3)
            return "jax"
        return "native"

    def _chunk(self, state, n_frames, max_frames, every, observe):
        frames = native.run_frames if self.engine_used() == "native" else run_frames
        while True:
            new, obs = frames(self.model, self.params, state, n_frames, max_frames, every,
                              observe)
            if not neighbor.overflowed(new.nbrs):
                return new, obs
            # Overflow: discard the chunk (its physics misses pairs: no alarm is read from
            # it), grow the list at the chunk's start, redo it. The
            # new capacity covers the pairs at the overflowed end state and is at least
            # 1.5 × the old one, so the loop terminates.
            self.capacity_multiplier *= 1.5
            self.n_reallocations += 1
            C_old = neighbor.capacity(state.nbrs)
            C_end = neighbor.capacity(neighbor.allocate(self.model, new.particles.x,
                                                        self.capacity_multiplier))
            target = max(int(1.5 * C_old) + 1, C_end)
            nb, ps = neighbor.reallocate(self.model, state.nbrs, state.particles.x, state.pair,
                                         self.capacity_multiplier, min_capacity=target)
            cells_old = state.nbrs.cell_list_capacity or 0
            if neighbor.capacity(nb) <= C_old and (nb.cell_list_capacity or 0) <= cells_old:
                raise RuntimeError(f"neighbour list cannot grow beyond {C_old} pairs "
                                   f"({cells_old} per cell)")
            C = nb.idx.shape[1]
            po = {k: jnp.zeros((C,) + v.shape[1:], v.dtype) for k, v in state.pair_out.items()}
            liq = state.liquid
            if self.model.liquid is not None:  # bridges not in the new list keep their liquid
                from .liquid import released_by_drop
                rel = released_by_drop(state.nbrs.idx, nb.idx, state.pair,
                                       state.particles.radius, state.particles.n)
                liq = dict(liq, reserve=liq["reserve"] + rel)
            state = dataclasses.replace(state, nbrs=nb, pair=ps, pair_out=po, liquid=liq,
                                        since_rebuild=jnp.zeros_like(state.since_rebuild))

    def run(self, n_steps: int, every: int | None = None, fields=DEFAULT_FIELDS,
            progress=True, output=None, attrs=None, frames_per_chunk=None, vtu=None):
        """Advance ``n_steps`` steps, recording ``fields`` every ``every`` steps.

        output: optional HDF5 path (a frame is flushed as soon as it is computed);
        vtu: optional (directory, stem) for a ParaView series of the recorded frames.
        Returns {field: np.ndarray (n_frames, ...)}.
        """
        n_steps = int(n_steps)
        every = n_steps if every is None else int(every)
        if n_steps < 1 or every < 1 or n_steps % every:
            raise ValueError(f"n_steps ({n_steps}) must be a positive multiple of every ({every})")
        fields = tuple(fields)
        observe = observer(fields)
        n_frames = n_steps // every
        if frames_per_chunk is None:
            # about 2000 steps per chunk, and at most ~64 MB of buffered observations;
            # independent of n_steps so that one compilation serves every run() call
            per = sum(int(np.prod(np.shape(v))) * 8 for v in
                      jax.tree_util.tree_leaves(jax.eval_shape(observe, self.state)))
            frames_per_chunk = max(1, min(-(-2000 // every), (64 << 20) // max(per, 1)))
        writer = None
        if output is not None:
            P = self.state.particles
            static = {"radius": np.asarray(P.radius), "mass": np.asarray(P.mass),
                      "species": np.asarray(P.species)}
            meta = {"dt": float(self.params.dt), "every": every, "dim": self.model.dim,
                    "laws": str(self.model.laws), **(attrs or {})}
            writer = dio.TrajectoryWriter(output, attrs=meta, static=static)
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=n_steps, unit="step", desc="dem_jax", smoothing=0.1)
        out = {f: [] for f in fields}
        done = 0
        try:
            while done < n_frames:
                k = min(frames_per_chunk, n_frames - done)
                new, obs = self._chunk(self.state, k, frames_per_chunk, every, observe)
                bad = int(new.bad_step)
                if bad >= 0:
                    P = new.particles
                    ok = np.all(np.isfinite(np.asarray(P.x)), 1) & np.all(np.isfinite(np.asarray(P.v)), 1)
                    idx = np.nonzero(~ok)[0]
                    raise FloatingPointError(
                        f"non-finite positions/velocities appeared at step {bad} "
                        f"(particles {idx[:20].tolist()}{' ...' if idx.size > 20 else ''}); "
                        "reduce dt or check initial overlaps")
                if self.checks and new.alarm is not None:
                    _check_alarm(new, self.params)
                obs = jax.tree_util.tree_map(lambda o: np.asarray(o)[:k], obs)
                if writer is not None:
                    _check_writer_widths(writer, obs, new.particles.n)
                self.state = new
                for f in fields:
                    out[f].append(obs[f])
                if writer is not None:
                    for r in range(k):
                        writer.append({f: _pad_pairs(f, obs[f][r], new.particles.n,
                                                     writer_shapes(writer, f))
                                       for f in fields if obs[f] is not None})
                done += k
                if bar is not None:
                    bar.update(k * every)
        finally:
            if bar is not None:
                bar.close()
            if writer is not None:
                writer.close()
        n = self.state.particles.n
        res = {f: _concat_frames(f, v, n) for f, v in out.items()}
        if vtu is not None and "x" in fields:
            directory, stem = vtu
            pdata = {k: res[k] for k in ("v", "w") if k in fields}
            dio.write_vtu_series(directory, stem, res["x"], np.asarray(self.state.particles.radius),
                                 point_data=pdata, times=res.get("t"))
        return res

    # -- checkpoints -----------------------------------------------------------------
    def save(self, path):
        """Write the full state to ``path`` (atomic replace); :meth:`load` restores it."""
        dio.save_pytree(path, {"state": self.state, "params": self.params})

    def load(self, path):
        """Restore a state saved by :meth:`save` from a Simulation of the same set-up
        (same model and list capacity); a resumed run continues bit-identically."""
        tree = dio.load_pytree(path, {"state": self.state, "params": self.params})
        self.state, self.params = tree["state"], tree["params"]
        return self
