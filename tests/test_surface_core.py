"""User surface and robustness (issue 12 items 1, 2, 5, 6, 7, 10, 11): the public workflows
in the default float32, restarts in a new process, set-up validation, no silently ignored
or coerced input, errors that name the argument, per-pair output across list growth."""

import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import prepare as pp

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_child(code, timeout=600):
    """Run ``code`` in a new Python process in the library's default precision (float32:
    no x64), from the repository root; returns its stdout (fails on a non-zero exit)."""
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
               JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


# --- 1. float32 ---------------------------------------------------------------------------


def test_lid_and_box_geometry_are_found_on_float32_walls():
    """Item 1: NumPy 2 compares np.float32(-1) < -1 + 1e-9 in float32 (False), so the lid of
    a float32 scene was refused ('lid must index a plane wall of normal -Y')."""
    from types import SimpleNamespace
    region = pp.Box((0, 0, 0), (6e-3, np.inf, 6e-3))
    lid = dj.plane_walls([[3e-3, 10e-3, 3e-3]], [[0, -1, 0]], dtype=jnp.float32)
    walls = dj.box_walls((0, 0, 0), (6e-3, 10e-3, 6e-3), dtype=jnp.float32)
    assert walls.normal.dtype == jnp.float32
    sim = SimpleNamespace(state=SimpleNamespace(walls=walls + lid))
    assert pp._geometry(sim, None, None, None) == (5, 0.0, pytest.approx(36e-6))
    assert pp._geometry(sim, 5, None, None)[0] == 5
    cyl = dj.plane_walls([[0, 0, 0]], [[0, 1, 0]], dtype=jnp.float32) + dj.cylinder_wall(
        (0, 0, 0), (0, 1, 0), 4e-3, dtype=jnp.float32) + lid
    sim = SimpleNamespace(state=SimpleNamespace(walls=cyl))
    assert pp._geometry(sim, None, None, None)[2] == pytest.approx(np.pi * 16e-6, rel=1e-6)


@pytest.mark.slow
def test_readme_prepare_sample_runs_in_default_float32():
    """Item 1: the README's prepare_sample snippet (reduced size) in a process without x64."""
    out = run_child("""
        import numpy as np
        from dem_jax import prepare as pp
        box = pp.Box(lo=(0, 0, 0), hi=(4e-3, float("inf"), 4e-3))
        s = pp.prepare_sample(20, pp.TABLE_4_1, box, target_phi=0.55, pressure=5e3,
                              packing="hexagonal", ke_tol=1e-2, deposit_time=0.02,
                              progress=False, compaction=dict(hold_time=0.002, max_time=0.01))
        s.sim.run(100, progress=False)
        print(s.sim.state.particles.x.dtype, s.phi_held, s.compaction.lid)
    """)
    dtype, phi, lid = out.split()
    assert dtype == "float32" and 0.2 < float(phi) < 0.8 and lid == "5"


# --- 10. per-pair output across a list re-allocation --------------------------------------


def _converging_cloud(n_side=4, speed=200.0):
    """n_side³ grains on a sparse lattice (gaps 0.3 d) moving towards the centre: no pair at
    first, then many, so the neighbour list is re-allocated during the run."""
    d = 1e-3
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * 1.3 * d
    P = dj.make_particles(x, 0.5 * d, density=2500.0, velocity=-(x - x.mean(0)) * speed)
    return dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                                species=dict(K_n=1e4, alpha_n=0.5), gravity=(0, 0, 0))


def test_per_pair_frames_survive_a_list_reallocation_during_run():
    """Item 10: the chunks before and after the growth had capacities 64 and 324, and
    np.concatenate in Simulation.run raised after the simulation had advanced."""
    sim = _converging_cloud()
    N, C0 = sim.state.particles.n, sim.state.nbrs.idx.shape[1]
    r = sim.run(2000, every=10, fields=("t", "pair_idx", "pair_F_n", "pair_force"),
                progress=False, frames_per_chunk=20)  # 10 chunks, as a long run
    C = sim.state.nbrs.idx.shape[1]
    assert sim.n_reallocations >= 1 and C > C0
    assert r["pair_idx"].shape == (200, 2, C) and r["pair_F_n"].shape == (200, C)
    assert r["pair_force"].shape == (200, C, 3)
    # the frames of the small list are padded with empty slots (index N, zero force)
    assert np.all(r["pair_idx"][0, :, C0:] == N) and np.all(r["pair_F_n"][0, C0:] == 0)
    np.testing.assert_array_equal(r["pair_idx"][-1], np.asarray(sim.state.nbrs.idx))
    assert (r["pair_F_n"] > 0).any()  # the contacts were recorded


