"""Material tables, pair-parameter mixing (inside jit) and numerics.

Parameters live in a :class:`Params` pytree of arrays so that everything a user may
calibrate (K_n, μ, α_n, ...) is traced and differentiable, and can be batched with vmap.

Species table: ``species[name]`` has shape (S,) (one value per species, mixed per pair with
the rule of :data:`MIXING`) or (S, S) (an explicit symmetric pair table, used as is).
Wall table: ``walls[name]`` has shape (W,), one value per wall (K_n•, α_n•, μ•, K_t• of the
thesis); for Hertz the wall gives E and ν and E* mixes grain and wall.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .laws.contact import hertz_modulus

# name -> (mixing rule, accepted range as (lo, hi, lo_inclusive, hi_inclusive), unit)
PARAMETERS = {
    "K_n": ("harmonic", (0, np.inf, False, False), "N/m"),
    "K_unload": ("harmonic", (0, np.inf, False, False), "N/m"),
    "E": ("hertz", (0, np.inf, False, True), "Pa"),
    "nu": ("hertz", (-1, 0.5, False, False), "-"),
    "alpha_n": ("mean", (0, 1, True, False), "-"),
    "mu": ("geometric", (0, np.inf, True, False), "-"),
    "K_t": ("harmonic", (0, np.inf, True, False), "N/m or N.s/m"),
    "p_nh": ("mean", (0, 1, False, True), "-"),
    "mu_roll": ("geometric", (0, np.inf, True, False), "-"),
    "K_roll": ("harmonic", (0, np.inf, True, False), "N.s/rad"),
    "f0": ("mean", (0, np.inf, True, False), "N"),
    "D_form": ("mean", (-np.inf, np.inf, False, False), "m"),
    "D_rupt": ("mean", (0, np.inf, True, False), "m"),
    "theta": ("mean", (0, np.pi / 2, True, True), "rad"),
    "gamma": ("mean", (0, np.inf, True, False), "N/m"),
    "V_b": ("mean", (0, np.inf, True, False), "m^3"),
    # contact adhesion (§2.2.2.1): w_adh = γ of eqs. 2.5–2.6 (work of adhesion, geometric
    # mean as for 2√(γ_i γ_j)); K_jkr = K_n of eq. 2.6 (a modulus, ≡ 4/3 E*)
    "w_adh": ("geometric", (0, np.inf, True, False), "J/m^2"),
    "K_jkr": ("harmonic", (0, np.inf, False, False), "N/m^2"),
    # Delenne solid joints (eqs. 2.12–2.13): stiffnesses in series (harmonic), strengths
    # averaged; an infinite Ft/Mb/Mtw strength switches that rupture mode off
    "Psi_n_comp": ("harmonic", (0, np.inf, False, False), "N/m"),
    "Psi_n_trac": ("harmonic", (0, np.inf, False, False), "N/m"),
    "Psi_t": ("harmonic", (0, np.inf, True, False), "N/m"),
    "Psi_bend": ("harmonic", (0, np.inf, True, False), "N.m/rad"),
    "Psi_twist": ("harmonic", (0, np.inf, True, False), "N.m/rad"),
    "Fn_rupt": ("mean", (0, np.inf, False, False), "N"),
    "Ft_rupt": ("mean", (0, np.inf, False, True), "N"),
    "Mb_rupt": ("mean", (0, np.inf, False, True), "N.m"),
    "Mtw_rupt": ("mean", (0, np.inf, False, True), "N.m"),
}

MIXING = {k: v[0] for k, v in PARAMETERS.items()}


def _mix(rule, a, b):
    if rule == "harmonic":  # springs of stiffness 2K_i, 2K_j in series; = K when equal
        s = a + b
        return jnp.where(s > 0, 2.0 * a * b / jnp.where(s > 0, s, 1.0), 0.0)
    if rule == "geometric":
        ab = a * b
        return jnp.sqrt(jnp.where(ab > 0, ab, 0.0)) * (ab > 0)
    return 0.5 * (a + b)


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class Params:
    """Traced parameters of a run.

    species: dict of per-species (S,) or pair (S, S) tables; walls: dict of (W,) tables;
    dt [s]; gravity (dim,) [m/s²]; mass_factor κ_m (–, §2.3.6.3: inertia is multiplied by
    κ_m, the weight m g is not, so quasi-static stresses stay physical).
    """

    species: dict
    walls: dict
    dt: jax.Array
    gravity: jax.Array
    mass_factor: jax.Array


def _check_range(where, name, value):
    lo, hi, loi, hii = PARAMETERS[name][1]
    v = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(v) | (np.isinf(v) & (hi == np.inf) & hii)):
        raise ValueError(f"{where}[{name!r}] must be finite, got {v}")
    ok = (v >= lo if loi else v > lo) & (v <= hi if hii else v < hi)
    if not np.all(ok):
        lb, rb = "[" if loi else "(", "]" if hii else ")"
        raise ValueError(
            f"{where}[{name!r}] must be in {lb}{lo}, {hi}{rb} ({PARAMETERS[name][2]}), got {v}"
        )


def make_params(laws, n_species, n_walls, species, walls=None, dt=1e-6, gravity=None,
                mass_factor=1.0, dim=3, dtype=None, unused="warn"):
    """Validate and assemble :class:`Params` for an :class:`InteractionModel` ``laws``.

    ``species`` maps parameter names to a scalar (all species), an (S,) or an (S, S)
    array. ``walls`` maps names to a scalar or (W,) array; a name missing for the walls
    takes the value of species 0 (so a single-material scene needs no wall table).
    A parameter that none of the laws uses (μ and K_t without a tangential law, f0 without
    cohesion, ...) is dropped with a warning (``unused='warn'``), refused
    (``'raise'``) or dropped silently (``'ignore'``).
    """
    if unused not in ("warn", "raise", "ignore"):
        raise ValueError(f"unused must be 'warn', 'raise' or 'ignore', got {unused!r}")
    dtype = dtype or jnp.zeros(()).dtype
    required = laws.required_params()
    sp, wl = {}, {}
    species = dict(species)
    walls = dict(walls or {})
    for where, table in (("species", species), ("walls", walls)):
        for name in table:
            if name not in PARAMETERS:
                raise ValueError(
                    f"unknown parameter {where}[{name!r}]; accepted: {sorted(PARAMETERS)}"
                )
    extra = [f"species[{k!r}]" for k in species if k not in required]
    wall_needed = laws.required_params(walls=True) if n_walls else ()
    extra += [f"walls[{k!r}]" for k in walls if k not in wall_needed]
    if extra and unused != "ignore":
        msg = (f"{', '.join(extra)} not used by the laws {laws} (they use species "
               f"{sorted(required)}, walls {sorted(wall_needed)}); a friction or cohesion "
               "parameter without its law has no effect")
        if unused == "raise":
            raise ValueError(msg)
        import warnings
        warnings.warn(msg + " (unused='ignore' silences this)", UserWarning, stacklevel=3)
    for name in required:
        if name not in species:
            raise ValueError(
                f"the laws {laws} need species[{name!r}] ({PARAMETERS[name][2]}); got {sorted(species)}"
            )
        v = np.asarray(species[name], dtype=float)
        _check_range("species", name, v)
        if v.ndim == 0:
            v = np.full((n_species,), v)
        if v.shape not in ((n_species,), (n_species, n_species)):
            raise ValueError(
                f"species[{name!r}] must be scalar, ({n_species},) or ({n_species}, {n_species}), got {v.shape}"
            )
        if v.ndim == 2 and PARAMETERS[name][0] == "hertz":
            raise ValueError(f"species[{name!r}] must be per species ({n_species},): E* is "
                             "computed from the E and nu of both grains (eq. 2.2)")
        if v.ndim == 2 and not np.allclose(v, v.T):
            raise ValueError(f"species[{name!r}] pair table must be symmetric")
        sp[name] = jnp.asarray(v, dtype)
        if n_walls and name in laws.required_params(walls=True):
            w = walls.get(name, v[0] if v.ndim == 1 else v[0, 0])
            w = np.asarray(w, dtype=float)
            _check_range("walls", name, w)
            w = np.broadcast_to(w, (n_walls,)) if w.ndim == 0 else w
            if w.shape != (n_walls,):
                raise ValueError(f"walls[{name!r}] must be scalar or ({n_walls},), got {w.shape}")
            wl[name] = jnp.asarray(w, dtype)
    if "D_rupt" in sp and np.any(np.asarray(sp["D_form"]) > np.asarray(sp["D_rupt"])):
        raise ValueError("species['D_form'] must be <= species['D_rupt'] (formation before rupture)")
    if "K_unload" in sp and np.any(np.asarray(sp["K_unload"]) < np.asarray(sp["K_n"])):
        raise ValueError("species['K_unload'] must be >= species['K_n'] (plastic contact)")
    dt_v = float(dt)
    if not np.isfinite(dt_v) or dt_v <= 0:
        raise ValueError(f"dt must be > 0 (s), got {dt}")
    g = np.zeros(dim) if gravity is None else np.asarray(gravity, dtype=float)
    if g.shape != (dim,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gravity must be a finite vector of length {dim} (m/s^2), got {gravity}")
    if not float(mass_factor) >= 1.0:
        raise ValueError(f"mass_factor must be >= 1, got {mass_factor}")
    return Params(sp, wl, jnp.asarray(dt_v, dtype), jnp.asarray(g, dtype),
                  jnp.asarray(float(mass_factor), dtype))


def pair_params(names, table, si, sj):
    """Per-pair values of ``names`` for species indices si, sj (arrays), inside jit."""
    out = {}
    for name in names:
        if PARAMETERS[name][0] == "hertz":
            continue
        v = table[name]
        out[name] = v[si, sj] if v.ndim == 2 else _mix(MIXING[name], v[si], v[sj])
    if "E" in names:
        def side(v, s):  # this grain's (S,) value, or the pair's entry of an (S, S) table
            return v[si, sj] if v.ndim == 2 else v[s]
        E, nu = table["E"], table["nu"]
        out["E_star"] = hertz_modulus(side(E, si), side(nu, si), side(E, sj), side(nu, sj))
    return out


def wall_params(names, species_table, wall_table, si, w):
    """Per-(grain, wall) values: the wall's own K_n•, α_n•, μ•, ...; E* mixes for Hertz."""
    out = {name: wall_table[name][w] for name in names if PARAMETERS[name][0] != "hertz"}
    if "E" in names:
        E_i, nu_i = species_table["E"], species_table["nu"]
        E_i = E_i[si, si] if E_i.ndim == 2 else E_i[si]
        nu_i = nu_i[si, si] if nu_i.ndim == 2 else nu_i[si]
        out["E_star"] = hertz_modulus(E_i, nu_i, wall_table["E"][w], wall_table["nu"][w])
    return out
