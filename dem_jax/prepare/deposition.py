"""Gravity deposition (thesis §3.2.2.2, first phase): neighbour-list reservation for the
dense end state, random agitation, settling to a kinetic-energy criterion."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .. import analysis
from .sizes import solid_volume

def reserve_neighbors(sim, phi=0.64, margin=None):
    """Size the neighbour list of ``sim`` for the grains packed at compacity ``phi``.

    A deposit starts loose and ends dense: rather than growing the list (each growth
    recompiles and redoes a chunk), allocate it once for a dense state, and let the first
    step rebuild it at the true positions. The stand-in dense state is a Poisson cloud of the
    grains in their current footprint at ``margin`` × ``phi`` (default margin 1.3 in 3D, 1.6
    in 2D): its pairs within the list radius and its fullest cell exceed those of a packing
    at ``phi`` by about that margin. ``phi``: in 2D an area fraction (about 0.84).
    Returns the new capacity (pairs)."""
    from .. import neighbor

    st = sim.state
    P = st.particles
    x, R = np.asarray(P.x), np.asarray(P.radius)
    dim = P.dim
    margin = (1.3 if dim == 3 else 1.6) if margin is None else float(margin)
    if not margin >= 1:
        raise ValueError(f"margin must be >= 1, got {margin}")
    V_s = solid_volume(R, dim)
    lo, hi = x.min(0), x.max(0)
    span = np.maximum(hi - lo, 2.0 * R.max())
    S = float(np.prod(np.delete(span, 1)))
    span[1] = min(span[1], V_s / (S * phi * margin))
    cloud = lo + np.random.default_rng(0).uniform(size=x.shape) * span
    nb, ps = neighbor.reallocate(sim.model, st.nbrs, jnp.asarray(cloud, P.x.dtype), st.pair, 1.0)
    C = nb.idx.shape[1]
    po = {k: jnp.zeros((C,) + v.shape[1:], v.dtype) for k, v in st.pair_out.items()}
    sim.state = dataclasses.replace(st, nbrs=nb, pair=ps, pair_out=po,
                                    since_rebuild=jnp.zeros_like(st.since_rebuild))
    return C


def finish_bar(bar, status):
    """Complete a progress bar whose run ended before its planned total (criterion met)."""
    bar.total = bar.n
    bar.set_postfix_str(f"{bar.postfix or ''} {status}".strip(), refresh=False)
    bar.refresh()


def _ke_reference(sim, ke_tol, d_mean=None):
    """ke_tol × m̄ g d̄ [J] (m̄, d̄ the mean grain mass and diameter)."""
    P = sim.state.particles
    g = float(np.linalg.norm(np.asarray(sim.params.gravity))) or 9.81
    d = 2.0 * float(np.mean(np.asarray(P.radius))) if d_mean is None else float(d_mean)
    return ke_tol * float(np.mean(np.asarray(P.mass))) * g * d


def agitate(sim, speed, duration, every=100, seed=0):
    """Random agitation to disorder the lattice before the deposit: for ``duration`` [s],
    every ``every`` steps the free grains get random velocities (normal, rms ``speed`` [m/s]
    per axis). (§4.2.1 disorders the lattice with a cohesion force acting at a distance during
    the first hundred steps; random velocities serve the same purpose without a cohesion
    law.) Returns the number of steps run."""
    if not speed >= 0 or not duration >= 0:
        raise ValueError(f"agitation speed (m/s) and duration (s) must be >= 0, "
                         f"got {speed}, {duration}")
    dt = float(sim.params.dt)
    n_chunks = int(np.ceil(duration / (every * dt))) if speed > 0 else 0
    rng = np.random.default_rng(seed)
    for _ in range(n_chunks):
        P = sim.state.particles
        v = rng.normal(0.0, speed, P.v.shape)
        v = jnp.where(P.blocked[:, None], P.v, jnp.asarray(v, P.v.dtype))
        sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(P, v=v))
        sim.run(every, every=every, fields=("t",), progress=False)
    return n_chunks * every


def deposit(sim, ke_tol=1e-4, max_time=0.4, min_time=0.02, check_every=1000, d_mean=None,
            agitate_speed=0.0, agitate_time=0.0, seed=0, fields=("t", "x", "v", "wall_force"),
            on_frame=None, progress=True, desc=None):
    """Settle ``sim`` under gravity until the mean kinetic energy per grain is below
    ``ke_tol`` × m̄ g d̄ (after at least ``min_time`` [s]) or ``max_time`` [s] has passed.

    Optionally starts with :func:`agitate` (``agitate_speed`` [m/s], ``agitate_time`` [s]).
    The state is checked every ``check_every`` steps; ``on_frame(frame)`` receives the
    ``fields`` of each check ({name: array}). Returns dict(steps, time [s], ke_ratio
    (KE/reference), converged).
    """
    n = sim.state.particles.n
    dt = float(sim.params.dt)
    ke_ref = _ke_reference(sim, ke_tol, d_mean)
    steps = agitate(sim, agitate_speed, agitate_time, seed=seed) if agitate_speed > 0 else 0
    n_max = int(np.ceil(max_time / dt / check_every)) * check_every
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=n_max, unit="step", desc=desc or f"deposit N={n}")
    done, ratio = 0, np.inf
    try:
        while done < n_max:
            r = sim.run(check_every, every=check_every, fields=fields, progress=False)
            done += check_every
            if on_frame is not None:
                on_frame({k: v[-1] for k, v in r.items()})
            ratio = analysis.kinetic_energy(sim.state) / n / ke_ref
            if bar is not None:
                bar.update(check_every)
                bar.set_postfix(ke_ratio=f"{ratio:.2g}")
            if ratio < 1.0 and done * dt > min_time:
                break
        if bar is not None:  # ended by the criterion: the bar ends at 100 %, not at 34 %
            finish_bar(bar, "converged" if ratio < 1.0 else "max_time reached")
    finally:
        if bar is not None:
            bar.close()
    return dict(steps=steps + done, time=(steps + done) * dt, ke_ratio=ratio,
                converged=bool(ratio < 1.0))
