"""Offset-free NMPC: an extended Kalman filter estimates the state and a constant torque offset
per joint, and the controller's OCP uses both, so a wrong model no longer holds the arm off
its goal.

The controller's model has every mass, inertia and armature x0.9 (the ``mismatch`` scenario).
Without an estimator the arm settles where the wrong gravity model balances (the UR5 0.34 rad
away); with ``EstimatorOptions(kind="ekf", disturbance="input")`` the filter's offset ``d``
converges to the true model error (``G_model(q) - G_plant(q)`` at rest) and the loop reaches
the goal.  Then the same with the joint positions measured only (the velocities estimated),
and with measurement noise.  Writes the estimate and the disturbance figures.

The same from the command line: ``arm-sqp closed-loop --robot ur5 --scenario mismatch
--estimator ekf --disturbance input [--measure position] --plot DIR``; in a sweep the inputs
are ``estimator.kind``, ``estimator.disturbance``, ``estimator.measure``, ``estimator.d_std``...

    python examples/offset_free.py               # the UR5
    python examples/offset_free.py --quick       # the 3-link planar arm of three_link.urdf
"""

import argparse
from pathlib import Path

import numpy as np

from arm_sqp import Arm
from arm_sqp.estimation import EstimatorOptions
from arm_sqp.model.robots import load_robot
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.viz import plots
from arm_sqp.viz.plots_estimation import plot_disturbance, plot_estimate

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="the 3-link arm instead of the UR5")
parser.add_argument("--out", type=Path, default=Path("arm_sqp_out"))
args = parser.parse_args()

arm = (
    Arm.from_urdf(Path(__file__).with_name("three_link.urdf")) if args.quick else load_robot("ur5")
)
runs = {
    "no estimator": ("mismatch", EstimatorOptions()),
    "ekf + input disturbance": ("mismatch", EstimatorOptions(kind="ekf", disturbance="input")),
    "  positions measured only": (
        "mismatch",
        EstimatorOptions(kind="ekf", disturbance="input", measure="position"),
    ),
    "  with noise std 1e-3": (
        "mismatch+noise",
        EstimatorOptions(kind="ekf", disturbance="input"),
    ),
}
print(f"{arm.name}: controller's inertias x0.9, 150 samples of 0.1 s, stay rule on the true state")
print(
    f"{'run':28s} {'status':>12s} {'t_conv [s]':>10s} {'final error':>12s} {'max |d_hat - d|':>16s}"
)
results = {}
for label, (scenario, est) in runs.items():
    cfg = ClosedLoopConfig.for_model(arm, scenario=scenario, estimator=est)
    res = results[label] = run_closed_loop(cfg, arm)
    t = "-" if res.convergence_time_s is None else f"{res.convergence_time_s:.1f}"
    gap = "-"
    if res.disturbance_estimates is not None:
        gap = f"{np.abs(res.disturbance_estimates[-1] - res.model_errors[-1]).max():.2e} Nm"
    print(f"{label:28s} {res.status:>12s} {t:>10s} {res.final_error:12.3e} {gap:>16s}")

res = results["  positions measured only"]
print(f"final offset estimate d_hat = {np.round(res.disturbance_estimates[-1], 4)} Nm")
print(f"true model error            = {np.round(res.model_errors[-1], 4)} Nm")
args.out.mkdir(parents=True, exist_ok=True)
for name, fig in (("estimate", plot_estimate(res)), ("disturbance", plot_disturbance(res))):
    path = plots.save(fig, args.out / f"offset_free_{name}.png")
    print(f"figure: {path}")
