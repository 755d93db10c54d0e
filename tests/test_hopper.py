"""2D hopper discharge and angle of repose (thesis §4.2, ../shared/scenes.md E).

1. The automatic repose-angle measurement (dem_jax.heap) on synthetic heaps of disks of
   known slope (monodisperse and polydisperse 0.6–1.4 mm, with position noise): θ_R, the
   mean of the two sides, within 1°; each side within 1.5° (the ~d roughness of the surface
   over a 60 mm slope).
2. The hopper scene, reduced: the grains pass the trap (T_g grows) and the wet heap's angle
   exceeds the dry one's.
"""

import numpy as np
import pytest

from dem_jax import heap


def synthetic_heap(theta_left, theta_right, d_min=0.6e-3, d_max=1.4e-3, noise=0.0, seed=0,
                   width=0.14, trap=0.02, top=0.04):
    """Disks on a jittered lattice (no overlaps) filling, beside a central trap of width
    ``trap``, two residual slopes rising from the trap edges to the side walls at
    ``theta_left`` / ``theta_right`` [deg] (the surface y = tan θ · distance from the trap
    edge, capped at ``top``): every disk lies wholly under the surface. ``noise`` [m]: a
    further random shift of each disk (may then overlap a neighbour or the surface)."""
    rng = np.random.default_rng(seed)
    a = d_max * 1.02
    X, Y = np.meshgrid(np.arange(0.5 * a, width, a), np.arange(0.5 * a, top, a * np.sqrt(3) / 2))
    X = X + (np.arange(X.shape[0])[:, None] % 2) * 0.5 * a
    x = np.column_stack([X.ravel(), Y.ravel()])
    R = 0.5 * rng.uniform(d_min, d_max, len(x))
    slack = 0.5 * a - R
    x = x + rng.uniform(-1, 1, x.shape) * slack[:, None] / np.sqrt(2)
    e_l, e_r = 0.5 * (width - trap), 0.5 * (width + trap)
    t_l, t_r = np.tan(np.radians(theta_left)), np.tan(np.radians(theta_right))
    # disk wholly below the surface line: y + R / cos θ <= tan θ · distance
    below_l = (x[:, 0] < e_l) & (x[:, 1] + R * np.sqrt(1 + t_l ** 2) <= t_l * (e_l - x[:, 0]))
    below_r = (x[:, 0] > e_r) & (x[:, 1] + R * np.sqrt(1 + t_r ** 2) <= t_r * (x[:, 0] - e_r))
    keep = (below_l | below_r) & (x[:, 1] + R <= top) & (x[:, 0] - R > 0) & (x[:, 0] + R < width)
    x, R = x[keep], R[keep]
    x = x + rng.normal(0.0, noise, x.shape)
    return x, R, ((0.0, e_l), (e_r, width))


@pytest.mark.parametrize("theta_l, theta_r, d_min, d_max, noise", [
    (18.0, 18.0, 1.0e-3, 1.0e-3, 0.0),     # monodisperse, the thesis's dry angle
    (35.0, 31.0, 0.6e-3, 1.4e-3, 0.0),     # polydisperse, two different slopes
    (25.0, 28.0, 0.6e-3, 1.4e-3, 0.1e-3),  # polydisperse with 0.1 mm position noise
    (12.0, 40.0, 0.6e-3, 1.4e-3, 0.05e-3),
])
def test_repose_angle_of_a_synthetic_heap_within_one_degree(theta_l, theta_r, d_min, d_max,
                                                            noise):
    for seed in range(5):
        x, R, sides = synthetic_heap(theta_l, theta_r, d_min, d_max, noise, seed)
        r = heap.repose_angle(x, R, sides)
        left, right = r.sides
        assert left.angle == pytest.approx(theta_l, abs=1.5)
        assert right.angle == pytest.approx(theta_r, abs=1.5)
        assert r.theta == pytest.approx(0.5 * (theta_l + theta_r), abs=1.0)
        assert r.variability == pytest.approx(abs(theta_l - theta_r), abs=2.0)
        assert left.slope < 0 < right.slope  # the residual slopes go down towards the trap


