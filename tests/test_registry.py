"""The law registry (dem_jax/laws/registry.py): every row complete and right, the code that
asks about laws reads the rows, and a law added by one row works end to end."""

import dataclasses
import itertools
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import native
from dem_jax.laws import cohesion, contact, joint
from dem_jax.laws import model as old_model_path
from dem_jax.laws.geometry import pair_geometry
from dem_jax.laws.registry import (COHESION_LAWS, NORMAL_LAWS, SLOTS, TANGENTIAL_LAWS, Law,
                                   register)
from dem_jax.params import PARAMETERS, make_params, pair_params
from dem_jax.simulation import interaction_range
from dem_jax.timestep import critical_time_step, hertz_contact_duration

ROWS = [(slot, name, law) for slot, table in SLOTS.items() for name, law in table.items()]
IDS = [f"{slot}-{name}" for slot, name, _ in ROWS]

# one admissible value per parameter (a joint strong enough to stay intact)
SAMPLE = dict(K_n=1e4, K_unload=3e4, E=1e8, nu=0.3, alpha_n=0.2, mu=0.5, K_t=3e3, p_nh=0.5,
              mu_roll=0.01, K_roll=1e-4, f0=1e-3, D_form=1e-5, D_rupt=3e-5, theta=0.2,
              gamma=0.072, V_b=1e-12, w_adh=0.05, K_jkr=1e6, Psi_n_comp=1e4, Psi_n_trac=5e3,
              Psi_t=2e3, Psi_bend=1e-4, Psi_twist=1e-4, Fn_rupt=1.0, Ft_rupt=1.0,
              Mb_rupt=1e-3, Mtw_rupt=1e-3)

# the kernel's codes (HELPERS "Registry contract"; dem_jax/native/engine.cc attributes)
KERNEL_CODES = {("normal", "linear"): 0, ("normal", "hertz"): 1,
                ("tangential", "coulomb"): 1, ("tangential", "spring_slider"): 2,
                ("cohesion", "uniform"): 1, ("cohesion", "affine"): 2,
                ("cohesion", "capillary"): 3, ("cohesion", "capillary_liquid"): 4}
KERNEL_WIDTH = {"normal": 1, "tangential": 2, "cohesion": 4}  # columns of each slot


def test_sample_covers_every_parameter():
    assert set(SAMPLE) == set(PARAMETERS)


@pytest.mark.parametrize("slot,name,law", ROWS, ids=IDS)
def test_row_complete(slot, name, law):
    assert isinstance(law, Law) and callable(law.fn) and law.doc
    assert law.params and set(law.params) <= set(PARAMETERS), law.params
    assert len(set(law.params)) == len(law.params)
    for dim in (2, 3):
        spec = {} if law.state is None else law.state(dim)
        assert all(isinstance(k, str) and isinstance(v, tuple) for k, v in spec.items())
    assert law.range is None or callable(law.range)
    assert law.dt is None or callable(law.dt)
    if slot == "normal":  # the normal law always bounds the time step
        assert callable(law.dt) and 0 < law.dt_fraction <= 0.1
    else:
        assert law.dt_fraction is None and not law.adhesive and not law.wall_zero
    assert set(law.wall_zero) <= set(law.params)
    if slot in ("cohesion", "joint"):  # grain–grain only (§2.3.5.1)
        assert not law.walls
    assert law.torque == (slot in ("tangential", "rolling", "joint"))
    assert not law.pull_off or slot == "cohesion"


def _geometry(D_n, dim=3, R_i=5e-4, R_j=4e-4):
    n = np.zeros(dim)
    n[0] = 1.0
    dr = jnp.asarray((R_i + R_j + D_n) * n)
    v_i = jnp.asarray(np.r_[-0.01, 0.02, 0.0][:dim])
    w = jnp.zeros(3 if dim == 3 else 1)
    w_i = w.at[-1].set(3.0)
    return pair_geometry(dr, R_i, R_j, v_i, jnp.zeros(dim), w_i, w, 1e-3, 2e-3)


