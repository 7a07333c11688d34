"""The real-time-iteration (RTI) loop written out: prepare, measure, feedback, plant step.

The controller solves the report's OCP (16) (terminal penalty, 60 intervals of h = 0.05 s) over
a receding horizon, sampled every 0.1 s = 2 intervals: the plant gets the plan's first two
inputs, 0.05 s each.  RTI takes one Gauss-Newton QP per sample, in two phases (acados' scheme):

* ``prepare()`` before the measurement: shift the plan, linearise the dynamics along it and
  factorise the QP -- everything except the initial state;
* ``feedback(y)`` when the measurement ``y`` arrives: put ``x_0 = y`` into the QP, solve it
  (usually one back-substitution) and return the input.

The plant is the packaged URDF arm through Pinocchio, integrated here by RK4 with 10 substeps
per interval; the controller's model is the closed-form eq. 8, with the report's mismatch
b1 = 180, b2 = 45 for ``--scenario mismatch``.  The loop stops as ``arm-sqp closed-loop`` does
(``ClosedLoopConfig``'s rule): once the true state has stayed within 1e-3 of the goal for 1 s,
the convergence time being the first sample of that stretch, or after ``--max-samples``.
Writes a figure and an offline Meshcat page.

    python examples/rti_closed_loop.py --scenario mismatch+noise
    python examples/rti_closed_loop.py --quick          # 40 samples (4 s)
    python examples/rti_closed_loop.py --meshcat        # also a live view (prints its URL)
"""

import argparse
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import arm_sqp
from arm_sqp.viz import plots
from arm_sqp.viz.viewer import ArmViewer, write_html

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--scenario", choices=arm_sqp.SCENARIOS, default="mismatch+noise")
parser.add_argument("--noise-std", type=float, default=1e-3, help="std of the measurement noise")
parser.add_argument(
    "--max-samples", type=int, default=150, help="samples to run (as arm-sqp closed-loop)"
)
parser.add_argument("--quick", action="store_true", help="at most 40 samples")
parser.add_argument("--meshcat", action="store_true", help="live Meshcat view while running")
parser.add_argument("--out", type=Path, default=Path("arm_sqp_out"))
args = parser.parse_args()
samples = min(40, args.max_samples) if args.quick else args.max_samples
noise_std = args.noise_std if "noise" in args.scenario else 0.0

h, sample_time = 0.05, 0.1  # controller interval and sampling time [s] (Table III)
plant_arm = arm_sqp.Arm.from_urdf()  # the "true" arm
plant_rk4 = arm_sqp.Integrator("rk4", substeps=10)  # the plant's own, finer integration
model = arm_sqp.LagrangianArm.exact()  # the controller's model ...
if "mismatch" in args.scenario:
    model = model.with_parameters(b1=180.0, b2=45.0)  # ... 10 % lighter in b1, b2
ocp = arm_sqp.make_ocp("terminal-penalty", model, N=60, h=h)  # x0 and goal: the report's
ctrl = arm_sqp.RTIController(ocp, sample_time=sample_time)
rng = np.random.default_rng(1)
viewer = ArmViewer(plant_arm) if args.meshcat else None
if viewer:
    print("live view:", viewer.url)

