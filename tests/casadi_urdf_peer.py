"""Independent CasADi + IPOPT peer for the tracking OCPs (12)/(16) on any fixed-base URDF arm.

Like :mod:`casadi_peer` (the two-link reference, whose result type it shares) this module
does not import ``arm_sqp``: the dynamics come from the URDF through adam-robotics' CasADi
rigid-body algorithms (CRBA mass matrix and RNEA bias force of the joint rows, base fixed),
not through Pinocchio, and the transcription is written out here.  Used for the UR5 rows of
``benchmarks/bench_random_tasks.py``.

Conventions (those of arm_sqp's OCPs (12) and (16)): ``x = [q, dq]``; RK4 with one step per
interval; cost ``sum_k (x_k - x_g)' Q (x_k - x_g) + (u_k - u_r)' R (u_k - u_r)`` plus
``(x_N - x_g)' P (x_N - x_g)`` for (16), or ``x_N = x_g`` for (12); ``u_r = G(q_g)``
(gravity at the goal); box bounds on ``q``, ``dq`` (every node but ``x_0``) and ``u``.
Gravity is 9.81 m/s^2 (Pinocchio's value; a URDF does not say).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import casadi as ca
import numpy as np

from casadi_peer import OCPResult

GRAVITY = 9.81


def urdf_dynamics(urdf: str, joints: Sequence[str], gravity: float = GRAVITY):
    """``(f(x, u) -> xdot, G(q) -> gravity torque)`` as CasADi functions, from the URDF."""
    from adam.casadi import KinDynComputations

    kd = KinDynComputations(str(urdf), list(joints), gravity=np.array([0, 0, -gravity, 0, 0, 0]))
    n = len(joints)
    q, dq, u = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("u", n)
    base = ca.SX.eye(4)
    M = kd.mass_matrix(base, q)[6:, 6:]
    h = kd.bias_force(base, q, ca.SX.zeros(6), dq)[6:]
    g = kd.bias_force(base, q, ca.SX.zeros(6), ca.SX.zeros(n))[6:]
    x = ca.vertcat(q, dq)
    f = ca.Function("f", [x, u], [ca.vertcat(dq, ca.solve(M, u - h))])
    return f, ca.Function("G", [q], [g])


class UrdfOCP:
    """OCP (12) or (16) for a URDF arm as a prebuilt IPOPT solver (direct multiple shooting).

    Parameters
    ----------
    kind : {'terminal-constraint', 'terminal-penalty'}
    urdf : str
        Path of the URDF.
    joints : sequence of str
        Actuated joints, in the order of ``q``.
    N, h : int, float
        Intervals and interval length [s].
    Q, R, P : float
        Scalar weights (times the identity).
    x_lower, x_upper, u_lower, u_upper : arrays
        Bounds on ``[q, dq]`` and ``u``.
    ipopt_options : dict, optional
        Extra IPOPT options (without the ``ipopt.`` prefix).
    """

    def __init__(
        self,
        kind: str,
        urdf: str,
        joints: Sequence[str],
        *,
        N: int,
        h: float,
        Q: float = 10.0,
        R: float = 0.1,
        P: float = 1e8,
        x_lower,
        x_upper,
        u_lower,
        u_upper,
        tol: float = 1e-10,
        max_iter: int = 3000,
        ipopt_options: dict | None = None,
    ) -> None:
        if kind not in ("terminal-constraint", "terminal-penalty"):
            raise ValueError(f"UrdfOCP solves (12) and (16), not {kind!r}")
        self.kind = kind
        self.f, self.G = urdf_dynamics(urdf, joints)
        n = len(joints)
        nx, nu = 2 * n, n
        self.nx, self.nu, self.N, self.h = nx, nu, int(N), float(h)
        xs = [ca.MX.sym(f"x{k}", nx) for k in range(N + 1)]
        us = [ca.MX.sym(f"u{k}", nu) for k in range(N)]
        p = ca.MX.sym("p", 2 * nx + nu)
        x0, xg, ur = p[:nx], p[nx : 2 * nx], p[2 * nx :]
        xk, uk = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        k1 = self.f(xk, uk)
        k2 = self.f(xk + h / 2 * k1, uk)
        k3 = self.f(xk + h / 2 * k2, uk)
        k4 = self.f(xk + h * k3, uk)
        F = ca.Function("F", [xk, uk], [xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        J, g = 0, [xs[0] - x0]
        for k in range(N):
            e, v = xs[k] - xg, us[k] - ur
            J += Q * ca.dot(e, e) + R * ca.dot(v, v)
            g.append(xs[k + 1] - F(xs[k], us[k]))
        e = xs[N] - xg
        if kind == "terminal-penalty":
            J += P * ca.dot(e, e)
        else:
            g.append(e)
        w = []
        lbw, ubw = [], []
        for k in range(N):
            w += [xs[k], us[k]]
            lo = np.full(nx, -np.inf) if k == 0 else np.asarray(x_lower, float)
            hi = np.full(nx, np.inf) if k == 0 else np.asarray(x_upper, float)
            lbw += [lo, np.asarray(u_lower, float)]
            ubw += [hi, np.asarray(u_upper, float)]
        w.append(xs[N])
        lbw.append(np.asarray(x_lower, float))
        ubw.append(np.asarray(x_upper, float))
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        g = ca.vertcat(*g)
        self.n_g = int(g.shape[0])
        opts = {
            "expand": True,
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.max_iter": max_iter,
            "ipopt.mu_strategy": "adaptive",
        }
        opts.update({"ipopt." + k: v for k, v in (ipopt_options or {}).items()})
        nlp = {"x": ca.vertcat(*w), "p": p, "f": J, "g": g}
        self.solver = ca.nlpsol("urdf_peer", "ipopt", nlp, opts)

    def solve(self, x0, x_goal) -> OCPResult:
        """From the straight line in state space with gravity compensation along it."""
        x0, xg = np.asarray(x0, float), np.asarray(x_goal, float)
        nq, N = self.nu, self.N
        s = np.linspace(0.0, 1.0, N + 1)[:, None]
        X = (1 - s) * x0 + s * xg
        lo_u, hi_u = self.lbw[self.nx : self.nx + nq], self.ubw[self.nx : self.nx + nq]
        U = np.array([np.clip(np.asarray(self.G(X[k, :nq])).ravel(), lo_u, hi_u) for k in range(N)])
        w0 = np.concatenate([np.concatenate([X[k], U[k]]) for k in range(N)] + [X[N]])
        ur = np.asarray(self.G(xg[:nq])).ravel()
        t0 = time.perf_counter()
        sol = self.solver(
            x0=w0,
            p=np.concatenate([x0, xg, ur]),
            lbx=self.lbw,
            ubx=self.ubw,
            lbg=np.zeros(self.n_g),
            ubg=np.zeros(self.n_g),
        )
        dt = time.perf_counter() - t0
        stats = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        nb = self.nx + nq
        Xo = np.array([w[k * nb : k * nb + self.nx] for k in range(N + 1)])
        Uo = np.array([w[k * nb + self.nx : (k + 1) * nb] for k in range(N)])
        return OCPResult(
            objective=float(sol["f"]),
            t_final=N * self.h,
            X=Xo,
            U=Uo,
            status=str(stats.get("return_status", "")),
            success=bool(stats.get("success", False)),
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=dt,
            kind=self.kind,
            w=w,
        )
