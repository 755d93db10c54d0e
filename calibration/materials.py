"""The thesis materials (issue 14, item 2): fit the micro parameters (μ, bridge density p) of
the reduced direct-shear scene to the Mohr–Coulomb cohesion c_m and friction tan φ of the four
experimental materials of table 3.2 and of the simulation target of table 3.5, and compare
with the theoretical cohesion c_th of eq. 3.27.

``python -m calibration.materials [--material S|BV45|BV48|BV1|sim|all] [--size
steady|recovery] [--steps 15] [--seeds 0] [--no-grid] [--out DIR]``; also
:func:`fit_material`. Writes ``materials.json`` (and one ``history_<code>.npz`` per fit) in
``out``. The defaults (the ``steady`` scene, LM from the best point of :data:`GRID`) are the
fits of the README's table (*Calibration*, the thesis materials).

Targets (:data:`MATERIALS`; table 3.2 and table 3.5, thesis §3.3.1 and §3.3.3): ⟨D⟩ [m],
friction angle φ [deg] (target tan φ = tan φ of table 3.2; for ``sim`` tan φ = 0.48 of
table 3.5), c_m [Pa] (the plateau cohesion beyond w_m), and the inputs of table 3.5's c_th:
the size factor s (eq. 3.26), Z_L (6 assumed for the experiments, 9 measured in the thesis's
simulation), packing fraction 0.6, κ = 0.4 N/m (water on glass).

Scaling (the reduced scene's grains are ⟨D⟩_sim ≈ 1.14 mm, not 0.16–1.65 mm): eq. 3.27,
c ∝ κ/⟨D⟩, makes the capillary groups c⟨D⟩/κ and σ⟨D⟩/κ the similarity numbers of the wet
shear. They are kept by scaling the capillary strength, not the stresses:
γ_sim = γ ⟨D⟩_sim / ⟨D⟩_mat (so κ_sim = κ ⟨D⟩_sim/⟨D⟩_mat: F_cap ≈ 2πRγ cos θ, eq. 3.23),
with the normal stresses (200–800 Pa, the thesis's range) and the target c_m in the
material's own units. The alternative (c_sim = c_m ⟨D⟩_mat/⟨D⟩_sim, σ likewise, γ kept)
keeps the same groups but moves σ to 28–112 Pa for the sand, where the sample's own weight
above the shear plane (ρ g h ≈ 100 Pa here) and the inertial number I = γ̇⟨D⟩√(ρ/σ) grow 7×:
the gravity and rate groups, which neither scaling preserves, stay closer to the material's
with γ scaled. Under this scaling every stress (c, τ, σ) is the same number in scene and
material units; the scaled quantities are γ, κ (reported as ``gamma_sim``, ``kappa_sim``)
and ⟨D⟩; c⟨D⟩/κ is reported as the common dimensionless cohesion.

The fit: parameters μ (grain–grain friction) and p (``liquid.bridge_density``) in
unconstrained coordinates; K_n fixed at the scene's 1000 N/m (table 3.4; table 3.2 has no
stiffness datum, and c, tan φ of the wet runs alone do not identify K_n: the synthetic
recovery, :mod:`calibration.recover`, needs the dry lid compression for it); observables
(c, tan φ) of the wet runs at σ = 200, 500, 800 Pa (:data:`SIGMAS`), the least-squares
Mohr–Coulomb line of the steady τ (:class:`calibration.objective.ShearObjective`, native
engine, forward mode, float64); residuals r = (y − y*)/y*; Levenberg–Marquardt
(:func:`calibration.fit.fit`, ``method="gauss_newton"``) on the forward-mode Jacobian; the
identifiability report (:mod:`calibration.identify`) at the end point. c_th (eq. 3.27,
:func:`dem_jax.analysis.theoretical_cohesion`) of the fitted run from its measured liquid
coordination Z_L (2 Σ w_k / N at the end of the wet runs), packing fraction (at the end of
the rest, mean over σ), tan φ, the scene's s and ⟨D⟩ and κ_sim — equal to eq. 3.27 with the
material's κ = 0.4 N/m and ⟨D⟩.

Scene (size ``recovery``, :mod:`calibration.reduced`): 60 grains relaxed under the lid in an
8 mm cell, w = 1 % (the thesis's simulated plateau starts at 0.1 %), 1 ms of rest then
0.06 ⟨D⟩ of shear at 5 cm/s (544 steps per run, 3 runs per evaluation): pre-peak (README,
Calibration: forward-mode tangents grow on longer runs). Size ``steady`` (:data:`SCENES`):
the same texture sheared 0.6 ⟨D⟩ (3264 steps per run), τ averaged from 0.2 ⟨D⟩, the
tangents restarted every 0.1 ⟨D⟩ (``ShearObjective(restart=2)``).

Measured (the README's *Calibration* has the table): no target is reached on either scene — c
22–58 % and tan φ 14–61 % below. The scene's tan φ is 0.30–0.34 pre-peak and 0.31–0.44 over
0.3–1 ⟨D⟩ whatever μ (0.2–1.5), below the 0.47–0.65 of the targets; its packing fraction is
0.486 and Z_L ≤ 4.5 (table 3.5: 0.6 and 6–9), so its eq. 3.27 is ≈ 0.4–0.55× table 3.5's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time

import numpy as np

from dem_jax import analysis

#: surface tension of water [N/m] (the scene's ``liquid.gamma`` default)
GAMMA_WATER = 0.073
#: κ of table 3.5 [N/m]: F_coh^seuil = κ √(R1 R2) (eq. 3.23)
KAPPA = analysis.KAPPA_WATER
#: normal stresses of the fits [Pa] (the thesis's range 200–800 Pa, App B)
SIGMAS = (200.0, 500.0, 800.0)
#: the start of every fit: the thesis's simulation values (table 3.4: μ = 0.4) and p = 0.6
START = dict(mu=0.4, bridge_density=0.6)


@dataclasses.dataclass(frozen=True)
class Material:
    """One target: code, description, ⟨D⟩ [m], macroscopic friction tan φ [–] (the target),
    c_m [Pa], w_m [–] (None: not given), and table 3.5's inputs of eq. 3.27: s [–], Z_L [–],
    packing fraction [–], its tan φ [–] and printed c_th [Pa]."""

    code: str
    description: str
    d_mean: float
    tan_phi: float
    c_m: float
    w_m: float | None
    s: float
    Z_L: float
    packing: float
    tan_phi_35: float
    c_th_35: float

    @property
    def phi_deg(self):
        """Friction angle φ [deg]."""
        return math.degrees(math.atan(self.tan_phi))

    def c_th(self):
        """c_th of table 3.5's inputs by eq. 3.27 (:func:`dem_jax.analysis.theoretical_cohesion`)
        [Pa]."""
        return float(analysis.theoretical_cohesion(KAPPA, self.packing, self.Z_L,
                                                   self.tan_phi_35, self.d_mean, self.s))


def _tan(deg):
    return math.tan(math.radians(deg))


#: table 3.2 (φ, c_m, w_m, ⟨D⟩) and table 3.5 (s, Z_L, packing 0.6, tan φ, c_th)
MATERIALS = {
    "S": Material("S", "angular sand 0.1-0.4 mm", 0.16e-3, _tan(33), 600.0, 0.03,
                  0.50, 6.0, 0.6, 0.66, 709.0),
    "BV45": Material("BV45", "glass beads 0.4-0.5 mm", 0.45e-3, _tan(30), 350.0, 0.025,
                     0.99, 6.0, 0.6, 0.58, 438.0),
    "BV48": Material("BV48", "glass beads 0.4-0.8 mm", 0.60e-3, _tan(30), 300.0, 0.01,
                     0.91, 6.0, 0.6, 0.58, 302.0),
    "BV1": Material("BV1", "glass beads 1 mm", 1.00e-3, _tan(25), 150.0, None,
                    1.00, 6.0, 0.6, 0.46, 158.0),
    "sim": Material("sim", "the thesis's simulation (table 3.5)", 1.65e-3, 0.48, 120.0, None,
                    0.79, 9.0, 0.6, 0.48, 118.0),
}


def material(code) -> Material:
    """The :class:`Material` of ``code`` (one of :data:`MATERIALS`)."""
    if code not in MATERIALS:
        raise ValueError(f"material must be one of {sorted(MATERIALS)}, got {code!r}")
    return MATERIALS[code]


def scaling(code, d_sim, gamma=GAMMA_WATER, kappa=KAPPA):
    """The capillary similarity map of material ``code`` onto a scene of mean diameter
    ``d_sim`` [m] (module docstring): factor f = ⟨D⟩_sim/⟨D⟩_mat, γ_sim = f γ [N/m],
    κ_sim = f κ [N/m]; the target c [Pa] and tan φ and the normal stresses unchanged.
    Returns a dict (also the dimensionless cohesion c_m ⟨D⟩_mat / κ)."""
    m = material(code)
    if not (np.isfinite(d_sim) and d_sim > 0):
        raise ValueError(f"d_sim must be a diameter > 0 (m), got {d_sim}")
    if not (gamma > 0 and kappa > 0):
        raise ValueError(f"gamma and kappa must be > 0 (N/m), got {gamma}, {kappa}")
    f = float(d_sim) / m.d_mean
    return dict(factor=f, d_mat=m.d_mean, d_sim=float(d_sim), gamma_sim=f * gamma,
                kappa_sim=f * kappa, c_target=m.c_m, tan_phi_target=m.tan_phi,
                c_number=m.c_m * m.d_mean / kappa)


#: the scenes of the fits: a size of :mod:`calibration.reduced` with shear overrides and the
#: restarted tangent windows (``restart`` frames, :class:`ShearObjective`); ``recovery`` the
#: pre-peak 0.06 ⟨D⟩ of the synthetic recovery, ``steady`` 0.6 ⟨D⟩ (τ averaged from 0.2 ⟨D⟩,
#: 12 frames, tangents restarted every 2 frames = 0.1 ⟨D⟩), ``tiny`` the tests' 40 grains
SCENES = {"recovery": dict(size="recovery"),
          "steady": dict(size="recovery", shear=dict(distance=0.6, window=0.2, frames=12),
                         restart=2),
          "tiny": dict(size="tiny")}


def scene(size="recovery", cache_dir=None):
    """(config, texture) of the fits at scene ``size`` (:data:`SCENES`): ``tiny`` the packed
    40-grain texture (tests), else the relaxed texture of :mod:`calibration.reduced` at
    σ = 300 Pa (0.1 s)."""
    import copy

    from . import reduced
    if size not in SCENES:
        raise ValueError(f"size must be one of {sorted(SCENES)}, got {size!r}")
    sc = SCENES[size]
    cfg = reduced.config(sc["size"])
    cfg = copy.deepcopy(cfg)
    cfg["shear"].update(sc.get("shear", {}))
    if size == "tiny":
        return cfg, reduced.texture(cfg, "tiny")
    return cfg, reduced.relaxed_texture(cfg, sigma=300.0, duration=0.1, cache_dir=cache_dir)


def objective(code, size="recovery", cache_dir=None, sigmas=SIGMAS, seeds=None, texture=None):
    """The :class:`~calibration.objective.ShearObjective` of material ``code``: the scene of
    ``size`` (:data:`SCENES`) with γ scaled by :func:`scaling`, parameters (μ, p),
    observables (c, tan φ) of the wet runs at ``sigmas`` [Pa], native engine (forward mode;
    x64 must be enabled). texture: (config, texture) of :func:`scene` to reuse."""
    import copy

    from .objective import ShearObjective
    cfg, tex = scene(size, cache_dir) if texture is None else texture
    cfg = copy.deepcopy(cfg)
    sc = scaling(code, 2.0 * float(np.mean(tex["R"])), gamma=cfg["liquid"]["gamma"])
    cfg["liquid"]["gamma"] = sc["gamma_sim"]
    obj = ShearObjective(cfg, tex, sigmas, names=("mu", "bridge_density"),
                         observables=("c", "tan_phi"), engine="native", seeds=seeds,
                         pre_frames=4, pre_every=4, restart=SCENES[size].get("restart"))
    obj.scaling = sc
    return obj


def measured_c_th(obj, e, kappa=None):
    """eq. 3.27 of the runs of ``e`` (:meth:`ShearObjective.observe`): dict of Z_L, packing
    fraction φ (solid volume / cell volume under the lid at the end of the rest, mean over
    the wet runs), tan φ, s and ⟨D⟩ of the scene's grains and c_th [Pa] with κ [N/m]
    (default: κ_sim of the objective's scaling, or :data:`KAPPA` when it has none)."""
    R = np.asarray(obj.texture["R"], float)
    V_s = float(np.sum(4.0 / 3.0 * np.pi * R ** 3))
    h = np.asarray(e["y_rest"], float)[:len(obj.seeds) * len(obj.sigmas)] \
        - float(obj.texture["floor"])
    packing = float(np.mean(V_s / (np.pi * float(obj.texture["radius"]) ** 2 * h)))
    s = float(analysis.size_factor(2.0 * R))
    Z_L, tp = float(e["Z_L"]), float(e["tan_phi"])
    sc = getattr(obj, "scaling", None)
    kappa = kappa if kappa is not None else (sc["kappa_sim"] if sc else KAPPA)
    d = 2.0 * float(np.mean(R))
    c_th = float(analysis.theoretical_cohesion(kappa, packing, Z_L, max(tp, 0.0), d, s))
    return dict(Z_L=Z_L, packing=packing, tan_phi=tp, s=s, d_mean=d, kappa=kappa, c_th=c_th)


#: the coarse grid of :func:`fit_material` (``grid=True``): μ × p, primal runs only
GRID = dict(mu=(0.2, 0.4, 0.8, 1.5), bridge_density=(0.3, 0.6, 0.9))


def grid_start(obj, target, grid=GRID):
    """The grid point of least loss Σ((y − y*)/y*)² (primal evaluations of ``obj``, no
    tangents) and the table of (μ, p, loss, c, tan φ) over the grid."""
    rows = []
    for mu in grid["mu"]:
        for p in grid["bridge_density"]:
            e = obj.observe(obj.u_of(dict(mu=mu, bridge_density=p)))
            y = np.array([float(e[k]) for k in obj.observables])
            rows.append((mu, p, float(np.sum(((y - target) / np.abs(target)) ** 2)), *y))
    best = min(rows, key=lambda r: r[2])
    return dict(mu=best[0], bridge_density=best[1]), rows


def fit_material(code, size="recovery", steps=20, out=None, start=START, obj=None,
                 progress=True, cache_dir=None, tol=1e-8, grid=False):
    """Fit (μ, p) of the scene to material ``code``'s (c_m, tan φ); returns a dict of the
    results (fitted values, residuals, steps, simulations, wall time, identifiability,
    c_th measured and of table 3.5). ``out``: directory of the fit's history. ``grid``:
    start LM from the best point of the coarse grid :data:`GRID` (primal runs, counted in
    the simulations and the wall time) instead of ``start``."""
    from . import identify
    from .fit import fit

    m = material(code)
    t0 = time.perf_counter()
    obj = obj if obj is not None else objective(code, size, cache_dir=cache_dir)
    target = np.array([m.c_m, m.tan_phi])

    residuals = obj.relative_residuals(target)

    hist = os.path.join(out, f"history_{code}.npz") if out else None
    if hist:
        os.makedirs(out, exist_ok=True)
        if os.path.exists(hist):
            os.remove(hist)  # a fresh fit (the wall time is part of the result)
    sims0 = obj.n_simulations
    t1 = time.perf_counter()
    rows = None
    if grid:
        start, rows = grid_start(obj, target)
    r = fit(None, np.asarray(obj.u_of(start)), method="gauss_newton", steps=steps, tol=tol,
            history=hist, names=obj.names, to_theta=obj.space.to_params, residuals=residuals,
            progress=progress, count=lambda: obj.n_simulations)
    wall = time.perf_counter() - t1
    sims = obj.n_simulations - sims0
    # the end point: observables, Jacobian (identifiability) and details of one pass
    y, J, e = obj.observables_and_jacobian(r.u, "fwd", details=True)
    rep = identify.identifiability(J, obj.names, obj.observables, np.abs(y))
    th = measured_c_th(obj, e)
    sc = obj.scaling
    res = dict(
        material=code, description=m.description, size=size,
        grains=int(obj.base.particles.n), steps_per_run=obj.steps, sigmas=list(obj.sigmas),
        shear=dict(distance=obj.cfg["shear"]["distance"], window=obj.cfg["shear"]["window"],
                   velocity=obj.cfg["shear"]["velocity"], restart_frames=obj.restart),
        seeds=list(obj.seeds), runs_per_evaluation=obj.runs_per_evaluation,
        scaling=sc, K_n_fixed=float(obj.nominal["K_n"]), start=dict(start),
        target=dict(c=m.c_m, tan_phi=m.tan_phi, phi_deg=m.phi_deg),
        fitted=r.theta, observed=dict(c=y[0], tan_phi=y[1], tau_ss=e["tau_ss"].tolist()),
        residual=dict(c=float(y[0] - m.c_m), tan_phi=float(y[1] - m.tan_phi),
                      c_rel=float(y[0] / m.c_m - 1), tan_phi_rel=float(y[1] / m.tan_phi - 1)),
        dimensionless=dict(c_number_target=sc["c_number"],
                           c_number_fitted=float(y[0]) * sc["d_sim"] / sc["kappa_sim"]),
        loss=r.loss, optimiser_steps=r.steps, stop=r.reason, wall_s=wall, simulations=sims,
        setup_s=t1 - t0, measured=th,
        c_th_fitted=th["c_th"], c_m=m.c_m, c_th_table=m.c_th_35, c_th_table_recomputed=m.c_th(),
        singular_values=rep.singular_values.tolist(), combinations=rep.V.tolist(),
        identifiability=rep.report(), loss_history=np.asarray(r.history["loss"]).tolist(),
        grid=rows)
    return res


def table(results) -> str:
    """A markdown table of :func:`fit_material` results."""
    lines = ["| material | ⟨D⟩ mm | γ_sim N/m | c_m Pa | tan φ target | μ | p | c Pa (resid.) "
             "| tan φ (resid.) | Z_L | φ_pack | c_th fitted Pa | c_th table 3.5 Pa | steps | "
             "runs | wall s |", "|" + "---|" * 16]
    for r in results:
        f, o, q = r["fitted"], r["observed"], r["measured"]
        lines.append(
            f"| {r['material']} | {r['scaling']['d_mat'] * 1e3:.3g} | "
            f"{r['scaling']['gamma_sim']:.3g} | {r['c_m']:g} | {r['target']['tan_phi']:.3f} | "
            f"{f['mu']:.3g} | {f['bridge_density']:.3g} | {o['c']:.1f} "
            f"({r['residual']['c_rel']:+.1%}) | {o['tan_phi']:.3f} "
            f"({r['residual']['tan_phi_rel']:+.1%}) | {q['Z_L']:.2f} | {q['packing']:.3f} | "
            f"{r['c_th_fitted']:.0f} | {r['c_th_table']:g} | {r['optimiser_steps']} | "
            f"{r['simulations']} | {r['wall_s']:.1f} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--material", default="all", choices=sorted(MATERIALS) + ["all"])
    ap.add_argument("--size", default="steady", choices=sorted(SCENES))
    ap.add_argument("--steps", type=int, default=15)
    ap.add_argument("--out", default="materials_out")
    ap.add_argument("--no-grid", dest="grid", action="store_false",
                    help="start LM from mu = 0.4, p = 0.6 instead of the best point of the "
                         "coarse (mu, p) grid of primal runs")
    ap.add_argument("--seeds", default="0",
                    help="bridge seeds of the wet runs, comma-separated (per-σ τ averaged)")
    a = ap.parse_args(argv)
    import jax
    jax.config.update("jax_enable_x64", True)  # the native forward mode is float64 only
    codes = list(MATERIALS) if a.material == "all" else [a.material]
    tex = scene(a.size, cache_dir=a.out)
    results = []
    for code in codes:
        t0 = time.perf_counter()
        obj = objective(code, a.size, texture=tex,
                        seeds=[int(q) for q in a.seeds.split(",")])
        setup = time.perf_counter() - t0
        results.append(fit_material(code, a.size, a.steps, a.out, obj=obj, progress=False,
                                    grid=a.grid))
        results[-1]["setup_s"] += setup  # the objective's build (the compile is in the fit)
        print(results[-1]["identifiability"], flush=True)
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "materials.json"), "w") as f:
        json.dump(dict(results=results, device=str(jax.devices()[0])), f, indent=1,
                  default=float)
    print(table(results))


if __name__ == "__main__":
    main()
