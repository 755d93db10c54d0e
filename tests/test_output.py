"""Output files a user opens (issue 12, item 9): the ParaView series (grains with their
fields, walls as surfaces, the contact-force network as lines), written frame by frame so
that a killed run leaves a readable series, and a self-describing HDF5 trajectory (one float
dtype, units on every dataset, species, ω, model and parameters).

The VTU files are read back with a small reader of the XML + raw appended data that pyevtk
writes, so that the test checks what ParaView gets, not what the writer meant to write.
"""

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

import dem_jax as dj

ROOT = Path(__file__).resolve().parent.parent
_TYPES = {"Float64": np.float64, "Float32": np.float32, "Int32": np.int32, "Int64": np.int64,
          "UInt8": np.uint8, "UInt64": np.uint64}


def read_vtu(path):
    """{"n_points", "n_cells", "points" (P, 3), "connectivity", "offsets", "types",
    "point": {name: array}, "cell": {name: array}} of a .vtu file (pyevtk raw appended data,
    or an inline ascii file without data)."""
    raw = Path(path).read_bytes()
    head, sep, tail = raw.partition(b"<AppendedData")
    xml_head = head.decode() + ("</VTKFile>" if sep else "")
    root = ET.fromstring(xml_head)
    piece = root.find("./UnstructuredGrid/Piece")
    data = tail[tail.index(b"_") + 1:] if sep else b""

    def array(el):
        n_comp = int(el.get("NumberOfComponents", "1"))
        dt = _TYPES[el.get("type")]
        if el.get("format") == "appended":
            off = int(el.get("offset"))
            nbytes = int(np.frombuffer(data[off:off + 8], np.uint64)[0])
            a = np.frombuffer(data[off + 8:off + 8 + nbytes], dt)
        else:
            a = np.array((el.text or "").split(), dt)
        return a.reshape(-1, n_comp) if n_comp > 1 else a

    out = {"n_points": int(piece.get("NumberOfPoints")), "n_cells": int(piece.get("NumberOfCells"))}
    pts = piece.find("./Points/DataArray")
    out["points"] = array(pts).reshape(-1, 3)
    cells = {el.get("Name"): array(el) for el in piece.findall("./Cells/DataArray")}
    out.update(connectivity=cells.get("connectivity"), offsets=cells.get("offsets"),
               types=cells.get("types"))
    out["point"] = {el.get("Name"): array(el) for el in piece.findall("./PointData/DataArray")}
    out["cell"] = {el.get("Name"): array(el) for el in piece.findall("./CellData/DataArray")}
    return out


def read_pvd(path):
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.findall("./Collection/DataSet")]


def _scene(dtype=np.float64, n_side=3):
    d = 1e-3
    g = np.stack(np.meshgrid(*[np.arange(n_side)] * 3, indexing="ij"), -1).reshape(-1, 3)
    x = ((g + 0.5) * 0.98 * d).astype(dtype)  # touching neighbours from the start
    P = dj.make_particles(x, radius=np.asarray(0.5 * d, dtype), density=2500.0)
    hi = n_side * 0.98 * d
    walls = (dj.box_walls(lo=(0, 0, 0), hi=(hi, 10 * d, hi), dtype=dtype)
             + dj.cylinder_wall([hi / 2, 0, hi / 2], [0, 1, 0], 0.9 * hi, dtype=dtype))
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    return dj.Simulation.create(
        P, laws=laws, species=dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=2857.0), walls=walls,
        dt=1e-6)


@pytest.fixture(scope="module")
def run_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    sim = _scene()
    # no "x" among the recorded fields: the series must be written anyway
    traj = sim.run(1200, every=400, fields=("t", "wall_force"), output=out / "run.h5",
                   vtu=(out, "run"), progress=False)
    return out, sim, traj


def test_series_lists_every_frame_and_is_written_without_x(run_files):
    out, sim, traj = run_files
    assert traj.keys() == {"t", "wall_force"}
    for suffix in ("", "_walls", "_contacts"):
        rows = read_pvd(out / f"run{suffix}.pvd")
        assert [f for _, f in rows] == [f"run{suffix}_{k:05d}.vtu" for k in range(3)]
        np.testing.assert_allclose([t for t, _ in rows], traj["t"], rtol=1e-12)
        assert all((out / f).is_file() for _, f in rows)


