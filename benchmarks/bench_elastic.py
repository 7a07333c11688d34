"""Elastic and restoration QPs (issue 14): OSQP against PIQP on the same QPs, in one run.

A minimum-time (20) solve of the two-link arm from a poor guess (task 1 of
``bench_random_tasks.py --seed 1``, a guess through ``q1 = 3 pi / 2`` with ``t_f = 3 s``)
meets infeasible QPs in many iterations.  The script solves it twice, with the elastic QPs on
PIQP (the default, :func:`arm_sqp.sqp.elastic.elastic_backend`) and on OSQP's ADMM alone
(what the SQP used before; ``fallback_solver=""``, so that OSQP does not hand them to PIQP
either), and prints the SQP's iterations, objective and time for each; then it re-solves
every elastic and restoration QP of the PIQP run with both backends (fresh, no warm start)
and prints the median time per QP, how many each solved and the largest difference of the
optimal values where both solved.

    python benchmarks/bench_elastic.py
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_random_tasks as tasks  # noqa: E402
from arm_sqp import Arm  # noqa: E402
from arm_sqp.ocp import make_ocp  # noqa: E402
from arm_sqp.ocp.guess import tracking_rollout  # noqa: E402
from arm_sqp.qp.backends import make_backend  # noqa: E402
from arm_sqp.sqp import (  # noqa: E402
    SQPOptions,
    SQPSolver,
    elastic,  # noqa: E402
)


def case():
    """The (20) OCP of task 1 and its poor guess."""
    arm = Arm.from_urdf()
    kind, integ, N, _ = tasks.PROBLEMS["20"]
    x0, xg = tasks.random_tasks(arm, "two-link", 2, 1)[1]
    ocp = make_ocp(kind, arm, integrator=integ, N=N, x0=x0, x_goal=xg)
    return ocp, x0, xg


def guess(ms, x0, xg):
    s = np.linspace(0, 1, ms.N + 1)
    X = np.zeros((ms.N + 1, 4))
    for j, mid in enumerate((1.5 * np.pi, 0.0)):
        X[:, j] = np.interp(s, [0, 0.5, 1], [x0[j], mid, xg[j]])
    return tracking_rollout(ms, ms.pack(X, np.zeros((ms.N, 2)), 3.0))


def backend(name: str):
    """``piqp``, or OSQP without its fallback solver."""
    return make_backend(name, **({"fallback_solver": ""} if name == "osqp" else {}))


def run(ocp, x0, xg, solver: str, record: list | None = None):
    """One SQP solve with the elastic QPs on ``solver``; their data into ``record``."""
    orig, calls = elastic.ElasticSubproblem._solve, [0]
    make = elastic.make_backend

    def spy(self, Px, q, Ax, b_eq, lb, ub, price, x_start, y0):
        calls[0] += 1
        if record is not None:
            me = self.me
            P, A = self.P.copy(), self.A.copy()
            P.data = np.asarray(Px, float)
            A.data = np.concatenate([Ax, -np.ones(me), np.ones(me)])
            qe = np.concatenate([q, np.full(2 * me, price)])
            record.append((P, qe, A, b_eq.copy(), np.concatenate([lb, self._lb_s]),
                           np.concatenate([ub, self._ub_s])))  # fmt: skip
        return orig(self, Px, q, Ax, b_eq, lb, ub, price, x_start, y0)

    elastic.ELASTIC_SOLVER, elastic.ElasticSubproblem._solve = solver, spy
    elastic.make_backend = lambda name, **kw: backend(name) if name == solver else make(name, **kw)
    try:
        s = SQPSolver(ocp, SQPOptions())
        z0 = guess(s.ms, x0, xg)
        t0 = time.perf_counter()
        r = s.solve(z0)
        dt = time.perf_counter() - t0
    finally:
        elastic.ELASTIC_SOLVER, elastic.ElasticSubproblem._solve = "piqp", orig
        elastic.make_backend = make
    n_el = sum(e.elastic for e in r.log)
    print(f"elastic QPs on {solver:5s}: {r.status}, {r.iterations} SQP iterations "
          f"({n_el} elastic, {calls[0]} elastic/restoration QPs), objective {r.objective:.9g}, "
          f"{dt:.2f} s")  # fmt: skip
    return dt


def value(P, q, x) -> float:
    Pf = P + sp.triu(P, 1).T
    return float(0.5 * x @ Pf @ x + q @ x)


def main() -> None:
    warnings.simplefilter("ignore")
    ocp, x0, xg = case()
    qps: list = []
    t_piqp = run(ocp, x0, xg, "piqp", qps)
    t_osqp = run(ocp, x0, xg, "osqp")
    print(f"SQP time, elastic QPs on OSQP / on PIQP: {t_osqp / t_piqp:.1f}x")
    times = {"osqp": [], "piqp": []}
    solved = dict.fromkeys(times, 0)
    gap = 0.0
    for P, q, A, b, lb, ub in qps:
        vals = {}
        for name in times:
            be = backend(name)
            be.setup(P, q, A, b, lb, ub)
            t0 = time.perf_counter()
            res = be.solve()
            times[name].append(time.perf_counter() - t0)
            solved[name] += res.status == "solved"
            if res.status == "solved":
                vals[name] = value(P, q, res.x)
        if len(vals) == 2:
            gap = max(gap, abs(vals["osqp"] - vals["piqp"]) / max(1.0, abs(vals["piqp"])))
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"the {len(qps)} QPs of the PIQP run, fresh backends: median per QP OSQP "
          f"{1e3 * med['osqp']:.1f} ms ({solved['osqp']} solved), PIQP "
          f"{1e3 * med['piqp']:.1f} ms ({solved['piqp']} solved), ratio "
          f"{med['osqp'] / med['piqp']:.0f}x; largest relative difference of the optimal "
          f"values where both solved {gap:.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
