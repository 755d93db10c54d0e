"""Throughput of dem_jax on the peer scene (settled bed of monodisperse spheres, five walls).

The beds are those written by the peer harness (``../shared/peers``: LAMMPS ``in.settle``
writes ``out/pack_N.xyzr``, a LAMMPS dump with Z vertical; we map (x, y, z)_LAMMPS to
(z, x, y) so that Y is vertical, a proper rotation). Scene: d = 1 mm, ρ = 2500 kg/m³, linear
spring k_n = 1e4 N/m, viscous damping γ_n = 5.3e4 1/s (α_n = γ_n √m_eff / (2√k_n): 0.214
between grains, 0.303 against walls where m_eff = m), Coulomb friction μ = 0.5 with a
tangential spring k_t = 2/7 k_n carrying history, skin 0.1 d, dt = 1e-6 s. (LAMMPS also has
tangential damping γ_t = γ_n/2, which dem_jax does not model yet.)

Usage: python benchmarks/peer_throughput.py --packs DIR [--ns 4000 16000] [--steps 2000]
       [--x64] [--wet] [--engine auto|jax|native]   (one precision per process)
Prints one CSV line per N: engine,precision,N,steps,wall_s,particle_steps_per_s,pairs
(``--wet``: and the active bridges at the end).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def read_pack(path):
    """(positions (N, 3) with Y vertical, radii (N,), box (lo, hi)) from a LAMMPS dump."""
    with open(path) as f:
        lines = f.read().splitlines()
    i = lines.index("ITEM: BOX BOUNDS ff ff ff")
    bounds = np.array([list(map(float, lines[i + k].split())) for k in (1, 2, 3)])
    j = next(k for k, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
    data = np.array([list(map(float, l.split())) for l in lines[j + 1:] if l.strip()])
    data = data[np.argsort(data[:, 0])]
    perm = [1, 2, 0]  # ours (x, y, z) = LAMMPS (y, z, x): Y vertical, right-handed
    x = data[:, 1:4][:, perm]
    lo, hi = bounds[perm, 0], bounds[perm, 1]
    return x, data[:, 4], lo, hi


def build(x, R, lo, hi, dtype=None, wet=False, liquid=None):
    """The peer scene; ``wet`` adds Soulié bridges as YADE's viscelcap (V_b = 1e-12 m³,
    γ = 0.072 N/m, θ = 0, formed at contact); ``liquid`` (a model name such as 'RES+')
    instead manages the bridge volumes with that liquid model, the same total volume
    (1e-12 m³ per contact at the start) distributed by eqs. 3.2–3.3."""
    import dem_jax as dj
    m = 2500.0 * 4.0 / 3.0 * np.pi * R.mean() ** 3
    k_n, gamma_n = 1e4, 5.3e4
    a_pair = gamma_n * np.sqrt(m / 2) / (2 * np.sqrt(k_n))
    a_wall = gamma_n * np.sqrt(m) / (2 * np.sqrt(k_n))
    P = dj.make_particles(x, R, density=2500.0, dtype=dtype)
    laws = dj.InteractionModel("linear", dj.Damping(allow_attractive=True), tangential="spring_slider",
                               cohesion=("capillary_liquid" if liquid else "capillary") if (wet or liquid) else None)
    species = dict(K_n=k_n, alpha_n=a_pair, mu=0.5, K_t=2.0 / 7.0 * k_n)
    if wet or liquid:
        species.update(theta=0.0, gamma=0.072, D_form=0.0)
    kw = {}
    if wet and not liquid:
        species["V_b"] = 1e-12
    if liquid:
        d = x[:, None, :] - x[None, :, :] if len(x) <= 4000 else None
        n_c = (int(np.sum(np.linalg.norm(d, axis=-1) < 2 * R.max())) - len(x)) // 2 if d is not None else 3 * len(x)
        kw = dict(liquid=dj.Liquid(liquid), liquid_volume=1e-12 * max(n_c, 1),
                  max_bridge_volume=2e-12)
    return dj.Simulation.create(
        P, laws=laws, species=species,
        wall_params=dict(alpha_n=a_wall), walls=dj.box_walls(lo, hi), dt=1e-6,
        skin=0.1 * 2 * R.max(), **kw)


def shrink(sim, factor=0.97):
    """YADE ``viscelcap_wet``: every radius times ``factor`` (masses and inertias kept), so
    that the bridges formed at contact during the warm-up are stretched (gap 0.03 d, below
    the rupture distance V_b^(1/3) = 0.1 d) and their Soulié force acts."""
    import dataclasses
    P = sim.state.particles
    sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(
        P, radius=P.radius * factor))


def bridges(sim):
    """Number of active bridges (pairs with a cohesion status 1)."""
    b = sim.state.pair.get("bonded")
    return 0 if b is None else int(np.sum(np.asarray(b) > 0))


def measure(sim, steps, chunk=500, wet=False):
    """Wall time of ``steps`` steps after a warm-up chunk of the same shape (compiled);
    ``wet``: the radii shrink by 3 % after the warm-up (as YADE's viscelcap_wet)."""
    sim.run(chunk, every=chunk, fields=("t",), progress=False)
    if wet:
        shrink(sim)
    t0 = time.perf_counter()
    sim.run(steps, every=chunk, fields=("t",), progress=False)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packs", required=True, help="directory holding pack_N.xyzr")
    ap.add_argument("--ns", type=int, nargs="+", default=[4000, 16000])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--x64", action="store_true", help="float64 (default float32)")
    ap.add_argument("--wet", action="store_true",
                    help="capillary bridges formed at contact, radii shrunk 3%% after the "
                         "warm-up (YADE viscelcap_wet)")
    ap.add_argument("--liquid", default=None, help="liquid model for the bridges (e.g. RES+)")
    ap.add_argument("--engine", default="auto", choices=("auto", "jax", "native"),
                    help="Simulation engine (default auto: native where it applies)")
    a = ap.parse_args(argv)
    import jax
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    prec = ("float64" if a.x64 else "float32") + ("/wet" if a.wet else "") + (
        f"/{a.liquid}" if a.liquid else "")
    for N in a.ns:
        x, R, lo, hi = read_pack(os.path.join(a.packs, f"pack_{N}.xyzr"))
        sim = build(x, R, lo, hi, wet=a.wet, liquid=a.liquid)
        sim.engine = a.engine
        wall = measure(sim, a.steps, wet=a.wet)
        pairs = int(np.sum(np.asarray(sim.state.nbrs.idx[0]) < N))
        print(f"dem_jax/{sim.engine_used()},{prec},{N},{a.steps},{wall:.3f},"
              f"{N * a.steps / wall:.1f},{pairs}" + (f",bridges={bridges(sim)}" if a.wet else ""),
              flush=True)


if __name__ == "__main__":
    sys.exit(main())
