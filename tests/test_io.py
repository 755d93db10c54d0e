"""Tests for dem_jax/io.py (loaded from its file so a broken package __init__ does not matter)."""

import importlib.util
import os
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

IO_PATH = Path(__file__).resolve().parent.parent / "dem_jax" / "io.py"
_spec = importlib.util.spec_from_file_location("dem_jax_io_standalone", IO_PATH)
dio = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dio)


def test_trajectory_round_trip(tmp_path):
    path = tmp_path / "traj.h5"
    rng = np.random.default_rng(0)
    frames = [{"x": rng.random((5, 3)), "t": np.float64(0.1 * k), "id": np.arange(5, dtype=np.int32)}
              for k in range(4)]
    attrs = {"dt": 1e-4, "name": "box", "box": np.array([1.0, 2.0]), "cfg": {"a": 1}, "none": None}
    static = {"radius": np.full(5, 0.01), "species": jnp.zeros(5, dtype=jnp.int32)}
    with dio.TrajectoryWriter(path, attrs=attrs, static=static) as w:
        for fr in frames:
            w.append({k: jnp.asarray(v) if k == "x" else v for k, v in fr.items()})
    out = dio.read_trajectory(path)
    assert out["attrs"]["n_frames"] == 4
    assert out["attrs"]["dt"] == 1e-4 and out["attrs"]["name"] == "box"
    assert out["attrs"]["cfg"] == str({"a": 1}) and out["attrs"]["none"] == "None"
    np.testing.assert_array_equal(out["attrs"]["box"], [1.0, 2.0])
    np.testing.assert_array_equal(out["static"]["radius"], static["radius"])
    assert out["static"]["species"].dtype == np.int32
    assert out["frames"]["x"].shape == (4, 5, 3)
    np.testing.assert_allclose(out["frames"]["x"], np.stack([f["x"] for f in frames]), rtol=1e-6)
    np.testing.assert_array_equal(out["frames"]["t"], [0.0, 0.1, 0.2, 0.30000000000000004])
    assert out["frames"]["id"].dtype == np.int32


def test_trajectory_shape_and_key_errors(tmp_path):
    with dio.TrajectoryWriter(tmp_path / "t.h5") as w:
        w.append({"x": np.zeros((3, 2))})
        with pytest.raises(ValueError, match="'x'"):
            w.append({"x": np.zeros((4, 2))})
        with pytest.raises(ValueError, match="v"):
            w.append({"x": np.zeros((3, 2)), "v": np.zeros(3)})
        w.append({"x": np.ones((3, 2))})
    out = dio.read_trajectory(tmp_path / "t.h5")
    assert out["frames"]["x"].shape == (2, 3, 2)


