"""Input/output: HDF5 trajectories, pytree checkpoints and ParaView (VTU/PVD) export.

All quantities are stored as given; the library convention is SI units
(positions and radii in m, velocities in m/s, times in s).
"""

from __future__ import annotations

import os
import tempfile
import warnings

import h5py
import jax
import jax.numpy as jnp
import numpy as np
from pyevtk.hl import pointsToVTK
from pyevtk.vtk import VtkGroup

__all__ = [
    "TrajectoryWriter",
    "read_trajectory",
    "save_pytree",
    "load_pytree",
    "write_vtu",
    "write_vtu_series",
]


def _to_numpy(x) -> np.ndarray:
    """Return a host numpy array for a JAX array, numpy array or scalar."""
    return np.asarray(jax.device_get(x))


def _set_attr(attrs: h5py.AttributeManager, key: str, value) -> None:
    """Store `value` as an HDF5 attribute, falling back to ``str(value)``."""
    try:
        if value is None or isinstance(value, dict):
            raise TypeError
        attrs[key] = _to_numpy(value) if isinstance(value, jax.Array) else value
    except (TypeError, ValueError):
        attrs[key] = str(value)


def _decode(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray) and value.dtype.kind in "OS":
        return np.array([_decode(v) for v in value.ravel()], dtype=object).reshape(value.shape)
    return value


# --------------------------------------------------------------------------- HDF5 trajectories


