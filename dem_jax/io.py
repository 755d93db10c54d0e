"""Input/output: HDF5 trajectories, pytree checkpoints and ParaView (VTU/PVD) export.

SI units throughout (positions and radii in m, velocities in m/s, times in s); the HDF5
trajectory stores them as a ``units`` attribute on every dataset (:data:`UNITS`).

* :class:`TrajectoryWriter` — append-only HDF5, one float dtype per file, flushed per frame.
* :class:`VtuSeriesWriter` — ParaView output written frame by frame, the ``.pvd`` collections
  rewritten (atomically) after every frame so that a killed run leaves a readable series:
  grains (``STEM_*.vtu``: radius, v, omega, species, force, coordination), walls as surfaces
  (``STEM_walls_*.vtu``) and the contact-force network as lines (``STEM_contacts_*.vtu``).
"""

from __future__ import annotations

import os
import tempfile
import warnings

import h5py
import jax
import jax.numpy as jnp
import numpy as np
from pyevtk.hl import pointsToVTK, unstructuredGridToVTK
from pyevtk.vtk import VtkLine, VtkQuad, VtkTriangle
from xml.sax.saxutils import quoteattr

__all__ = [
    "FORMAT_VERSION",
    "UNITS",
    "TrajectoryWriter",
    "VtuSeriesWriter",
    "contact_network",
    "wall_surfaces",
    "write_pvd",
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


FORMAT_VERSION = 2  # 2: one float dtype per file, units on every dataset, params/ group

# units of the recorded fields and of the static arrays (SI; "1": dimensionless or an index)
UNITS = {
    "t": "s", "x": "m", "v": "m/s", "w": "rad/s", "a": "m/s^2", "q": "1",
    "radius": "m", "mass": "kg", "inertia": "kg m^2", "species": "1", "blocked": "1",
    "wall_force": "N", "wall_point": "m", "wall_velocity": "m/s", "wall_torque": "N m",
    "clump_point": "m", "clump_force": "N", "pair_idx": "1", "pair_force": "N",
    "pair_F_n": "N", "pair_bonded": "1", "pair_V": "m^3", "pair_joint": "1",
    "reserve": "m^3", "liquid_total": "m^3", "step": "1",
}


class TrajectoryWriter:
    """Append-only, self-describing HDF5 trajectory file.

    Layout: root attributes (``attrs``, plus ``format = "dem_jax trajectory"``,
    ``format_version``, ``float_dtype``, ``n_frames``), group ``static/`` with arrays written
    once, group ``frames/`` with one resizable dataset per key of shape
    ``(n_frames, *frame_shape)``, and optional further groups (``groups``, e.g. the model's
    parameter tables under ``params/``). Every dataset carries a ``units`` attribute
    (:data:`UNITS`, overridden or extended by ``units``; ``"unspecified"`` for a name
    neither knows). All floating-point data of a file share one dtype (``float_dtype``, by
    default that of the first floating-point array written), so float32 and float64 never
    mix. The file is flushed after every frame and ``n_frames`` is updated last, so a killed
    process leaves a readable file whose first ``n_frames`` rows are complete.

    Args:
        path: output file (created or truncated).
        attrs: metadata for the root attributes; values h5py cannot store are
            written as ``str(value)``.
        static: arrays written once under ``static/`` (e.g. radius, species).
        compression: optional h5py compression filter for frame datasets (e.g. "gzip").
        float_dtype: dtype of every floating-point dataset (None: the first one's).
        units: ``{name: unit string}`` for names not in (or overriding) :data:`UNITS`.
        groups: ``{"group/path": {name: array}}`` written once (units looked up by name,
            ``units["group/path/name"]`` first).
        growable: ``{name: fill value}`` of frame fields whose shape may grow between frames
            (the per-pair fields, whose width is the neighbour list's capacity): their
            datasets are resizable on every axis; earlier rows and narrower frames are
            padded with the fill value (stored as the dataset's ``fill`` attribute), so no
            frame is lost when the list is re-allocated during a run.
    """

    def __init__(self, path, attrs: dict | None = None, static: dict | None = None,
                 compression: str | None = None, float_dtype=None, units: dict | None = None,
                 groups: dict | None = None, growable: dict | None = None):
        self.path = os.fspath(path)
        self.growable = dict(growable or {})
        self.compression = compression
        self.units = {**UNITS, **(units or {})}
        self.float_dtype = None if float_dtype is None else np.dtype(float_dtype)
        self._file = h5py.File(self.path, "w")
        self._file.attrs["format"] = "dem_jax trajectory"
        self._file.attrs["format_version"] = FORMAT_VERSION
        for key, value in (attrs or {}).items():
            _set_attr(self._file.attrs, str(key), value)
        g = self._file.create_group("static")
        for key, value in (static or {}).items():
            self._dataset(g, str(key), _to_numpy(value))
        for gpath, arrays in (groups or {}).items():
            grp = self._file.require_group(gpath)
            for key, value in arrays.items():
                self._dataset(grp, str(key), _to_numpy(value), lookup=f"{gpath}/{key}")
        self._frames = self._file.create_group("frames")
        self._shapes: dict[str, tuple] | None = None
        self.n_frames = 0
        self._file.attrs["n_frames"] = 0
        self._set_float_attr()
        self._file.flush()

    def _set_float_attr(self):
        if self.float_dtype is not None:
            self._file.attrs["float_dtype"] = self.float_dtype.name

    def _cast(self, value: np.ndarray) -> np.ndarray:
        if value.dtype.kind != "f":
            return value
        if self.float_dtype is None:
            self.float_dtype = value.dtype
            self._set_float_attr()
        return value.astype(self.float_dtype, copy=False)

    def _unit(self, name, lookup=None):
        return self.units.get(lookup or name, self.units.get(name, "unspecified"))

    def _dataset(self, group, name, value, lookup=None):
        ds = group.create_dataset(name, data=self._cast(value))
        ds.attrs["units"] = self._unit(name, lookup)
        return ds

    def _create(self, frame: dict[str, np.ndarray]) -> None:
        self._shapes = {}
        for key, value in frame.items():
            rows = int(np.clip(2**20 // max(value.nbytes, 1), 1, 1024))
            grow = key in self.growable
            kw = {}
            if grow:
                kw["fillvalue"] = np.asarray(self.growable[key]).astype(value.dtype)
            ds = self._frames.create_dataset(
                key, shape=(0, *value.shape),
                maxshape=(None, *((None,) * value.ndim if grow else value.shape)),
                dtype=value.dtype, chunks=(rows, *value.shape) if value.size else True,
                compression=self.compression, **kw)
            ds.attrs["units"] = self._unit(key)
            if grow:
                ds.attrs["fill"] = self.growable[key]
            self._shapes[key] = value.shape

    def append(self, frame: dict) -> None:
        """Append one frame ``{name: array}``; keys and shapes must match the first frame."""
        if self._file is None or not self._file.id.valid:
            raise ValueError("TrajectoryWriter is closed")
        data = {str(k): self._cast(_to_numpy(v)) for k, v in frame.items()}
        if self._shapes is None:
            self._create(data)
        missing = set(self._shapes) - set(data)
        extra = set(data) - set(self._shapes)
        if missing or extra:
            raise ValueError(f"frame keys changed: missing {sorted(missing)}, "
                             f"unexpected {sorted(extra)}")
        for key, value in data.items():
            have = self._shapes[key]
            if value.shape == have:
                continue
            if key not in self.growable or value.ndim != len(have):
                raise ValueError(f"frame key {key!r}: shape {value.shape} differs from "
                                 f"first frame shape {have}")
            new = tuple(max(a, b) for a, b in zip(value.shape, have))
            if new != have:  # widen the dataset; earlier rows get the fill value
                self._frames[key].resize((self.n_frames, *new))
                self._shapes[key] = new
            if value.shape != new:
                data[key] = np.pad(value, [(0, b - a) for a, b in zip(value.shape, new)],
                                   constant_values=self.growable[key])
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

    Returns ``{"attrs": {...}, "static": {name: array}, "frames": {name: array},
    "units": {"static/radius": "m", "frames/x": "m", ...}, "params": {...}}`` where each
    frame array has shape ``(n_frames, ...)`` and ``params`` holds the ``params/`` group
    (nested dicts of arrays; empty for files without one).
    """
    def tree(g, prefix, units):
        out = {}
        for k, v in g.items():
            if isinstance(v, h5py.Group):
                out[k] = tree(v, f"{prefix}{k}/", units)
            else:
                out[k] = v[()]
                if "units" in v.attrs:
                    units[prefix + k] = _decode(v.attrs["units"])
        return out

    with h5py.File(os.fspath(path), "r") as f:
        attrs = {k: _decode(v) for k, v in f.attrs.items()}
        n = int(attrs.get("n_frames", 0))
        units = {}
        static = tree(f.get("static", {}), "static/", units)
        frames = {k: ds[:n] for k, ds in f.get("frames", {}).items()}
        for k, ds in f.get("frames", {}).items():
            if "units" in ds.attrs:
                units[f"frames/{k}"] = _decode(ds.attrs["units"])
        params = tree(f["params"], "params/", units) if "params" in f else {}
    return {"attrs": attrs, "static": static, "frames": frames, "units": units,
            "params": params}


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


def write_pvd(path, entries) -> str:
    """Write a ParaView collection ``path`` listing ``entries`` = [(time [s], file), ...]
    (file names relative to the collection's folder). Written to a temporary file and moved
    into place, so a reader (or a killed writer) never sees a half-written collection."""
    path = os.fspath(path)
    stamp = lambda t: np.format_float_positional(np.asarray(t)[()], unique=True, trim="-")
    rows = "".join(f'    <DataSet timestep="{stamp(t)}" group="" part="0" '
                   f'file={quoteattr(os.path.basename(os.fspath(f)))}/>\n' for t, f in entries)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" '
            'byte_order="LittleEndian">\n  <Collection>\n' + rows + '  </Collection>\n</VTKFile>\n')
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)),
                               prefix=os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def _write_empty_vtu(path_without_ext, cell_names=(), point_names=()) -> str:
    """A valid unstructured grid with no point and no cell (pyevtk refuses empty grids), with
    the same array names as the non-empty frames so that ParaView keeps its colouring."""
    arrays = lambda names: "".join(
        f'<DataArray type="Float64" Name={quoteattr(n)} format="ascii"></DataArray>' for n in names)
    text = ('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="0.1" '
            'byte_order="LittleEndian"><UnstructuredGrid><Piece NumberOfPoints="0" '
            'NumberOfCells="0"><Points><DataArray type="Float64" NumberOfComponents="3" '
            'format="ascii"></DataArray></Points><Cells>'
            '<DataArray type="Int64" Name="connectivity" format="ascii"></DataArray>'
            '<DataArray type="Int64" Name="offsets" format="ascii"></DataArray>'
            '<DataArray type="UInt8" Name="types" format="ascii"></DataArray></Cells>'
            f'<PointData>{arrays(point_names)}</PointData><CellData>{arrays(cell_names)}'
            '</CellData></Piece></UnstructuredGrid></VTKFile>\n')
    path = os.fspath(path_without_ext) + ".vtu"
    with open(path, "w") as f:
        f.write(text)
    return path


def _cells_vtu(path_without_ext, points, cells, cell_data):
    """Write cells (a list of point-index tuples: 2 = line, 3 = triangle, 4 = quad) over
    ``points`` (P, 3) with ``cell_data`` {name: (n_cells,) or (n_cells, 3)}."""
    if not cells:
        return _write_empty_vtu(path_without_ext, tuple(cell_data))
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    conn = np.fromiter((k for c in cells for k in c), np.int64)
    offsets = np.cumsum([len(c) for c in cells]).astype(np.int64)
    tid = {2: VtkLine.tid, 3: VtkTriangle.tid, 4: VtkQuad.tid}
    types = np.array([tid[len(c)] for c in cells], np.uint8)
    cd = {}
    for name, v in cell_data.items():
        v = np.asarray(v, np.float64)
        cd[name] = (tuple(np.ascontiguousarray(v[:, k]) for k in range(3)) if v.ndim == 2
                    else np.ascontiguousarray(v))
    return unstructuredGridToVTK(os.fspath(path_without_ext),
                                 *(np.ascontiguousarray(pts[:, k]) for k in range(3)),
                                 connectivity=conn, offsets=offsets, cell_types=types,
                                 cellData=cd)


def _pad3(a):
    a = np.asarray(a, np.float64)
    return np.concatenate([a, np.zeros(a.shape[:-1] + (3 - a.shape[-1],))], -1)


def _corners(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    d = lo.size
    g = np.stack(np.meshgrid(*[[0, 1]] * d, indexing="ij"), -1).reshape(-1, d)
    return lo + g * (hi - lo)


def _orthonormal(a):
    """Two unit vectors completing the unit 3-vector ``a`` to an orthonormal frame."""
    t = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, t)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def wall_surfaces(kinds, point, normal, edge, size, lo, hi, n_theta=48):
    """Tessellate walls (:mod:`dem_jax.walls` kinds) for display, clipped to the box [lo, hi].

    Planes become the rectangle of the plane covering the box's projection (3D) or the
    segment of the line covering it (2D); cylinders and shear-box halves the finite sides of
    their meridian section ``size = (ρ_min, ρ_max, z_min, z_max)`` revolved about the axis
    (``n_theta`` facets: cylinder bands and annular plates; sides extending to infinity are
    cut at the box), in 2D the same sides mirrored about the axis line; segments the segment.
    Returns (points (P, 3) [m], cells: list of point-index tuples, wall index per cell).
    """
    point, normal = np.asarray(point, float), np.asarray(normal, float)
    edge = np.zeros_like(point) if edge is None else np.asarray(edge, float)
    size = np.zeros((len(point), 4)) if size is None else np.asarray(size, float)
    kinds = tuple(kinds) or ("plane",) * len(point)
    dim = point.shape[1] if point.ndim == 2 else len(lo)
    C = _corners(lo, hi)
    pts, cells, owner = [], [], []

    def add(poly, k):
        base = sum(len(p) for p in pts)
        pts.append(np.asarray(poly, float))
        cells.append(tuple(range(base, base + len(poly))))
        owner.append(k)

    for k, kind in enumerate(kinds):
        p, n = point[k], normal[k]
        if kind == "plane":
            if dim == 3:
                u, v = _orthonormal(n)
                cu, cv = (C - p) @ u, (C - p) @ v
                add([p + a * u + b * v for a, b in ((cu.min(), cv.min()), (cu.max(), cv.min()),
                                                    (cu.max(), cv.max()), (cu.min(), cv.max()))], k)
            else:
                t = np.array([-n[1], n[0]])
                ct = (C - p) @ t
                add([_pad3(p + ct.min() * t), _pad3(p + ct.max() * t)], k)
        elif kind == "segment":
            add([_pad3(p), _pad3(p + edge[k])], k)
        elif kind in ("cylinder", "shear_box"):
            r0, r1, z0, z1 = size[k]
            rel = C - p
            zc = rel @ n
            rho_box = float(np.max(np.linalg.norm(rel - zc[:, None] * n, axis=1)))
            zb0, zb1 = float(zc.min()), float(zc.max())
            # finite sides are drawn whole; infinite extents are cut at the box
            ra = max(r0, 0.0)
            rb = r1 if np.isfinite(r1) else max(rho_box, 1.25 * ra)
            za = z0 if np.isfinite(z0) else zb0
            zb = z1 if np.isfinite(z1) else zb1
            if za >= zb:  # a half-infinite solid whose finite end lies beyond the box
                za, zb = (zb - (zb1 - zb0), zb) if not np.isfinite(z0) else (za, za + (zb1 - zb0))
            if not (ra < rb and za < zb):
                continue
            sides = []  # (("rho", value, z range) | ("z", value, rho range))
            for r in (r0, r1):
                if np.isfinite(r) and r > 0:
                    sides.append(("rho", r, za, zb))
            for z in (z0, z1):
                if np.isfinite(z):
                    sides.append(("z", z, ra, rb))
            if dim == 3:
                e1, e2 = _orthonormal(n)
                th = np.linspace(0.0, 2 * np.pi, n_theta + 1)
                ring = lambda r, z, a: p + z * n + r * (np.cos(a) * e1 + np.sin(a) * e2)
                for what, c, s0, s1 in sides:
                    for a0, a1 in zip(th[:-1], th[1:]):
                        if what == "rho":
                            add([ring(c, s0, a0), ring(c, s0, a1), ring(c, s1, a1),
                                 ring(c, s1, a0)], k)
                        elif s0 > 0:
                            add([ring(s0, c, a0), ring(s1, c, a0), ring(s1, c, a1),
                                 ring(s0, c, a1)], k)
                        else:
                            add([ring(0.0, c, 0.0), ring(s1, c, a0), ring(s1, c, a1)], k)
            else:
                rh = np.array([-n[1], n[0]])
                for what, c, s0, s1 in sides:
                    for sgn in (1.0, -1.0):
                        if what == "rho":
                            add([_pad3(p + s0 * n + sgn * c * rh), _pad3(p + s1 * n + sgn * c * rh)], k)
                        else:
                            add([_pad3(p + c * n + sgn * s0 * rh), _pad3(p + c * n + sgn * s1 * rh)], k)
        else:
            raise ValueError(f"wall kind {kind!r} has no surface; known: plane, cylinder, "
                             "shear_box, segment")
    P = np.concatenate([_pad3(q) for q in pts]) if pts else np.zeros((0, 3))
    return P, cells, np.asarray(owner, np.int64)


def contact_network(x, radius, idx, F_n, force=None, lengths=None):
    """The interacting grain pairs of a neighbour list, for display and counting.

    ``idx`` (2, C) listed pairs (i < j, padded with N), ``F_n`` (C,) [N] normal force,
    ``force`` (C, dim) [N] the force on i; ``lengths`` (dim,) [m] the period of each
    periodic axis (inf elsewhere; minimum image). A pair is in the network if it touches
    (D_n < 0) or carries a force (a cohesive bond at a gap).
    Returns dict(i, j, d (M, dim) vector from i to the nearest image of j [m], D_n [m],
    F_n [N], F_t [N] tangential magnitude, coordination (N,) number of touching
    grain-grain contacts per grain).
    """
    x = np.asarray(x, np.float64)
    R = np.broadcast_to(np.asarray(radius, np.float64), (x.shape[0],))
    N = x.shape[0]
    idx = np.asarray(idx)
    i, j = idx[0], idx[1]
    ok = (i < N) & (j < N)
    i, j = i[ok], j[ok]
    Fn = np.asarray(F_n, np.float64)[ok]
    d = x[j] - x[i]
    if lengths is not None:
        L = np.asarray(lengths, np.float64)
        per = np.isfinite(L)
        d[:, per] -= L[per] * np.round(d[:, per] / L[per])
    dist = np.linalg.norm(d, axis=1)
    D_n = dist - R[i] - R[j]
    touch = D_n < 0
    keep = touch | (Fn != 0)
    if force is not None:
        f = np.asarray(force, np.float64)[ok]
        nvec = -d / np.where(dist > 0, dist, 1.0)[:, None]  # from j to i
        ft = f - np.sum(f * nvec, 1)[:, None] * nvec
        F_t = np.linalg.norm(ft, axis=1)
    else:
        F_t = np.zeros_like(Fn)
    z = np.bincount(np.concatenate([i[touch], j[touch]]), minlength=N)
    return dict(i=i[keep], j=j[keep], d=d[keep], D_n=D_n[keep], F_n=Fn[keep], F_t=F_t[keep],
                coordination=z)


class VtuSeriesWriter:
    """ParaView output written as a run goes: one call of :meth:`write` per frame.

    Files in ``directory``: ``STEM_00000.vtu`` ... (grains as vertices: radius, v, omega,
    species, force, coordination, and any further point data), ``STEM_walls_*.vtu`` (wall
    surfaces: quads, triangles, or lines in 2D; cell data ``wall`` index and ``force`` of the
    grains on that wall [N]) and ``STEM_contacts_*.vtu`` (the contact-force network: a line
    from each grain to its partner, cell data F_n, F_t [N], D_n [m], i, j). The collections
    ``STEM.pvd``, ``STEM_walls.pvd``, ``STEM_contacts.pvd`` are rewritten after every frame
    (atomic replace), so a killed run leaves a series of the frames written so far.

    Args:
        directory: output folder (created).
        stem: file name stem.
        lo, hi: the domain box [m] the plane walls are sized to (extended to the grains'
            bounding box of each frame); None: that bounding box only.
        lengths: (dim,) periods of the periodic axes [m] (inf elsewhere), for the network.
    """

    def __init__(self, directory, stem, lo=None, hi=None, lengths=None, n_theta=48):
        self.directory = os.fspath(directory)
        os.makedirs(self.directory, exist_ok=True)
        self.stem = stem
        self.lo = None if lo is None else np.asarray(lo, float)
        self.hi = None if hi is None else np.asarray(hi, float)
        self.lengths = lengths
        self.n_theta = n_theta
        self.entries = {"": [], "_walls": [], "_contacts": []}
        self.pvd = os.path.join(self.directory, stem + ".pvd")

    def _box(self, x, R):
        lo, hi = (x - R[:, None]).min(0), (x + R[:, None]).max(0)
        if self.lo is not None:
            lo, hi = np.minimum(lo, self.lo), np.maximum(hi, self.hi)
        return lo, hi

    def write(self, t, x, radius, point_data=None, pairs=None, walls=None) -> str:
        """Write one frame at time ``t`` [s]: positions ``x`` (N, dim) [m], ``radius``;
        ``point_data`` {name: (N,) or (N, dim)}; ``pairs`` dict(idx, F_n, force) of the
        neighbour list (adds ``coordination`` and the network); ``walls`` dict(kinds, point,
        normal, edge, size, force). Returns the grains' ``.pvd`` path."""
        k = len(self.entries[""])
        t = np.asarray(_to_numpy(t))[()]
        if not (t.dtype.kind == "f" and t.ndim == 0):
            t = np.float64(t)
        base = os.path.join(self.directory, f"{self.stem}")
        x = np.asarray(_to_numpy(x), np.float64)
        R = np.broadcast_to(np.asarray(_to_numpy(radius), np.float64), (x.shape[0],))
        pdata = {n: _to_numpy(v) for n, v in (point_data or {}).items()}
        if pairs is not None:
            net = contact_network(x, R, _to_numpy(pairs["idx"]), _to_numpy(pairs["F_n"]),
                                  None if pairs.get("force") is None else _to_numpy(pairs["force"]),
                                  self.lengths)
            pdata["coordination"] = net["coordination"]
            a = _pad3(x[net["i"]])
            b = _pad3(x[net["i"]] + net["d"])
            pts = np.stack([a, b], 1).reshape(-1, 3)
            cells = [(2 * m, 2 * m + 1) for m in range(len(net["i"]))]
            f = _cells_vtu(f"{base}_contacts_{k:05d}", pts, cells,
                           {n: net[n] for n in ("F_n", "F_t", "D_n", "i", "j")})
            self.entries["_contacts"].append((t, f))
        if walls is not None and len(np.asarray(walls["point"])):
            lo, hi = self._box(x, R)
            P, cells, owner = wall_surfaces(walls.get("kinds", ()), _to_numpy(walls["point"]),
                                            _to_numpy(walls["normal"]), _to_numpy(walls.get("edge")),
                                            _to_numpy(walls.get("size")), lo, hi, self.n_theta)
            cd = {"wall": owner.astype(np.float64)}
            if walls.get("force") is not None:
                cd["force"] = _pad3(np.asarray(_to_numpy(walls["force"]), float)[owner])
            f = _cells_vtu(f"{base}_walls_{k:05d}", P, cells, cd)
            self.entries["_walls"].append((t, f))
        f = write_vtu(f"{base}_{k:05d}", x, R, pdata)
        self.entries[""].append((t, f))
        for suffix, rows in self.entries.items():
            if rows:
                write_pvd(os.path.join(self.directory, self.stem + suffix + ".pvd"), rows)
        return self.pvd


# --------------------------------------------------------------------------- from a Simulation

# fields a Simulation observes per frame for its ParaView series (names of simulation.FIELDS)
VTU_FIELDS = ("t", "x", "v", "w", "a", "pair_idx", "pair_F_n", "pair_force", "wall_point",
              "wall_force")


def _vtu_observation(self, obs, state, params):
    """Write one frame of a Simulation from its observation ``obs`` (:data:`VTU_FIELDS`);
    ``state`` gives the static data (radius, species, masses, wall shapes)."""
    P = state.particles
    m = np.asarray(P.mass, np.float64)
    kappa = float(np.asarray(params.mass_factor))
    g = np.asarray(params.gravity, np.float64)
    # contact force on each grain (grains and walls, weight excluded) [N]: F = κ m a − m g;
    # a blocked grain has a = 0, so it gets the resultant of its grain–grain pairs only
    F = kappa * m[:, None] * np.asarray(obs["a"], np.float64) - m[:, None] * g
    blocked = np.asarray(P.blocked, bool)
    idx = np.asarray(obs["pair_idx"])
    if blocked.any():
        f = np.asarray(obs["pair_force"], np.float64)
        Fg = np.zeros_like(F)
        N = F.shape[0]
        ok = idx[0] < N
        np.add.at(Fg, idx[0][ok], f[ok])
        np.add.at(Fg, idx[1][ok], -f[ok])
        F[blocked] = Fg[blocked]
    W = state.walls
    walls = None
    if W is not None and W.n:
        walls = dict(kinds=W.kinds, point=obs["wall_point"], normal=W.normal, edge=W.edge,
                     size=W.size, force=obs["wall_force"])
    return self.write(obs["t"], obs["x"], P.radius,
                      {"v": obs["v"], "omega": obs["w"], "species": P.species, "force": F},
                      pairs=dict(idx=idx, F_n=obs["pair_F_n"], force=obs["pair_force"]),
                      walls=walls)


VtuSeriesWriter.write_observation = _vtu_observation


def simulation_vtu_writer(directory, stem, model) -> VtuSeriesWriter:
    """The ParaView writer of ``Simulation.run(vtu=(directory, stem))``: planes sized to the
    model's domain, the network across the periodic axes by minimum image."""
    sp = model.space
    L = np.where(np.asarray(sp.periodic), np.asarray(sp.hi) - np.asarray(sp.lo), np.inf)
    return VtuSeriesWriter(directory, stem, lo=sp.lo, hi=sp.hi, lengths=L)


def simulation_trajectory_writer(path, model, params, state, every, attrs=None):
    """The HDF5 writer of ``Simulation.run(output=path)``: one float dtype (the state's),
    static ``radius, mass, inertia, species, blocked``, the model (laws, dimension, domain,
    engine-independent settings) as root attributes and the parameter tables under
    ``params/species``, ``params/walls`` and ``params/`` (dt, gravity, mass_factor), each
    with its units."""
    from .params import PARAMETERS  # (lazy: this module also loads stand-alone)
    P = state.particles
    sp = model.space
    static = {"radius": P.radius, "mass": P.mass, "inertia": P.inertia, "species": P.species,
              "blocked": P.blocked}
    meta = {"dt": float(np.asarray(params.dt)), "every": int(every), "dim": model.dim,
            "n_particles": int(P.n), "n_walls": int(model.n_walls), "laws": str(model.laws),
            "wall_kinds": ",".join(state.walls.kinds) if state.walls is not None else "",
            "space_lo": np.asarray(sp.lo), "space_hi": np.asarray(sp.hi),
            "space_periodic": np.asarray(sp.periodic), "cutoff": float(model.cutoff),
            "skin": float(model.skin), "orientation": bool(model.orientation),
            "model": repr(model), "units": "SI (m, kg, s, N, rad)", **(attrs or {})}
    try:
        from . import __version__
        meta["dem_jax_version"] = __version__
    except ImportError:
        pass
    units = {"params/dt": "s", "params/gravity": "m/s^2", "params/mass_factor": "1"}
    for name, row in PARAMETERS.items():
        u = "1" if row[2] == "-" else row[2]
        units[f"params/species/{name}"] = units[f"params/walls/{name}"] = u
    groups = {"params/species": dict(params.species), "params/walls": dict(params.walls),
              "params": {"dt": params.dt, "gravity": params.gravity,
                         "mass_factor": params.mass_factor}}
    # per-pair fields grow with the list: empty slots are the list's own (index N, 0)
    growable = {name: (int(P.n) if name == "pair_idx" else 0) for name in UNITS
                if name.startswith("pair_")}
    return TrajectoryWriter(path, attrs=meta, static=static, float_dtype=np.asarray(P.x).dtype,
                            units=units, groups=groups, growable=growable)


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
    w = VtuSeriesWriter(directory, stem)
    for k in range(n_frames):
        w.write(t[k], pos[k], rad[k], {n: v[k] for n, v in pdata.items()})
    return w.pvd
