"""Liquid distribution models (thesis §3.1, DESIGN §6): water content, initial bridges and
bridge density, RAY / RES+ / RES0 / GRAV1 / GRAVn, the conservation invariant at every
step, and liquid surviving neighbour-list rebuilds. Liquid models are JAX-engine physics:
the runs pin ``engine="jax"``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import liquid
from dem_jax.laws import capillary_rupture_distance

SP = dict(K_n=1e3, alpha_n=0.3, mu=0.3, K_t=1e-3, theta=0.0, gamma=0.072, D_form=0.0)
LAWS = dj.InteractionModel("linear", dj.Damping(), tangential="coulomb",
                           cohesion="capillary_liquid")


def test_water_content_volume_roundtrip():
    # eq. 3.10: w = ρ*_ℓ V_ℓ / m_s
    assert liquid.volume_from_water_content(0.02, 0.5) == pytest.approx(1e-5)
    assert liquid.water_content(1e-5, 0.5) == pytest.approx(0.02)
    with pytest.raises(ValueError, match="water content"):
        liquid.volume_from_water_content(-0.1, 1.0)


def test_liquid_model_validation():
    with pytest.raises(ValueError, match="unknown liquid model"):
        dj.Liquid("RAIN")
    with pytest.raises(ValueError, match="V_max"):
        dj.Liquid("GRAVn")
    with pytest.raises(ValueError, match="V_max"):
        dj.Liquid("RES+", V_max=1e-12)
    with pytest.raises(ValueError, match="capillary_liquid"):
        dj.Model(dj.free((0, 0, 0), (1, 1, 1)), laws=LAWS, cutoff=1.0)
    with pytest.raises(ValueError, match="capillary_liquid"):
        dj.Model(dj.free((0, 0, 0), (1, 1, 1)), laws=dj.InteractionModel(cohesion="capillary"),
                 cutoff=1.0, liquid=dj.Liquid())
    x = np.array([[0.0, 0, 0], [1e-3, 0, 0]])
    P = dj.make_particles(x, 5e-4, density=2500.0)
    with pytest.raises(ValueError, match="liquid_volume"):
        dj.Simulation.create(P, LAWS, SP, liquid=dj.Liquid())
    with pytest.raises(ValueError, match="bridge_density"):
        dj.Simulation.create(P, LAWS, SP, liquid=dj.Liquid(), liquid_volume=1e-12,
                             bridge_density=1.5)


def lattice(n=(6, 6, 6), spacing=1.0e-3, jitter=4e-5, seed=0, rmin=0.42e-3, rmax=0.5e-3):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * spacing + rng.normal(0, jitter, g.shape)
    R = rng.uniform(rmin, rmax, len(x))
    return x, R


def pairs_and_gaps(state):
    N = state.particles.n
    idx = np.asarray(state.nbrs.idx)
    x, R = np.asarray(state.particles.x), np.asarray(state.particles.radius)
    ok = idx[0] < N
    i, j = idx[0][ok], idx[1][ok]
    D = np.linalg.norm(x[i] - x[j], axis=1) - R[i] - R[j]
    return ok, i, j, D, R


@pytest.mark.slow
def test_initial_distribution_volumes_and_eligibility():
    x, R = lattice()
    P = dj.make_particles(x, R, density=2500.0)
    sim = dj.Simulation.create(P, LAWS, SP, gravity=(0, 0, 0), liquid=dj.Liquid("RES+"),
                               water_content=0.01)
    st = sim.state
    ok, i, j, D, R = pairs_and_gaps(st)
    b = np.asarray(st.pair["bonded"])[ok] > 0
    V = np.asarray(st.pair["V"])[ok]
    assert b.sum() > 100
    assert np.sum(V[b]) == pytest.approx(sim.liquid_volume, rel=1e-12)  # eq. 3.1
    ind = R[i] * R[j] * (R[i] + R[j])
    np.testing.assert_allclose(V[b] / ind[b], sim.liquid_volume / ind[b].sum(), rtol=1e-10)  # 3.3
    # every bridge is within its rupture distance; the first pair left out would not be
    D_r = np.asarray(capillary_rupture_distance(V[b], 0.0))
    assert np.all(D[b] < D_r)
    assert np.all(D[D <= 0] <= 0) and np.all(b[D <= 0])  # contacts always carry a bridge
    out = ~b
    k = np.argmin(D[out] / np.cbrt(ind[out]))
    V_next = ind[out][k] / (ind[b].sum() + ind[out][k]) * sim.liquid_volume
    assert D[out][k] >= float(capillary_rupture_distance(V_next, 0.0))
    np.testing.assert_allclose(float(liquid.total(st)), sim.liquid_volume, rtol=1e-12)


@pytest.mark.slow
def test_bridge_density_is_homogeneous_and_reproducible():
    x, R = lattice(n=(10, 10, 6), jitter=2e-5)
    P = dj.make_particles(x, R, density=2500.0)
    mk = lambda p, seed: dj.Simulation.create(P, LAWS, SP, gravity=(0, 0, 0),
                                              liquid=dj.Liquid("RES+"), water_content=0.01,
                                              bridge_density=p, seed=seed).state
    full, half, half2, other = mk(1.0, 0), mk(0.5, 0), mk(0.5, 0), mk(0.5, 7)
    bf = np.asarray(full.pair["bonded"]) > 0
    bh = np.asarray(half.pair["bonded"]) > 0
    n_full = bf.sum()
    assert abs(bh.sum() - 0.5 * n_full) <= 2
    assert np.all(bh <= bf)  # a subset of the eligible pairs
    np.testing.assert_array_equal(bh, np.asarray(half2.pair["bonded"]) > 0)
    assert np.any(bh != (np.asarray(other.pair["bonded"]) > 0))
    # homogeneity: the fraction kept is 1/2 in each octant of the sample (±0.06)
    idx = np.asarray(full.nbrs.idx)
    mid = 0.5 * (x[np.minimum(idx[0], len(x) - 1)] + x[np.minimum(idx[1], len(x) - 1)])
    c = mid.mean(0)
    for octant in range(8):
        sel = bf.copy()
        for a in range(3):
            side = (mid[:, a] > c[a]) if (octant >> a) & 1 else (mid[:, a] <= c[a])
            sel &= side
        assert sel.sum() > 40
        assert abs(bh[sel].sum() / sel.sum() - 0.5) < 0.06
    # all the liquid still goes into the (fewer) bridges
    assert float(jnp.sum(half.pair["V"])) == pytest.approx(float(jnp.sum(full.pair["V"])), rel=1e-12)


def two_grains(model, R1=5e-4, R2=3e-4, V=1e-12, **kw):
    x = np.array([[0.0, 0.0, 0.0], [R1 + R2 - 1e-7, 0.0, 0.0]])
    P = dj.make_particles(x, radius=[R1, R2], density=2500.0, blocked=True,
                          velocity=[[0, 0, 0], [0.1, 0, 0]])
    return dj.Simulation.create(P, LAWS, SP, dt=1e-6, gravity=(0, 0, 0),
                                liquid=dj.Liquid(model, **kw), liquid_volume=V, engine="jax")


def set_velocity(sim, v):
    P = sim.state.particles
    sim.state = dataclasses.replace(sim.state, particles=dataclasses.replace(
        P, v=P.v.at[1, 0].set(v)))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["RES+", "RES0"])
def test_rupture_splits_onto_reserves_and_reformation(model):
    R1, R2, V = 5e-4, 3e-4, 1e-12
    sim = two_grains(model, R1, R2, V)
    assert float(jnp.sum(sim.state.pair["bonded"])) == 1
    # both runs record every 100 steps: one compiled chunk (steps_per_frame is static)
    sim.run(2000, every=100, progress=False)  # gap 0.2 mm > D_rupt = 0.1 mm: the bridge broke
    assert float(jnp.sum(sim.state.pair["bonded"])) == 0
    res = np.asarray(sim.state.liquid["reserve"])
    np.testing.assert_allclose(res, [V * R1 / (R1 + R2), V * R2 / (R1 + R2)], rtol=1e-12)  # 3.4
    set_velocity(sim, -0.1)
    sim.run(2100, every=100, progress=False)  # back into contact
    bonded = float(jnp.sum(sim.state.pair["bonded"]))
    if model == "RES+":  # re-formed with the summed reserves, which are emptied
        assert bonded == 1
        assert float(jnp.sum(sim.state.pair["V"])) == pytest.approx(V, rel=1e-12)
        np.testing.assert_array_equal(np.asarray(sim.state.liquid["reserve"]), 0.0)
    else:  # RES0 never re-forms
        assert bonded == 0
        np.testing.assert_allclose(np.asarray(sim.state.liquid["reserve"]), res, rtol=0)
    assert float(liquid.total(sim.state)) == pytest.approx(V, rel=1e-12)


def stack(R, touching, wet, model, V, **kw):
    """Grains on a vertical (Y) line, all blocked; the top one pulled up at 0.1 m/s.
    ``touching[k]``: grains k and k+1 in contact (else 0.3 mm apart)."""
    y = [0.0]
    for k in range(len(R) - 1):
        y.append(y[-1] + R[k] + R[k + 1] + (-1e-7 if touching[k] else 3e-4))
    x = np.zeros((len(R), 3))
    x[:, 1] = y
    v = np.zeros_like(x)
    v[-1, 1] = 0.1
    P = dj.make_particles(x, radius=R, density=2500.0, blocked=True, velocity=v)
    return dj.Simulation.create(P, LAWS, SP, dt=1e-6, gravity=(0, 0, 0), wet=wet,
                                liquid=dj.Liquid(model, **kw), liquid_volume=V, engine="jax")


def bridge_volumes(sim):
    """{(i, j): V} of the bonded pairs."""
    idx = np.asarray(sim.state.nbrs.idx)
    b = np.asarray(sim.state.pair["bonded"]) > 0
    V = np.asarray(sim.state.pair["V"])
    return {(int(idx[0, k]), int(idx[1, k])): float(V[k]) for k in np.nonzero(b)[0]}


@pytest.mark.slow
def test_grav1_sends_shares_to_the_link_below():
    # C (0) at the bottom, B (1) on it (dry contact: C is not wet), A (2) bridged to B
    R = [4e-4, 5e-4, 3e-4]
    V = 1e-12
    sim = stack(R, [True, True], wet=[False, True, True], model="GRAV1", V=V)
    assert bridge_volumes(sim) == {(1, 2): pytest.approx(V, rel=1e-12)}
    sim.run(2000, progress=False)  # A leaves, the A–B bridge breaks
    share_B = V * R[1] / (R[1] + R[2])
    # B's share flowed down to the B–C contact, which became a bridge; A keeps its share
    assert bridge_volumes(sim) == {(0, 1): pytest.approx(share_B, rel=1e-12)}
    res = np.asarray(sim.state.liquid["reserve"])
    np.testing.assert_allclose(res, [0.0, 0.0, V - share_B], rtol=1e-12, atol=1e-30)
    assert float(liquid.total(sim.state)) == pytest.approx(V, rel=1e-12)


@pytest.mark.slow
def test_gravn_cascades_the_excess_and_discards_the_rest():
    # D (0) – C (1) dry contact, C – B (2) and B – A (3) bridges; A pulled up
    R = [5e-4, 5e-4, 5e-4, 5e-4]
    V = 3e-12
    V_max = 1.2e-12
    sim = stack(R, [True, True, True], wet=[False, True, True, True], model="GRAVn", V=V,
                V_max=V_max)
    # equal radii: each bridge takes V/2 = 1.5e-12 > V_max, the cascade acts at once
    sim.run(1, every=1, progress=False)  # every=1 in both runs: one compiled chunk
    vb = bridge_volumes(sim)
    assert max(vb.values()) <= V_max * (1 + 1e-12)
    assert float(liquid.total(sim.state)) == pytest.approx(V, rel=1e-12)
    sim.run(2000, every=1, progress=False)
    vb = bridge_volumes(sim)
    assert (2, 3) not in vb and all(v <= V_max * (1 + 1e-12) for v in vb.values())
    assert vb[(1, 2)] == pytest.approx(V_max, rel=1e-12)  # refilled to the maximum
    assert vb[(0, 1)] == pytest.approx(V_max, rel=1e-12)  # the dry contact got the cascade
    disc = float(sim.state.liquid["discarded"])
    assert disc > 0
    total = sum(vb.values()) + float(jnp.sum(sim.state.liquid["reserve"])) + disc
    assert total == pytest.approx(V, rel=1e-12)


@pytest.mark.slow
def test_ray_redistributes_everything_to_present_bridges():
    R = [5e-4, 4e-4, 3e-4]
    V = 2e-12
    sim = stack(R, [True, True], wet=[True, True, True], model="RAY", V=V, every=50)
    vb = bridge_volumes(sim)
    ind = lambda a, b: R[a] * R[b] * (R[a] + R[b])
    assert vb[(0, 1)] / vb[(1, 2)] == pytest.approx(ind(0, 1) / ind(1, 2), rel=1e-12)
    sim.run(2000, progress=False)  # the top bridge broke; redistributions every 50 steps
    assert bridge_volumes(sim) == {(0, 1): pytest.approx(V, rel=1e-12)}
    np.testing.assert_array_equal(np.asarray(sim.state.liquid["reserve"]), 0.0)


def shear_sim(model, n_regen=None, steps=None, **kw):
    """A wet bed sheared between a fixed rough base and a rough top layer moving along the
    periodic X axis (both layers are blocked grains)."""
    x, R = lattice(n=(6, 6, 3), jitter=3e-5, seed=3, rmin=0.45e-3, rmax=0.5e-3)
    y = x[:, 1]
    base, top = y < 1e-3, y > 5e-3
    v = np.zeros_like(x)
    v[top, 0] = 0.3
    P = dj.make_particles(x, R, density=2500.0, blocked=base | top, velocity=v)
    space = dj.mono_periodic((0, -2e-3, -1e-3), (6e-3, 8e-3, 4e-3), axis=0)
    walls = dj.plane_walls([[0, 0, 0], [0, 0, 3e-3]], [[0, 0, 1], [0, 0, -1]])
    return dj.Simulation.create(P, LAWS, SP, walls=walls, space=space, n_regen=n_regen,
                                liquid=dj.Liquid(model, **kw), water_content=0.01,
                                engine="jax")


SHEAR_FIELDS = ("liquid_total", "pair_bonded", "pair_V", "reserve")


@pytest.mark.slow
@pytest.mark.parametrize("model, kw", [("RAY", {}), ("RES+", {}), ("RES0", {}), ("GRAV1", {}),
                                       ("GRAVn", {"V_max": 4e-12})])
def test_liquid_conserved_at_every_step_under_shear(model, kw):
    sim = shear_sim(model, **kw)
    V = sim.liquid_volume
    r = sim.run(1000, every=5, fields=SHEAR_FIELDS, progress=False)
    np.testing.assert_allclose(r["liquid_total"], V, rtol=1e-12)
    nb = (r["pair_bonded"] > 0).sum(1)
    assert nb.min() < nb[0]  # bridges broke during the shear
    assert sim.state.n_rebuilds > 5
    if model == "RES0":
        assert np.all(np.diff(nb) <= 0)  # never re-forms
    if model == "RES+":
        # some bridge re-formed from the reserves
        res = r["reserve"].sum(1)
        up = np.nonzero(np.diff(nb) > 0)[0]
        assert len(up) and np.any(np.diff(res)[up] < 0)
    if model == "GRAVn":
        assert np.all(np.where(r["pair_bonded"] > 0, r["pair_V"], 0.0) <= kw["V_max"] * (1 + 1e-12))
        assert float(sim.state.liquid["discarded"]) >= 0


@pytest.mark.slow
def test_liquid_state_independent_of_rebuild_frequency():
    a = shear_sim("RES+")
    b = shear_sim("RES+", n_regen=1)
    # a records as test_liquid_conserved_at_every_step_under_shear[RES+] does: its compiled
    # chunk serves (the same model, frame length and fields)
    a.run(600, every=5, fields=SHEAR_FIELDS, progress=False)
    b.run(600, progress=False)
    assert b.state.n_rebuilds == 600 and a.state.n_rebuilds < 200
    np.testing.assert_allclose(a.state.particles.x, b.state.particles.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.state.liquid["reserve"], b.state.liquid["reserve"], atol=1e-24)
    assert float(liquid.total(a.state)) == pytest.approx(float(liquid.total(b.state)), rel=1e-12)


def test_bridge_leaving_the_list_keeps_its_liquid():
    R1, R2, V = 5e-4, 3e-4, 1e-12
    sim = two_grains("RES+", R1, R2, V)
    st = sim.state
    # teleport grain 1 far away and rebuild: the bridge is no longer a candidate pair
    x = st.particles.x.at[1, 0].set(5e-3)
    from dem_jax import neighbor
    nb = neighbor.allocate(sim.model, x)
    rel = liquid.released_by_drop(st.nbrs.idx, nb.idx, st.pair, st.particles.radius, 2)
    np.testing.assert_allclose(rel, [V * R1 / (R1 + R2), V * R2 / (R1 + R2)], rtol=1e-12)


def hanging(n_pairs=3):
    """Free grains hanging from blocked grains by capillary bridges, under gravity."""
    x, R, bl = [], [], []
    for k in range(n_pairs):
        r_top, r_bot = 5e-4, 4e-4 + 2e-5 * k
        x += [[3e-3 * k, 2e-3, 0.0], [3e-3 * k, 2e-3 - r_top - r_bot + 2e-7, 0.0]]
        R += [r_top, r_bot]
        bl += [True, False]
    P = dj.make_particles(np.array(x), R, density=2500.0, blocked=bl)
    return dj.Simulation.create(P, LAWS, SP, dt=2e-6, liquid=dj.Liquid("RES+"),
                                liquid_volume=3e-12, bridge_density=0.5,
                                bridge_temperature=0.2, engine="jax")


@pytest.mark.slow
def test_grad_of_wet_rollout_wrt_bridge_density_gamma_theta_Kn():
    sim = hanging()
    model, params, state0 = sim.model, sim.params, sim.state
    w = np.asarray(state0.pair["weight"])
    assert np.all((w[w > 0] > 0.05) & (w[w > 0] < 0.95))  # relaxed selection is active

    def f(p, gamma, theta, K_n):
        st = liquid.distribute(model, state0, 3e-12, bridge_density=p, temperature=0.2)
        sp = dict(params.species, gamma=jnp.full((1,), gamma), theta=jnp.full((1,), theta),
                  K_n=jnp.full((1,), K_n))
        prm = dataclasses.replace(params, species=sp)
        st = dj.refresh_accelerations(model, prm, st)
        final, _ = dj.rollout(model, prm, st, 4, 100)
        # displacement of the hanging grains [µm]; no contact/bridge event in the run, so
        # the map is smooth and a larger FD step (less round-off) is safe
        return jnp.sum(final.particles.x[1::2, 1] - state0.particles.x[1::2, 1]) * 1e6

    from _gradcheck import assert_grad_matches_fd
    assert_grad_matches_fd(f, (0.5, 0.072, 0.1, 1e3), rel=1e-4)


def test_hard_selection_is_the_zero_temperature_limit():
    sim = hanging()
    st_hard = liquid.distribute(sim.model, sim.state, 3e-12, bridge_density=0.5)
    st_cold = liquid.distribute(sim.model, sim.state, 3e-12, bridge_density=0.5,
                                temperature=1e-4)
    np.testing.assert_array_equal(np.asarray(st_hard.pair["bonded"]),
                                  np.asarray(st_cold.pair["bonded"]))
    np.testing.assert_allclose(st_hard.pair["V"], st_cold.pair["V"], rtol=1e-9, atol=1e-30)
    for st in (st_hard, st_cold):
        assert float(liquid.total(st)) == pytest.approx(3e-12, rel=1e-12)