def _call(slot, law, g, p, s, dt=1e-6):
    """The law with its slot's signature; returns (its outputs but the state, new state)."""
    if slot == "normal":
        out = law.fn(g, p, s)
        assert len(out) == (4 if law.adhesive else 3)
        return out[:2] + out[3:], out[2]
    if slot == "cohesion":
        F, s = law.fn(g, p, s)
        return (F,), s
    if slot == "tangential":
        F_t, s = law.fn(g, p, s, jnp.asarray(1.0), dt)
        return (F_t,), s
    if slot == "rolling":
        M_i, M_j, s = law.fn(g, p, s, jnp.asarray(1.0))
        return (M_i, M_j), s
    out, s, intact = law.fn(g, p, s, dt)
    return tuple(out.values()) + (intact,), s


@pytest.mark.parametrize("dim", (2, 3))
@pytest.mark.parametrize("slot,name,law", ROWS, ids=IDS)
def test_state_spec_is_what_the_law_returns(slot, name, law, dim):
    g = _geometry(-1e-6, dim)
    table = {k: jnp.asarray([SAMPLE[k]]) for k in law.params}
    p = pair_params(law.params, table, jnp.asarray(0), jnp.asarray(0))
    spec = {} if law.state is None else law.state(dim)
    s = {k: jnp.zeros(sh) for k, sh in spec.items()}
    if law.orientation:  # the engine adds the quaternions; bond the pair first
        q = jnp.asarray([1.0, 0.0, 0.0, 0.0])
        g = dict(g, q_i=q, q_j=q)
        s = joint.joint_reference(g, q, q)
    if law.liquid or "V" in s:
        s = dict(s, V=jnp.asarray(1e-12), **({"weight": jnp.asarray(1.0)} if law.liquid else {}))
    outs, s_new = _call(slot, law, g, p, s)
    assert set(s_new) == set(spec)
    for k, sh in spec.items():
        assert jnp.shape(s_new[k]) == sh, k
    assert all(np.all(np.isfinite(np.asarray(o))) for o in outs)


# --- interaction range: analytic values ---------------------------------------------------

def _sp(law, **kw):
    return {k: kw.get(k, SAMPLE[k]) for k in law.params}


def test_interaction_range_of_each_law_analytic():
    R_max = 6e-4
    want = {
        "uniform": 3e-5, "affine": 3e-5,  # max(D_form, D_rupt)
        "capillary": 1.1 * 1e-4,  # (1 + θ/2) V_b^{1/3}, θ = 0.2, V_b = 1e-12 m³
        "capillary_liquid": 1.1 * 2e-4,  # bridge_volume 8e-12 m³
        "dmt": 0.0, "jkr": 0.0,
    }
    for name, law in COHESION_LAWS.items():
        laws = dj.InteractionModel("hertz", cohesion=name)
        r = interaction_range(laws, _sp(law), bridge_volume=8e-12, R_max=R_max)
        assert r == pytest.approx(want[name], rel=1e-12), name
    law = COHESION_LAWS["capillary"]  # the same as the law's own rupture distance
    assert interaction_range(dj.InteractionModel(cohesion="capillary"), _sp(law)) == \
        pytest.approx(float(cohesion.capillary_rupture_distance(1e-12, 0.2)), rel=1e-12)
    # simplified JKR: D_rupt of eq. 2.6 at R_eff = R_max/2, from the law's own function
    sp = dict(K_jkr=[1e6, 2e6], w_adh=[0.05, 0.01])
    r = interaction_range(dj.InteractionModel("jkr_simplified"), sp, R_max=R_max)
    assert r == pytest.approx(float(cohesion.jkr_rupture_distance(R_max / 2, 0.05, 1e6)),
                              rel=1e-12)
    assert interaction_range(dj.InteractionModel("linear", joint="delenne"),
                             dict(Psi_n_trac=[5e3, 1e4], Fn_rupt=[1.0, 2.0])) == 2.0 / 5e3
    for name in ("linear", "hertz", "plastic"):  # contact laws: no range
        assert interaction_range(dj.InteractionModel(name, tangential="coulomb",
                                                     rolling="rolling"), SAMPLE) == 0.0
    # several laws: the largest range
    laws = dj.InteractionModel("jkr_simplified", cohesion="uniform", joint="delenne")
    sp = dict(SAMPLE, D_rupt=1e-3)
    assert interaction_range(laws, sp, R_max=R_max) == 1e-3


