"""Time-step helpers (thesis §2.3.6.1).

Linear contact: the contact of a mass m on a spring K lasts Δt_c = π√(m/K) (eq. 2.54);
the time step is taken as 5–10 % of Δt_c computed with the smallest effective mass and the
largest stiffness. Hertz: the contact duration for an impact at v is
t_H = 2.8683 (m_eff² / (R_eff E*² v))^{1/5} (Johnson, Contact Mechanics §11.4; the
coefficient is 2·(15/16)^{2/5}·1.4716); its linear equivalent stiffness is K = m_eff π²/t_H².
"""

from __future__ import annotations

import warnings

import numpy as np

HERTZ_DURATION_COEF = 2.0 * 1.4716 * (15.0 / 16.0) ** 0.4


def contact_duration(m_eff, K_n):
    """Δt_c = π√(m_eff/K_n) [s] (eq. 2.54)."""
    m_eff, K_n = np.asarray(m_eff, float), np.asarray(K_n, float)
    if np.any(m_eff <= 0) or np.any(K_n <= 0):
        raise ValueError("m_eff (kg) and K_n (N/m) must be > 0")
    return np.pi * np.sqrt(m_eff / K_n)


def hertz_contact_duration(m_eff, R_eff, E_star, v_impact):
    """Duration of a Hertz impact [s] at normal velocity v_impact [m/s]."""
    v = np.abs(np.asarray(v_impact, float))
    if np.any(v <= 0):
        raise ValueError("v_impact must be non-zero (m/s)")
    return HERTZ_DURATION_COEF * (np.asarray(m_eff) ** 2 / (np.asarray(R_eff) * np.asarray(E_star) ** 2 * v)) ** 0.2


def smallest_effective_mass(mass, with_walls=True):
    """m_eff,min: the two lightest grains against each other (m_1 m_2/(m_1 + m_2))."""
    m = np.sort(np.asarray(mass, float).ravel())
    if m.size == 1:
        return float(m[0]) if with_walls else np.inf
    return float(m[0] * m[1] / (m[0] + m[1]))


def system_effective_mass(params, particles) -> float:
    """m_eff,min [kg] of the two lightest grains, masses scaled by the mass factor κ."""
    return smallest_effective_mass(float(params.mass_factor) * np.asarray(particles.mass))


def stiffness_rule(name):
    """The time-step rule of a law whose stiffness [N/m] is the parameter ``name``:
    Δt_c = π√(m_eff,min/K_max) (eq. 2.54), K_max the largest grain or wall value."""

    def rule(params, particles, v_max=1.0):
        K = float(np.max(np.asarray(params.species[name])))
        if params.walls and name in params.walls:
            K = max(K, float(np.max(np.asarray(params.walls[name]))))
        return float(contact_duration(system_effective_mass(params, particles), K))

    rule.__qualname__ = f"stiffness_rule({name!r})"
    return rule


def critical_time_step(laws, params, particles, v_max=1.0):
    """Δt_c of the system: the smallest of the bounds of the model's laws (each law's
    ``Law.dt`` rule, laws/registry.py): π√(m_eff,min/K_max) for linear/plastic laws
    (:func:`stiffness_rule`); for Hertz the impact duration at ``v_max`` [m/s] (the
    largest expected normal velocity); for the simplified JKR law the smaller of its
    Hertz-like impact duration and the period about its force-free overlap; with solid
    joints, at most their half-periods (:func:`dem_jax.laws.joint.delenne_time_step`)."""
    rules = [law.dt for law in laws.laws() if law.dt is not None]
    return min(rule(params, particles, v_max) for rule in rules)


def check_time_step(dt, dt_c, fraction=0.1):
    """Warn when dt exceeds ``fraction`` × Δt_c (the thesis uses 5–10 %)."""
    if dt > fraction * dt_c:
        warnings.warn(
            f"dt = {dt:.3g} s exceeds {fraction:.0%} of the contact duration "
            f"Δt_c = {dt_c:.3g} s (dt/Δt_c = {dt / dt_c:.3f}); the integration may be "
            "inaccurate or unstable (thesis §2.3.6.1)", RuntimeWarning, stacklevel=2)
        return False
    return True


