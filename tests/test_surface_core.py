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


def test_per_pair_hdf5_output_stops_cleanly_when_the_list_outgrows_it(tmp_path):
    """Item 10, HDF5: a frame wider than the file's per-pair field is refused before the
    state advances; the frames written so far stay in the file and match the state."""
    import h5py
    sim = _converging_cloud()
    with pytest.raises(ValueError, match="neighbour list grew"):
        sim.run(2000, every=10, fields=("t", "pair_idx"), progress=False, frames_per_chunk=20,
                output=tmp_path / "pairs.h5")
    with h5py.File(tmp_path / "pairs.h5") as f:
        t = f["frames/t"][: f.attrs["n_frames"]]
    assert len(t) > 0 and float(sim.state.t) == pytest.approx(float(t[-1]))
