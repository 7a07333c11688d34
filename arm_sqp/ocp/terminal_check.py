"""The checks behind a terminal region (see :mod:`arm_sqp.ocp.terminal`): the exact bound
limit on the level ``alpha``, the decrease margins of the nonlinear step under the local law,
sampling of the level set and the local search for its worst margin."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from ..dynamics.kernels import make_step_kernel
from ..errors import ProblemError


def bound_level(P, K, x_goal, u_ref, x_lower, x_upper, u_lower, u_upper) -> float:
    """Largest ``alpha`` with ``k_f`` and ``x`` inside their bounds on ``{e' P e <= alpha}``."""
    Pinv = np.linalg.inv(P)
    limits = [np.inf]
    for rows, centre, lo, hi in (
        (K, u_ref, u_lower, u_upper),
        (np.eye(len(x_goal)), x_goal, x_lower, x_upper),
    ):
        spread = np.einsum("ij,jk,ik->i", rows, Pinv, rows)  # max (row e)^2 per unit level
        room = np.minimum(hi - centre, centre - lo)
        if np.any(room <= 0):
            i = int(np.argmin(room))
            raise ProblemError(
                f"the goal's rest input or state sits on its bound (index {i}): no terminal "
                "region around it"
            )
        with np.errstate(divide="ignore", invalid="ignore"):
            lim = np.where(np.isfinite(room) & (spread > 0), room**2 / spread, np.inf)
        limits.append(float(np.min(lim)))
    return float(min(limits))


class _Decrease:
    """Margins of the decrease condition for one set of ingredients (vectorised)."""

    def __init__(self, kernel, x_goal, u_ref, Q, R, P, K, h):
        self.kernel, self.x_goal, self.u_ref = kernel, x_goal, u_ref
        self.Q, self.R, self.P, self.K, self.h = Q, R, P, K, h
        self.L = np.linalg.cholesky(P)
        self.nx = len(x_goal)

    def states(self, Y: np.ndarray, alpha: float) -> np.ndarray:
        """Points of the unit ball ``Y`` mapped onto ``{e' P e <= alpha}``."""
        E = np.sqrt(alpha) * sla.solve_triangular(self.L.T, Y.T, lower=False).T
        return self.x_goal + E

    def margins(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(margin, stage cost l, V_f(e+))`` at states ``X (n, nx)``."""
        E = X - self.x_goal
        U = self.u_ref + E @ self.K.T
        Xn = self.kernel.step(X, U, np.full(len(X), self.h))
        En = Xn - self.x_goal
        V = np.einsum("ni,ij,nj->n", E, self.P, E)
        Vn = np.einsum("ni,ij,nj->n", En, self.P, En)
        V_u = U - self.u_ref
        stage = np.einsum("ni,ij,nj->n", E, self.Q, E) + np.einsum("ni,ij,nj->n", V_u, self.R, V_u)
        return V - Vn - stage, stage, Vn


def _ball(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Half uniform in the unit ball's volume, half on its sphere."""
    Y = rng.standard_normal((n, dim))
    Y /= np.linalg.norm(Y, axis=1, keepdims=True)
    half = n // 2
    Y[:half] *= rng.random((half, 1)) ** (1.0 / dim)
    return Y


def _check_level(dec: _Decrease, alpha: float, rng, samples: int, searches: int) -> dict:
    """Worst margins at the level ``alpha`` from samples plus local searches."""
    Y = _ball(rng, samples, dec.nx)
    X = dec.states(Y, alpha)
    m, stage, Vn = dec.margins(X)
    rel = m / np.maximum(stage, 1e-300)
    order = np.argsort(rel)
    worst = {"margin": float(m.min()), "relative": float(rel[order[0]]),
             "state": X[order[0]].copy(), "successor": float(Vn.max() / alpha)}  # fmt: skip

    def objective(y):
        x = dec.states(y[None], alpha)
        mm, st, _ = dec.margins(x)
        return float(mm[0] / max(st[0], 1e-300))

    cons = {"type": "ineq", "fun": lambda y: 1.0 - y @ y, "jac": lambda y: -2.0 * y}
    for i in order[:searches]:
        res = minimize(objective, Y[i], method="SLSQP", constraints=[cons],
                       options={"maxiter": 50, "ftol": 1e-10})  # fmt: skip
        y = res.x / max(1.0, float(np.linalg.norm(res.x)))
        x = dec.states(y[None], alpha)
        mm, st, vn = dec.margins(x)
        r = float(mm[0] / max(st[0], 1e-300))
        worst["margin"] = min(worst["margin"], float(mm[0]))
        worst["successor"] = max(worst["successor"], float(vn[0] / alpha))
        if r < worst["relative"]:
            worst["relative"], worst["state"] = r, x[0].copy()
    return worst


def check_decrease(ingredients, model, X, dynamics: str = "compiled") -> dict[str, np.ndarray]:
    """The decrease and invariance at states ``X (n, nx)``, for a check independent of the
    certificate's samples (another seed, or the states of a closed loop).

    Returns ``inside`` (in ``X_f``), ``margin`` (``V_f(e) - V_f(e+) - l``), ``successor_level``
    (``V_f(e+) / alpha``) and ``law_in_bounds`` per state.
    """
    from ..dynamics.integrators import Integrator

    ing = ingredients
    X = np.atleast_2d(np.asarray(X, dtype=float))
    kernel = make_step_kernel(model, Integrator(ing.integrator, ing.substeps), dynamics)
    dec = _Decrease(kernel, ing.x_goal, ing.u_ref, ing.Q, ing.R, ing.P, ing.K, ing.h)
    m, _, Vn = dec.margins(X)
    U = ing.law(X)
    ok_u = np.all((ing.u_lower - 1e-12 <= U) & (ing.u_upper + 1e-12 >= U), axis=1)
    ok_x = np.all((ing.x_lower - 1e-12 <= X) & (ing.x_upper + 1e-12 >= X), axis=1)
    alpha = ing.alpha if ing.alpha > 0 else np.nan
    return {"inside": ing.inside(X), "margin": m, "successor_level": Vn / alpha,
            "law_in_bounds": ok_u & ok_x}  # fmt: skip


__all__ = ["bound_level", "check_decrease"]
