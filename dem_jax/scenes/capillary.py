"""Capillary force–distance curves of the Soulié law (thesis fig. 2.12; Appendix B fig. 7).

``dem-jax capillary OUT.png`` (or ``python -m dem_jax.scenes.capillary OUT.png``) plots F_coh(D_n) for a few bridge volumes
between two 1 mm grains (water, θ = 0), each curve ending at its Lian rupture distance
(eq. 2.11).
"""

from __future__ import annotations

import jax
import numpy as np

from ..laws.cohesion import capillary_force, capillary_rupture_distance


def curves(R1=5e-4, R2=5e-4, volumes=(1e-13, 1e-12, 1e-11, 5e-11), theta=0.0, gamma=0.073,
           n=300):
    """{V: (D_n [m], F_coh [N])} from slight overlap to the rupture distance."""
    out = {}
    for V in volumes:
        D_r = float(capillary_rupture_distance(V, theta))
        D = np.linspace(-0.05 * D_r, D_r, n)
        out[V] = (D, np.asarray(capillary_force(D, R1, R2, V, theta, gamma)))
    return out


def plot(path, **kw):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for V, (D, F) in curves(**kw).items():
        ax.plot(D * 1e6, -F * 1e3, label=f"V = {V:.0e} m³")
        ax.plot([D[-1] * 1e6] * 2, [-F[-1] * 1e3, 0.0], "k:", lw=0.8)
    ax.set_xlabel(r"gap $D_n$ [µm]")
    ax.set_ylabel(r"$-F_{coh}$ [mN]")
    ax.set_title("Soulié capillary force, two 1 mm grains, water, θ = 0")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_cli(a):
    """``dem-jax capillary [OUT.png]``: the curves in float64."""
    import os
    jax.config.update("jax_enable_x64", True)
    if os.path.dirname(a.out):
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
    print(f"figure: {plot(a.out)}")
    return 0


def main(argv=None):
    """``python -m dem_jax.scenes.capillary [OUT.png]`` = ``dem-jax capillary ...``."""
    from ..cli import scene_main
    return scene_main("capillary", argv)


if __name__ == "__main__":
    raise SystemExit(main())
