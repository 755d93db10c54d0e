"""The native kernel's interface, declared once: its inputs, outputs, packed scalar slots
and attributes, by name.

``steps`` (``__init__.py``) builds the FFI call from these tables by name, and
:func:`header` writes them as the C++ header ``engine_io.h`` that ``engine.cc`` includes
(built with the kernel, part of its build key): the kernel reads each buffer by its
generated index, checks every buffer's dtype and size against the table before it runs,
and reports the table's signature (:func:`signature`), which :func:`dem_jax.native.load`
compares with this one. A field cannot be mis-numbered on one side only.

2D scenes travel lifted to 3D (positions (x, y, 0), spin (0, 0, omega), in-plane walls;
attribute ``dim`` = 2): one declaration serves both.

Shapes use the symbols N (grains), C (pair-list capacity), W (walls), S (species), K
(clumps) and Q, M (probe sizes: C and N when the ``probe`` attribute is set, else 0). Kinds: "T" the
grains' float type (float32 or float64), "I" int32.
"""

from __future__ import annotations

import hashlib
from typing import NamedTuple


class Field(NamedTuple):
    name: str
    kind: str  # "T" | "I"
    shape: tuple  # ints and the symbols N, C, W, S, Q, M
    doc: str = ""


# packed scalars in, in order: (name, length)
SCALARS = (("dt", 1), ("t", 1), ("t_err", 1), ("g", 3), ("kappa", 1), ("lo", 3), ("L", 3),
           ("skin", 1), ("r_list", 1), ("pad", 1))
INTS = (("step", 1), ("since_rebuild", 1), ("n_rebuilds", 1), ("bad_step", 1),
        ("overlap_step", 1), ("hop_step", 1))
SCALARS_OUT = (("t", 1), ("t_err", 1))
INTS_OUT = (("step", 1), ("since_rebuild", 1), ("n_rebuilds", 1), ("bad_step", 1),
            ("overflow", 1), ("overlap_step", 1), ("hop_step", 1))


# codes of the wall kinds and axis drivers the kernel covers (state.WALL_KINDS, DRIVERS)
WALL_KINDS = ("plane", "cylinder", "shear_box", "segment")
WALL_DRIVERS = ("fixed", "velocity", "cyclic", "after", "force", "ramp")


def _len(slots):
    return sum(n for _, n in slots)