def test_grain_fields(run_files):
    out, sim, _ = run_files
    g = read_vtu(out / "run_00002.vtu")
    P = sim.state.particles
    N = P.n
    assert g["n_points"] == N
    assert {"radius", "v", "omega", "species", "force", "coordination"} <= set(g["point"])
    np.testing.assert_allclose(g["points"], np.asarray(P.x), rtol=1e-12)
    np.testing.assert_allclose(g["point"]["v"], np.asarray(P.v), rtol=1e-12)
    np.testing.assert_allclose(g["point"]["omega"], np.asarray(P.w), rtol=1e-12)
    np.testing.assert_array_equal(g["point"]["species"], np.asarray(P.species))
    # coordination = the touching grain-grain contacts of each grain (dj.analysis)
    c = dj.analysis.contacts(sim.state)
    z = np.bincount(c.ravel(), minlength=N)
    assert z.sum() > 0
    np.testing.assert_array_equal(g["point"]["coordination"], z)
    # contact forces: grain-grain ones cancel, so their sum is minus the force on the walls
    F = g["point"]["force"]
    np.testing.assert_allclose(F.sum(0), -np.asarray(sim.state.wall_force).sum(0),
                               rtol=1e-6, atol=1e-9 * np.abs(F).max())


def test_walls_are_surfaces(run_files):
    out, sim, _ = run_files
    w = read_vtu(out / "run_walls_00002.vtu")
    W = sim.state.walls
    owner = w["cell"]["wall"].astype(int)
    assert set(owner) == set(range(W.n))  # every wall drawn
    counts = np.diff(np.concatenate([[0], w["offsets"]]))
    pts = w["points"]
    lo, hi = np.array(sim.model.space.lo), np.array(sim.model.space.hi)
    start = 0
    for k, m in zip(owner, counts):
        cell = pts[w["connectivity"][start:start + m]]
        start += m
        p, n = np.asarray(W.point[k]), np.asarray(W.normal[k])
        if W.kinds[k] == "plane":
            assert m == 4
            np.testing.assert_allclose((cell - p) @ n, 0.0, atol=1e-12)  # on the plane
            # the quad covers the domain's projection
            t = np.eye(3)[np.argsort(np.abs(n))[:2]]
            for e in t:
                assert (cell @ e).min() <= lo @ e + 1e-12 and (cell @ e).max() >= hi @ e - 1e-12
        else:  # the cylinder's surface: every vertex at its radius from the axis
            rel = cell - p
            rho = np.linalg.norm(rel - np.outer(rel @ n, n), axis=1)
            np.testing.assert_allclose(rho, float(W.size[k][0]), rtol=1e-12)
    np.testing.assert_allclose(w["cell"]["force"], np.asarray(sim.state.wall_force)[owner],
                               rtol=1e-12)
    assert (owner == W.n - 1).sum() == 48  # cylinder: 48 facets round the axis


def test_contact_network_lines(run_files):
    out, sim, _ = run_files
    c = read_vtu(out / "run_contacts_00002.vtu")
    assert set(c["types"]) == {3}  # VTK_LINE
    st = sim.state
    idx = np.asarray(st.nbrs.idx)
    N = st.particles.n
    Fn = np.asarray(st.pair_out["F_n"])
    x, R = np.asarray(st.particles.x), np.asarray(st.particles.radius)
    ok = idx[0] < N
    D = np.linalg.norm(x[idx[0][ok]] - x[idx[1][ok]], axis=1) - R[idx[0][ok]] - R[idx[1][ok]]
    active = (D < 0) | (Fn[ok] != 0)
    assert c["n_cells"] == active.sum() > 0
    np.testing.assert_allclose(np.sort(c["cell"]["F_n"]), np.sort(Fn[ok][active]), rtol=1e-12)
    seg = c["points"].reshape(-1, 2, 3)
    i, j = c["cell"]["i"].astype(int), c["cell"]["j"].astype(int)
    np.testing.assert_allclose(seg[:, 0], x[i], rtol=1e-12)
    np.testing.assert_allclose(seg[:, 1], x[j], rtol=1e-12)
    assert (c["cell"]["F_n"] > 0).any() and np.all(c["cell"]["F_t"] >= 0)


