"""δt / K_t study of a direct shear scene file on one common texture (issue 13).

The stick branch of the regularized Coulomb law is explicitly stable for S = K_t δt (c₁ + c₂)
< 2 (:func:`dem_jax.timestep.tangential_stability`). This script prepares the texture of a
scene file once (with ``--texture`` overrides: the shipped setting by default) and shears
it with each variant's overrides (time step, K_t, ...), so that the variants differ by the
shear phase only and not by their texture's chaos. Each variant runs the file's campaign
(e.g. dry and wet) one run after the other in this process (one heavy job).

    python benchmarks/shear_dt_study.py low_stress_shear_quick.toml --out out/dt_study \
        --texture sample.seed=1 \
        --variant 'ref:contact.dt=1e-6,contact.K_t=0.25' \
        --variant 'ship:' --variant 'stable:contact.K_t=0.09'

Prints one line per run (variant, run, δt [s], K_t [N·s/m], S, τ_steady ± block s.e. [Pa],
Δh [m], wall [s]) and writes ``study.json`` in ``--out``. ``S`` is the largest stick number
of the run's Simulations (their set-up check).
"""

from __future__ import annotations

import argparse
import json
import os
import time


def main(argv=None):
    from dem_jax import config
    from dem_jax import simulation

    seen = []  # the largest S of each Simulation.create (its tangential check)
    check = simulation.check_tangential_stability

    def recording(rows, *args, **kw):
        seen.append(max((r["S"] for r in rows), default=0.0))
        return check(rows, *args, **kw)
    simulation.check_tangential_stability = recording

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--out", required=True)
    ap.add_argument("--texture", action="append", default=[],
                    help="override of the texture's config (KEY=VALUE), also applied to "
                    "every variant")
    ap.add_argument("--variant", action="append", default=[],
                    help="LABEL:KEY=VALUE,KEY=VALUE (overrides of the shear runs)")
    a = ap.parse_args(argv)
    path = a.config if os.path.exists(a.config) else os.path.join(config.configs_dir(),
                                                                  a.config)
    os.makedirs(a.out, exist_ok=True)
    base = config.load(path, a.texture + ["output.vtu=false", "output.plots=false"])
    mod = config.scene_module(base["scene"])
    first = config.runs(base)[0][1]
    t0 = time.perf_counter()
    tex = mod.prepare_texture(first, cache_dir=a.out, progress=False)
    print(f"texture: phi = {tex['phi']:.4f}, {time.perf_counter() - t0:.1f} s", flush=True)
    if mod.__name__.endswith("casagrande"):  # its run_config prepares its own texture
        mod.prepare_texture = lambda cfg, cache_dir=None, progress=True: tex
        run = mod.run_config
    else:
        def run(c, d, progress=False):
            return mod.run_config(c, d, progress=progress, tex=tex)
    rows = []
    out_json = os.path.join(a.out, "study.json")
    if os.path.exists(out_json):
        with open(out_json) as f:
            rows = json.load(f)
    done = {(r["variant"], r["run"]) for r in rows}
    for spec in a.variant:
        label, _, over = spec.partition(":")
        over = [o for o in over.split(",") if o]
        cfg = config.load(path, a.texture + over + ["output.vtu=false", "output.plots=false"])
        for name, c in config.runs(cfg):
            if (label, name) in done:
                continue
            d = os.path.join(a.out, label, name or "run")
            os.makedirs(d, exist_ok=True)
            seen.clear()
            s = run(c, d, progress=False)
            S = max(seen, default=float("nan"))
            r = dict(variant=label, run=name, overrides=over, dt=s["dt"],
                     K_t=c["contact"]["K_t"], S=S, tau=s["tau_steady"],
                     tau_se=s["tau_se_blocks"], tau_scatter=s["tau_scatter"],
                     tau_peak=s["tau_peak"], dh=s["dh_final"], I=s["inertial_number"],
                     Z_L=s.get("Z_L", 0.0), steps=s["steps"], wall_s=s["wall_s"],
                     texture_phi=tex["phi"])
            rows.append(r)
            with open(out_json, "w") as f:
                json.dump(rows, f, indent=1)
            print(f"{label:10s} {name:14s} dt={r['dt']:.3g} K_t={r['K_t']:.4g} S={S:.3g} "
                  f"tau={r['tau']:.1f} +- {r['tau_se']:.1f} Pa dh={r['dh'] * 1e3:.3f} mm "
                  f"wall={r['wall_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