@pytest.mark.parametrize("theta_l, theta_r, d_min, d_max, noise", [
    (18.0, 18.0, 1.0e-3, 1.0e-3, 0.0),
    (35.0, 31.0, 0.6e-3, 1.4e-3, 0.0),
    (12.0, 40.0, 0.6e-3, 1.4e-3, 0.05e-3),
])
def test_equivalent_angle_of_a_synthetic_heap(theta_l, theta_r, d_min, d_max, noise):
    # the triangle of equal area under the free surface: 1-2 deg low (the disks lie wholly
    # under the line, their tops ~R below it; tan bias ~ -2R/L), the two sides' difference kept
    for seed in range(3):
        x, R, sides = synthetic_heap(theta_l, theta_r, d_min, d_max, noise, seed, top=0.08)
        e = heap.equivalent_angle(x, R, sides, base=0.0)
        for got, want in zip(e.angles, (theta_l, theta_r)):
            assert -2.5 < got - want < 0.0
        assert e.variability == pytest.approx(abs(theta_l - theta_r), abs=1.0)
        assert e.theta == pytest.approx(0.5 * sum(e.angles))
    # a flat layer of one diameter over a 60 mm side: ~1 deg, not a slope
    x = np.column_stack([np.arange(0.5e-3, 0.12, 1e-3), np.full(120, 0.5e-3)])
    e = heap.equivalent_angle(x, np.full(120, 0.5e-3), ((0.0, 0.06), (0.06, 0.12)), base=0.0)
    assert e.theta < 2.0
    with pytest.raises(ValueError, match="lo < hi"):
        heap.equivalent_angle(x, np.full(120, 0.5e-3), ((0.06, 0.0), (0.06, 0.12)), base=0.0)


def test_flat_layer_has_no_measurable_slope_and_cone_flanks():
    # a flat bed: h_max - h_min below one diameter -> NaN (no measurable angle)
    rng = np.random.default_rng(1)
    x = np.column_stack([np.arange(0.5e-3, 0.1, 1e-3), np.full(100, 0.5e-3)])
    r = heap.repose_angle(x, np.full(100, 0.5e-3), ((0.0, 0.05), (0.05, 0.1)))
    assert np.isnan(r.theta) and np.isnan(r.sides[0].angle)
    # a cone (the lower heap): split at its crest, both flanks measured
    xs, Rs, _ = synthetic_heap(30.0, 30.0, seed=2, trap=1e-9)
    xs[:, 0] = np.where(xs[:, 0] < 0.07, 0.07 - xs[:, 0], 0.21 - xs[:, 0])  # mirror: a peak
    sides = heap.cone_sides(xs, Rs, 0.0, 0.14)
    assert sides[0][1] == pytest.approx(0.07, abs=3e-3)
    r = heap.repose_angle(xs, Rs, sides)
    assert r.theta == pytest.approx(30.0, abs=1.0)
    with pytest.raises(ValueError, match="fractions"):
        heap.side_slope(r.xc, r.h, fractions=(0.8, 0.2))


# 2. The scene (engine="auto", as users run it: the native engine), reduced from the shipped
#    hopper_quick.toml: 250 disks twice the thesis's size (1.2–2.8 mm, so the capillary
#    Bond number is 4x lower and a 9 d deep deposit already flows) in a 60 mm box with a
#    25 mm trap, no attraction phase, dt = 20 % of the critical step, up to 0.3 s of flow;
#    dry against w = 0.5 %, in float32 (what the command runs).

QUICK = [("sample.n", 250), ("sample.d_min", 1.2e-3), ("sample.d_max", 2.8e-3),
         ("box.floor_d", 2e-3), ("box.width", 0.06), ("box.trap", 0.025),
         ("box.lower_height", 0.03), ("deposit.attraction_steps", 0),
         ("contact.dt_fraction", 0.2), ("deposit.max_time", 0.15), ("flow.duration", 0.3),
         ("flow.min_time", 0.1), ("flow.stabilize", 0.005), ("output.engine", "auto"),
         ("output.vtu", False),
         ("output.progress", False)]