def test_per_pair_hdf5_output_grows_with_the_list(tmp_path):
    """Item 10, HDF5: the per-pair datasets widen when the list is re-allocated during the
    run; earlier frames are padded with empty slots (index N, 0); the file holds every frame
    the run returns."""
    import h5py
    sim = _converging_cloud()
    N, C0 = sim.state.particles.n, sim.state.nbrs.idx.shape[1]
    r = sim.run(2000, every=10, fields=("t", "pair_idx", "pair_F_n"), progress=False,
                frames_per_chunk=20, output=tmp_path / "pairs.h5")
    C = sim.state.nbrs.idx.shape[1]
    assert sim.n_reallocations >= 1 and C > C0
    with h5py.File(tmp_path / "pairs.h5") as f:
        n = f.attrs["n_frames"]
        idx, F_n = f["frames/pair_idx"][:n], f["frames/pair_F_n"][:n]
        assert f["frames/pair_idx"].attrs["fill"] == N
    assert n == 200 and idx.shape == (200, 2, C)
    np.testing.assert_array_equal(idx, r["pair_idx"])
    np.testing.assert_array_equal(F_n, r["pair_F_n"])
    assert np.all(idx[0, :, C0:] == N) and np.all(F_n[0, C0:] == 0)


# --- 2. restart after the list has grown --------------------------------------------------

_CLOUD = """
import sys, numpy as np, dem_jax as dj
def cloud(K_n=1e4):
    d = 1e-3
    g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = (g + 0.5) * 1.3 * d
    P = dj.make_particles(x, 0.5 * d, density=2500.0, velocity=-(x - x.mean(0)) * 200.0)
    return dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                                species=dict(K_n=K_n, alpha_n=0.5), gravity=(0, 0, 0),
                                dt=1e-6)
"""


@pytest.mark.slow
def test_checkpoint_restarts_in_a_new_process_after_the_list_has_grown(tmp_path):
    """Item 2: loading into a freshly created identical Simulation raised 'pytree structure
    mismatch: nbrs.idx (2, 324) vs (2, 64)' once the deposit had grown the list. Both
    processes run in the default float32; the resumed run is bit-identical."""
    ck, ref = tmp_path / "ck.h5", tmp_path / "ref.npy"
    run_child(_CLOUD + f"""
sim = cloud()
sim.run(1000, progress=False)
assert sim.n_reallocations >= 1, sim.n_reallocations
sim.save({str(ck)!r})
sim.run(300, progress=False)
np.save({str(ref)!r}, np.asarray(sim.state.particles.x))
""")
    out = run_child(_CLOUD + f"""
import warnings
sim = cloud()
C0 = sim.state.nbrs.idx.shape[1]
with warnings.catch_warnings():
    warnings.simplefilter("error")      # same parameters: no warning
    sim.load({str(ck)!r})
sim.run(300, progress=False)
x = np.asarray(sim.state.particles.x)
print(C0, sim.state.nbrs.idx.shape[1], x.dtype, np.array_equal(x, np.load({str(ref)!r})))
""")
    C0, C, dtype, same = out.split()
    assert int(C) > int(C0) and dtype == "float32" and same == "True"


def test_load_says_when_the_checkpoint_replaces_the_parameters(tmp_path):
    """Item 2: sim.load replaced K_n = 1e4 given to create by the checkpoint's 5e4 silently."""
    ns = {}
    exec(_CLOUD, ns)
    a = ns["cloud"](K_n=5e4)
    a.save(tmp_path / "ck.h5")
    b = ns["cloud"](K_n=1e4)
    with pytest.warns(UserWarning, match=r"K_n: \[10000.0\] -> \[50000.0\]"):
        b.load(tmp_path / "ck.h5")
    assert float(b.params.species["K_n"][0]) == 5e4
    c = ns["cloud"](K_n=1e4).load(tmp_path / "ck.h5", params=False)
    assert float(c.params.species["K_n"][0]) == 1e4
    with pytest.raises(FileExistsError, match="overwrite=True"):
        a.save(tmp_path / "ck.h5", overwrite=False)


