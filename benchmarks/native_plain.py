"""Native throughput of a scene without clumps, to compare two checkouts' kernels (A/B of
the plain path): the traffic_quick deposit (soil and base, uniform cohesion F° = 10 N, no
shoe) at rest under gravity, float32, in calls of 1000 steps after 1000 warm-up steps.

Usage: DEM_JAX_THREADS=1 PYTHONPATH=<checkout> python benchmarks/native_plain.py
       out/tq_native/traffic_texture_<key>.npz 40000
(the texture of a `dem-jax run traffic_quick.toml --out out/tq_native`); alternate the
checkouts a few times on a loaded machine. Prints the particle-steps per CPU second."""
import os, sys, time
import numpy as np
import dem_jax as dj
from dem_jax import config
from dem_jax.scenes import traffic
cfg = config.runs(config.load("traffic_quick.toml"))[0][1]
tex = dict(np.load(sys.argv[1]))
P = dj.make_particles(tex["x"], tex["R"], density=2500.0, blocked=tex["fixed"], dtype=np.float32)
sim = dj.Simulation.create(P, laws=traffic.laws(), species=traffic.species(cfg, 10.0, shoe=False),
                           space=traffic.space(cfg, float(tex["x"][:, 1].max()) + 0.02),
                           dt_fraction=0.025, engine="native")
sim.run(1000, every=1000, fields=("t",), progress=False)
n = int(sys.argv[2])
c0, w0 = time.process_time(), time.perf_counter()
sim.run(n, every=1000, fields=("t",), progress=False)
float(sim.state.t)
c, w = time.process_time() - c0, time.perf_counter() - w0
print(f"{os.path.dirname(os.path.dirname(dj.__file__))} N={P.n} steps={n} cpu={c:.3f}s wall={w:.2f}s "
      f"Mps_cpu={P.n * n / c / 1e6:.2f} load={os.getloadavg()[0]:.1f}", flush=True)
