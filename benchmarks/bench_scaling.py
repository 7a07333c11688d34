"""SQP and RTI time against the number of joints (DoF) and the horizon N.

Run ``python benchmarks/bench_scaling.py`` (``--quick`` for one SQP repeat and fewer RTI
samples, ``--json FILE`` to save the numbers).

Arms (Pinocchio, through ``Arm.from_urdf``): 2 DoF the packaged two-link arm of the report;
3 DoF example-robot-data's UR5 with its wrist locked upright; 6 DoF the UR5; 7 DoF the Panda
(fingers locked).  Each does a rest-to-rest move of 0.1-0.3 rad per joint to a goal where gravity
(nearly) vanishes, with the closed loop's problem (OCP (16): RK4 with 2 substeps, Q = 10,
R = 0.1, P = 1e8) over a fixed horizon of 2 s, so h = 2 s / N, for N = 20, 40, 80.

* **SQP**: ``SQPSolver(ocp).solve()`` from the default guess (straight line, gravity
  compensation) with OSQP; a fresh solver per repeat, so the QP setup counts.  Median wall time
  ``res.timings["total"]`` and time per SQP iteration.  Two rows per case: the compiled model
  path (``dynamics="compiled"``, generated C, built before timing) and the interpreted Pinocchio
  path (``dynamics="interpreted"``).
* **IPOPT**: the same OCP as a CasADi multiple-shooting NLP (the arm's dynamics from
  :mod:`arm_sqp.dynamics.symbolic`, ``ddq = M^-1 (tau - b)`` in SX, the RK4 step a CasADi
  function called per interval, exact Hessian by CasADi's AD on the MX graph, not expanded:
  building an SX Hessian of a 7-DoF RK4 x 2 horizon takes minutes), started from the SQP's
  initial guess; median solve time of the prebuilt solver and its objective, for the ratios
  ``SQP / IPOPT``.  This is a plain CasADi setup, not a tuned one: for the URDF arms IPOPT
  spends most of its time in the CasADi virtual machine evaluating that Hessian.
* **RTI**: ``run_closed_loop`` (nominal scenario, sampling time h, ``tol = 1e-12`` so that every
  sample runs); median and 99th percentile of the RTI step (preparation + feedback) and the
  median feedback phase (measurement to input) per sample, on both model paths.

At the end: fitted exponents of time per SQP iteration and RTI step against N (per arm) and
against the DoF (per N), ``time ~ N^a`` and ``time ~ DoF^b``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

import arm_sqp
from arm_sqp import Arm
from arm_sqp.dynamics import symbolic
from arm_sqp.model.robots import load_robot
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, controller_ocp, run_closed_loop
from arm_sqp.ocp.transcription import MultipleShooting
from arm_sqp.sqp import SQPSolver

HORIZON_S = 2.0
HORIZONS = (20, 40, 80)
UR5_UPRIGHT = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])


@dataclass(frozen=True)
class Task:
    """An arm and its move ``q0 = q_goal + offset`` (both at rest)."""

    label: str
    arm: Arm
    q_goal: np.ndarray
    offset: np.ndarray

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate([self.q_goal + self.offset, np.zeros(self.arm.nq)])

    @property
    def x_goal(self) -> np.ndarray:
        return np.concatenate([self.q_goal, np.zeros(self.arm.nq)])


def tasks() -> list[Task]:
    ur5_3 = load_robot(
        "ur5",
        locked_joints=("wrist_1_joint", "wrist_2_joint", "wrist_3_joint"),
        reference_configuration={"wrist_1_joint": -np.pi / 2},
        name="ur5 (wrist locked)",
    )
    return [
        Task("two-link", Arm.from_urdf(), np.array([np.pi / 2, 0.0]), np.array([-0.3, 0.2])),
        Task("ur5, wrist locked", ur5_3, UR5_UPRIGHT[:3], np.array([0.2, 0.1, -0.1])),
        Task("ur5", load_robot("ur5"), UR5_UPRIGHT, np.array([0.2, 0.1, -0.1, 0.1, 0.2, -0.2])),
        Task(
            "panda",
            load_robot("panda"),
            np.array([0.0, -0.2191, 0.0, -0.3716, 0.0, 0.3, 0.785]),
            np.full(7, -0.1),
        ),
    ]


def config_for(task: Task, N: int, samples: int, dynamics: str = "compiled") -> ClosedLoopConfig:
    return ClosedLoopConfig(
        dynamics=dynamics,
        scenario="nominal",
        x0=tuple(task.x0),
        x_goal=tuple(task.x_goal),
        N=N,
        h=HORIZON_S / N,
        sample_time=HORIZON_S / N,
        substeps=2,
        max_samples=samples,
        tol=1e-12,
    )


def run_sqp(task: Task, N: int, repeats: int, dynamics: str) -> dict:
    ocp = controller_ocp(config_for(task, N, 1, dynamics), task.arm)
    times, res = [], None
    for _ in range(repeats):
        res = SQPSolver(ocp).solve()
        times.append(res.timings["total"])
    total = float(np.median(times))
    return dict(
        status=res.status,
        iterations=res.iterations,
        sqp_ms=1e3 * total,
        sqp_ms_per_iteration=1e3 * total / max(res.iterations, 1),
        qp_solve_ms=1e3 * res.timings["qp_solve"],
        linearize_ms=1e3 * res.timings["linearize"],
        objective=res.objective,
    )


def ipopt_solver(ocp):
    """CasADi + IPOPT on ``ocp`` (fixed time, quadratic cost): ``(solver, w0, lbw, ubw, lbg)``."""
    arm, N, nx, nu = ocp.model, ocp.N, ocp.model.nx, ocp.model.nu
    nq = arm.nq
    dyn, _ = symbolic.dynamics_functions(arm.model)
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    M, b = dyn(x[:nq], x[nq:])
    f = ca.Function("f", [x, u], [ca.vertcat(x[nq:], ca.solve(M, u - b))])
    dt = ocp.h / ocp.substeps
    xe = x
    for _ in range(ocp.substeps):
        k1 = f(xe, u)
        k2 = f(xe + dt / 2 * k1, u)
        k3 = f(xe + dt / 2 * k2, u)
        k4 = f(xe + dt * k3, u)
        xe = xe + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function("F", [x, u], [xe])
    ms = MultipleShooting(ocp)
    w = ca.MX.sym("w", ms.nz)
    X = [w[ms.ix[k]] for k in range(N + 1)]
    U = [w[ms.iu[k]] for k in range(N)]
    Q, R, P = (ca.DM(m) for m in (ocp.Q, ocp.R, ocp.P))
    J, g = 0, [X[0] - ocp.x0]
    for k in range(N):
        e, v = X[k] - ocp.x_goal, U[k] - ocp.u_ref
        J += ca.bilin(Q, e, e) + ca.bilin(R, v, v)
        g.append(X[k + 1] - F(X[k], U[k]))
    e = X[N] - ocp.x_goal
    J += ca.bilin(P, e, e)
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10}
    opts["ipopt.bound_relax_factor"] = 0.0
    solver = ca.nlpsol("ipopt_scaling", "ipopt", {"x": w, "f": J, "g": ca.vertcat(*g)}, opts)
    lbw = np.where(np.isfinite(ms.lb), ms.lb, -np.inf)
    ubw = np.where(np.isfinite(ms.ub), ms.ub, np.inf)
    return solver, ms.initial_guess(), lbw, ubw, np.zeros(ms.neq)


def run_ipopt(task: Task, N: int, repeats: int) -> dict:
    ocp = controller_ocp(config_for(task, N, 1), task.arm)
    solver, w0, lbw, ubw, lbg = ipopt_solver(ocp)
    times, sol = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=lbg)
        times.append(time.perf_counter() - t0)
    stats = solver.stats()
    return dict(
        ipopt_ms=1e3 * float(np.median(times)),
        ipopt_status=stats["return_status"],
        ipopt_iterations=stats["iter_count"],
        ipopt_objective=float(sol["f"]),
    )


def run_rti(task: Task, N: int, samples: int, dynamics: str) -> dict:
    res = run_closed_loop(config_for(task, N, samples, dynamics), task.arm)
    s = res.summary()
    return dict(
        rti_median_ms=s["rti_ms"]["median"],
        rti_p99_ms=s["rti_ms"]["p99"],
        feedback_median_ms=s["feedback_ms"]["median"],
        samples=res.samples_run,
        fallback_samples=s["fallback_samples"],
        final_error=res.final_error,
        initial_solve=res.init_status,
    )


def slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 SQP repeat, 20 RTI samples")
    parser.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    args = parser.parse_args(argv)
    repeats, samples = (1, 20) if args.quick else (3, 60)
    print(
        f"arm_sqp {arm_sqp.__version__}, python {platform.python_version()}, "
        f"{platform.machine()}; OSQP; horizon {HORIZON_S:g} s (h = {HORIZON_S:g} s / N), "
        f"RK4 x 2 substeps; SQP median of {repeats}, RTI over {samples} samples"
    )
    header = (
        f"{'arm':<19}{'DoF':>4}{'N':>5}{'model':>10}{'SQP status':>12}{'iter':>6}"
        f"{'SQP [ms]':>10}{'ms/iter':>9}{'/ IPOPT':>8}{'RTI med':>9}{'RTI p99':>9}"
        f"{'feedback':>10}{'fallbacks':>10}"
    )
    print(header)
    print(" " * 83 + "[ms]".rjust(9) * 2 + "[ms]".rjust(10))
    print("-" * len(header))
    rows = []
    all_tasks = tasks()
    for task in all_tasks:  # build (or load) every compiled kernel before timing
        SQPSolver(controller_ocp(config_for(task, HORIZONS[0], 1), task.arm))
    run_sqp(all_tasks[0], HORIZONS[0], 1, "compiled")  # warm-up: first-call costs out
    for task in all_tasks:
        for N in HORIZONS:
            ipopt = run_ipopt(task, N, repeats)
            print(
                f"{task.label:<19}{task.arm.nq:>4}{N:>5}{'IPOPT':>10}"
                f"{ipopt['ipopt_status'][:11]:>12}{ipopt['ipopt_iterations']:>6}"
                f"{ipopt['ipopt_ms']:>10.1f}",
                flush=True,
            )
            for dynamics in ("compiled", "interpreted"):
                row = dict(arm=task.label, dof=task.arm.nq, N=N, h=HORIZON_S / N)
                row.update(dynamics=dynamics, **ipopt)
                row.update(run_sqp(task, N, repeats, dynamics))
                row.update(run_rti(task, N, samples, dynamics))
                row["ratio_to_ipopt"] = row["sqp_ms"] / row["ipopt_ms"]
                rows.append(row)
                label = "compiled" if dynamics == "compiled" else "Pinocchio"
                print(
                    f"{task.label:<19}{task.arm.nq:>4}{N:>5}{label:>10}{row['status']:>12}"
                    f"{row['iterations']:>6}{row['sqp_ms']:>10.1f}"
                    f"{row['sqp_ms_per_iteration']:>9.2f}{row['ratio_to_ipopt']:>8.2f}"
                    f"{row['rti_median_ms']:>9.2f}{row['rti_p99_ms']:>9.2f}"
                    f"{row['feedback_median_ms']:>10.3f}{row['fallback_samples']:>10}",
                    flush=True,
                )
    diffs = [abs(r["objective"] - r["ipopt_objective"]) / abs(r["ipopt_objective"]) for r in rows]
    print(f"largest relative objective difference SQP vs IPOPT: {max(diffs):.2e}")
    print()
    print("fitted exponents: time ~ N^a (per arm), time ~ DoF^b (per N)")
    rows_c = [r for r in rows if r["dynamics"] == "compiled"]
    print("(compiled model path)")
    for label in dict.fromkeys(r["arm"] for r in rows_c):
        sub = [r for r in rows_c if r["arm"] == label]
        n = [r["N"] for r in sub]
        a_sqp = slope(n, [r["sqp_ms_per_iteration"] for r in sub])
        a_rti = slope(n, [r["rti_median_ms"] for r in sub])
        print(f"  {label:<19} SQP ms/iter a = {a_sqp:5.2f}   RTI step a = {a_rti:5.2f}")
    for N in HORIZONS:
        sub = [r for r in rows_c if r["N"] == N]
        d = [r["dof"] for r in sub]
        b_sqp = slope(d, [r["sqp_ms_per_iteration"] for r in sub])
        b_rti = slope(d, [r["rti_median_ms"] for r in sub])
        print(f"  N = {N:<15} SQP ms/iter b = {b_sqp:5.2f}   RTI step b = {b_rti:5.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