# --- 5. set-up validation -----------------------------------------------------------------

LAWS = dj.InteractionModel("linear", dj.Damping())
SPECIES = dict(K_n=1e4, alpha_n=0.3)
BOX = dict(lo=(-3e-3, 0.0, -3e-3), hi=(3e-3, 6e-3, 3e-3))


def _grains(x, R=5e-4, **kw):
    return dj.make_particles(np.asarray(x, float), R, density=2500.0, **kw)


@pytest.mark.parametrize("x, match", [
    ([[0, 1e-3, 0], [0, -2e-3, 0]], r"particles \[1\] lie behind wall 2"),        # below the floor
    ([[0, 1e-3, 0], [5e-3, 1e-3, 0]], r"particles \[1\] lie behind wall 1"),       # beyond x = hi
    ([[0, 1e-3, 0], [0.4e-3, 1e-3, 0]], r"overlaps beyond max_overlap.*\(0, 1\)"),  # 60 % of R
])
def test_create_refuses_grains_outside_their_walls_or_overlapping(x, match):
    """Item 5: these passed create and stopped ~10 s later with an IntegrityError that
    blamed dt and named no particle."""
    with pytest.raises(ValueError, match=match):
        dj.Simulation.create(_grains(x), LAWS, SPECIES, walls=dj.box_walls(**BOX))


def test_create_checks_the_domain_and_box_bounds_and_can_skip_the_overlap_check():
    with pytest.raises(ValueError, match=r"particles \[1\] lie outside the domain"):
        dj.Simulation.create(_grains([[0, 1e-3, 0], [0, 9e-3, 0]]), LAWS, SPECIES,
                             space=dj.free((-3e-3, -1e-3, -3e-3), (3e-3, 5e-3, 3e-3)))
    with pytest.raises(ValueError, match="lo < hi"):                     # an inverted box
        dj.box_walls((0, 6e-3, 0), (6e-3, 0, 6e-3))
    with pytest.raises(ValueError, match="2 .2D. or 3 .3D. entries"):    # 2D / 3D corners
        dj.box_walls((0, 0), (1, 1, 1))
    # a cylinder container: a grain outside it is named with the wall
    cyl = dj.cylinder_wall((0, 0, 0), (0, 1, 0), 2e-3)
    with pytest.raises(ValueError, match=r"particles \[1\] lie behind wall 0 \(kind 'cylinder'"):
        dj.Simulation.create(_grains([[0, 1e-3, 0], [3e-3, 1e-3, 0]]), LAWS, SPECIES, walls=cyl)
    sim = dj.Simulation.create(_grains([[0, 1e-3, 0], [0.4e-3, 1e-3, 0]]), LAWS, SPECIES,
                               max_overlap=None)
    assert sim.state.particles.n == 2


# --- 6. silently ignored or coerced input -------------------------------------------------


def test_unused_parameters_warn_or_raise():
    """Item 6: mu and K_t with no tangential law gave a frictionless run without a word."""
    P = _grains([[0, 1e-3, 0]])
    with pytest.warns(UserWarning, match=r"species\['mu'\], species\['K_t'\] not used"):
        dj.Simulation.create(P, LAWS, dict(SPECIES, mu=0.5, K_t=1e3))
    with pytest.raises(ValueError, match=r"species\['f0'\] not used"):
        dj.Simulation.create(P, LAWS, dict(SPECIES, f0=1e-3), unused="raise")
    with pytest.warns(UserWarning, match=r"walls\['mu'\] not used"):
        dj.Simulation.create(P, LAWS, SPECIES, walls=dj.box_walls(**BOX),
                             wall_params=dict(mu=0.3))


def test_non_integers_and_out_of_range_inputs_raise():
    """Item 6: species 0.7 became 0, run(100.7) ran 100 steps, w = 1.5 was accepted."""
    with pytest.raises(ValueError, match=r"species must hold integer indices.*particles \[1\]"):
        _grains([[0, 1e-3, 0], [0, 3e-3, 0]], species=[0, 0.7])
    sim = dj.Simulation.create(_grains([[0, 1e-3, 0]]), LAWS, SPECIES)
    for bad in (100.7, "100", None):
        with pytest.raises(ValueError, match="n_steps must be an integer"):
            sim.run(bad, progress=False)
    with pytest.raises(ValueError, match="every must be an integer"):
        sim.run(100, every=2.5, progress=False)
    assert float(sim.state.t) == 0.0
    with pytest.raises(ValueError, match=r"water content w must be a fraction in \[0, 1\)"):
        dj.liquid.volume_from_water_content(1.5, 1.0)


