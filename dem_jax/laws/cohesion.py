"""Normal cohesion laws (thesis §2.2.2).

Each status-based law is a pure function on one pair::

    law(g, p, s) -> (F_coh, s_new)

``g`` is the pair geometry (laws/geometry.py: ``D_n``, ``R_i``, ``R_j``, ``R_eff``), ``p`` the
pair parameters, ``s`` the pair state. F_coh ≤ 0 [N] is the cohesive term added to the
normal force F_n (thesis: "un terme négatif F_coh", §2.2.2), so the repulsive part used by
the friction threshold is F_n − F_coh (eq. 2.16). Every law carries a cohesion status
``bonded`` (thesis Υ_coh: 1.0 = "actif", 0.0 = "inactif"); the zero state (all laws'
``*_state`` entries start at 0) is an inactive bond.

Status update (hysteresis, fig. 2.6b, fig. 2.12), evaluated on the current D_n::

    bonded_new = 1            if D_n ≤ D_form
               = 0            if D_n > D_rupt
               = bonded_old   otherwise (D_form < D_n ≤ D_rupt)

with D_form ≤ D_rupt; D_form = D_rupt = D° is the reversible law of fig. 2.6a. The force of
the step uses the updated status, so a bond acts from the step at which it forms and not at
the step at which it breaks.

Functions are written for one pair but broadcast over arrays; gradients are finite in all
arguments everywhere (double-where guards, STYLE 5). Kinks: the capillary force has one at
D_n = 0 (constant for D_n < 0), the affine force at D_n = 0 and D_n = D_rupt; the status
jumps are discontinuities (zero gradient through the status).
"""

from __future__ import annotations

import jax.numpy as jnp

from .registry import Law, register, species_max

# --- Soulié et al. (2006) capillary force, eqs. 2.9–2.11 --------------------------------

_A0, _A1 = -1.1, -0.53                       # A = −1.1 V*^−0.53
_B_TH_LN, _B_TH_0 = -0.148, -0.96            # B = (−0.148 ln V* − 0.96) θ²
_B_LN, _B_0 = -0.0082, 0.48                  #     − 0.0082 ln V* + 0.48
_C_LN, _C_0 = 0.0018, 0.078                  # C = 0.0018 ln V* + 0.078


def _status(D_n, D_form, D_rupt, bonded):
    """Cohesion status with hysteresis: forms at D_n ≤ D_form, breaks at D_n > D_rupt."""
    return jnp.where(D_n <= D_form, 1.0, jnp.where(D_n > D_rupt, 0.0, bonded))


def capillary_force(D_n, R1, R2, V, theta, gamma):
    """Capillary bridge force of Soulié et al. (2006), thesis eqs. 2.9–2.10.

    F_coh = −π γ_L √(R_1 R_2) [exp(A D/R_2 + B) + C], D = max(D_n, 0)

    A = −1.1 V*^−0.53,
    B = (−0.148 ln V* − 0.96) θ² − 0.0082 ln V* + 0.48,
    C = 0.0018 ln V* + 0.078,       V* = V/R_2³,

    where R_2 is the LARGER radius (the two radii are sorted here, so the function is
    symmetric in R1, R2), ln the natural logarithm and θ the wetting angle in radians. For
    D_n < 0 (overlap) the force is the constant value at D_n = 0 (eq. 2.9, first line); the
    resulting kink at D_n = 0 has finite one-sided gradients (the derivative at exactly
    D_n = 0 is the one of the D_n < 0 branch, i.e. 0 w.r.t. D_n). At D_n = 0, θ = 0 the
    force is ≈ −κ √(R_1 R_2) with κ ≈ 0.4 N/m for water, almost independent of V (eq. 3.23,
    fig. 3.38). The law does not vanish before rupture: use it with
    :func:`capillary_rupture_distance`.

    Args (SI): D_n [m], R1, R2 [m], V bridge volume [m³], theta [rad], gamma surface
    tension γ_L [N/m]. Returns F_coh [N] (≤ 0 for V* > e^−43). Where V ≤ 0 (no liquid) the
    force is 0 with finite (zero) gradients instead of the log singularity.
    """
    D_n, R1, R2, V, theta, gamma = (jnp.asarray(x) for x in (D_n, R1, R2, V, theta, gamma))
    r_small = jnp.minimum(R1, R2)
    r_large = jnp.maximum(R1, R2)
    wet = V > 0
    v_star = jnp.where(wet, V, 1.0) / r_large**3
    ln_v = jnp.log(v_star)
    A = _A0 * jnp.power(v_star, _A1)
    B = (_B_TH_LN * ln_v + _B_TH_0) * theta**2 + _B_LN * ln_v + _B_0
    C = _C_LN * ln_v + _C_0
    gap = jnp.where(D_n > 0, D_n, 0.0)
    F = -jnp.pi * gamma * jnp.sqrt(r_small * r_large) * (jnp.exp(A * gap / r_large + B) + C)
    return jnp.where(wet, F, 0.0)