# --- time-step rules: analytic values -----------------------------------------------------

def _system(laws, sp, n=2, R=5e-4, rho=2500.0):
    P = dj.make_particles(np.c_[np.arange(n) * 3 * R, np.zeros((n, 2))], R, density=rho)
    params = make_params(laws, 1, 0, {k: sp[k] for k in laws.required_params()})
    return params, P


def test_time_step_rules_analytic():
    R, rho = 5e-4, 2500.0
    m = rho * 4 / 3 * np.pi * R**3
    laws = dj.InteractionModel("linear")
    params, P = _system(laws, SAMPLE)
    want = np.pi * np.sqrt(m / 2 / SAMPLE["K_n"])  # eq. 2.54, m_eff = m/2
    assert NORMAL_LAWS["linear"].dt(params, P, 1.0) == pytest.approx(want, rel=1e-12)
    assert critical_time_step(laws, params, P) == pytest.approx(want, rel=1e-12)
    laws = dj.InteractionModel("plastic")  # unloading is the stiffer branch
    params, P = _system(laws, SAMPLE)
    assert critical_time_step(laws, params, P) == pytest.approx(
        np.pi * np.sqrt(m / 2 / SAMPLE["K_unload"]), rel=1e-12)
    laws = dj.InteractionModel("hertz")
    params, P = _system(laws, SAMPLE)
    E_star = SAMPLE["E"] / (2 * (1 - SAMPLE["nu"] ** 2))
    t_H = 2.8683 * ((m / 2) ** 2 / (R / 2 * E_star**2 * 0.5)) ** 0.2  # Johnson §11.4
    assert critical_time_step(laws, params, P, v_max=0.5) == pytest.approx(t_H, rel=1e-4)
    # simplified JKR without adhesion is Hertz-like with E* = 3/4 K_jkr
    laws = dj.InteractionModel("jkr_simplified")
    params, P = _system(laws, dict(SAMPLE, w_adh=0.0))
    assert critical_time_step(laws, params, P, v_max=0.5) == pytest.approx(
        float(hertz_contact_duration(m / 2, R / 2, 0.75 * SAMPLE["K_jkr"], 0.5)), rel=1e-12)
    # solid joints: the smallest of the normal/shear spring and rotational half-periods
    laws = dj.InteractionModel("linear", joint="delenne")
    sp = dict(SAMPLE, K_n=1.0)  # the contact spring far softer than the joint
    params, P = _system(laws, sp)
    I = 2 / 5 * m * R**2
    want = min(np.pi * np.sqrt(m / 2 / SAMPLE["Psi_n_comp"]),
               np.pi * np.sqrt(I / 2 / SAMPLE["Psi_bend"]),
               np.pi * np.sqrt(I / R**2 / 2 / SAMPLE["Psi_t"]))
    assert critical_time_step(laws, params, P) == pytest.approx(want, rel=1e-12)
    # the model's Δt_c is the smallest of its laws' rules
    assert critical_time_step(laws, params, P) == min(
        law.dt(params, P, 1.0) for law in laws.laws() if law.dt)


# --- native coverage ----------------------------------------------------------------------

@pytest.mark.parametrize("slot,name,law", ROWS, ids=IDS)
def test_native_code_is_the_kernels(slot, name, law):
    assert law.native == KERNEL_CODES.get((slot, name))
    if law.native is None:
        return
    assert len(law.native_cols) == KERNEL_WIDTH[slot]
    mixed = {"E_star": ("E", "nu")}  # columns the mixing computes from several parameters
    for c in law.native_cols:
        assert c is None or c in law.params or set(mixed.get(c, (c,))) <= set(law.params), c
    codes = [r.native for r in SLOTS[slot].values() if r.native is not None]
    assert len(codes) == len(set(codes))  # one code per law in its slot


