"""Independent CasADi + IPOPT peer for end-effector targets with keep-out spheres and floors.

Like :mod:`casadi_peer` this module does not import ``arm_sqp``.  The arm is either the
report's two-link arm in closed form (eq. 8, with its own planar forward kinematics) or a URDF
arm through adam-robotics' CasADi rigid-body algorithms (dynamics and forward kinematics; see
:mod:`casadi_urdf_peer`), never Pinocchio or arm_sqp's kinematics.

The problem (the definition of issue 11's terms, written out here; plain sums, no 1/2):

```text
min  sum_{k<N} [ (x_k - x_r)' Q (x_k - x_r) + (u_k - u_r)' R (u_k - u_r)
                 + (p(q_k) - p*)' W_run (p(q_k) - p*) ]
     + (p(q_N) - p*)' W_end (p(q_N) - p*) + (J(q_N) dq_N)' W_vel (J(q_N) dq_N)
     + (x_N - x_r)' P (x_N - x_r)
s.t. x_0 = x0,  x_{k+1} = RK4(x_k, u_k, h),  box bounds on x_1..x_N and u_0..u_{N-1},
     radius_i - |p(q_k) - c_i| <= 0  and  offset_j - n_j' p(q_k) <= 0   at nodes k = 1..N
```

``p(q)`` is the end-effector position [m] in the world, ``J = dp/dq``.  Decision vector
``w = [x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N]``; constraints ``g = [x_0 - x0, x_1 - F(x_0,
u_0), ..., x_N - F(x_{N-1}, u_{N-1}), h(x_1), ..., h(x_N)]`` with ``h`` the spheres then the
half-spaces of one node.  The start state is the NLP parameter, so one solver serves a closed
loop (:class:`TermsNMPC`, primal and dual warm start shifted by ``m`` intervals).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from casadi_peer import EXACT_PARAMS, OCPResult, closed_form_dynamics, timed_solve
from casadi_urdf_peer import urdf_dynamics


@dataclass(frozen=True)
class PeerArm:
    """An arm as CasADi functions: ``f(x, u) -> xdot``, ``fk(q) -> p (3,)``, ``G(q)``."""

    f: ca.Function
    fk: ca.Function
    G: ca.Function
    nq: int
    name: str

    def positions(self, Q: np.ndarray) -> np.ndarray:
        """End-effector positions [m] of the configurations ``Q (K, nq)``: ``(K, 3)``."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        return np.asarray(self.fk.map(Q.shape[0])(Q.T)).T.reshape(-1, 3)


def two_link_arm(params=EXACT_PARAMS, a1: float = 1.0, a2: float = 1.0) -> PeerArm:
    """The report's arm: eq. 8 and its end effector in the world x-z plane.

    ``p = (a1 cos q1 + a2 cos(q1 + q2), 0, a1 sin q1 + a2 sin(q1 + q2))`` (the URDF's joints
    turn about -y, q = 0 points along +x, q1 = pi/2 straight up).
    """
    q = ca.SX.sym("q", 2)
    p = ca.vertcat(
        a1 * ca.cos(q[0]) + a2 * ca.cos(q[0] + q[1]),
        0.0,
        a1 * ca.sin(q[0]) + a2 * ca.sin(q[0] + q[1]),
    )
    g2 = params["g2"] * ca.cos(q[0] + q[1])
    G = ca.vertcat(params["g1"] * ca.cos(q[0]) + g2, g2)
    return PeerArm(
        closed_form_dynamics(params),
        ca.Function("fk", [q], [p]),
        ca.Function("G", [q], [G]),
        2,
        "two-link (closed form)",
    )


def urdf_arm(urdf: str, joints: Sequence[str], frame: str) -> PeerArm:
    """A URDF arm through adam-robotics (joints not listed are fixed at zero)."""
    from adam.casadi import KinDynComputations

    f, G = urdf_dynamics(urdf, joints)
    kd = KinDynComputations(str(urdf), list(joints))
    q = ca.SX.sym("q", len(joints))
    p = kd.forward_kinematics(frame, ca.SX.eye(4), q)[:3, 3]
    return PeerArm(f, ca.Function("fk", [q], [p]), G, len(joints), f"{urdf} ({frame})")


