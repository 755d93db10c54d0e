"""Section ``time_to_accuracy``: error versus wall time as dt (and the skin) vary.

Scenes, each in float32 and float64 (separate processes):

* ``wall_impact`` — the thesis benchmark (``dem_jax.scenes.impact.wall_impact``, table 2.5:
  a 1 cm grain thrown at 1 m/s against a vertical wall, K_n giving Δt_c = 2e-5 s,
  frictionless, undamped), whole flight simulated. error = D_e / (X_w − R): D_e the distance
  between the final position and the exact solution (module docstring of
  ``dem_jax.scenes.impact``) relative to the flight length X_w − R = 0.102 m (the velocity
  error of the bounce, O(dt), grows into D_e over the return flight; ``D_e_over_delta_max``
  compares D_e with the largest overlap v_x √(m/K_n) = 6.4e-6 m instead). wall_s =
  ``runtime_s`` of the run after a compiling warm-up.
* ``hertz_pair`` — two spheres (R = 1 mm, ρ = 2500 kg/m³, E = 1e8 Pa, ν = 0.3) head-on at a
  relative 1 m/s, undamped, no gravity, recorded at every step. References (Hertz, Johnson
  §11.4): δ_max = (15 m_eff v²/(16 E* √R_eff))^{2/5} and t_c = ``dj.hertz_contact_duration``.
  error = max(|δ_max/δ_ref − 1|, |t_c/t_ref − 1|, |e − 1|) (e = restitution, 1 exactly).
* ``damped_<law>_<convention>`` — two spheres (as ``hertz_pair``; linear: K_n = 1e4 N/m)
  head-on at a relative 1 m/s with viscous damping (clipped or attractive), α_n from
  ``dj.alpha_from_restitution(e, law, damping)`` for e = 0.1, 0.2, 0.5, 0.8 (clipped: 0.15
  for 0.1, below its e_min), each collision run at 5 contact phases (the first overlap
  0.1 … 0.9 of a step after a drift), on both engines (``engine``; native where built).
  error = max |e_measured − e| over e and phases (``mean_err``: the signed mean, the bias;
  the rest is the spread with the contact's phase within a step). dt_over_tc against
  π√(m_eff/K_n) (linear) or the Hertz impact duration at 1 m/s; the default dt is 5 %
  (linear) and 2 % (Hertz). wall_s: the 20 collisions of a setting.
* ``settled_bed`` — the peer pack (N = 1000 quick, 4000 full; peer model) run for a fixed
  physical time T (1 ms quick, 4 ms full) at several dt (skin 0.1 d) and skins (dt = 1e-6 s),
  wall forces recorded 160 times. error = |⟨Σ_walls F_y⟩ − W|/W, the mean over the second
  half of the run of the vertical force of the grains on all five walls against their
  weight W = Σ m g (exact for a bed at rest); ``fluctuation`` is the standard deviation of
  Σ F_y/W over those frames and ``base_over_weight`` the floor's share (the rest is carried by
  friction on the side walls, Janssen). The LAMMPS-settled bed is not quite at rest (its
  kinetic energy rises from ≈ 5e-10 to 1.5e-9 J over 8 ms in LAMMPS too), so Σ F_y
  fluctuates by ≈ 1 % around W and the mean converges slowly with T. The skin changes only
  the cost (the trajectory does not depend on the rebuild frequency).

For each scene and precision a ``best`` row names the cheapest setting (smallest wall_s)
whose error is at most ``target`` (1e-3 relative by default).
"""

from __future__ import annotations

import math
import os
import time
import warnings
from pathlib import Path

import numpy as np

import bench_common as bc

MD_GROUP = "scene"  # results.md: one table per scene

TARGET = 1e-3


def _prec():
    import jax
    return "float64" if jax.config.jax_enable_x64 else "float32"


