"""Independent CasADi + IPOPT peer implementation of the report's two-link arm OCPs.

This module is the reference against which ``arm_sqp`` is checked. It deliberately does not
import ``arm_sqp``: it uses only :mod:`numpy` and :mod:`casadi` and writes the model from the
report's closed form (its eq. 8), not from the URDF.

Contents
--------
* :func:`closed_form_dynamics` -- ``xdot = f(x, u)`` as a CasADi ``Function``.
* :func:`integrate` / :func:`make_step` -- explicit Euler, Heun and RK4 with substeps.
* :class:`CasadiOCP` / :func:`solve_ocp` -- the OCPs (12), (16), (20), (22) by direct multiple
  shooting, one prebuilt ``nlpsol`` per setting.
* :class:`CasadiNMPC` / :func:`run_closed_loop` -- warm-started closed-loop NMPC (OCP 16).

Run ``python tests/casadi_peer.py`` to print the reference table.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "EXACT_PARAMS",
    "TABLE_PARAMS",
    "OCP_KINDS",
    "INTEGRATORS",
    "NX",
    "NU",
    "X0_DEFAULT",
    "X_GOAL_DEFAULT",
    "closed_form_dynamics",
    "numpy_dynamics",
    "gravity_numpy",
    "mass_matrix_numpy",
    "energy",
    "integrate",
    "make_step",
    "weight_matrix",
    "default_initial_guess",
    "OCPResult",
    "CasadiOCP",
    "solve_ocp",
    "timed_solve",
    "CasadiNMPC",
    "ClosedLoopResult",
    "simulate_closed_loop",
    "run_closed_loop",
]

NX = 4
NU = 2

#: Parameters computed exactly from Siciliano et al. section 7.3.2 (what the URDF reproduces).
EXACT_PARAMS: dict[str, float] = dict(
    b1=200.01, b2=50.0, b3=23.5, b4=25.0, b5=122.5, c1=25.0, g1=784.8, g2=245.25
)
#: Table I of the report, rounded, but with the physical (energy conserving) sign of c1.
TABLE_PARAMS: dict[str, float] = dict(
    b1=200.0, b2=50.0, b3=23.5, b4=25.0, b5=122.5, c1=25.0, g1=784.8, g2=245.3
)

OCP_KINDS = ("terminal-constraint", "terminal-penalty", "min-time", "energy-time")
INTEGRATORS = ("euler", "heun", "rk4")

X0_DEFAULT = (-5.0, -4.0, 0.0, 0.0)
X_GOAL_DEFAULT = (math.pi / 2, 0.0, 0.0, 0.0)


# --------------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------------
def closed_form_dynamics(params: Mapping[str, float] = EXACT_PARAMS) -> ca.Function:
    """Return the report's eq. 8 as a CasADi function ``f(x[4], u[2]) -> xdot[4]``.

    Parameters
    ----------
    params : mapping
        Keys ``b1..b5, c1, g1, g2``.

    Returns
    -------
    casadi.Function
        ``f(x, u)`` with ``x = [q1, q2, dq1, dq2]``, ``u = [tau1, tau2]``, returning
        ``[dq1, dq2, ddq1, ddq2]`` with ``ddq = B^-1 (u - C dq - G)``.
    """
    p = {k: float(params[k]) for k in ("b1", "b2", "b3", "b4", "b5", "c1", "g1", "g2")}
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    q1, q2, dq1, dq2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(q2), ca.sin(q2)
    b11 = p["b1"] + p["b2"] * c2
    b12 = p["b3"] + p["b4"] * c2
    b22 = p["b5"]
    h = -p["c1"] * s2
    # C dq with C = h [[dq2, dq1 + dq2], [-dq1, 0]]
    cdq1 = h * (dq2 * dq1 + (dq1 + dq2) * dq2)
    cdq2 = h * (-dq1 * dq1)
    g1 = p["g1"] * ca.cos(q1) + p["g2"] * ca.cos(q1 + q2)
    g2 = p["g2"] * ca.cos(q1 + q2)
    r1 = u[0] - cdq1 - g1
    r2 = u[1] - cdq2 - g2
    det = b11 * b22 - b12 * b12
    ddq1 = (b22 * r1 - b12 * r2) / det
    ddq2 = (-b12 * r1 + b11 * r2) / det
    xdot = ca.vertcat(dq1, dq2, ddq1, ddq2)
    return ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])


def mass_matrix_numpy(q: Sequence[float], params: Mapping[str, float]) -> np.ndarray:
    """Inertia matrix ``B(q)`` of eq. 8 (numpy)."""
    c2 = math.cos(q[1])
    b12 = params["b3"] + params["b4"] * c2
    return np.array([[params["b1"] + params["b2"] * c2, b12], [b12, params["b5"]]])


def gravity_numpy(q: Sequence[float], params: Mapping[str, float]) -> np.ndarray:
    """Gravity torque ``G(q)`` of eq. 8 (numpy)."""
    c12 = math.cos(q[0] + q[1])
    return np.array([params["g1"] * math.cos(q[0]) + params["g2"] * c12, params["g2"] * c12])


def numpy_dynamics(
    x: Sequence[float], u: Sequence[float], params: Mapping[str, float]
) -> np.ndarray:
    """Eq. 8 evaluated with numpy matrices (a second, literal transcription, for tests)."""
    x = np.asarray(x, dtype=float)
    q, dq = x[:2], x[2:]
    s2 = math.sin(q[1])
    C = -params["c1"] * s2 * np.array([[dq[1], dq[0] + dq[1]], [-dq[0], 0.0]])
    B = mass_matrix_numpy(q, params)
    ddq = np.linalg.solve(B, np.asarray(u, dtype=float) - C @ dq - gravity_numpy(q, params))
    return np.concatenate([dq, ddq])


def energy(x: Sequence[float], params: Mapping[str, float]) -> float:
    """Total energy ``0.5 dq' B dq + U(q)`` with ``U = g1 sin q1 + g2 sin(q1 + q2)``.

    ``dU/dq`` equals ``G(q)`` of eq. 8, so with zero torque this is conserved exactly when
    ``dB/dt - 2C`` is skew-symmetric (``c1 = +b4 = +b2/2``).
    """
    x = np.asarray(x, dtype=float)
    q, dq = x[:2], x[2:]
    kin = 0.5 * dq @ mass_matrix_numpy(q, params) @ dq
    pot = params["g1"] * math.sin(q[0]) + params["g2"] * math.sin(q[0] + q[1])
    return float(kin + pot)


# --------------------------------------------------------------------------------------------
# Integrators
# --------------------------------------------------------------------------------------------
def integrate(
    f: ca.Function,
    x: Any,
    u: Any,
    h: Any,
    method: str = "rk4",
    substeps: int = 1,
) -> Any:
    """One shooting interval of length ``h``: ``substeps`` steps of ``h / substeps``.

    Parameters
    ----------
    f : casadi.Function
        ``f(x, u) -> xdot``.
    x, u : casadi expression or array
        State at the start of the interval and the (constant) input.
    h : float or casadi expression
        Interval length (symbolic for the free-time OCPs).
    method : {'euler', 'heun', 'rk4'}
        Explicit Euler, explicit trapezoid (Heun), or classic fourth-order Runge-Kutta.
    substeps : int
        Number of equal substeps ``K``.

    Returns
    -------
    casadi expression
        State at the end of the interval.
    """
    if method not in INTEGRATORS:
        raise ValueError(f"unknown integrator {method!r}; expected one of {INTEGRATORS}")
    if int(substeps) < 1:
        raise ValueError("substeps must be >= 1")
    dt = h / int(substeps)
    for _ in range(int(substeps)):
        if method == "euler":
            x = x + dt * f(x, u)
        elif method == "heun":
            k1 = f(x, u)
            k2 = f(x + dt * k1, u)
            x = x + dt / 2 * (k1 + k2)
        else:
            k1 = f(x, u)
            k2 = f(x + dt / 2 * k1, u)
            k3 = f(x + dt / 2 * k2, u)
            k4 = f(x + dt * k3, u)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def make_step(f: ca.Function, method: str = "rk4", substeps: int = 1) -> ca.Function:
    """Return the discrete step as a CasADi function ``F(x, u, h) -> x_next``."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    h = ca.SX.sym("h")
    xn = integrate(f, x, u, h, method, substeps)
    return ca.Function("F", [x, u, h], [xn], ["x", "u", "h"], ["x_next"])