@pytest.fixture(scope="module")
def hopper_runs(tmp_path_factory):
    from dem_jax import config
    out = tmp_path_factory.mktemp("hopper")
    # one kernel thread: the discharge is chaotic and the native kernel's sums depend on the
    # thread count (2 threads: other heaps, 33.7 deg dry / 43.6 deg wet against 24.4 / 63.6
    # on 1), so the heap angles asserted below are one reproducible sample
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEM_JAX_THREADS", "1")
        res = config.run("hopper_quick.toml", out=str(out), overrides=QUICK, progress=False)
    return {r["w"]: r for r in res}, out


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:dt = .* exceeds 10% of the contact duration")
def test_hopper_grains_pass_the_trap_and_the_wet_heap_is_steeper(hopper_runs):
    import h5py
    runs, out = hopper_runs
    dry, wet = runs[0.0], runs[0.005]
    for r in (dry, wet):
        print(f"w = {r['w']}: theta_R = {r['theta_R']:.1f} +- {r['theta_variability']:.1f} deg "
              f"({r['theta_left']:.1f} / {r['theta_right']:.1f}), theta_eq = {r['theta_eq']:.1f}, "
              f"T_g = {r['T_g_final']:.3f}, "
              f"eta rest/flow = {r['eta_rest']:.2f}/{r['eta_flow']:.2f}, t_end = "
              f"{r['t_end']:.3f} s, at rest {r['at_rest']}, {r['wall_s']:.0f} s")
    assert dry["engine"] == "native" and wet["engine"] == "native"
    with h5py.File(out / "w=0" / "hopper.h5") as f:
        Tg, Q, v2 = f["T_g"][()], f["Q"][()], f["v2"][()]
    assert Tg[0] < 0.05 < 0.2 < Tg[-1]          # the grains pass the trap: T_g grows
    assert np.all(np.diff(Tg) >= 0)             # every passed grain stays below
    assert Q.max() > 0 and v2.max() > 3 * v2[-1]   # a flow, slowing down
    assert dry["eta_rest"] == 0.0 and wet["eta_rest"] > 0.1  # eq. 3.9: dry has no tension
    assert wet["V_b"] > 0
    assert dry["S_t"] == pytest.approx(6.53e4, rel=0.01)  # table 4.4's K_t, recorded
    assert np.isfinite(dry["theta_R"]) and np.isfinite(wet["theta_R"])
    assert wet["theta_R"] > dry["theta_R"] + 5.0
    assert wet["theta_eq"] > dry["theta_eq"] + 3.0  # the integral measure agrees
    assert (out / "repose.csv").exists()


def test_hopper_config_validation_and_geometry():
    from dem_jax import config
    from dem_jax.scenes import hopper
    with pytest.raises(config.ConfigError, match="cohesion.w"):
        config.load("hopper_quick.toml", [("cohesion.w", 0.5)])
    cfg = config.load("hopper.toml")
    assert cfg["sample"]["n"] == 5000 and cfg["box"]["width"] == 0.14
    with pytest.raises(ValueError, match="box.trap"):
        hopper.check(config.load("hopper.toml", [("box.trap", 0.139)]))
    geo = hopper.geometry(cfg)
    lo, hi = geo["gap"]
    assert 0.02 <= hi - lo < 0.02 + 2e-3  # the clear gap between floor disks
    assert geo["door"][0] < lo and geo["door"][1] > hi  # the door covers it
    xf, r = hopper.floor_disks(cfg)
    assert np.all(np.diff(xf[xf[:, 0] < lo, 0]) == pytest.approx(2 * r))


@pytest.mark.parametrize("name, n_runs", [("hopper.toml", 6), ("hopper_uniform.toml", 12),
                                          ("hopper_quick.toml", 2)])
def test_shipped_hopper_configs_validate(name, n_runs):
    from dem_jax import config
    from dem_jax.scenes import hopper
    cfg = config.load(name)
    assert cfg["scene"] == "hopper"
    runs = config.runs(cfg)
    assert len(runs) == n_runs
    for _, c in runs:
        hopper.check(c)
