"""Sample preparation (thesis §3.2.2.2, fig. 3.10, eq. 3.7; tables 3.3, 4.1): size
distributions, lattice placement, deposition to a kinetic-energy criterion, compaction."""

from types import SimpleNamespace

import numpy as np
import pytest

import dem_jax as dj
from dem_jax import prepare as pp

# --- size distributions -----------------------------------------------------------------


def test_classes_are_fractions_by_number():
    d = pp.TABLE_4_1.sample(1000, seed=3)
    vals, counts = np.unique(d, return_counts=True)
    np.testing.assert_allclose(vals, [0.8e-3, 0.9e-3, 1.0e-3, 1.1e-3, 1.2e-3, 1.3e-3])
    np.testing.assert_array_equal(counts, [100, 200, 200, 200, 200, 100])
    # table 3.3: 20 % of 1 mm, 30 % of 1.5 mm, 50 % of 2 mm, by number
    vals, counts = np.unique(pp.TABLE_3_3.sample(7307), return_counts=True)
    np.testing.assert_allclose(vals, [1e-3, 1.5e-3, 2e-3])
    np.testing.assert_allclose(counts / 7307, [0.2, 0.3, 0.5], atol=1 / 7307)
    assert counts.sum() == 7307
    # rounding keeps the total and each count within one grain of n f
    c = pp.class_counts([0.1, 0.2, 0.2, 0.2, 0.2, 0.1], 7)
    assert c.sum() == 7 and np.all(np.abs(c - 7 * np.array([.1, .2, .2, .2, .2, .1])) < 1)
    assert pp.PRESETS["table_4_1"] is pp.TABLE_4_1
    assert pp.TABLE_4_1.number_mean == pytest.approx(1.05e-3)
    # classes are shuffled (not sorted by size)
    assert np.any(np.diff(d) < 0)


def test_uniform_and_normal_bounds_statistics_and_seeds():
    n = 20000
    u = pp.uniform(0.8e-3, 1.2e-3)
    d = u.sample(n, seed=1)
    assert d.min() >= 0.8e-3 and d.max() <= 1.2e-3
    assert abs(d.mean() - 1e-3) < 4 * 0.4e-3 / np.sqrt(12 * n)
    np.testing.assert_array_equal(d, u.sample(n, seed=1))
    assert not np.array_equal(d, u.sample(n, seed=2))
    nd = pp.normal(1e-3, 0.1e-3, 0.85e-3, 1.3e-3)
    g = nd.sample(n, seed=1)
    assert g.min() >= 0.85e-3 and g.max() <= 1.3e-3
    assert abs(np.median(g) - 1e-3) < 0.01e-3          # truncation keeps the median
    assert 0.08e-3 < g.std() < 0.1e-3                  # truncated: narrower than the law
    np.testing.assert_array_equal(g, nd.sample(n, seed=1))
    np.testing.assert_array_equal(pp.TABLE_3_3.sample(50, seed=4), pp.TABLE_3_3.sample(50, seed=4))
    assert np.all(pp.normal(1e-3, 0.0, 0.9e-3, 1.1e-3).sample(5) == 1e-3)