INPUTS = (
    Field("x", "T", ("N", 3), "positions"),
    Field("v", "T", ("N", 3), "velocities"),
    Field("w", "T", ("N", 3), "angular velocities"),
    Field("a", "T", ("N", 3), "accelerations"),
    Field("dw", "T", ("N", 3), "angular accelerations"),
    Field("radius", "T", ("N",)),
    Field("mass", "T", ("N",)),
    Field("inertia", "T", ("N",)),
    Field("species", "I", ("N",)),
    Field("blocked", "I", ("N",)),
    Field("idx", "I", (2, "C"), "pair list (i < j, padded with N)"),
    Field("ref", "T", ("N", 3), "positions - lo at the last build"),
    Field("xi", "T", ("C", 3), "spring-slider history"),
    Field("wall_point", "T", ("W", 3)),
    Field("wall_normal", "T", ("W", 3)),
    Field("wall_velocity", "T", ("W", 3)),
    Field("wall_driver", "I", ("W", 3), "driver of each axis: WALL_DRIVERS code"),
    Field("wall_xi", "T", ("N", "W", 3), "grain-wall spring-slider history"),
    Field("wall_kind", "I", ("W",), "WALL_KINDS code"),
    Field("wall_size", "T", ("W", 4), "axisymmetric kinds: (rho_min, rho_max, z_min, z_max); "
          "segment: (h, owns_end, t_prev_x, t_prev_y)"),
    Field("wall_edge", "T", ("W", 3), "segment: end - start (z = 0)"),
    Field("wall_origin", "T", ("W", 3), "reference point at t = 0 (cyclic, after)"),
    Field("wall_accel", "T", ("W", 3), "force-driven axes: acceleration"),
    Field("wall_drive", "T", ("W", 3, 3), "driver values per axis (state.Walls.drive)"),
    Field("wall_mass", "T", ("W",), "force-driven walls: mass"),
    Field("pair_table", "T", ("S", "S", 4), "[K_n | E*, alpha_n, mu, K_t]"),
    Field("wall_table", "T", ("S", "W", 4), "[K_n | E*, alpha_n, mu, K_t]"),
    Field("scalars", "T", (_len(SCALARS),), "slots SCALARS"),
    Field("ints", "I", (_len(INTS),), "slots INTS"),
    Field("cohesion_table", "T", ("S", "S", 4), "the cohesion law's columns"),
    Field("bond", "T", ("C", 2), "cohesion pair state [bonded, V]"),
    # liquid (liquid models, dem_jax/liquid.py)
    Field("weight", "T", ("C",), "capillary_liquid bridge weight"),
    Field("reserve", "T", ("N",), "liquid reserves of the grains [m^3]"),
    # clumps (state.Clumps: rigid, translation only, driven per axis as the walls)
    Field("clump_point", "T", ("K", 3)),
    Field("clump_velocity", "T", ("K", 3)),
    Field("clump_origin", "T", ("K", 3), "reference point at t = 0 (cyclic, after)"),
    Field("clump_accel", "T", ("K", 3), "force-driven axes: acceleration"),
    Field("clump_drive", "T", ("K", 3, 3), "driver values per axis (state.Clumps.drive)"),
    Field("clump_mass", "T", ("K",)),
    Field("clump_driver", "I", ("K", 3), "driver of each axis: WALL_DRIVERS code"),
    Field("clump_member", "I", ("N",), "the clump of each grain (-1: none)"),
    Field("clump_offset", "T", ("N", 3), "member position relative to its clump's point"),
)

OUTPUTS = (
    Field("x", "T", ("N", 3)),
    Field("v", "T", ("N", 3)),
    Field("w", "T", ("N", 3)),
    Field("a", "T", ("N", 3)),
    Field("dw", "T", ("N", 3)),
    Field("idx", "I", (2, "C")),
    Field("ref", "T", ("N", 3)),
    Field("xi", "T", ("C", 3)),
    Field("wall_point", "T", ("W", 3)),
    Field("wall_velocity", "T", ("W", 3)),
    Field("wall_xi", "T", ("N", "W", 3)),
    Field("wall_accel", "T", ("W", 3)),
    Field("wall_force", "T", ("W", 3), "load of the grains on each wall"),
    Field("wall_torque", "T", ("W", 3), "its moment about the wall point"),
    Field("pair_F_n", "T", ("C",), "last step, per listed pair"),
    Field("pair_force", "T", ("C", 3), "last step, force on i"),
    Field("scalars", "T", (_len(SCALARS_OUT),), "slots SCALARS_OUT"),
    Field("ints", "I", (_len(INTS_OUT),), "slots INTS_OUT"),
    Field("bond", "T", ("C", 2)),
    # liquid
    Field("weight", "T", ("C",)),
    Field("reserve", "T", ("N",)),
    # clumps
    Field("clump_point", "T", ("K", 3)),
    Field("clump_velocity", "T", ("K", 3)),
    Field("clump_accel", "T", ("K", 3)),
    Field("clump_force", "T", ("K", 3), "resultant force of the grains and walls on the members"),
    # probes (the last step's intermediate fields, for the contract test; empty unless probe)
    Field("probe_D_n", "T", ("Q",), "pair_geometry: normal distance of each listed pair"),
    Field("probe_n", "T", ("Q", 3), "pair_geometry: unit normal (towards i)"),
    Field("probe_torque_i", "T", ("Q", 3), "pair_laws: moment on i"),
    Field("probe_torque_j", "T", ("Q", 3), "pair_laws: moment on j"),
    Field("probe_pair_sum", "T", ("M", 6), "scatter: pair force and moment on each grain"),
    Field("probe_total_sum", "T", ("M", 6), "wall_contacts: with the walls' share"),
)

