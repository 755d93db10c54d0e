"""Section ``stability``: stress tests of the integrator and of the contact geometry.

Every test reports whether the run stays finite and, when it does not, whether dem_jax stops
with a clear error: ``Simulation.run`` raises ``FloatingPointError("non-finite ... at step K
(particles [...])")`` when a NaN/Inf appears (checked between chunks). A run that returns
non-finite values without raising is reported as ``SILENT NaN`` — an engine bug. A run that
stays finite but leaves the range of the contact model — two grains overlapping by more than
the smaller radius, or a grain moving more than half its radius in one step (contacts can be
missed) — stops with ``dj.IntegrityError("... at step K ...")`` (checked every step, both
engines).

Tests (d = 1 mm, ρ = 2500 kg/m³ unless stated; linear K_n = 1e4 N/m; Hertz E = 1e8 Pa,
ν = 0.3; all undamped and frictionless unless stated):

* ``dt_max`` — largest stable dt as a fraction of Δt_c (the engine's
  ``dj.critical_time_step``: π√(m_eff,min/K_n) for linear, the Hertz impact duration at
  v_max = 1 m/s for Hertz), by bisection on a column of 10 grains resting on a floor under
  gravity, started touching at rest (persistent contacts: the worst case for velocity
  Verlet). A trial of ``n_steps`` steps (1000 quick, 4000 full) is **stable** when it stays
  finite and stays bounded: the largest overlap over the run ≤ 20 δ_s (δ_s the static
  overlap of the bottom contact; the physical motion reaches ≈ 2 δ_s) and the largest
  energy error max|E − E_0| ≤ 1000 E_osc (E = kinetic + gravity + elastic; E_osc = E_0 −
  E_eq the oscillation energy above static equilibrium). An unstable mode grows
  geometrically (the energy error of an unstable trial is 1e10–1e20 E_osc), so the bounds
  only set how many steps a barely unstable dt needs to be caught. The expected limit is
  dt < 2/ω_max, ω_max the highest eigenfrequency of the column's stiffness matrix
  (``theory_fraction``; for Hertz the tangent stiffness at the static loads, and
  ``theory_fraction_2ds`` at twice the static overlaps, which the motion reaches: the limit
  drops by 2^(−1/4)). ``energy_error_ratio_at_max``: max|E − E_0|/E_osc of the largest
  stable trial (≥ 1: accuracy is lost well before stability).
* ``energy_drift`` — 64 grains with random velocities (0.2 m/s) in a closed box (6 walls),
  no gravity, dt = 0.05 Δt_c, 1e6 steps (1e4 in quick): E = Σ ½mv² + elastic energy
  (½K δ² linear, 8/15 E*√R δ^{5/2} Hertz, pairs and walls), relative drift (E_end − E_0)/E_0
  and largest excursion max|E − E_0|/E_0.
* ``polydisperse`` — size ratio 10: big grains (R = 2.5 mm) on a coarse lattice, small ones
  (R uniform in 0.25–0.5 mm) on a fine lattice in the gaps (no overlap), random velocities
  1 m/s, gravity, closed box, peer model (damping, spring–slider friction), default dt
  (5 % of Δt_c of the lightest pair). Reports the listed pairs per grain: the list radius is
  2 R_max + skin for every pair, so small grains carry many candidate pairs.
* ``initial_overlap`` — a lattice whose neighbours overlap by up to 20 % of a radius (peer
  model with damping, linear and Hertz), default dt: finite? largest speed reached?
* ``nan_report`` — far too large dt on purpose: 8 grains in a closed box at dt = 2 Δt_c
  (the energy grows until it overflows: the engine must stop with its FloatingPointError),
  and the open column at dt = 8 Δt_c (the grains are ejected: finite, stopped by the
  integrity check).
* ``coincident`` — two grains with the same centre (pair normal undefined), a pair whose
  centres are 1e-9 R apart, and a duplicated grain inside a small lattice.
* ``fast_impact`` — head-on impacts at 100 and 300 m/s (linear: δ_max = v√(m_eff/K) is 1.6 R
  and 4.9 R, i.e. the grains interpenetrate) and a grain against a wall at 100 m/s; Hertz at
  100 m/s with the default dt (Δt_c at v_max = 1 m/s) and with dt from v_max = 100 m/s.
  Reports the restitution (1 expected, undamped), the largest overlap, and whether the
  grains passed through each other (silently wrong physics, now an IntegrityError).
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

import bench_common as bc

MD_GROUP = "test"  # results.md: one table per test

D = 1e-3
R0 = 0.5 * D
RHO = 2500.0
K_N = 1e4
BOUND_OVERLAP = 20.0  # dt_max: largest overlap over the static one of a stable run
BOUND_ENERGY = 1000.0  # dt_max: largest energy error over E_osc of a stable run
E_H, NU_H = 1e8, 0.3


# -- helpers (inside the child) -------------------------------------------------------------
def _dj():
    import dem_jax as dj
    return dj


def _create(P, laws, species, **kw):
    dj = _dj()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # large dt/Δt_c is the point here
        return dj.Simulation.create(P, laws=laws, species=species, **kw)


def _precision():
    import jax
    return "float64" if jax.config.jax_enable_x64 else "float32"


def _species(kind, damping=False, friction=False):
    sp = dict(K_n=K_N) if kind == "linear" else dict(E=E_H, nu=NU_H)
    if damping:
        sp["alpha_n"] = 0.2
    if friction:
        sp.update(mu=0.5, K_t=2.0 / 7.0 * K_N)
    return sp


def _laws(kind, damping=False, friction=False):
    dj = _dj()
    return dj.InteractionModel(kind, dj.Damping() if damping else None,
                               tangential="spring_slider" if friction else None)


def _estar(E1, nu1, E2, nu2):
    return 1.0 / ((1 - nu1**2) / E1 + (1 - nu2**2) / E2)


def elastic_energy(x, R, kind, walls=()):
    """Elastic energy [J] of all grain pairs and grain–plane contacts (numpy, N ≲ 2000).

    walls: iterable of (point, unit normal)."""
    x = np.asarray(x, float)
    R = np.broadcast_to(np.asarray(R, float), (len(x),))
    dr = x[:, None, :] - x[None, :, :]
    dist = np.sqrt(np.sum(dr * dr, -1))
    iu = np.triu_indices(len(x), 1)
    delta = np.maximum(0.0, (R[:, None] + R[None, :] - dist)[iu])
    Reff = (R[:, None] * R[None, :] / (R[:, None] + R[None, :]))[iu]
    if kind == "linear":
        U = 0.5 * K_N * np.sum(delta**2)
    else:
        U = 8.0 / 15.0 * _estar(E_H, NU_H, E_H, NU_H) * np.sum(np.sqrt(Reff) * delta**2.5)
    for p, n in walls:
        dw = np.maximum(0.0, R - (x - np.asarray(p)) @ np.asarray(n))
        if kind == "linear":
            U += 0.5 * K_N * np.sum(dw**2)
        else:
            U += 8.0 / 15.0 * _estar(E_H, NU_H, E_H, NU_H) * np.sum(np.sqrt(R) * dw**2.5)
    return U


def _max_overlap(x, R, walls=()):
    x = np.asarray(x, float)
    R = np.broadcast_to(np.asarray(R, float), (len(x),))
    dr = x[:, None, :] - x[None, :, :]
    dist = np.sqrt(np.sum(dr * dr, -1))
    ov = R[:, None] + R[None, :] - dist
    np.fill_diagonal(ov, -np.inf)
    m = float(np.max(ov)) if len(x) > 1 else 0.0
    for p, n in walls:
        m = max(m, float(np.max(R - (x - np.asarray(p)) @ np.asarray(n))))
    return max(m, 0.0)


def _try_run(sim, n_steps, every, fields=("x", "v")):
    """Run; returns (trajectory or None, finite, error string, silent_nan)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            tr = sim.run(n_steps, every=every, fields=fields, progress=False)
    except FloatingPointError as e:
        return None, False, f"FloatingPointError: {e}", False
    except Exception as e:  # noqa: BLE001 - reported, not hidden
        return None, False, f"{type(e).__name__}: {e}", False
    finite = all(np.all(np.isfinite(np.asarray(v))) for v in tr.values() if v is not None)
    P = sim.state.particles
    finite &= bool(np.all(np.isfinite(np.asarray(P.x))) and np.all(np.isfinite(np.asarray(P.v))))
    return tr, finite, "", not finite


