"""Batched direct-shear runs: every (water content, normal stress, bridge seed) of a yield-locus
campaign in ONE jitted, ``vmap``ped call of the JAX engine, optionally sharded over
``jax.devices()``.

The runs share one dry texture (the thesis's protocol, §3.3.2.1), one Model and one parameter
set; what differs lives in the state, so the states are stacked along a leading batch axis:

* the liquid: V_ℓ(w) = w m_s / ρ_ℓ (eq. 3.10) distributed on the texture by RAY (eqs. 3.2–3.3,
  :func:`dem_jax.liquid.distribute`); w = 0 is the dry run (no bridge; the Model carries the
  capillary law, which then adds nothing); the seed picks which eligible pairs are bonded
  when ``liquid.bridge_density`` < 1 (with 1 every eligible pair is, and the seed changes
  nothing);
* the lid force F = σ S − m_lid g.

Each run follows :func:`dem_jax.scenes.direct_shear.shear`'s schedule (rest under the load with
the driven half held, then shear), so a batched run equals the single run of the scene
(:func:`dem_jax.scenes.direct_shear.run_config` with the JAX engine) to round-off. What the
batch does not do: the in-run integrity alarms and neighbour-list re-allocation of
:meth:`dem_jax.Simulation.run` — an overflowed list is detected after the call, the capacity
raised and the whole batch redone.
"""

from __future__ import annotations

import copy
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from dem_jax import analysis, liquid as dliq, neighbor
from dem_jax.integrate import refresh_accelerations, rollout
from dem_jax.scenes import direct_shear as ds