# -- wall impact ------------------------------------------------------------------------------
def wall_impact_rows(dts):
    import jax.numpy as jnp
    from dem_jax.scenes import impact
    dtype = jnp.zeros(()).dtype
    m = impact.grain_mass()
    K = impact.default_stiffness()
    dmax = impact.V0[0] * math.sqrt(m / K)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # float32 bias warning: reported
        impact.wall_impact(max(dts), dtype=dtype)  # compile
        for dt in dts:
            try:
                r = impact.wall_impact(dt, dtype=dtype)
            except FloatingPointError as e:
                yield dict(scene="wall_impact", precision=_prec(), dt_s=dt, error=np.inf,
                           note=f"FloatingPointError: {e}"[:200])
                continue
            yield dict(scene="wall_impact", precision=_prec(), dt_s=dt,
                       dt_over_tc=round(dt / impact.CONTACT_DURATION, 5), steps=r["n_steps"],
                       wall_s=round(r["runtime_s"], 4), error=r["D_e"] / (r["wall_x"] - impact.RADIUS),
                       error_metric="D_e/(X_w − R)", D_e_m=r["D_e"], D_e_over_delta_max=r["D_e"] / dmax,
                       e_n=r["e_n"],
                       contact_duration_rel_err=abs(r["contact_duration"]
                                                    / r["contact_duration_theory"] - 1))


# -- Hertz pair -------------------------------------------------------------------------------
def _crossings(t, D):
    neg = D < 0
    if not neg.any() or neg.all():
        return math.nan, math.nan
    k = int(np.argmax(neg))
    t_in = t[k - 1] + (t[k] - t[k - 1]) * D[k - 1] / (D[k - 1] - D[k]) if k else t[0]
    after = np.nonzero(~neg[k:])[0]
    if not after.size:
        return t_in, math.nan
    j = k + int(after[0])
    return t_in, t[j - 1] + (t[j] - t[j - 1]) * D[j - 1] / (D[j - 1] - D[j])


def hertz_pair_rows(fractions, R=1e-3, E=1e8, nu=0.3, v=1.0):
    import dem_jax as dj
    from dem_jax.laws.contact import hertz_modulus
    rho = 2500.0
    m = rho * 4 / 3 * np.pi * R**3
    m_eff, R_eff = m / 2, R / 2
    Es = float(hertz_modulus(E, nu, E, nu))
    t_ref = float(dj.hertz_contact_duration(m_eff, R_eff, Es, v))
    d_ref = (15 * m_eff * v**2 / (16 * Es * math.sqrt(R_eff))) ** 0.4
    gap = 0.01 * d_ref
    x = np.array([[-R - gap / 2, 0.0, 0.0], [R + gap / 2, 0.0, 0.0]])
    vel = np.array([[v / 2, 0.0, 0.0], [-v / 2, 0.0, 0.0]])
    P = dj.make_particles(x, R, density=rho, velocity=vel)
    laws = dj.InteractionModel("hertz", None)
    space = dj.free((-10 * R, -5 * R, -5 * R), (10 * R, 5 * R, 5 * R))

    def make(dt):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return dj.Simulation.create(P, laws=laws, species=dict(E=E, nu=nu), dt=dt,
                                        gravity=(0.0, 0.0, 0.0), space=space)

    def once(dt):
        sim = make(dt)
        n = int(math.ceil((1.3 * t_ref + gap / v) / dt))
        t0 = time.perf_counter()
        tr = sim.run(n, every=1, fields=("t", "x", "v"), progress=False)
        return sim, tr, time.perf_counter() - t0, n

    once(max(fractions) * t_ref)  # compile
    for f in fractions:
        dt = f * t_ref
        sim, tr, wall, n = once(dt)
        X, V = tr["x"].astype(float), tr["v"].astype(float)
        t = np.r_[0.0, tr["t"].astype(float)]
        D = np.r_[gap, X[:, 1, 0] - X[:, 0, 0] - 2 * R]
        t_in, t_out = _crossings(t, D)
        dmax = float(-D.min())
        e = abs(V[-1, 1, 0] - V[-1, 0, 0]) / v
        errs = dict(delta_max_rel_err=abs(dmax / d_ref - 1), t_c_rel_err=abs((t_out - t_in) / t_ref - 1),
                    restitution_err=abs(e - 1))
        err = max(errs.values()) if np.all(np.isfinite(list(errs.values()))) else np.inf
        yield dict(scene="hertz_pair", precision=_prec(), dt_s=dt, dt_over_tc=f, steps=n,
                   wall_s=round(wall, 4), error=err, error_metric="max rel err (δ_max, t_c, e)",
                   **{k: float(v_) for k, v_ in errs.items()})