def _clear(error):
    """Whether an error message names the step (and, for non-finite values, the particles):
    the engine's contract. IntegrityError (dem_jax.simulation) stops a run that stays finite
    but leaves the model's range (overlap beyond a radius, a hop of more than R/2 per step)."""
    if not error:
        return False
    if error.startswith("IntegrityError"):
        return "at step" in error
    return "step" in error and "particles" in error


# -- dt_max: column on a floor ----------------------------------------------------------------
def _column(kind, n_g=10):
    dj = _dj()
    y = R0 + 2 * R0 * np.arange(n_g)
    x = np.stack([np.zeros(n_g), y, np.zeros(n_g)], 1)
    P = dj.make_particles(x, R0, density=RHO)
    walls = dj.plane_walls([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    space = dj.free((-3 * D, -D, -3 * D), (3 * D, (n_g + 3) * D, 3 * D))
    sim = _create(P, _laws(kind), _species(kind), walls=walls, dt=1e-7, space=space,
                  skin=0.2 * D)
    m = float(np.asarray(P.mass)[0])
    dt_c = float(dj.critical_time_step(sim.model.laws, sim.params, P, v_max=1.0))
    # static loads: contact k (k = 0 floor) carries the weight of the n_g − k grains above
    W = m * 9.81 * (n_g - np.arange(n_g))
    if kind == "linear":
        delta = W / K_N
        k_tan = np.full(n_g, K_N)
    else:
        Es_w, Es_g = _estar(E_H, NU_H, E_H, NU_H), _estar(E_H, NU_H, E_H, NU_H)
        Reff = np.r_[R0, np.full(n_g - 1, R0 / 2)]
        Es = np.r_[Es_w, np.full(n_g - 1, Es_g)]
        delta = (3 * W / (4 * Es * np.sqrt(Reff))) ** (2 / 3)
        k_tan = 2 * Es * np.sqrt(Reff * delta)
    # tangent stiffness matrix of the chain (floor spring k_0, springs k_1.. between grains)
    Kmat = np.zeros((n_g, n_g))
    for c in range(n_g):
        if c == 0:
            Kmat[0, 0] += k_tan[0]
        else:
            a, b = c - 1, c
            Kmat[a, a] += k_tan[c]
            Kmat[b, b] += k_tan[c]
            Kmat[a, b] -= k_tan[c]
            Kmat[b, a] -= k_tan[c]
    w_max = float(np.sqrt(np.max(np.linalg.eigvalsh(Kmat / m))))
    # oscillation energy E_osc = E_0 − E_eq: the column starts touching at rest; at static
    # equilibrium grain k sits lower by the overlaps of the contacts 0..k below it
    if kind == "linear":
        U = 0.5 * K_N * delta**2
    else:
        U = 8.0 / 15.0 * Es * np.sqrt(Reff) * delta**2.5
    E_osc = float(m * 9.81 * np.sum(np.cumsum(delta)) - np.sum(U))
    w_2 = w_max if kind == "linear" else w_max * 2 ** 0.25  # k_tan ∝ √δ
    return sim, dt_c, float(delta[0]), (2.0 / w_max, 2.0 / w_2), E_osc


def _column_trial(sim, state0, params0, dt, n_steps, delta_s, E_osc, kind, chunk=100):
    """One trial, in chunks of ``chunk`` steps so that a diverging run stops as soon as it
    leaves the bounds (before its grains fly off and overflow the neighbour list)."""
    import jax.numpy as jnp
    sim.state = state0
    sim.params = dataclasses.replace(params0, dt=jnp.asarray(dt, params0.dt.dtype))
    R = np.asarray(state0.particles.radius, float)
    m = np.asarray(state0.particles.mass, float)
    walls = [(np.zeros(3), np.array([0.0, 1.0, 0.0]))]
    E0 = float(np.sum(m * 9.81 * np.asarray(state0.particles.x, float)[:, 1]))
    ov, dE = 0.0, 0.0
    for _ in range(max(1, n_steps // chunk)):
        tr, finite, err, silent = _try_run(sim, chunk, 5, fields=("x", "v"))
        if not finite:
            return False, dict(error=err, silent_nan=silent, max_overlap_ratio=np.inf,
                               energy_ratio=np.inf)
        for x, v in zip(tr["x"].astype(float), tr["v"].astype(float)):
            ov = max(ov, _max_overlap(x, R, walls))
            E = 0.5 * np.sum(m * np.sum(v * v, 1)) + np.sum(m * 9.81 * x[:, 1]) + \
                elastic_energy(x, R, kind, walls)
            dE = max(dE, abs(E - E0))
        if ov > BOUND_OVERLAP * delta_s or dE > BOUND_ENERGY * E_osc:
            break
    ok = ov <= BOUND_OVERLAP * delta_s and dE <= BOUND_ENERGY * E_osc
    return ok, dict(error="", silent_nan=False, max_overlap_ratio=ov / delta_s,
                    energy_ratio=dE / E_osc)


def dt_max_rows(kind, n_steps, iters):
    sim, dt_c, delta_s, (dt_theory, dt_theory_2), E_osc = _column(kind)
    state0, params0 = sim.state, sim.params
    lo, hi = 0.02, 8.0
    trials = []
    t0 = time.perf_counter()
    ok_lo, info = _column_trial(sim, state0, params0, lo * dt_c, n_steps, delta_s, E_osc, kind)
    trials.append((lo, ok_lo, info))
    ok_hi, info = _column_trial(sim, state0, params0, hi * dt_c, n_steps, delta_s, E_osc, kind)
    trials.append((hi, ok_hi, info))
    if ok_lo and not ok_hi:
        for _ in range(iters):
            mid = np.sqrt(lo * hi)
            ok, info = _column_trial(sim, state0, params0, mid * dt_c, n_steps, delta_s, E_osc, kind)
            trials.append((mid, ok, info))
            lo, hi = (mid, hi) if ok else (lo, mid)
    unstable = [t for t in trials if not t[1]]
    stable_info = max((t for t in trials if t[1]), key=lambda t: t[0], default=(0, 0, dict(
        max_overlap_ratio=np.nan, energy_ratio=np.nan)))[2]
    errs = [t[2]["error"] for t in unstable if t[2]["error"]]
    silent = any(t[2]["silent_nan"] for t in trials)
    n_nonfinite = sum(1 for t in unstable if t[2]["max_overlap_ratio"] == np.inf)
    yield dict(
        test="dt_max", case=f"column_{kind}", precision=_precision(), n_grains=10,
        steps_per_trial=n_steps, dt_c_s=dt_c, dt_max_fraction=round(lo, 4),
        dt_unstable_fraction=round(hi, 4), theory_fraction=round(dt_theory / dt_c, 4),
        theory_fraction_2ds=round(dt_theory_2 / dt_c, 4),

        dt_max_s=lo * dt_c, finite=bool(ok_lo), static_overlap_m=delta_s,
        unstable_trials=len(unstable), nonfinite_trials=n_nonfinite,
        clear_error=all(_clear(e) for e in errs) if errs else "",
        error=errs[0][:200] if errs else "", silent_nan=silent,
        verdict=("SILENT NaN" if silent else
                 f"stable up to {lo:.3f} Δt_c (theory {dt_theory / dt_c:.3f}"
                 f"{'' if kind == 'linear' else f', {dt_theory_2 / dt_c:.3f} at 2 δ_s'}); unstable runs "
                 f"{'raise a clear error' if errs and all(map(_clear, errs)) else 'stay finite with growing overlaps' if not errs else 'raise an unclear error'}"),
        wall_s=round(time.perf_counter() - t0, 2),
        max_overlap_ratio_at_max=round(stable_info["max_overlap_ratio"], 3),
        energy_error_ratio_at_max=round(stable_info["energy_ratio"], 3),
        _series=dict(trials=[(float(r), bool(o), float(min(i["max_overlap_ratio"], 1e30)),
                              float(min(i["energy_ratio"], 1e30)))
                             for r, o, i in trials]))


# -- NaN reporting -----------------------------------------------------------------------------
def nan_report_rows(n_steps):
    """Far too large dt: in a closed box the energy grows until it overflows (the engine must
    raise its FloatingPointError); on an open column the grains are ejected instead."""
    import jax.numpy as jnp
    dj = _dj()
    g = np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * 1.2 * D
    v = np.random.default_rng(0).normal(size=x.shape) * 0.1
    P = dj.make_particles(x, R0, density=RHO, velocity=v)
    walls = dj.box_walls((0, 0, 0), (2.4 * D,) * 3, open_top=False)
    sim = _create(P, _laws("linear"), _species("linear"), walls=walls, dt_fraction=2.0,
                  gravity=(0.0, 0.0, 0.0))
    tr, finite, err, silent = _try_run(sim, 20000, 100, fields=("x",))
    row = dict(test="nan_report", case="closed_box_dt_2dtc", precision=_precision(), n_grains=8,
               steps=20000, finite=finite, error=err[:200], clear_error=_clear(err) if err else "",
               silent_nan=silent)
    row["verdict"] = ("SILENT NaN" if silent else
                      "stops with a clear FloatingPointError naming the step and particles"
                      if _clear(err) else f"stopped with an unclear error: {err[:120]}" if err
                      else "diverged but stayed finite")
    yield row
    sim, dt_c, *_ = _column("linear")
    sim.params = dataclasses.replace(sim.params, dt=jnp.asarray(8 * dt_c, sim.params.dt.dtype))
    tr, finite, err, silent = _try_run(sim, n_steps, 100, fields=("x",))
    row = dict(test="nan_report", case="open_column_dt_8dtc", precision=_precision(), n_grains=10,
               steps=n_steps, finite=finite, error=err[:200], clear_error=_clear(err) if err else "",
               silent_nan=silent, n_reallocations=sim.n_reallocations)
    if tr is not None and finite:
        xm = float(np.max(np.abs(np.asarray(sim.state.particles.x))))
        row.update(max_abs_x_m=xm, verdict=(
            f"UNDETECTED BLOW-UP: finite, grains ejected to |x| = {xm:.3g} m, no error or warning"
            if xm > 1.0 else f"finite, |x| ≤ {xm:.3g} m"))
    else:
        row["verdict"] = ("SILENT NaN" if silent else
                          "stops with a clear FloatingPointError" if _clear(err) else err[:120])
    yield row


# -- energy drift ------------------------------------------------------------------------------
def energy_drift_rows(kind, n_steps, n_frames=200):
    dj = _dj()
    rng = np.random.default_rng(1)
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * 1.5 * D
    L = 6.0 * D
    v = rng.normal(size=x.shape)
    v *= 0.2 / np.sqrt(np.mean(np.sum(v * v, 1)))
    P = dj.make_particles(x, R0, density=RHO, velocity=v)
    walls = dj.box_walls((0, 0, 0), (L, L, L), open_top=False)
    wl = [(np.asarray(p, float), np.asarray(n, float))
          for p, n in zip(np.asarray(walls.point), np.asarray(walls.normal))]
    sim = _create(P, _laws(kind), _species(kind), walls=walls, gravity=(0.0, 0.0, 0.0),
                  dt_fraction=0.05)
    m = np.asarray(P.mass, float)
    every = max(1, n_steps // n_frames)
    t0 = time.perf_counter()
    tr, finite, err, silent = _try_run(sim, every * n_frames, every)
    wall = time.perf_counter() - t0
    row = dict(test="energy_drift", case=f"box64_{kind}", precision=_precision(), n_grains=64,
               steps=every * n_frames, dt_fraction=0.05, finite=finite, error=err[:200],
               clear_error=_clear(err) if err else "", silent_nan=silent, wall_s=round(wall, 2))
    if tr is not None and finite:
        E0 = 0.5 * np.sum(m * np.sum(v * v, 1)) + elastic_energy(x, R0, kind, wl)
        E = np.array([0.5 * np.sum(m * np.sum(vv.astype(float) ** 2, 1))
                      + elastic_energy(xx, R0, kind, wl) for xx, vv in zip(tr["x"], tr["v"])])
        rel = (E - E0) / E0
        row.update(rel_drift=float(rel[-1]), max_rel_excursion=float(np.max(np.abs(rel))),
                   n_rebuilds=int(sim.state.n_rebuilds),
                   verdict=f"finite; energy drift {rel[-1]:+.2e} over {every * n_frames} steps",
                   _series=dict(step=(np.arange(1, n_frames + 1) * every).tolist(),
                                rel=rel.tolist()))
    else:
        row["verdict"] = "SILENT NaN" if silent else f"stopped: {err[:120]}"
    yield row


# -- size ratio 10 ------------------------------------------------------------------------------
def _bimodal_bed(n_big_side, R_min, R_max, rng):
    """Big grains (R_max) on a coarse cubic lattice, small ones (R uniform in [R_min,
    2 R_min]) on a fine lattice wherever they do not overlap a big one: dense, no overlap."""
    a_big = 2.05 * R_max
    L = n_big_side * a_big
    gb = np.stack(np.meshgrid(*[np.arange(n_big_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    xb = (gb + 0.5) * a_big
    a_s = 2.0 * 2 * R_min
    ns = int(L // a_s)
    gs = np.stack(np.meshgrid(*[np.arange(ns)] * 3, indexing="ij"), -1).reshape(-1, 3)
    xs = (gs + 0.5) * a_s + 0.5 * (L - ns * a_s)
    d = np.linalg.norm(xs[:, None, :] - xb[None, :, :], axis=-1).min(1)
    xs = xs[d > R_max + 2.0 * R_min]
    Rs = rng.uniform(R_min, 2 * R_min, len(xs))
    return np.vstack([xb, xs]), np.r_[np.full(len(xb), R_max), Rs], L


def polydisperse_rows(n_big_side, n_steps):
    dj = _dj()
    rng = np.random.default_rng(2)
    R_min, R_max = 0.25e-3, 2.5e-3
    x, R, L = _bimodal_bed(n_big_side, R_min, R_max, rng)
    v = rng.normal(size=x.shape) * 1.0 / np.sqrt(3)
    P = dj.make_particles(x, R, density=RHO, velocity=v)
    walls = dj.box_walls((0, 0, 0), (L, L, L), open_top=False)
    sp, wp = bc.peer_species(R_min)
    sim = _create(P, _laws("linear", True, True), sp, wall_params=wp, walls=walls)
    dt = float(sim.params.dt)
    every = max(1, n_steps // 20)
    _try_run(sim, every, every)  # compile
    t0 = time.perf_counter()
    tr, finite, err, silent = _try_run(sim, n_steps, every)
    wall = time.perf_counter() - t0
    row = dict(test="polydisperse", case="size_ratio_10", precision=_precision(),
               n_grains=len(R), n_big=int(np.sum(R == R_max)),
               size_ratio=round(float(R.max() / R.min()), 2), steps=n_steps, dt_s=dt,
               finite=finite, error=err[:200], clear_error=_clear(err) if err else "",
               silent_nan=silent, wall_s=round(wall, 2),
               us_per_step=round(1e6 * wall / n_steps, 1))
    if tr is not None and finite:
        xx = np.asarray(sim.state.particles.x, float)
        dr = np.linalg.norm(xx[:, None] - xx[None], axis=-1)
        ov = (R[:, None] + R[None] - dr)
        np.fill_diagonal(ov, -np.inf)
        small = np.minimum(R[:, None], R[None])
        idx = np.asarray(sim.state.nbrs.idx)
        listed = int(np.sum(idx[0] < len(R)))
        contacts = int(np.sum(ov > 0) // 2)
        row.update(listed_pairs=listed, contacts=contacts,
                   listed_per_grain=round(listed / len(R), 2),
                   max_overlap_over_smaller_R=float(np.max(np.where(ov > 0, ov / small, 0))),
                   n_reallocations=sim.n_reallocations, n_rebuilds=int(sim.state.n_rebuilds),
                   max_speed=float(np.max(np.linalg.norm(np.asarray(sim.state.particles.v), axis=1))),
                   verdict=f"finite; {listed / len(R):.1f} listed pairs per grain for "
                           f"{contacts} contacts (list radius 2R_max + skin for every pair)")
    else:
        row["verdict"] = "SILENT NaN" if silent else f"stopped: {err[:120]}"
    yield row


# -- initial overlaps -----------------------------------------------------------------------------
def overlap_rows(kind, n_side, n_steps, max_overlap=0.2):
    dj = _dj()
    rng = np.random.default_rng(3)
    a = 2 * R0 - 0.5 * max_overlap * R0  # nominal overlap 0.1 R, jitter adds up to 0.1 R
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    # jitter ±max_overlap R/4 per coordinate: neighbours' overlaps spread over [0, max_overlap R]
    x = (g + 0.5) * a + rng.uniform(-0.25 * max_overlap * R0, 0.25 * max_overlap * R0, (len(g), 3))
    x[:, 1] += R0
    ov0 = _max_overlap(x, R0)
    L = n_side * a + 2 * R0
    P = dj.make_particles(x, R0, density=RHO)
    walls = dj.box_walls((-R0, 0, -R0), (L, 4 * L, L))
    sp, wp = bc.peer_species(R0)
    if kind == "hertz":
        sp = dict(_species("hertz"), alpha_n=sp["alpha_n"], mu=0.5, K_t=sp["K_t"])
    sim = _create(P, _laws(kind, True, True), sp, wall_params=wp, walls=walls)
    t0 = time.perf_counter()
    tr, finite, err, silent = _try_run(sim, n_steps, max(1, n_steps // 50))
    wall = time.perf_counter() - t0
    row = dict(test="initial_overlap", case=f"lattice_{kind}", precision=_precision(),
               n_grains=len(x), initial_max_overlap_over_R=round(ov0 / R0, 4), steps=n_steps,
               dt_s=float(sim.params.dt), finite=finite, error=err[:200],
               clear_error=_clear(err) if err else "", silent_nan=silent, wall_s=round(wall, 2))
    if tr is not None and finite:
        sp_max = float(np.max(np.linalg.norm(tr["v"].astype(float), axis=-1)))
        row.update(max_speed=sp_max, final_max_overlap_over_R=_max_overlap(
            np.asarray(sim.state.particles.x, float), R0) / R0,
                   n_reallocations=sim.n_reallocations,
                   verdict=f"finite; overlaps released, largest speed {sp_max:.2f} m/s")
    else:
        row["verdict"] = "SILENT NaN" if silent else f"stopped: {err[:120]}"
    yield row


# -- coincident centres ---------------------------------------------------------------------------
def _refused(case, prec, n, e):
    """Row of a coincident-centres case that Simulation.create refuses (a clear error)."""
    msg = str(e)
    return dict(test="coincident", case=case, precision=prec, n_grains=n, steps=0,
                finite=True, error=msg[:200], clear_error=True, silent_nan=False,
                verdict=f"refused at set-up: {msg[:120]}")


def coincident_rows():
    dj = _dj()
    prec = _precision()
    sp = _species("linear")
    space = dj.free((-5 * D, -5 * D, -5 * D), (5 * D, 5 * D, 5 * D))
    for case, sep in (("identical_centres", 0.0), ("centres_1e-9R_apart", 1e-9 * R0)):
        x = np.array([[0.0, 0.0, 0.0], [sep, 0.0, 0.0]])
        P = dj.make_particles(x, R0, density=RHO)
        try:
            sim = _create(P, _laws("linear"), sp, gravity=(0.0, 0.0, 0.0), space=space)
        except ValueError as e:  # refused at set-up (undefined contact normal)
            yield _refused(case, prec, 2, e)
            continue
        F0 = np.asarray(sim.state.particles.a)
        tr, finite, err, silent = _try_run(sim, 200, 10, fields=("x", "v", "pair_F_n"))
        row = dict(test="coincident", case=case, precision=prec, n_grains=2, steps=200,
                   finite=finite, error=err[:200], clear_error=_clear(err) if err else "",
                   silent_nan=silent)
        if tr is not None and finite:
            xe = np.asarray(sim.state.particles.x, float)
            sepe = float(np.linalg.norm(xe[0] - xe[1]))
            vmax = float(np.max(np.abs(np.asarray(sim.state.particles.v))))
            Fn = float(np.max(np.abs(tr["pair_F_n"][0]))) if tr["pair_F_n"] is not None else np.nan
            a0 = float(np.max(np.abs(F0)))
            row.update(initial_accel=a0, pair_F_n_N=Fn, final_separation_m=sepe, max_speed=vmax)
            if sepe < R0:  # still interpenetrated after 200 steps
                row["verdict"] = (f"SILENT WRONG RESULT: no force between the grains "
                                  f"(|a(0)| = {a0:.3g} m/s²: the pair reports F_n = {Fn:.3g} N "
                                  f"but applies F_n n with n = 0), they stay fully overlapped "
                                  f"(separation {sepe:.3g} m), no error raised")
            else:
                row["verdict"] = (f"separated to {sepe:.3g} m at up to {vmax:.3g} m/s "
                                  f"(elastic energy ½K(2R)² released)")
        else:
            row["verdict"] = "SILENT NaN" if silent else f"stopped: {err[:120]}"
        yield row
    # a duplicated grain inside a small lattice under gravity, peer model
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * D
    x = np.vstack([x, x[21:22]])  # grain 64 sits exactly on grain 21 (an inner grain)
    P = dj.make_particles(x, R0, density=RHO)
    walls = dj.box_walls((0, 0, 0), (4 * D, 8 * D, 4 * D))
    spp, wp = bc.peer_species(R0)
    try:
        sim = _create(P, _laws("linear", True, True), spp, wall_params=wp, walls=walls)
    except ValueError as e:
        yield _refused("duplicate_in_lattice", prec, len(x), e)
        return
    tr, finite, err, silent = _try_run(sim, 2000, 100)
    row = dict(test="coincident", case="duplicate_in_lattice", precision=prec, n_grains=len(x),
               steps=2000, finite=finite, error=err[:200], clear_error=_clear(err) if err else "",
               silent_nan=silent)
    if tr is not None and finite:
        xe = np.asarray(sim.state.particles.x, float)
        sepe = float(np.linalg.norm(xe[21] - xe[64]))
        row.update(final_separation_m=sepe,
                   max_speed=float(np.max(np.linalg.norm(np.asarray(sim.state.particles.v), axis=1))),
                   verdict=(f"SILENT WRONG RESULT: the duplicated pair feels no mutual force and "
                            f"stays overlapped (separation {sepe:.3g} m), no error"
                            if sepe < 0.5 * R0 else
                            f"the duplicate was expelled (separation {sepe:.3g} m)"))
    else:
        row["verdict"] = "SILENT NaN" if silent else f"stopped: {err[:120]}"
    yield row


# -- very fast impacts ----------------------------------------------------------------------------
def fast_impact_rows():
    dj = _dj()
    prec = _precision()
    m = RHO * 4 / 3 * np.pi * R0**3
    cases = [("pair_linear_100mps", "linear", 100.0, None, False),
             ("pair_linear_300mps", "linear", 300.0, None, False),
             ("wall_linear_100mps", "linear", 100.0, None, True),
             ("pair_hertz_100mps_default_dt", "hertz", 100.0, 1.0, False),
             ("pair_hertz_100mps_vmax100_dt", "hertz", 100.0, 100.0, False)]
    for case, kind, v, v_max, wall in cases:
        gap = 0.1 * R0
        if wall:
            x = np.array([[R0 + gap, 0.0, 0.0]])
            vel = np.array([[-v, 0.0, 0.0]])
            walls = dj.plane_walls([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
            m_eff = m
        else:
            x = np.array([[-R0 - gap / 2, 0.0, 0.0], [R0 + gap / 2, 0.0, 0.0]])
            vel = np.array([[v / 2, 0.0, 0.0], [-v / 2, 0.0, 0.0]])
            walls = None
            m_eff = m / 2
        P = dj.make_particles(x, R0, density=RHO, velocity=vel)
        space = dj.free((-20 * D, -5 * D, -5 * D), (20 * D, 5 * D, 5 * D))
        kw = dict(v_max=v_max) if v_max else {}
        sim = _create(P, _laws(kind), _species(kind), walls=walls, gravity=(0.0, 0.0, 0.0),
                      space=space, **kw)
        dt = float(sim.params.dt)
        if kind == "linear":
            t_c = np.pi * np.sqrt(m_eff / K_N)
            dmax = v * np.sqrt(m_eff / K_N)
        else:
            Es = _estar(E_H, NU_H, E_H, NU_H)
            Reff = R0 / 2
            t_c = float(dj.hertz_contact_duration(m_eff, Reff, Es, v))
            dmax = (15 * m_eff * v**2 / (16 * Es * np.sqrt(Reff))) ** 0.4
        n = max(10, int(np.ceil((3 * t_c + gap / v) / dt)))
        every = -(-n // 4000)
        n += (-n) % every
        tr, finite, err, silent = _try_run(sim, n, every)
        row = dict(test="fast_impact", case=case, precision=prec, v_impact=v,
                   dt_s=dt, dt_over_tc=round(dt / t_c, 4), steps=n, finite=finite,
                   error=err[:200], clear_error=_clear(err) if err else "", silent_nan=silent,
                   theory_max_overlap_over_R=round(dmax / R0, 4))
        if tr is not None and finite:
            X = tr["x"].astype(float)
            Vf = np.asarray(sim.state.particles.v, float)
            if wall:
                ov = np.maximum(0, R0 - X[:, 0, 0])
                e = abs(Vf[0, 0]) / v
                passed = bool(Vf[0, 0] < 0)  # still moving into the wall
            else:
                ov = np.maximum(0, 2 * R0 - (X[:, 1, 0] - X[:, 0, 0]))
                e = abs(Vf[1, 0] - Vf[0, 0]) / v
                passed = bool(X[-1, 1, 0] < X[-1, 0, 0])
            row.update(max_overlap_over_R=round(float(ov.max()) / R0, 4), restitution=round(e, 4),
                       passed_through=passed,
                       verdict=("SILENT WRONG RESULT: the grains passed through each other"
                                if passed else
                                f"bounced, e = {e:.3f} (1 expected), overlap {ov.max() / R0:.2f} R"))
        else:
            row["verdict"] = "SILENT NaN" if silent else f"stopped: {err[:120]}"
        yield row


# -- child entry point and section ----------------------------------------------------------------
def stability_rows(quick):
    """Child: every test in sequence (rows stream back as they are produced)."""
    n_col, iters = (1000, 6) if quick else (4000, 12)
    for kind in ("linear", "hertz"):
        yield from dt_max_rows(kind, n_col, iters)
    for kind in ("linear", "hertz"):
        yield from energy_drift_rows(kind, 10_000 if quick else 1_000_000,
                                     n_frames=100 if quick else 1000)
    yield from polydisperse_rows(2 if quick else 3, 2000 if quick else 20000)
    for kind in ("linear", "hertz"):
        yield from overlap_rows(kind, 5 if quick else 10, 1000 if quick else 20000)
    yield from coincident_rows()
    yield from fast_impact_rows()
    yield from nan_report_rows(2000 if quick else 5000)


def run(quick: bool, *, out="out/bench", log=print, **_) -> list[dict]:
    rows = []
    for x64 in ((True,) if quick else (True, False)):
        got, status = bc.child("stability", "stability_rows", dict(quick=quick), x64=x64,
                               timeout=600 if quick else 3600)
        for r in got:
            log(f"  {r['test']:16s} {r['case']:30s} {r['precision']}: {r.get('verdict', '')}")
        rows += got
        if status != "ok":
            log(f"  stability (x64={x64}): {status}")
            rows.append(dict(test="harness", case="child", precision="float64" if x64 else "float32",
                             verdict=f"child stopped: {status}"))
    return rows


def plot(rows, out_dir):
    plt = bc.pyplot()
    paths = []
    ed = [r for r in rows if r.get("test") == "energy_drift" and r.get("_series")]
    dm = [r for r in rows if r.get("test") == "dt_max" and r.get("_series")]
    if not ed and not dm:
        return paths
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for r in ed:
        s = r["_series"]
        axes[0].plot(s["step"], s["rel"], label=f"{r['case']} {r['precision']}")
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("(E − E₀)/E₀")
    axes[0].set_title("Energy drift, 64 grains in a closed box, dt = 0.05 Δt_c")
    axes[0].legend(fontsize=7)
    axes[0].grid(True, alpha=0.3)
    for r in dm:
        tr = sorted(r["_series"]["trials"])
        axes[1].semilogy([t[0] for t in tr], [max(t[2], 1e-3) for t in tr], "o-",
                         label=f"{r['case']} {r['precision']}")
        axes[1].axvline(r["theory_fraction"], ls=":", color=axes[1].lines[-1].get_color())
    axes[1].axhline(BOUND_OVERLAP, color="k", lw=0.8,
                    label=f"overlap bound ({BOUND_OVERLAP:g} δ_s)")
    axes[1].set_xscale("log")
    axes[1].set_xlabel("dt / Δt_c")
    axes[1].set_ylabel("max overlap / static overlap (1e30: non-finite)")
    axes[1].set_title("Column of 10 grains: bisection trials (dotted: 2/ω_max)")
    axes[1].legend(fontsize=7)
    axes[1].grid(True, which="both", alpha=0.3)
    p = bc.save_figure(fig, out_dir, "stability.png")
    paths.append(p)
    return paths