class TrajectoryWriter:
    """Append-only HDF5 trajectory file.

    Layout: root attributes (``attrs`` plus ``n_frames``), group ``static/`` with
    arrays written once, group ``frames/`` with one resizable dataset per key of
    shape ``(n_frames, *frame_shape)``. The file is flushed after every frame, and
    ``n_frames`` is updated last, so a killed process leaves a readable file whose
    first ``n_frames`` rows are complete.

    Args:
        path: output file (created or truncated).
        attrs: metadata for the root attributes; values h5py cannot store are
            written as ``str(value)``.
        static: arrays written once under ``static/`` (e.g. radius, species).
        compression: optional h5py compression filter for frame datasets (e.g. "gzip").
    """

    def __init__(self, path, attrs: dict | None = None, static: dict | None = None,
                 compression: str | None = None):
        self.path = os.fspath(path)
        self.compression = compression
        self._file = h5py.File(self.path, "w")
        for key, value in (attrs or {}).items():
            _set_attr(self._file.attrs, str(key), value)
        g = self._file.create_group("static")
        for key, value in (static or {}).items():
            g.create_dataset(str(key), data=_to_numpy(value))
        self._frames = self._file.create_group("frames")
        self._shapes: dict[str, tuple] | None = None
        self.n_frames = 0
        self._file.attrs["n_frames"] = 0
        self._file.flush()

    def _create(self, frame: dict[str, np.ndarray]) -> None:
        self._shapes = {}
        for key, value in frame.items():
            rows = int(np.clip(2**20 // max(value.nbytes, 1), 1, 1024))
            self._frames.create_dataset(
                key, shape=(0, *value.shape), maxshape=(None, *value.shape),
                dtype=value.dtype, chunks=(rows, *value.shape) if value.size else True,
                compression=self.compression)
            self._shapes[key] = value.shape

    def append(self, frame: dict) -> None:
        """Append one frame ``{name: array}``; keys and shapes must match the first frame."""
        if self._file is None or not self._file.id.valid:
            raise ValueError("TrajectoryWriter is closed")
        data = {str(k): _to_numpy(v) for k, v in frame.items()}
        if self._shapes is None:
            self._create(data)
        missing = set(self._shapes) - set(data)
        extra = set(data) - set(self._shapes)
        if missing or extra:
            raise ValueError(f"frame keys changed: missing {sorted(missing)}, "
                             f"unexpected {sorted(extra)}")
        for key, value in data.items():
            if value.shape != self._shapes[key]:
                raise ValueError(f"frame key {key!r}: shape {value.shape} differs from "
                                 f"first frame shape {self._shapes[key]}")
        n = self.n_frames
        for key, value in data.items():
            ds = self._frames[key]
            ds.resize(n + 1, axis=0)
            ds[n] = value
        self.n_frames = n + 1
        self._file.attrs["n_frames"] = self.n_frames
        self._file.flush()

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._file is not None:
            if self._file.id.valid:
                self._file.close()
            self._file = None

    def __enter__(self) -> "TrajectoryWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_trajectory(path) -> dict:
    """Read a file written by :class:`TrajectoryWriter`.

    Returns ``{"attrs": {...}, "static": {name: array}, "frames": {name: array}}``
    where each frame array has shape ``(n_frames, ...)``.
    """
    with h5py.File(os.fspath(path), "r") as f:
        attrs = {k: _decode(v) for k, v in f.attrs.items()}
        n = int(attrs.get("n_frames", 0))
        static = {k: ds[()] for k, ds in f.get("static", {}).items()}
        frames = {k: ds[:n] for k, ds in f.get("frames", {}).items()}
    return {"attrs": attrs, "static": static, "frames": frames}


# --------------------------------------------------------------------------- pytree checkpoints


def _leaf_name(path) -> str:
    """Dataset name for a key path (HDF5 names cannot contain '/' or be '.')."""
    name = jax.tree_util.keystr(path) or "<root>"
    return name.replace("%", "%25").replace("/", "%2F")


def save_pytree(path, tree) -> None:
    """Atomically checkpoint a pytree of arrays to an HDF5 file.

    Each leaf becomes a dataset named by its key path; the treedef string is stored
    as the root attribute ``treedef``. Data are written to a temporary file in the
    same directory, then moved into place with :func:`os.replace`.
    """
    path = os.fspath(path)
    leaves, treedef = jax.tree_util.tree_flatten_with_path(tree)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=os.path.basename(path) + ".", suffix=".tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["treedef"] = str(treedef)
            f.attrs["n_leaves"] = len(leaves)
            for i, (kp, leaf) in enumerate(leaves):
                ds = f.create_dataset(_leaf_name(kp), data=_to_numpy(leaf))
                ds.attrs["index"] = i
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def load_pytree(path, like):
    """Load a checkpoint written by :func:`save_pytree` into the structure of `like`.

    `like` is a template pytree with the same structure (its leaf values are
    ignored). Raises ValueError if the structure differs. Returns a pytree of
    ``jnp`` arrays with the saved values and dtypes (64-bit dtypes need
    ``jax_enable_x64``; otherwise JAX downcasts them and a warning is issued).
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
    with h5py.File(os.fspath(path), "r") as f:
        # The structure is checked by leaf key paths and shapes, not by the treedef string:
        # static fields (e.g. jax-md's cell-list closure) print with process-specific
        # addresses, and the template supplies them.
        names = [_leaf_name(kp) for kp, _ in leaves]
        if set(names) != set(f.keys()):
            raise ValueError("pytree structure mismatch: checkpoint leaves "
                             f"{sorted(f.keys())} != template leaves {sorted(names)}")
        values = [f[name][()] for name in names]
        for name, (_, leaf), v in zip(names, leaves, values):
            if tuple(np.shape(leaf)) != tuple(np.shape(v)):
                raise ValueError(f"pytree structure mismatch: leaf {name} has shape "
                                 f"{np.shape(v)} in the checkpoint, {np.shape(leaf)} in the template")
    if not jax.config.jax_enable_x64 and any(np.dtype(v.dtype).itemsize == 8 for v in values):
        warnings.warn("checkpoint has 64-bit leaves but jax_enable_x64 is off; "
                      "they are downcast to 32 bit", stacklevel=2)
    return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(v) for v in values])


# --------------------------------------------------------------------------- ParaView export


def _xyz(a: np.ndarray, what: str) -> tuple:
    """Split an (N, 2|3) array into three contiguous float64 columns (z = 0 in 2D)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"{what}: expected shape (N, 2) or (N, 3), got {a.shape}")
    z = a[:, 2] if a.shape[1] == 3 else np.zeros(a.shape[0])
    return tuple(np.ascontiguousarray(c, dtype=np.float64) for c in (a[:, 0], a[:, 1], z))


def write_vtu(path_without_ext, positions, radius, point_data: dict | None = None) -> str:
    """Write one frame of particles as a VTK unstructured grid of vertices.

    Args:
        path_without_ext: output path; ``.vtu`` is appended.
        positions: (N, d) particle centres, d = 2 or 3 [m].
        radius: (N,) radii or a scalar [m], written as point field ``radius``.
        point_data: optional ``{name: (N,) scalars or (N, d) vectors}``.

    Returns:
        Path of the written ``.vtu`` file.
    """
    x, y, z = _xyz(_to_numpy(positions), "positions")
    n = x.size
    data = {"radius": np.ascontiguousarray(
        np.broadcast_to(np.asarray(_to_numpy(radius), dtype=np.float64), (n,)))}
    for name, value in (point_data or {}).items():
        v = _to_numpy(value)
        if v.ndim == 2 and v.shape[1] == 1:
            v = v[:, 0]
        if v.ndim == 1:
            if v.shape[0] != n:
                raise ValueError(f"point_data {name!r}: expected {n} values, got {v.shape[0]}")
            data[str(name)] = np.ascontiguousarray(v, dtype=np.float64)
        else:
            data[str(name)] = _xyz(v, f"point_data {name!r}")
    return pointsToVTK(os.fspath(path_without_ext), x, y, z, data=data)


def write_vtu_series(directory, stem: str, positions, radius, point_data: dict | None = None,
                     times=None) -> str:
    """Write a time series as ``{stem}_{k:05d}.vtu`` files plus a ``{stem}.pvd`` collection.

    Args:
        directory: output directory (created if needed).
        stem: file name stem.
        positions: (F, N, d) particle centres, d = 2 or 3 [m].
        radius: (N,) or (F, N) radii [m].
        point_data: optional ``{name: (F, N) scalars or (F, N, d) vectors}``.
        times: (F,) frame times [s]; defaults to the frame index.

    Returns:
        Path of the ``.pvd`` file.
    """
    directory = os.fspath(directory)
    os.makedirs(directory, exist_ok=True)
    pos = _to_numpy(positions)
    if pos.ndim != 3:
        raise ValueError(f"positions: expected shape (F, N, d), got {pos.shape}")
    n_frames = pos.shape[0]
    rad = _to_numpy(radius)
    if rad.ndim < 2:
        rad = np.broadcast_to(rad, (n_frames, pos.shape[1]))
    pdata = {k: _to_numpy(v) for k, v in (point_data or {}).items()}
    t = np.arange(n_frames, dtype=np.float64) if times is None else np.asarray(
        _to_numpy(times), dtype=np.float64)
    if t.shape != (n_frames,):
        raise ValueError(f"times: expected shape ({n_frames},), got {t.shape}")
    base = os.path.join(directory, stem)
    group = VtkGroup(base)
    for k in range(n_frames):
        fname = write_vtu(f"{base}_{k:05d}", pos[k], rad[k], {n: v[k] for n, v in pdata.items()})
        group.addFile(filepath=fname, sim_time=float(t[k]))
    group.save()
    return base + ".pvd"
