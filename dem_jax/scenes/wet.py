"""Wet-sample scenes (thesis §3.1, §3.3.3, §4.1.2.1).

* :func:`liquid_coordination_curve` — Z_L, the mean number of liquid bridges per grain, of a
  deposited polydisperse sample as the water content w grows (fig. 3.39): the liquid is
  distributed by eqs. 3.2–3.3 on the pairs that can hold it (rupture criterion eq. 2.11);
  Z_L rises quickly from the contact coordination then saturates.
* :func:`column` — a cylindrical sample settles inside a container made of blocked grains;
  the container then opens (its grains move radially outward) and the sample, wet
  (capillary bridges, RES+) or dry, is left free: the wet column stands, the dry one
  collapses (the unconfined samples of §4.1.2.1).

Run: ``python -m dem_jax.scenes.wet OUTDIR`` (both, with a figure) or ``dem-jax wet OUTDIR``.
"""

from __future__ import annotations

import dataclasses
import os

import jax.numpy as jnp
import numpy as np

from .. import liquid as dliq
from ..laws.damping import alpha_from_restitution
from ..laws.model import Damping, InteractionModel
from ..simulation import Simulation
from ..state import make_particles, plane_walls

GAMMA_WATER = 0.0728  # N/m, 20 °C


def liquid_coordination_curve(ws=(1e-5, 1e-4, 1e-3, 3e-3, 0.01, 0.03, 0.06), n=800,
                              d_min=0.8e-3, d_max=1.2e-3, seed=0, width=None, progress=False):
    """Z_L(w) for a deposited sample of ``n`` grains (diameters uniform in [d_min, d_max]).

    Returns dict(w, Z_L, z) where z is the contact coordination of the packing.
    """
    from . import deposit as dep
    if width is None:  # a sample about as deep as wide
        width = max(4.0, round((n * 1.9) ** (1.0 / 3.0))) * 1.05 * d_max
    r = dep.deposit(n=n, d_min=d_min, d_max=d_max, seed=seed, out=None, vtu=False,
                    progress=progress, width=width)
    P = make_particles(r["x"], r["R"], density=2500.0)
    laws = InteractionModel("linear", Damping(), cohesion="capillary_liquid")
    sp = dict(K_n=1e3, alpha_n=0.2, theta=0.0, gamma=GAMMA_WATER, D_form=0.0)
    ws = np.asarray(ws, float)
    # one list wide enough for the wettest state
    sim = Simulation.create(P, laws, sp, liquid=dliq.Liquid("RES+"), water_content=ws.max())
    m_s = float(np.sum(np.asarray(P.mass)))
    Z = []
    for w in ws:
        st = dliq.distribute(sim.model, sim.state, float(dliq.volume_from_water_content(w, m_s)))
        Z.append(2.0 * float(np.sum(np.asarray(st.pair["bonded"]) > 0)) / n)
    return dict(w=ws, Z_L=np.array(Z), z=r["z"], compacity=r["compacity"])


def _container(Rc, H, d):
    """Blocked grains of diameter d on rings of radius Rc + d/2 (axis Y, centre 0)."""
    rr = Rc + 0.5 * d
    n_ring = max(6, int(np.floor(2 * np.pi * rr / d)))
    pts = []
    for k, y in enumerate(np.arange(0.5 * d, H + 0.5 * d, d * np.sqrt(3) / 2)):
        a = 2 * np.pi * (np.arange(n_ring) + 0.5 * (k % 2)) / n_ring
        pts.append(np.stack([rr * np.cos(a), np.full(n_ring, y), rr * np.sin(a)], 1))
    return np.concatenate(pts)


def _cylinder_lattice(n, Rc, d_max, gap=1.02):
    """n points on layers of a square grid (spacing gap × d_max) inside radius Rc − d_max/2;
    the grid offset (centred on a node or a cell) that holds more points is used."""
    a = gap * d_max
    r_in = Rc - 0.5 * a
    best = None
    for off in (0.0, 0.5):
        m = int(np.ceil(r_in / a)) + 1
        g = (np.arange(-m, m + 1) + off) * a
        X, Z = np.meshgrid(g, g, indexing="ij")
        inside = X**2 + Z**2 <= r_in**2
        layer = np.stack([X[inside], Z[inside]], 1)
        if best is None or len(layer) > len(best):
            best = layer
    if len(best) == 0:
        raise ValueError(f"Rc ({Rc} m) is too small for grains of d_max={d_max} m")
    k = int(np.ceil(n / len(best)))
    pts = [np.column_stack([best[:, 0], np.full(len(best), (l + 0.5) * a), best[:, 1]])
           for l in range(k)]
    return np.concatenate(pts)[:n]


