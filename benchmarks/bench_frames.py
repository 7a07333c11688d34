"""Cost of the frame kinematics the cost and constraint terms call: compiled against Pinocchio.

Run ``python benchmarks/bench_frames.py`` (``--quick``: the UR5 only, fewer repeats).  For each
arm (UR5 first: the RTI target is a whole UR5 N = 40 step with end-effector and obstacle terms
in 0.5 ms, so the frames must cost a few tens of microseconds) and two frames (the end
effector and the elbow's link) at K = 40 nodes, the median time per call of

* positions, positions + translation Jacobians, velocity Jacobians (``d(J v)/dq``, ``J``),
  each on the compiled kernel (:mod:`arm_sqp.dynamics.frames`, one ctypes call for the K
  nodes) and on the Pinocchio loop (:func:`arm_sqp.model.kinematics.pinocchio_frame_terms`:
  K x frames calls from Python), with their ratio;
* the arm's public ``frame_jacobian`` (input checks included) once the kernel is registered;

and the first build of the kernel in a fresh cache (CasADi code generation, gcc, the check
against Pinocchio) and the largest difference to Pinocchio over the timed states.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import timeit

import numpy as np

from arm_sqp import Arm
from arm_sqp.dynamics import frames
from arm_sqp.model.kinematics import pinocchio_frame_terms
from arm_sqp.model.robots import load_robot

ARMS = {
    "ur5": (lambda: load_robot("ur5"), ["tool0", "forearm_link"]),
    "panda": (lambda: load_robot("panda"), ["panda_hand_tcp", "panda_link4"]),
    "two-link": (Arm.from_urdf, ["ee", "link2"]),
}
K = 40


def median_time(fun, repeats: int) -> float:
    """Median over ``repeats`` of the time of one call [s]; each repeat lasts about 20 ms."""
    timer = timeit.Timer(fun)
    number = max(1, int(0.02 / max(timer.timeit(1), 1e-7)))
    return float(np.median([timer.timeit(number) / number for _ in range(repeats)]))


def bench_arm(name: str, repeats: int) -> None:
    make, names = ARMS[name]
    arm = make()
    with tempfile.TemporaryDirectory() as cache:  # the first build, in a fresh cache
        old = os.environ.get("ARM_SQP_CACHE")
        os.environ["ARM_SQP_CACHE"] = cache
        saved, frames._LOADED = frames._LOADED, {}
        t0 = time.perf_counter()
        kernel = frames.frame_kernel(arm, names)
        build = time.perf_counter() - t0
        frames._LOADED = saved
        if old is None:
            del os.environ["ARM_SQP_CACHE"]
        else:
            os.environ["ARM_SQP_CACHE"] = old
    rng = np.random.default_rng(0)
    lo, hi = np.maximum(arm.position_lower, -3.0), np.minimum(arm.position_upper, 3.0)
    Q, V = rng.uniform(lo, hi, (K, arm.nq)), rng.uniform(-1.0, 1.0, (K, arm.nq))
    data = arm.model.createData()
    fids = [arm._frame_pin_ids[arm.frame_names.index(n)] for n in names]
    err = 0.0
    print(f"\n{name} (nq = {arm.nq}), frames {names}, K = {K} nodes; first build {build:.2f} s")
    print(f"  {'terms':<22}{'compiled [us]':>15}{'Pinocchio [us]':>16}{'ratio':>8}")
    for label, order in (("positions", 0), ("positions + J", 1), ("velocity Jacobians", 2)):
        c = median_time(lambda o=order: kernel.evaluate(Q, o, V), repeats)
        p = median_time(
            lambda o=order: pinocchio_frame_terms(arm.model, data, fids, Q, o, V), repeats
        )
        got = kernel.evaluate(Q, order, V)
        ref = pinocchio_frame_terms(arm.model, data, fids, Q, order, V)
        err = max(err, *(float(np.abs(a - b).max()) for a, b in zip(got, ref, strict=True)))
        print(f"  {label:<22}{c * 1e6:>15.1f}{p * 1e6:>16.1f}{p / c:>7.0f}x")
    public = median_time(lambda: arm.frame_jacobian(Q, names), repeats)
    print(f"  arm.frame_jacobian (checked, on the kernel): {public * 1e6:.1f} us")
    print(f"  largest difference to Pinocchio: {err:.2e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="UR5 only, fewer repeats")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name in ["ur5"] if args.quick else list(ARMS):
        bench_arm(name, 5 if args.quick else 15)


if __name__ == "__main__":
    main()
