"""Host-side driver: chunks of jitted rollouts, overflow recovery, NaN detection, progress,
HDF5/VTU output and checkpoints (what is recorded: :mod:`dem_jax.recording`; set-up and
integrity checks: :mod:`dem_jax.checks`).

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
from .state import Particles, PlaneWalls, float_dtypes, no_walls
from .timestep import check_tangential_stability, check_time_step, critical_time_step
from .timestep import tangential_stability as _tangential_stability
from .checks import IntegrityError, as_int as _as_int, check_alarm as _check_alarm  # noqa: F401 (re-export)
from .checks import check_geometry as _check_geometry, check_overwrite as _check_overwrite
from .checks import param_changes as _param_changes
from .recording import DEFAULT_FIELDS, FIELDS, _concat_frames, observer  # noqa: F401 (re-export)


def interaction_range(laws, species, bridge_volume=None, R_max=None) -> float:
    """Largest gap D_n [m] at which a law of ``laws`` can act between grains (0 for contact
    laws): the largest ``Law.range`` of its laws (laws/registry.py), e.g. the rupture or
    formation distance of a cohesion law (eq. 2.11 for capillary bridges; ``bridge_volume``
    [m³] is the largest bridge expected with a liquid model); for normal='jkr_simplified'
    the largest JKR rupture distance (eq. 2.6, R_eff = R_max/2 [m]), so a stretched bond
    stays listed; with a solid joint the traction stretch at rupture (eqs. 2.12–2.13)."""
    return max([0.0] + [law.range(species, bridge_volume, R_max) for law in laws.laws()
                        if law.range is not None])


ENGINES = ("auto", "jax", "native")


_WARNED = []


def _as_dtype(tree, dtype):
    """``tree`` with its floating-point leaves in ``dtype``."""
    def cast(a):
        if hasattr(a, "dtype") and jnp.issubdtype(a.dtype, jnp.floating) and a.dtype != dtype:
            return jnp.asarray(a, dtype)
        return a
    return jax.tree_util.tree_map(cast, tree)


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
               max_bridge_volume=None, clumps=None, engine=None, max_overlap=0.5,
               unused="warn", unstable="warn"):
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

        Set-up checks (``ValueError`` naming the particles and the wall): every grain inside
        its walls and inside ``space`` on its non-periodic axes, and no initial overlap
        (grain–grain or grain–wall) beyond ``max_overlap`` × the smaller radius (None: no
        check). Parameters that none of the laws uses: ``unused`` = 'warn' (default),
        'raise' or 'ignore'. Walls and clumps take the precision of the particles.

        Explicit bound of the tangential law's stick branch
        (:func:`dem_jax.timestep.tangential_stability`, :meth:`tangential_stability`): for
        every species pair and species–wall pair, with the lightest (most compliant) grain
        of each species, S = K_t δt (c_1 + c_2) for the regularized Coulomb law (eq. 2.16,
        K_t [N·s/m]) and S = δt √(K_t (c_1 + c_2)) for the spring slider (K_t [N/m]),
        c = (1/m + R²/I)/κ_m per grain (3.5/m for spheres, 3/m for disks; 0 for a wall that
        does not yield); S > 2 is unstable under velocity Verlet (the contacts chatter).
        ``unstable`` = 'warn' (default: a RuntimeWarning naming the pair, K_t, δt, S and the
        largest stable K_t and δt), 'raise' (ValueError) or 'ignore'. The largest S is
        recorded in the HDF5 output of :meth:`run` (attributes ``tangential_S``,
        ``tangential_S_pair``).
        """
        if unstable not in ("warn", "raise", "ignore"):
            raise ValueError(f"unstable must be 'warn', 'raise' or 'ignore', got {unstable!r}")
        laws = InteractionModel() if laws is None else laws
        if not isinstance(laws, InteractionModel):
            raise TypeError(f"laws must be a dj.InteractionModel (e.g. dj.InteractionModel("
                            f"'linear', dj.Damping(), tangential='spring_slider')), got "
                            f"{laws!r}")
        if not isinstance(particles, Particles):
            raise TypeError(f"particles must be dj.Particles (dj.make_particles), got "
                            f"{type(particles).__name__}")
        dim = particles.dim
        dtype = particles.x.dtype
        walls = walls if walls is not None else no_walls(dim, dtype)
        if walls.point.shape[-1] != dim:
            raise ValueError(f"walls are {walls.point.shape[-1]}D but particles are {dim}D")
        walls = _as_dtype(walls, dtype)  # e.g. float32 grains with x64 enabled
        clumps = None if clumps is None else _as_dtype(clumps, dtype)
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
            wet_mask = np.ones(particles.n, bool) if wet is None else np.asarray(wet)
            if wet_mask.shape != (particles.n,):
                raise ValueError(f"wet must be a boolean mask of shape ({particles.n},) (one "
                                 f"entry per grain), got shape {wet_mask.shape}")
            wet_mask = wet_mask.astype(bool)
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

        # the tables are validated first: the list range is computed from them
        params = make_params(laws, n_species, walls.n, species or {}, wall_params, dt=1.0,
                             gravity=gravity, mass_factor=mass_factor, dim=dim,
                             dtype=particles.x.dtype, unused=unused)
        V_range = max_bridge_volume
        if liquid is not None and V_range is None:
            V_range = liquid.V_max if liquid.V_max else 8.0 * V_total / max(particles.n, 1)
        model = build(V_range)
        dt_c = critical_time_step(laws, params, particles, v_max=v_max)
        if dt_fraction is None:
            dt_fraction = laws.dt_fraction
        dt = dt_fraction * dt_c if dt is None else dt
        if not float(dt) > 0:
            raise ValueError(f"dt must be > 0 (s), got {dt}")
        check_time_step(float(dt), dt_c, dt_warn_fraction)
        params = dataclasses.replace(params, dt=jnp.asarray(float(dt), particles.x.dtype))
        state = init_state(model, params, particles, walls, clumps=clumps)
        _check_geometry(model, state, max_overlap)
        check_tangential_stability(
            _tangential_stability(laws, params, state.particles, state.walls, state.clumps),
            unstable, stacklevel=2)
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

    def tangential_stability(self):
        """The explicit-step numbers S of the tangential law's stick branch for this
        Simulation's grains, walls, clumps and parameters, largest first
        (:func:`dem_jax.timestep.tangential_stability`; stable for S < 2)."""
        st = self.state
        return _tangential_stability(self.model.laws, self.params, st.particles, st.walls,
                                     st.clumps)

    def _stability_attrs(self):
        try:
            rows = self.tangential_stability()
        except (TypeError, ValueError):  # e.g. batched parameter tables: nothing recorded
            return {}
        if not rows:
            return {}
        return {"tangential_S": rows[0]["S"], "tangential_S_pair": rows[0]["pair"]}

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
            progress=True, output=None, attrs=None, frames_per_chunk=None, vtu=None,
            overwrite=False):
        """Advance ``n_steps`` steps, recording ``fields`` every ``every`` steps.

        output: optional HDF5 path (a frame is flushed as soon as it is computed; units,
        model and parameters as attributes, :func:`dem_jax.io.simulation_trajectory_writer`);
        vtu: optional (directory, stem): a ParaView series of grains, walls and contact
        network written frame by frame, whatever ``fields`` holds
        (:class:`dem_jax.io.VtuSeriesWriter`); an existing file is replaced only with
        ``overwrite=True``. Per-pair fields (``pair_*``) have the list's capacity; frames
        recorded before a re-allocation are padded with empty slots (index N, zeros).
        Returns {field: np.ndarray (n_frames, ...)}.
        """
        n_steps = _as_int(n_steps, "n_steps", 1)
        every = n_steps if every is None else _as_int(every, "every", 1)
        if frames_per_chunk is not None:
            frames_per_chunk = _as_int(frames_per_chunk, "frames_per_chunk", 1)
        if isinstance(fields, str):
            fields = (fields,)
        _check_overwrite(output, overwrite)
        if vtu is not None:
            if len(vtu) != 2:
                raise ValueError(f"vtu must be (directory, stem), got {vtu!r}")
            _check_overwrite(os.path.join(vtu[0], f"{vtu[1]}.pvd"), overwrite)
        if n_steps < 1 or every < 1 or n_steps % every:
            raise ValueError(f"n_steps ({n_steps}) must be a positive multiple of every ({every})")
        fields = tuple(fields)
        dtype = self.state.particles.x.dtype  # one precision: a mixed one fails in the scan
        bad = float_dtypes(self.params, dtype, "params") + float_dtypes(self.state, dtype, "state")
        if bad:
            raise ValueError(f"every floating-point leaf of sim.params and sim.state must be in "
                             f"the particles' precision {dtype.name}; got {', '.join(bad[:5])}")
        # the ParaView series needs its own fields whatever the caller records
        observed = fields + tuple(f for f in dio.VTU_FIELDS if vtu is not None and f not in fields)
        observe = observer(observed)
        n_frames = n_steps // every
        if frames_per_chunk is None:
            # about 2000 steps per chunk, and at most ~64 MB of buffered observations;
            # independent of n_steps so that one compilation serves every run() call
            per = sum(int(np.prod(np.shape(v))) * 8 for v in
                      jax.tree_util.tree_leaves(jax.eval_shape(observe, self.state)))
            frames_per_chunk = max(1, min(-(-2000 // every), (64 << 20) // max(per, 1)))
        writer = vtu_writer = None
        if output is not None:
            writer = dio.simulation_trajectory_writer(output, self.model, self.params, self.state,
                                                      every, {**self._stability_attrs(),
                                                              **(attrs or {})})
        if vtu is not None:
            vtu_writer = dio.simulation_vtu_writer(*vtu, self.model)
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
                self.state = new
                for f in fields:
                    out[f].append(obs[f])
                for r in range(k):  # each frame is on disk before the next chunk runs
                    if writer is not None:
                        writer.append({f: obs[f][r] for f in fields if obs[f] is not None})
                    if vtu_writer is not None:
                        vtu_writer.write_observation({f: None if obs[f] is None else obs[f][r]
                                                      for f in dio.VTU_FIELDS}, new, self.params)
                done += k
                if bar is not None:
                    bar.update(k * every)
        finally:
            if bar is not None:
                bar.close()
            if writer is not None:
                writer.close()
        n = self.state.particles.n
        return {f: _concat_frames(f, v, n) for f, v in out.items()}

    # -- checkpoints -----------------------------------------------------------------
    def save(self, path, overwrite=False):
        """Write the full state, the parameters and the list capacities to ``path`` (atomic
        replace); :meth:`load` restores them. ``overwrite=False`` refuses an existing file."""
        _check_overwrite(path, overwrite)
        nb = self.state.nbrs
        cap = {"pairs": np.int32(nb.idx.shape[1]),  # 32 bit: loads without x64
               "cells": np.int32(-1 if nb.cell_list_capacity is None else nb.cell_list_capacity),
               "multiplier": np.float32(self.capacity_multiplier)}
        dio.save_pytree(path, {"state": self.state, "params": self.params, "capacity": cap})

    def load(self, path, params=True):
        """Restore a checkpoint written by :meth:`save` into a Simulation of the same set-up
        (same grains, walls and laws; e.g. a fresh :meth:`create` in a new process): the
        neighbour list takes the checkpoint's capacity whatever it grew to, and a resumed
        run continues bit-identically.

        params: True (default) takes the checkpoint's parameters (dt, tables, gravity, ...),
        with a warning naming those that differ from this Simulation's; False keeps this
        Simulation's parameters (the state only is restored)."""
        import h5py

        if params not in (True, False):
            raise ValueError(f"params must be True (the checkpoint's) or False (keep these), "
                             f"got {params!r}")
        with h5py.File(os.fspath(path), "r") as f:
            shapes = {k: f[k].shape for k in f.keys()}
            cap = {k: f[f"['capacity']['{k}']"][()] for k in ("pairs", "cells", "multiplier")
                   if f"['capacity']['{k}']" in f}
        state = self.state
        key = "['state'].nbrs.idx"
        if key in shapes and tuple(shapes[key]) != tuple(state.nbrs.idx.shape):
            state = self._resized_template(state, shapes)
        nb = state.nbrs
        if "cells" in cap and int(cap["cells"]) >= 0 and nb.cell_list_capacity is not None:
            state = dataclasses.replace(state, nbrs=dataclasses.replace(
                nb, cell_list_capacity=int(cap["cells"])))
        like = {"state": state, "params": self.params}
        if cap:
            like["capacity"] = {k: np.zeros((), v.dtype) for k, v in cap.items()}
        tree = dio.load_pytree(path, like)
        if "multiplier" in cap:
            self.capacity_multiplier = float(cap["multiplier"])
        self.state = tree["state"]
        if params:
            changed = _param_changes(self.params, tree["params"])
            if changed:
                warnings.warn("Simulation.load: the checkpoint's parameters replace this "
                              f"Simulation's: {'; '.join(changed)} (load(path, params=False) "
                              "keeps them)", UserWarning, stacklevel=2)
            self.params = tree["params"]
        return self

    def _resized_template(self, state, shapes):
        """``state`` with its per-pair leaves (list, pair state, pair outputs) of the shapes
        stored in a checkpoint (their values come from the file)."""
        def resize(prefix, tree):
            leaves, treedef = jax.tree_util.tree_flatten_with_path(tree)
            out = []
            for kp, leaf in leaves:
                name = "['state']" + prefix + jax.tree_util.keystr(kp)  # as io._leaf_name
                name = name.replace("%", "%25").replace("/", "%2F")
                sh = shapes.get(name)
                out.append(leaf if sh is None or tuple(sh) == np.shape(leaf)
                           else jnp.zeros(sh, leaf.dtype))
            return jax.tree_util.tree_unflatten(treedef, out)

        C = int(shapes["['state'].nbrs.idx"][1])
        nb = dataclasses.replace(state.nbrs, idx=jnp.zeros((2, C), state.nbrs.idx.dtype),
                                 max_occupancy=C)
        return dataclasses.replace(state, nbrs=nb, pair=resize(".pair", state.pair),
                                   pair_out=resize(".pair_out", state.pair_out))