rule = arm_sqp.ClosedLoopConfig()  # the stopping rule of arm-sqp closed-loop
tol, stay = rule.tol, rule.stay_samples  # 1e-3, for 1 s = 10 samples
x = ocp.x0.copy()  # true plant state
first = ctrl.initialize(x + noise_std * rng.standard_normal(x.size))  # SQP to convergence
print(f"initial solve: {first.status}, {first.iterations} SQP iterations")
X, Y, U, t_prep, t_fb, t_plant = [x], [], [], [ctrl.prepare_s], [], []
fallbacks = []  # samples where the QP failed and the previous plan's inputs were used
entry, first_below = None, None  # first sample of the stretch within tol; first ever
for k in range(samples + 1):
    inside = np.linalg.norm(x - ocp.x_goal) < tol  # the true state's error
    entry = (k if entry is None else entry) if inside else None
    first_below = k if first_below is None and inside else first_below
    if (entry is not None and k - entry >= stay) or k == samples:
        break  # converged (stayed within tol for 1 s), or out of samples
    y = x + noise_std * rng.standard_normal(x.size)  # measurement = state + white noise
    fb = ctrl.feedback(y)  # x_0 = y, one QP -> the plan's first inputs
    if fb.fallback:
        fallbacks.append(f"sample {k}: {fb.fallback} {fb.message}")
    t0 = time.perf_counter()
    for u in fb.u_plan:  # the plant moves one sample: two intervals, each with its input
        x = plant_rk4.step(plant_arm, x, u, h)
        X.append(x)
        U.append(u)
    t_plant.append(time.perf_counter() - t0)
    if viewer:
        viewer.display(x[:2])
        time.sleep(sample_time)  # roughly real time, for the eye (outside the timed phases)
    ctrl.shift()  # warm start: plan (and multipliers) one sample forward
    t_prep.append(ctrl.prepare())  # linearise and factorise before the next measurement
    Y.append(y)
    t_fb.append(fb.feedback_s)
X, Y, U = np.array(X), np.array(Y), np.array(U)
times = h * np.arange(len(X))  # X holds the state after every controller interval
err = np.linalg.norm(X - ocp.x_goal, axis=1)
converged = entry is not None and k - entry >= stay
if converged:
    outcome = f"converged at {entry * sample_time:.1f} s (within {tol:g} for {rule.stay_time:g} s)"
elif first_below is not None:
    outcome = (f"not converged (below {tol:g} first at {first_below * sample_time:.1f} s, but "
               f"never for {rule.stay_time:g} s)")  # fmt: skip
else:
    outcome = "not converged"
print(f"{args.scenario}: {outcome}; {len(Y)} samples ({times[-1]:.1f} s), final error "
      f"{err[-1]:.2e}, max |u| {np.abs(U).max():.1f} Nm")  # fmt: skip
print(f"fallback samples (QP not used, previous plan applied): {len(fallbacks)}", *fallbacks)
print(f"{'phase':<12}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}")
for name, t in (("prepare", t_prep[: len(Y)]), ("feedback", t_fb), ("plant step", t_plant)):
    t = 1e3 * np.array(t)
    print(f"{name:<12}{np.median(t):11.3f}{np.percentile(t, 99):9.3f}{t.max():9.3f}")

# -- figures and the offline page ------------------------------------------------------------
Xp, Up = first.X, first.U  # the first plan, drawn dashed against what happened
fig = plots.plot_states_inputs(
    {"closed loop": plots.Trajectory(times, X, U)}, plant_arm, f"RTI, {args.scenario}",
    prediction={"first plan": plots.Trajectory(first.times, Xp, Up)},
    u_bounds=(ocp.u_lower, ocp.u_upper), goal=ocp.x_goal,
)  # fmt: skip
plots.save(fig, args.out / "rti_closed_loop_states.png")
fig = Figure(figsize=(11, 4), layout="constrained")
ax_e, ax_t = fig.subplots(1, 2)
ax_e.semilogy(times, err, label="true state")
t_y = sample_time * np.arange(len(Y))  # measurement times
ax_e.semilogy(t_y, np.linalg.norm(Y - ocp.x_goal, axis=1), ":", label="measured")
ax_e.axhline(tol, color="0.5", ls="--", label="tolerance")
ax_e.set(xlabel="time [s]", ylabel="||x - x_goal||", title="Distance to the goal")
for name, t in (("prepare", t_prep[: len(Y)]), ("feedback", t_fb)):
    ax_t.semilogy(1e3 * np.array(t), label=name)
ax_t.set(xlabel="sample", ylabel="time [ms]", title="Time per phase")
for ax in (ax_e, ax_t):
    ax.grid(alpha=0.3)
    ax.legend()
fig.savefig(args.out / "rti_closed_loop_timing.png", dpi=110)
page = write_html(plant_arm, times, X[:, :2], args.out / "rti_closed_loop.html", ee_path="ee")
print(f"figures: {args.out}/rti_closed_loop_*.png; offline page: {page}")
if viewer:
    viewer.close()