def _old_unsupported(laws):
    """The hand-written coverage the registry replaced (as of the registry change), plus
    capillary_liquid (native with the liquid exchange since)."""
    why = []
    if laws.normal not in ("linear", "hertz"):
        why.append("normal")
    if laws.tangential not in (None, "coulomb", "spring_slider"):
        why.append("tangential")
    why += [s for s in ("rolling", "joint") if getattr(laws, s) is not None]
    if laws.cohesion not in (None, "uniform", "affine", "capillary", "capillary_liquid"):
        why.append("cohesion")
    return why


def _all_models():
    names = {slot: list(t) + ([None] if slot != "normal" else []) for slot, t in SLOTS.items()}
    for combo in itertools.product(*names.values()):
        try:
            yield dj.InteractionModel(**dict(zip(names, combo)))
        except ValueError:  # refused combinations (adhesive normal + pull-off)
            pass


def test_unsupported_agrees_with_registry_for_every_combination():
    walls = types.SimpleNamespace(n=0)
    n = 0
    for laws in _all_models():
        model = types.SimpleNamespace(laws=laws, dim=3, liquid=None, orientation=False)
        why = native.unsupported(model, types.SimpleNamespace(clumps=None, walls=walls))
        slots = [s for s, law in laws.slots().items() if law.native is None]
        assert sorted(slots) == sorted(_old_unsupported(laws)), laws
        if jax.default_backend() == "cpu":
            want = ", ".join(f"{s}={getattr(laws, s)!r}" for s in slots) or None
            assert why == want, laws
        n += 1
    assert n > 400


def test_native_tables_read_the_rows():
    """The kernel's pair-table columns are the rows' native_cols, as before the registry."""
    for laws in _all_models():
        if native.unsupported(types.SimpleNamespace(laws=laws, dim=3, liquid=None,
                                                    orientation=False),
                              types.SimpleNamespace(clumps=None, walls=types.SimpleNamespace(n=0))):
            continue
        old = ["E_star" if (c == "K_n" and laws.normal == "hertz") else c
               for c in ("K_n", "alpha_n", "mu", "K_t")]
        new = list(native._COLS(laws))
        # where the old list named a parameter the laws lack, the table had a zero column
        assert [c if c is not None else o for c, o in zip(new, old)] == old
        assert all(o not in laws.required_params() for c, o in zip(new, old) if c is None)
    assert native._COHESION == {
        None: (0, ()), "uniform": (1, ("f0", "D_form", "D_rupt", None)),
        "affine": (2, ("f0", "D_form", "D_rupt", None)),
        "capillary": (3, ("theta", "gamma", "D_form", "V_b")),
        "capillary_liquid": (4, ("theta", "gamma", "D_form", None))}


# --- adding a law = one function + one row -----------------------------------------------

def toy_pull(g, p, s):
    """Toy cohesion: F_coh = −f0 while D_n ≤ D_form; counts the steps the pair was pulled.
    Pair state: ``pulled`` (number of steps)."""
    on = g["D_n"] <= p["D_form"]
    return jnp.where(on, -p["f0"], 0.0), dict(s, pulled=s["pulled"] + on)


@pytest.fixture
def toy_law(monkeypatch):
    """Registers ``cohesion='toy_pull'`` for one test (the tables are restored after)."""
    monkeypatch.setitem(COHESION_LAWS, "toy_pull", Law(
        toy_pull, ("f0", "D_form"), lambda dim: {"pulled": ()}, "toy constant pull",
        range=lambda sp, V=None, R=None: float(np.max(sp["D_form"])), walls=False))
    yield "toy_pull"


