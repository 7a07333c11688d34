"""Swap in your own arm: a URDF by path, or an example-robot-data arm by name.

Any fixed-base URDF with 1-DoF joints works; joint limits, velocity and effort limits come
from its ``<limit>`` tags.  Joints that are not actuated by the controller -- a gripper's
fingers, mimic joints -- are *locked*: removed from the model and held at a reference
configuration.  The default arm, the Franka Panda, shows why: its second finger joint mimics
the first, which Pinocchio's dynamics derivatives refuse.

    python examples/urdf_swap_in.py                      # panda, fingers locked (open 4 cm)
    python examples/urdf_swap_in.py ur5                  # any name of arm_sqp.robot_names()
    python examples/urdf_swap_in.py my_arm.urdf --lock gripper_joint --ee tool0
    python examples/urdf_swap_in.py --quick              # shorter horizon and loop
"""

import argparse
from pathlib import Path

import numpy as np

import arm_sqp
from arm_sqp.model.robots import robot_urdf
from arm_sqp.viz import plots, plots_closed_loop

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("arm", nargs="?", default="panda", help="URDF path or robot name")
parser.add_argument("--lock", action="append", default=[], help="joint to lock (repeatable)")
parser.add_argument("--ee", help="end-effector frame (default: guessed from the URDF)")
parser.add_argument("--quick", action="store_true", help="shorter horizon and closed loop")
parser.add_argument("--out", type=Path, default=Path("arm_sqp_out"))
args = parser.parse_args()
np.set_printoptions(precision=3, suppress=True, linewidth=100)

# -- 1. Load the arm ------------------------------------------------------------------------------
if Path(args.arm).suffix == ".urdf":  # a user's file: lock what --lock names
    arm = arm_sqp.Arm.from_urdf(args.arm, locked_joints=args.lock, end_effector=args.ee)
elif args.arm == "panda" and not args.lock:  # locking spelt out for the default arm
    try:
        arm_sqp.Arm.from_urdf(robot_urdf("panda"))  # all nine joints: refused, with the reason
    except arm_sqp.ModelError as err:
        print("whole panda URDF refused:", err)
    fingers = ["panda_finger_joint1", "panda_finger_joint2"]
    arm = arm_sqp.load_robot(  # example-robot-data's panda: meshes and TCP frame set up
        "panda", locked_joints=fingers, reference_configuration=dict.fromkeys(fingers, 0.04)
    )
else:  # example-robot-data by name (its gripper joints are locked by default)
    kw = {"locked_joints": args.lock} if args.lock else {}
    if args.ee:
        kw["end_effector"] = args.ee
    arm = arm_sqp.load_robot(args.arm, **kw)
print(f"{arm.name}: {arm.nq} joints {list(arm.joint_names)}, end effector {arm.ee_frame!r}")
print(f"locked joints: {list(arm.locked_joints) or 'none'}")
print("effort limits [Nm]:", arm.effort_limit, " velocity limits [rad/s]:", arm.velocity_limit)

# -- 2. Model matrices at one state ---------------------------------------------------------------
# A start posture inside the limits and a goal 0.3 rad away on every joint.
lo, hi = arm.position_lower, arm.position_upper
q0 = np.clip(np.zeros(arm.nq), lo + 0.1, hi - 0.1)
q_goal = np.clip(q0 + 0.3, lo + 0.05, hi - 0.05)
dq = np.full(arm.nq, 0.2)
B = arm.mass_matrix(q0)
print("B(q0) [kg m^2], smallest eigenvalue", f"{np.linalg.eigvalsh(B).min():.3g}:\n{B}")
print("C(q0, dq) dq [Nm]:", arm.coriolis_matrix(q0, dq) @ dq)
print("G(q0) [Nm]:", arm.gravity(q0))

# -- 3. One open-loop solve: the report's OCP (16) on this arm ------------------------------------
N = 15 if args.quick else 30
x0, x_goal = np.r_[q0, 0 * q0], np.r_[q_goal, 0 * q_goal]
ocp = arm_sqp.make_ocp("terminal-penalty", arm, x0=x0, x_goal=x_goal, N=N, h=2.0 / N)
res = arm_sqp.SQPSolver(ocp).solve()
print(f"solve: {res.status}, {res.iterations} SQP iterations, objective {res.objective:.6g}, "
      f"|x_N - x_goal| = {np.linalg.norm(res.X[-1] - x_goal):.2e}, "
      f"{1e3 * res.timings['total']:.0f} ms")  # fmt: skip

# -- 4. A short RTI closed loop (the loop itself is written out in rti_closed_loop.py) ------------
config = arm_sqp.ClosedLoopConfig(  # sampling time = controller interval here (m = 1)
    x0=tuple(x0), x_goal=tuple(x_goal), N=N, h=2.0 / N, sample_time=2.0 / N, max_samples=5 * N
)
loop = arm_sqp.run_closed_loop(config, arm)
step_ms = 1e3 * np.median(loop.step_s)  # preparation + feedback
print(f"closed loop: {loop.status} after {loop.samples_run} samples, "
      f"final error {loop.final_error:.2e}, RTI step median {step_ms:.2f} ms")  # fmt: skip
fig = plots_closed_loop.plot_closed_loop(
    loop, arm, f"{arm.name}: RTI closed loop against its first plan"
)
print("figure:", plots.save(fig, args.out / f"urdf_swap_in_{arm.name}.png"))