def _walk(f):
    out = {}
    f.visititems(lambda name, obj: out.__setitem__(name, obj) if isinstance(obj, h5py.Dataset)
                 else None)
    return out


def test_hdf5_is_self_describing(run_files):
    out, sim, _ = run_files
    with h5py.File(out / "run.h5", "r") as f:
        ds = _walk(f)
        assert f.attrs["format"] == "dem_jax trajectory" and f.attrs["format_version"] >= 2
        assert f.attrs["n_frames"] == 3 and "linear" in str(f.attrs["laws"])
        # the tangential law's explicit-step number (spring_slider: omega dt)
        assert f.attrs["tangential_S"] == pytest.approx(sim.tangential_stability()[0]["S"])
        floats = {n: d.dtype for n, d in ds.items() if d.dtype.kind == "f"}
        assert len(set(floats.values())) == 1, floats
        missing = [n for n, d in ds.items() if "units" not in d.attrs]
        assert not missing, missing
        units = {n: d.attrs["units"] for n, d in ds.items()}
        assert units["static/radius"] == "m" and units["static/mass"] == "kg"
        assert units["frames/t"] == "s" and units["frames/wall_force"] == "N"
        assert units["params/species/K_n"] == "N/m" and units["params/dt"] == "s"
        np.testing.assert_array_equal(f["static/species"][()], np.asarray(sim.state.particles.species))
        np.testing.assert_allclose(f["params/species/K_n"][()], 1e4)
    tr = dj.io.read_trajectory(out / "run.h5")
    assert tr["units"]["frames/wall_force"] == "N" and "K_n" in tr["params"]["species"]


def test_deposit_scene_records_omega_and_one_dtype(tmp_path):
    r = dj.scenes.deposit.deposit(n=20, out=tmp_path, max_time=0.004, check_every=1000,
                                  progress=False)
    with h5py.File(r["h5"], "r") as f:
        ds = _walk(f)
        assert {"frames/w", "frames/x", "static/species", "static/radius"} <= set(ds)
        assert len({d.dtype for d in ds.values() if d.dtype.kind == "f"}) == 1
        assert all("units" in d.attrs for d in ds.values())
    rows = read_pvd(r["pvd"])
    assert len(rows) == r["steps"] // 1000 >= 1
    assert "omega" in read_vtu(tmp_path / rows[-1][1])["point"]
    assert (tmp_path / "deposit_walls.pvd").exists() and (tmp_path / "deposit_contacts.pvd").exists()


def test_wall_surfaces_2d_and_shear_box():
    walls = (dj.plane_walls([[0.0, 0.0]], [[0.0, 1.0]]) + dj.segments([[0.1, 0.2]], [[0.3, 0.2]])
             + dj.cylinder_wall([0.5, 0.0], [0.0, 1.0], 0.2))
    P, cells, owner = dj.io.wall_surfaces(walls.kinds, walls.point, walls.normal, walls.edge,
                                          walls.size, lo=(0, 0), hi=(1, 1))
    assert all(len(c) == 2 for c in cells)
    plane = P[list(cells[0])]
    np.testing.assert_allclose(plane[:, 1], 0.0)
    assert plane[:, 0].min() <= 0 and plane[:, 0].max() >= 1  # spans the domain
    np.testing.assert_allclose(P[list(cells[1])][:, :2], [[0.1, 0.2], [0.3, 0.2]])
    cyl = np.concatenate([P[list(c)] for c, o in zip(cells, owner) if o == 2])
    np.testing.assert_allclose(np.abs(cyl[:, 0] - 0.5), 0.2)  # the channel's two sides
    box = dj.shear_box_half([0, 0, 0], 0.1, height=0.05, up=True, plate_radius=0.2)
    P, cells, owner = dj.io.wall_surfaces(box.kinds, box.point, box.normal, box.edge, box.size,
                                          lo=(-1, -1, -1), hi=(1, 1, 1), n_theta=16)
    rho = np.linalg.norm(P[:, [0, 2]], axis=1)
    # inner cylinder (ρ = 0.1, 0 ≤ y ≤ 0.05), outer face (0.2), plate and top annuli
    assert rho.min() == pytest.approx(0.1) and rho.max() == pytest.approx(0.2)
    assert P[:, 1].min() == pytest.approx(0.0) and P[:, 1].max() == pytest.approx(0.05)
    assert len(cells) == 4 * 16