def test_law_added_by_one_row_runs_end_to_end(toy_law):
    R, rho, f0, D_rupt, gap = 5e-4, 2500.0, 1e-4, 2e-4, 1e-4
    m = rho * 4 / 3 * np.pi * R**3
    P = dj.make_particles([[0.0, 0, 0], [2 * R + gap, 0, 0]], R, density=rho)
    laws = dj.InteractionModel("linear", None, cohesion=toy_law)
    sim = dj.Simulation.create(P, laws=laws, species=dict(K_n=1e4, f0=f0, D_form=D_rupt),
                               skin=0.1 * R, gravity=(0.0, 0.0, 0.0))
    assert sim.model.cutoff == pytest.approx(2 * R + D_rupt)  # the row's range
    assert "cohesion='toy_pull'" in native.unsupported(sim.model, sim.state)
    n = 5
    sim.run(n, progress=False)
    t = n * float(sim.params.dt)
    a = f0 / m  # constant pull, exact under velocity Verlet
    v = np.asarray(sim.state.particles.v)
    np.testing.assert_allclose(v[:, 0], [a * t, -a * t], rtol=1e-9)
    x = np.asarray(sim.state.particles.x)[:, 0]
    np.testing.assert_allclose(x, [0.5 * a * t**2, 2 * R + gap - 0.5 * a * t**2], rtol=1e-9,
                               atol=1e-15)
    assert float(np.max(np.asarray(sim.state.pair["pulled"]))) == n


def test_register_refuses_duplicates_and_non_rows(monkeypatch):
    monkeypatch.setitem(SLOTS, "normal", dict(NORMAL_LAWS))  # a copy: the real one untouched
    with pytest.raises(ValueError, match="already registered"):
        register("normal", "linear", NORMAL_LAWS["linear"])
    with pytest.raises(ValueError, match="unknown law slot"):
        register("damping", "x", NORMAL_LAWS["linear"])
    with pytest.raises(TypeError, match="Law row"):
        register("normal", "x", contact.linear)
    register("normal", "linear_copy", dataclasses.replace(NORMAL_LAWS["linear"]))
    assert "linear_copy" in SLOTS["normal"] and "linear_copy" not in NORMAL_LAWS


def test_unknown_law_names_list_the_registered_ones():
    with pytest.raises(ValueError, match="unknown tangential law 'x'.*spring_slider"):
        dj.InteractionModel(tangential="x")
    assert TANGENTIAL_LAWS["spring_slider"] is old_model_path.TANGENTIAL_LAWS["spring_slider"]


def test_float32_run_of_a_registered_law():
    """Default precision: one cohesive float32 scene through the registry's rows."""
    P = dj.make_particles(np.array([[0.0, 0, 0], [1.05e-3, 0, 0]], np.float32), 5e-4,
                          density=2500.0, dtype=jnp.float32)
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", cohesion="uniform"),
                               species=dict(K_n=1e4, alpha_n=0.1, f0=1e-4, D_form=1e-4,
                                            D_rupt=2e-4), skin=5e-5)
    sim.run(3, progress=False)
    assert sim.state.particles.x.dtype == jnp.float32
    assert float(sim.state.particles.v[0, 0]) > 0  # pulled towards the other grain


def test_model_flags_read_the_rows():
    """Default dt fraction, liquid and orientation needs: the rows' flags, equal to the
    hand-written rules they replace."""
    for laws in _all_models():
        assert laws.dt_fraction == (0.02 if laws.normal in ("hertz", "jkr_simplified") else 0.05)
        assert laws.needs_liquid == (laws.cohesion == "capillary_liquid")
        assert laws.needs_orientation == (laws.joint is not None)
        assert laws.has_torque == (laws.tangential is not None or laws.rolling is not None
                                   or laws.joint is not None)
    with pytest.raises(ValueError, match="orientation=True"):
        dj.Model(dj.free((0, 0, 0), (1, 1, 1)), dj.InteractionModel(joint="delenne"), cutoff=1.0)
    with pytest.raises(ValueError, match="liquid model go together"):
        dj.Model(dj.free((0, 0, 0), (1, 1, 1)), dj.InteractionModel(cohesion="capillary_liquid"),
                 cutoff=1.0)