def _mat(w, n: int) -> np.ndarray:
    a = np.asarray(w, dtype=float)
    return a * np.eye(n) if a.ndim == 0 else (np.diag(a) if a.ndim == 1 else a.reshape(n, n))


@dataclass
class EETask:
    """One end-effector problem (see the module docstring for the formula).

    Weights are scalars (times the identity), vectors (diagonals) or matrices; ``x_ref`` is the
    rest pose the state cost and the initial guess use, ``u_ref`` the input reference [Nm];
    ``spheres`` are ``(center [m], radius [m])``, ``halfspaces`` ``(normal, offset [m])``
    meaning ``n' p >= offset``.  Bounds are ``(lower, upper)`` arrays, ``None`` for none.
    """

    target: np.ndarray
    x0: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    N: int
    h: float
    Q: object = 0.0
    R: object = 0.0
    P: object = 0.0
    W_run: object = 0.0
    W_end: object = 0.0
    W_vel: object = 0.0
    spheres: tuple = ()
    halfspaces: tuple = ()
    x_bounds: tuple | None = None
    u_bounds: tuple | None = None
    weights: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        nx, nu = len(self.x0), len(self.u_ref)
        self.weights = {
            "Q": _mat(self.Q, nx), "R": _mat(self.R, nu), "P": _mat(self.P, nx),
            "W_run": _mat(self.W_run, 3), "W_end": _mat(self.W_end, 3),
            "W_vel": _mat(self.W_vel, 3),
        }  # fmt: skip

    @property
    def ng(self) -> int:
        """Path inequalities per node."""
        return len(self.spheres) + len(self.halfspaces)