def test_existing_output_files_need_overwrite(tmp_path):
    """Item 6: run(output=...), vtu= and save() replaced existing files silently."""
    sim = dj.Simulation.create(_grains([[0, 1e-3, 0]]), LAWS, SPECIES)
    sim.run(10, fields=("t", "x"), output=tmp_path / "a.h5", progress=False)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        sim.run(10, fields=("t", "x"), output=tmp_path / "a.h5", progress=False)
    assert float(sim.state.t) == pytest.approx(10 * float(sim.params.dt))  # nothing ran
    sim.run(10, fields=("t", "x"), output=tmp_path / "a.h5", progress=False, overwrite=True)
    sim.run(10, fields=("t", "x"), vtu=(str(tmp_path), "v"), progress=False)
    with pytest.raises(FileExistsError):
        sim.run(10, fields=("t", "x"), vtu=(str(tmp_path), "v"), progress=False)
    sim.save(tmp_path / "ck.h5")
    with pytest.raises(FileExistsError):
        sim.save(tmp_path / "ck.h5")
    sim.save(tmp_path / "ck.h5", overwrite=True)


# --- 7. errors that name the argument -----------------------------------------------------


def test_obscure_errors_name_the_argument():
    P = _grains([[0, 1e-3, 0], [0, 3e-3, 0]])
    # negative V_b: was "TypeError: '>' not supported ... 'complex'" (list range first)
    cap = dj.InteractionModel("linear", dj.Damping(), cohesion="capillary")
    with pytest.raises(ValueError, match=r"species\['V_b'\] must be in"):
        dj.Simulation.create(P, cap, dict(SPECIES, theta=0.0, gamma=0.07, D_form=0.0, V_b=-1e-12))
    with pytest.raises(TypeError, match="laws must be a dj.InteractionModel"):  # AttributeError
        dj.Simulation.create(P, "linear", SPECIES)
    with pytest.raises(ValueError, match=r"radius must be a scalar or have shape \(2,\)"):
        _grains([[0, 1e-3, 0], [0, 3e-3, 0]], R=[5e-4, 5e-4, 5e-4])
    liq = dj.InteractionModel("linear", dj.Damping(), cohesion="capillary_liquid")
    with pytest.raises(ValueError, match=r"wet must be a boolean mask of shape \(2,\)"):
        dj.Simulation.create(P, liq, dict(SPECIES, theta=0.0, gamma=0.07, D_form=0.0),
                             liquid=dj.Liquid("RES+"), water_content=0.01, wet=[True] * 3)


def test_float32_grains_with_x64_enabled_run_on_the_jax_engine():
    """Item 7: float64 walls (x64 on) with float32 grains gave a scan-carry TypeError."""
    P = dj.make_particles([[0, 0.6e-3, 0], [0, 2e-3, 0]], 5e-4, density=2500.0,
                          dtype=jnp.float32)
    sim = dj.Simulation.create(P, LAWS, SPECIES, walls=dj.box_walls(**BOX), engine="jax")
    assert sim.state.walls.point.dtype == jnp.float32
    sim.run(100, progress=False)
    assert sim.state.particles.x.dtype == jnp.float32


# --- 11. progress of a deposit ended by its criterion -------------------------------------


def test_deposit_progress_bar_finishes_when_the_criterion_ends_the_run(capsys):
    """Item 11: the bar stopped at 34 % when the kinetic-energy criterion ended the deposit."""
    P = _grains([[0, 5e-4, 0]])
    sim = dj.Simulation.create(P, LAWS, dict(K_n=1e3, alpha_n=0.5), walls=dj.box_walls(**BOX))
    res = pp.deposit(sim, ke_tol=1e-2, max_time=0.1, min_time=1e-3, check_every=200)
    assert res["converged"] and res["steps"] < 0.1 / float(sim.params.dt) / 2
    err = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "100%" in err and "converged" in err
