"""Compaction to a target compacity under a loaded lid while μ is lowered (thesis §3.2.2.2,
fig. 3.10, eq. 3.7)."""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np

from .. import analysis, drivers
from ..integrate import refresh_accelerations
from .deposition import _ke_reference, finish_bar
from .sizes import solid_volume

# Tolerance on the components of unit normals, compared in float64: a float32 normal is
# exact to about 6e-8, and NumPy 2 compares np.float32(-1) with -1 + 1e-9 in float32 (False).
_AXIS_TOL = 1e-6


def _plane_index(walls, axis, sign):
    """Indices of plane walls whose normal is sign × e_axis."""
    nrm = np.asarray(walls.normal, np.float64)
    return [w for w in range(walls.n) if walls.kinds[w] == "plane"
            and nrm[w, axis] * sign > 1 - _AXIS_TOL]


def _geometry(sim, lid, section, floor_y):
    """(lid index, floor y [m], section S [m²]) given or found from the walls: the lid is
    the plane of normal −Y, the floor the plane of normal +Y, S the product of the distances
    between the planes of normals ±X (and ±Z), or π R_c² of a vertical cylinder wall."""
    W = sim.state.walls
    d = W.dim
    if lid is None:
        tops = _plane_index(W, 1, -1.0)
        if len(tops) != 1:
            raise ValueError(f"lid: give the index of the lid wall (found {len(tops)} plane walls "
                             "with normal -Y)")
        lid = tops[0]
    if not (0 <= int(lid) < W.n and W.kinds[lid] == "plane"
            and np.asarray(W.normal, np.float64)[lid, 1] < -1 + _AXIS_TOL):
        raise ValueError(f"lid must index a plane wall of normal -Y, got {lid}")
    pts = np.asarray(W.point, np.float64)
    if floor_y is None:
        fl = _plane_index(W, 1, 1.0)
        if len(fl) != 1:
            raise ValueError("floor_y: give the floor height (m) (no single plane of normal +Y)")
        floor_y = float(pts[fl[0], 1])
    cyl = [w for w in range(W.n) if W.kinds[w] == "cylinder"
           and abs(np.asarray(W.normal, np.float64)[w, 1]) > 1 - _AXIS_TOL]
    if section is None and d == 3 and len(cyl) == 1:  # a vertical cylinder container
        section = float(np.pi * np.asarray(W.size)[cyl[0], 0] ** 2)
    if section is None:
        section = 1.0
        for ax in [a for a in range(d) if a != 1]:
            lo, hi = _plane_index(W, ax, 1.0), _plane_index(W, ax, -1.0)
            if len(lo) != 1 or len(hi) != 1:
                raise ValueError("section: give the section S (m^2) of the container (its side "
                                 "walls are not two planes per horizontal axis)")
            section *= float(pts[hi[0], ax] - pts[lo[0], ax])
    if not section > 0:
        raise ValueError(f"section must be > 0 (m^2), got {section}")
    return int(lid), float(floor_y), float(section)


def lid_compacity(lid_y, floor_y, section, V_s):
    """φ = V_s / (S h), h = lid_y − floor_y (eq. 3.7)."""
    return V_s / (section * (np.asarray(lid_y) - floor_y))


@dataclasses.dataclass
class Compaction:
    """Result of :func:`compact`. t, phi, mu: histories (one entry per check) of the time
    [s], the lid compacity (eq. 3.7) and the grain–grain μ; phase: 0 loading, 1 friction
    reduction, 2 hold; phi_held: φ at the end of the hold; reached: whether the target was
    reached; lid_force: the Y force of the grains on the lid at the end [N], to compare with
    load + lid_weight [N]; v_max, spin_max: histories of the largest grain speed |v| and
    rotation speed |ω| R [m/s]."""

    sim: object
    t: np.ndarray
    phi: np.ndarray
    mu: np.ndarray
    phase: np.ndarray
    phi_held: float
    reached: bool
    lid: int
    load: float
    lid_weight: float
    lid_force: float
    v_max: np.ndarray
    spin_max: np.ndarray


