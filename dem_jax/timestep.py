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


def critical_time_step(laws, params, particles, v_max=1.0):
    """Δt_c of the system: π√(m_eff,min/K_max) for linear/plastic laws; for Hertz the
    impact duration at ``v_max`` [m/s] (the largest expected normal velocity); for the
    simplified JKR law the smaller of its Hertz-like impact duration and the period
    estimate about its force-free overlap (see the code comment); with solid joints, at
    most their half-periods (:func:`_joint_duration`)."""
    kappa = float(params.mass_factor)
    m = kappa * np.asarray(particles.mass)
    m_eff = smallest_effective_mass(m)
    sp = params.species
    if laws.normal == "hertz":
        from .laws.contact import hertz_modulus
        E, nu = np.asarray(sp["E"]), np.asarray(sp["nu"])
        E, nu = (np.diag(E), np.diag(nu)) if E.ndim == 2 else (E, nu)
        E_star = float(np.max(hertz_modulus(E, nu, E, nu)))
        if params.walls:
            Ew, nuw = np.asarray(params.walls["E"]), np.asarray(params.walls["nu"])
            E_star = max(E_star, float(np.max(hertz_modulus(E.max(), nu.min(), Ew, nuw))))
        R_min = float(np.min(np.asarray(particles.radius)))
        return min(float(hertz_contact_duration(m_eff, R_min / 2.0, E_star, v_max)),
                   _joint_duration(laws, params, particles))
    if laws.normal == "jkr_simplified":
        # eq. 2.6 = Hertz-like repulsion K_jkr √R δ^{3/2} (E* ≡ 3/4 K_jkr) minus adhesion:
        # the smaller of the Hertz impact duration at v_max and π√(m_eff/K_eq), K_eq the
        # tangent stiffness at the force-free overlap δ_0 = (6πw/K)^{2/3} R^{1/3}, i.e.
        # K_eq = 3/4 K^{2/3} (6πw)^{1/3} R^{2/3}, at the largest pair R_eff = R_max/2.
        K_max = float(np.max(np.asarray(sp["K_jkr"])))
        if params.walls:  # walls are not adhesive: Hertz-like only
            K_max = max(K_max, float(np.max(np.asarray(params.walls["K_jkr"]))))
        R = np.asarray(particles.radius)
        dt_c = float(hertz_contact_duration(m_eff, float(R.min()) / 2.0, 0.75 * K_max, v_max))
        w_max = float(np.max(np.asarray(sp["w_adh"])))
        if w_max > 0:
            K_eq = 0.75 * (K_max * R.max() / 2) ** (2 / 3) * (6 * np.pi * w_max) ** (1 / 3)
            dt_c = min(dt_c, float(contact_duration(m_eff, K_eq)))
        return min(dt_c, _joint_duration(laws, params, particles))
    K = float(np.max(np.asarray(sp["K_unload" if laws.normal == "plastic" else "K_n"])))
    if params.walls:
        K = max(K, float(np.max(np.asarray(params.walls["K_n"]))))
    return min(float(contact_duration(m_eff, K)), _joint_duration(laws, params, particles))


def _joint_duration(laws, params, particles):
    """Half-periods of a solid joint (eq. 2.12): π√(m_eff,min/Ψ_max) for its normal and
    shear springs, π√(I_eff,min/Ψ_rot,max) for bending and twisting, π√((I/R²)_eff,min/Ψ_t)
    for the shear spring turning the grains (inf without joints)."""
    if laws.joint is None:
        return np.inf
    kappa = float(params.mass_factor)
    sp = params.species
    mx = lambda k: float(np.max(np.asarray(sp[k])))
    K = max(mx("Psi_n_comp"), mx("Psi_n_trac"), mx("Psi_t"))
    out = float(contact_duration(smallest_effective_mass(kappa * np.asarray(particles.mass)), K))
    I = kappa * np.asarray(particles.inertia)
    K_rot = max(mx("Psi_bend"), mx("Psi_twist"))
    if K_rot > 0:
        out = min(out, float(np.pi * np.sqrt(smallest_effective_mass(I) / K_rot)))
    if mx("Psi_t") > 0:  # the shear spring acting at the lever R on the grains' rotation
        I_R2 = smallest_effective_mass(I / np.asarray(particles.radius) ** 2)
        out = min(out, float(np.pi * np.sqrt(I_R2 / mx("Psi_t"))))
    return out


def check_time_step(dt, dt_c, fraction=0.1):
    """Warn when dt exceeds ``fraction`` × Δt_c (the thesis uses 5–10 %)."""
    if dt > fraction * dt_c:
        warnings.warn(
            f"dt = {dt:.3g} s exceeds {fraction:.0%} of the contact duration "
            f"Δt_c = {dt_c:.3g} s (dt/Δt_c = {dt / dt_c:.3f}); the integration may be "
            "inaccurate or unstable (thesis §2.3.6.1)", RuntimeWarning, stacklevel=2)
        return False
    return True
