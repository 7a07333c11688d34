"""RTI step with path constraints on the stage-wise QP path, against the general path and the
report's quadratic controller, on the UR5 (compiled model path, N = 40), in one run.

Run ``python benchmarks/bench_path_rows.py`` (``--samples K`` per loop, ``--rounds R``
repetitions of the four loops, interleaved: the machine's load changes).

The task is ``tests/terms_cases.py``'s ``ur5-obstacle`` case with the floor (the problem of
``benchmarks/bench_terms.py``): from rest upright to rest with ``tool0`` at (0.45, 0.25, 0.08)
m, RK4, N = 40 intervals of h = 0.05 s, a sample of 0.1 s (two inputs per sample).  Loops:

* ``quadratic`` -- the report's controller on the same task: problem (16)'s quadratic costs
  (``make_ocp("terminal-penalty")``) to the inverse-kinematics rest pose that
  ``ee_goal_ocp`` targets (constant Gauss-Newton Hessian, the one-call preparation);
* ``target`` -- ``ee_goal_ocp``'s end-effector costs, no path constraint;
* ``sphere+floor, general`` -- with the keep-out sphere and the floor, the QP on the general
  path as before the stage-wise path took path rows (OSQP with the band-LU polish,
  ``qp_settings={"stage_path": False}``);
* ``sphere+floor`` -- the same problem on the stage-wise path (the path rows in the Riccati,
  the one-call preparation).

Per sample the RTI step is the preparation plus the feedback; medians and 99th percentiles
over the samples of every round (the initial solve is not part of them).
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import arm_sqp  # noqa: E402
from arm_sqp.model.robots import load_robot  # noqa: E402
from arm_sqp.mpc import ClosedLoopConfig, RTIController, RTIOptions, run_closed_loop  # noqa: E402
from arm_sqp.ocp import make_ocp  # noqa: E402
from terms_cases import CASES, case_ocp  # noqa: E402

N, H, SAMPLE_TIME = 40, 0.05, 0.1
TARGET_MS = 0.5
"""Issue 11's target for the median RTI step [ms]."""
CASE = CASES["ur5-obstacle"]


def loop(ocp, arm, samples: int, qp_settings: dict | None = None) -> dict:
    """One RTI closed loop: step times [s], QP paths, fallbacks, final state."""
    ctrl = RTIController(ocp, RTIOptions(qp_settings=qp_settings or {}), SAMPLE_TIME)
    config = ClosedLoopConfig(
        x0=tuple(ocp.x0), x_goal=tuple(ocp.x_goal), N=N, h=H, sample_time=SAMPLE_TIME,
        max_samples=samples, converge="first", tol=1e-6,
    )  # fmt: skip
    paths = []
    res = run_closed_loop(
        config, arm, controller=ctrl, on_sample=lambda k, fb, x: paths.append(fb.qp_path)
    )
    return {
        "step": res.prepare_s + res.feedback_s,
        "prepare": res.prepare_s,
        "feedback": res.feedback_s,
        "paths": paths,
        "fallbacks": int(sum(1 for f in res.fallback if f)),
        "U": res.U,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40, help="samples per loop (40)")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the four loops (2)")
    args = parser.parse_args()
    print(
        f"arm_sqp {arm_sqp.__version__}, numpy {np.__version__}, python "
        f"{platform.python_version()}, {platform.machine()}"
    )
    arm = load_robot(CASE.robot)
    constrained = case_ocp(CASE, arm, N, H, floor=0.0)
    target = case_ocp(CASE, arm, N, H, constrained=False)
    quadratic = make_ocp(
        "terminal-penalty", arm, x0=constrained.x0, x_goal=constrained.x_goal, N=N, h=H
    )
    runs = {
        "quadratic": (quadratic, None),
        "target": (target, None),
        "sphere+floor, general": (constrained, {"stage_path": False}),
        "sphere+floor": (constrained, None),
    }
    print(
        f"UR5 {CASE.target} m, sphere {CASE.sphere}, floor z >= 0; RK4, N = {N}, h = {H:g} s, "
        f"sample {SAMPLE_TIME:g} s, {args.samples} samples x {args.rounds} rounds; ms\n"
    )
    out: dict[str, list] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, (ocp, settings) in runs.items():
            out[name].append(loop(ocp, arm, args.samples, settings))
    medians = {}
    for name, rs in out.items():
        cat = lambda key, rs=rs: 1e3 * np.concatenate([r[key] for r in rs])  # noqa: E731
        step = cat("step")
        medians[name] = float(np.median(step))
        paths = sorted({p for r in rs for p in r["paths"]})
        print(
            f"{name:24s} step median {np.median(step):6.3f} p99 {np.percentile(step, 99):6.3f}"
            f" | prepare {np.median(cat('prepare')):6.3f} feedback "
            f"{np.median(cat('feedback')):6.3f} | QP paths {', '.join(paths)}; fallbacks "
            f"{sum(r['fallbacks'] for r in rs)}"
        )
    a, b = out["sphere+floor"][-1]["U"], out["sphere+floor, general"][-1]["U"]
    print(f"\ninputs, stage-wise vs general path (last round): max |dU| {np.abs(a - b).max():.1e}")
    q, s = medians["quadratic"], medians["sphere+floor"]
    print(
        f"sphere+floor: general / stage-wise {medians['sphere+floor, general'] / s:.2f}x; "
        f"stage-wise / quadratic {s / q:.2f}x; target / quadratic {medians['target'] / q:.2f}x"
    )
    verdict = "met" if s <= TARGET_MS else "not met"
    print(f"target: median <= {TARGET_MS} ms with sphere + floor: {verdict} ({s:.3f} ms)")


if __name__ == "__main__":
    main()