def compact(sim, target_phi, load, lid=None, section=None, floor_y=None, lid_mass=None,
            tol=0.001, mu_min=0.0, reduce_time=0.05, ramp_time=0.01, hold_time=0.05,
            check_every=200, max_time=1.0, ke_tol=1e-4, reduce_wall_friction=False,
            progress=True):
    """Compact ``sim`` to the compacity ``target_phi`` under a lid loaded by ``load`` [N]
    (thesis §3.2.2.2, fig. 3.10).

    The lid (the plane wall of normal −Y, or index ``lid``) is put on the highest grain and
    made force-driven along Y, X/Z fixed, pressing with ``load`` + its weight. Its mass:
    ``lid_mass`` [kg] (weight ``lid_mass`` g) or, by default, the inertia κ_m m̄ n^(2/3)
    with the true weight m̄ n^(2/3) g (m̄ the mean grain mass, κ_m the mass factor: the
    lid is scaled like the grains, whose inertia is κ_m m and weight m g, §2.3.6.3; the
    applied force makes up the difference). An unscaled lid (m̄ n^(2/3), lighter than one
    grain's inertia κ_m m) on the n_c stiff, damped contacts of a dense loaded sample is an
    explicit oscillator beyond its stability bound, n_c ν_n δt / m_lid > 2 (ν_n = 2α_n
    √(κ_m m K_n), eq. 2.57): with table 3.1 (κ_m = 150, α_n = 0.2, K_n = 1e6 N/m) and δt =
    8e-6 s, 200 beads in 16 mm (n_c ≈ 16) give 3.1 and 400 beads in 20 mm (n_c ≈ 24) 2.9;
    the lid was then thrown off the sample when μ was restored under 120 kPa (φ 0.54 →
    0.22 and back, grains at 2.5 m/s). Scaled, the ratio is 0.02. Phases, checked every
    ``check_every`` steps:
      0. F ramps from 0 to ``load`` over ``ramp_time`` [s], then the sample settles (kinetic
         energy criterion ``ke_tol`` as :func:`deposit`) with the initial friction μ_0;
      1. while φ (eq. 3.7, S = ``section``, h = lid − ``floor_y``; both found from the box
         walls by default) is below target − ``tol``, the grain–grain μ decreases linearly
         towards ``mu_min`` by μ_0 per ``reduce_time`` [s] (μ is a traced parameter: no
         recompilation); the decrease pauses while the compaction still runs on its own
         (φ expected to reach the target at the current μ);
      2. μ_0 is restored and the load held for ``hold_time`` [s].
    ``max_time`` [s] bounds phases 0–1. Returns a :class:`Compaction` (``sim`` advanced).
    """
    if not 0 < float(target_phi) < 1:
        raise ValueError(f"target_phi must be in (0, 1), got {target_phi}")
    if not float(load) >= 0:
        raise ValueError(f"load must be >= 0 (N), got {load}")
    for name, v in (("reduce_time", reduce_time), ("hold_time", hold_time),
                    ("max_time", max_time)):
        if not float(v) > 0:
            raise ValueError(f"{name} must be > 0 (s), got {v}")
    lid, floor_y, section = _geometry(sim, lid, section, floor_y)
    st = sim.state
    P = st.particles
    dim = P.dim
    V_s = solid_volume(P.radius, dim)
    mu0 = sim.params.species["mu"]
    if not float(mu_min) >= 0 or float(mu_min) > float(jnp.min(mu0)):
        raise ValueError(f"mu_min must be in [0, initial mu = {float(jnp.min(mu0))}], got {mu_min}")
    # the lid on the highest grain, at rest, force-driven along Y
    top = float(np.max(np.asarray(P.x)[:, 1] + np.asarray(P.radius)))
    W = st.walls
    pt = np.array(W.point)
    pt[lid, 1] = top
    W = dataclasses.replace(W, point=jnp.asarray(pt, W.point.dtype),
                            origin=jnp.asarray(pt, W.point.dtype),
                            velocity=W.velocity.at[lid].set(0.0), accel=W.accel.at[lid].set(0.0))
    axes = dict(zip("xyz"[:dim], ["fixed"] * dim))
    axes["y"] = drivers.force(0.0)
    g = float(-np.asarray(sim.params.gravity)[1])
    kappa = float(sim.params.mass_factor)
    if lid_mass is None:
        # inertia scaled like the grains' (κ_m m̄ n^(2/3)), weight the true one: a light
        # lid on stiff contacts is an unstable explicit oscillator (see the docstring)
        m_true = float(P.n) ** (2.0 / 3.0) * float(np.mean(np.asarray(P.mass)))
        lid_mass, lid_weight = kappa * m_true, m_true * g
        # the applied force F_a that makes the lid press with F + its true weight:
        # F_a + κ_m m_true g = F + m_true g
        weight_offset = (1.0 - kappa) * m_true * g
    else:
        lid_weight, weight_offset = float(lid_mass) * g, 0.0
    W = drivers.default_masses(drivers.drive(W, lid, mass=lid_mass, **axes), P)
    sim.state = refresh_accelerations(sim.model, sim.params, dataclasses.replace(st, walls=W))

    dt = float(sim.params.dt)
    chunk = check_every * dt
    ke_ref = _ke_reference(sim, ke_tol)
    hist = dict(t=[], phi=[], mu=[], phase=[], v_max=[], spin_max=[])

    def set_load(F):
        W = sim.state.walls
        sim.state = dataclasses.replace(sim.state, walls=dataclasses.replace(
            W, drive=W.drive.at[lid, 1, 0].set(-(F + weight_offset))))

    mu0_walls = sim.params.walls.get("mu")

    def set_mu(mu, scale=1.0):
        p = dataclasses.replace(sim.params, species={**sim.params.species, "mu": mu})
        if reduce_wall_friction and mu0_walls is not None:
            p = dataclasses.replace(p, walls={**p.walls, "mu": mu0_walls * scale})
        sim.params = p

    def advance(phase, mu_now):
        sim.run(check_every, every=check_every, fields=("t",), progress=False)
        phi = float(lid_compacity(float(sim.state.walls.point[lid, 1]), floor_y, section, V_s))
        hist["t"].append(float(sim.state.t)); hist["phi"].append(phi)
        hist["mu"].append(mu_now); hist["phase"].append(phase)
        hist["v_max"].append(float(np.max(np.linalg.norm(np.asarray(sim.state.particles.v,
                                                                   float), axis=1))))
        Pn = sim.state.particles
        hist["spin_max"].append(float(np.max(np.linalg.norm(np.asarray(Pn.w, float), axis=1)
                                             * np.asarray(Pn.radius, float))))
        if bar is not None:
            bar.update(check_every)
            bar.set_postfix(phase=phase, phi=f"{phi:.4f}", mu=f"{mu_now:.3g}")
        return phi

    n_max = int(np.ceil(max_time / chunk))
    n_hold = int(np.ceil(hold_time / chunk))
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=(n_max + n_hold) * check_every, unit="step", desc="compact")
    mu_scale = 1.0  # current μ / μ_0
    target = float(target_phi)
    k = 0
    try:
        # 0. loading
        n_ramp = max(1, int(np.ceil(ramp_time / chunk)))
        phi = np.nan
        while k < n_max:
            set_load(float(load) * min(1.0, (k + 1) / n_ramp))
            phi = advance(0, float(np.max(np.asarray(mu0))))
            k += 1
            ke = analysis.kinetic_energy(sim.state) / P.n
            still = len(hist["phi"]) > 1 and abs(hist["phi"][-1] - hist["phi"][-2]) < 0.1 * tol
            if k >= n_ramp and (ke < ke_ref or still):
                break
        # 1. friction reduction
        d_scale = chunk / float(reduce_time)
        phi_start = phi
        if phi > target + tol:
            warnings.warn(f"compact: the loaded sample (phi = {phi:.4f}) is already denser than "
                          f"target_phi = {target}: lower the load or loosen the deposit")
        while phi < target - tol and k < n_max:
            rate = (hist["phi"][-1] - hist["phi"][-2]) / chunk if len(hist["phi"]) > 1 else 0.0
            stalled = len(hist["phi"]) > 10 and hist["phi"][-1] - hist["phi"][-11] < 0.1 * tol
            if mu_scale == 0.0 and stalled:
                break  # below the target at mu_min and no longer compacting
            # pause the decrease while φ is heading for the target at the current μ;
            # go 4× faster while φ has not started to respond
            if not (rate > 0 and phi + rate * 5 * chunk >= target):
                idle = rate * chunk < 0.2 * tol and phi - phi_start < 0.25 * (target - phi_start)
                boost = 4.0 if idle else 1.0
                mu_scale = max(mu_scale - boost * d_scale, 0.0)
            mu_now = float(mu_min) + (mu0 - float(mu_min)) * mu_scale
            set_mu(mu_now, mu_scale)
            phi = advance(1, float(np.max(np.asarray(mu_now))))
            k += 1
        reached = bool(phi >= target - tol)
        # 2. hold with the initial friction
        set_mu(mu0, 1.0)
        for _ in range(n_hold):
            phi = advance(2, float(np.max(np.asarray(mu0))))
        if bar is not None:
            finish_bar(bar, "held" if reached else "target not reached")
    finally:
        if bar is not None:
            bar.close()
    lid_force = float(np.asarray(sim.state.wall_force)[lid, 1])
    return Compaction(sim=sim, t=np.array(hist["t"]), phi=np.array(hist["phi"]),
                      mu=np.array(hist["mu"]), phase=np.array(hist["phase"]), phi_held=phi,
                      reached=reached, lid=lid, load=float(load), lid_weight=lid_weight,
                      lid_force=lid_force, v_max=np.array(hist["v_max"]),
                      spin_max=np.array(hist["spin_max"]))
