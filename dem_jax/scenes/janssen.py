"""Janssen effect in a narrow cylinder (thesis §3.3.1.1, figs. 3.26–3.27).

Grains are deposited in a vertical tube (a ``cylinder_wall`` with a frictional floor) for
several filling heights; the force measured on the base grows with the mass of grains,
then saturates because the tube wall carries the rest by friction (Janssen). Each filling
is a separate deposition of ``n`` grains (diameters uniform in [d_min, d_max]).

Run: ``dem-jax janssen [OUT.png]`` or ``python -m dem_jax.scenes.janssen [OUT.png]``.
"""

from __future__ import annotations

import numpy as np

from .. import prepare
from ..laws.damping import alpha_from_restitution
from ..laws.model import Damping, InteractionModel
from ..simulation import Simulation
from ..state import make_particles, plane_walls
from ..walls import cylinder_wall


def fill(n, radius=2e-3, d_min=0.9e-3, d_max=1.1e-3, mu=0.5, mu_wall=0.8, K_n=1e3,
         density=2500.0, seed=0, progress=False):
    """Deposit ``n`` grains in a tube of ``radius`` [m]; returns dict(n, weight [N],
    base [N]: the force on the floor, height [m]: top of the column, ke_ratio)."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(d_min, d_max, n)
    region = prepare.Cylinder(radius=radius, y_min=0.0)
    x, R = prepare.lattice(region, d, seed=seed)
    top = float(x[:, 1].max() + d_max)
    P = make_particles(x, R, density=density)
    walls = plane_walls([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]) + cylinder_wall(
        (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), radius, inside=True)
    laws = InteractionModel("linear", Damping(), tangential="spring_slider")
    sp = dict(K_n=K_n, alpha_n=float(alpha_from_restitution(0.3)), mu=mu, K_t=2.0 / 7.0 * K_n)
    from ..space import free
    space = free((-radius - d_max, -d_max, -radius - d_max), (radius + d_max, top + d_max,
                                                              radius + d_max))
    sim = Simulation.create(P, laws, sp, walls=walls, wall_params=dict(mu=mu_wall), space=space,
                            dt_fraction=0.1)
    res = prepare.deposit(sim, ke_tol=1e-5, max_time=0.6, min_time=0.1, progress=progress)
    xs = np.asarray(sim.state.particles.x)
    weight = float(np.sum(np.asarray(P.mass))) * 9.81
    base = -float(sim.state.wall_force[0, 1])
    return dict(n=n, weight=weight, base=base, height=float(np.max(xs[:, 1] + R)),
                ke_ratio=res["ke_ratio"])


def curve(ns=(100, 250, 500, 800), **kw):
    """Base force versus filling for each n of ``ns``."""
    return [fill(n, **kw) for n in ns]


def run_cli(a):
    """``dem-jax janssen [OUT.png] [--ns N ...]``: ``a`` holds the parsed options."""
    import os

    from ..cli import fmt
    rows = curve(ns=tuple(a.ns), progress=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    W = np.array([r["weight"] for r in rows])
    B = np.array([r["base"] for r in rows])
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(W * 1e3, W * 1e3, "s", mfc="none", label="weight of the grains")
    ax.plot(W * 1e3, B * 1e3, "D", label="force on the base")
    ax.set(xlabel="weight of grains poured (mN)", ylabel="force (mN)",
           title="Janssen effect (fig. 3.27)")
    ax.legend()
    fig.tight_layout()
    if os.path.dirname(a.out):
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
    fig.savefig(a.out, dpi=120)
    for r in rows:
        print(fmt(dict(r, base_over_weight=r["base"] / r["weight"]), 4))
    print(f"figure: {a.out}")
    return 0


def main(argv=None):
    """``python -m dem_jax.scenes.janssen [OUT.png]`` = ``dem-jax janssen ...``."""
    from ..cli import scene_main
    return scene_main("janssen", argv)


if __name__ == "__main__":
    raise SystemExit(main())
