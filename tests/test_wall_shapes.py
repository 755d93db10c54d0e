"""Wall shapes (thesis §2.3.5.1, fig. 2.24; §4.2 fig. 4.11): contact distance and normal
against planes, cylinders (inside and outside), shear-box halves (cylinder face, rim, plate)
and 2D segments / polylines; equilibrium on each kind; a grain bouncing in a drum; the
moment on a wall; kinds absent from the trace; periodic images; a two-compartment hopper
whose trap opens at t0. Cylinders, shear boxes and segments are JAX-engine walls: the runs
pin ``engine="jax"``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dem_jax as dj
from dem_jax import drivers as Dr
from dem_jax import walls as W

R = 1e-3


def dist(walls, x, r=R, space=None):
    D, n = W.distances(walls, np.atleast_2d(x), r, space)
    return np.asarray(D), np.asarray(n)


def frame(axis):
    """Two unit vectors normal to ``axis`` (3D)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    return a, e1, np.cross(a, e1)


# --- distances and normals -----------------------------------------------------------------


def test_plane_distance():
    w = dj.plane_walls([[0.0, 1.0, 0.0]], [[0.0, 2.0, 0.0]])
    D, n = dist(w, [0.3, 1.5, -2.0])
    np.testing.assert_allclose(D[0, 0], 0.5 - R)
    np.testing.assert_allclose(n[0, 0], [0, 1, 0])
    assert dj.plane_walls([[0.0, 0, 0]], [[0, 1.0, 0]]).kinds == ("plane",)


def test_cylinder_inside_and_outside():
    p = np.array([0.01, -0.02, 0.03])
    a, e1, e2 = frame([1.0, 2.0, 3.0])
    Rc = 5 * R
    th = np.linspace(0, 2 * np.pi, 7)
    radial = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
    for rho in (0.0, 1.5 * R, 3.9 * R):  # inside, any height along the infinite axis
        x = p + rho * radial + 7 * R * a
        D, n = dist(dj.cylinder_wall(p, a, Rc), x)
        np.testing.assert_allclose(D[:, 0], Rc - rho - R, rtol=1e-12)
        if rho > 0:
            np.testing.assert_allclose(n[:, 0], -radial, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(n[:, 0], axis=1), 1.0)
    out = dj.cylinder_wall(p, a, Rc, inside=False)
    for rho in (5.5 * R, 9 * R):
        D, n = dist(out, p + rho * radial - 3 * R * a)
        np.testing.assert_allclose(D[:, 0], rho - Rc - R, rtol=1e-12)
        np.testing.assert_allclose(n[:, 0], radial, atol=1e-12)
    # a grain that crossed the container wall is pushed back inside (signed distance)
    D, n = dist(dj.cylinder_wall(p, a, Rc), p + 5.2 * R * radial[1])
    np.testing.assert_allclose(D[0, 0], -0.2 * R - R, rtol=1e-10)
    np.testing.assert_allclose(n[0, 0], -radial[1], atol=1e-12)
    # finite rod: flat end face and circular edge; finite container tube: outer face
    rod = dj.cylinder_wall(p, a, Rc, inside=False, height=10 * R)
    D, n = dist(rod, p + 2 * R * radial[2] + 12 * R * a)
    np.testing.assert_allclose(D[0, 0], 2 * R - R, rtol=1e-12)
    np.testing.assert_allclose(n[0, 0], a, atol=1e-12)
    D, n = dist(rod, p + 8 * R * radial[2] - 4 * R * a)
    np.testing.assert_allclose(D[0, 0], 5 * R - R, rtol=1e-12)
    np.testing.assert_allclose(n[0, 0], (3 * radial[2] - 4 * a) / 5, atol=1e-12)
    tube = dj.cylinder_wall(p, a, Rc, height=10 * R, thickness=R)
    D, n = dist(tube, p + 8 * R * radial[3] + 5 * R * a)
    np.testing.assert_allclose(D[0, 0], 2 * R - R, rtol=1e-12)
    np.testing.assert_allclose(n[0, 0], radial[3], atol=1e-12)
    assert tube.kinds == ("cylinder",)