# -- damped collisions -----------------------------------------------------------------------
DAMPED_E = (0.1, 0.2, 0.5, 0.8)  # clipped: 0.1 is below e_min (0.1353 linear, 0.1196 Hertz)
DAMPED_E_CLIPPED_LOW = 0.15  # taken instead


def damped_pair_rows(fractions, es=DAMPED_E, phases=(0.1, 0.3, 0.5, 0.7, 0.9),
                     engines=("jax", "native"), scenes=None, R=1e-3, rho=2500.0, v=1.0):
    import dataclasses

    import jax.numpy as jnp
    import dem_jax as dj
    from dem_jax import native
    from dem_jax.laws.contact import hertz_modulus
    dtype = jnp.zeros(()).dtype
    m_eff = rho * 4 / 3 * np.pi * R**3 / 2
    species = {"linear": dict(K_n=1e4), "hertz": dict(E=1e8, nu=0.3)}
    t_c = {"linear": float(dj.contact_duration(m_eff, 1e4)),
           "hertz": float(dj.hertz_contact_duration(m_eff, R / 2, float(hertz_modulus(
               1e8, 0.3, 1e8, 0.3)), v))}
    space = dj.free((-10 * R, -5 * R, -5 * R), (10 * R, 5 * R, 5 * R))
    engines = [e for e in engines if e == "jax" or native.available()]
    x0 = np.array([[-R, 0, 0], [R, 0, 0]], dtype)
    vel = np.array([[v / 2, 0, 0], [-v / 2, 0, 0]], dtype)
    for normal in ("linear", "hertz"):
        for conv, damp in (("clipped", dj.Damping()), ("attractive", dj.Damping(True))):
            if scenes is not None and f"damped_{normal}_{conv}" not in scenes:
                continue
            laws = dj.InteractionModel(normal, damp)
            lo = dj.laws.damping.restitution_range(normal, damp)[0]
            e_run = np.array([e if e > lo else DAMPED_E_CLIPPED_LOW for e in es])
            alphas = dj.alpha_from_restitution(e_run, normal, damp)
            for engine in engines:
                for f in fractions:
                    dt = f * t_c[normal]
                    n = int(math.ceil(1.6 * t_c[normal] / dt))
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)
                        P = dj.make_particles(x0 * 1.01, R, density=rho, dtype=dtype,
                                              velocity=vel)
                        sim = dj.Simulation.create(P, laws=laws, species=dict(
                            species[normal], alpha_n=0.1), dt=dt, gravity=(0.0, 0.0, 0.0),
                            space=space, engine=engine)
                    params, state = sim.params, sim.state

                    def one(alpha, ph):
                        gap = ph * v * dt  # first overlap `ph` of a step after a drift
                        x = x0 + np.array([[-gap / 2, 0, 0], [gap / 2, 0, 0]], dtype)
                        st = dataclasses.replace(state, particles=dataclasses.replace(
                            state.particles, x=jnp.asarray(x)))
                        sp = dict(params.species,
                                  alpha_n=jnp.full_like(params.species["alpha_n"], alpha))
                        sim.params, sim.state = dataclasses.replace(params, species=sp), st
                        if engine == "jax":
                            st, _ = dj.rollout_jit(sim.model, sim.params, st, 1, n,
                                                   observe=_nothing)
                            V = np.asarray(st.particles.v, float)
                        else:
                            V = sim.run(n, every=n, fields=("v",),
                                        progress=False)["v"][-1].astype(float)
                        return (V[1, 0] - V[0, 0]) / v

                    one(alphas[0], 0.5)  # compile
                    t0 = time.perf_counter()
                    errs = np.array([[one(a, ph) - e for ph in phases]
                                     for a, e in zip(alphas, e_run)])
                    wall = time.perf_counter() - t0
                    yield dict(scene=f"damped_{normal}_{conv}", precision=_prec(),
                               engine=engine, dt_s=dt, dt_over_tc=f, steps=n * errs.size,
                               wall_s=round(wall, 4), error=float(np.abs(errs).max()),
                               error_metric="max |e − e_req|", mean_err=float(errs.mean()),
                               **{f"err_e{e}": float(np.abs(r).max())
                                  for e, r in zip(e_run, errs)})