def column(n=600, Rc=3.5e-3, d_min=0.8e-3, d_max=1.2e-3, w=0.01, K_n=1e3, mu=0.4,
           settle_time=0.1, free_time=0.08, open_speed=0.5, cases=("wet", "dry"), seed=0,
           progress=False):
    """A cylinder of ``n`` grains settles (dry) in a container of radius Rc [m] made of
    blocked grains; from that state, for each of ``cases``, the sample is made wet with
    water content ``w`` (RES+, θ = 0, γ = 0.0728 N/m, bridges on the sample's grains only)
    or left dry, and the container opens radially at ``open_speed`` [m/s].

    Returns {case: dict(h0, h1 [m]: sample height (top of the highest 1 % of grains) at the
    opening and ``free_time`` later, r0, r1: radius holding 99 % of the grains, bridges0,
    bridges1, x, R, sample mask)}.
    """
    rng = np.random.default_rng(seed)
    d_bar = 0.5 * (d_min + d_max)
    xs = _cylinder_lattice(n, Rc, d_max)
    Rs = 0.5 * rng.uniform(d_min, d_max, len(xs))
    # container up to 1.3 × the height of the settled sample (compacity ≈ 0.55)
    vol = np.sum(4.0 / 3.0 * np.pi * Rs**3)
    H = min(xs[:, 1].max() + d_max, 1.3 * vol / (0.55 * np.pi * Rc**2) + d_max)
    xc = _container(Rc, H, d_bar)
    x = np.concatenate([xs, xc])
    R = np.concatenate([Rs, np.full(len(xc), 0.5 * d_bar)])
    half = 2.5 * (Rc + open_speed * free_time + d_max)
    from ..space import free
    space = free((-half, -d_max, -half), (half, 1.2 * xs[:, 1].max() + 2 * d_max, half))
    floor = plane_walls([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    sample = np.zeros(len(x), bool)
    sample[: len(xs)] = True
    sp = dict(K_n=K_n, alpha_n=float(alpha_from_restitution(0.3)), mu=mu, K_t=2.0 / 7.0 * K_n)
    dry_laws = InteractionModel("linear", Damping(), tangential="spring_slider")
    P = make_particles(x, R, density=2500.0, blocked=~sample,
                       velocity=np.where(sample[:, None], rng.normal(0, 0.005, x.shape), 0.0))
    sim = Simulation.create(P, dry_laws, sp, walls=floor, space=space, dt_fraction=0.1)
    dt = float(sim.params.dt)
    sim.run(500 * max(1, int(round(settle_time / dt / 500))), progress=progress)
    settled = sim.state.particles
    xx = np.asarray(settled.x)
    radial = xx[:, [0, 2]] / np.maximum(np.linalg.norm(xx[:, [0, 2]], axis=1, keepdims=True), 1e-12)
    v = np.zeros_like(xx)
    v[~sample, 0] = open_speed * radial[~sample, 0]
    v[~sample, 2] = open_speed * radial[~sample, 1]
    P_open = dataclasses.replace(settled, v=jnp.asarray(v, settled.v.dtype),
                                 w=settled.w * 0.0)

    def measure(st):
        p = np.asarray(st.particles.x)[sample]
        r = np.asarray(st.particles.radius)[sample]
        top = np.quantile(p[:, 1] + r, 0.99)
        rad = np.quantile(np.linalg.norm(p[:, [0, 2]], axis=1) + r, 0.99)
        return float(top), float(rad)

    def bridges(st):
        return int(np.sum(np.asarray(st.pair.get("bonded", np.zeros(1))) > 0))

    out = {}
    for case in cases:
        if case == "wet":
            laws = dataclasses.replace(dry_laws, cohesion="capillary_liquid")
            spw = dict(sp, theta=0.0, gamma=GAMMA_WATER, D_form=0.0)
            s = Simulation.create(P_open, laws, spw, walls=floor, space=space, dt=dt,
                                  liquid=dliq.Liquid("RES+"), water_content=w, wet=sample,
                                  seed=seed)
        elif case == "dry":
            s = Simulation.create(P_open, dry_laws, sp, walls=floor, space=space, dt=dt)
        else:
            raise ValueError(f"cases must be 'wet' or 'dry', got {case!r}")
        h0, r0 = measure(s.state)
        b0 = bridges(s.state)
        s.run(500 * max(1, int(round(free_time / dt / 500))), progress=progress)
        h1, r1 = measure(s.state)
        out[case] = dict(h0=h0, h1=h1, r0=r0, r1=r1, bridges0=b0, bridges1=bridges(s.state),
                         dt=dt, x=np.asarray(s.state.particles.x), R=R, sample=sample)
    return out


def run_cli(a):
    """``dem-jax wet [OUT] [--n N]``: ``a`` holds the parsed options (see :mod:`dem_jax.cli`)."""
    from ..cli import fmt
    os.makedirs(a.out, exist_ok=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = liquid_coordination_curve(n=a.n, progress=True)
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    ax[0].semilogx(100 * c["w"], c["Z_L"], "o-")
    ax[0].axhline(c["z"], ls=":", c="k", label="contact coordination z")
    ax[0].set(xlabel="water content w (%)", ylabel="Z_L (bridges per grain)",
              title="liquid coordination (fig. 3.39)")
    ax[0].legend()
    print("w, Z_L:", fmt(list(zip(c["w"], c["Z_L"])), 4))
    res = column(n=a.n, progress=True)
    for k, case in enumerate(("wet", "dry")):
        r = res[case]
        s = r["sample"]
        ax[1 + k].scatter(r["x"][s, 0] * 1e3, r["x"][s, 1] * 1e3, s=4)
        ax[1 + k].set(aspect="equal", xlabel="X (mm)", ylabel="Y (mm)",
                      title=f"{case}: h {r['h0']*1e3:.1f} → {r['h1']*1e3:.1f} mm")
        print(case, fmt({k2: r[k2] for k2 in ("h0", "h1", "r0", "r1", "bridges0", "bridges1")}, 4))
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "wet.png"), dpi=120)
    print(f"figure: {os.path.join(a.out, 'wet.png')}")
    return 0


def main(argv=None):
    """``python -m dem_jax.scenes.wet [OUT] [--n N]`` = ``dem-jax wet ...``."""
    from ..cli import scene_main
    return scene_main("wet", argv)


if __name__ == "__main__":
    raise SystemExit(main())