@pytest.mark.parametrize("up", [False, True])
def test_shear_box_three_cases_and_transitions(up):
    c = np.array([0.0, 0.01, 0.0])
    Rc, H = 10 * R, 6 * R
    box = dj.shear_box_half(c, Rc, H, up=up, plate_radius=30 * R)
    s = -1.0 if up else 1.0  # the grains' side of the plate along +Y
    ey, ex = np.array([0, 1.0, 0]), np.array([1.0, 0, 0])
    cases = {  # (ρ, z) of the grain centre -> (distance, normal, case)
        "a: cylinder": ((7 * R, -s * 3 * R), 3 * R, -ex, W.FACE_U),
        "b: rim": ((7 * R, s * 4 * R), 5 * R, (-3 * ex + s * 4 * ey) / 5, W.EDGE),
        "c: plate": ((15 * R, s * 2 * R), 2 * R, s * ey, W.FACE_V),
    }
    for name, ((rho, z), d, n_want, case) in cases.items():
        D, n = dist(box, c + rho * ex + z * ey)
        np.testing.assert_allclose(D[0, 0], d - R, rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(n[0, 0], n_want, atol=1e-12, err_msg=name)
        # the same through the primitives, with the case that applies
        rho_, z_, _ = W.axial_frame(jnp.asarray(rho * ex + z * ey), jnp.asarray(ey))
        size = np.asarray(box.size[0])
        got = W.section_box(rho_, z_, *size)
        assert int(got[3]) == case, name
    # exactly at the transitions a|b (z = 0, ρ < R_c), b|c (ρ = R_c, on the grains' side),
    # and on the rim: D_n continuous, the normal too
    for rho, z, dr, dz in ((7 * R, 0.0, 0, 1), (Rc, s * 3 * R, 1, 0), (Rc, 0.0, 1, 1)):
        x0 = c + rho * ex + z * ey
        D0, n0 = dist(box, x0)
        for e in (1e-9, -1e-9):
            D1, n1 = dist(box, x0 + e * (dr * ex + s * dz * ey))
            assert abs(D1[0, 0] - D0[0, 0]) <= 1.5e-9
            if z != 0.0 or rho != Rc:
                np.testing.assert_allclose(n1[0, 0], n0[0, 0], atol=1e-6)
    D, _ = dist(box, c + Rc * ex)  # centre on the rim itself
    np.testing.assert_allclose(D[0, 0], -R, atol=1e-15)


def _brute_distance_2d(pts, polys):
    """Distance from points (M, 2) to the union of polylines (dense sampling, exact at
    vertices and on the segments' closest points)."""
    best = np.full(len(pts), np.inf)
    for poly in polys:
        for a, b in zip(poly[:-1], poly[1:]):
            t = np.clip(((pts - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
            best = np.minimum(best, np.linalg.norm(pts - (a + t[:, None] * (b - a)), axis=1))
    return best


def test_segments_interior_ends_and_polyline_joints():
    seg = dj.segments([[0.0, 0.0]], [[4 * R, 0.0]])
    for x, d, n in (([1 * R, 2 * R], 2 * R, [0, 1]), ([3 * R, -1.5 * R], 1.5 * R, [0, -1]),
                    ([-3 * R, 4 * R], 5 * R, [-0.6, 0.8]), ([7 * R, -4 * R], 5 * R, [0.6, -0.8])):
        D, nn = dist(seg, x)
        np.testing.assert_allclose(D[0, 0], d - R, rtol=1e-12)
        np.testing.assert_allclose(nn[0, 0], n, atol=1e-12)
    thick = dj.segments([[0.0, 0.0]], [[4 * R, 0.0]], thickness=0.4 * R)
    np.testing.assert_allclose(dist(thick, [R, 2 * R])[0][0, 0], 2 * R - 0.2 * R - R, rtol=1e-12)
    # polyline: a collinear joint, a convex one, a concave corner; wherever a grain is, the
    # nearest valid contact is the true distance to the polyline, and no joint answers twice
    pts = np.array([[0, 0], [4, 0], [8, 0], [11, 3], [11, 8]]) * R
    poly = dj.polyline(pts)
    assert poly.n == 4 and poly.kinds == ("segment",) * 4
    g = np.stack(np.meshgrid(np.linspace(-3, 14, 69), np.linspace(-4, 11, 61)), -1).reshape(-1, 2) * R
    D, _ = dist(poly, g)
    valid = D < 0.5 * W.NO_CONTACT
    np.testing.assert_allclose(np.where(valid, D, np.inf).min(1), _brute_distance_2d(g, [pts]) - R,
                               rtol=0, atol=1e-12)
    # one contact per joint: two segments answer only in the concave corner, where the grain
    # touches two faces; on the vertex line of the collinear joint exactly one answers
    left = (g[:, 0] < 8 * R - 1e-12) & (np.abs(g[:, 0] - 4 * R) > 1e-12)
    np.testing.assert_array_equal(valid[left, 0:2].sum(1), 1)  # the collinear pair
    D, _ = dist(poly, [[4 * R, 0.9 * R], [4 * R, -0.9 * R]])
    assert (D[:, :2] < 0).sum() == 2 and np.all((D[:, :2] < 0).sum(1) == 1)
    # convex joint at (8, 0) seen from below-right: the vertex answers once (segment 2's)
    D, n = dist(poly, [[9 * R, -1.2 * R]])
    np.testing.assert_array_equal(D[0] < 0.5 * W.NO_CONTACT, [False, False, True, False])
    np.testing.assert_allclose(D[0, 2], np.hypot(1, 1.2) * R - R, rtol=1e-12)
    # closed polygon: the first vertex too
    sq = dj.polyline([[0, 0], [1, 0], [1, 1], [0, 1]], closed=True)
    assert sq.n == 4
    D, _ = dist(sq, [[-0.1, -0.1]], r=0.2)
    assert (D[0] < 0.5 * W.NO_CONTACT).sum() == 1


@pytest.mark.parametrize("name", ["cylinder_in", "cylinder_out", "shear_box", "segment"])
def test_normal_is_gradient_of_distance(name):
    """n = ∇_x D_n away from the ties (gradients finite through every primitive)."""
    rng = np.random.default_rng(4)
    if name == "segment":
        w = dj.polyline(np.array([[0, 0], [4, 0], [8, 3]]) * R, thickness=0.2 * R)
        x = rng.uniform(-3 * R, 10 * R, (300, 2))
    else:
        w = {"cylinder_in": dj.cylinder_wall([0, 0, 0], [0, 1, 1], 5 * R, height=8 * R),
             "cylinder_out": dj.cylinder_wall([0, 0, 0], [0, 1, 1], 5 * R, inside=False, height=8 * R),
             "shear_box": dj.shear_box_half([0, 0, 0], 5 * R, 6 * R, up=False, plate_radius=9 * R)}[name]
        x = rng.uniform(-12 * R, 12 * R, (300, 3))
    D, n = dist(w, x)
    k = D.argmin(1)
    ok = D.min(1) < 0.5 * W.NO_CONTACT
    grad = jax.vmap(jax.grad(lambda xi: W.distances(w, xi[None], R)[0].min()))(jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(grad)[ok], n[np.arange(len(x)), k][ok], atol=1e-9)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_periodic_images():
    L = 20 * R
    space2 = dj.mono_periodic((0.0, -L), (L, L), axis=0)
    floor = dj.segments([[0.0, 0.0]], [[L, 0.0]])  # one period long
    D, n = dist(floor, [[0.02 * L, 0.9 * R], [0.98 * L, 0.9 * R], [1e-9, 0.9 * R]], space=space2)
    np.testing.assert_allclose(D[:, 0], -0.1 * R, rtol=1e-9)
    space3 = dj.mono_periodic((0.0, 0.0, 0.0), (L, L, L), axis=0)
    cyl = dj.cylinder_wall([0.1 * L, 0, 0], [0, 1, 0], 0.25 * L)
    D, n = dist(cyl, [[0.95 * L, 0.3 * L, 0.0]], space=space3)  # image at x = −0.05 L
    np.testing.assert_allclose(D[0, 0], 0.25 * L - 0.15 * L - R, rtol=1e-12)
    np.testing.assert_allclose(n[0, 0], [1, 0, 0], atol=1e-12)


def test_constructor_validation():
    with pytest.raises(ValueError, match="radius"):
        dj.cylinder_wall([0, 0, 0], [0, 1, 0], -1.0)
    with pytest.raises(ValueError, match="axis"):
        dj.cylinder_wall([0, 0, 0], [0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="thickness"):
        dj.cylinder_wall([0, 0, 0], [0, 1, 0], 1.0, inside=False, thickness=2.0)
    with pytest.raises(ValueError, match="plate_radius"):
        dj.shear_box_half([0, 0, 0], 1.0, 1.0, plate_radius=0.5)
    with pytest.raises(ValueError, match="2D only"):
        dj.segments([[0, 0, 0]], [[1, 0, 0]])
    with pytest.raises(ValueError, match="non-zero length"):
        dj.polyline([[0, 0], [0, 0], [1, 0]])
    with pytest.raises(ValueError, match="at least"):
        dj.polyline([[0, 0], [1, 0]], closed=True)
    both = dj.cylinder_wall([0, 0], [0, 1], 1.0) + dj.segments([[0, 0]], [[1, 0]])
    assert both.kinds == ("cylinder", "segment") and both.size.shape == (2, 4)


# --- engine: equilibrium, drum, moments, trace -----------------------------------------------

NORMAL_ONLY = dj.InteractionModel("linear", dj.Damping())


@pytest.mark.slow
def test_grain_resting_on_each_kind_3d():
    """A grain on each kind settles at the overlap m g / K_n (walls in arbitrary order)."""
    K = 1e3
    tube = dj.cylinder_wall([0.1, 5 * R, -5 * R], [0, 0, 1], 3 * R, height=10 * R, thickness=R)
    rod = dj.cylinder_wall([0.2, 5 * R, -5 * R], [0, 0, 1], 2 * R, inside=False, height=10 * R)
    floor = dj.plane_walls([[0.4, 0.0, 0.0]], [[0, 1.0, 0]])  # y < 0 for all the grains
    box = dj.shear_box_half([0.3, 0.01, 0.0], 3 * R, 3 * R, up=False, plate_radius=10 * R)
    walls = tube + rod + floor + box  # groups reordered internally
    x = np.array([[0.1, 3 * R, 0], [0.2, 8 * R, 0], [0.4, R, 0], [0.3 + 5 * R, 0.01 + R, 0]])
    P = dj.make_particles(x, R, density=2500.0)
    sim = dj.Simulation.create(P, NORMAL_ONLY, dict(K_n=K, alpha_n=0.9), walls=walls,
                               engine="jax")
    sim.run(2000, every=2000, fields=("t",), progress=False)
    xf = np.asarray(sim.state.particles.x)
    D, _ = dist(walls, xf)
    want = float(P.mass[0]) * 9.81 / K
    np.testing.assert_allclose(-D[np.arange(4), [0, 1, 2, 3]], want, rtol=1e-6)
    np.testing.assert_allclose(xf[:, [0, 2]], x[:, [0, 2]], atol=1e-15)  # straight down
    # reaction on each wall: the grain's weight, straight down
    np.testing.assert_allclose(np.asarray(sim.state.wall_force)[:, 1], -float(P.mass[0]) * 9.81,
                               rtol=1e-6)


@pytest.mark.slow
def test_grain_resting_on_segments_2d():
    """2D disks on a segment and on a polyline just past (0.1 µm) two collinear joints:
    a joint is counted once (overlap m g / K_n, not half of it)."""
    K = 1e4
    walls = dj.segments([[0.0, 0.0]], [[0.01, 0.0]]) + dj.polyline(
        [[0.02, 0], [0.025, 0], [0.03, 0], [0.035, 0]])
    x = np.array([[0.004, R], [0.025 + 1e-7, R], [0.03 - 1e-7, R]])
    P = dj.make_particles(x, R, density=2500.0)
    sim = dj.Simulation.create(P, NORMAL_ONLY, dict(K_n=K, alpha_n=0.9), walls=walls,
                               engine="jax")
    sim.run(2000, every=2000, fields=("t",), progress=False)
    D, _ = dist(walls, np.asarray(sim.state.particles.x))
    want = float(P.mass[0]) * 9.81 / K
    np.testing.assert_allclose(-D[0, 0], want, rtol=1e-6)
    np.testing.assert_allclose(-D[1, 2], want, rtol=1e-6)  # past the joint: the next face
    np.testing.assert_allclose(-D[2, 2], want, rtol=1e-6)  # before it: the previous face
    assert D[1, 1] > 0.5 * W.NO_CONTACT and D[2, 3] > 0.5 * W.NO_CONTACT


@pytest.mark.slow
def test_grain_bouncing_in_a_drum_stays_inside():
    Rc = 8 * R
    drum = dj.cylinder_wall([0, 0, -5 * R], [0, 0, 1], Rc, height=10 * R)
    P = dj.make_particles([[2 * R, 0.0, 0.0]], R, density=2500.0, velocity=[[0.4, 0.25, 0.0]],
                          angular_velocity=[[0, 0, 30.0]])
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    sim = dj.Simulation.create(P, laws, dict(K_n=1e4, alpha_n=0.1, mu=0.4, K_t=3e3), walls=drum,
                               engine="jax")
    n = 20_000
    r = sim.run(n, every=20, fields=("x", "wall_force"), progress=False)
    x = r["x"][:, 0]
    rho = np.hypot(x[:, 0], x[:, 1])
    assert rho.max() + R - Rc < 0.05 * R  # never deeper than 5 % of R into the wall
    assert rho.max() + R - Rc > 0  # it did hit the wall
    np.testing.assert_array_equal(x[:, 2], 0.0)
    assert np.abs(r["wall_force"]).max() > 0
    ang = np.unwrap(np.arctan2(x[:, 1], x[:, 0]))
    assert np.ptp(ang) > 0.5  # it travelled round the drum


@pytest.mark.parametrize("dim", [3, 2])
def test_wall_torque_is_r_cross_f(dim):
    """One contact (on the shear box's rim in 3D, a segment's end in 2D): the moment on the
    wall about its point is (contact point − point) × (force on the wall)."""
    K = 1e4
    if dim == 3:
        c = np.array([0.001, 0.002, -0.003])
        walls = dj.shear_box_half(c, 5 * R, 4 * R, up=False)
        rim = c + 5 * R * np.array([0.6, 0, 0.8])
        x = rim + 0.9 * R * np.array([-0.6 * 0.6, 0.8, -0.6 * 0.8])
        q = rim
    else:
        a = np.array([0.001, 0.002])
        walls = dj.segments([a], [a + [4 * R, 3 * R]])
        q = a + [4 * R, 3 * R]
        x = q + 0.8 * R * np.array([0.6, 0.8])
    P = dj.make_particles([x], R, density=2500.0)
    sim = dj.Simulation.create(P, NORMAL_ONLY, dict(K_n=K, alpha_n=0.3), walls=walls,
                               gravity=np.zeros(dim), engine="jax")
    nrm = (x - q) / np.linalg.norm(x - q)
    delta = R - np.linalg.norm(x - q)
    f_wall = -K * delta * nrm
    np.testing.assert_allclose(np.asarray(sim.state.wall_force[0]), f_wall, rtol=1e-10)
    arm = x - R * nrm - np.asarray(walls.point[0])
    want = np.cross(arm, f_wall) if dim == 3 else [arm[0] * f_wall[1] - arm[1] * f_wall[0]]
    np.testing.assert_allclose(np.asarray(sim.state.wall_torque[0]), want, rtol=1e-10,
                               atol=1e-12 * np.abs(want).max())
    assert np.abs(want).max() > 0


def test_absent_kinds_are_not_traced(monkeypatch):
    calls = []

    def spy(name):
        fn = W._GEOMETRY[name]

        def wrapped(*a):
            calls.append(name)
            return fn(*a)
        return wrapped

    for k in ("cylinder", "segment"):
        monkeypatch.setitem(W._GEOMETRY, k, spy(k))
    # the shear box keeps its (shared) geometry object, so it forms its own group here
    P = dj.make_particles([[0.0, R]], R, density=2500.0)

    def trace(walls):
        sim = dj.Simulation.create(P, NORMAL_ONLY, dict(K_n=1e3, alpha_n=0.3), walls=walls)
        s = sim.state
        calls.clear()
        jax.make_jaxpr(W.wall_forces, static_argnums=0)(
            sim.model, sim.params, s.particles, s.walls, s.particles.mass, s.particles.v,
            s.particles.w, s.wall_pair)
        return sorted(set(calls))

    plane = dj.plane_walls([[0, 0.0]], [[0, 1.0]])
    assert trace(plane) == []
    assert trace(plane + dj.segments([[0, 0.0]], [[1, 0.0]])) == ["segment"]
    assert trace(plane + dj.cylinder_wall([0, 0.0], [0, 1.0], 0.1)) == ["cylinder"]


# --- the two-compartment hopper of fig. 4.11 -------------------------------------------------


@pytest.mark.slow
def test_hopper_trap_opens_at_t0():
    """48 disks settle in the upper compartment on a closed trap; the trap slides away at
    t0 (drivers.after) and the grains flow into the lower compartment (fig. 4.11)."""
    mm = 1e-3
    half, gap, top, bottom = 15 * mm, 5 * mm, 24 * mm, -30 * mm
    walls = (dj.polyline([[-half, top], [-half, 0], [-gap, 0]])
             + dj.polyline([[gap, 0], [half, 0], [half, top]])
             + dj.polyline([[-half, 0], [-half, bottom], [half, bottom], [half, 0]]))
    dt, t0, v_trap, y_trap = 2e-5, 0.08, 0.5, -1.1 * mm  # slit 1.1 mm < smallest diameter
    trap = dj.segments([[-gap - 2 * mm, y_trap]], [[gap + 2 * mm, y_trap]])
    trap = Dr.drive(trap, x=Dr.after(v_trap, t0), y="fixed")
    walls = walls + trap
    rng = np.random.default_rng(0)
    gx, gy = np.meshgrid(np.arange(12), np.arange(4))
    x = np.stack([-13.2 * mm + 2.4 * mm * gx.ravel(), 2 * mm + 2.5 * mm * gy.ravel()], 1)
    P = dj.make_particles(x, rng.uniform(0.85, 1.15, len(x)) * mm, density=2500.0)
    laws = dj.InteractionModel("linear", dj.Damping(), tangential="spring_slider")
    sim = dj.Simulation.create(P, laws, dict(K_n=2e5, alpha_n=0.3, mu=0.3, K_t=5e4),
                               walls=walls, dt=dt, capacity_multiplier=4.0, engine="jax")
    fields = ("t", "x", "v", "wall_point")  # the same record in both runs: one compilation
    r1 = sim.run(3500, every=500, fields=fields, progress=False)  # t0 − 0.01 s
    xb, vb = r1["x"][-1], r1["v"][-1]
    assert np.all(xb[:, 1] > y_trap), "a grain passed the closed trap"
    assert np.all(np.abs(xb[:, 0]) < half)
    assert np.abs(vb).max() < 0.01  # at rest on the floor and the trap
    assert (np.abs(xb[:, 0]) < gap).sum() >= 3  # some rest on the trap
    np.testing.assert_array_equal(r1["wall_point"][:, -1], np.tile([-gap - 2 * mm, y_trap], (7, 1)))
    r2 = sim.run(6000, every=500, fields=fields, progress=False)
    xa = r2["x"][-1]
    fell = xa[:, 1] < y_trap - 2 * mm
    assert fell.sum() >= 10, f"only {fell.sum()} grains flowed through the trap"
    assert np.all(np.abs(xa[:, 0]) < half) and np.all(xa[:, 1] > bottom)
    t = r2["t"]
    np.testing.assert_allclose(r2["wall_point"][:, -1, 0], -gap - 2 * mm + v_trap * (t - t0),
                               atol=1e-12)