def capillary_rupture_distance(V, theta):
    """Rupture distance of a liquid bridge, D_rupt = (1 + θ/2) V^{1/3} [m] (eq. 2.11, Lian
    et al. 1993). V [m³], θ [rad]. 0 (finite gradient) where V ≤ 0."""
    V = jnp.asarray(V)
    wet = V > 0
    return jnp.where(wet, (1.0 + 0.5 * theta) * jnp.cbrt(jnp.where(wet, V, 1.0)), 0.0)


# --- status-based laws ---------------------------------------------------------------


def uniform(g, p, s):
    """Uniform cohesion, F_coh = −F° while the bond is active (eq. 2.4, fig. 2.6).

    Parameters: f0 = F° > 0 [N], D_form ≤ D_rupt [m] (D_form = D_rupt = D°: reversible,
    fig. 2.6a; D_form < D_rupt: hysteresis, fig. 2.6b). The force is the same at any
    D_n ≤ D_rupt of an active bond, overlaps included. Pair state: ``bonded``.
    """
    bonded = _status(g["D_n"], p["D_form"], p["D_rupt"], s["bonded"])
    F = jnp.where(bonded > 0, -p["f0"], 0.0)
    return F, dict(s, bonded=bonded)


def uniform_state(dim):
    return {"bonded": ()}


def affine(g, p, s):
    """Affine capillary cohesion (eq. 2.7, fig. 2.11) with a cohesion status.

    F_coh = −F°                     for D_n ≤ 0
          = (F°/D°) D_n − F°        for 0 < D_n ≤ D°
          = 0                       for D_n > D°

    with D° = D_rupt, so the force vanishes continuously at rupture (thesis: "la rupture du
    pont capillaire correspond à une force de cohésion nulle"). With D_form < D_rupt a bond
    forms at D_form with the affine value there, −F°(1 − D_form/D_rupt) when D_form > 0.
    Parameters: f0 = F° > 0 [N], D_form ≤ D_rupt [m] (D_rupt > 0). Pair state: ``bonded``.
    """
    D_n, D_rupt = g["D_n"], p["D_rupt"]
    bonded = _status(D_n, p["D_form"], D_rupt, s["bonded"])
    pos = D_rupt > 0
    frac = jnp.clip(D_n, 0.0, None) / jnp.where(pos, D_rupt, 1.0)
    F = -p["f0"] * jnp.clip(1.0 - frac, 0.0, 1.0)
    F = jnp.where(bonded > 0, jnp.where(pos, F, -p["f0"]), 0.0)
    return F, dict(s, bonded=bonded)


def affine_state(dim):
    return {"bonded": ()}