# --- explicit bounds of the tangential laws -------------------------------------------------
#: the explicit-step number S below which a tangential law's stick branch is stable under
#: velocity Verlet (|1 − S| < 1 for the viscous law, ω δt < 2 for the spring)
STICK_BOUND = 2.0

#: tangential law -> the kind of its stick branch: 'viscous' F_t = −K_t v_t (K_t [N·s/m],
#: eq. 2.16), 'spring' F_t = −K_t ξ, ξ̇ = v_t (K_t [N/m]); Norton–Hoff has no linear stick
#: branch (F_t ∝ |v_t|^p, p ≤ 1) and no bound here
TANGENTIAL_BRANCHES = {"coulomb": "viscous", "spring_slider": "spring"}


def grain_compliance(particles, mass_factor=1.0, clumps=None):
    """Tangential compliance of each grain at its contact point, c_i [1/kg].

    c_i = (1/m_i + R_i²/I_i)/κ_m for a free grain (the contact point's velocity change per
    unit tangential impulse: translation plus rotation about the centre; solid spheres
    I = 2/5 m R² give 3.5/m, disks I = 1/2 m R² give 3/m), computed from the grains' own
    ``mass`` and ``inertia`` so that any other inertia is counted as it is; 0 for a blocked
    grain (its velocity is prescribed); for a member of a clump (translation only,
    :class:`~dem_jax.Clumps`) 1/M_k when an axis of its clump is force-driven, else 0."""
    m = np.asarray(particles.mass, float)
    R = np.asarray(particles.radius, float)
    Inertia = np.asarray(particles.inertia, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where((m > 0) & (Inertia > 0), (1.0 / m + R ** 2 / Inertia), np.inf)
    c = c / float(mass_factor)
    c = np.where(np.asarray(particles.blocked, bool), 0.0, c)
    if clumps is not None:
        from .drivers import FORCE_DRIVERS
        member = np.asarray(clumps.member)
        M = np.asarray(clumps.mass, float)
        forced = np.array([any(a in FORCE_DRIVERS for a in dr) for dr in clumps.drivers], bool)
        cl = np.where(forced & (M > 0), 1.0 / np.where(M > 0, M, 1.0), 0.0)
        c = np.where(member >= 0, cl[np.maximum(member, 0)] if member.size else 0.0, c)
    return c


def wall_compliance(walls):
    """Tangential compliance of each wall, c_w [1/kg]: 1/M_w when an axis of the wall is
    force-driven (walls translate only; the axis may be the wall's normal, so this is an
    upper bound), else 0 (a position-driven wall does not yield)."""
    if walls is None or not walls.n:
        return np.zeros(0)
    from .drivers import FORCE_DRIVERS
    M = np.asarray(walls.mass, float)
    forced = np.array([any(a in FORCE_DRIVERS for a in dr) for dr in walls.drivers], bool)
    return np.where(forced & (M > 0), 1.0 / np.where(M > 0, M, 1.0), 0.0)


def stick_number(branch, K_t, dt, c_1, c_2):
    """Explicit-step number S of a tangential law's stick branch on one pair [-].

    viscous (regularized Coulomb, eq. 2.16, F_t = −K_t v_t, K_t [N·s/m]): the sliding
    velocity's update under velocity Verlet is v_t ← (1 − S) v_t with
    S = K_t δt (c_1 + c_2), stable for S < 2 (monotone for S < 1); beyond, v_t grows until
    F_t is capped at μ F_rep and flips sign every step (chatter; the tangents of a
    differentiated run diverge although the primal stays bounded).
    spring (spring_slider, F_t = −K_t ξ, K_t [N/m]): an oscillator of ω² = K_t (c_1 + c_2),
    S = ω δt = δt √(K_t (c_1 + c_2)), stable for S < 2 (the usual spring criterion; with
    eq. 2.54's Δt_c = π/ω, δt < 2Δt_c/π).
    c_1, c_2: the two sides' tangential compliances [1/kg] (:func:`grain_compliance`;
    3.5/m for a solid sphere, 3/m for a disk, 0 for a wall that does not yield), δt [s]."""
    if branch not in ("viscous", "spring"):
        raise ValueError(f"branch must be 'viscous' or 'spring', got {branch!r}")
    for name, v in (("K_t", K_t), ("dt", dt)):
        if not np.all(np.asarray(v, float) >= 0):
            raise ValueError(f"stick_number: {name} must be >= 0, got {v!r}")
    if not np.all(np.asarray(c_1, float) + np.asarray(c_2, float) >= 0):
        raise ValueError(f"stick_number: c_1 + c_2 must be >= 0 (1/kg), got {c_1!r}, {c_2!r}")
    kc = np.asarray(K_t, float) * (np.asarray(c_1, float) + np.asarray(c_2, float))
    return kc * dt if branch == "viscous" else np.sqrt(kc) * dt


def stable_limits(branch, K_t, dt, c_1, c_2, bound=STICK_BOUND):
    """(largest stable K_t at this δt, largest stable δt at this K_t) for S = ``bound``:
    viscous K_t = 2/(δt Σc), δt = 2/(K_t Σc); spring K_t = 4/(δt² Σc), δt = 2/√(K_t Σc)."""
    c = float(c_1) + float(c_2)
    if branch == "viscous":
        return bound / (dt * c), bound / (K_t * c)
    return bound ** 2 / (dt ** 2 * c), bound / np.sqrt(K_t * c)


def tangential_stability(laws, params, particles, walls=None, clumps=None):
    """Explicit-step numbers S of the tangential law's stick branch (:func:`stick_number`)
    for every species pair and every species–wall pair, each with its worst-case grains.

    Each species is represented by its most compliant mobile grain (largest c_i of
    :func:`grain_compliance`: for grains of one density and shape, the smallest one — the
    worst case, as the time step's m_eff,min of eq. 2.54); a pair (a, b) takes the mixed
    K_t and μ of the species table (:data:`dem_jax.params.MIXING`), a grain–wall pair the
    wall's own K_t•, μ•. Pairs without friction (μ = 0: no tangential force) or with two
    non-yielding sides are left out, and so are all pairs when the law has no linear stick
    branch (:data:`TANGENTIAL_BRANCHES`). masses [kg] are κ_m × the true ones.

    Returns a list of dicts, largest S first: ``pair`` ('species 0-species 1',
    'species 0-wall 2'), ``law``, ``branch``, ``K_t`` [N·s/m or N/m], ``dt`` [s], ``S``,
    ``m_1``, ``m_2`` (mass of the worst grain of each side [kg]; inf for a wall),
    ``c_1``, ``c_2`` [1/kg], ``K_t_max`` and ``dt_max`` (S = 2)."""
    from .params import pair_params

    law = getattr(laws, "tangential", None)
    branch = TANGENTIAL_BRANCHES.get(law)
    if branch is None or "K_t" not in params.species:
        return []
    dt = float(np.asarray(params.dt))
    kappa = float(np.asarray(params.mass_factor))
    c = grain_compliance(particles, kappa, clumps)
    sp = np.asarray(particles.species)
    m = kappa * np.asarray(particles.mass, float)
    if clumps is not None:
        member = np.asarray(clumps.member)
        M = np.asarray(clumps.mass, float)
        m = np.where(member >= 0, M[np.maximum(member, 0)] if member.size else 0.0, m)
    worst = {}  # species -> (c, mass of that grain)
    for s in np.unique(sp):
        k = np.nonzero(sp == s)[0]
        j = k[np.argmax(c[k])]
        if c[j] > 0:
            worst[int(s)] = (float(c[j]), float(m[j]))
    table = {k: np.asarray(v) for k, v in params.species.items() if k in ("K_t", "mu")}
    rows = []

    def row(pair, K_t, c1, m1, c2, m2):
        S = float(stick_number(branch, K_t, dt, c1, c2))
        K_max, dt_max = stable_limits(branch, K_t if K_t > 0 else 1.0, dt, c1, c2)
        dt_max = dt_max if K_t > 0 else np.inf
        rows.append(dict(pair=pair, law=law, branch=branch, K_t=float(K_t), dt=dt, S=S,
                         m_1=m1, m_2=m2, c_1=c1, c_2=c2, K_t_max=float(K_max),
                         dt_max=float(dt_max)))

    keys = sorted(worst)
    for ia, a in enumerate(keys):
        for b in keys[ia:]:
            p = pair_params(("K_t", "mu"), table, np.asarray(a), np.asarray(b))
            if float(p["mu"]) > 0:
                row(f"species {a}-species {b}", float(p["K_t"]), *worst[a], *worst[b])
    from .laws.registry import TANGENTIAL_LAWS
    n_w = 0 if walls is None or not TANGENTIAL_LAWS[law].walls else walls.n
    if n_w and "K_t" in params.walls and "mu" in params.walls:
        cw = wall_compliance(walls)
        Mw = np.asarray(walls.mass, float)
        Kw, muw = np.asarray(params.walls["K_t"], float), np.asarray(params.walls["mu"], float)
        for w in range(n_w):
            if muw[w] <= 0:
                continue
            for a in keys:
                row(f"species {a}-wall {w}", float(Kw[w]), *worst[a], float(cw[w]),
                    float(Mw[w]) if cw[w] > 0 else np.inf)
    rows.sort(key=lambda r: -r["S"])
    return rows


# what to change, for a forward run (measured on the compression, hopper and shear scenes,
# README *Engine*): the chattering force stays at the Coulomb cap and holds a contact, while a
# K_t lowered to S < 2 at the same dt makes friction viscous (the samples 5 % weaker)
FORWARD_ADVICE = ("for gradients keep S < 2 (lower dt, or K_t); in a forward run the force "
                  "stays at the Coulomb cap (a chattering contact moves by ~mu F_n (c1 + c2) "
                  "dt^2 per step), and lowering K_t at this dt makes friction viscous below "
                  "v = mu F_n / K_t: lower dt, or lower K_t only if mu F_n (c1 + c2) dt is "
                  "small against the sliding velocities (or raise the mass factor where the "
                  "scene has one)")


def check_tangential_stability(rows, action="warn", bound=STICK_BOUND, stacklevel=2,
                               advice=FORWARD_ADVICE):
    """Warn (``action='warn'``), raise ``ValueError`` ('raise') or do nothing ('ignore')
    when a row of :func:`tangential_stability` has S > ``bound``; the message names the
    pair, K_t, δt, S and the largest stable K_t and δt, then ``advice`` (what to change, in
    the caller's names). Returns True when every S ≤ bound."""
    if action not in ("warn", "raise", "ignore"):
        raise ValueError(f"unstable must be 'warn', 'raise' or 'ignore', got {action!r}")
    bad = [r for r in rows if r["S"] > bound]
    if not bad or action == "ignore":
        return not bad
    unit = "N.s/m" if bad[0]["branch"] == "viscous" else "N/m"
    formula = ("S = K_t dt (c1 + c2)" if bad[0]["branch"] == "viscous"
               else "S = dt sqrt(K_t (c1 + c2))")
    parts = []
    for r in bad[:6]:
        sides = f"m1 = {r['m_1']:.3g} kg" + (
            ", wall" if not np.isfinite(r["m_2"]) else f", m2 = {r['m_2']:.3g} kg")
        parts.append(f"{r['pair']} (lightest grains: {sides}): K_t = {r['K_t']:.3g} {unit}, "
                     f"dt = {r['dt']:.3g} s, S = {r['S']:.3g}; stable for K_t < "
                     f"{r['K_t_max']:.3g} {unit} or dt < {r['dt_max']:.3g} s")
    more = f" (and {len(bad) - 6} more pairs)" if len(bad) > 6 else ""
    msg = (f"tangential law {bad[0]['law']!r}: its stick branch is explicitly unstable "
           f"({formula} > {bound:g}, c = 1/m + R^2/I per grain: 3.5/m for spheres, 3/m for "
           f"disks) for {'; '.join(parts)}{more}. The contacts chatter (F_t flips sign each "
           f"step at the Coulomb cap) and the derivatives of a differentiated run diverge; "
           f"{advice}")
    if action == "raise":
        raise ValueError(msg)
    warnings.warn(msg + " (unstable='ignore' silences this, 'raise' refuses)", RuntimeWarning,
                  stacklevel=stacklevel + 1)
    return False
