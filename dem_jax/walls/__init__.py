"""Grain–wall interactions (thesis §2.3.5.1, fig. 2.24): frictional contact only, never cohesion.

A wall is a rigid body that only translates (its motion: :mod:`dem_jax.drivers`). Its shape
is a small set of geometric **primitives**; each gives, for a grain (x, R), the normal
distance D_n [m] (< 0: overlap), the unit contact normal n (from the wall to the grain) and
where it is valid. A wall kind combines its primitives so that exactly one applies at every
grain position — the local frame "défini sans ambiguïté" of §2.3.5.1 — and D_n is continuous
where the applicable primitive changes (the edge formed by two wall elements, fig. 2.24 b,
is a primitive of its own). The laws are those between grains, the wall playing j (infinite
mass and radius), with the wall's own parameters (K_n•, α_n•, μ•, K_t•) and m_eff = m_i; the
velocity of the wall at the contact point is the wall's velocity (walls translate only).

Primitives (shared by the kinds, no geometry is written twice):

* :func:`half_space` — signed distance to a plane (the plane kind);
* in a *section plane* of coordinates (u, v) — the meridian (ρ, z) of an axisymmetric wall,
  or the frame (along, across) of a segment — the rectangle [u_lo, u_hi] × [v_lo, v_hi]
  (bounds may be ±∞, or equal: a zero-thickness sheet) is built from
  :func:`face_u` and :func:`face_v` (its sides: in 3D a cylinder surface ρ = const, inside or
  outside, and an annular flat plate z = const, bounded or not) and :func:`edge` (a corner: in
  3D a circular edge, the rim; in 2D a segment's end point). :func:`section_box` picks the one
  that applies and gives the exact signed distance to the rectangle.

Kinds (``Walls.kinds``, static: only the kinds present in a scene appear in its trace) and
what they store (see the constructors):

* ``'plane'`` (:func:`dem_jax.plane_walls`, :func:`dem_jax.box_walls`): the half-space
  behind the plane through ``point`` of unit ``normal`` (towards the grains):
  D_n = (x − p)·n̂ − R. ``edge`` and ``size`` unused.
* ``'cylinder'`` (:func:`cylinder_wall`) and ``'shear_box'`` (:func:`shear_box_half`):
  axisymmetric solids: ``point`` on the axis, ``normal`` the unit axis â,
  ``size = (ρ_min, ρ_max, z_min, z_max)`` [m] the solid's section in the meridian plane
  (ρ distance to the axis, z = (x − p)·â; ±inf allowed). Both kinds share one geometry.
  In 2D, ρ is the distance to the axis line: a "cylinder" is a channel between two parallel
  walls (inside) or a bar (outside), a shear-box half two L-shaped blocks.
* ``'segment'`` (2D only; :func:`segments`, :func:`polyline`): ``point`` the start a,
  ``edge`` = b − a, ``normal`` the unit left normal (informational: segments are two-sided),
  ``size = (h, owns_end, t_prev_x, t_prev_y)``: half-thickness h [m] (a capsule of radius h
  around the segment; 0: thin), whether the end point b belongs to this segment (1) or to
  the next one of a polyline (0), and t_prev the unit direction of the previous segment of a
  polyline ending at a (0 for a free start). At a polyline vertex exactly one segment
  answers: the previous one's face where the grain projects on it, the vertex (owned by the
  next segment) only in its own wedge, so no contact is counted twice at a joint.

Periodic cells: a wall interacts with the nearest image of each grain (``space.displacement``)
relative to its reference — ``point`` for planes and axisymmetric walls, the midpoint for
segments (a segment may span up to one period).

Modules: :mod:`.primitives` (the primitives and the per-kind geometry), :mod:`.forces` (the
wall stage of a step), :mod:`.constructors`; every name is also available here.
"""

from .primitives import (_GEOMETRY, EDGE, FACE_U, FACE_V, NO_CONTACT, _perpendicular, _slab,
                         axial_frame, axisymmetric_geometry, edge, face_u, face_v, half_space,
                         plane_geometry, section_box, segment_geometry)
from .forces import _WALL_ARGS, _distances, _over_pairs, distances, wall_forces
from .constructors import (_make, _points2d, _positive, _segment_table, _unit, _vector,
                           cylinder_wall, polyline, segments, shear_box_half)

__all__ = ["EDGE", "FACE_U", "FACE_V", "NO_CONTACT", "axial_frame", "axisymmetric_geometry",
           "edge", "face_u", "face_v", "half_space", "plane_geometry", "section_box",
           "segment_geometry", "distances", "wall_forces", "cylinder_wall", "polyline",
           "segments", "shear_box_half"]