# --------------------------------------------------------------------------------------------
# OCPs
# --------------------------------------------------------------------------------------------
def weight_matrix(w: float | Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    """Scalar -> ``w I``, vector -> ``diag(w)``, matrix -> itself (checked ``n x n``)."""
    a = np.asarray(w, dtype=float)
    if a.ndim == 0:
        return float(a) * np.eye(n)
    if a.ndim == 1:
        if a.shape != (n,):
            raise ValueError(f"weight vector must have length {n}, got {a.shape}")
        return np.diag(a)
    if a.shape != (n, n):
        raise ValueError(f"weight matrix must be {n}x{n}, got {a.shape}")
    return a


def default_initial_guess(
    N: int,
    x0: Sequence[float],
    x_goal: Sequence[float],
    params: Mapping[str, float] = EXACT_PARAMS,
    u_max: float = 1000.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Straight line in state space and gravity compensation along it.

    Returns
    -------
    X : ndarray, shape (N+1, 4)
        ``x0 + k/N (x_goal - x0)``.
    U : ndarray, shape (N, 2)
        ``G(q_k)`` at the nodes ``k < N``, clipped to ``[-u_max, u_max]``.
    """
    x0 = np.asarray(x0, dtype=float)
    xg = np.asarray(x_goal, dtype=float)
    s = np.linspace(0.0, 1.0, N + 1)[:, None]
    X = x0[None, :] + s * (xg - x0)[None, :]
    U = np.array([gravity_numpy(X[k, :2], params) for k in range(N)]).reshape(N, NU)
    return X, np.clip(U, -u_max, u_max)


@dataclass
class OCPResult:
    """Result of one IPOPT solve."""

    objective: float
    t_final: float
    X: np.ndarray
    U: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    kind: str = ""
    w: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    lam_x: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    lam_g: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def __getitem__(self, key: str) -> Any:
        """Dict-style access (``res['objective']``)."""
        return getattr(self, key)

    def as_dict(self) -> dict[str, Any]:
        """The public fields as a plain dict."""
        keys = (
            "objective",
            "t_final",
            "X",
            "U",
            "status",
            "success",
            "iterations",
            "solve_time_s",
            "kind",
        )
        return {k: getattr(self, k) for k in keys}


def timed_solve(solver: ca.Function, args: dict[str, Any]) -> tuple[dict, np.ndarray, float, dict]:
    """Call an ``nlpsol`` with ``args``: ``(solution, w (flat), seconds of the call, stats)``."""
    t0 = time.perf_counter()
    sol = solver(**args)
    dt = time.perf_counter() - t0
    return sol, np.asarray(sol["x"]).ravel(), dt, solver.stats()


class CasadiOCP:
    """One of the report's OCPs as a prebuilt IPOPT solver (direct multiple shooting).

    Decision vector ``w = [x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N (, t_f)]``.
    Constraints ``g = [x_0 - x0, x_1 - F(x_0, u_0), ..., x_N - F(x_{N-1}, u_{N-1})
    (, x_N - x_goal)]``, all equalities. The NLP parameter is ``p = [x0, x_goal]``, so the same
    solver serves any start and goal.

    Parameters
    ----------
    kind : {'terminal-constraint', 'terminal-penalty', 'min-time', 'energy-time'}
        OCP (12), (16), (20) or (22) of the report.
    integrator : {'euler', 'heun', 'rk4'}
    N : int
        Number of shooting intervals.
    h : float
        Interval length (ignored for the free-time kinds, where ``h = t_f / N``).
    substeps : int
        Integrator substeps per interval.
    x_goal : sequence of 4 floats
        Default goal (can be changed per solve).
    Q, R, P : float, vector or matrix
        Weights; ``R=None`` means 0.1 for (12)/(16)/(20) and 1.0 for (22).
    w_T : float
        Time weight of (22).
    v_max, u_max : float
        Bounds on ``|dq_i|`` (every node) and ``|tau_i|``.
    tf_bounds : (float, float)
        Bounds on ``t_f`` for the free-time kinds.
    params : mapping
        Model parameters of eq. 8.
    tol, max_iter : float, int
        IPOPT options.
    ipopt_options : mapping, optional
        Extra IPOPT options (keys without the ``ipopt.`` prefix), applied last.
    u_ref : {None, 'gravity'}
        Input reference of (12)/(16): ``None`` penalises ``u' R u`` (the report), ``'gravity'``
        penalises ``(u - G(q_goal))' R (u - G(q_goal))`` with ``G`` of eq. 8 (what arm_sqp
        does by default; equal for the report's upright goal).
    warm_start : bool
        Also build a second solver with IPOPT's warm-start options (used by
        :meth:`solve` when ``lam_x0``/``lam_g0`` are given).
    """

    def __init__(
        self,
        kind: str,
        *,
        integrator: str = "rk4",
        N: int = 60,
        h: float = 0.05,
        substeps: int = 1,
        x_goal: Sequence[float] = X_GOAL_DEFAULT,
        Q: Any = 10.0,
        R: Any = None,
        P: Any = 1e8,
        w_T: float = 1e6,
        v_max: float = 1.5 * math.pi,
        u_max: float = 1000.0,
        tf_bounds: tuple[float, float] = (0.1, 10.0),
        params: Mapping[str, float] = EXACT_PARAMS,
        tol: float = 1e-10,
        max_iter: int = 3000,
        ipopt_options: Mapping[str, Any] | None = None,
        warm_start: bool = False,
        u_ref: str | None = None,
    ) -> None:
        if kind not in OCP_KINDS:
            raise ValueError(f"unknown OCP kind {kind!r}; expected one of {OCP_KINDS}")
        if R is None:
            R = 1.0 if kind == "energy-time" else 0.1
        self.kind = kind
        self.integrator = integrator
        self.N = int(N)
        self.h = float(h)
        self.substeps = int(substeps)
        self.x_goal = np.asarray(x_goal, dtype=float)
        self.Q = weight_matrix(Q, NX)
        self.R = weight_matrix(R, NU)
        self.P = weight_matrix(P, NX)
        self.w_T = float(w_T)
        self.v_max = float(v_max)
        self.u_max = float(u_max)
        self.tf_bounds = (float(tf_bounds[0]), float(tf_bounds[1]))
        self.params = dict(params)
        self.free_time = kind in ("min-time", "energy-time")
        self.terminal_constraint = kind != "terminal-penalty"
        self.f = closed_form_dynamics(self.params)
        self.F = make_step(self.f, integrator, self.substeps)

        nx, nu, n = NX, NU, self.N
        self.n_w = (n + 1) * nx + n * nu + (1 if self.free_time else 0)
        w = ca.MX.sym("w", self.n_w)
        p = ca.MX.sym("p", 2 * nx)
        x0_p, xg_p = p[:nx], p[nx:]
        xs = [w[self._ix(k)] for k in range(n + 1)]
        us = [w[self._iu(k)] for k in range(n)]
        tf = w[-1] if self.free_time else None
        hk = tf / n if self.free_time else self.h

        Qm, Rm, Pm = (ca.DM(m) for m in (self.Q, self.R, self.P))
        J = 0
        g = [xs[0] - x0_p]
        if u_ref not in (None, "gravity"):
            raise ValueError(f"u_ref must be None or 'gravity', got {u_ref!r}")
        ur = 0
        if u_ref == "gravity":  # G(q_goal) of eq. 8, the goal being the NLP parameter
            c12 = ca.cos(xg_p[0] + xg_p[1])
            g2 = self.params["g2"] * c12
            ur = ca.vertcat(self.params["g1"] * ca.cos(xg_p[0]) + g2, g2)
        for k in range(n):
            if kind in ("terminal-constraint", "terminal-penalty"):
                e = xs[k] - xg_p
                J = J + ca.bilin(Qm, e, e) + ca.bilin(Rm, us[k] - ur, us[k] - ur)
            elif kind == "energy-time":
                J = J + ca.bilin(Rm, us[k], us[k])
            g.append(xs[k + 1] - self.F(xs[k], us[k], hk))
        if kind == "terminal-penalty":
            e = xs[n] - xg_p
            J = J + ca.bilin(Pm, e, e)
        elif kind == "min-time":
            J = J + tf
        elif kind == "energy-time":
            J = J + self.w_T * tf
        if self.terminal_constraint:
            g.append(xs[n] - xg_p)
        g = ca.vertcat(*g)
        self.n_g = int(g.shape[0])

        lbw = np.full(self.n_w, -np.inf)
        ubw = np.full(self.n_w, np.inf)
        for k in range(n + 1):
            i = k * (nx + nu)
            lbw[i + 2 : i + 4] = -self.v_max
            ubw[i + 2 : i + 4] = self.v_max
        for k in range(n):
            i = k * (nx + nu) + nx
            lbw[i : i + nu] = -self.u_max
            ubw[i : i + nu] = self.u_max
        if self.free_time:
            lbw[-1], ubw[-1] = self.tf_bounds
        self.lbw, self.ubw = lbw, ubw
        self.lbg = np.zeros(self.n_g)
        self.ubg = np.zeros(self.n_g)

        opts: dict[str, Any] = {
            "expand": True,
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": float(tol),
            "ipopt.max_iter": int(max_iter),
            "ipopt.mu_strategy": "adaptive",
        }
        for key, val in (ipopt_options or {}).items():
            opts["ipopt." + key] = val
        nlp = {"x": w, "p": p, "f": J, "g": g}
        self.solver = ca.nlpsol("peer_" + kind.replace("-", "_"), "ipopt", nlp, opts)
        self.warm_solver = None
        if warm_start:
            wopts = dict(opts)
            wopts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.warm_start_bound_push": 1e-9,
                    "ipopt.warm_start_bound_frac": 1e-9,
                    "ipopt.warm_start_slack_bound_push": 1e-9,
                    "ipopt.warm_start_slack_bound_frac": 1e-9,
                    "ipopt.warm_start_mult_bound_push": 1e-9,
                    "ipopt.mu_init": 1e-6,
                }
            )
            for key, val in (ipopt_options or {}).items():
                wopts["ipopt." + key] = val
            self.warm_solver = ca.nlpsol("peer_warm_" + kind.replace("-", "_"), "ipopt", nlp, wopts)

    # index helpers ---------------------------------------------------------------------------
    def _ix(self, k: int) -> slice:
        i = k * (NX + NU)
        return slice(i, i + NX)

    def _iu(self, k: int) -> slice:
        i = k * (NX + NU) + NX
        return slice(i, i + NU)

    def pack(self, X: np.ndarray, U: np.ndarray, tf: float | None = None) -> np.ndarray:
        """Stack ``X (N+1, 4)``, ``U (N, 2)`` (and ``t_f``) into the decision vector."""
        X = np.asarray(X, dtype=float).reshape(self.N + 1, NX)
        U = np.asarray(U, dtype=float).reshape(self.N, NU)
        w = np.zeros(self.n_w)
        for k in range(self.N + 1):
            w[self._ix(k)] = X[k]
        for k in range(self.N):
            w[self._iu(k)] = U[k]
        if self.free_time:
            w[-1] = 3.0 if tf is None else float(tf)
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Inverse of :meth:`pack`: ``(X, U, t_f)`` (``t_f = N h`` for fixed time)."""
        w = np.asarray(w, dtype=float).ravel()
        X = np.array([w[self._ix(k)] for k in range(self.N + 1)])
        U = np.array([w[self._iu(k)] for k in range(self.N)])
        tf = float(w[-1]) if self.free_time else self.N * self.h
        return X, U, tf

    # solve -----------------------------------------------------------------------------------
    def solve(
        self,
        x0: Sequence[float] = X0_DEFAULT,
        X_init: np.ndarray | None = None,
        U_init: np.ndarray | None = None,
        tf_init: float = 3.0,
        *,
        x_goal: Sequence[float] | None = None,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
    ) -> OCPResult:
        """Solve from ``x0``; only the ``solver(...)`` call is timed.

        Parameters
        ----------
        x0 : sequence of 4 floats
            Initial state (an NLP parameter).
        X_init, U_init : ndarray, optional
            Primal initial guess; ``None`` uses :func:`default_initial_guess` for both (if only
            ``U_init`` is ``None``, gravity compensation along ``X_init`` is used).
        tf_init : float
            Initial guess of ``t_f`` (free-time kinds only).
        x_goal : sequence of 4 floats, optional
            Goal (defaults to the one given at construction).
        lam_x0, lam_g0 : ndarray, optional
            Dual initial guess. If given and the warm-start solver exists, it is used.
        """
        x0 = np.asarray(x0, dtype=float)
        xg = self.x_goal if x_goal is None else np.asarray(x_goal, dtype=float)
        if X_init is None:
            X_init, U_guess = default_initial_guess(self.N, x0, xg, self.params, self.u_max)
            if U_init is None:
                U_init = U_guess
        elif U_init is None:
            X_init = np.asarray(X_init, dtype=float).reshape(self.N + 1, NX)
            U_init = np.clip(
                [gravity_numpy(X_init[k, :2], self.params) for k in range(self.N)],
                -self.u_max,
                self.u_max,
            )
        w0 = self.pack(X_init, U_init, tf_init)
        args: dict[str, Any] = dict(
            x0=w0,
            p=np.concatenate([x0, xg]),
            lbx=self.lbw,
            ubx=self.ubw,
            lbg=self.lbg,
            ubg=self.ubg,
        )
        solver = self.solver
        if lam_x0 is not None and lam_g0 is not None:
            args["lam_x0"] = lam_x0
            args["lam_g0"] = lam_g0
            if self.warm_solver is not None:
                solver = self.warm_solver
        sol, w, dt, stats = timed_solve(solver, args)
        X, U, tf = self.unpack(w)
        return OCPResult(
            objective=float(sol["f"]),
            t_final=tf,
            X=X,
            U=U,
            status=str(stats.get("return_status", "")),
            success=bool(stats.get("success", False)),
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=dt,
            kind=self.kind,
            w=w,
            lam_x=np.asarray(sol["lam_x"]).ravel(),
            lam_g=np.asarray(sol["lam_g"]).ravel(),
        )


def solve_ocp(
    kind: str,
    *,
    integrator: str = "rk4",
    N: int = 60,
    h: float = 0.05,
    substeps: int = 1,
    x0: Sequence[float] = X0_DEFAULT,
    x_goal: Sequence[float] = X_GOAL_DEFAULT,
    Q: Any = 10.0,
    R: Any = None,
    P: Any = 1e8,
    w_T: float = 1e6,
    v_max: float = 1.5 * math.pi,
    u_max: float = 1000.0,
    tf_bounds: tuple[float, float] = (0.1, 10.0),
    params: Mapping[str, float] = EXACT_PARAMS,
    X_init: np.ndarray | None = None,
    U_init: np.ndarray | None = None,
    tf_init: float = 3.0,
    tol: float = 1e-10,
    max_iter: int = 3000,
) -> OCPResult:
    """Build a :class:`CasadiOCP` and solve it once (see that class for the arguments).

    ``R=None`` means 0.1 I, except 1.0 I for ``'energy-time'`` (the report's OCP 22).
    """
    ocp = CasadiOCP(
        kind,
        integrator=integrator,
        N=N,
        h=h,
        substeps=substeps,
        x_goal=x_goal,
        Q=Q,
        R=R,
        P=P,
        w_T=w_T,
        v_max=v_max,
        u_max=u_max,
        tf_bounds=tf_bounds,
        params=params,
        tol=tol,
        max_iter=max_iter,
    )
    return ocp.solve(x0, X_init, U_init, tf_init)


# --------------------------------------------------------------------------------------------
# Closed-loop NMPC
# --------------------------------------------------------------------------------------------
def _shift_blocks(v: np.ndarray, n_blocks: int, size: int, by: int = 1) -> np.ndarray:
    """Shift the first ``n_blocks`` blocks of ``size`` entries forward by ``by`` blocks.

    Block ``k`` takes the old block ``k + by``; the last ``by`` blocks keep their old values;
    entries after the blocks are unchanged.
    """
    old = np.asarray(v, dtype=float).ravel()
    out = old.copy()
    m = n_blocks * size
    out[: m - by * size] = old[by * size : m]
    return out


def _fill_tail(w: np.ndarray, old: np.ndarray, N: int, by: int) -> None:
    """After a shift by ``by``: nodes ``N-by .. N`` take the old ``x_N`` part, inputs
    ``N-by .. N-1`` the old ``u_{N-1}`` part (``w``, ``old`` laid out as [x_0, u_0, ..., x_N])."""
    blk = NX + NU
    for k in range(N - by, N + 1):
        w[k * blk : k * blk + NX] = old[N * blk : N * blk + NX]
        if k < N:
            w[k * blk + NX : (k + 1) * blk] = old[(N - 1) * blk + NX : N * blk]


class CasadiNMPC:
    """Warm-started NMPC on OCP (16) (report's closed-loop setting).

    RK4, ``N = 60``, ``h = 0.1`` s, 2 substeps by default. The measured state enters the NLP as
    a parameter, so one solver is built once. After each solve the primal and dual solution is
    shifted by one interval and used as the next initial guess (IPOPT warm start).

    Parameters
    ----------
    N, h, substeps, integrator, Q, R, P, v_max, u_max, x_goal, params
        As in :class:`CasadiOCP` (``params`` is the controller's model).
    tol, max_iter : float, int
        IPOPT options of every solve. With ``P = 1e8`` the attainable dual infeasibility is
        about 1e-8 (rounding of ``2 P (x_N - x_g)``), so ``tol = 1e-8`` makes some steps end
        at "Solved_To_Acceptable_Level" after ``acceptable_iter`` wasted iterations; the
        default 1e-7 avoids that.
    warm_start_ipopt : bool
        Use IPOPT's ``warm_start_init_point`` with the shifted duals (otherwise only the primal
        guess is shifted and IPOPT starts its barrier from scratch).
    shift_by : int
        Intervals per sample ``m``: the warm start moves the solution by ``m`` intervals.
    """

    def __init__(
        self,
        *,
        N: int = 60,
        h: float = 0.1,
        substeps: int = 2,
        integrator: str = "rk4",
        Q: Any = 10.0,
        R: Any = 0.1,
        P: Any = 1e8,
        v_max: float = 1.5 * math.pi,
        u_max: float = 1000.0,
        x_goal: Sequence[float] = X_GOAL_DEFAULT,
        params: Mapping[str, float] = EXACT_PARAMS,
        tol: float = 1e-7,
        max_iter: int = 1000,
        warm_start_ipopt: bool = True,
        shift_by: int = 1,
    ) -> None:
        self.shift_by = int(shift_by)
        self.ocp = CasadiOCP(
            "terminal-penalty",
            integrator=integrator,
            N=N,
            h=h,
            substeps=substeps,
            x_goal=x_goal,
            Q=Q,
            R=R,
            P=P,
            v_max=v_max,
            u_max=u_max,
            params=params,
            tol=tol,
            max_iter=max_iter,
            warm_start=warm_start_ipopt,
        )
        self.warm_start_ipopt = warm_start_ipopt
        self.last: OCPResult | None = None

    def reset(self) -> None:
        """Forget the previous solution (next step starts cold from the default guess)."""
        self.last = None

    def step(self, x_measured: Sequence[float]) -> tuple[np.ndarray, dict[str, Any]]:
        """Solve the OCP from ``x_measured`` and return the first input.

        Returns
        -------
        u0 : ndarray, shape (2,)
        info : dict
            ``solve_time_s``, ``iterations``, ``status``, ``success``, ``objective``, and the
            full predicted ``X``, ``U``.
        """
        ocp = self.ocp
        x_measured = np.asarray(x_measured, dtype=float)
        if self.last is None:
            res = ocp.solve(x_measured)
        else:
            nb = ocp.N + 1  # blocks of (x_k, u_k); the last one holds x_N only
            blk, by = NX + NU, self.shift_by
            w = np.concatenate([self.last.w, np.zeros(NU)])  # pad x_N to a full block
            w = _shift_blocks(w, nb, blk, by)[: ocp.n_w]
            _fill_tail(w, self.last.w, ocp.N, by)  # x_{N-m..N} := x_N, u_{N-m..N-1} := u_{N-1}
            X, U, _ = ocp.unpack(w)
            if self.warm_start_ipopt:
                lx = np.concatenate([self.last.lam_x, np.zeros(NU)])
                lx = _shift_blocks(lx, nb, blk, by)[: ocp.n_w]
                _fill_tail(lx, self.last.lam_x, ocp.N, by)
                # g = [x_0 - x0, c_0, ..., c_{N-1}]: multiplier of g_0 is the costate at node
                # 0, that of c_k the costate at node k+1, so shift all N+1 blocks by m.
                lg = _shift_blocks(self.last.lam_g, ocp.N + 1, NX, by)
                res = ocp.solve(x_measured, X, U, lam_x0=lx, lam_g0=lg)
            else:
                res = ocp.solve(x_measured, X, U)
        self.last = res
        info = dict(
            solve_time_s=res.solve_time_s,
            iterations=res.iterations,
            status=res.status,
            success=res.success,
            objective=res.objective,
            X=res.X,
            U=res.U,
        )
        return res.U[0].copy(), info


@dataclass
class ClosedLoopResult:
    """Closed-loop trajectory and per-step solver data."""

    X: np.ndarray
    U: np.ndarray
    step_times: list[float]
    iterations: list[int]
    statuses: list[str]


def simulate_closed_loop(
    steps: int = 50,
    *,
    x0: Sequence[float] = X0_DEFAULT,
    plant_params: Mapping[str, float] = EXACT_PARAMS,
    plant_substeps: int = 10,
    stop_tol: float | None = None,
    nmpc: CasadiNMPC | None = None,
    sample_multiple: int = 1,
    **nmpc_kwargs: Any,
) -> ClosedLoopResult:
    """Run :class:`CasadiNMPC` against the exact plant (RK4 with ``plant_substeps`` per sample).

    Parameters
    ----------
    steps : int
        Number of samples.
    x0 : sequence of 4 floats
        Initial plant state.
    plant_params : mapping
        Plant model parameters.
    plant_substeps : int
        RK4 substeps of the plant per controller interval.
    stop_tol : float, optional
        Stop early once ``||x - x_goal|| < stop_tol``.
    nmpc : CasadiNMPC, optional
        Controller to use (built from ``nmpc_kwargs`` otherwise).
    sample_multiple : int
        Controller intervals per sample ``m``: the plant gets the plan's first ``m`` inputs,
        each for one interval (``U`` then has ``m`` rows per sample).
    """
    m = int(sample_multiple)
    if nmpc is None:
        nmpc_kwargs.setdefault("shift_by", m)
    ctrl = nmpc if nmpc is not None else CasadiNMPC(**nmpc_kwargs)
    ts = ctrl.ocp.h
    plant = make_step(closed_form_dynamics(plant_params), "rk4", plant_substeps)
    x = np.asarray(x0, dtype=float)
    xs, us, times, iters, stats = [x.copy()], [], [], [], []
    for _ in range(steps):
        if stop_tol is not None and np.linalg.norm(x - ctrl.ocp.x_goal) < stop_tol:
            break
        u, info = ctrl.step(x)
        times.append(info["solve_time_s"])
        iters.append(info["iterations"])
        stats.append(info["status"])
        for uk in info["U"][:m] if m > 1 else [u]:
            x = np.asarray(plant(x, uk, ts)).ravel()
            us.append(np.asarray(uk, dtype=float))
        xs.append(x.copy())
    return ClosedLoopResult(
        X=np.array(xs),
        U=np.array(us).reshape(-1, NU),
        step_times=times,
        iterations=iters,
        statuses=stats,
    )


def run_closed_loop(steps: int = 50, **kwargs: Any) -> list[float]:
    """Closed-loop NMPC run; returns the IPOPT solve time [s] of every step."""
    return simulate_closed_loop(steps, **kwargs).step_times


# --------------------------------------------------------------------------------------------
# Reference table
# --------------------------------------------------------------------------------------------
def _reference_cases() -> list[tuple[str, dict[str, Any]]]:
    """The reference runs printed by :func:`main` (all from the default initial guess)."""
    cases: list[tuple[str, dict[str, Any]]] = []
    for kind in ("terminal-constraint", "terminal-penalty"):
        for integ in ("rk4", "heun"):
            for h, n in ((0.05, 60), (0.10, 30)):
                cases.append((kind, dict(integrator=integ, N=n, h=h)))
    # The closed-loop OCP from x0. With P = 1e8 the dual infeasibility cannot go below about
    # 3e-10 (scaled) in double precision (rounding of 2 P (x_N - x_g)), so IPOPT stops at
    # "Solved_To_Acceptable_Level" with tol = 1e-10 (same objective to 1e-15); tol = 1e-9
    # gives "Solve_Succeeded".
    cases.append(("terminal-penalty", dict(integrator="rk4", N=60, h=0.1, substeps=2, tol=1e-9)))
    for kind in ("min-time", "energy-time"):
        cases.append((kind, dict(integrator="heun", N=100, tf_init=3.0)))
    # Both free-time OCPs have several local minima; tf_init selects one of them.
    for kind in ("min-time", "energy-time"):
        cases.append((kind, dict(integrator="heun", N=100, tf_init=2.0)))
    return cases


def main() -> None:
    """Print the reference table and a few NMPC step times."""
    hdr = (
        f"{'OCP':<20} {'integ':<5} {'N':>4} {'h':>5} {'K':>2} {'tf0':>4} {'tol':>6} "
        f"{'objective':>22} {'t_f':>14} {'iter':>5} {'time[s]':>8}  status"
    )
    print(hdr)
    print("-" * len(hdr))
    all_ok = True
    for kind, kw in _reference_cases():
        res = solve_ocp(kind, **kw)
        all_ok &= res.success
        h = f"{kw['h']:.2f}" if "h" in kw else "free"
        tf0 = f"{kw['tf_init']:.1f}" if "tf_init" in kw else "-"
        print(
            f"{kind:<20} {kw['integrator']:<5} {kw['N']:>4} {h:>5} {kw.get('substeps', 1):>2} "
            f"{tf0:>4} {kw.get('tol', 1e-10):>6.0e} {res.objective:>22.14g} "
            f"{res.t_final:>14.10f} {res.iterations:>5} {res.solve_time_s:>8.3f}  {res.status}"
        )
    print()
    cl = simulate_closed_loop(50)
    t = np.array(cl.step_times) * 1e3
    print("NMPC (OCP 16, RK4, N=60, h=0.1, 2 substeps), 50 closed-loop steps from x0:")
    it = cl.iterations
    print(f"  first step [ms]: {t[0]:.1f} ({it[0]} it, cold)")
    print(
        f"  warm steps [ms]: median {np.median(t[1:]):.1f}, p99 {np.percentile(t[1:], 99):.1f},"
        f" max {t[1:].max():.1f}; iterations median {int(np.median(it[1:]))}, max {max(it[1:])}"
    )
    print("  first 8 step times [ms]:", " ".join(f"{v:.1f}" for v in t[:8]))
    print("  statuses:", sorted(set(cl.statuses)))
    err = np.linalg.norm(cl.X[-1] - np.array(X_GOAL_DEFAULT))
    print(f"  final ||x - x_goal||: {err:.3e}")
    all_ok &= all(s == "Solve_Succeeded" for s in cl.statuses)
    print("\nALL SUCCEEDED" if all_ok else "\nSOME SOLVES FAILED")


if __name__ == "__main__":
    main()
