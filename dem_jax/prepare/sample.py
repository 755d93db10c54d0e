"""The whole preparation in one call: sizes, lattice, deposition, compaction."""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import drivers
from ..laws.model import Damping, InteractionModel
from ..state import make_particles, plane_walls
from .compaction import Compaction, compact
from .deposition import deposit, reserve_neighbors
from .placement import lattice
from .sizes import PRESETS, SizeDistribution


@dataclasses.dataclass
class Sample:
    """Result of :func:`prepare_sample`: the Simulation (lid still loaded), the deposition
    summary (:func:`deposit`), the :class:`Compaction` and the held compacity."""

    sim: object
    deposit: dict
    compaction: Compaction
    phi_held: float
    region: object


def prepare_sample(n, psd, container, target_phi, load=None, pressure=2e3, density=2500.0,
                   K_n=1e3, alpha_n=0.5, mu=0.2, mu_wall=0.3, laws=None, species=None,
                   wall_params=None,
                   dt=None, dt_fraction=0.1, mass_factor=1.0, seed=0, spacing=None, jitter=0.5,
                   packing="cubic",
                   agitate_speed=0.0, agitate_time=0.0, ke_tol=1e-4, deposit_time=0.4,
                   compaction=None, progress=True):
    """Prepare a sample of ``n`` grains: sizes from ``psd`` (a :class:`SizeDistribution` or a
    :data:`PRESETS` name), lattice placement in ``container`` (:class:`Box`,
    :class:`Rectangle` or :class:`Cylinder`; an infinite height is sized to the lattice;
    ``spacing``, ``jitter``, ``packing`` as :func:`lattice`),
    gravity deposition (:func:`deposit`) and compaction to ``target_phi`` (:func:`compact`)
    under ``load`` [N] (default ``pressure`` [Pa] × the section).

    Default laws and values (table 4.2 where it applies): linear contact K_n [N/m], viscous
    damping α_n, spring–slider friction μ (grains) and ``mu_wall`` (walls) with K_t = 2/7 K_n
    [N/m], density [kg/m³], the load of §4.1.2.1 (about 2 kPa); override with ``laws``,
    ``species``, ``wall_params``. dt [s] default ``dt_fraction`` × Δt_c; ``seed`` drives the
    sizes, the placement and the agitation; ``compaction``: extra keyword arguments of
    :func:`compact`. The walls are the container's, then the lid (last).
    """
    from ..simulation import Simulation

    if isinstance(psd, str):
        if psd not in PRESETS:
            raise ValueError(f"psd: unknown preset {psd!r}; accepted: {sorted(PRESETS)}")
        psd = PRESETS[psd]
    if not isinstance(psd, SizeDistribution):
        raise ValueError("psd must be a SizeDistribution (uniform, normal, classes) or a "
                         f"preset name {sorted(PRESETS)}")
    d = psd.sample(n, seed)
    x, R = lattice(container, d, seed=seed + 1, spacing=spacing, jitter=jitter, packing=packing)
    a = 1.05 * d.max() if spacing is None else float(spacing)
    top = float(np.max(x[:, 1])) + a
    if np.isfinite(container.top):
        top = min(top, container.top)
    dim = container.dim
    walls = container.walls(top)
    up = np.zeros(dim)
    up[1] = -1.0
    lidw = plane_walls([np.where(np.arange(dim) == 1, top, x.mean(0))], [up])
    lidw = drivers.drive(lidw, 0, **dict(zip("xyz"[:dim], ["fixed"] * dim)))
    walls = walls + lidw
    P = make_particles(x, R, density=density)
    laws = laws or InteractionModel("linear", Damping(), tangential="spring_slider")
    if species is None:
        species = dict(K_n=K_n, alpha_n=alpha_n, mu=mu, K_t=2.0 / 7.0 * K_n)
    if wall_params is None and "mu" in species:
        wall_params = dict(mu=mu_wall)
    sim = Simulation.create(P, laws=laws, species=species, walls=walls, wall_params=wall_params,
                            dt=dt, dt_fraction=dt_fraction, mass_factor=mass_factor)
    reserve_neighbors(sim, phi=0.64 if dim == 3 else 0.84)
    dep = deposit(sim, ke_tol=ke_tol, max_time=deposit_time, agitate_speed=agitate_speed,
                  agitate_time=agitate_time, seed=seed + 2, fields=("t",), progress=progress,
                  desc=f"deposit N={n}")
    F = float(pressure) * container.section if load is None else float(load)
    res = compact(sim, target_phi, F, lid=walls.n - 1, section=container.section,
                  floor_y=container.floor, ke_tol=ke_tol, progress=progress, **(compaction or {}))
    return Sample(sim=sim, deposit=dep, compaction=res, phi_held=res.phi_held, region=container)
