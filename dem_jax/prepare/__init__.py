"""Sample preparation (thesis §3.2.2.2, fig. 3.10, eq. 3.7; §4.1.2.1, §4.2.1): size
distributions, lattice placement, gravity deposition and compaction to a target compacity.

The thesis makes a sample in two phases: the grains, placed on a lattice without overlap,
settle under gravity in a box with friction (sedimentation); then a lid loaded by the normal
force N compresses the sample while the grain–grain friction μ is lowered progressively to
zero, until the compacity computed from the lid height,

    φ(t) = (4/3 π Σ_i R_i³) / (S h(t))                                   (eq. 3.7)

(S the section of the box [m²], h the lid height above the floor [m]; in 2D Σ π R_i² / (W h)),
reaches the target; μ is then restored and the load held for a while to check that φ stays
(fig. 3.10).

* size distributions (numpy, seeded): :func:`uniform`, :func:`normal` (truncated),
  :func:`classes` (fractions by number, tables 3.3 and 4.1 as :data:`TABLE_3_3`,
  :data:`TABLE_4_1`);
* regions and placement: :class:`Box`, :class:`Cylinder` (Y axis), :class:`Rectangle` (2D),
  :func:`lattice` (cubic or hexagonal, jittered without overlap);
* :func:`reserve_neighbors` (size the neighbour list once for the dense end state);
* :func:`deposit` (optional random agitation, then settling until the mean kinetic energy
  per grain is below ``ke_tol`` × m̄ g d̄), :func:`compact` (fig. 3.10),
  :func:`prepare_sample` (all of it in one call).

Modules: :mod:`.sizes`, :mod:`.regions`, :mod:`.placement` (the lattice), :mod:`.deposition`,
:mod:`.compaction`, :mod:`.sample`; every name is also available here (``dj.prepare.<name>``).
"""

from .sizes import (PRESETS, TABLE_3_3, TABLE_4_1, SizeDistribution, class_counts, classes,
                    normal, solid_volume, uniform)
from .placement import PACKINGS, _layer, lattice
from .regions import Box, Cylinder, Rectangle
from .deposition import _ke_reference, agitate, deposit, reserve_neighbors
from .compaction import Compaction, _geometry, _plane_index, compact, lid_compacity
from .sample import Sample, prepare_sample

__all__ = ["PRESETS", "TABLE_3_3", "TABLE_4_1", "SizeDistribution", "class_counts", "classes",
           "normal", "solid_volume", "uniform", "PACKINGS", "lattice", "Box", "Cylinder",
           "Rectangle", "agitate", "deposit", "reserve_neighbors", "Compaction", "compact",
           "lid_compacity", "Sample", "prepare_sample"]
