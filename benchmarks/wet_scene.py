"""Section ``wet_scene``: YADE's viscelcap_wet against dem_jax's copy of it.

YADE 2023.02a ``bench_yade.py viscelcap_wet`` (Soulié bridges, V_b = 1e-12 m³, γ = 0.072 N/m,
θ = 0, formed at contact during the warm-up, then every radius shrunk by 3 % so that the
bridges are stretched; ``-j1`` / ``-j2`` pinned by ``taskset``) and dem_jax's native engine
(``peer_throughput --wet``, float32 and float64, 1 and 2 cores) on the same settled bed and the
same timed steps (throughput.wet_rows; the rows' case is ``wet_scene``, ratio_yade_1/2 the
throughput over YADE's -j1/-j2 of this run). YADE runs only with ``--peers`` and ``yade`` on
PATH. ``benchmarks/side_by_side.py --wet`` interleaves the two over rounds (a shared machine).
"""

from __future__ import annotations

from pathlib import Path

import bench_common as bc
import throughput as tp


def run(quick: bool, *, out="out/bench", peers=False, log=print, **_) -> list[dict]:
    ns = tp.WET_NS_QUICK if quick else tp.WET_NS_FULL
    packs = bc.ensure_packs(ns, Path(out) / "packs", log=log)
    if packs is None:
        log("  wet_scene: packs missing and LAMMPS not installed: section skipped")
        return [dict(case="skipped", note="no pack_N.xyzr and no lmp to make them")]
    return tp.wet_rows(packs, quick, peers, log=log)
