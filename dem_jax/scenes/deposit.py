"""Gravity deposition of a polydisperse sample in a box (the README's main job).

Grains with diameters uniform in [d_min, d_max] are placed on a loose cubic lattice in a
box with five frictional walls (open top), given small random velocities, and settle under
gravity with linear contact, viscous damping and spring–slider Coulomb friction until the
kinetic energy per grain falls below ``ke_tol`` × m̄ g d̄ (or ``max_time`` is reached).
Writes an HDF5 trajectory and a ParaView series; returns compacity and coordination.

Run: ``dem-jax deposit --out out/deposit`` or ``python -m dem_jax.scenes.deposit``.
"""

from __future__ import annotations

import os
import time

import numpy as np

from .. import analysis, prepare
from ..laws.damping import alpha_from_restitution
from ..laws.model import Damping, InteractionModel
from ..simulation import Simulation
from ..state import box_walls, make_particles


def lattice_sample(n, d_min, d_max, width, seed=0, gap=1.05):
    """n grains on a cubic lattice (spacing gap × d_max) filling a square column of side
    ``width`` from the floor up; diameters uniform in [d_min, d_max]. Returns (x, R, lo, hi)."""
    rng = np.random.default_rng(seed)
    a = gap * d_max
    per_side = int(width // a)
    if per_side < 1:
        raise ValueError(f"width ({width} m) must hold at least one grain of d_max={d_max} m")
    layers = int(np.ceil(n / per_side**2))
    g = np.stack(np.meshgrid(np.arange(per_side), np.arange(layers), np.arange(per_side),
                             indexing="ij"), -1).reshape(-1, 3)
    g = g[np.lexsort((g[:, 2], g[:, 0], g[:, 1]))][:n]  # fill bottom layers first
    x = (g + 0.5) * a
    x[:, [0, 2]] += 0.5 * (width - per_side * a)
    R = 0.5 * rng.uniform(d_min, d_max, n)
    x += rng.uniform(-1, 1, x.shape) * 0.5 * (a - 2 * R[:, None]) * 0.5
    lo = np.zeros(3)
    hi = np.array([width, (layers + 2) * a, width])
    return x, R, lo, hi


def deposit(n=3000, d_min=0.8e-3, d_max=1.2e-3, density=2500.0, K_n=1e3, restitution=0.5,
            mu=0.4, dt=None, dt_fraction=0.1, max_time=0.4, ke_tol=1e-4, check_every=1000, seed=0,
            out=None, vtu=True, progress=True, width=None):
    """Deposit ``n`` grains; returns a dict with compacity, coordination and timings.

    Parameters are SI: diameters [m], density [kg/m³], K_n [N/m] (K_t = 2/7 K_n), the
    normal restitution sets α_n (eq. 2.58), μ the grain and wall friction, dt [s] (default
    ``dt_fraction`` = 10 % of Δt_c, the upper end of the thesis's 5–10 %), max_time [s] of
    physical time. The soft default K_n = 1e3 N/m keeps overlaps below 1e-4 d under the
    bed's weight while allowing a large step.
    """
    width = width or 15 * 1.05 * d_max
    x, R, lo, hi = lattice_sample(n, d_min, d_max, width, seed)
    rng = np.random.default_rng(seed + 1)
    P = make_particles(x, R, density=density, velocity=rng.normal(0, 0.01, x.shape))
    laws = InteractionModel("linear", Damping(), tangential="spring_slider")
    species = dict(K_n=K_n, alpha_n=float(alpha_from_restitution(restitution)), mu=mu,
                   K_t=2.0 / 7.0 * K_n)
    sim = Simulation.create(P, laws=laws, species=species, walls=box_walls(lo, hi), dt=dt,
                           dt_fraction=dt_fraction)
    dt = float(sim.params.dt)
    h5 = None
    if out:
        os.makedirs(out, exist_ok=True)
        h5 = os.path.join(out, "deposit.h5")
    t0 = time.perf_counter()
    from .. import io as dio
    writer = vtu_writer = None
    recorded = ("t", "x", "v", "w", "wall_force")
    if h5:
        writer = dio.simulation_trajectory_writer(
            h5, sim.model, sim.params, sim.state, check_every,
            attrs=dict(n=n, K_n=K_n, mu=mu, scene="deposit"))
    if out and vtu:  # written frame by frame: a killed run leaves a readable series
        vtu_writer = dio.simulation_vtu_writer(out, "deposit", sim.model)

    def on_frame(frame):
        if writer is not None:
            writer.append({k: frame[k] for k in recorded})
        if vtu_writer is not None:
            vtu_writer.write_observation(frame, sim.state, sim.params)

    try:
        res = prepare.deposit(sim, ke_tol=ke_tol, max_time=max_time, min_time=0.02,
                              check_every=check_every, d_mean=(d_min + d_max) / 2,
                              fields=tuple(dict.fromkeys(recorded + (dio.VTU_FIELDS if vtu_writer else ()))),
                              on_frame=on_frame, progress=progress, desc=f"deposit N={n}")
    finally:
        if writer is not None:
            writer.close()
    done = res["steps"]
    wall_s = time.perf_counter() - t0
    xs = np.asarray(sim.state.particles.x)
    phi = analysis.bed_compacity(xs, R, lo, hi)
    z = analysis.coordination(sim.state)
    z_mech = analysis.coordination(sim.state, exclude_rattlers=True)
    weight = float(np.sum(np.asarray(P.mass)) * 9.81)
    base = float(np.asarray(sim.state.wall_force)[2, 1])  # wall 2 is the floor (y = lo)
    pvd = None if vtu_writer is None else vtu_writer.pvd
    return dict(n=n, steps=done, time=done * dt, dt=dt, wall_s=wall_s,
                particle_steps_per_s=n * done / wall_s, compacity=phi, z=z, z_mechanical=z_mech,
                floor_force_over_weight=-base / weight, h5=h5, pvd=pvd, x=xs, R=R, lo=lo,
                hi=hi)


def run_cli(a):
    """``dem-jax deposit``: ``a`` holds the parsed options (see :mod:`dem_jax.cli`)."""
    res = deposit(n=a.n, out=a.out, max_time=a.max_time, seed=a.seed, vtu=not a.no_vtu)
    print(f"deposited N={res['n']} grains: {res['steps']} steps of {res['dt']:.3g} s "
          f"({res['time']:.3f} s simulated) in {res['wall_s']:.1f} s "
          f"({res['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s)")
    print(f"compacity phi = {res['compacity']:.4f}")
    print(f"mean coordination z = {res['z']:.3f} (without rattlers {res['z_mechanical']:.3f})")
    print(f"floor force / weight = {res['floor_force_over_weight']:.4f}")
    print(f"trajectory: {res['h5']}  ParaView: {res['pvd']}")
    return 0


def main(argv=None):
    """``python -m dem_jax.scenes.deposit [options]`` = ``dem-jax deposit [options]``."""
    from ..cli import scene_main
    return scene_main("deposit", argv)


if __name__ == "__main__":
    raise SystemExit(main())