def test_trajectory_readable_after_kill(tmp_path):
    path = tmp_path / "killed.h5"
    code = textwrap.dedent(f"""
        import importlib.util, os
        import numpy as np
        spec = importlib.util.spec_from_file_location("dem_jax_io_standalone", {str(IO_PATH)!r})
        dio = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(dio)
        w = dio.TrajectoryWriter({str(path)!r}, attrs={{"dt": 0.5}}, static={{"r": np.ones(4)}})
        for k in range(3):
            w.append({{"x": np.full((4, 2), float(k)), "step": np.int64(k)}})
        os._exit(1)
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=120)
    assert res.returncode == 1, res.stderr.decode()
    with h5py.File(path, "r") as f:
        assert f.attrs["n_frames"] == 3
    out = dio.read_trajectory(path)
    assert out["frames"]["x"].shape == (3, 4, 2)
    np.testing.assert_array_equal(out["frames"]["x"][:, 0, 0], [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(out["frames"]["step"], [0, 1, 2])
    np.testing.assert_array_equal(out["static"]["r"], np.ones(4))


def _tree():
    rng = np.random.default_rng(1)
    return {
        "pos": jnp.asarray(rng.random((4, 3)), dtype=jnp.float64),
        "nested": {"a": jnp.asarray(rng.random(5), dtype=jnp.float32),
                   "pair": (jnp.arange(6, dtype=jnp.int32).reshape(2, 3),
                            jnp.array([True, False, True]))},
        "scalar": jnp.float32(np.pi),
        "skip": None,
    }


def test_pytree_round_trip_bit_identical(tmp_path):
    with jax.enable_x64(True):
        tree = _tree()
        path = tmp_path / "ckpt.h5"
        dio.save_pytree(path, tree)
        dio.save_pytree(path, tree)  # overwrite atomically
        assert [p.name for p in tmp_path.iterdir()] == ["ckpt.h5"]
        like = jax.tree_util.tree_map(jnp.zeros_like, tree)
        out = dio.load_pytree(path, like)
        assert jax.tree_util.tree_structure(out) == jax.tree_util.tree_structure(tree)
        for a, b in zip(jax.tree_util.tree_leaves(tree), jax.tree_util.tree_leaves(out)):
            assert isinstance(b, jax.Array)
            assert a.dtype == b.dtype and a.shape == b.shape
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


def test_pytree_structure_mismatch(tmp_path):
    with jax.enable_x64(True):
        tree = _tree()
        path = tmp_path / "ckpt.h5"
        dio.save_pytree(path, tree)
        bad = dict(tree)
        bad["extra"] = jnp.zeros(2)
        with pytest.raises(ValueError, match="structure mismatch"):
            dio.load_pytree(path, bad)
        bad2 = dict(tree, nested={"a": tree["nested"]["a"], "pair": [1, 2]})
        with pytest.raises(ValueError, match="structure mismatch"):
            dio.load_pytree(path, bad2)


@pytest.mark.parametrize("dim", [2, 3])
def test_vtu_series(tmp_path, dim):
    n_frames, n = 3, 7
    rng = np.random.default_rng(2)
    pos = jnp.asarray(rng.random((n_frames, n, dim)), dtype=jnp.float32)
    pd = {"speed": rng.random((n_frames, n)), "vel": rng.random((n_frames, n, dim)),
          "species": np.zeros((n_frames, n), dtype=np.int32)}
    pvd = dio.write_vtu_series(tmp_path / "out", "part", pos, np.full(n, 0.01), pd,
                               times=[0.0, 0.5, 1.0])
    assert pvd == str(tmp_path / "out" / "part.pvd")
    root = ET.parse(pvd).getroot()
    sets = root.findall("./Collection/DataSet")
    assert [d.get("file") for d in sets] == [f"part_{k:05d}.vtu" for k in range(n_frames)]
    assert [float(d.get("timestep")) for d in sets] == [0.0, 0.5, 1.0]
    for k in range(n_frames):
        assert (tmp_path / "out" / f"part_{k:05d}.vtu").is_file()
    raw = (tmp_path / "out" / "part_00001.vtu").read_bytes()
    header = raw.split(b"<AppendedData")[0].decode()
    assert re.search(rf'NumberOfPoints="{n}"', header)
    names = re.findall(r'Name="([^"]+)"', header)
    assert {"radius", "speed", "vel", "species"} <= set(names)
    assert re.search(r'Name="vel"[^>]*NumberOfComponents="3"|NumberOfComponents="3"[^>]*Name="vel"',
                     header)


def test_write_vtu_single(tmp_path):
    fname = dio.write_vtu(tmp_path / "one", np.zeros((4, 2)), 0.02, {"v": np.ones((4, 2))})
    assert fname.endswith("one.vtu") and os.path.isfile(fname)
    header = Path(fname).read_bytes().split(b"<AppendedData")[0].decode()
    assert 'NumberOfPoints="4"' in header
    with pytest.raises(ValueError):
        dio.write_vtu(tmp_path / "bad", np.zeros((4, 4)), 0.02)


@pytest.mark.slow  # two fresh processes import JAX and compile a scene
def test_checkpoint_reloads_in_a_new_process(tmp_path):
    # the treedef holds jax-md closures printed with process-specific addresses: the
    # structure is checked by leaf paths and shapes, so another process can resume
    import subprocess
    import sys
    script = tmp_path / "ck.py"
    script.write_text(f'''
import sys, numpy as np, jax
jax.config.update("jax_enable_x64", True)
import dem_jax as dj
x = np.array([[0.0, 1e-3, 0.0], [1.2e-3, 1e-3, 0.0], [0.6e-3, 2.2e-3, 0.0]])
P = dj.make_particles(x, 5e-4, density=2500.0)
sim = dj.Simulation.create(P, dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider"),
    dict(K_n=1e3, alpha_n=0.2, mu=0.3, K_t=300.0), walls=dj.box_walls([-2e-3, 0, -2e-3], [3e-3, 5e-3, 2e-3]))
d = {str(tmp_path)!r}
if sys.argv[1] == "save":
    sim.run(100, progress=False); sim.save(d + "/ck.h5"); sim.run(100, progress=False)
    np.save(d + "/x.npy", np.asarray(sim.state.particles.x))
else:
    sim.load(d + "/ck.h5"); sim.run(100, progress=False)
    assert np.array_equal(np.asarray(sim.state.particles.x), np.load(d + "/x.npy"))
''')
    for mode in ("save", "load"):
        r = subprocess.run([sys.executable, str(script), mode], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
