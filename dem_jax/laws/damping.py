"""Viscous normal damping (thesis §2.3.6.2) and the restitution ↔ α_n mapping.

F_dis = −ν_n dD_n/dt with ν_n = α_n ν_crit, ν_crit = 2√(m_eff K_eff) (eqs. 2.3, 2.56, 2.57),
acting only while the grains overlap; K_eff is the law's tangent stiffness (K_n for the
linear law, 2E*√(R δ) for Hertz). Whether the total normal force F_el + F_dis may become
attractive at the end of a damped contact is a model option
(:class:`dem_jax.laws.model.Damping`, ``allow_attractive``): with it, the linear law gives
exactly e = exp(−α_n π/√(1 − α_n²)) (inverse of eq. 2.58 with the sign of DESIGN §4);
clipped at zero (the default, physically a contact cannot pull), the contact ends when the
total force vanishes, earlier, and the restitution is higher.

Restitution of the other cases (:func:`restitution_from_alpha`, :func:`alpha_from_restitution`):
in the units m_eff = 1, impact velocity 1 and, for the linear law, K_n = 1 (Hertz: the
prefactor (4/3)E*√R = 1), the overlap x obeys

    linear:  x'' = −x − 2α x'                 Hertz:  x'' = −x^{3/2} − 2α √(3/2) x^{1/4} x'

(Hertz: ν_n = 2α√(m_eff · (3/2)(4/3)E*√R x^{1/2})), clipped or not, from x = 0, x' = 1.
Neither depends on the impact velocity, the masses or the stiffness, so e depends on α_n
and the law only. The ODE is solved once per law and convention by RK4 (step refined where
the Hertz x^{1/4} is singular, contact end located by cubic Hermite interpolation;
relative error < 1e-6), tabulated on α_n ∈ [0, 1) and inverted by monotone cubic
interpolation; the tables are cached for the process. Attractive Hertz never separates for
α_n ≥ √(5/6) (the phase plane then holds invariant rays x' = −λ x^{5/4},
(5/4)λ² − 2√(3/2) α λ + 1 = 0), so e = 0 is reached at α_n = √(5/6); attractive linear
reaches e = 0 only at α_n = 1, outside the accepted [0, 1); clipped laws keep e above
e(α_n → 1) = e^{−2} = 0.1353 (linear, x = t e^{−t}), 0.1196 (Hertz).

The achieved restitution of a simulation also carries the time-step error of the
integrator, second order in dt with the dashpot of :func:`viscous` (README, time step).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np


def _edge_constants(q):
    """(g1, k) of :func:`edge_weight` for ν ∝ δ^q: g1 = G(3/2), k = 2^q − G(5/2)."""
    G = lambda x: x ** (1.0 + q) / (1.0 + q)
    return G(1.5), 2.0**q - G(2.5)


def edge_weight(s, q):
    """Weight w(s) of the dashpot over the first (or, attractive, last) two steps of a
    contact, s = δ/(|v_d| dt) > 0 the overlap in units of one drift's travel; ν ∝ δ^q,
    q = 0 or ¼.

    With g(s) = s^q w(s), G(x) = x^{1+q}/(1 + q), g1 = G(3/2), k = 2^q − G(5/2):
    g = g1 s on [0, 1), G(s + ½) + k (s − 1) on [1, 2), w = 1 from s = 2 (q = 0: w = 3s/2,
    then 2 − s/2). A contact that began s₀ of a step before its first step gets, over its
    steps s₀ and s₀ + 1, ∫₀^{s₀+3/2} u^q du: the dashpot impulse of the time in contact to
    the end of the second step's window (exact for q = 0; the k term spreads the 2e-3 of
    one step's impulse the midpoint rule misses for q = ¼). w is continuous and w(0) = 0:
    the dashpot force rises from 0 at first overlap, so an onset crossing a step boundary
    makes no jump (smooth gradients).
    """
    g1, k = _edge_constants(q)
    h = s + 0.5
    if q == 0.0:
        return jnp.where(s < 1.0, g1 * s, jnp.where(s < 2.0, h + k * (s - 1.0), 1.0))
    r = jnp.sqrt(jnp.sqrt(s))  # s^{1/4}
    g_hi = h * jnp.sqrt(jnp.sqrt(h)) / 1.25 + k * (s - 1.0)
    return jnp.where(s < 1.0, g1 * s / r, jnp.where(s < 2.0, g_hi / r, 1.0))


def viscous(g, p, K_eff, dt=None, q=0.0, exit_share=True):
    """F_dis = −α_n 2√(m_eff K_eff) v_n for D_n < 0, else 0 [N] (eqs. 2.3, 2.57).

    Parameters: alpha_n ∈ [0, 1) (dimensionless). Pair state: none.

    With ``dt`` [s] (what the engines pass) the dashpot is second order in dt, stateless,
    continuous in the state (the force rises from 0 at first overlap) and exact for a
    contact at rest:

    * velocity: the predicted end-of-step velocity v_n⁺ = v_n + (a_n − K_eff v_n dt/m_eff)
      dt/2, with ``v_n`` the half-step velocity the integrator passes, a_n = (a_i − a_j)·n
      [m/s²] from the grains' total accelerations of the previous step (``g["a_n"]``, 0 when
      absent) and −K_eff v_n dt the change of this pair's elastic force over the drift. At
      rest (v_n = a_n = 0) the static force is untouched;
    * first two steps of a contact (v_n < 0, δ = −D_n < 2 |v_n| dt) and, with
      ``exit_share`` (attractive end force; the clipped force already vanishes
      continuously), the last two (v_n ≥ 0, δ < 2 v_d dt, v_d = v_n + a_n dt the next
      drift's velocity): ν is multiplied by :func:`edge_weight` (s = δ/(|v_d| dt)), which
      gives those steps the impulse of the time actually in contact; ``q`` = 0 (linear),
      ¼ (Hertz, ν ∝ δ^{1/4}).

    Max |e − e_req| of a head-on collision at the default dt, clipped, e ∈ [0.15, 0.9]:
    linear (5 % Δt_c) 3.2e-2 → 4.5e-3, Hertz (2 %) 6.0e-3 → 1.6e-4 (README, time step);
    the remaining error falls as dt².
    """
    on = g["D_n"] < 0
    nu = p["alpha_n"] * 2.0 * jnp.sqrt(jnp.where(on, g["m_eff"] * K_eff, 1.0))
    v_n = g["v_n"]
    if dt is None:
        return jnp.where(on, -nu * v_n, 0.0)
    a_n = g.get("a_n", jnp.zeros_like(v_n))
    m = jnp.where(on, g["m_eff"], 1.0)
    v_end = v_n + 0.5 * dt * (a_n - dt * K_eff * v_n / m)
    # the drift that brought the overlap (entry, exact) or, attractive, the next (exit)
    v_d = jnp.where(v_n < 0, v_n, v_n + dt * a_n if exit_share else 0.0)
    travel = jnp.abs(v_d) * dt
    edge = on & (-g["D_n"] < 2.0 * travel)
    s = jnp.where(edge, -g["D_n"] / jnp.where(edge, travel, 1.0), 2.0)
    w = jnp.where(edge, edge_weight(s, q), 1.0)
    return jnp.where(on, -nu * w * v_end, 0.0)


#: normal laws the mapping covers
COVERED = ("linear", "hertz")
ALPHA_C_HERTZ = float(np.sqrt(5.0 / 6.0))  # attractive Hertz: no separation at or above


def _convention(normal, damping):
    """(normal law name, attractive?) from the arguments; ``damping=None`` = eq. 2.58."""
    if hasattr(normal, "normal") and hasattr(normal, "damping"):  # an InteractionModel
        if normal.damping is None:
            raise ValueError("the InteractionModel has damping=None: e = 1 whatever alpha_n")
        return _convention(normal.normal, normal.damping)
    if normal not in COVERED:
        raise ValueError(
            f"restitution mapping covers normal in {COVERED}, got {normal!r} (for 'plastic' "
            "e also depends on K_n/K_unload, for 'jkr_simplified' on the impact velocity "
            "and w_adh)")
    if damping is None:
        if normal != "linear":
            raise ValueError("damping=None means eq. 2.58 (linear law, attractive force "
                             "allowed); pass damping=Damping(...) for normal=" + repr(normal))
        return normal, True
    if not hasattr(damping, "allow_attractive"):
        raise ValueError(f"damping must be a Damping(...) or None, got {damping!r}")
    return normal, bool(damping.allow_attractive)


def _stiff(x, normal):
    """Dimensionless elastic force and dashpot coefficient per unit α (module docstring)."""
    xp = np.maximum(x, 0.0)
    if normal == "linear":
        return xp, np.full_like(x, 2.0)
    return xp**1.5, 2.0 * np.sqrt(1.5) * xp**0.25


def _solve(alpha, normal, attractive, h_max=2e-3, t_max=60.0):
    """Exit velocity of the dimensionless contact (module docstring) for each α (array)."""
    a = np.asarray(alpha, float).ravel()
    x, v, t = np.zeros_like(a), np.ones_like(a), np.zeros_like(a)
    e = np.zeros_like(a)
    live = np.ones(a.shape, bool)

    def total(x, v):
        k, c = _stiff(x, normal)
        return k + a * c * v

    def acc(x, v):
        f = total(x, v)
        return -(f if attractive else np.maximum(f, 0.0))

    while live.any():
        h = np.full_like(x, h_max)
        if normal == "hertz":  # x^{1/4}: steps shrink with the overlap at both ends
            h = np.clip(0.05 * x / np.maximum(np.abs(v), 1e-300), 1e-9, h_max)
        k1x, k1v = v, acc(x, v)
        k2x, k2v = v + 0.5 * h * k1v, acc(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, acc(x + h * k3x, v + h * k3v)
        xn = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        vn = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        an = acc(xn, vn)
        g1 = xn if attractive else total(xn, vn)  # contact ends where this reaches 0
        ev = live & (t > 0) & (vn < 0) & (g1 <= 0)
        if ev.any():
            def herm(s):  # cubic Hermite of x (from x, v) and of v (from v, a) on the step
                h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
                h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
                return (h00 * x + h10 * h * v + h01 * xn + h11 * h * vn,
                        h00 * v + h10 * h * k1v + h01 * vn + h11 * h * an)
            lo, hi = np.zeros_like(a), np.ones_like(a)
            for _ in range(48):
                s = 0.5 * (lo + hi)
                X, V = herm(s)
                pos = (X if attractive else total(X, V)) > 0
                lo, hi = np.where(pos, s, lo), np.where(pos, hi, s)
            e = np.where(ev, -herm(0.5 * (lo + hi))[1], e)
            live &= ~ev
        x, v, t = np.where(live, xn, x), np.where(live, vn, v), t + h
        live &= t <= t_max  # only attractive Hertz near √(5/6): e < 1e-5 there, taken as 0
    return e


@functools.lru_cache(maxsize=None)
def _table(normal, attractive):
    """(α grid, e(α)) on α ∈ [0, α_top] with e strictly decreasing."""
    if attractive and normal == "hertz":
        top = 0.88  # e(0.88) ≈ 1.1e-5; e = 0 at √(5/6) is appended exactly
    elif attractive:
        top = 0.99  # e(0.99) ≈ 3e-10
    else:
        top = 1.0  # the clipped limit e(α → 1), reached at α = 1 itself
    u = np.linspace(0.0, 1.0, 241)
    al = top * (1.0 - (1.0 - u) ** 2) * 0.5 + top * u * 0.5  # denser towards the top
    e = _solve(al, normal, attractive)
    if attractive and normal == "hertz":
        al, e = np.r_[al, ALPHA_C_HERTZ], np.r_[e, 0.0]
    e[0] = 1.0
    return al, e


def _pchip(xk, yk, x):
    """Monotone cubic (Fritsch–Carlson) interpolation of increasing xk, monotone yk."""
    hk = np.diff(xk)
    dk = np.diff(yk) / hk
    m = np.zeros_like(yk)
    same = dk[:-1] * dk[1:] > 0
    w1, w2 = 2 * hk[1:] + hk[:-1], hk[1:] + 2 * hk[:-1]
    m[1:-1] = np.where(same, (w1 + w2) / (w1 / np.where(same, dk[:-1], 1.0)
                                           + w2 / np.where(same, dk[1:], 1.0)), 0.0)
    m[0], m[-1] = dk[0], dk[-1]
    i = np.clip(np.searchsorted(xk, x) - 1, 0, len(hk) - 1)
    s = (x - xk[i]) / hk[i]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * yk[i] + h10 * hk[i] * m[i] + h01 * yk[i + 1] + h11 * hk[i] * m[i + 1]


def _range(normal, att):
    if att:
        return 0.0, normal == "hertz"
    return float(_table(normal, att)[1][-1]), False


def restitution_range(normal="linear", damping=None):
    """(e_min, included): the restitutions reachable with α_n ∈ [0, 1) are e_min < e ≤ 1
    (e_min ≤ e ≤ 1 where ``included``); arguments as :func:`alpha_from_restitution`."""
    return _range(*_convention(normal, damping))


def alpha_from_restitution(e, normal="linear", damping=None):
    """α_n giving the normal restitution coefficient e of a binary collision (or a wall
    impact) for the normal law and damping convention (module docstring).

    ``alpha_from_restitution(e)`` (``damping=None``) is eq. 2.58 with the sign of DESIGN §4,
    α_n = −ln e / √(ln² e + π²) (e = 0.5 → 0.215): linear law, attractive end force allowed
    (``Damping(allow_attractive=True)``). For the library's default ``Damping()`` (clipped
    at zero) pass ``damping=Damping()``; ``normal`` may also be an InteractionModel (its
    normal law and damping are used). normal: 'linear' | 'hertz'. e ∈ (0, 1] (linear,
    attractive), [0, 1] (Hertz, attractive: e = 0 at α_n = √(5/6)), (e_min, 1] clipped
    (e_min = 0.1353 linear, 0.1196 Hertz, the limit α_n → 1). Returns a float array.
    """
    normal, att = _convention(normal, damping)
    e_arr = np.asarray(e, dtype=float)
    lo, lo_in = _range(normal, att)
    ok = np.isfinite(e_arr) & (e_arr <= 1) & ((e_arr >= lo) if lo_in else (e_arr > lo))
    if not np.all(ok):
        rng = f"{'[' if lo_in else '('}{lo:.4g}, 1]"
        raise ValueError(f"restitution e must be in {rng} for normal={normal!r} with "
                         f"{'attractive' if att else 'clipped'} damping, got {e}")
    if normal == "linear" and att:
        le = np.log(np.where(e_arr > 0, e_arr, 1.0))
        return -le / np.sqrt(le**2 + np.pi**2)
    al, et = _table(normal, att)
    return _pchip(et[::-1], al[::-1], e_arr)


def restitution_from_alpha(alpha_n, normal="linear", damping=None):
    """Normal restitution coefficient e for α_n ∈ [0, 1) (see :func:`alpha_from_restitution`
    for the arguments; ``damping=None``: e = exp(−α_n π/√(1 − α_n²)), linear law,
    attractive end force allowed)."""
    normal, att = _convention(normal, damping)
    a = np.asarray(alpha_n, dtype=float)
    if not np.all(np.isfinite(a) & (a >= 0) & (a < 1)):
        raise ValueError(f"alpha_n must be in [0, 1), got {alpha_n}")
    if normal == "linear" and att:
        return np.exp(-a * np.pi / np.sqrt(1.0 - a**2))
    al, et = _table(normal, att)
    if att:  # Hertz: no separation from √(5/6) on
        return np.where(a >= ALPHA_C_HERTZ, 0.0, _pchip(al, et, np.minimum(a, ALPHA_C_HERTZ)))
    return _pchip(al, et, a)
