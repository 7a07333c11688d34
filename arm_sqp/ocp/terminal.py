"""Stabilising terminal ingredients for a rest goal: terminal cost ``P``, local law ``K``, region.

The report (section IV) stabilises its NMPC by a heuristic (``P = 1e8`` or ``x_N = x_g``) and
names the quasi-infinite-horizon scheme of Chen and Allgöwer (Automatica 34(10), 1998) as future
work.  This module computes its ingredients for any arm, for the discrete dynamics the OCP
integrates (integrator, interval ``h``) and the OCP's stage cost
``l(x, u) = e' Q e + v' R v`` with ``e = x - x_g``, ``v = u - u_ref`` (plain sums, as the
report's (16); ``u_ref = G(q_g)`` holds the goal at rest):

1. Linearise the discrete step at the goal: ``A = dF/dx``, ``B = dF/du`` at ``(x_g, u_ref)``
   (the step kernel's exact sensitivities).
2. The local law ``k_f(x) = u_ref + K e`` with the LQR gain of the discrete algebraic Riccati
   equation (scipy): ``K = -(R + B' P_r B)^-1 B' P_r A``.
3. The terminal weight ``P``:

   * ``method="lqr"``: ``P = P_r``, the Riccati solution.  For the *linearisation* the decrease
     ``V_f(A_K e) - V_f(e) = -l(e, K e)`` then holds with equality, so any nonlinearity breaks
     it: measured on the report's arm, the nonlinear step violates it at every radius tried.
   * ``method="lyapunov"`` (the default, Chen-Allgöwer's margin): ``P`` solves
     ``A_K' P A_K - P = -(1 + kappa) (Q + K' R K)`` with ``A_K = A + B K``.  The linear decrease
     then has the slack ``kappa l``, which absorbs the nonlinear remainder near the goal.  With
     ``K`` the LQR gain this ``P`` equals ``(1 + kappa) P_r`` (a test holds the two apart
     computations against each other).

4. The terminal region ``X_f = {x : e' P e <= alpha}``: the largest ``alpha`` such that, for
   every ``x`` in ``X_f``,

   * the local law respects the bounds: ``u_lower <= k_f(x) <= u_upper`` and
     ``x_lower <= x <= x_upper``.  Over an ellipsoid these are exact: ``max K_i e =
     sqrt(alpha K_i P^-1 K_i')``, so each bound gives a closed-form limit on ``alpha``;
   * the nonlinear step decreases ``V_f(e) = e' P e`` by at least the stage cost (the report's
     Assumption 5): ``V_f(F(x, k_f(x)) - x_g) - V_f(e) <= -l(x, k_f(x))``.  This also gives the
     invariance of Assumption 6, ``F(x, k_f(x)) in X_f``, because ``l >= 0``.

   The decrease is checked, not proven: ``alpha`` is found by bisection (in ``log alpha``) on
   samples of the level set (half uniform in its volume, half on its boundary, where the
   nonlinear remainder is largest) plus a local minimisation (SLSQP) of the relative margin
   ``(V_f(e) - V_f(e+) - l) / l`` over the level set from the worst samples.  The returned
   :class:`TerminalCertificate` says how many states were checked, with which seed, and the
   worst margin found.

Everything is a function of its inputs (a seeded generator, no state between calls).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ..dynamics.kernels import make_step_kernel
from ..errors import InputError, ProblemError
from ..limits import check_count
from .terminal_check import _check_level, _Decrease, bound_level, check_decrease

METHODS = ("lyapunov", "lqr")
"""Ways to compute the terminal weight ``P`` (see the module docstring)."""

DEFAULT_KAPPA = 0.1
"""Margin of the Lyapunov equation: the linear decrease keeps ``kappa l`` of slack."""


@dataclass(frozen=True)
class TerminalCertificate:
    """What was checked to accept ``alpha`` (see the module docstring).

    Attributes
    ----------
    alpha : float
        The accepted level of ``X_f = {e' P e <= alpha}`` (0: no region found).
    alpha_bounds : float
        Largest level in which the local law and the state respect their bounds (exact).
    samples : int
        Random states of ``X_f`` at which the decrease was checked at ``alpha``.
    seed : int
        Seed of the generator that drew them.
    local_searches : int
        Local minimisations of the margin over ``X_f`` at ``alpha``.
    worst_margin : float
        Smallest ``V_f(e) - V_f(e+) - l(x, k_f(x))`` found at ``alpha`` (cost units; >= 0 holds).
    worst_relative_margin : float
        Smallest margin divided by ``l(x, k_f(x))`` found at ``alpha``.
    worst_state : ndarray (nx,)
        The state where the smallest relative margin was found.
    max_successor_level : float
        Largest ``V_f(e+) / alpha`` over the checked states (< 1: the successor stays inside).
    bisection_steps : int
        Levels tried by the bisection.
    limited_by : str
        ``"bounds"`` (alpha is the bound limit), ``"decrease"`` (the bisection ended it) or
        ``"none found"``.
    """

    alpha: float
    alpha_bounds: float
    samples: int
    seed: int
    local_searches: int
    worst_margin: float
    worst_relative_margin: float
    worst_state: np.ndarray
    max_successor_level: float
    bisection_steps: int
    limited_by: str

    @property
    def holds(self) -> bool:
        """The decrease held at every state checked (and ``alpha > 0``)."""
        return self.alpha > 0 and self.worst_margin >= 0.0

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["worst_state"] = np.asarray(self.worst_state).tolist()
        out["holds"] = self.holds
        return out


@dataclass(frozen=True, eq=False)
class TerminalIngredients:
    """Terminal cost weight, local law and certified region of a rest goal.

    ``V_f(x) = (x - x_g)' P (x - x_g)``, ``k_f(x) = u_ref + K (x - x_g)``,
    ``X_f = {x : V_f(x) <= alpha}``.  ``A``, ``B`` are the discrete linearisation at the goal.
    """

    method: str
    kappa: float
    x_goal: np.ndarray
    u_ref: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    A: np.ndarray
    B: np.ndarray
    P: np.ndarray
    K: np.ndarray
    P_riccati: np.ndarray
    h: float
    integrator: str
    substeps: int
    certificate: TerminalCertificate
    x_lower: np.ndarray = field(repr=False, default=None)
    x_upper: np.ndarray = field(repr=False, default=None)
    u_lower: np.ndarray = field(repr=False, default=None)
    u_upper: np.ndarray = field(repr=False, default=None)

    @property
    def alpha(self) -> float:
        return self.certificate.alpha

    @property
    def closed_loop_matrix(self) -> np.ndarray:
        """``A_K = A + B K``."""
        return self.A + self.B @ self.K

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop_matrix))))

    def value(self, X) -> np.ndarray:
        """``V_f`` at states ``X`` (nx,) or (n, nx)."""
        E = np.atleast_2d(np.asarray(X, dtype=float)) - self.x_goal
        v = np.einsum("ni,ij,nj->n", E, self.P, E)
        return v[0] if np.ndim(X) == 1 else v

    def law(self, X) -> np.ndarray:
        """``k_f`` at states ``X`` (nx,) or (n, nx)."""
        E = np.atleast_2d(np.asarray(X, dtype=float)) - self.x_goal
        U = self.u_ref + E @ self.K.T
        return U[0] if np.ndim(X) == 1 else U

    def inside(self, X) -> np.ndarray:
        """Whether states lie in ``X_f``."""
        return self.value(X) <= self.alpha

    def to_dict(self) -> dict:
        """JSON-ready summary (what ``arm-sqp terminal --json`` prints)."""
        eig_P = np.linalg.eigvalsh(0.5 * (self.P + self.P.T))
        return {
            "method": self.method,
            "kappa": self.kappa,
            "integrator": self.integrator,
            "substeps": self.substeps,
            "h": self.h,
            "x_goal": self.x_goal.tolist(),
            "u_ref": self.u_ref.tolist(),
            "P": self.P.tolist(),
            "P_eigenvalues": eig_P.tolist(),
            "K": self.K.tolist(),
            "alpha": self.alpha,
            "spectral_radius_A_plus_BK": self.spectral_radius,
            "riccati_residual": riccati_residual(self.A, self.B, self.Q, self.R, self.P_riccati),
            "certificate": self.certificate.to_dict(),
        }


def linearize_at_goal(kernel, x_goal: np.ndarray, u_ref: np.ndarray, h: float):
    """``(A, B)``: exact sensitivities of the discrete step at ``(x_g, u_ref)``; also the
    defect ``F(x_g, u_ref) - x_g``, which is zero at a rest goal held by ``u_ref``."""
    F, Fx, Fu, _ = kernel.sensitivities(x_goal[None], u_ref[None], np.array([h]))
    return Fx[0].copy(), Fu[0].copy(), F[0] - x_goal


def dlqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """``(P_r, K)``: the discrete algebraic Riccati solution and the gain ``u = K e``."""
    try:
        P = sla.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ProblemError(
            f"the discrete Riccati equation has no stabilising solution at this goal "
            f"(is the linearisation stabilisable and R positive definite?): {exc}"
        ) from None
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return P, K


def _require_positive_definite(P: np.ndarray, Q: np.ndarray) -> None:
    """ProblemError when ``P`` is not (numerically) positive definite: then ``V_f`` bounds no
    region of the state, which happens when ``Q`` leaves state directions unweighted."""
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        eig, q_eig = np.linalg.eigvalsh(P), np.linalg.eigvalsh(Q)
        raise ProblemError(
            f"the terminal weight P is not positive definite (eigenvalues {eig.min():.3g} to "
            f"{eig.max():.3g}), so no terminal region can be certified: the state weight Q "
            f"(eigenvalues {q_eig.min():.3g} to {q_eig.max():.3g}) leaves state directions "
            "unweighted; give Q > 0"
        ) from None


def riccati_residual(A, B, Q, R, P) -> float:
    """Relative residual of the DARE ``A'PA - P - A'PB (R + B'PB)^-1 B'PA + Q = 0``."""
    G = R + B.T @ P @ B
    res = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A) + Q
    return float(np.linalg.norm(res) / max(1.0, np.linalg.norm(P)))


def lyapunov_weight(A, B, Q, R, K, kappa: float) -> np.ndarray:
    """``P`` of ``A_K' P A_K - P = -(1 + kappa)(Q + K' R K)``, ``A_K = A + B K``."""
    AK = A + B @ K
    rho = float(np.max(np.abs(np.linalg.eigvals(AK))))
    if rho >= 1.0:
        raise ProblemError(f"A + B K is not stable (spectral radius {rho:.6g} >= 1)")
    P = sla.solve_discrete_lyapunov(AK.T, (1.0 + kappa) * (Q + K.T @ R @ K))
    return 0.5 * (P + P.T)


def terminal_ingredients(
    ocp,
    method: str = "lyapunov",
    kappa: float = DEFAULT_KAPPA,
    *,
    samples: int = 10_000,
    bisection_samples: int = 2_000,
    local_searches: int = 5,
    seed: int = 0,
    bisection_steps: int = 30,
) -> TerminalIngredients:
    """Terminal ingredients for the goal, weights, integrator and interval of a fixed-time OCP.

    Parameters
    ----------
    ocp : OCP
        Supplies the model, ``x_goal`` (a rest state), ``Q``, ``R``, ``u_ref`` (must hold the
        goal: ``"gravity"``), ``h``, the integrator, its substeps, the dynamics path and the
        bounds.
    method : {"lyapunov", "lqr"}
        How ``P`` is computed (module docstring).
    kappa : float
        Lyapunov margin (``method="lyapunov"``), >= 0.
    samples, bisection_samples, local_searches, seed, bisection_steps
        The check of the decrease: states drawn at the final ``alpha``, per bisection level,
        local minimisations per level, the generator's seed, and the bisection's length.

    Raises
    ------
    InputError
        For an unknown method, a negative ``kappa`` or non-positive sample counts.
    ProblemError
        For a free-time OCP, a goal that is not at rest or not held by ``u_ref``, a Riccati
        equation without a stabilising solution, a terminal weight ``P`` that is not positive
        definite (a state weight ``Q`` that leaves directions unweighted), or a goal on its
        bounds.
    """
    if method not in METHODS:
        raise InputError(f"unknown terminal method {method!r}; choose one of {METHODS}")
    if not (np.isfinite(kappa) and kappa >= 0):
        raise InputError(f"kappa must be a non-negative number, got {kappa}")
    for name, n in (("samples", samples), ("bisection_samples", bisection_samples)):
        if int(n) < 1:
            raise InputError(f"{name} must be a positive integer, got {n}")
        check_count("samples", int(n), f"{name} = {n}")
    if ocp.free_time:
        raise ProblemError("terminal ingredients need a fixed interval h (free_time=False)")
    model, xg = ocp.model, np.asarray(ocp.x_goal, dtype=float)
    if np.any(xg[model.nq :] != 0):
        raise ProblemError("terminal ingredients need a rest goal (zero goal velocities)")
    kernel = make_step_kernel(model, ocp.make_integrator(), ocp.dynamics)
    u_ref = np.asarray(ocp.u_ref, dtype=float)
    A, B, defect = linearize_at_goal(kernel, xg, u_ref, ocp.h)
    if np.linalg.norm(defect) > 1e-8 * (1 + np.linalg.norm(xg)):
        raise ProblemError(
            f"u_ref does not hold the goal at rest (the step moves it by "
            f"{np.linalg.norm(defect):.3g}); use u_ref='gravity'"
        )
    Q, R = np.asarray(ocp.Q, dtype=float), np.asarray(ocp.R, dtype=float)
    if np.linalg.eigvalsh(R).min() <= 0:
        raise ProblemError("terminal ingredients need a positive definite input weight R")
    P_r, K = dlqr(A, B, Q, R)
    P = P_r if method == "lqr" else lyapunov_weight(A, B, Q, R, K, kappa)
    if method == "lqr":
        kappa = 0.0
    _require_positive_definite(P, Q)
    alpha_b = bound_level(P, K, xg, u_ref, ocp.x_lower, ocp.x_upper, ocp.u_lower, ocp.u_upper)
    dec = _Decrease(kernel, xg, u_ref, Q, R, P, K, ocp.h)
    rng = np.random.default_rng(seed)

    def passes(alpha: float) -> bool:
        w = _check_level(dec, alpha, rng, int(bisection_samples), local_searches)
        return w["margin"] >= 0.0

    steps = 0
    hi = alpha_b if np.isfinite(alpha_b) else 1e6 * float(np.trace(P))
    limited = "bounds"
    alpha = hi
    if not passes(hi):
        limited = "decrease"
        lo = hi * 1e-12
        steps = 1
        if not passes(lo):
            alpha, limited = 0.0, "none found"
        else:
            for _ in range(bisection_steps):
                mid = float(np.sqrt(lo * hi))
                steps += 1
                if passes(mid):
                    lo = mid
                else:
                    hi = mid
                if hi / lo < 1.01:
                    break
            alpha = lo
    final_rng = np.random.default_rng([seed, 1])
    while True:  # the final check with the full sample; shrink on the (rare) miss
        if alpha == 0.0:
            worst = {"margin": -np.inf, "relative": -np.inf, "state": xg.copy(), "successor": 0}
            break
        worst = _check_level(dec, alpha, final_rng, int(samples), local_searches)
        if worst["margin"] >= 0.0:
            break
        alpha *= 0.9
        limited = "decrease"
    cert = TerminalCertificate(
        alpha=float(alpha),
        alpha_bounds=float(alpha_b),
        samples=int(samples) if alpha > 0 else 0,
        seed=int(seed),
        local_searches=int(local_searches) if alpha > 0 else 0,
        worst_margin=float(worst["margin"]),
        worst_relative_margin=float(worst["relative"]),
        worst_state=np.asarray(worst["state"]),
        max_successor_level=float(worst["successor"]),
        bisection_steps=steps,
        limited_by=limited,
    )
    return TerminalIngredients(
        method=method, kappa=float(kappa), x_goal=xg, u_ref=u_ref, Q=Q, R=R, A=A, B=B, P=P,
        K=K, P_riccati=P_r, h=float(ocp.h), integrator=ocp.integrator, substeps=ocp.substeps,
        certificate=cert, x_lower=ocp.x_lower, x_upper=ocp.x_upper, u_lower=ocp.u_lower,
        u_upper=ocp.u_upper,
    )  # fmt: skip


__all__ = [
    "DEFAULT_KAPPA",
    "METHODS",
    "TerminalCertificate",
    "TerminalIngredients",
    "check_decrease",
    "dlqr",
    "linearize_at_goal",
    "lyapunov_weight",
    "riccati_residual",
    "terminal_ingredients",
]