def capillary(g, p, s):
    """Capillary cohesion of Soulié et al. with hysteresis (eqs. 2.9–2.11, fig. 2.12).

    A bridge forms when D_n ≤ D_form (a global parameter, §2.2.2.2; 0 = at contact) and
    breaks when D_n > D_rupt = (1 + θ/2) V^{1/3}; while it exists
    F_coh = :func:`capillary_force` (D_n, R_i, R_j, V, θ, γ_L). The bridge volume V [m³] is
    per-pair state that this law reads and never changes: the liquid models (§3.1,
    DESIGN §6) assign it at formation and redistribute it at rupture. A bridge with V ≤ 0
    breaks at D_n > 0 and exerts no force.
    Parameters: theta [rad], gamma = γ_L [N/m], D_form [m].
    Pair state: ``bonded``, ``V`` [m³].
    """
    D_n, V, theta = g["D_n"], s["V"], p["theta"]
    bonded = _status(D_n, p["D_form"], capillary_rupture_distance(V, theta), s["bonded"])
    F = capillary_force(D_n, g["R_i"], g["R_j"], V, theta, p["gamma"])
    F = jnp.where(bonded > 0, F, 0.0)
    return F, dict(s, bonded=bonded)


def capillary_state(dim):
    return {"bonded": (), "V": ()}


def capillary_constant_volume(g, p, s):
    """Soulié capillary bridge (eqs. 2.9–2.11) whose volume is V_b when it forms.

    Without a liquid-distribution model every bridge carries the volume V_b [m³] given
    as a parameter; a broken bridge releases its volume (V = 0) and a re-formed one takes
    V_b again. Parameters: theta [rad], gamma [N/m], D_form [m], V_b [m³].
    Pair state: ``bonded``, ``V`` [m³].
    """
    V = jnp.where(s["V"] > 0, s["V"], p["V_b"])
    F, s = capillary(g, p, dict(s, V=V))
    return F, dict(s, V=jnp.where(s["bonded"] > 0, V, 0.0))


def capillary_liquid(g, p, s):
    """Soulié capillary bridge (eqs. 2.9–2.11) whose volume is managed by a liquid model
    (:mod:`dem_jax.liquid`: RAY, RES+, RES0, GRAV1, GRAVn). The force is scaled by the
    bridge ``weight`` (1 for a real bridge; a smooth value in (0, 1) only for the relaxed,
    differentiable bridge-density selection of :func:`dem_jax.liquid.distribute`).
    Parameters: theta [rad], gamma [N/m], D_form [m].
    Pair state: ``bonded``, ``V`` [m³], ``weight``.
    """
    F, s = capillary(g, p, s)
    return F * s["weight"], s


def capillary_liquid_state(dim):
    return {"bonded": (), "V": (), "weight": ()}


# --- contact adhesion (§2.2.2.1) -------------------------------------------------------


def pull_off(R_eff, w_adh, f):
    """Pull-off (adhesion) force added to Hertz, F_coh = −f π R w (eq. 2.5) [N].

    R_eff = R_i R_j/(R_i + R_j) [m] ("rayon réduit"), w_adh the thesis's surface energy γ
    [J/m²], f = 2 (DMT) or 1.5 (JKR) (Maugis 1999)."""
    return -f * jnp.pi * R_eff * w_adh


def _cbrt0(x):
    """x^{1/3} for x > 0, 0 (finite, zero gradient) for x ≤ 0."""
    pos = x > 0
    return jnp.where(pos, jnp.cbrt(jnp.where(pos, x, 1.0)), 0.0)


def jkr_rupture_distance(R_eff, w_adh, K_jkr):
    """Rupture distance of the simplified JKR law as printed in the thesis (eq. 2.6):
    D_rupt = (R (6πγ)² / (4 K_n²))^{1/3} [m]; 0 with finite gradients where w_adh = 0."""
    return _cbrt0(R_eff * (6.0 * jnp.pi * w_adh) ** 2 / (4.0 * K_jkr**2))


