"""Identifiability of calibrated parameters: the Jacobian of the observables with respect to
the unconstrained parameters and its singular value decomposition.

With J_ij = ∂y_i/∂u_j (y the observables, u the unconstrained coordinates: log K_n,
logit p, softplus⁻¹ μ) and the observables scaled by s_i (|y_i| by default, so rows are
relative sensitivities), S = diag(1/s) J = U Σ Vᵀ. Near the optimum of the least-squares
loss L = Σ r_i² with r = (y − y*)/s, the Gauss–Newton Hessian is 2 SᵀS = 2 V Σ² Vᵀ: the
combination of parameters along the right singular vector v_k is pinned down with a
standard deviation ∝ 1/σ_k; a σ_k far below σ_max marks a combination the data does not
identify (a valley of the loss).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class Identifiability:
    """names (k,), observables (m,), J (m, k) ∂y/∂u, scale (m,), S = J / scale[:, None],
    singular_values (min(m, k),) descending, V (k, k): row n is the n-th parameter
    combination (right singular vector), U (m, m) the observable combinations,
    condition σ_max/σ_min, rank at ``rtol``."""

    names: tuple
    observables: tuple
    J: np.ndarray
    scale: np.ndarray
    S: np.ndarray
    singular_values: np.ndarray
    V: np.ndarray
    U: np.ndarray
    condition: float
    rank: int
    rtol: float

    def dominant(self, n):
        """The parameter with the largest weight in combination n and that weight |v|."""
        k = int(np.argmax(np.abs(self.V[n])))
        return self.names[k], float(abs(self.V[n, k]))

    def report(self) -> str:
        lines = [f"identifiability: {len(self.observables)} observables "
                 f"({', '.join(self.observables)}), {len(self.names)} parameters "
                 f"({', '.join(self.names)}); condition {self.condition:.3g}, rank {self.rank}"
                 f" at rtol {self.rtol:g}"]
        for n, sv in enumerate(self.singular_values):
            combo = " ".join(f"{self.V[n, k]:+.3f}·{self.names[k]}" for k in range(len(self.names)))
            tag = "pinned" if sv > self.rtol * self.singular_values[0] else "NOT identified"
            lines.append(f"  σ_{n} = {sv:.4g}  {combo}  ({tag})")
        sens = ", ".join(f"{o}: {self.names[int(np.argmax(np.abs(self.S[i])))]}"
                         for i, o in enumerate(self.observables))
        lines.append(f"  most sensitive parameter per observable: {sens}")
        return "\n".join(lines)


def identifiability(J, names, observables, scale=None, rtol=1e-3) -> Identifiability:
    """SVD of the scaled Jacobian J (m, k) = ∂y/∂u (see the module docstring)."""
    J = np.atleast_2d(np.asarray(J, float))
    m, k = J.shape
    if len(names) != k or len(observables) != m:
        raise ValueError(f"J has shape {J.shape}, names {len(names)}, observables "
                         f"{len(observables)}: they must match (m observables × k parameters)")
    if not np.all(np.isfinite(J)):
        raise ValueError("J holds non-finite values")
    sc = np.ones(m) if scale is None else np.abs(np.asarray(scale, float))
    if not np.all(sc > 0):
        raise ValueError(f"scale must be > 0 for every observable, got {sc}")
    S = J / sc[:, None]
    U, sv, Vt = np.linalg.svd(S)
    # a sign convention: the largest entry of each parameter combination positive
    sgn = np.sign(Vt[np.arange(len(Vt)), np.argmax(np.abs(Vt), axis=1)])
    Vt = Vt * sgn[:, None]
    n = min(m, k)
    U[:, :n] = U[:, :n] * sgn[None, :n]
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    return Identifiability(tuple(names), tuple(observables), J, sc, S, sv, Vt, U, cond,
                           int(np.sum(sv > rtol * sv[0])), float(rtol))


def identify(objective, u, mode="fwd", scale=None, rtol=1e-3) -> Identifiability:
    """:func:`identifiability` of a :class:`calibration.objective.ShearObjective` at u
    (typically the optimum); scale: |y(u)| by default."""
    y, J = objective.observables_and_jacobian(u, mode)
    return identifiability(J, objective.names, objective.observables,
                           np.abs(y) if scale is None else scale, rtol)