@pytest.mark.parametrize("make, match", [
    (lambda: pp.uniform(1.2e-3, 0.8e-3), "d_min"),
    (lambda: pp.uniform(0.0, 1e-3), "d_min"),
    (lambda: pp.normal(2e-3, 1e-4, 0.8e-3, 1.2e-3), "mean"),
    (lambda: pp.normal(1e-3, -1e-4, 0.8e-3, 1.2e-3), "std"),
    (lambda: pp.classes([1e-3, 2e-3], [0.5, 0.6]), "fractions"),
    (lambda: pp.classes([1e-3, 2e-3], [0.5]), "same length"),
    (lambda: pp.classes([1e-3, -2e-3], [0.5, 0.5]), "diameters"),
    (lambda: pp.TABLE_4_1.sample(0), "n"),
    (lambda: pp.lattice(pp.Box((0, 0, 0), (5e-3, 5e-3, 5e-3)), [1e-3], spacing=0.5e-3), "spacing"),
    (lambda: pp.lattice(pp.Box((0, 0, 0), (5e-3, 5e-3, 5e-3)), [1e-3], jitter=2.0), "jitter"),
    (lambda: pp.Box((0, 0, 0), (1e-3, 1e-3)), "lo and hi"),
    (lambda: pp.Cylinder(radius=-1.0), "radius"),
])
def test_bad_input_names_the_parameter(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# --- placement --------------------------------------------------------------------------


def _min_gap(x, R):
    dx = x[:, None, :] - x[None, :, :]
    d = np.sqrt(np.sum(dx * dx, -1)) - R[:, None] - R[None, :]
    d[np.diag_indices(len(x))] = np.inf
    return d.min()


@pytest.mark.parametrize("packing", ["cubic", "hexagonal"])
@pytest.mark.parametrize("region", [
    pp.Box((0, 0, 0), (8e-3, 12e-3, 6e-3)),
    pp.Box((1e-3, -2e-3, 0), (9e-3, np.inf, 7e-3)),
    pp.Cylinder(radius=4e-3, y_min=1e-3, height=20e-3, center=(0.5e-3, -1e-3)),
    pp.Rectangle((0, 0), (15e-3, np.inf)),
])
def test_lattice_has_no_overlap_stays_inside_and_fills_from_the_bottom(region, packing):
    d = pp.uniform(0.7e-3, 1.2e-3).sample(150, seed=5)
    x, R = pp.lattice(region, d, seed=6, jitter=1.0, packing=packing)
    assert x.shape == (150, region.dim) and np.allclose(2 * R, d)
    assert _min_gap(x, R) >= 0.0
    assert region.contains(x, R)
    a = 1.05 * d.max()
    dy = a if packing == "cubic" else a * (np.sqrt(2 / 3) if region.dim == 3 else np.sqrt(3) / 2)
    counts = np.cumsum([len(region.layer_cells(a, k, packing)) for k in range(100)])
    layers = int(np.searchsorted(counts, 150)) + 1   # the fewest layers that hold 150 grains
    assert np.max(x[:, 1]) <= region.floor + a / 2 + (layers - 1) * dy + a / 2
    assert np.min(x[:, 1] - R) < region.floor + a       # the first layer sits on the floor
    np.testing.assert_array_equal(x, pp.lattice(region, d, seed=6, jitter=1.0, packing=packing)[0])


def test_hexagonal_lattice_is_denser():
    box = pp.Box((0, 0, 0), (20e-3, np.inf, 20e-3))
    d = np.full(3000, 1e-3)
    top = {p: pp.lattice(box, d, jitter=0.0, packing=p)[0][:, 1].max() for p in pp.PACKINGS}
    assert top["hexagonal"] < 0.8 * top["cubic"]
    with pytest.raises(ValueError, match="packing"):
        pp.lattice(box, d, packing="fcc")


def test_lattice_refuses_a_region_too_small():
    with pytest.raises(ValueError, match="holds at most 8 grains"):
        pp.lattice(pp.Box((0, 0, 0), (2.2e-3, 2.2e-3, 2.2e-3)), np.full(9, 1e-3))
    with pytest.raises(ValueError, match="Cylinder holds at most"):
        pp.lattice(pp.Cylinder(radius=2e-3, height=2e-3), np.full(50, 1e-3))


# --- deposition -------------------------------------------------------------------------


def _small_box_sim(n=64, width=6e-3, seed=0, **kw):
    region = pp.Box((0, 0, 0), (width, np.inf, width))
    d = pp.uniform(0.8e-3, 1.2e-3).sample(n, seed)
    x, R = pp.lattice(region, d, seed=seed + 1)
    P = dj.make_particles(x, R, density=2500.0)
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    sim = dj.Simulation.create(P, laws, dict(K_n=1e3, alpha_n=0.5, mu=0.3, K_t=2e3 / 7),
                               walls=region.walls(float(x[:, 1].max()) + 1e-3), dt_fraction=0.1,
                               **kw)
    return sim, region


def test_deposit_reaches_the_kinetic_energy_criterion():
    sim, region = _small_box_sim()
    C = pp.reserve_neighbors(sim)
    frames = []
    res = pp.deposit(sim, ke_tol=1e-3, max_time=0.2, check_every=500, agitate_speed=0.02,
                     agitate_time=2e-3, on_frame=frames.append, progress=False)
    assert res["converged"] and res["ke_ratio"] < 1.0
    P = sim.state.particles
    ke = dj.analysis.kinetic_energy(sim.state) / P.n
    m, d = float(np.mean(np.asarray(P.mass))), float(np.mean(2 * np.asarray(P.radius)))
    assert ke < 1e-3 * m * 9.81 * d
    assert res["steps"] == int(sim.state.step) and len(frames) >= 1
    x, R = np.asarray(P.x), np.asarray(P.radius)
    assert region.contains(x, R - 1e-5)                 # settled inside (tiny wall overlaps)
    assert sim.n_reallocations == 0 and C > 0


def test_compact_validates_and_finds_the_box_geometry():
    # compact() checks its input before running anything: a stand-in for the simulation
    region = pp.Box((0, 0, 0), (6e-3, np.inf, 6e-3))
    x, R = pp.lattice(region, np.full(20, 1e-3))
    P = dj.make_particles(x, R, density=2500.0)
    fake = lambda walls: SimpleNamespace(state=SimpleNamespace(walls=walls, particles=P),
                                         params=SimpleNamespace(species={"mu": np.array([0.3])}))
    with pytest.raises(ValueError, match="lid"):           # an open box has no lid
        pp.compact(fake(region.walls(10e-3)), 0.6, 1.0)
    lid = dj.drivers.drive(dj.plane_walls([[3e-3, 10e-3, 3e-3]], [[0, -1, 0]]), 0,
                           x="fixed", y="fixed", z="fixed")
    sim = fake(region.walls(10e-3) + lid)
    assert pp._geometry(sim, None, None, None) == (5, 0.0, pytest.approx(36e-6))
    assert pp._geometry(sim, 5, 2e-5, -1e-3) == (5, -1e-3, 2e-5)
    with pytest.raises(ValueError, match="lid must index"):
        pp.compact(sim, 0.6, 1.0, lid=0)
    with pytest.raises(ValueError, match="target_phi"):
        pp.compact(sim, 1.2, 1.0)
    with pytest.raises(ValueError, match="load"):
        pp.compact(sim, 0.6, -1.0)
    with pytest.raises(ValueError, match="mu_min"):
        pp.compact(sim, 0.6, 1.0, mu_min=0.5)
    # eq. 3.7 with S h the box volume under the lid
    R = np.full(10, 1e-3)
    assert pp.lid_compacity(2e-3, 0.0, 1e-5, pp.solid_volume(R)) == pytest.approx(
        10 * 4 / 3 * np.pi * 1e-9 / 2e-8)
    assert pp.solid_volume(R, dim=2) == pytest.approx(10 * np.pi * 1e-6)


# --- compaction (slow) ------------------------------------------------------------------


@pytest.mark.slow
def test_prepared_sample_reaches_and_holds_the_target_compacity():
    """Issue acceptance: ~2000 polydisperse grains (table 4.1) compacted to φ = 0.60 ± 0.005
    (eq. 3.7), which the hold with friction restored keeps; the force-driven lid is in
    equilibrium: the grains carry the applied force plus its weight."""
    box = pp.Box((0, 0, 0), (15e-3, np.inf, 15e-3))
    s = pp.prepare_sample(2000, pp.TABLE_4_1, box, 0.60, pressure=5e3, seed=0, ke_tol=1e-3,
                          packing="hexagonal", progress=False,
                          compaction=dict(reduce_time=0.04, hold_time=0.015))
    c = s.compaction
    assert s.deposit["converged"]
    assert c.reached and abs(s.phi_held - 0.60) <= 0.005
    hold = c.phi[c.phase == 2]
    assert len(hold) >= 10 and np.all(np.abs(hold - 0.60) <= 0.005)
    assert np.ptp(hold) < 1e-3
    # fig. 3.10: μ lowered progressively during the compaction, restored for the hold
    mu = c.mu[c.phase == 1]
    assert mu[0] < 0.2 and np.all(np.diff(mu) <= 0) and mu[-1] < 0.1
    np.testing.assert_allclose(np.asarray(s.sim.params.species["mu"]), 0.2)
    # φ from the lid height (eq. 3.7) with S the box section
    W = s.sim.state.walls
    h = float(W.point[c.lid, 1])
    V_s = float(np.sum(4 / 3 * np.pi * np.asarray(s.sim.state.particles.radius) ** 3))
    assert s.phi_held == pytest.approx(V_s / (box.section * h))
    # the lid: force-driven along Y, fixed along X and Z, in equilibrium at the end
    assert W.drivers[c.lid] == ("fixed", "force", "fixed")
    assert c.load == pytest.approx(5e3 * box.section)
    assert c.lid_force == pytest.approx(c.load + c.lid_weight, rel=0.03)
    assert abs(float(W.velocity[c.lid, 1])) < 1e-3
    assert s.sim.n_reallocations == 0


@pytest.mark.slow
def test_prepare_in_a_cylinder_and_in_2d():
    """The container may be a cylinder (S = π R_c²) or a 2D rectangle (S = width, φ = Σ πR²
    / (W h)); a target below the loaded compacity is reached at once (no μ reduction)."""
    cyl = pp.Cylinder(radius=4e-3)
    with pytest.warns(UserWarning, match="already denser"):
        s = pp.prepare_sample(150, pp.uniform(0.8e-3, 1.2e-3), cyl, 0.45, seed=1, ke_tol=1e-2,
                              packing="hexagonal", deposit_time=0.15, progress=False,
                              compaction=dict(hold_time=0.005))
    c = s.compaction
    assert s.sim.state.walls.kinds == ("plane", "cylinder", "plane")
    assert c.reached and not np.any(c.phase == 1)
    x, R = np.asarray(s.sim.state.particles.x), np.asarray(s.sim.state.particles.radius)
    assert cyl.contains(x, R - 2e-5)
    h = float(s.sim.state.walls.point[c.lid, 1])
    assert s.phi_held == pytest.approx(np.sum(4 / 3 * np.pi * R**3) / (np.pi * 4e-3**2 * h))
    assert pp._geometry(s.sim, None, None, None)[2] == pytest.approx(np.pi * 16e-6)
    assert c.lid_force == pytest.approx(c.load + c.lid_weight, rel=0.03)

    rect = pp.Rectangle((0, 0), (20e-3, np.inf))
    s2 = pp.prepare_sample(150, pp.uniform(0.8e-3, 1.2e-3), rect, 0.78, pressure=100.0,
                           K_n=1e5, seed=2, ke_tol=1e-2, deposit_time=0.15, progress=False,
                           compaction=dict(reduce_time=0.05, hold_time=0.005, check_every=100))
    c2 = s2.compaction
    x, R = np.asarray(s2.sim.state.particles.x), np.asarray(s2.sim.state.particles.radius)
    h = float(s2.sim.state.walls.point[c2.lid, 1])
    assert s2.phi_held == pytest.approx(np.sum(np.pi * R**2) / (20e-3 * h))
    assert c2.reached and abs(s2.phi_held - 0.78) < 0.005
    assert c2.lid_force == pytest.approx(c2.load + c2.lid_weight, rel=0.03)