def jkr_simplified_parts(g, p, s):
    """Eq. 2.6 split into its repulsive and adhesive parts.

    With δ = D_rupt − D_n (> 0 while the bond acts) and A = √(6π w_adh K_jkr):
    F_rep = K_jkr R^{1/2} δ^{3/2} ≥ 0 (Hertz-like, K_jkr ≡ 4/3 E*) and
    F_adh = −A R^{3/4} δ^{3/4} ≤ 0; the slip threshold μ(F_n − F_coh) (eq. 2.16) treats
    F_adh as F_coh. K_tan = max(dF/dδ, 0) [N/m] with dF/dδ = 3/2 K_jkr R^{1/2} δ^{1/2}
    − 3/4 A R^{3/4} δ^{−1/4}, the tangent stiffness of the complete law, finite and ≥ 0
    (0 on the unstable branch near rupture, where dF/dδ < 0 and → −∞ at δ → 0).
    Returns (F_rep, F_adh, K_tan, s_new); all 0 while the bond is inactive.
    """
    R, w, K = g["R_eff"], p["w_adh"], p["K_jkr"]
    D_n = g["D_n"]
    D_rupt = jkr_rupture_distance(R, w, K)
    bonded = _status(D_n, 0.0, D_rupt, s["bonded"])
    on = (bonded > 0) & (D_n < D_rupt)
    delta = jnp.where(on, D_rupt - D_n, 1.0)
    r = jnp.sqrt(delta)                             # δ^{1/2}
    q = r * jnp.sqrt(r)                             # δ^{3/4}
    wK = 6.0 * jnp.pi * w * K
    A = jnp.where(wK > 0, jnp.sqrt(jnp.where(wK > 0, wK, 1.0)), 0.0)
    c_rep, c_adh = K * jnp.sqrt(R), A * R**0.75
    F_rep = jnp.where(on, c_rep * delta * r, 0.0)
    F_adh = jnp.where(on, -c_adh * q, 0.0)
    K_tan = jnp.where(on, jnp.maximum(1.5 * c_rep * r - 0.75 * c_adh * q / delta, 0.0), 0.0)
    return F_rep, F_adh, K_tan, dict(s, bonded=bonded)


def jkr_simplified(g, p, s):
    """Simplified JKR law of Preechawuttipong (2002), eq. 2.6 (fig. 2.8).

    F_n = K_n R^{1/2} δ^{3/2} − √(6πγ K_n) R^{3/4} δ^{3/4},   δ = D_rupt − D_n ≥ 0,

    with D_rupt from :func:`jkr_rupture_distance`, R = R_eff. Unlike the other laws this is
    the COMPLETE normal force (elastic + adhesive; the thesis says the two cannot be
    separated, footnote 3): use it instead of a contact law. Its minimum is the JKR
    pull-off −1.5 π R γ (eq. 2.5, f = 1.5), reached at δ = (R(6πγ)²/(16 K_n²))^{1/3}.
    Status: the adhesive contact forms when the grains touch (D_n ≤ 0) and breaks at
    D_n > D_rupt (fig. 2.7); F_n = 0 when inactive.
    Note: with D_rupt as printed (factor 4) F_n(D_n = 0) = (3 − 3√2) π R γ ≈ −1.24 π R γ,
    not 0 as footnote 3 says; F_n = 0 at D_n = 0 would need D_rupt = (R(6πγ)²/K_n²)^{1/3}.
    The printed form is kept. With w_adh = 0 it is the Hertz law with K_jkr = 4/3 E*.
    Parameters: K_jkr = K_n [N/m²] (a modulus, not the linear K_n [N/m]), w_adh = γ
    [J/m²]. Pair state: ``bonded``. Returns (F_n, s_new).
    """
    F_rep, F_adh, _, s = jkr_simplified_parts(g, p, s)
    return F_rep + F_adh, s