def stack_states(states):
    """Stack states of identical structure and shapes along a new leading axis."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *states)


def _unstack(tree, k):
    return jax.tree_util.tree_map(lambda a: a[k], tree)


@dataclasses.dataclass
class ShearSweep:
    """Results of :func:`shear_sweep`, one row per run (water content w, normal stress σ,
    bridge seed), rows ordered w-major then σ then seed.

    w, sigma, seed (R,); dl, tau, Z_L, eta, dh (R, frames) [m, Pa, –, –, m]: shear
    displacement, τ = T/S, liquid coordination Z_L = 2 N_b / N, cohesion index
    η = ⟨|F_n^−|⟩/⟨F_n^+⟩ (eq. 3.9, as :func:`dem_jax.analysis.cohesion_index`) and lid
    displacement of each frame; tau_steady (R,) [Pa] the mean over δℓ ≥ window ⟨D⟩; loci:
    per water content the Mohr–Coulomb fit (:class:`dem_jax.analysis.MohrCoulombFit`) of its
    runs (all σ and seeds; None with a single σ); c [Pa], tan_phi, Z_L_mean, eta_mean (W,)
    over ``water_contents`` (Z_L and η averaged over the steady frames of the w's runs);
    n_devices used; capacity of the pair list."""

    w: np.ndarray
    sigma: np.ndarray
    seed: np.ndarray
    dl: np.ndarray
    tau: np.ndarray
    Z_L: np.ndarray
    eta: np.ndarray
    dh: np.ndarray
    tau_steady: np.ndarray
    water_contents: np.ndarray
    loci: list
    c: np.ndarray
    tan_phi: np.ndarray
    Z_L_mean: np.ndarray
    eta_mean: np.ndarray
    n_devices: int
    capacity: int


def _observe(info, N):
    lid, drv, up = info["lid"], info["driven"], info["upper"]

    def observe(s):
        idx = s.nbrs.idx
        listed = idx[0] < N
        b = listed & (s.pair["bonded"] > 0) & (s.pair["V"] > 0)
        return dict(x_drive=s.walls.point[drv, 0], T=s.wall_force[up, 0],
                    y_lid=s.walls.point[lid, 1], Z_L=2.0 * jnp.sum(b) / N,
                    eta=cohesion_index(s.pair_out["F_n"], listed))

    return observe


def cohesion_index(F_n, listed):
    """η = ⟨|F_n^−|⟩ / ⟨F_n^+⟩ (eq. 3.9) of the listed pairs, traceable: F_n (C,) [N] the
    last normal force of each list column (> 0 repulsive), listed (C,) its validity. 0
    without attractive forces, inf with attractive but no compressive ones (as
    :func:`dem_jax.analysis.cohesion_index`)."""
    neg = listed & (F_n < 0)
    pos = listed & (F_n > 0)
    n_neg, n_pos = jnp.sum(neg), jnp.sum(pos)
    m_neg = jnp.sum(jnp.where(neg, -F_n, 0.0)) / jnp.maximum(n_neg, 1)
    m_pos = jnp.sum(jnp.where(pos, F_n, 0.0)) / jnp.maximum(n_pos, 1)
    return jnp.where(n_neg == 0, 0.0, jnp.where(n_pos == 0, jnp.inf, m_neg / m_pos))


def _shard(tree, n_dev):
    """Place the leading axis across the first ``n_dev`` devices."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec
    mesh = Mesh(np.array(jax.devices()[:n_dev]), ("batch",))
    sh = NamedSharding(mesh, PartitionSpec("batch"))
    return jax.device_put(tree, sh)


MODES = ("vmap", "map")


def batched(one, mode="vmap", n_dev=1):
    """The jitted batched form of ``one`` (a state -> outputs function) over a leading axis.

    'vmap': every run of the batch steps in lockstep (``jax.vmap``); a conditional stage
    (neighbour-list rebuild, liquid events and redistribution: ``lax.cond``) becomes a
    select, so each run pays for both branches at every step. 'map': the runs follow one
    another inside the call (``lax.map``; on several devices each device maps over its share,
    ``jax.shard_map``), the conditions stay branches — faster on a CPU (see
    benchmarks/sweep_batched.py)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "vmap":
        return jax.jit(jax.vmap(one))
    if n_dev == 1:
        return jax.jit(lambda b: jax.lax.map(one, b))
    from jax.sharding import Mesh, PartitionSpec
    mesh = Mesh(np.array(jax.devices()[:n_dev]), ("batch",))
    return jax.jit(jax.shard_map(lambda b: jax.lax.map(one, b), mesh=mesh,
                                 in_specs=PartitionSpec("batch"),
                                 out_specs=PartitionSpec("batch"), check_vma=False))


class Runner:
    """One run of the batch as a pure function of its initial state, :meth:`one`
    (rest under the load with the driven half held, then shear, as
    :func:`dem_jax.scenes.direct_shear.shear`), and the initial ``state(w, sigma)`` of each run
    on the texture ``tex``. The Model is wet (its list range covers ``w_max``) for every run."""

    def __init__(self, cfg, tex, w_max):
        c = copy.deepcopy(cfg)
        c["liquid"]["w"] = float(w_max)
        c["output"]["engine"] = "jax"
        sim, self.info = ds.build(c, tex)
        self.w_max = float(w_max)
        self.cfg, self.model, self.params, self.base = cfg, sim.model, sim.params, sim.state
        self.m_s = float(np.sum(np.asarray(self.base.particles.mass)))
        self.n_settle, self.every, self.n_frames = ds.schedule(cfg, self.info,
                                                                float(self.params.dt))
        self.observe = _observe(self.info, self.base.particles.n)

    def state(self, w, sigma, seed=None):
        """The initial state at water content w, normal stress sigma [Pa] and bridge
        selection seed (default the config's ``sample.seed``)."""
        lq = self.cfg["liquid"]
        seed = self.cfg["sample"]["seed"] if seed is None else int(seed)
        st = dliq.distribute(self.model, self.base,
                             float(dliq.volume_from_water_content(w, self.m_s)),
                             bridge_density=lq["bridge_density"], seed=seed,
                             theta=lq["theta"])
        return refresh_accelerations(self.model, self.params,
                                     ds.set_load(st, self.info, float(sigma)))

    def one(self, s):
        """(final state, observations per frame, lid height at the start of shear [m])."""
        model, params = self.model, self.params
        if self.n_settle:
            s, vx = ds.hold(s)
            s = rollout(model, params, s, 1, self.n_settle, lambda q: q.t)[0]
            s = ds.release(s, vx)
        final, obs = rollout(model, params, s, self.n_frames, self.every, self.observe)
        return final, obs, s.walls.point[self.info["lid"], 1]

    def grow(self, capacity_multiplier):
        """A longer pair list (after an overflow), pair state carried by key."""
        b = self.base
        nb, ps = neighbor.reallocate(self.model, b.nbrs, b.particles.x, b.pair,
                                     capacity_multiplier,
                                     min_capacity=int(1.5 * neighbor.capacity(b.nbrs)) + 1)
        self.base = dataclasses.replace(b, nbrs=nb, pair=ps, pair_out={
            k: jnp.zeros((nb.idx.shape[1],) + v.shape[1:], v.dtype)
            for k, v in b.pair_out.items()})


def shear_sweep(cfg, water_contents, sigmas, texture=None, devices=None, progress=False,
                capacity_multiplier=1.5, seeds=None, mode="vmap", runner=None) -> ShearSweep:
    """Run the direct shear test of scene config ``cfg`` (validated, see
    :data:`dem_jax.scenes.direct_shear.SCHEMA`) at every w in ``water_contents`` × σ [Pa] in
    ``sigmas`` × bridge seed in ``seeds`` (default: the config's ``sample.seed``), in one
    batched call; returns a :class:`ShearSweep`. The precision is the texture's (float32
    positions give a float32 run).

    texture: a texture dict from :func:`~dem_jax.scenes.direct_shear.prepare_texture` (made
    from ``cfg`` when None). devices: number of devices to shard the batch over (default all
    of ``jax.devices()``; the batch is padded with copies of its last run to a multiple).
    mode: 'vmap' (default; the runs in lockstep) or 'map' (the runs one after the other in
    the same call, conditional stages kept as branches), see :func:`batched`; both give the
    same results. runner: a :class:`Runner` of ``cfg`` and the texture to reuse (its
    ``w_max`` must cover ``water_contents``; ``texture`` is then ignored).
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    ws = np.asarray(water_contents, float).ravel()
    ss = np.asarray(sigmas, float).ravel()
    if ws.size < 1 or ss.size < 1:
        raise ValueError("water_contents and sigmas must each hold at least one value")
    if np.any(ws < 0) or np.any(ws > 0.2) or not np.all(np.isfinite(ws)):
        raise ValueError(f"water_contents must be in [0, 0.2] (pendular range), got {ws}")
    if not np.all(ss > 0):
        raise ValueError(f"sigmas must be > 0 (Pa), got {ss}")
    seeds = [cfg["sample"]["seed"]] if seeds is None else list(np.ravel(seeds))
    if not seeds or any(int(q) != q or q < 0 for q in seeds):
        raise ValueError(f"seeds must be whole numbers >= 0, at least one, got {seeds}")
    seeds = [int(q) for q in seeds]
    if runner is not None and ws.max() > runner.w_max:
        raise ValueError(f"runner was built for w <= {runner.w_max}, got water_contents "
                         f"up to {ws.max()}")
    tex = texture if texture is not None or runner is not None else \
        ds.prepare_texture(cfg, progress=progress)
    n_dev = len(jax.devices()) if devices is None else int(devices)
    if not 1 <= n_dev <= len(jax.devices()):
        raise ValueError(f"devices must be in [1, {len(jax.devices())}], got {devices}")
    grid = [(w, s, q) for w in ws for s in ss for q in seeds]
    runner = runner if runner is not None else Runner(cfg, tex, max(ws.max(), 1e-6))
    info = runner.info

    while True:
        states = [runner.state(w, s, q) for w, s, q in grid]
        R = len(states)
        pad = (-R) % n_dev
        batch = stack_states(states + [states[-1]] * pad)
        if n_dev > 1:
            batch = _shard(batch, n_dev)
        final, obs, y0 = batched(runner.one, mode, n_dev)(batch)
        if not bool(np.any(np.asarray(final.nbrs.did_buffer_overflow)[:R])):
            break
        capacity_multiplier *= 1.5  # the list overflowed in some run: more room, redo
        runner.grow(capacity_multiplier)
    base = runner.base
    obs = jax.tree_util.tree_map(lambda a: np.asarray(a)[:R], obs)
    y0 = np.asarray(y0)[:R, None]
    S, d_mean = info["section"], info["d_mean"]
    x0 = float(np.asarray(base.walls.point)[info["driven"], 0])
    dl = obs["x_drive"] - x0
    upper_driven = info["driven"] == info["upper"]
    tau = (-obs["T"] if upper_driven else obs["T"]) / S
    steady = dl >= cfg["shear"]["window"] * d_mean
    tau_steady = np.array([tau[k][steady[k]].mean() for k in range(R)])
    wcol, scol, qcol = (np.array(c) for c in zip(*grid))
    loci, cs, tans, zl, et = [], [], [], [], []
    for w in ws:
        m = wcol == w
        zl.append(float(obs["Z_L"][m][:, steady[m][0]].mean()))
        et.append(float(obs["eta"][m][:, steady[m][0]].mean()))
        if ss.size >= 2:
            fit = analysis.mohr_coulomb_fit(scol[m], tau_steady[m])
            loci.append(fit)
            cs.append(fit.c)
            tans.append(fit.tan_phi)
        else:
            loci.append(None)
            cs.append(np.nan)
            tans.append(np.nan)
    return ShearSweep(w=wcol, sigma=scol, seed=qcol, dl=dl, tau=tau, Z_L=obs["Z_L"],
                      eta=obs["eta"], dh=obs["y_lid"] - y0, tau_steady=tau_steady,
                      water_contents=ws, loci=loci, c=np.array(cs), tan_phi=np.array(tans),
                      Z_L_mean=np.array(zl), eta_mean=np.array(et), n_devices=n_dev,
                      capacity=neighbor.capacity(base.nbrs))