def _nothing(s):
    import jax.numpy as jnp
    return jnp.zeros(())


# -- settled bed ------------------------------------------------------------------------------
def bed_rows(packs, N, T, dts, skins, d=1e-3):
    import peer_throughput as pt
    x, R, lo, hi = pt.read_pack(os.path.join(packs, f"pack_{N}.xyzr"))
    settings = [(dt, 0.1) for dt in dts] + [(1e-6, s) for s in skins if s != 0.1]
    for dt, skin in settings:
        sim = bc.peer_sim(x, R, lo, hi, dt=dt, skin=skin * d)
        n = int(round(T / dt))
        n_frames = 160
        every = max(1, n // n_frames)
        n = every * n_frames
        t0 = time.perf_counter()
        sim.run(every, every=every, fields=("wall_force",), progress=False)  # compile
        comp = time.perf_counter() - t0
        sim = bc.peer_sim(x, R, lo, hi, dt=dt, skin=skin * d)  # back to the start state
        t0 = time.perf_counter()
        tr = sim.run(n, every=every, fields=("wall_force",), progress=False)
        wall = time.perf_counter() - t0
        P = sim.state.particles
        W = float(np.sum(np.asarray(P.mass, float)) * 9.81)
        Fy = tr["wall_force"][n_frames // 2:, :, 1].astype(float)  # (frames, walls)
        normals = np.asarray(sim.state.walls.normal, float)
        floor = int(np.argmax(normals[:, 1]))
        ratio = -Fy.sum(1) / W
        err = abs(ratio.mean() - 1.0)
        yield dict(scene="settled_bed", precision=_prec(), N=N, dt_s=dt, skin_over_d=skin,
                   steps=n, wall_s=round(wall, 4), compile_s=round(comp, 2), error=float(err),
                   error_metric="|⟨ΣF_y(walls)⟩ − W|/W", fluctuation=float(ratio.std()),
                   base_over_weight=float(-Fy[:, floor].mean() / W),
                   n_rebuilds=int(sim.state.n_rebuilds),
                   particle_steps_per_s=round(N * n / wall, 1))


def tta_rows(quick, packs):
    """Child: all scenes for this process's precision."""
    if quick:
        yield from wall_impact_rows([4e-6, 2e-6, 1e-6])
        yield from hertz_pair_rows([0.1, 0.05, 0.02])
        yield from damped_pair_rows([0.05, 0.02, 0.01])
        if packs:
            yield from bed_rows(packs, 1000, 1e-3, [1e-6, 2e-6], [0.1, 0.2])
    else:
        yield from wall_impact_rows([1e-5, 5e-6, 2e-6, 1e-6, 5e-7, 2e-7, 1e-7])
        yield from hertz_pair_rows([0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001])
        yield from damped_pair_rows([0.05, 0.02, 0.01, 0.005, 0.002, 0.001])
        if packs:
            yield from bed_rows(packs, 4000, 4e-3, [5e-7, 1e-6, 2e-6, 4e-6],
                                [0.05, 0.1, 0.2, 0.4])


def best_rows(rows, target=TARGET):
    """One row per (scene, precision, engine): the cheapest setting with error ≤ target."""
    out = []
    for key in dict.fromkeys((r["scene"], r["precision"], r.get("engine", "jax"))
                             for r in rows if "scene" in r):
        rs = [r for r in rows if (r.get("scene"), r.get("precision"), r.get("engine", "jax"))
              == key and "wall_s" in r]
        ok = [r for r in rs if r["error"] <= target]
        if ok:
            b = min(ok, key=lambda r: r["wall_s"])
            setting = f"dt = {b['dt_s']:.3g} s" + (f", skin = {b['skin_over_d']} d"
                                                   if "skin_over_d" in b else "")
            out.append(dict(scene=key[0], precision=key[1], engine=key[2], case="best",
                            target=target, dt_s=b["dt_s"], skin_over_d=b.get("skin_over_d", ""),
                            wall_s=b["wall_s"], error=b["error"],
                            verdict=f"{setting} reaches {target:g} fastest ({b['wall_s']:.3g} s, "
                                    f"error {b['error']:.2e})"))
        else:
            lo = min(rs, key=lambda r: r["error"]) if rs else None
            out.append(dict(scene=key[0], precision=key[1], engine=key[2], case="best",
                            target=target, verdict=f"no setting reaches {target:g}" + (
                                f" (smallest error {lo['error']:.2e} at dt = {lo['dt_s']:.3g} s)"
                                if lo else "")))
    return out


def run(quick: bool, *, out="out/bench", log=print, target=TARGET, **_) -> list[dict]:
    ns = [1000 if quick else 4000]
    packs = bc.ensure_packs(ns, Path(out) / "packs", log=log)
    rows = []
    for x64 in (False, True):
        got, status = bc.child("time_to_accuracy", "tta_rows",
                               dict(quick=quick, packs=str(packs) if packs else None), x64=x64,
                               cores=2, timeout=900 if quick else 3600)
        for r in got:
            log(f"  {r['scene']:12s} {r['precision']} {r.get('engine', 'jax')} dt={r['dt_s']:.3g}"
                + (f" skin={r['skin_over_d']}d" if "skin_over_d" in r else "")
                + f": error {r['error']:.3e}, wall {r.get('wall_s', float('nan')):.3f} s")
        rows += got
        if status != "ok":
            log(f"  time_to_accuracy x64={x64}: {status}")
            rows.append(dict(scene="harness", precision="float64" if x64 else "float32",
                             case="failed", note=status))
    best = best_rows([r for r in rows if r.get("scene") != "harness"], target)
    for b in best:
        log(f"  best {b['scene']:12s} {b['precision']} {b['engine']}: {b['verdict']}")
    return rows + best


def plot(rows, out_dir):
    plt = bc.pyplot()
    import matplotlib.ticker  # noqa: F401
    damped = sorted({r["scene"] for r in rows if str(r.get("scene", "")).startswith("damped_")})
    scenes = [s for s in ("wall_impact", "hertz_pair", "settled_bed", *damped)
              if any(r.get("scene") == s and "wall_s" in r and r.get("case") != "best" for r in rows)]
    if not scenes:
        return []
    fig, axes = plt.subplots(1, len(scenes), figsize=(4.6 * len(scenes), 4), squeeze=False)
    for ax, s in zip(axes[0], scenes):
        for prec, mk in (("float32", "s--"), ("float64", "o-")):
            rs = [r for r in rows if r.get("scene") == s and r.get("precision") == prec
                  and r.get("engine", "jax") == "jax"  # the native rows: the same errors
                  and r.get("case") != "best" and "wall_s" in r and np.isfinite(r["error"])]
            if s == "settled_bed":
                rs = [r for r in rs if r["skin_over_d"] == 0.1]
            rs.sort(key=lambda r: r["dt_s"])
            if rs:
                ax.loglog([r["wall_s"] for r in rs], [max(r["error"], 1e-16) for r in rs], mk,
                          label=prec)
                for r in rs:
                    ax.annotate(f"{r['dt_s']:.0e}", (r["wall_s"], max(r["error"], 1e-16)),
                                fontsize=6)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.axhline(TARGET, color="r", ls=":", lw=0.8)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("relative error")
        ax.set_title(s + (" (labels: dt)" if s != "settled_bed" else " (skin 0.1 d; labels: dt)"),
                     fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    p = bc.save_figure(fig, out_dir, "time_to_accuracy.png")
    return [p]
