"""The reduced direct-shear scene of the calibration objective's tests, benchmark and
synthetic recovery: small enough that one gradient costs seconds.

``config(size)``: a validated direct-shear scene config (:data:`dem_jax.scenes.direct_shear.SCHEMA`)
wet at w = 1 %, p = 0.6, table 3.4 contact parameters except K_t = 0.1 N·s/m (K_t dt/m_red < 1
for the lightest pair, see :class:`calibration.objective.ShearObjective`);
``packed_texture(cfg)``: grains on a hexagonal lattice, every lattice neighbour in contact
(no settling fall, no dynamics to prepare); ``texture(cfg, size)``: that one for ``tiny``,
the scene's prepared (fallen, compacted) texture for ``small``.

sizes: ``"tiny"`` 40 grains, 8 mm cell, ≈ 550 steps per run (tests);
``"small"`` 40 grains, 8 mm cell, ≈ 1250 steps (the former recovery scene: too short a shear,
not recovered); ``"recovery"`` 60 grains, 8 mm cell, 544 steps per run (the synthetic
recovery, :mod:`calibration.recover`, recovered); ``"recovery_200"`` / ``"recovery_200_long"``
200 grains, 12 mm cell, sheared over 0.1 / 0.3 ⟨D⟩ (measured: the fit stalls, see recover.py);
all three K_t = 0.03 N·s/m, on :func:`relaxed_texture`.
"""

from __future__ import annotations

import numpy as np

from dem_jax import config as dconfig, prepare
from dem_jax.scenes import direct_shear as ds

SIZES = {
    "tiny": dict(n=40, diameter=8e-3, distance=0.04, window=0.02, frames=2, settle=1e-4),
    # K_t = 0.05 (S = 1.1): at the former 0.1 N.s/m (S = 2.15, the measurements of
    # calibration.chaos and recover.py on this size) ShearObjective now refuses it
    "small": dict(n=40, diameter=8e-3, distance=0.12, window=0.06, frames=4, settle=2e-4,
                  K_t=0.05),
    # the synthetic recovery (calibration.recover): relaxed texture, native engine, K_t low
    # enough that the tangents of the regularized Coulomb law stay bounded (see recover.py)
    "recovery": dict(n=60, diameter=8e-3, distance=0.06, window=0.02, frames=4,
                     settle=1e-3, K_t=0.03),
    "recovery_200": dict(n=200, diameter=12e-3, distance=0.1, window=0.03, frames=6,
                         settle=2e-3, K_t=0.03),
    "recovery_200_long": dict(n=200, diameter=12e-3, distance=0.3, window=0.1, frames=15,
                              settle=2e-3, K_t=0.03),
}


def config(size="tiny", **contact):
    """The scene config of ``size`` (:data:`SIZES`); contact: overrides of the contact table."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {sorted(SIZES)}, got {size!r}")
    z = SIZES[size]
    raw = {"scene": "direct_shear", "sample": {"n": z["n"]}, "cell": {"diameter": z["diameter"]},
           "contact": dict({"K_t": z.get("K_t", 0.1)}, **contact),
           "liquid": {"w": 0.01, "bridge_density": 0.6},
           "shear": dict(velocity=0.05, distance=z["distance"], window=z["window"],
                         frames=z["frames"], settle=z["settle"]),
           "output": {"engine": "jax", "vtu": False, "plots": False, "progress": False}}
    return dconfig.validate(raw, ds.SCHEMA, "direct_shear")


def packed_texture(cfg, d=1.2e-3, seed=2):
    """Grains on a hexagonal lattice of spacing d [m] in the cell, radii 0.5 d × U(1.003,
    1.008): every lattice neighbour pair starts in contact (overlap 0.3–0.8 % of d), so the
    sample carries the load from the first step; the lid on the top grains and the box radius
    (``radius``, used by :func:`~dem_jax.scenes.direct_shear.build` instead of
    ``cell.diameter``) on the outermost grains.
    Returns a texture dict as :func:`dem_jax.scenes.direct_shear.prepare_texture`."""
    Rc = 0.5 * cfg["cell"]["diameter"]
    x, _ = prepare.lattice(prepare.Cylinder(radius=Rc - 0.6 * d),
                           np.full(cfg["sample"]["n"], d), seed=1, spacing=d,
                           packing="hexagonal", jitter=0.0)
    R = 0.5 * d * (1.003 + 0.005 * np.random.default_rng(seed).random(len(x)))
    x[:, 1] -= (x[:, 1] - R).min()
    V_s = float(np.sum(4.0 / 3.0 * np.pi * R ** 3))
    lid = float((x[:, 1] + R).max()) - 1e-6
    # the box's side wall on the outermost grains (1 µm overlap), so that the halves carry
    # shear from the first step
    Rb = float(np.max(np.hypot(x[:, 0], x[:, 2]) + R)) - 1e-6
    return dict(x=x, R=R, floor=0.0, lid=lid, radius=Rb, phi=V_s / (np.pi * Rb ** 2 * lid))


def texture(cfg, size="tiny", cache_dir=None, progress=False):
    """The texture of ``size``: tiny — :func:`packed_texture` (no dynamics); small — the
    scene's own preparation (fall, compaction to ``sample.phi`` under
    ``sample.consolidation``; :func:`dem_jax.scenes.direct_shear.prepare_texture`, cached in
    ``cache_dir``), grains touching the box walls as in the thesis's samples."""
    if size == "tiny":
        return packed_texture(cfg)
    return ds.prepare_texture(cfg, cache_dir=cache_dir, progress=progress)


