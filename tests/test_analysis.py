"""Analysis measures (thesis §3.2.4, eqs. 3.9, 3.21; Appendix B figs. 6, 11, 12): classes of
interactions z^{c+}, z^{c−}, z^−, liquid coordination Z_L, cohesion index η, force PDFs.
The measures read a state; the one run (a wet pair) pins ``engine="jax"``."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import analysis as an

R = 5e-4
WET = dict(K_n=1e4, alpha_n=0.1, theta=0.0, gamma=0.072, D_form=0.0, V_b=1e-12)

# a chain along X: gap of each consecutive pair, then the hand-set force and bridge
# (bonded, V); non-consecutive grains are far beyond the list range
CHAIN = [  # (D_n [m], F_n [N], bonded, V [m³])     class
    (-1e-6, 3.0, 1.0, 1e-12),                     # c+ (wet compressive contact)
    (-2e-6, -1.0, 1.0, 1e-12),                    # c− (tensile contact)
    (1e-5, -0.5, 1.0, 1e-12),                     # −  (tensile bridge across a gap)
    (2e-5, 0.0, 0.0, 0.0),                        # none (listed, no force, no bridge)
    (-1e-6, 1.0, 1.0, 0.0),                       # c+ (bonded but dry: not a bridge)
]


def chain_state(space=None):
    x = np.zeros((len(CHAIN) + 1, 3))
    for k, (D, *_) in enumerate(CHAIN):
        x[k + 1, 0] = x[k, 0] + 2 * R + D
    P = dj.make_particles(x, radius=R, density=2500.0)
    laws = dj.InteractionModel("linear", dj.Damping(), cohesion="capillary")
    sim = dj.Simulation.create(P, laws=laws, species=WET, dt=1e-6, gravity=(0, 0, 0),
                               space=space)
    idx = np.asarray(sim.state.nbrs.idx)
    N = P.n
    # padding columns get absurd values: they must be ignored
    F, b, V = np.full(idx.shape[1], 99.0), np.ones(idx.shape[1]), np.ones(idx.shape[1])
    seen = set()
    for c in range(idx.shape[1]):
        i, j = sorted(idx[:, c])
        if i >= N:
            continue
        assert j == i + 1, "only consecutive grains may be listed"
        seen.add(i)
        _, F[c], b[c], V[c] = CHAIN[i]
    assert seen == set(range(len(CHAIN)))
    st = sim.state
    st = dataclasses.replace(st, pair_out=dict(st.pair_out, F_n=jnp.asarray(F)),
                             pair=dict(st.pair, bonded=jnp.asarray(b), V=jnp.asarray(V)))
    return sim, st


def test_interaction_classes_counts_are_exact():
    _, st = chain_state()
    c = an.interaction_classes(st)
    np.testing.assert_array_equal(c.c_plus, [1, 1, 0, 0, 1, 1])
    np.testing.assert_array_equal(c.c_minus, [0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(c.minus, [0, 0, 1, 1, 0, 0])
    assert (c.z_c_plus, c.z_c_minus, c.z_minus) == (4 / 6, 2 / 6, 2 / 6)
    assert c.z == pytest.approx(8 / 6)
    assert c.z_c_plus == c.c_plus.mean()


def test_liquid_coordination_is_exact():
    _, st = chain_state()
    assert an.liquid_coordination(st) == 2 * 3 / 6  # bonded with liquid: 3 bridges
    dry = dataclasses.replace(st, pair={})
    assert an.liquid_coordination(dry) == 0.0


def test_cohesion_index_is_exact():
    _, st = chain_state()
    # ⟨|F^−|⟩ = (1 + 0.5)/2 = 0.75, ⟨F^+⟩ = (3 + 1)/2 = 2
    assert an.cohesion_index(st) == 0.375
    F = np.asarray(st.pair_out["F_n"])
    only_pos = dataclasses.replace(st, pair_out=dict(st.pair_out, F_n=jnp.abs(jnp.asarray(F))))
    assert an.cohesion_index(only_pos) == 0.0
    only_neg = dataclasses.replace(st, pair_out=dict(st.pair_out, F_n=-jnp.abs(jnp.asarray(F))))
    assert an.cohesion_index(only_neg) == np.inf


def test_force_pdf_normalisation():
    _, st = chain_state()
    pdf = an.force_pdf(st, bins=np.linspace(0.0, 2.0, 5))
    assert pdf["tensile"].count == 2 and not pdf["tensile"].density.any()  # out of the edges
    comp = pdf["compressive"]
    assert comp.count == 2 and comp.mean == 2.0
    np.testing.assert_allclose(comp.centres, [0.25, 0.75, 1.25, 1.75])
    np.testing.assert_array_equal(comp.density, [0.0, 1.0, 0.0, 1.0])  # f = 0.5, 1.5
    pdf = an.force_pdf(st, bins=7)
    for k, cls in pdf.items():
        assert np.sum(cls.density * np.diff(cls.edges)) == pytest.approx(1.0, rel=1e-14)
    ten = pdf["tensile"]
    assert ten.count == 2 and ten.mean == 0.75
    assert ten.edges[0] == pytest.approx(-4 / 3) and ten.edges[-1] == pytest.approx(-2 / 3)
    raw = an.force_pdf(st, bins=3, normalize=None)["compressive"]
    assert raw.edges[0] == 1.0 and raw.edges[-1] == 3.0
    fig12 = an.force_pdf(st, bins=3, normalize="compressive")["tensile"]
    assert fig12.edges[0] == pytest.approx(-0.5) and fig12.edges[-1] == pytest.approx(-0.25)
    with pytest.raises(ValueError, match="normalize"):
        an.force_pdf(st, normalize="median")
    empty = dataclasses.replace(st, pair_out=dict(st.pair_out, F_n=jnp.zeros_like(
        st.pair_out["F_n"])))
    assert an.force_pdf(empty)["tensile"].count == 0


def test_interaction_classes_use_the_periodic_image():
    # two grains touching through the periodic X boundary
    L = 10 * R
    x = np.array([[R - 1e-6, 0.0, 0.0], [L - R, 0.0, 0.0]])  # image gap −1e-6
    P = dj.make_particles(x, radius=R, density=2500.0)
    space = dj.mono_periodic((0, -5 * R, -5 * R), (L, 5 * R, 5 * R), axis=0)
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                               species=dict(K_n=1e4, alpha_n=0.1), dt=1e-6, gravity=(0, 0, 0),
                               space=space)
    st = sim.state
    assert float(jnp.max(st.pair_out["F_n"])) == pytest.approx(1e4 * 1e-6, rel=1e-6)
    c = an.interaction_classes(st, sim.model)
    assert (c.z_c_plus, c.z_c_minus, c.z_minus) == (1.0, 0.0, 0.0)
    assert an.interaction_classes(st).z_c_plus == 0.0  # without the model: no image


def test_liquid_coordination_of_a_wet_run():
    # a chain of 4 touching grains (3 bridges form at contact, D_form = 0) and, 50 µm away
    # (inside the list range, D_rupt ≈ 0.1 mm), a touching pair: 4 bridges; the gap pair
    # between the groups never touched, so it carries no bridge
    x = [[k * (2 * R - 1e-6), 0.0, 0.0] for k in range(4)]
    x0 = x[-1][0] + 2 * R + 5e-5
    x += [[x0, 0.0, 0.0], [x0 + 2 * R - 1e-6, 0.0, 0.0]]
    P = dj.make_particles(np.array(x), radius=R, density=2500.0)
    laws = dj.InteractionModel("linear", dj.Damping(), cohesion="capillary")
    sim = dj.Simulation.create(P, laws=laws, species=WET, dt=1e-6, gravity=(0, 0, 0),
                               engine="jax")
    sim.run(300, every=300, fields=("t",), progress=False)
    st = sim.state
    idx = np.asarray(st.nbrs.idx)
    valid = idx[0] < P.n
    bonded = np.asarray(st.pair["bonded"])[valid] > 0
    pairs = {tuple(sorted(p)) for p in idx[:, valid].T}
    assert (3, 4) in pairs and bonded.sum() == 4
    assert an.liquid_coordination(st) == 2 * bonded.sum() / P.n == 8 / 6
    # the bridges are the only attraction, so every bonded pair is in one class (its
    # contact may have opened: z^− > 0 is allowed) and the dry gap pair is in none
    c = an.interaction_classes(st)
    assert c.z == pytest.approx(8 / 6)
    eta = an.cohesion_index(st)
    assert eta > 0 and (eta == np.inf) == (c.z_c_plus == 0)  # F_n > 0 only in contacts
