"""Checks of a run's input and integrity: set-up geometry (grains inside the domain and
their walls, initial overlaps), whole-number arguments, output files that must not be
replaced silently, the in-run integrity alarms (:class:`IntegrityError`), and the list of
parameters a checkpoint replaces."""

from __future__ import annotations

import os

import numpy as np

from . import neighbor


class IntegrityError(RuntimeError):
    """The run left the range where the contact model means anything (finite values, but
    wrong physics): grains interpenetrating beyond a radius, or moving so far in one step
    that contacts can be missed."""


def check_alarm(state, params):
    ov, hop = (int(a) for a in np.asarray(state.alarm))
    dt = float(params.dt)
    if ov >= 0 and (hop < 0 or ov < hop):  # the earliest of the two
        raise IntegrityError(
            f"a grain overlapped another grain or a wall by more than the smaller radius at "
            f"step {ov}: the time "
            f"step (dt = {dt:.3g} s) is too large for the stiffness or the impact speed, or "
            "the initial overlaps are too large; reduce dt (dj.critical_time_step) "
            "(set sim.checks = False to run on regardless)")
    if hop >= 0:
        raise IntegrityError(
            f"a grain moved more than half its radius in one step at step {hop} (dt = "
            f"{dt:.3g} s): contacts can be missed (grains passing through each other or "
            "through walls); reduce dt (set sim.checks = False to run on regardless)")


def check_geometry(model, state, max_overlap):
    """Set-up checks: grains inside the domain (non-periodic axes), no grain–grain or
    grain–wall overlap beyond ``max_overlap`` × the smaller radius (a grain behind a wall,
    below a floor or outside a box overlaps it by more than its radius)."""
    P = state.particles
    x, R = np.asarray(P.x, np.float64), np.asarray(P.radius, np.float64)
    sp = model.space
    lo, hi, L = np.asarray(sp.lo), np.asarray(sp.hi), np.asarray(sp.hi) - np.asarray(sp.lo)
    free_ax = ~np.asarray(sp.periodic)
    out = np.nonzero(np.any(free_ax & ((x < lo) | (x > hi)), axis=1))[0]
    if out.size:
        raise ValueError(f"particles {out[:10].tolist()}{' ...' if out.size > 10 else ''} lie "
                         f"outside the domain space = [{list(sp.lo)}, {list(sp.hi)}] (m) on a "
                         "non-periodic axis")
    if max_overlap is None:
        return
    f = float(max_overlap)
    if not 0 < f < np.inf:
        raise ValueError(f"max_overlap must be in (0, inf) (fraction of the smaller radius) or "
                         f"None, got {max_overlap}")

    def image(d):  # minimum image on the periodic axes
        return np.where(free_ax, d, d - L * np.round(d / L))

    nb, mult = state.nbrs, model.capacity_multiplier
    for _ in range(10):  # jax-md may under-size the cell list of a first allocation
        if not neighbor.overflowed(nb):
            break
        mult *= 2.0
        nb = neighbor.allocate(model, P.x, mult)
    i, j = np.asarray(nb.idx)
    keep = (i < P.n) & (j < P.n)
    i, j = i[keep], j[keep]
    if i.size:
        D = np.linalg.norm(image(x[i] - x[j]), axis=1) - R[i] - R[j]
        ratio = -D / np.minimum(R[i], R[j])
        bad = np.nonzero(ratio > f)[0]
        if bad.size:
            pairs = [(int(i[k]), int(j[k])) for k in bad[np.argsort(-ratio[bad])][:10]]
            raise ValueError(
                f"initial overlaps beyond max_overlap = {f} x the smaller radius: {bad.size} "
                f"pairs, e.g. particles {pairs} (largest {ratio[bad].max():.3g} x R); separate "
                "them (or pass max_overlap=None to skip this check)")
    W = state.walls
    if not W.n:
        return
    if all(k == "plane" for k in W.kinds):
        p, n = np.asarray(W.point, np.float64), np.asarray(W.normal, np.float64)
        D = np.einsum("iwd,wd->iw", image(x[:, None, :] - p[None]), n) - R[:, None]
    else:
        from .walls import distances
        D = np.asarray(distances(W, P.x, P.radius, sp)[0], np.float64)
    ratio = -D / R[:, None]
    for w in range(W.n):
        bad = np.nonzero(ratio[:, w] > f)[0]
        if bad.size:
            raise ValueError(
                f"particles {bad[:10].tolist()}{' ...' if bad.size > 10 else ''} lie behind "
                f"wall {w} (kind {W.kinds[w]!r}, point {np.asarray(W.point[w]).tolist()}, "
                f"normal {np.asarray(W.normal[w]).tolist()}) or overlap it by more than "
                f"max_overlap = {f} x their radius (largest {ratio[bad, w].max():.3g} x R): "
                "place the grains inside their walls (or pass max_overlap=None)")


def as_int(value, name, minimum=None):
    """``value`` as an int; ValueError when it is not a whole number (100.7 steps)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v != int(v):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(v)


def check_overwrite(path, overwrite):
    if path is not None and not overwrite and os.path.exists(os.fspath(path)):
        raise FileExistsError(f"{os.fspath(path)} exists; pass overwrite=True to replace it")


def param_changes(old, new):
    """'group name: old -> new' for the parameters that differ between two Params."""
    out = []
    for group in ("species", "walls"):
        a, b = getattr(old, group), getattr(new, group)
        for k in sorted(set(a) | set(b)):
            va, vb = a.get(k), b.get(k)
            if va is None or vb is None or np.shape(va) != np.shape(vb) or not np.array_equal(
                    np.asarray(va), np.asarray(vb)):
                fmt = lambda v: None if v is None else np.asarray(v).tolist()
                out.append(f"{group} {k}: {fmt(va)} -> {fmt(vb)}")
    for k in ("dt", "gravity", "mass_factor"):
        va, vb = getattr(old, k, None), getattr(new, k, None)
        if va is not None and vb is not None and not np.array_equal(np.asarray(va), np.asarray(vb)):
            out.append(f"{k}: {np.asarray(va).tolist()} -> {np.asarray(vb).tolist()}")
    return out