def relaxed_texture(cfg, sigma=300.0, duration=0.02, d=1.2e-3, spread=0.1, seed=2,
                    cache_dir=None, tangential=None):
    """A texture at rest under the lid: grains of diameters d × U(1 − ``spread``, 1) [m] on
    the hexagonal lattice of spacing d (the gaps, up to ``spread`` d, make the packing
    disordered), then ``duration`` [s] of the dry scene on the native engine with the driven
    half held, gravity and the lid loaded by ``sigma`` [Pa] (μ, K_n, α_n of ``cfg``): the
    grains fall into contact and the lid comes to rest on them. Overlaps are then those of
    the load (≈ σ d / K_n), not the lattice's imposed ones, so a run at another σ or K_n
    starts with a smooth, damped elastic response of the lid (the ``compression``
    observable, :class:`calibration.objective.ShearObjective`).

    tangential: the tangential law (:func:`calibration.objective.scene_model`).
    Deterministic (one fixed run); cached in ``cache_dir`` as an .npz when given. Returns a
    texture dict as :func:`dem_jax.scenes.direct_shear.prepare_texture`."""
    import copy
    import json
    import os
    import hashlib

    if not 0.0 <= spread < 0.5:
        raise ValueError(f"spread must be in [0, 0.5), got {spread}")
    if not (sigma > 0 and duration > 0 and d > 0):
        raise ValueError(f"sigma, duration and d must be > 0, got {sigma}, {duration}, {d}")
    key = hashlib.sha256(json.dumps([cfg["sample"], cfg["cell"], cfg["contact"], sigma,
                                     duration, d, spread, seed, tangential], sort_keys=True,
                                    default=str).encode()).hexdigest()[:12]
    path = os.path.join(cache_dir, f"relaxed_{key}.npz") if cache_dir else None
    if path and os.path.exists(path):
        with np.load(path) as z:
            return {k: (z[k] if z[k].ndim else float(z[k])) for k in z.files}
    import jax.numpy as jnp

    from dem_jax import native

    tex = packed_texture(cfg, d=d, seed=seed)
    R = 0.5 * d * (1.0 - spread * np.random.default_rng(seed).random(len(tex["x"])))
    x = tex["x"].copy()
    x[:, 1] += R - tex["R"]  # the bottom layer on the floor
    tex = dict(tex, x=x, R=R)
    c = copy.deepcopy(cfg)
    c["liquid"]["w"] = 0.0
    c["shear"]["sigma"] = float(sigma)
    c["output"]["engine"] = "jax"
    from .objective import scene_model
    sim, info = ds.build(c, tex, model=scene_model(False, tangential))
    s, _ = ds.hold(sim.state)
    n = int(np.ceil(duration / float(sim.params.dt)))
    s = native.steps(sim.model, sim.params, s, n)
    xf = np.asarray(s.particles.x, float)
    lid = float(np.asarray(s.walls.point)[info["lid"], 1])
    V_s = float(np.sum(4.0 / 3.0 * np.pi * R ** 3))
    out = dict(x=xf, R=R, floor=0.0, lid=lid, radius=tex["radius"],
               phi=V_s / (np.pi * tex["radius"] ** 2 * lid),
               v_max=float(jnp.max(jnp.linalg.norm(s.particles.v, axis=-1))))
    if path:
        os.makedirs(cache_dir, exist_ok=True)
        np.savez(path, **out)
    return out