def _rk4(f: ca.Function, nx: int, nu: int, h: float) -> ca.Function:
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return ca.Function("F", [x, u], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def _node_terms(arm: PeerArm, task: EETask):
    """Per-node CasADi functions: running cost, terminal cost, path inequalities."""
    nq, nu = arm.nq, len(task.u_ref)
    x, u = ca.SX.sym("x", 2 * nq), ca.SX.sym("u", nu)
    W = {k: ca.DM(v) for k, v in task.weights.items()}
    p = arm.fk(x[:nq])
    ep, ex, eu = p - ca.DM(task.target), x - ca.DM(task.x_ref), u - ca.DM(task.u_ref)
    run = ca.bilin(W["Q"], ex, ex) + ca.bilin(W["R"], eu, eu) + ca.bilin(W["W_run"], ep, ep)
    v = ca.jacobian(p, x[:nq]) @ x[nq:]
    end = ca.bilin(W["W_end"], ep, ep) + ca.bilin(W["W_vel"], v, v) + ca.bilin(W["P"], ex, ex)
    h = [r - ca.norm_2(p - ca.DM(np.asarray(c, float))) for c, r in task.spheres]
    h += [off - ca.dot(ca.DM(np.asarray(n, float)), p) for n, off in task.halfspaces]
    return (
        ca.Function("run", [x, u], [run]),
        ca.Function("end", [x], [end]),
        ca.Function("path", [x], [ca.vertcat(*h) if h else ca.SX(0, 1)]),
    )


def objective(arm: PeerArm, task: EETask, X: np.ndarray, U: np.ndarray) -> float:
    """The peer's objective of a trajectory ``X (N+1, nx)``, ``U (N, nu)`` (any source)."""
    run, end, _ = _node_terms(arm, task)
    X, U = np.asarray(X, float), np.asarray(U, float)
    total = float(np.sum(np.asarray(run.map(task.N)(X[:-1].T, U.T))))
    return total + float(end(X[-1]))


def signed_distances(arm: PeerArm, task: EETask, X: np.ndarray) -> np.ndarray:
    """``|p - c| - radius`` per sphere and ``n' p - offset`` per half-space: ``(K, ng)``
    at the states ``X (K, >= nq)``; >= 0 is safe."""
    P = arm.positions(np.atleast_2d(X)[:, : arm.nq])
    cols = [np.linalg.norm(P - np.asarray(c, float), axis=1) - r for c, r in task.spheres]
    cols += [P @ np.asarray(n, float) - off for n, off in task.halfspaces]
    return np.stack(cols, axis=1) if cols else np.zeros((len(P), 0))


def straight_guess(arm: PeerArm, task: EETask) -> tuple[np.ndarray, np.ndarray]:
    """Straight line from ``x0`` to ``x_ref`` in state space, gravity compensation along it."""
    s = np.linspace(0.0, 1.0, task.N + 1)[:, None]
    X = (1 - s) * np.asarray(task.x0, float) + s * np.asarray(task.x_ref, float)
    U = np.asarray(arm.G.map(task.N)(X[:-1, : arm.nq].T)).T
    if task.u_bounds is not None:
        U = np.clip(U, *task.u_bounds)
    return X, U


class TermsOCP:
    """:class:`EETask` on :class:`PeerArm` as a prebuilt IPOPT solver (``p`` = start state).

    ``warm_start=True`` also builds a solver with IPOPT's warm-start options (used when
    multipliers are passed to :meth:`solve`).
    """

    def __init__(
        self,
        arm: PeerArm,
        task: EETask,
        *,
        tol: float = 1e-10,
        max_iter: int = 3000,
        warm_start: bool = False,
        ipopt_options: dict | None = None,
        expand: bool = True,
    ) -> None:
        self.arm, self.task = arm, task
        nq, nu, N = arm.nq, len(task.u_ref), task.N
        nx = 2 * nq
        self.nx, self.nu, self.N, self.ng = nx, nu, N, task.ng
        F = _rk4(arm.f, nx, nu, task.h)
        run, end, path = _node_terms(arm, task)
        self.n_w = (N + 1) * nx + N * nu
        w, x0 = ca.MX.sym("w", self.n_w), ca.MX.sym("x0", nx)
        xs = [w[self._ix(k)] for k in range(N + 1)]
        us = [w[self._iu(k)] for k in range(N)]
        J = end(xs[N])
        g, ineq = [xs[0] - x0], []
        for k in range(N):
            J += run(xs[k], us[k])
            g.append(xs[k + 1] - F(xs[k], us[k]))
            if self.ng:
                ineq.append(path(xs[k + 1]))
        g = ca.vertcat(*g, *ineq)
        self.n_eq = (N + 1) * nx
        self.lbg = np.concatenate([np.zeros(self.n_eq), np.full(N * self.ng, -np.inf)])
        self.ubg = np.zeros(self.n_eq + N * self.ng)
        lbw, ubw = np.full(self.n_w, -np.inf), np.full(self.n_w, np.inf)
        for k in range(N + 1):
            if k > 0 and task.x_bounds is not None:
                lbw[self._ix(k)], ubw[self._ix(k)] = task.x_bounds
            if k < N and task.u_bounds is not None:
                lbw[self._iu(k)], ubw[self._iu(k)] = task.u_bounds
        self.lbw, self.ubw = lbw, ubw
        opts = {
            "expand": bool(expand), "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.tol": float(tol), "ipopt.max_iter": int(max_iter),
            "ipopt.mu_strategy": "adaptive",
        }  # fmt: skip
        opts.update({"ipopt." + k: v for k, v in (ipopt_options or {}).items()})
        nlp = {"x": w, "p": x0, "f": J, "g": g}
        self.solver = ca.nlpsol("terms_peer", "ipopt", nlp, opts)
        self.warm_solver = None
        if warm_start:
            wopts = dict(opts)
            for key in ("bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac",
                        "mult_bound_push"):  # fmt: skip
                wopts["ipopt.warm_start_" + key] = 1e-9
            wopts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6})
            self.warm_solver = ca.nlpsol("terms_peer_warm", "ipopt", nlp, wopts)

    def _ix(self, k: int) -> slice:
        i = k * (self.nx + self.nu)
        return slice(i, i + self.nx)

    def _iu(self, k: int) -> slice:
        i = k * (self.nx + self.nu) + self.nx
        return slice(i, i + self.nu)

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """``X (N+1, nx)``, ``U (N, nu)`` -> the decision vector."""
        w = np.zeros(self.n_w)
        for k in range(self.N + 1):
            w[self._ix(k)] = X[k]
            if k < self.N:
                w[self._iu(k)] = U[k]
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`pack`."""
        w = np.asarray(w, float).ravel()
        X = np.array([w[self._ix(k)] for k in range(self.N + 1)])
        U = np.array([w[self._iu(k)] for k in range(self.N)])
        return X, U

    def solve(self, x0=None, X=None, U=None, lam_x0=None, lam_g0=None) -> OCPResult:
        """Solve from ``x0`` (default the task's), from the primal guess ``X``, ``U`` (default
        :func:`straight_guess`) and, with the warm solver, the multipliers given."""
        x0 = np.asarray(self.task.x0 if x0 is None else x0, float)
        if X is None:
            X, U = straight_guess(self.arm, self.task)
        args = dict(x0=self.pack(X, U), p=x0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg,
                    ubg=self.ubg)  # fmt: skip
        solver = self.solver
        if lam_x0 is not None and self.warm_solver is not None:
            args.update(lam_x0=lam_x0, lam_g0=lam_g0)
            solver = self.warm_solver
        sol, w, dt, stats = timed_solve(solver, args)
        Xs, Us = self.unpack(w)
        return OCPResult(
            objective=float(sol["f"]), t_final=self.N * self.task.h, X=Xs, U=Us,
            status=str(stats.get("return_status", "")), success=bool(stats.get("success")),
            iterations=int(stats.get("iter_count", -1)), solve_time_s=dt, kind="ee-goal",
            w=w, lam_x=np.asarray(sol["lam_x"]).ravel(), lam_g=np.asarray(sol["lam_g"]).ravel(),
        )  # fmt: skip


def _shift(v: np.ndarray, blocks: int, size: int, m: int) -> np.ndarray:
    """Blocks ``k`` of ``v (blocks * size,)`` take blocks ``k + m``; the last ``m`` the last."""
    b = np.asarray(v, float).reshape(blocks, size).copy()
    b[: blocks - m] = b[m:].copy()
    b[blocks - m :] = b[-1]
    return b.ravel()


class TermsNMPC:
    """Warm-started converged NMPC on a :class:`TermsOCP` (measured state as the parameter).

    After each solve the primal solution and the multipliers are shifted by ``m`` intervals
    (the last ``m`` stages repeat the old last one) and IPOPT restarts from them.
    """

    def __init__(
        self, arm: PeerArm, task: EETask, m: int = 1, tol: float = 1e-8, expand: bool = True
    ) -> None:
        self.ocp = TermsOCP(arm, task, tol=tol, max_iter=1000, warm_start=True, expand=expand)
        self.m = int(m)
        self.last: OCPResult | None = None

    def step(self, x: np.ndarray) -> tuple[np.ndarray, OCPResult]:
        """Solve from the measured ``x``; returns the plan's first ``m`` inputs and the result."""
        o, m = self.ocp, self.m
        if self.last is None:
            res = o.solve(x)
        else:
            nb = o.nx + o.nu
            pad = np.concatenate([self.last.w, np.zeros(o.nu)])
            w = _shift(pad, o.N + 1, nb, m)[: o.n_w]
            w[o._iu(o.N - 1)] = self.last.U[-1]
            lx = _shift(np.concatenate([self.last.lam_x, np.zeros(o.nu)]), o.N + 1, nb, m)
            lg = self.last.lam_g
            eq = _shift(lg[: o.n_eq], o.N + 1, o.nx, m)
            ineq = _shift(lg[o.n_eq :], o.N, o.ng, m) if o.ng else lg[o.n_eq :]
            X, U = o.unpack(w)
            res = o.solve(x, X, U, lam_x0=lx[: o.n_w], lam_g0=np.concatenate([eq, ineq]))
        self.last = res
        return res.U[:m].copy(), res