def dmt(g, p, s):
    """Hertz + DMT pull-off: F_coh = −2π R_eff w_adh while D_n ≤ 0, else 0 (eq. 2.5, f = 2).

    Meant as the cohesion slot of ``normal='hertz'`` ("extension du modèle de contact de
    Hertz", §2.2.2.1); it adds to any normal law. State-free: the force acts exactly while
    the grains touch, so contact formation and loss both happen at D_n = 0 and a status
    would equal D_n ≤ 0 (no hysteresis; the gap-side hysteresis of fig. 2.7 is the
    ``jkr_simplified`` law). With Hertz, F_n(D_n → 0⁻) = −2πR w: a pull larger than this
    pull-off force separates the grains. Parameters: w_adh = γ [J/m²]. Pair state: none.
    """
    return jnp.where(g["D_n"] <= 0, pull_off(g["R_eff"], p["w_adh"], 2.0), 0.0), s


def jkr(g, p, s):
    """Hertz + JKR pull-off: F_coh = −1.5π R_eff w_adh while D_n ≤ 0 (eq. 2.5, f = 1.5).

    As :func:`dmt` with f = 1.5. Parameters: w_adh [J/m²]. Pair state: none.
    """
    return jnp.where(g["D_n"] <= 0, pull_off(g["R_eff"], p["w_adh"], 1.5), 0.0), s


def jkr_simplified_state(dim):
    return {"bonded": ()}


# --- interaction ranges and registry rows (laws/registry.py) ----------------------------


def status_range(species, bridge_volume=None, R_max=None):
    """Largest formation or rupture distance, max(D_form, D_rupt) [m] (eq. 2.4)."""
    return max(species_max(species, "D_form"), species_max(species, "D_rupt"))


def _bridge_range(species, V):
    return max(species_max(species, "D_form"),
               (1.0 + 0.5 * species_max(species, "theta")) * V ** (1.0 / 3.0))


def capillary_range(species, bridge_volume=None, R_max=None):
    """max(D_form, D_rupt(V_b)) [m], D_rupt = (1 + θ/2) V^{1/3} (eq. 2.11), largest θ, V_b."""
    return _bridge_range(species, species_max(species, "V_b"))


def capillary_liquid_range(species, bridge_volume=None, R_max=None):
    """max(D_form, D_rupt(V)) [m] (eq. 2.11), V = ``bridge_volume`` [m³], the largest bridge
    a liquid model may form."""
    return _bridge_range(species, float(bridge_volume or 0.0))


_STATUS_COLS = ("f0", "D_form", "D_rupt", None)
register("cohesion", "uniform", Law(
    uniform, ("f0", "D_form", "D_rupt"), uniform_state, "constant −f0 with hysteresis (eq. 2.4)",
    range=status_range, native=1, native_cols=_STATUS_COLS, walls=False))
register("cohesion", "affine", Law(
    affine, ("f0", "D_form", "D_rupt"), affine_state, "affine capillary (eq. 2.7)",
    range=status_range, native=2, native_cols=_STATUS_COLS, walls=False))
register("cohesion", "capillary", Law(
    capillary_constant_volume, ("theta", "gamma", "D_form", "V_b"), capillary_state,
    "Soulié (eqs. 2.9–2.11)", range=capillary_range, native=3,
    native_cols=("theta", "gamma", "D_form", "V_b"), walls=False))
register("cohesion", "capillary_liquid", Law(
    capillary_liquid, ("theta", "gamma", "D_form"), capillary_liquid_state,
    "Soulié with volumes from a liquid model (§3.1)", range=capillary_liquid_range,
    native=4, native_cols=("theta", "gamma", "D_form", None), walls=False, liquid=True))
register("cohesion", "dmt", Law(
    dmt, ("w_adh",), doc="Hertz + DMT pull-off −2πRw (eq. 2.5)", walls=False, pull_off=True))
register("cohesion", "jkr", Law(
    jkr, ("w_adh",), doc="Hertz + JKR pull-off −1.5πRw (eq. 2.5)", walls=False, pull_off=True))
