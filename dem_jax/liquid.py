"""Liquid distribution among capillary bridges (thesis §3.1, DESIGN §6).

The liquid of a wet sample lives in three places, and nothing else creates or destroys it:

* the bridges: per-pair state ``V`` [m³] of the ``capillary_liquid`` cohesion law (with
  ``bonded`` and the bridge ``weight``, see :func:`distribute`);
* the grains' reserves: ``state.liquid["reserve"]`` (N,) [m³] (drops left on a grain
  after a rupture, §3.1.2.1);
* the discarded excess of GRAVn: ``state.liquid["discarded"]`` [m³].

Invariant, at every step of every model: Σ V_bridges + Σ reserves + discarded = V_ℓ
(:func:`total`), to float round-off. Liquid models (table §3.1.3), chosen statically:

========  =================================================================================
RAY       all liquid (bridges + reserves) is redistributed among the present bridges
          ∝ R_iR_j(R_i + R_j) (eqs. 3.2–3.3) at each neighbour-list rebuild (the thesis's
          choice) or every ``every`` steps; bridges formed in between hold no liquid (no
          force) until then; a broken bridge's liquid waits in the grains' reserves.
RES+      a broken bridge is split onto its two grains ∝ R_i/(R_i + R_j) (eq. 3.4); when
          two grains touch (D_n ≤ D_form) a bridge re-forms with the sum of their reserves
          (when a grain forms several bridges in the same step its reserve is shared
          equally); no bridge forms between grains with empty reserves.
RES0      as RES+, but no bridge ever re-forms.
GRAV1     the two shares of a broken bridge (eq. 3.4) go to the links (dry contacts or
          bridges) of each grain immediately below the rupture point (ordered by altitude
          along ``axis``); a dry contact that receives liquid becomes a bridge. A share with
          no link below stays in the grain's reserve, which re-forms bridges as in RES+.
GRAVn     as GRAV1, with a maximum bridge volume ``V_max``: the excess of a fuller bridge
          cascades (split by eq. 3.4) to the links just below each of its grains, at most
          ``n_cascade`` times per step; what is left (no link below, or cascade exhausted)
          is discarded for good (``discarded``).
========  =================================================================================

The bridge's liquid state survives neighbour rebuilds exactly (remap by pair key); a
bridge that leaves the list (its grains moved beyond the list range) is counted as a
rupture and its liquid goes to the reserves (eq. 3.4), so nothing is lost either.

Initial state (:func:`distribute`): eligible pairs are those whose gap is within the
rupture distance (eq. 2.11) of the volume they receive by eq. 3.3 (a self-consistent
prefix); a fraction ``bridge_density`` of them, spread homogeneously in space and chosen
reproducibly by ``seed``, receives the liquid ∝ R_iR_j(R_i + R_j).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .history import match_pairs

MODELS = ("RAY", "RES+", "RES0", "GRAV1", "GRAVn")
RHO_WATER = 1000.0  # ρ*_ℓ [kg/m³] (eq. 3.10)


@dataclasses.dataclass(frozen=True)
class Liquid:
    """Static choice of the liquid model (§3.1.3).

    Attributes:
      model: 'RAY' | 'RES+' | 'RES0' | 'GRAV1' | 'GRAVn'.
      V_max: maximum bridge volume [m³] (GRAVn only, required there).
      axis: the vertical axis (altitude) for GRAV1/GRAVn (1 = Y, thesis convention).
      n_cascade: GRAVn cascade passes per step.
      every: RAY redistribution period in steps (None: at each neighbour-list rebuild).
    """

    model: str = "RES+"
    V_max: float | None = None
    axis: int = 1
    n_cascade: int = 16
    every: int | None = None

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"unknown liquid model {self.model!r}; accepted: {list(MODELS)}")
        if self.model == "GRAVn":
            if self.V_max is None or not float(self.V_max) > 0:
                raise ValueError(f"GRAVn needs V_max > 0 (m^3), got {self.V_max}")
        elif self.V_max is not None:
            raise ValueError(f"V_max is used by GRAVn only (model {self.model!r})")
        if int(self.n_cascade) < 1:
            raise ValueError(f"n_cascade must be >= 1, got {self.n_cascade}")
        if self.every is not None and int(self.every) < 1:
            raise ValueError(f"every must be >= 1 step or None, got {self.every}")
        if int(self.axis) not in (0, 1, 2):
            raise ValueError(f"axis must be 0, 1 or 2, got {self.axis}")

    @property
    def gravity_flow(self) -> bool:
        return self.model in ("GRAV1", "GRAVn")


def init_liquid_state(N, dtype):
    return {"reserve": jnp.zeros((N,), dtype), "discarded": jnp.zeros((), dtype)}


# --- water content -------------------------------------------------------------------


def volume_from_water_content(w, solid_mass, rho_liquid=RHO_WATER):
    """V_ℓ = w m_s / ρ*_ℓ [m³] (eq. 3.10): w the gravimetric water content (–), m_s the
    mass of the grains [kg], ρ*_ℓ = 1000 kg/m³ for water."""
    w = np.asarray(w, float) if not isinstance(w, jax.Array) else w
    # w is a mass fraction (0.01 = 1 %); the pendular bridges of the thesis need w far
    # below saturation (a fraction of the pore volume, w < ~0.25 for glass beads)
    if not isinstance(w, jax.Array) and not np.all((w >= 0) & (w < 1)):
        raise ValueError(f"water content w must be a fraction in [0, 1) (0.01 = 1 %), got {w}")
    return w * solid_mass / rho_liquid


def water_content(V, solid_mass, rho_liquid=RHO_WATER):
    """w = ρ*_ℓ V_ℓ / m_s (eq. 3.10)."""
    return rho_liquid * V / solid_mass


# --- accounting ----------------------------------------------------------------------


def bridge_volume(state):
    """Σ V over bonded bridges [m³]."""
    s = state.pair
    return jnp.sum(jnp.where(s["bonded"] > 0, s["V"], 0.0))


def total(state):
    """All the liquid of the sample [m³]: bridges + reserves + discarded (DESIGN §6)."""
    L = state.liquid
    return bridge_volume(state) + jnp.sum(L["reserve"]) + L["discarded"]


def _split(V, Ri, Rj):
    """Eq. 3.4: the shares of grains i and j, V R_i/(R_i + R_j) and the rest."""
    a = V * Ri / (Ri + Rj)
    return a, V - a


def _scatter2(N, i, j, a, b, dtype):
    return jnp.zeros((N,), dtype).at[i].add(a, mode="drop").at[j].add(b, mode="drop")


# --- the per-step update -------------------------------------------------------------


def released_by_drop(old_idx, new_idx, old_state, radius, N):
    """Liquid of bridges present in the old list and absent from the new one, as per-grain
    reserve increments (eq. 3.4). Only used at a rebuild/re-allocation."""
    src, found = match_pairs(new_idx, old_idx, N)  # for each OLD pair: is it in the new list?
    i, j = old_idx[0], old_idx[1]
    lost = (i < N) & ~found & (old_state["bonded"] > 0)
    V = jnp.where(lost, old_state["V"], 0.0)
    ic, jc = jnp.minimum(i, N - 1), jnp.minimum(j, N - 1)
    a, b = _split(V, radius[ic], radius[jc])
    return _scatter2(N, i, j, a, b, V.dtype)


def _pair_points(space, x, R, i, j, N, axis):
    """Gap D_n and altitude of the interaction point of each list pair."""
    ic, jc = jnp.minimum(i, N - 1), jnp.minimum(j, N - 1)
    dr = space.displacement(x[ic], x[jc])  # x_i − x_j
    Ri, Rj = R[ic], R[jc]
    dist = jnp.sqrt(jnp.sum(dr * dr, axis=-1))
    alt = x[ic, axis] - dr[:, axis] * Ri / (Ri + Rj)
    return dist - Ri - Rj, alt


def _below(g, alt, is_link, k_of):
    """For every half-link entry (grain g, altitude alt), the pair index of the closest link
    of the same grain at a lower (or equal, earlier-sorted) altitude, or −1."""
    order = jnp.lexsort((alt, g))
    gs, ls = g[order], is_link[order]
    n = g.shape[0]
    pos = jnp.where(ls, jnp.arange(n), -1)
    last = jax.lax.cummax(pos)
    prev = jnp.concatenate([jnp.full((1,), -1, last.dtype), last[:-1]])
    ok = (prev >= 0) & (gs[jnp.maximum(prev, 0)] == gs)
    tgt_sorted = jnp.where(ok, k_of[order][jnp.maximum(prev, 0)], -1)
    return jnp.zeros((n,), tgt_sorted.dtype).at[order].set(tgt_sorted)


def update(liq: Liquid, space, x, R, idx, old, new, lstate, redistribute):
    """Apply the liquid model after the cohesion law updated the bridge status.

    old/new: pair state before/after this step's law evaluation (``bonded``, ``V``,
    ``weight``); the law forms bridges at D_n ≤ D_form and breaks them beyond D_rupt.
    Returns (pair state, liquid state). ``redistribute``: RAY redistribution flag (traced).
    """
    N = R.shape[0]
    i, j = idx[0], idx[1]
    valid = i < N
    ic, jc = jnp.minimum(i, N - 1), jnp.minimum(j, N - 1)
    Ri, Rj = R[ic], R[jc]
    dtype = new["V"].dtype
    b0, b1 = old["bonded"] > 0, (new["bonded"] > 0) & valid
    rupt = b0 & ~b1
    formed = ~b0 & b1

    def events(args):
        s, L = args
        s, L = dict(s), dict(L)
        V = jnp.where(rupt, 0.0, s["V"])
        a, b = _split(jnp.where(rupt, s["V"], 0.0), Ri, Rj)
        reserve = L["reserve"]
        bond = b1
        weight = s["weight"]
        if liq.gravity_flow:
            # send each share to the link just below the rupture point on its grain
            D_n, alt = _pair_points(space, x, R, i, j, N, liq.axis)
            link = valid & ~rupt & (b1 | (D_n < 0))
            C = i.shape[0]
            g2 = jnp.concatenate([jnp.where(valid, i, N), jnp.where(valid, j, N)])
            alt2 = jnp.concatenate([alt, alt])
            k2 = jnp.concatenate([jnp.arange(C), jnp.arange(C)])
            tgt = _below(g2, alt2, jnp.concatenate([link, link]), k2)
            ti, tj = tgt[:C], tgt[C:]
            sh = jnp.concatenate([a, b])
            t2 = jnp.concatenate([ti, tj])
            has = t2 >= 0
            V = V.at[jnp.where(has, t2, C)].add(jnp.where(has, sh, 0.0), mode="drop")
            got = jnp.zeros((C,), bool).at[jnp.where(has & (sh > 0), t2, C)].set(True, mode="drop")
            newly = got & ~bond
            weight = jnp.where(newly, 1.0, weight)
            bond = bond | got
            a = jnp.where(ti >= 0, 0.0, a)
            b = jnp.where(tj >= 0, 0.0, b)
        reserve = reserve + _scatter2(N, i, j, a, b, dtype)
        if liq.model == "RES0":
            bond = bond & ~formed
        elif liq.model in ("RES+", "GRAV1", "GRAVn"):
            # a bridge formed by contact takes the reserves of its grains (shared equally
            # among the bridges a grain forms in the same step)
            f = formed & bond & ~(V > 0)
            cnt = _scatter2(N, i, j, f.astype(dtype), f.astype(dtype), dtype)
            share = jnp.where(cnt > 0, reserve / jnp.where(cnt > 0, cnt, 1.0), 0.0)
            take = jnp.where(f, share[ic] + share[jc], 0.0)
            ok = f & (take > 0)
            reserve = jnp.where(cnt > 0, 0.0, reserve)  # all of it went into the new bridges
            V = jnp.where(ok, take, V)
            weight = jnp.where(ok, 1.0, weight)
            bond = bond & ~(f & ~ok)
        else:  # RAY: a new bridge exists (no liquid, no force) until the redistribution
            weight = jnp.where(formed, 1.0, weight)
        V = jnp.where(bond, V, 0.0)
        return dict(s, bonded=bond.astype(dtype), V=V, weight=weight), dict(L, reserve=reserve)

    any_event = jnp.any(rupt | formed)
    s, L = jax.lax.cond(any_event, events, lambda a: (dict(a[0]), dict(a[1])), (new, lstate))
    if liq.model == "GRAVn":
        s, L = _cascade(liq, space, x, R, idx, s, L)
    if liq.model == "RAY":
        s, L = jax.lax.cond(redistribute, lambda a: _ray(R, idx, *a), lambda a: a, (s, L))
    return s, L


def _ray(R, idx, s, L):
    """RAY: V = V_indic/ΣV_indic × (all liquid) over the present bridges (eqs. 3.2–3.3)."""
    N = R.shape[0]
    i, j = idx[0], idx[1]
    ic, jc = jnp.minimum(i, N - 1), jnp.minimum(j, N - 1)
    b = (s["bonded"] > 0) & (i < N)
    Ri, Rj = R[ic], R[jc]
    ind = jnp.where(b, s["weight"] * Ri * Rj * (Ri + Rj), 0.0)
    tot = jnp.sum(jnp.where(b, s["V"], 0.0)) + jnp.sum(L["reserve"])
    S = jnp.sum(ind)
    have = S > 0
    V = jnp.where(have, ind / jnp.where(have, S, 1.0) * tot, s["V"])
    res = jnp.where(have, jnp.zeros_like(L["reserve"]), L["reserve"])
    return dict(s, V=V), dict(L, reserve=res)


def _cascade(liq, space, x, R, idx, s, L):
    """GRAVn: the excess over V_max flows to the links just below, ``n_cascade`` times;
    the rest is discarded."""
    N = R.shape[0]
    i, j = idx[0], idx[1]
    valid = i < N
    C = i.shape[0]
    V_max = jnp.asarray(liq.V_max, s["V"].dtype)

    def run(args):
        s, L = args
        ic, jc = jnp.minimum(i, N - 1), jnp.minimum(j, N - 1)
        Ri, Rj = R[ic], R[jc]
        D_n, alt = _pair_points(space, x, R, i, j, N, liq.axis)
        bond = (s["bonded"] > 0) & valid
        link = valid & (bond | (D_n < 0))
        g2 = jnp.concatenate([jnp.where(valid, i, N), jnp.where(valid, j, N)])
        k2 = jnp.concatenate([jnp.arange(C), jnp.arange(C)])
        tgt = _below(g2, jnp.concatenate([alt, alt]), jnp.concatenate([link, link]), k2)
        ti, tj = tgt[:C], tgt[C:]

        def one(_, c):
            V, bond, w, disc = c
            ex = jnp.where(bond, jnp.maximum(V - V_max, 0.0), 0.0)
            V = V - ex
            a, b = _split(ex, Ri, Rj)
            sh = jnp.concatenate([a, b])
            t2 = jnp.concatenate([ti, tj])
            has = t2 >= 0
            disc = disc + jnp.sum(jnp.where(has, 0.0, sh))
            V = V.at[jnp.where(has, t2, C)].add(jnp.where(has, sh, 0.0), mode="drop")
            got = jnp.zeros((C,), bool).at[jnp.where(has & (sh > 0), t2, C)].set(True, mode="drop")
            w = jnp.where(got & ~bond, 1.0, w)
            return V, bond | got, w, disc

        V, bond, w, disc = jax.lax.fori_loop(0, liq.n_cascade, one,
                                             (s["V"], bond, s["weight"], L["discarded"]))
        ex = jnp.where(bond, jnp.maximum(V - V_max, 0.0), 0.0)
        return (dict(s, V=V - ex, bonded=bond.astype(V.dtype), weight=w),
                dict(L, discarded=disc + jnp.sum(ex)))

    over = jnp.any((s["bonded"] > 0) & (s["V"] > V_max))
    return jax.lax.cond(over, run, lambda a: a, (s, L))


# --- initial distribution ------------------------------------------------------------


def _morton(p, bits=10):
    """Z-order key of points p (n, d) normalised to [0, 1)."""
    q = np.clip((p * (1 << bits)).astype(np.int64), 0, (1 << bits) - 1)
    key = np.zeros(len(p), np.int64)
    d = p.shape[1]
    for b in range(bits):
        for a in range(d):
            key |= ((q[:, a] >> b) & 1) << (b * d + a)
    return key


def eligible_pairs(model, state, V_total, theta=0.0, wet=None):
    """Host-side: list slots of the pairs that can hold a bridge when V_total [m³] is
    shared among them by eq. 3.3, i.e. D_n < (1 + θ/2) V^{1/3} (eq. 2.11) with
    V = V_indic/ΣV_indic V_total. The set is the largest prefix of the pairs sorted by
    D_n/V_indic^{1/3} that satisfies the criterion (exact, no iteration).

    wet: optional (N,) bool mask of the grains that may carry liquid.
    Returns (slots, V_indic of those slots).
    """
    P = state.particles
    N = P.n
    idx = np.asarray(state.nbrs.idx)
    x = np.asarray(P.x, float)
    R = np.asarray(P.radius, float)
    ok = idx[0] < N
    slots = np.nonzero(ok)[0]
    i, j = idx[0, slots], idx[1, slots]
    if wet is not None:
        wet = np.asarray(wet, bool)
        keep = wet[i] & wet[j]
        slots, i, j = slots[keep], i[keep], j[keep]
    d = x[i] - x[j]
    if model.space.any_periodic:
        d = np.asarray(model.space.displacement(d, np.zeros_like(d)))
    D = np.linalg.norm(d, axis=1) - R[i] - R[j]
    ind = R[i] * R[j] * (R[i] + R[j])
    if len(slots) == 0 or V_total <= 0:
        return slots[:0], ind[:0]
    key = D / np.cbrt(ind)
    o = np.argsort(key, kind="stable")
    cum = np.cumsum(ind[o])
    c = 1.0 + 0.5 * float(theta)
    good = key[o] < c * np.cbrt(V_total / cum)
    m = int(np.argmin(good)) if not good.all() else len(good)
    sel = np.sort(o[:m])
    return slots[sel], ind[sel]


def distribute(model, state, V_total, bridge_density=1.0, seed=0, temperature=0.0,
               theta=0.0, wet=None):
    """Initial liquid state: bridges on a fraction ``bridge_density`` of the eligible pairs
    (:func:`eligible_pairs`) holding V_total [m³] ∝ R_iR_j(R_i + R_j) (eqs. 3.2–3.3).

    Selection (reproducible by ``seed``, spatially homogeneous): eligible pairs are ordered
    along a Z-order curve through their midpoints and given the low-discrepancy numbers
    u_k = frac(ξ + k·(√5 − 1)/2) (ξ from the seed); pair k carries a bridge iff
    u_k < bridge_density, so any stretch of the curve, i.e. any region, gets the same
    fraction of bridges. ``bridge_density`` may be a traced value: with
    ``temperature`` τ > 0 each eligible pair gets the smooth weight
    σ((p − u_k)/τ) ∈ (0, 1), which scales both its share of liquid and its capillary force,
    so that a rollout is differentiable with respect to p (τ → 0 recovers the hard choice;
    the default τ = 0 is the physical, discrete model). Reserves and discarded start at 0.

    theta: contact angle [rad] used for the eligibility criterion (eq. 2.11).
    Returns a new state (pair ``bonded``, ``V``, ``weight``; ``liquid``).
    """
    if "V" not in state.pair or "weight" not in state.pair:
        raise ValueError("distribute needs the 'capillary_liquid' cohesion law "
                         "(InteractionModel(cohesion='capillary_liquid'))")
    if not isinstance(bridge_density, jax.Array):
        p_ = float(bridge_density)
        if not 0.0 <= p_ <= 1.0:
            raise ValueError(f"bridge_density must be in [0, 1], got {bridge_density}")
    if float(temperature) < 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    V_total_f = float(jax.lax.stop_gradient(V_total)) if isinstance(V_total, jax.Array) else float(V_total)
    if not V_total_f >= 0:
        raise ValueError(f"V_total must be >= 0 (m^3), got {V_total}")
    slots, ind = eligible_pairs(model, state, V_total_f, theta, wet)
    C = state.nbrs.idx.shape[1]
    dtype = state.particles.x.dtype
    P = state.particles
    idx = np.asarray(state.nbrs.idx)
    x = np.asarray(P.x, float)
    mid = 0.5 * (x[idx[0, slots]] + x[idx[1, slots]]) if len(slots) else np.zeros((0, x.shape[1]))
    if len(slots):
        lo, hi = mid.min(0), mid.max(0)
        order = np.argsort(_morton((mid - lo) / np.maximum(hi - lo, 1e-300) * 0.999999), kind="stable")
    else:
        order = np.zeros(0, int)
    xi = np.random.default_rng(seed).random()
    u = np.empty(len(slots))
    u[order] = np.mod(xi + np.arange(len(slots)) * (np.sqrt(5.0) - 1.0) / 2.0, 1.0)
    u = jnp.asarray(u, dtype)
    p = jnp.asarray(bridge_density, dtype)
    if float(temperature) > 0:
        w = jax.nn.sigmoid((p - u) / temperature)
    else:
        w = (u < p).astype(dtype)
    wind = w * jnp.asarray(ind, dtype)
    S = jnp.sum(wind)
    V = jnp.where(S > 0, wind / jnp.where(S > 0, S, 1.0), 0.0) * jnp.asarray(V_total, dtype)
    on = w > (1e-12 if float(temperature) > 0 else 0.5)
    sl = jnp.asarray(slots, jnp.int32)
    pair = dict(state.pair)
    pair["bonded"] = jnp.zeros((C,), dtype).at[sl].set(on.astype(dtype))
    pair["V"] = jnp.zeros((C,), dtype).at[sl].set(jnp.where(on, V, 0.0))
    pair["weight"] = jnp.zeros((C,), dtype).at[sl].set(jnp.where(on, w, 0.0))
    # liquid on pairs too weak to be kept (τ > 0) goes to the discarded account, so the
    # invariant holds exactly
    lost = jnp.sum(jnp.where(on, 0.0, V))
    liquid = dict(reserve=jnp.zeros((P.n,), dtype), discarded=lost.astype(dtype))
    return dataclasses.replace(state, pair=pair, liquid=liquid)
