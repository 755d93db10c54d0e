"""A differentiable calibration objective from direct shear runs (thesis §3.3, Appendix B).

One evaluation runs the shear test of a scene config (:mod:`dem_jax.scenes.direct_shear`) at
every normal stress σ_k [Pa] of ``sigmas`` and one water content w, batched (``vmap``) in one
jitted JAX-engine call, from one dry texture; every run is

1. the liquid: V_ℓ = w m_s / ρ_ℓ (eq. 3.10) distributed by RAY on the texture (eqs. 3.2–3.3)
   with bridge density p through :func:`dem_jax.liquid.distribute` at a bridge temperature
   T > 0 — pair k gets the weight σ((p − u_k)/T), smooth in p (T → 0 is the discrete model);
2. rest under the lid load σ_k with the driven half held (``shear.settle`` s);
3. the *pre-peak* segment: ``pre_frames`` frames of ``pre_every`` steps at the start of shear;
4. the shear: the scene's frames up to ``shear.distance`` ⟨D⟩.

Observables (differentiable functions of the parameters):

* τ_ss(σ_k) [Pa]: mean of τ = T/S over the frames with δℓ ≥ ``shear.window`` ⟨D⟩;
* (c [Pa], tan φ): least-squares Mohr–Coulomb line τ_ss = c + σ tan φ over the σ_k
  (closed form, differentiable; equals :func:`dem_jax.analysis.mohr_coulomb_fit`);
* ``slope`` [Pa/m]: the least-squares slope of τ(δℓ) over the pre-peak frames, mean over σ_k.
  In quasi-static shear c and tan φ barely depend on K_n (the steady state is set by friction
  and the bridges, thesis §3.3.3); the pre-peak rise is the elastic response of the contact
  network, dτ/dδℓ ∝ K_n/⟨D⟩ (the shear modulus of a granular packing scales with K_n/⟨D⟩),
  so the slope is what identifies K_n (:mod:`calibration.identify` shows it);
* ``dh`` [m]: the lid displacement at the end of the shear (dilatancy Δh), mean over σ_k.

With ``dry=True`` every σ_k is also run dry (no bridge: p = 0 and no liquid; one run per σ,
the bridge seed changes nothing), in the same batched call, which adds

* (``c_dry`` [Pa], ``tan_phi_dry``): the Mohr–Coulomb line of the dry τ_ss(σ_k) — friction
  only: depends on μ (and weakly K_n), not on p;
* ``tau_dry`` [Pa]: the mean dry steady stress ⟨τ_ss,dry(σ_k)⟩_k — also friction only, and
  monotone in μ where tan φ_dry is not: every τ_ss,dry(σ_k) grows with μ, but their
  difference (the slope of a line through few σ_k) need not, the intercept c_dry taking up
  the rise (measured on the recovery scene, σ = 300 and 600 Pa: tan φ_dry(μ) rises to
  μ ≈ 0.48, falls by 5 % to μ ≈ 0.62 and then stays flat, while c_dry grows 1.8 → 33 Pa and
  the mean dry τ grows by 30 % over μ = 0.2–1.2; :mod:`calibration.recover`);
* ``excess`` [Pa]: the capillary excess ⟨τ_ss,wet(σ_k) − τ_ss,dry(σ_k)⟩_k, the wet-minus-dry
  steady stress: ∝ the bridge count (∝ p) × the friction it mobilises;
* ``compression`` [m]: the dry lid's settlement y_lid(0) − y_lid(end of rest) under σ_k, mean
  over σ_k: the elastic compression of the contact network, ∝ σ ⟨D⟩ / K_n (for a packing
  that carries the load from the first step; the rest is a damped, non-chaotic response);
* ``pull`` [m]: the capillary settlement, wet minus dry lid settlement at the end of the
  rest, mean over σ_k (and seeds): the bridges pull the grains together with
  Σ_k w_k F_cap,k (F_cap ≈ 2πRγ cos θ at contact, nearly independent of the bridge volume),
  so it grows with the bridge weights Σ w_k ≈ p n_eligible where the shear excess saturates.

Dry and wet targets together separate the parameters (a triangular Jacobian: tan φ_dry → μ,
compression → K_n, excess → p given μ), where c and tan φ of wet runs alone mix K_n and p.

Parameters: in unconstrained coordinates u (:class:`calibration.transforms.Unconstrained`):
log K_n, logit p, softplus μ by default. μ is the grain–grain friction (the walls keep
``contact.mu_wall``); K_n is the normal stiffness of every contact, grain–grain and
grain–wall (one material, table 3.4). The time step is fixed at the config's (set at the
nominal K_n): keep K_n below ≈ (0.2 / ``dt_fraction``)² × nominal for a stable run.

Gradients: forward mode (:meth:`ShearObjective.jacobian` with ``mode="fwd"``, ``jax.jacfwd``:
one pass carrying k tangents, memory independent of the run length) or reverse mode
(``mode="rev"``: ``jax.jacrev`` / ``jax.grad`` with every block of ``pre_every`` steps
``jax.checkpoint``-ed: memory ∝ blocks × one state + one block's steps).
``engine="native"``: the runs on the native engine (one kernel call per block), forward mode
only, float64 — the kernel's dual numbers carry the k tangents (dem_jax.native.steps).
``restart=r``: restarted tangent windows — the state's tangents zeroed at the start of the
shear and every r frames (the bridge weights' and volumes' kept), bounded derivatives on long
shears (the values unchanged; :mod:`calibration.materials` measures what they are worth).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from dem_jax import liquid as dliq
from dem_jax.integrate import refresh_accelerations, step
from dem_jax.scenes import direct_shear as ds

from .sweep import stack_states
from .transforms import Unconstrained

PARAMETERS = ("mu", "bridge_density", "K_n", "K_t", "alpha_n")
OBSERVABLES = ("c", "tan_phi", "slope", "dh", "c_dry", "tan_phi_dry", "tau_dry", "excess",
               "compression", "pull")
DRY_OBSERVABLES = ("c_dry", "tan_phi_dry", "tau_dry", "excess", "compression", "pull")
DEFAULT_TEMPERATURE = 0.05


TANGENTIAL = (None, "coulomb", "spring_slider")
#: how τ_ss averages the steady window: over the frames (the scene's output instants) or
#: over every block of ``pre_every`` steps in it
AVERAGES = ("frames", "blocks")


def scene_model(wet, tangential=None):
    """The direct-shear InteractionModel (:func:`dem_jax.scenes.direct_shear.laws`) with the
    tangential law ``tangential`` (None or 'coulomb': the scene's regularized Coulomb
    F_t = −min(K_t|v_t|, μF_n) v̂_t, eq. 2.16; 'spring_slider': −K_t ξ capped at μF_n)."""
    from dem_jax.laws.model import Damping, InteractionModel
    if tangential not in TANGENTIAL:
        raise ValueError(f"tangential must be one of {TANGENTIAL}, got {tangential!r}")
    return InteractionModel("linear", Damping(), tangential=tangential or "coulomb",
                            cohesion="capillary_liquid" if wet else None)


def mohr_coulomb_lsq(sigma, tau):
    """Differentiable least-squares line τ = c + σ tan φ: (c [Pa], tan φ) from (K,) arrays."""
    s = jnp.asarray(sigma)
    sm, tm = jnp.mean(s), jnp.mean(tau)
    tan_phi = jnp.sum((s - sm) * (tau - tm)) / jnp.sum((s - sm) ** 2)
    return tm - tan_phi * sm, tan_phi


def _slope(x, y):
    xm, ym = jnp.mean(x), jnp.mean(y)
    return jnp.sum((x - xm) * (y - ym)) / jnp.sum((x - xm) ** 2)


class ShearObjective:
    """The shear observables and a least-squares loss as functions of u ∈ R^k.

    cfg: a validated direct-shear scene config (``liquid.w`` > 0 is the water content used;
    ``liquid.bridge_density``, ``contact.K_n``, ``contact.mu`` are the values of the
    parameters that are not calibrated); texture: from
    :func:`dem_jax.scenes.direct_shear.prepare_texture`; sigmas: ≥ 2 normal stresses [Pa];
    names: the calibrated parameters (a subset of :data:`PARAMETERS`, or an
    :class:`~calibration.transforms.Unconstrained`); temperature: the bridge temperature T
    (> 0 makes the bridge density differentiable; 0 is the discrete model, then
    ``bridge_density`` cannot be calibrated); pre_frames, pre_every: the pre-peak segment;
    observables: the entries of :meth:`vector` (from :data:`OBSERVABLES`); checkpoint:
    checkpoint each block in reverse mode; seeds: bridge-selection seeds (default
    ``sample.seed``): every σ is run once per seed (all in the one vmapped call) and the
    per-σ observables are averaged over the seeds (variance reduction of a chaotic run);
    engine: 'jax' (default) or 'native' (forward mode only, float64; refused where the
    native engine does not cover the scene); dry: also run every σ dry (default: when an
    observable of :data:`DRY_OBSERVABLES` is asked for); tangential: the tangential law —
    None keeps the scene's regularized Coulomb law (``contact.K_t`` a viscosity [N·s/m]),
    ``"spring_slider"`` an elastic spring capped at μF_n (``contact.K_t`` a stiffness [N/m]):
    static friction without creep, rate-independent pre-peak response (see
    :func:`scene_model`); restart: None (default: one tangent run from the start) or a
    number of shear frames r — restarted windows: the tangents of the state are zeroed at
    the start of the shear and every r frames (the bridge weights' and volumes' kept), so
    each frame's derivative is that of a window of ≤ r frames from a fixed configuration
    (bounded tangents on long shears; the values are those of the full run); average:
    ``"frames"`` (default) — τ_ss is the mean of τ at the frames in the steady window;
    ``"blocks"`` — the mean over every block of ``pre_every`` steps in it (the same runs; a
    time average, τ_ss = (1/n) Σ_b τ(t_b), far less sensitive to where an instant falls
    between two contact events: :mod:`calibration.chaos` measures it).
    """

    def __init__(self, cfg, texture, sigmas, names=("mu", "bridge_density", "K_n"),
                 temperature=DEFAULT_TEMPERATURE, pre_frames=6, pre_every=4,
                 observables=("c", "tan_phi", "slope"), checkpoint=True, seeds=None,
                 engine="jax", dry=None, tangential=None, restart=None, average="frames"):
        if average not in AVERAGES:  # checked before the scene is built
            raise ValueError(f"average must be one of {AVERAGES}, got {average!r}")
        sig = np.asarray(sigmas, float).ravel()
        if sig.size < 2 or len(set(sig.tolist())) < 2 or not np.all(sig > 0):
            raise ValueError(f"sigmas must hold >= 2 distinct normal stresses > 0 (Pa), got {sig}")
        self.space = names if isinstance(names, Unconstrained) else Unconstrained.of(*names)
        bad = [n for n in self.space.names if n not in PARAMETERS]
        if bad:
            raise ValueError(f"names: {bad} cannot be calibrated; accepted: {PARAMETERS}")
        if not float(temperature) >= 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        if "bridge_density" in self.space.names and float(temperature) == 0:
            raise ValueError("calibrating bridge_density needs temperature > 0 (the discrete "
                             "choice of bridges, temperature = 0, is not differentiable)")
        bad = [o for o in observables if o not in OBSERVABLES]
        if bad or not observables:
            raise ValueError(f"observables: {bad or 'none'}; accepted: {OBSERVABLES}")
        needs_dry = any(o in DRY_OBSERVABLES for o in observables)
        self.dry = needs_dry if dry is None else bool(dry)
        if needs_dry and not self.dry:
            raise ValueError(f"observables {[o for o in observables if o in DRY_OBSERVABLES]} "
                             "need the dry runs: dry=True (or leave dry unset)")
        if int(pre_frames) < 2 or int(pre_every) < 1:
            raise ValueError(f"pre_frames must be >= 2 and pre_every >= 1, got {pre_frames}, "
                             f"{pre_every}")
        w = cfg["liquid"]["w"]
        if not w > 0:
            raise ValueError(f"liquid.w must be > 0 (a wet sample), got {w}")
        c = copy.deepcopy(cfg)
        c["output"]["engine"] = "jax"
        self.tangential = tangential
        sim, self.info = ds.build(c, texture, model=scene_model(True, tangential))
        self.cfg, self.texture, self.sigmas = c, texture, sig
        self.model, self.params, self.base = sim.model, sim.params, sim.state
        self.temperature = float(temperature)
        self.pre_frames, self.pre_every = int(pre_frames), int(pre_every)
        self.observables = tuple(observables)
        self.checkpoint = bool(checkpoint)
        if engine not in ("jax", "native"):
            raise ValueError(f"engine must be 'jax' or 'native', got {engine!r}")
        if engine == "native":  # forward mode only (dual numbers in the kernel)
            from dem_jax import native
            why = native.unsupported(self.model, self.base)
            if why:
                raise ValueError(f"engine='native' does not cover this scene ({why})")
            if self.base.particles.x.dtype != jnp.float64:
                raise ValueError("engine='native' differentiates float64 runs only: enable "
                                 "x64 (jax_enable_x64) or use engine='jax'")
        self.engine = engine
        self.dtype = self.base.particles.x.dtype
        if self.dtype == np.float32:
            # measured on the reduced box (tests/test_calibration_grad.py): observables within
            # 2e-4 of float64 and the slope row of the Jacobian within 1.3e-3, but the rows of
            # c and tan φ 5–50 % off (which contacts slide at the Coulomb cap, a discrete
            # branch, follows round-off)
            warnings.warn("ShearObjective in float32: the observables agree with float64 "
                          "to ~1e-4, but the derivatives of c and tan_phi follow the "
                          "stick/slip branches round-off picks (5-50 % off on the reduced "
                          "box); calibrate in float64 (jax_enable_x64, float64 texture)",
                          RuntimeWarning, stacklevel=2)
        self.seeds = tuple(int(q) for q in (seeds if seeds is not None
                                            else (c["sample"]["seed"],)))
        if not self.seeds or min(self.seeds) < 0:
            raise ValueError(f"seeds must be a non-empty list of integers >= 0, got {seeds}")
        # the tangential law's stick branch is explicit (F_t = −K_t v_t for the regularized
        # Coulomb law): its tangent dynamics diverge when S = K_t dt (c_1 + c_2) > 2, c =
        # (1/m + R²/I)/κ_m = 3.5/(κ_m m) per sphere (dem_jax.timestep.tangential_stability;
        # the primal stays bounded by μ F_n, its derivatives do not). Measured as K_t dt/m_red
        # (S = 3.5 × that): 6.1 → Jacobian entries 1e44; 0.61 (S = 2.1) → fwd = rev (the two
        # modes agree, not that the tangents are bounded); with several contacts per grain
        # the practical bound is lower (calibration.chaos: tangents grow at K_t = 0.1)
        from dem_jax.timestep import check_tangential_stability
        check_tangential_stability(sim.tangential_stability(), "raise",
                                   advice="lower contact.K_t or contact.dt (or raise "
                                          "contact.mass_factor)")
        self.m_s = float(np.sum(np.asarray(self.base.particles.mass)))
        self.V_total = float(dliq.volume_from_water_content(w, self.m_s))
        dt = float(self.params.dt)
        n_settle, every, self.n_frames = ds.schedule(c, self.info, dt)
        b = self.pre_every  # the run is blocks of b steps: settle and frames rounded to them
        nsb = max(1, int(np.ceil(n_settle / b)))
        eb = max(1, int(round(every / b)))
        self.n_settle, self.every = nsb * b, eb * b
        self._n_settle_blocks = nsb
        n_blocks = nsb + self.pre_frames + self.n_frames * eb
        self._held = np.arange(n_blocks) < nsb
        self._frames = np.concatenate([nsb + np.arange(self.pre_frames),
                                       nsb + self.pre_frames - 1
                                       + eb * np.arange(1, self.n_frames + 1)])
        d = self.info["d_mean"]
        v = c["shear"]["velocity"]
        dl_end = v * dt * (self.pre_frames * self.pre_every
                           + self.every * np.arange(1, self.n_frames + 1))
        self.steady = dl_end >= c["shear"]["window"] * d
        if self.steady.sum() < 1:
            raise ValueError(f"shear.window = {c['shear']['window']} leaves no frame in the "
                             f"steady window (shear.distance = {c['shear']['distance']})")
        self.nominal = dict(mu=c["contact"]["mu"], K_n=c["contact"]["K_n"],
                            K_t=c["contact"]["K_t"], alpha_n=c["contact"]["alpha_n"],
                            bridge_density=c["liquid"]["bridge_density"])
        self.steps = self.n_settle + self.pre_frames * self.pre_every + self.n_frames * self.every
        # restarted tangent windows: the state's tangents are set to zero (stop_gradient)
        # at the start of the shear and every ``restart`` shear frames, except those of the
        # bridge weights and volumes (their explicit dependence on p)
        self._restart = np.zeros(n_blocks, bool)
        if restart is not None:
            r = int(restart)
            if r < 1:
                raise ValueError(f"restart must be a number of frames >= 1, got {restart}")
            k0 = nsb + self.pre_frames
            self._restart[k0 + eb * np.arange(0, self.n_frames, r)] = True
        self.restart = None if restart is None else int(restart)
        self.average = average
        # the blocks of the steady window (average="blocks"): block k ends at
        # δℓ = v dt b (k − nsb + 1)
        dl_blk = v * dt * b * (np.arange(n_blocks) - nsb + 1)
        self._steady_blocks = dl_blk >= c["shear"]["window"] * d
        self.n_simulations = 0  # runs done (one evaluation = len(sigmas) runs)
        self._jit = {}

    # ------------------------------------------------------------------ parameters
    @property
    def names(self):
        return self.space.names

    def u_of(self, values: dict):
        """Unconstrained coordinates of physical values {name: θ} (missing names: nominal)."""
        return self.space.to_unconstrained({n: values.get(n, self.nominal[n])
                                            for n in self.names})

    def theta(self, u) -> dict:
        """{name: θ} of every parameter (calibrated ones from u, the others nominal)."""
        th = {k: jnp.asarray(v, self.dtype) for k, v in self.nominal.items()}
        th.update({k: jnp.asarray(v, self.dtype) for k, v in self.space.to_params(u).items()})
        return th

    def _params(self, th):
        p = self.params
        sp, wl = dict(p.species), dict(p.walls)
        for k in ("K_n", "mu", "K_t", "alpha_n"):
            if k in self.names:
                sp[k] = jnp.broadcast_to(th[k], sp[k].shape).astype(sp[k].dtype)
                if k != "mu" and k in wl:  # one material: the walls share K_n, K_t, α_n
                    wl[k] = jnp.broadcast_to(th[k], wl[k].shape).astype(wl[k].dtype)
        return dataclasses.replace(p, species=sp, walls=wl)

    # ------------------------------------------------------------------ simulation
    def _initial(self, th, params):
        lq = self.cfg["liquid"]
        p = th["bridge_density"] if "bridge_density" in self.names else lq["bridge_density"]
        runs = []
        for seed in self.seeds:  # run r = seed index × len(sigmas) + σ index
            st = dliq.distribute(self.model, self.base, self.V_total, bridge_density=p,
                                 seed=seed, temperature=self.temperature, theta=lq["theta"])
            runs += [ds.set_load(st, self.info, float(s)) for s in self.sigmas]
        if self.dry:  # no bridge and no liquid: friction only (runs after the wet ones)
            st = dliq.distribute(self.model, self.base, 0.0, bridge_density=0.0,
                                 seed=self.seeds[0], temperature=0.0, theta=lq["theta"])
            runs += [ds.set_load(st, self.info, float(s)) for s in self.sigmas]
        return jax.vmap(lambda s: refresh_accelerations(self.model, params, s))(
            stack_states(runs))

    def _observe_fn(self):
        info, N = self.info, self.base.particles.n
        lid, drv, up = info["lid"], info["driven"], info["upper"]

        def observe(s):
            idx = s.nbrs.idx
            ok = idx[0] < N
            x, R = s.particles.x, s.particles.radius
            i, j = jnp.where(ok, idx[0], 0), jnp.where(ok, idx[1], 0)
            D = jnp.linalg.norm(x[i] - x[j], axis=-1) - R[i] - R[j]
            return dict(x=s.walls.point[drv, 0], T=s.wall_force[up, 0],
                        y=s.walls.point[lid, 1],
                        contacts=jnp.sum(ok & (D < 0)),
                        bonds=jnp.sum(ok & (s.pair["bonded"] > 0) & (s.pair["V"] > 0)),
                        bridges=jnp.sum(jnp.where(ok & (s.pair["bonded"] > 0)
                                                  & (s.pair["V"] > 0), s.pair["weight"],
                                                  0.0)))

        return observe

    def _run_one(self, params, s):
        """One run as ONE scan over blocks of ``pre_every`` steps (one compiled step body):
        the settle blocks with the walls' X velocity zero (driven half held), then the
        pre-peak and shear blocks; every block observed, the frames picked afterwards."""
        model, b, observe = self.model, self.pre_every, self._observe_fn()
        vx = s.walls.velocity[..., 0]

        def block(c):
            return jax.lax.scan(lambda q, _: (step(model, params, q), None), c, None,
                                length=b)[0]

        if self.engine == "native":
            from dem_jax import native

            def block(c):  # noqa: F811 (b steps in one kernel call)
                return native.steps(model, params, c, b)
        elif self.checkpoint:
            block = jax.checkpoint(block)

        def outer(c, flags):
            held, restart = flags
            W = c.walls
            c = dataclasses.replace(c, walls=dataclasses.replace(
                W, velocity=W.velocity.at[..., 0].set(jnp.where(held, 0.0, vx))))
            if self.restart is not None:
                c = _restart_tangents(c, restart)
            c = block(c)
            return c, observe(c)

        s, obs = jax.lax.scan(outer, s, (jnp.asarray(self._held), jnp.asarray(self._restart)))
        return obs, s.nbrs.did_buffer_overflow

    def evaluate(self, u) -> dict:
        """All observables at u (traceable): c, tan_phi, slope, dh (scalars); tau_ss, slope_k,
        dh_k (per σ, means over the seeds); Z_L (liquid coordination 2 Σ w_k / N at the end
        of the wet runs, mean over them); y_rest (per run: the lid height at the end of the
        rest [m]); tau_blocks, dl_blocks (runs × blocks: τ and δℓ after every block of
        ``pre_every`` steps, settle included) and tau_run_blocks (per run: the mean τ over the
        blocks of the steady window, what ``average="blocks"`` uses); the time series tau,
        dl (runs × frames: the wet
        runs seed-major, then the dry ones); events (contacts summed over frames, bonds at the
        end; integers, for checking that a finite-difference step does not cross a contact
        event); overflow (the pair list overflowed in some run). With ``dry``: also c_dry,
        tan_phi_dry, tau_dry, excess [Pa], compression, pull [m] (scalars); tau_ss_dry,
        compression_k, pull_k, slope_dry_k (per σ)."""
        th = self.theta(u)
        params = self._params(th)
        s0 = self._initial(th, params)
        allobs, over = jax.vmap(functools.partial(self._run_one, params))(s0)
        k0 = self._n_settle_blocks - 1  # the end of the rest, start of the shear
        x0, y0 = allobs["x"][:, k0], allobs["y"][:, k0]
        obs = jax.tree_util.tree_map(lambda a: a[:, self._frames], allobs)
        S = self.info["section"]
        upper_driven = self.info["driven"] == self.info["upper"]
        tau = (-obs["T"] if upper_driven else obs["T"]) / S
        dl = obs["x"] - x0[:, None]
        P = self.pre_frames
        N_grains = self.base.particles.n
        nS = len(self.sigmas)
        nw = len(self.seeds) * nS  # wet runs first, then (dry=True) one dry run per σ
        seed_mean = lambda a: jnp.mean(a[:nw].reshape(len(self.seeds), nS), axis=0)
        slopes = jax.vmap(_slope)(dl[:, :P], tau[:, :P])
        slope_k = seed_mean(slopes)
        st = np.concatenate([np.zeros(P, bool), self.steady])
        # τ per block and its mean over the blocks of the steady window (average="blocks")
        tau_b = (-allobs["T"] if upper_driven else allobs["T"]) / S
        sb = self._steady_blocks
        tau_run_b = jnp.sum(jnp.where(jnp.asarray(sb), tau_b, 0.0), axis=1) / float(sb.sum())
        tau_run = tau_run_b if self.average == "blocks" else \
            jnp.sum(jnp.where(jnp.asarray(st), tau, 0.0), axis=1) / float(st.sum())
        tau_ss = seed_mean(tau_run)
        sig = jnp.asarray(self.sigmas, self.dtype)
        c, tan_phi = mohr_coulomb_lsq(sig, tau_ss)
        dh_k = seed_mean(obs["y"][:, -1] - y0)
        out = dict(c=c, tan_phi=tan_phi, slope=jnp.mean(slope_k), dh=jnp.mean(dh_k),
                   tau_ss=tau_ss, slope_k=slope_k, dh_k=dh_k, tau=tau, dl=dl,
                   events=jnp.stack([jnp.sum(obs["contacts"]), jnp.sum(obs["bonds"][:, -1])]),
                   overflow=jnp.any(over),
                   # Z_L = 2 Σ_k w_k / N (bridge weights w_k of the bonded pairs holding
                   # liquid; the discrete count at T = 0) at the end of each wet run, mean
                   Z_L=2.0 * jnp.mean(obs["bridges"][:nw, -1]) / N_grains,
                   y_rest=y0, tau_blocks=tau_b, dl_blocks=allobs["x"] - x0[:, None],
                   tau_run_blocks=tau_run_b)
        if self.dry:
            tau_dry = tau_run[nw:]
            c_dry, tan_phi_dry = mohr_coulomb_lsq(sig, tau_dry)
            y_init = self.base.walls.point[self.info["lid"], 1]
            comp_k = y_init - y0[nw:]
            pull_k = seed_mean(y_init - y0) - comp_k
            out.update(c_dry=c_dry, tan_phi_dry=tan_phi_dry, tau_ss_dry=tau_dry,
                       tau_dry=jnp.mean(tau_dry),
                       excess=jnp.mean(tau_ss - tau_dry), compression=jnp.mean(comp_k),
                       pull=jnp.mean(pull_k), pull_k=pull_k,
                       compression_k=comp_k, slope_dry_k=slopes[nw:])
        return out

    def vector(self, u):
        """The observables of ``self.observables`` at u, one vector (traceable)."""
        e = self.evaluate(u)
        return jnp.stack([e[k] for k in self.observables])

    # ------------------------------------------------------------------ compiled entry points
    def _compiled(self, key, make):
        if key not in self._jit:
            self._jit[key] = jax.jit(make())
        return self._jit[key]

    @property
    def runs_per_evaluation(self):
        """Simulations of one evaluation: len(sigmas) × len(seeds) wet (+ len(sigmas) dry)."""
        return len(self.sigmas) * (len(self.seeds) + int(self.dry))

    def _count(self, out):
        self.n_simulations += self.runs_per_evaluation
        if bool(out["overflow"]):
            raise RuntimeError("the pair list overflowed during the objective's runs: raise "
                               "the neighbour-list capacity of the scene (fewer grains per "
                               "cell or a larger skin)")

    def observe(self, u) -> dict:
        """:meth:`evaluate` at u, compiled; numpy values."""
        f = self._compiled("eval", lambda: self.evaluate)
        out = f(jnp.asarray(u, self.dtype))
        self._count(out)
        return jax.tree_util.tree_map(np.asarray, out)

    def relative_residuals(self, target, mode="fwd"):
        """``residuals(u) -> ((y − y*)/|y*|, J/|y*|, y)``: the observables relative to the
        targets ``target`` (one per observable) and their Jacobian, for the Gauss–Newton /
        Levenberg–Marquardt fit (:func:`calibration.fit`, ``residuals=``)."""
        target = np.asarray(target, float)
        scale = np.abs(target)

        def residuals(u):
            y, J = self.observables_and_jacobian(u, mode)
            return (y - target) / scale, J / scale[:, None], y
        return residuals

    def observables_and_jacobian(self, u, mode="fwd", details=False):
        """(observable vector (m,), Jacobian d obs/d u (m, k)) at u, compiled; with
        ``details`` also the dict of :meth:`evaluate` (numpy) of the same pass.

        mode ``"fwd"``: ``jax.jacfwd`` (k tangents, one pass); ``"rev"``: ``jax.jacrev``
        (m cotangents, checkpointed frames)."""
        if mode not in ("fwd", "rev"):
            raise ValueError(f"mode must be 'fwd' or 'rev', got {mode!r}")
        self._check_mode(mode)

        def make():
            def f(q):
                e = self.evaluate(q)
                return jnp.stack([e[k] for k in self.observables]), e
            jac = jax.jacfwd if mode == "fwd" else jax.jacrev

            def g(q):
                J, e = jac(f, has_aux=True)(q)
                return jnp.stack([e[k] for k in self.observables]), J, e
            return g

        y, J, e = self._compiled(("jac", mode), make)(jnp.asarray(u, self.dtype))
        self._count(e)
        if details:
            return np.asarray(y), np.asarray(J), jax.tree_util.tree_map(np.asarray, e)
        return np.asarray(y), np.asarray(J)

    def _check_mode(self, mode):
        if mode == "rev" and self.engine == "native":
            raise ValueError("mode='rev' needs engine='jax' (the native engine is "
                             "differentiated in forward mode only): use mode='fwd'")

    def loss_terms(self, y, target, scale=None):
        """Residuals r_i = (y_i − target_i) / scale_i (scale: |target| by default)."""
        t = jnp.asarray(target)
        sc = jnp.abs(t) if scale is None else jnp.asarray(scale)
        return (y - t) / sc

    def loss(self, u, target, scale=None):
        """L(u) = Σ_i ((y_i(u) − target_i) / scale_i)² (traceable)."""
        r = self.loss_terms(self.vector(u), target, scale)
        return jnp.sum(r ** 2)

    def value_and_grad(self, u, target, scale=None, mode="fwd"):
        """(L, dL/du, observables) at u, compiled. ``fwd``: the Jacobian by ``jax.jacfwd``
        then dL/du = 2 Jᵀ r / scale; ``rev``: ``jax.value_and_grad`` (checkpointed)."""
        t = np.asarray(target, float)
        sc = np.abs(t) if scale is None else np.asarray(scale, float)
        if mode == "fwd":
            y, J = self.observables_and_jacobian(u, "fwd")
            r = (y - t) / sc
            return float(np.sum(r ** 2)), 2.0 * (J.T @ (r / sc)), y
        if mode != "rev":
            raise ValueError(f"mode must be 'fwd' or 'rev', got {mode!r}")
        self._check_mode(mode)

        def make():
            def f(q, tt, ss):
                e = self.evaluate(q)
                y = jnp.stack([e[k] for k in self.observables])
                return jnp.sum(((y - tt) / ss) ** 2), (y, e["overflow"])
            return jax.value_and_grad(f, has_aux=True)

        (L, (y, over)), g = self._compiled("vg", make)(jnp.asarray(u, self.dtype),
                                                        jnp.asarray(t, self.dtype),
                                                        jnp.asarray(sc, self.dtype))
        self._count(dict(overflow=over))
        return float(L), np.asarray(g), np.asarray(y)


def _restart_tangents(state, flag):
    """The state with the tangents of every leaf zeroed where ``flag`` (the primal values
    unchanged), except the bridge weights and volumes ``pair["weight"]``, ``pair["V"]``:
    a restarted forward-mode window (the sensitivity of what follows to the parameters
    at a fixed configuration; the bridge weights keep their explicit dependence on p)."""
    keep = {k: state.pair[k] for k in ("weight", "V") if k in state.pair}

    def cut(a):
        a = jnp.asarray(a)
        if not jnp.issubdtype(a.dtype, jnp.inexact):
            return a
        return jnp.where(flag, jax.lax.stop_gradient(a), a)

    st = jax.tree_util.tree_map(cut, state)
    return dataclasses.replace(st, pair=dict(st.pair, **keep))


def bridge_temperature_bias(model, state, V_total, bridge_density, temperature, seed=0,
                            theta=0.0):
    """Bias of the smooth bridge choice against the discrete one on ``state``: dict of the
    discrete bridge count n_0 (T = 0), the total weight Σ w_k at T and the relative bias
    Σw/n_0 − 1, and the derivative d Σw / dp (a discrete count has zero derivative)."""
    def total(p, T):
        st = dliq.distribute(model, state, V_total, bridge_density=p, seed=seed,
                             temperature=T, theta=theta)
        return jnp.sum(st.pair["weight"])
    n0 = float(total(float(bridge_density), 0.0))
    p = jnp.asarray(bridge_density, state.particles.x.dtype)
    wT, dw = jax.value_and_grad(lambda q: total(q, temperature))(p)
    n_el = len(dliq.eligible_pairs(model, state, V_total, theta)[0])
    return dict(n_eligible=n_el, n_discrete=n0, weight_sum=float(wT),
                relative_bias=float(wT) / n0 - 1.0 if n0 else float("nan"),
                d_weight_dp=float(dw), expected_d=float(n_el))


class Ensemble:
    """The mean of several objectives' observables (typically one :class:`ShearObjective`
    per texture — independent packings, the sample-to-sample average that bridge seeds
    alone do not give the dry runs): y(u) = (1/n) Σ_m y_m(u) and its Jacobian
    J = (1/n) Σ_m J_m, each member compiled and run on its own. The members must share the
    parameters and observables; the other attributes (sigmas, seeds, steps, base, ...) are
    the first member's. Measured on the recovery scene (README, *Calibration*): the tangent of a
    single texture's dry τ is heavy-tailed (an event block near the end of the window can
    dominate it), so use several textures together with ``average="blocks"``."""

    def __init__(self, members):
        members = list(members)
        if not members:
            raise ValueError("Ensemble needs at least one objective")
        m0 = members[0]
        for m in members[1:]:
            if tuple(m.names) != tuple(m0.names) or tuple(m.observables) != tuple(
                    m0.observables):
                raise ValueError("Ensemble members must share names and observables, got "
                                 f"{m.names}/{m.observables} against {m0.names}/"
                                 f"{m0.observables}")
        self.members = members

    #: a member's traced functions: not the ensemble's (they would run one member)
    _MEMBER_ONLY = ("evaluate", "vector", "loss", "_run_one", "_initial", "_compiled")

    def __getattr__(self, name):  # the first member's set-up (names, space, sigmas, ...)
        if name == "members" or name in Ensemble._MEMBER_ONLY:
            raise AttributeError(f"Ensemble has no {name!r} (use observe / "
                                 "observables_and_jacobian, or a member's)")
        return getattr(self.members[0], name)

    @property
    def runs_per_evaluation(self):
        return sum(m.runs_per_evaluation for m in self.members)

    @property
    def n_simulations(self):
        return sum(m.n_simulations for m in self.members)

    @staticmethod
    def _mean(dicts):
        out = {}
        for k, v in dicts[0].items():
            vs = [np.asarray(d[k]) for d in dicts]
            if k in ("overflow",):
                out[k] = np.any(vs)
            elif all(a.shape == vs[0].shape for a in vs) and np.issubdtype(vs[0].dtype,
                                                                             np.inexact):
                out[k] = np.mean(vs, axis=0)
        return out

    def observe(self, u) -> dict:
        """The members' :meth:`ShearObjective.observe` at u, averaged (the float entries of
        equal shapes; ``overflow`` any)."""
        return self._mean([m.observe(u) for m in self.members])

    def observables_and_jacobian(self, u, mode="fwd", details=False):
        """The mean observable vector and Jacobian of the members (see
        :meth:`ShearObjective.observables_and_jacobian`)."""
        r = [m.observables_and_jacobian(u, mode, details=details) for m in self.members]
        y = np.mean([q[0] for q in r], axis=0)
        J = np.mean([q[1] for q in r], axis=0)
        if details:
            return y, J, self._mean([q[2] for q in r])
        return y, J

    relative_residuals = ShearObjective.relative_residuals

    def value_and_grad(self, u, target, scale=None, mode="fwd"):
        """(L, dL/du, y) of the mean observables, forward mode only."""
        if mode != "fwd":
            raise ValueError(f"Ensemble: mode must be 'fwd', got {mode!r}")
        return ShearObjective.value_and_grad(self, u, target, scale, "fwd")
