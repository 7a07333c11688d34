"""The report's four optimal control problems through the Python API, on two arms.

Each problem is plain data (``arm_sqp.OCP``, built by ``make_ocp`` with the report's settings:
horizon, integrator, weights, bounds from the URDF); ``SQPSolver`` owns the transcription
(direct multiple shooting) and the QP backend (OSQP) and returns a result that says how it
ended.  The same calls then run on another arm: the line that loads the arm changes, and the
task (the report's start and goal belong to its two-link arm).

    python examples/library_calls.py                       # packaged arm, then ur5
    python examples/library_calls.py --robot panda         # any name of arm_sqp.robot_names()
    python examples/library_calls.py --urdf my_arm.urdf    # a URDF of your own
    python examples/library_calls.py --quick               # fewer intervals
"""

import argparse
from pathlib import Path

import numpy as np

import arm_sqp
from arm_sqp.viz import plots

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--robot", default="ur5", help="example-robot-data arm for the second table")
parser.add_argument("--urdf", help="URDF file for the second table (instead of --robot)")
parser.add_argument("--all", action="store_true", help="free-time problems on the second arm too")
parser.add_argument("--quick", action="store_true", help="fewer intervals per problem")
parser.add_argument("--out", type=Path, default=Path("arm_sqp_out"))
args = parser.parse_args()


def solve_all(arm, problems=arm_sqp.OCP_NAMES, **task):
    """Build and solve ``problems`` on ``arm``; print a table, return the results."""
    results = {}
    print(f"\n{arm.name}: {arm.nq} joints")
    print(f"{'problem':<21}{'status':<20}{'iter':>5}{'objective':>14}{'t_f [s]':>9}{'ms':>8}")
    for name in problems:
        # quick: the fixed 3 s horizon on 20 intervals, the free-time problems on 30
        quick = dict(N=30) if name in ("min-time", "energy-time") else dict(N=20, h=0.15)
        ocp = arm_sqp.make_ocp(name, arm, **task, **(quick if args.quick else {}))
        res = arm_sqp.SQPSolver(ocp).solve()
        results[name] = res
        print(f"{name:<21}{res.status:<20}{res.iterations:>5}{res.objective:>14.6g}"
              f"{res.t_final:>9.3f}{1e3 * res.timings['total']:>8.0f}")  # fmt: skip
    return results


# The packaged two-link arm of the report, its start (-5, -4) and goal (pi/2, 0) [rad].
arm = arm_sqp.Arm.from_urdf()
first = solve_all(arm)
fig = plots.plot_comparison(first, arm, "The report's four OCPs", goal=arm_sqp.ocp.REPORT_GOAL)
print("figure:", plots.save(fig, args.out / "library_calls_ocps.png"))

# Another arm, the same solve_all: only the loading line differs, and the task -- here every
# joint moves by 0.5 rad from the middle of its range, rest to rest.
other = arm_sqp.Arm.from_urdf(args.urdf) if args.urdf else arm_sqp.load_robot(args.robot)
lo, hi = np.maximum(other.position_lower, -np.pi), np.minimum(other.position_upper, np.pi)
q0 = (lo + hi) / 2
q_goal = np.clip(q0 + 0.5, lo, hi)
# The free-time problems (20) and (22) are hard for the SQP on a light arm whose optimum rides
# its velocity limits (UR5's minimum time did not converge in 60 SQP iterations, 100 s here);
# --all runs them too, and the table says how each ended.
problems = arm_sqp.OCP_NAMES if args.all else ("terminal-constraint", "terminal-penalty")
second = solve_all(other, problems, x0=np.r_[q0, 0 * q0], x_goal=np.r_[q_goal, 0 * q_goal])
fig = plots.plot_comparison(second, other, f"{other.name}: the same calls", goal=q_goal)
print("figure:", plots.save(fig, args.out / f"library_calls_{other.name}.png"))