ATTRS = (
    ("n_steps", "steps in this call"),
    ("dim", "3: spheres; 2: disks in the plane z = 0 (inputs lifted, spin (0, 0, omega))"),
    ("normal", "0 linear, 1 hertz"),
    ("damping", "0 none, 1 clipped, 2 attractive"),
    ("tangential", "0 none, 1 coulomb, 2 spring_slider"),
    ("periodic", "bit mask of the periodic axes"),
    ("n_regen", "rebuild at least every n_regen steps (0: never forced)"),
    ("threads", "0: by the pair count"),
    ("cohesion", "0 none, 1 uniform, 2 affine, 3 capillary, 4 capillary_liquid"),
    ("probe", "1: fill the probe outputs on the last step"),
    # liquid
    ("liquid", "liquid model: 0 none, 1 RAY, 2 RES+, 3 RES0"),
    ("liquid_every", "RAY redistribution period in steps (0: at each list rebuild)"),
)

_DIMS = ("N", "C", "W", "S", "Q", "M", "K")


def shape(field: Field, dims: dict) -> tuple:
    return tuple(dims[d] if isinstance(d, str) else d for d in field.shape)


def _cname(name):
    return name.upper()


def _slot_enum(prefix, slots):
    lines, o = [], 0
    for name, n in slots:
        lines.append(f"  {prefix}_{_cname(name)} = {o},")
        o += n
    lines.append(f"  {prefix}_COUNT = {o}")
    return "enum {\n" + "\n".join(lines) + "\n};"


def _field_table(name, fields):
    rows = []
    for f in fields:
        dims = ", ".join(str(-1 - _DIMS.index(d)) if isinstance(d, str) else str(d)
                         for d in f.shape)
        rows.append(f'  {{"{f.name}", \'{f.kind}\', {len(f.shape)}, {{{dims}}}}},')
    return f"constexpr Field {name}[] = {{\n" + "\n".join(rows) + "\n};"


def _body() -> str:
    ins = ",\n".join(f"  IN_{_cname(f.name)}" for f in INPUTS)
    outs = ",\n".join(f"  OUT_{_cname(f.name)}" for f in OUTPUTS)
    attrs = " ".join(f"X({a})" for a, _ in ATTRS)
    dims = ", ".join(f"DIM_{d} = {-1 - k}" for k, d in enumerate(_DIMS))
    return "\n".join([
        "namespace dj_io {",
        f"enum Dim {{ {dims} }};  // a negative extent names a symbol",
        "struct Field { const char* name; char kind; int rank; int dims[3]; };",
        "enum In {\n" + ins + ",\n  IN_COUNT\n};",
        "enum Out {\n" + outs + ",\n  OUT_COUNT\n};",
        _field_table("IN_FIELDS", INPUTS),
        _field_table("OUT_FIELDS", OUTPUTS),
        "// slots of the packed scalars and ints",
        _slot_enum("SC", SCALARS), _slot_enum("IV", INTS), _slot_enum("SO", SCALARS_OUT),
        _slot_enum("IO", INTS_OUT),
        "enum WallKind { " + ", ".join(f"WK_{_cname(k)} = {c}" for c, k in enumerate(WALL_KINDS))
        + " };",
        "enum WallDriver { " + ", ".join(f"WD_{_cname(k)} = {c}"
                                         for c, k in enumerate(WALL_DRIVERS)) + " };",
        f"#define DJ_ATTRS(X) {attrs}",
        "struct Attrs {\n#define DJ_FIELD(a) int64_t a;\n  DJ_ATTRS(DJ_FIELD)\n#undef DJ_FIELD\n};",
        "}  // namespace dj_io",
    ])


def signature() -> str:
    """Hash of the declaration (what the kernel must have been built from)."""
    return hashlib.sha256(_body().encode()).hexdigest()[:16]


def header() -> str:
    """The C++ header ``engine_io.h`` generated from these tables."""
    return "\n".join([
        "// Generated by dem_jax/native/interface.py (header()); do not edit.",
        "#pragma once",
        "#include <cstdint>",
        _body(),
        f'#define DJ_IO_SIGNATURE "{signature()}"',
        "",
    ])
