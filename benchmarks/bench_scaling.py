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
  ``res.timings["total"]`` and time per SQP iteration.
* **RTI**: ``run_closed_loop`` (nominal scenario, sampling time h, ``tol = 1e-12`` so that every
  sample runs); median and 99th percentile of the RTI step (preparation + feedback) and the
  median feedback phase (measurement to input) per sample.

At the end: fitted exponents of time per SQP iteration and RTI step against N (per arm) and
against the DoF (per N), ``time ~ N^a`` and ``time ~ DoF^b``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from dataclasses import dataclass

import numpy as np

import arm_sqp
from arm_sqp import Arm
from arm_sqp.closed_loop import ClosedLoopConfig, controller_ocp, run_closed_loop
from arm_sqp.robots import load_robot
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


def config_for(task: Task, N: int, samples: int) -> ClosedLoopConfig:
    return ClosedLoopConfig(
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


def run_sqp(task: Task, N: int, repeats: int) -> dict:
    ocp = controller_ocp(config_for(task, N, 1), task.arm)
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
    )


def run_rti(task: Task, N: int, samples: int) -> dict:
    res = run_closed_loop(config_for(task, N, samples), task.arm)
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
        f"{'arm':<19}{'DoF':>4}{'N':>5}{'SQP status':>12}{'iter':>6}{'SQP [ms]':>10}"
        f"{'ms/iter':>9}{'RTI med':>9}{'RTI p99':>9}{'feedback':>10}{'fallbacks':>10}"
    )
    print(header)
    print(" " * 62 + "[ms]".rjust(9) * 2 + "[ms]".rjust(10))
    print("-" * len(header))
    rows = []
    all_tasks = tasks()
    run_sqp(all_tasks[0], HORIZONS[0], 1)  # warm-up: first-call costs stay out of the table
    for task in all_tasks:
        for N in HORIZONS:
            row = dict(arm=task.label, dof=task.arm.nq, N=N, h=HORIZON_S / N)
            row.update(run_sqp(task, N, repeats))
            row.update(run_rti(task, N, samples))
            rows.append(row)
            print(
                f"{task.label:<19}{task.arm.nq:>4}{N:>5}{row['status']:>12}{row['iterations']:>6}"
                f"{row['sqp_ms']:>10.1f}{row['sqp_ms_per_iteration']:>9.2f}"
                f"{row['rti_median_ms']:>9.2f}{row['rti_p99_ms']:>9.2f}"
                f"{row['feedback_median_ms']:>10.3f}{row['fallback_samples']:>10}",
                flush=True,
            )
    print()
    print("fitted exponents: time ~ N^a (per arm), time ~ DoF^b (per N)")
    for label in dict.fromkeys(r["arm"] for r in rows):
        sub = [r for r in rows if r["arm"] == label]
        n = [r["N"] for r in sub]
        a_sqp = slope(n, [r["sqp_ms_per_iteration"] for r in sub])
        a_rti = slope(n, [r["rti_median_ms"] for r in sub])
        print(f"  {label:<19} SQP ms/iter a = {a_sqp:5.2f}   RTI step a = {a_rti:5.2f}")
    for N in HORIZONS:
        sub = [r for r in rows if r["N"] == N]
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
