"""The reduced direct-shear scene of the calibration objective's tests, benchmark and
synthetic recovery: small enough that one gradient costs seconds.

``config(size)``: a validated direct-shear scene config (:data:`dem_jax.scenes.direct_shear.SCHEMA`)
wet at w = 1 %, p = 0.6, table 3.4 contact parameters except K_t = 0.1 N·s/m (K_t dt/m_red < 1
for the lightest pair, see :class:`calibration.objective.ShearObjective`);
``packed_texture(cfg)``: grains on a hexagonal lattice, every lattice neighbour in contact
(no settling fall, no dynamics to prepare); ``texture(cfg, size)``: that one for ``tiny``,
the scene's prepared (fallen, compacted) texture for ``small``.

sizes: ``"tiny"`` 40 grains, 8 mm cell, ≈ 550 steps per run (tests);
``"small"`` 40 grains, 8 mm cell, ≈ 1250 steps (the recovery script).
"""

from __future__ import annotations

import numpy as np

from dem_jax import config as dconfig, prepare
from dem_jax.scenes import direct_shear as ds

SIZES = {
    "tiny": dict(n=40, diameter=8e-3, distance=0.04, window=0.02, frames=2, settle=1e-4),
    "small": dict(n=40, diameter=8e-3, distance=0.12, window=0.06, frames=4, settle=2e-4),
}


def config(size="tiny", **contact):
    """The scene config of ``size`` (:data:`SIZES`); contact: overrides of the contact table."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {sorted(SIZES)}, got {size!r}")
    z = SIZES[size]
    raw = {"scene": "direct_shear", "sample": {"n": z["n"]}, "cell": {"diameter": z["diameter"]},
           "contact": dict({"K_t": 0.1}, **contact),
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