def test_empty_network_is_a_valid_file(tmp_path):
    w = dj.io.VtuSeriesWriter(tmp_path, "dil")
    x = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    w.write(0.0, x, 0.1, pairs=dict(idx=np.array([[0], [1]]), F_n=np.zeros(1),
                                     force=np.zeros((1, 3))))
    c = read_vtu(tmp_path / "dil_contacts_00000.vtu")
    assert c["n_cells"] == 0 and "F_n" in c["cell"]
    assert read_vtu(tmp_path / "dil_00000.vtu")["point"]["coordination"].tolist() == [0, 0]


KILLED_RUN = """
import numpy as np, dem_jax as dj
d = 1e-3
g = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
P = dj.make_particles((g + 0.5) * 0.98 * d, radius=0.5 * d, density=2500.0)
laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
sim = dj.Simulation.create(P, laws=laws, species=dict(K_n=1e4, alpha_n=0.2, mu=0.5, K_t=2857.0),
                           walls=dj.box_walls(lo=(0, 0, 0), hi=(2.94 * d, 10 * d, 2.94 * d)),
                           dt=1e-6)
assert str(sim.state.particles.x.dtype) == "float32"
sim.run(10_000_000, every=200, fields=("t", "x", "w"), output="run.h5", vtu=(".", "run"),
        progress=False, frames_per_chunk=1)
"""


def test_killed_run_leaves_readable_series_and_hdf5(tmp_path):
    """Default float32, killed (SIGKILL) after a few frames: the .pvd lists the frames
    written so far, each readable, and the HDF5 opens with as many complete frames."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("JAX_ENABLE_X64", None)
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(KILLED_RUN)], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pvd = tmp_path / "run.pvd"
    try:
        deadline = time.time() + 600
        while time.time() < deadline and proc.poll() is None:
            if pvd.exists() and len(read_pvd(pvd)) >= 3:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    rows = read_pvd(pvd)
    assert len(rows) >= 3
    for _, f in rows:
        g = read_vtu(tmp_path / f)
        assert g["n_points"] == 27 and "omega" in g["point"]
    assert not list(tmp_path.glob("*.tmp"))
    with h5py.File(tmp_path / "run.h5", "r") as f:
        n = int(f.attrs["n_frames"])
        assert n >= len(rows)  # each frame goes to the HDF5 file before its VTU files
        assert f["frames/x"].dtype == np.float32 and f["static/radius"].dtype == np.float32
        assert f["frames/x"].attrs["units"] == "m" and f["frames/w"].attrs["units"] == "rad/s"
        x = f["frames/x"][:n]
    assert np.all(np.isfinite(x))


def test_2d_series(tmp_path):
    d = 1e-3
    g = np.stack(np.meshgrid(np.arange(4), np.arange(3), indexing="ij"), -1).reshape(-1, 2)
    P = dj.make_particles((g + 0.5) * 0.99 * d, radius=0.5 * d, density=2500.0)
    walls = dj.plane_walls([[0, 0]], [[0, 1]]) + dj.polyline([[-1e-3, 5e-3], [-1e-3, 0], [5e-3, 0]])
    sim = dj.Simulation.create(P, laws=dj.InteractionModel("linear", dj.Damping()),
                               species=dict(K_n=1e4, alpha_n=0.2), walls=walls, dt=1e-6)
    sim.run(400, every=200, fields=("t",), vtu=(tmp_path, "r"), progress=False)
    g = read_vtu(tmp_path / "r_00001.vtu")
    assert g["point"]["omega"].shape == (12,)  # rotation about Z: a scalar field
    np.testing.assert_allclose(g["point"]["omega"], np.asarray(sim.state.particles.w)[:, 0])
    np.testing.assert_array_equal(g["points"][:, 2], 0.0)
    w = read_vtu(tmp_path / "r_walls_00001.vtu")
    assert set(w["types"]) == {3} and w["n_cells"] == 3  # the plane and two segments
    np.testing.assert_array_equal(w["cell"]["wall"], [0, 1, 2])
    c = read_vtu(tmp_path / "r_contacts_00001.vtu")
    assert c["n_cells"] == int((g["point"]["coordination"]).sum() // 2) > 0
