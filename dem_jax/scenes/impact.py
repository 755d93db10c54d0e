"""Stability benchmark of the thesis (§2.3.6): a grain thrown against a vertical wall.

Scene (table 2.5): a sphere of radius R = 1e-2 m and density 2500 kg/m³ starts at
(x, y) = (0, 0) with velocity (v_x, v_y) = (1, 1) m/s under gravity g = 9.81 m/s² along
−Y. The vertical wall is the plane x = X_w = v_x v_y/g + R (normal (−1, 0, 0), towards
the grain), so that the grain touches it at the top of its parabola, at t_choc = v_y/g,
with a purely horizontal velocity. The contact is linear (eq. 2.1), frictionless, with
optional viscous damping α_n (eqs. 2.55–2.57).

Wall position. The table prints X_w = 112.040816e-3 m, which is v_x v_y/g + R for
g = 9.8 m/s², not for the g = 9.81 m/s² of the same table (that gives 111.936799e-3 m).
We keep the stated intent (impact at the apex, horizontal velocity) and compute X_w
from g; ``wall_x=WALL_X_TABLE`` reproduces the printed value (the grain then hits the
wall 1.04e-4 s after the apex, with v_y = −1.0e-3 m/s, which changes nothing for a
frictionless wall). In general t_choc = (X_w − R)/v_x.

Stiffness. The thesis does not print K_n. It states (§2.3.6.1, after fig. 2.28) that the
contact lasts about 2e-5 s and that the largest good time step is about 2e-6 s. We take
K_n such that Δt_c = π√(m/K_n) = 2e-5 s (eq. 2.54), i.e. K_n = m π²/Δt_c² ≈ 2.584e8 N/m
for m = 1.0472e-2 kg (:data:`CONTACT_DURATION`, :func:`default_stiffness`).

Reference trajectory and D_e. Velocity Verlet is exact for a constant acceleration, so
the flights before and after the contact carry no integration error: everything comes
from the contact. Since the wall is frictionless, the vertical motion is the free
parabola y(t) = v_y t − g t²/2 at all times. The horizontal motion of the exact solution
of eq. 2.55 (spring–dashpot, attractive force allowed) is x = v_x t before the contact,
x = X_w − R + δ(t) with δ(τ) = (v_x/ω_d) exp(−α_n ω τ) sin(ω_d τ) during it (τ = t −
t_choc, ω = √(K_n/m), ω_d = ω√(1 − α_n²)), and x = X_w − R − e v_x (t − t_choc − Δt_d)
after it, with the contact duration Δt_d = π/ω_d and e = exp(−α_n π/√(1 − α_n²)).

The thesis defines D_e as the distance between the final position of the grain and the
position it should have had, at t' = 2 t_choc, "should have had" being the start
position of an instantaneous elastic bounce; it finds that D_e levels off at a small
non-zero value for dt < 2e-6 s. With a finite contact the grain is late by the contact
duration, so that reference has an error of v_x Δt_c = 2e-5 m built in: this is the
floor. We therefore report two distances, both measured at the end of the run, t_end =
n dt with n = ceil(T/dt) and T = 2 t_choc + Δt_d (for the elastic case the grain is back
at x = 0 at T), between the computed position and the reference at t_end:

* ``D_e``: reference = the exact solution above (finite contact duration). It tends to
  zero with dt (our main definition).
* ``D_e_instant``: reference = instantaneous bounce at t_choc with restitution e (the
  thesis's reference). It tends to ≈ e v_x Δt_d = 2e-5 m with dt (the thesis's floor).

Restitution: e_n = |v_x after| / |v_x before| (§2.3.6.2: horizontal velocities, there is
no horizontal acceleration outside the contact). Contact duration: measured between the
two zero crossings of D_n = X_w − x − R, linearly interpolated between steps.

Damping conventions (DESIGN §4): ``allow_attractive=True`` keeps F_el + F_dis when it
turns negative at the end of the contact and reproduces the inverse of eq. 2.58,
e = exp(−α_n π/√(1 − α_n²)); ``allow_attractive=False`` (the engine default) clips the
normal force at zero, the grain leaves earlier and faster, and e is larger.

Run ``python -m dem_jax.scenes.impact OUTDIR`` to write figs. 2.26–2.29 as PNG files.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import sys
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

import dem_jax as dj

# Table 2.5 of the thesis (SI units).
RADIUS = 1e-2  # m
DENSITY = 2500.0  # kg/m³
V0 = (1.0, 1.0)  # m/s, (X, Y)
GRAVITY = 9.81  # m/s², along −Y
#: contact duration the thesis quotes for this test (§2.3.6.1, "de l'ordre de 2.10^-5 s");
#: used to set the (unprinted) stiffness K_n = m π²/Δt_c².
CONTACT_DURATION = 2e-5  # s
#: largest time step giving a correct trajectory according to the thesis (fig. 2.27).
DT_MAX_THESIS = 2e-6  # s
#: wall position printed in table 2.5 (= v_x v_y/9.8 + R, see the module docstring).
WALL_X_TABLE = 112.040816e-3  # m

_FINE_FRAMES = 1024  # static number of frames of the contact window
_FLIGHT_FRAMES = 250  # default number of frames of each flight phase


def grain_mass(radius=RADIUS, density=DENSITY):
    """Mass of the spherical grain [kg]: ρ 4πR³/3 (1.0472e-2 kg for table 2.5)."""
    return density * 4.0 / 3.0 * math.pi * radius**3


def default_stiffness(radius=RADIUS, density=DENSITY, contact_duration=CONTACT_DURATION):
    """K_n [N/m] giving π√(m/K_n) = ``contact_duration`` (eq. 2.54): ≈ 2.584e8 N/m."""
    return grain_mass(radius, density) * math.pi**2 / contact_duration**2


def wall_position(v0=V0, g=GRAVITY, radius=RADIUS):
    """X_w = v_x v_y/g + R [m]: 111.936799e-3 m for table 2.5 (whose printed
    112.040816e-3 m corresponds to g = 9.8 m/s²)."""
    return v0[0] * v0[1] / g + radius


def analytic_trajectory(t, alpha_n=0.0, K_n=None, finite_contact=True, radius=RADIUS,
                        density=DENSITY, v0=V0, g=GRAVITY, wall_x=None):
    """Exact (x, y) [m] of the grain at times ``t`` [s] (see the module docstring).

    ``finite_contact=True``: linear spring–dashpot contact with attraction allowed (exact
    solution of eq. 2.55, duration π/ω_d, restitution exp(−α_n π/√(1 − α_n²)));
    ``False``: instantaneous bounce at t_choc with the same restitution.
    wall_x [m]: default :func:`wall_position`; t_choc = (wall_x − R)/v_x.
    """
    t = np.asarray(t, dtype=float)
    m = grain_mass(radius, density)
    K = default_stiffness(radius, density) if K_n is None else float(K_n)
    vx, vy = v0
    X_w = wall_position(v0, g, radius) if wall_x is None else float(wall_x)
    x_c = X_w - radius  # centre position at first contact
    t_choc = x_c / vx
    e = float(dj.restitution_from_alpha(alpha_n))
    omega = math.sqrt(K / m)
    omega_d = omega * math.sqrt(1.0 - alpha_n**2)
    dur = math.pi / omega_d if finite_contact else 0.0
    tau = t - t_choc
    x = np.where(tau <= 0, vx * t, x_c - e * vx * (tau - dur))
    if finite_contact:
        during = (tau > 0) & (tau < dur)
        delta = vx / omega_d * np.exp(-alpha_n * omega * tau) * np.sin(omega_d * tau)
        x = np.where(during, x_c + delta, x)
    y = vy * t - 0.5 * g * t**2
    return x, y


@functools.partial(jax.jit, static_argnames="model")
def _segment(model, params, state, counts):
    """Frame k advances counts[k] steps (0 allowed), then records t, x, v, F_n."""

    def frame(s, n):
        s = jax.lax.fori_loop(0, n, lambda i, c: dj.step(model, params, c), s)
        # normal force of the wall on the grain: minus the force of the grain on the wall
        F_n = jnp.dot(s.wall_force[0], -s.walls.normal[0]) + 0.0  # + 0.0: no "-0.0"
        return s, dict(t=s.t, x=s.particles.x[0], v=s.particles.v[0], F_n=F_n)

    return jax.lax.scan(frame, state, counts)


def _spread(n, frames):
    """``frames`` step counts summing to n, as even as possible (zeros when n < frames)."""
    base, rem = divmod(int(n), int(frames))
    return base + (np.arange(frames) < rem).astype(np.int64)


class _Run:
    """(model, params, state) of one benchmark run; ``state`` advances phase by phase."""

    def __init__(self, model, params, state):
        self.model, self.params, self.state = model, params, state


@functools.lru_cache(maxsize=16)
def _base(allow_attractive, dtype, radius, density, v0, g, X_w):
    """Model and initial state of the scene, built once per configuration.

    The state is reused by every run of that configuration (dt, K_n and α_n only enter
    the traced Params): a fresh ``Simulation.create`` would allocate a new neighbour list,
    whose static ``cell_list_fn`` is a new object, and force a recompilation of the
    jitted phases at every call.
    """
    P = dj.make_particles([[0.0, 0.0, 0.0]], radius, density=density,
                          velocity=[[v0[0], v0[1], 0.0]], dtype=dtype)
    walls = dj.plane_walls([[X_w, 0.0, 0.0]], [[-1.0, 0.0, 0.0]], dtype=dtype)
    laws = dj.InteractionModel("linear", dj.Damping(allow_attractive=allow_attractive))
    # the grain flies within x ∈ [0, X_w], y ∈ [0, v_y²/2g]; a free box around that
    space = dj.free((-0.1, -0.1, -0.05), (0.2, 0.1, 0.05))
    with warnings.catch_warnings():
        # large dt/Δt_c is the point of this benchmark: silence the time-step warning
        warnings.simplefilter("ignore", RuntimeWarning)
        sim = dj.Simulation.create(P, laws=laws, species=dict(K_n=default_stiffness(radius, density),
                                                              alpha_n=0.0),
                                   walls=walls, dt=1e-6, gravity=(0.0, -g, 0.0), space=space)
    return sim.model, sim.state


def _run_phase(run, counts):
    counts = np.asarray(counts, np.int32)
    state, obs = _segment(run.model, run.params, run.state, jnp.asarray(counts))
    if bool(state.nbrs.did_buffer_overflow):  # cannot happen with one grain; be safe
        raise RuntimeError("neighbour list overflow in the impact scene")
    if int(state.bad_step) >= 0:
        raise FloatingPointError(f"non-finite position/velocity at step {int(state.bad_step)}")
    run.state = state
    keep = counts > 0
    return {k: np.asarray(v)[keep] for k, v in obs.items()}


def _ballistic(x, v, t0, counts, dt, acc):
    """Frames of a free flight from (x, v) at t0 under the constant acceleration ``acc``:
    exactly what velocity Verlet computes (it is exact for a constant acceleration)."""
    counts = np.asarray(counts)
    tau = (np.cumsum(counts[counts > 0]) * dt)[:, None]
    return dict(t=t0 + tau[:, 0], x=x + v * tau + 0.5 * acc * tau**2, v=v + acc * tau,
                F_n=np.zeros(tau.shape[0]))


def _flight_counts(n, record_every, n_frames):
    if n <= 0:
        return np.zeros(0, np.int64)
    if record_every is None:
        return _spread(n, n_frames)
    k = int(record_every)
    if k < 1:
        raise ValueError(f"record_every must be >= 1 (steps), got {record_every}")
    q, r = divmod(int(n), k)
    return np.array([k] * q + ([r] if r else []), np.int64)


def _crossings(t, D):
    """Interpolated times where D becomes < 0 and then >= 0 again (nan when absent)."""
    neg = D < 0
    if not neg.any():
        return math.nan, math.nan
    k = int(np.argmax(neg))
    t_in = t[k] if k == 0 else t[k - 1] + (t[k] - t[k - 1]) * D[k - 1] / (D[k - 1] - D[k])
    after = np.nonzero(~neg[k:])[0]
    if after.size == 0:
        return float(t_in), math.nan
    j = k + int(after[0])
    t_out = t[j - 1] + (t[j] - t[j - 1]) * D[j - 1] / (D[j - 1] - D[j])
    return float(t_in), float(t_out)


def wall_impact(dt, alpha_n=0.0, K_n=None, allow_attractive=False, dtype=None,
                record_every=None, *, flight="simulate", n_frames=_FLIGHT_FRAMES, radius=RADIUS,
                density=DENSITY, v0=V0, g=GRAVITY, wall_x=None):
    """Run the wall-impact benchmark of §2.3.6 (table 2.5) with time step ``dt`` [s].

    Args:
      dt: time step [s].
      alpha_n: damping ratio α_n ∈ [0, 1) of the grain–wall contact (eq. 2.57).
      K_n: contact stiffness [N/m]; default :func:`default_stiffness` (Δt_c = 2e-5 s).
      allow_attractive: damping convention (see the module docstring).
      dtype: floating dtype of the run (default: JAX's default; float64 needs x64).
      record_every: record the flight phases every this many steps (default: spread
        ``n_frames`` frames evenly over each flight). The contact window is always
        recorded at every step (up to 1024 frames, then evenly spread).
      flight: ``"simulate"`` (default) integrates the whole run; ``"analytic"`` integrates
        only the contact window and computes the flights before and after it in closed
        form — the same numbers up to rounding, since velocity Verlet is exact for a
        constant acceleration (checked by the tests), at a cost independent of the
        flight length (use it for very small dt).
      wall_x: wall position X_w [m]; default v_x v_y/g + R (apex impact), see
        :data:`WALL_X_TABLE` for the value printed in table 2.5.

    The run lasts n = ceil(T/dt) steps, T = 2 t_choc + π/ω_d (the elastic grain is back
    at x = 0), in three jitted phases: flight to the wall, contact window, return flight.

    Returns a dict (SI units): ``t, x, y, vx, vy`` trajectory arrays (start included);
    ``contact`` = dict(t, D_n, F_n) recorded at every step around the impact;
    ``final_position`` (x, y) at ``t_end``; ``reference``, ``reference_instant``: the
    exact and instantaneous-bounce references at t_end; ``D_e``, ``D_e_instant`` [m];
    ``e_n`` (measured), ``e_theory`` (exp(−απ/√(1−α²))); ``contact_duration`` (measured),
    ``contact_duration_theory`` (π/ω_d), ``contact_start`` (measured) and ``t_choc``;
    ``max_overlap`` [m]; ``touched`` (whether the grain reached the wall); ``K_n, mass,
    dt, n_steps, t_end, wall_x``; ``runtime_s`` (wall clock of the three phases,
    compilation included on a first call). The references are those of the linear
    spring–dashpot with attraction allowed; with ``allow_attractive=False`` and α_n > 0
    the computed grain leaves faster (larger e), which D_e then includes.
    """
    dt = float(dt)
    if not dt > 0:
        raise ValueError(f"dt must be > 0 (s), got {dt}")
    if not 0.0 <= float(alpha_n) < 1.0:
        raise ValueError(f"alpha_n must be in [0, 1), got {alpha_n}")
    if dtype is not None and np.dtype(dtype) == np.float64 and not jax.config.jax_enable_x64:
        raise ValueError("dtype float64 needs jax.config.update('jax_enable_x64', True)")
    alpha_n = float(alpha_n)
    m = grain_mass(radius, density)
    K = default_stiffness(radius, density) if K_n is None else float(K_n)
    if not K > 0:
        raise ValueError(f"K_n must be > 0 (N/m), got {K_n}")
    vx, vy = v0
    X_w = wall_position(v0, g, radius) if wall_x is None else float(wall_x)
    if not X_w - radius > 0 or not vx > 0:
        raise ValueError("the wall must lie ahead of the grain (wall_x > R, v_x > 0)")
    t_choc = (X_w - radius) / vx
    dur_th = math.pi * math.sqrt(m / K) / math.sqrt(1.0 - alpha_n**2)
    T = 2.0 * t_choc + dur_th
    n_total = max(1, math.ceil(T / dt * (1.0 - 1e-12)))
    # contact window: from 0.5 Δt before the expected start to 2 Δt after it
    n1 = max(0, math.floor((t_choc - 0.5 * dur_th) / dt) - 2)
    n2 = min(n_total - n1, math.ceil(2.5 * dur_th / dt) + 5)
    n3 = n_total - n1 - n2

    model, state0 = _base(bool(allow_attractive), None if dtype is None else np.dtype(dtype).name,
                          float(radius), float(density), tuple(map(float, v0)), float(g), X_w)
    params = dj.make_params(model.laws, 1, 1, dict(K_n=K, alpha_n=alpha_n), None, dt=dt,
                            gravity=(0.0, -g, 0.0), dim=3, dtype=state0.particles.x.dtype)
    run = _Run(model, params, dj.refresh_accelerations(model, params, state0))
    if run.state.particles.x.dtype != np.float64 and flight == "simulate":
        warnings.warn(
            "wall_impact in single precision: the position increments v dt are a few hundred "
            "ulp of x ≈ 0.1 m and their rounding bias accumulates over the flight to more "
            "than the largest overlap (≈ 6e-6 m); use float64 (jax_enable_x64)",
            RuntimeWarning, stacklevel=2)
    x0 = np.asarray(run.state.particles.x[0], float)
    v0_ = np.asarray(run.state.particles.v[0], float)

    if flight not in ("simulate", "analytic"):
        raise ValueError(f"flight must be 'simulate' or 'analytic', got {flight!r}")
    acc = np.array([0.0, -g, 0.0])
    tic = time.perf_counter()
    counts1 = _flight_counts(n1, record_every, n_frames)
    if flight == "simulate":
        a = _run_phase(run, counts1)
    else:  # velocity Verlet is exact in free flight: jump to step n1 analytically
        a = _ballistic(x0, v0_, 0.0, counts1, dt, acc)
        t1 = n1 * dt
        x1, v1 = x0 + v0_ * t1 + 0.5 * acc * t1**2, v0_ + acc * t1
        st = run.state
        dtp = st.particles.x.dtype
        P1 = dataclasses.replace(st.particles, x=jnp.asarray(x1[None], dtp),
                                 v=jnp.asarray(v1[None], dtp))
        st = dataclasses.replace(st, particles=P1, t=jnp.asarray(t1, st.t.dtype),
                                 step=jnp.asarray(n1, st.step.dtype))
        run.state = dj.refresh_accelerations(model, params, st)
    fine = n2 <= _FINE_FRAMES
    b = _run_phase(run, np.r_[np.ones(n2, np.int64), np.zeros(_FINE_FRAMES - n2, np.int64)]
                   if fine else _spread(n2, _FINE_FRAMES))
    counts3 = _flight_counts(n3, record_every, n_frames)
    xb, vb = b["x"][-1].astype(float), b["v"][-1].astype(float)
    left = (X_w - xb[0] - radius > 0) and vb[0] < 0 and b["F_n"][-1] == 0
    if flight == "analytic" and left:
        c = _ballistic(xb, vb, float(b["t"][-1]), counts3, dt, acc)
    else:
        c = _run_phase(run, counts3)
    runtime = time.perf_counter() - tic

    obs = {k: np.concatenate([a[k], b[k], c[k]]) for k in a}
    t = np.r_[0.0, obs["t"]]
    X = np.vstack([x0, obs["x"]])
    V = np.vstack([v0_, obs["v"]])
    F = np.r_[0.0, obs["F_n"]]
    D_n = X_w - X[:, 0] - radius
    t_in, t_out = _crossings(t, D_n)

    t_end = float(t[-1])
    final = X[-1, :2]
    ref = np.array(analytic_trajectory(t_end, alpha_n, K, True, radius, density, v0, g, X_w))
    ref_i = np.array(analytic_trajectory(t_end, alpha_n, K, False, radius, density, v0, g, X_w))
    # the contact window plus its neighbours (so that both crossings are bracketed)
    lo, hi = len(a["t"]), len(a["t"]) + len(b["t"]) + 2
    return dict(
        t=t, x=X[:, 0], y=X[:, 1], vx=V[:, 0], vy=V[:, 1],
        contact=dict(t=t[lo:hi], D_n=D_n[lo:hi], F_n=F[lo:hi]),
        final_position=final, reference=ref, reference_instant=ref_i,
        D_e=float(np.linalg.norm(final - ref)), D_e_instant=float(np.linalg.norm(final - ref_i)),
        e_n=float(abs(V[-1, 0]) / abs(v0_[0])), e_theory=float(dj.restitution_from_alpha(alpha_n)),
        contact_duration=t_out - t_in, contact_duration_theory=dur_th, contact_start=t_in,
        t_choc=t_choc, max_overlap=float(max(0.0, -D_n.min())), touched=bool(np.any(D_n < 0)),
        K_n=K, mass=m, dt=dt, alpha_n=alpha_n, allow_attractive=bool(allow_attractive),
        n_steps=n_total, t_end=t_end, wall_x=X_w, runtime_s=runtime,
    )


def de_versus_dt(dts=None, alpha_n=0.0, K_n=None, allow_attractive=False, dtype=None,
                 flight="simulate"):
    """Fig. 2.27 data: D_e (and D_e_instant, e_n, contact duration) versus dt.

    dts [s]: default ``np.logspace(-7, -4, 25)`` (8 per decade; ≈ 8e6 steps in all with
    the default ``flight="simulate"``, ≈ 15 s on 2 CPU cores). Returns a dict of arrays keyed ``dt, D_e,
    D_e_instant, e_n, contact_duration, runtime_s`` plus ``contact_duration_theory`` and
    ``dt_max_thesis`` (2e-6 s).
    """
    dts = np.logspace(-7, -4, 25) if dts is None else np.asarray(dts, float)
    keys = ("D_e", "D_e_instant", "e_n", "contact_duration", "runtime_s")
    out = {k: [] for k in keys}
    r = None
    for dt in dts:
        r = wall_impact(dt, alpha_n=alpha_n, K_n=K_n, allow_attractive=allow_attractive,
                        dtype=dtype, flight=flight)
        for k in keys:
            out[k].append(r[k])
    out = {k: np.asarray(v) for k, v in out.items()}
    out["dt"] = dts
    out["contact_duration_theory"] = r["contact_duration_theory"] if r else math.nan
    out["dt_max_thesis"] = DT_MAX_THESIS
    return out


def restitution_versus_alpha(alphas=None, dt=1e-8, K_n=None, dtype=None, flight="analytic"):
    """Fig. 2.29 data: measured e_n versus α_n for both damping conventions.

    The measured e converges to the exact value like O(α_n ω dt) (the force jumps by
    ν_n v_n when the contact starts and ends, at an arbitrary instant inside a step):
    with dt = 1e-8 s (2000 steps per contact) the attractive convention matches eq. 2.58
    within 0.2 % for α_n ≤ 0.5. ``flight="analytic"`` (see :func:`wall_impact`) keeps
    each run to the contact window.

    alphas: default 0, 0.1, ..., 0.9 and 0.215 (e = 0.5, fig. 2.30). Returns a dict of
    arrays: ``alpha_n``, ``e_attractive`` (allow_attractive=True), ``e_clipped``
    (allow_attractive=False), ``e_theory`` = exp(−α_n π/√(1 − α_n²)) (inverse of eq.
    2.58), ``alpha_eq_2_58_attractive`` / ``_clipped`` (eq. 2.58 applied to the measured
    e), ``runtime_s`` (both runs of each α), ``dt``.
    """
    alphas = np.sort(np.r_[np.linspace(0.0, 0.9, 10), 0.215]) if alphas is None else np.asarray(alphas, float)
    e_att, e_clip, rt = [], [], []
    for a in alphas:
        r1 = wall_impact(dt, alpha_n=a, K_n=K_n, allow_attractive=True, dtype=dtype,
                         flight=flight)
        r2 = wall_impact(dt, alpha_n=a, K_n=K_n, allow_attractive=False, dtype=dtype,
                         flight=flight)
        e_att.append(r1["e_n"])
        e_clip.append(r2["e_n"])
        rt.append(r1["runtime_s"] + r2["runtime_s"])
    e_att, e_clip = np.asarray(e_att), np.asarray(e_clip)
    return dict(alpha_n=alphas, e_attractive=e_att, e_clipped=e_clip,
                e_theory=dj.restitution_from_alpha(alphas),
                alpha_eq_2_58_attractive=dj.alpha_from_restitution(np.minimum(e_att, 1.0)),
                alpha_eq_2_58_clipped=dj.alpha_from_restitution(np.minimum(e_clip, 1.0)),
                runtime_s=np.asarray(rt), dt=dt)


# -- figures -------------------------------------------------------------------------
def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _plt().close(fig)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_fig_2_26(path, dts=(1e-6, 1e-5)):
    """Fig. 2.26: trajectories for several dt and the exact one; saves a PNG at ``path``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    r = None
    for k, dt in enumerate(dts):
        r = wall_impact(dt)
        ax.plot(r["x"] * 1e3, r["y"] * 1e3, lw=3.5 if k == 0 else 1.5, alpha=0.6 if k == 0 else 1,
                label=f"Velocity Verlet, dt = {dt:.0e} s")
    t = np.linspace(0.0, r["t_end"], 2000)
    xa, ya = analytic_trajectory(t)
    ax.plot(xa * 1e3, ya * 1e3, "k--", lw=1, label="theory")
    ax.axvline(r["wall_x"] * 1e3, color="0.3", lw=3, label="wall (x = X_w)")
    ax.plot(0, 0, "ko", ms=4)
    ax.set_xlabel("x of the centre [mm]")
    ax.set_ylabel("y of the centre [mm]")
    ax.set_title("Grain thrown against a vertical wall (thesis fig. 2.26)")
    ax.legend(fontsize=8)
    _save(fig, path)
    return path


def plot_fig_2_27(path, data=None):
    """Fig. 2.27: D_e versus dt (log–log); saves a PNG at ``path``. Returns the data."""
    plt = _plt()
    d = de_versus_dt() if data is None else data
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.loglog(d["dt"], d["D_e"], "o-", label="$D_e$: reference with contact duration")
    ax.loglog(d["dt"], d["D_e_instant"], "s--", mfc="none",
              label="$D_e$: reference = instantaneous bounce (thesis)")
    ax.axvline(d["dt_max_thesis"], color="r", ls=":", label=r"$\delta t^{max}$ = 2e-6 s (thesis)")
    ax.axvline(d["contact_duration_theory"], color="0.5", ls="-.",
               label=r"$\Delta t_c = \pi\sqrt{m/K_n}$")
    ax.set_xlabel("time step dt [s]")
    ax.set_ylabel("$D_e$ [m]")
    ax.set_title("Final-position error versus time step (thesis fig. 2.27)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)
    return d


def plot_fig_2_28(path, dts=(1e-7, 1e-6, 2e-6, 5e-6, 1e-5)):
    """Fig. 2.28: D_n during the impact for several dt and eq. 2.54; saves a PNG."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    r = None
    for dt in dts:
        r = wall_impact(dt)
        c = r["contact"]
        ax.plot((c["t"] - r["t_choc"]) * 1e6, c["D_n"] * 1e6, ".-", ms=3, lw=0.8,
                label=f"dt = {dt:.0e} s")
    tau = np.linspace(0.0, r["contact_duration_theory"], 400)
    Dmax = r["vx"][0] * r["contact_duration_theory"] / math.pi  # v/ω
    ax.plot(tau * 1e6, -Dmax * np.sin(math.pi * tau / r["contact_duration_theory"]) * 1e6,
            "k--", lw=1.2, label="eq. 2.54 (oscillating mass)")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlim(-0.25 * r["contact_duration_theory"] * 1e6, 1.5 * r["contact_duration_theory"] * 1e6)
    ax.set_ylim(-1.4 * Dmax * 1e6, 1.0 * Dmax * 1e6)
    ax.set_xlabel(r"$t - t_{choc}$ [µs]")
    ax.set_ylabel(r"$D_n$ [µm]")
    ax.set_title("Normal distance during the impact (thesis fig. 2.28)")
    ax.legend(fontsize=8, loc="upper center")
    _save(fig, path)
    return path


def plot_fig_2_29(path, data=None):
    """Fig. 2.29: α_n versus e_n, measured (both conventions) and eq. 2.58; saves a PNG."""
    plt = _plt()
    d = restitution_versus_alpha() if data is None else data
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    e = np.linspace(1e-3, 1.0, 400)
    ax.plot(e, dj.alpha_from_restitution(e), "k-", lw=1.2,
            label=r"eq. 2.58: $\alpha_n = -\ln e_n/\sqrt{\ln^2 e_n + \pi^2}$")
    ax.plot(d["e_attractive"], d["alpha_n"], "o", label="computed, attractive force allowed")
    ax.plot(d["e_clipped"], d["alpha_n"], "s", mfc="none", label="computed, force clipped at 0")
    ax.set_xlabel("restitution coefficient $e_n$")
    ax.set_ylabel(r"damping ratio $\alpha_n$")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1)
    ax.grid(True, alpha=0.3)
    ax.set_title("Damping ratio and restitution (thesis fig. 2.29)")
    ax.legend(fontsize=8)
    _save(fig, path)
    return d


def run_cli(a):
    """``dem-jax impact [OUTDIR]``: write figs. 2.26–2.29 into OUTDIR (float64)."""
    jax.config.update("jax_enable_x64", True)
    out = a.out
    os.makedirs(out, exist_ok=True)
    plot_fig_2_26(os.path.join(out, "fig_2_26_trajectories.png"))
    d = plot_fig_2_27(os.path.join(out, "fig_2_27_De_vs_dt.png"))
    plot_fig_2_28(os.path.join(out, "fig_2_28_normal_distance.png"))
    r = plot_fig_2_29(os.path.join(out, "fig_2_29_restitution.png"))
    for dt, De, Dei, e in zip(d["dt"], d["D_e"], d["D_e_instant"], d["e_n"]):
        print(f"dt = {dt:.3e} s  D_e = {De:.3e} m  D_e_instant = {Dei:.3e} m  e_n = {e:.5f}")
    for a, ea, ec, et in zip(r["alpha_n"], r["e_attractive"], r["e_clipped"], r["e_theory"]):
        print(f"alpha_n = {a:.3f}  e(attractive) = {ea:.4f}  e(clipped) = {ec:.4f}  theory = {et:.4f}")
    print(f"figures: {out}")
    return 0


def main(argv=None):
    """``python -m dem_jax.scenes.impact [OUTDIR]`` = ``dem-jax impact ...``."""
    from ..cli import scene_main
    return scene_main("impact", argv)


if __name__ == "__main__":
    sys.exit(main())
