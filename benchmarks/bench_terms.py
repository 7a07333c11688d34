"""RTI step with issue 11's terms on the UR5 (compiled path, N = 40), against IPOPT NMPC.

Run ``python benchmarks/bench_terms.py`` (``--samples K`` for a shorter loop, ``--json FILE``
to save the numbers).

The problem is ``tests/terms_cases.py``'s ``ur5-obstacle`` case with the floor added: from
rest upright to rest with ``tool0`` at (0.45, 0.25, 0.08) m, through ``ee_goal_ocp``'s default
costs (terminal and running frame-position target, joint-velocity and input regularisation:
nonlinear residuals, so the Gauss-Newton Hessian is rebuilt at every step) and two path
inequalities at every node, a keep-out sphere on the way (centre (0.54, 0.31, 0.53) m, radius
0.1 m) and the floor z >= 0.  Controller: RK4, N = 40 intervals of h = 0.05 s (a 2 s horizon),
a sample of 0.1 s (the plan's first two inputs applied, the warm start shifted by two
intervals), ``--samples`` samples (default 40: the move and the settling).  Per sample the RTI
step is the preparation (shift, linearise, load and factorise the QP) plus the feedback
(embed the measurement, solve the QP); median and 99th percentile over the samples; the
initial solve is not part of them.  Ours runs twice, before and after the peer (pooled: the
machine's load changes), then once more without the two path constraints (costs only, no peer:
where the time goes).

The peer, in the same run: :class:`casadi_terms_peer.TermsNMPC`, the same problem written in
CasADi from adam-robotics' UR5 model and forward kinematics (``nlpsol`` built once, the measured
state a parameter), a *converged* IPOPT solve per sample warm-started from the primal and dual
solution shifted by two intervals; its first, cold, solve is left out as our initial solve is.
Both loops drive the same plant (arm_sqp's ``Plant``: Pinocchio, RK4 with 10 steps per h).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import casadi  # noqa: E402

import arm_sqp  # noqa: E402
import casadi_terms_peer as tp  # noqa: E402
from arm_sqp.model.robots import load_robot, robot_urdf  # noqa: E402
from arm_sqp.mpc import Plant  # noqa: E402
from terms_cases import CASES, PinArm, case_ocp, peer_task, run_case  # noqa: E402

N, H, SAMPLE_TIME = 40, 0.05, 0.1
M = round(SAMPLE_TIME / H)
TARGET_MS = 0.5
"""Issue 11's target for the median RTI step [ms]."""
CASE = CASES["ur5-obstacle"]
FLOOR = 0.0


def stats_ms(seconds) -> dict[str, float]:
    ms = 1e3 * np.asarray(seconds, dtype=float)
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99))}


def bench_ours(arm, pa: PinArm, samples: int, constrained: bool = True) -> dict:
    ocp = case_ocp(CASE, arm, N, H, constrained=constrained, floor=FLOOR)
    t0 = time.perf_counter()
    res, plans = run_case(ocp, arm, samples, SAMPLE_TIME)
    wall = time.perf_counter() - t0
    step = res.prepare_s + res.feedback_s
    return {
        "samples": res.samples_run,
        "init_status": res.init_status,
        "dynamics": res.dynamics,
        "fallbacks": int(sum(1 for f in res.fallback if f)),
        "ee_error_m": float(np.linalg.norm(pa.positions(res.X[-1])[0] - CASE.target)),
        "min_plan_distance_m": float(min(pa.distances(CASE, X[1:]).min() for X in plans)),
        "min_floor_m": float(min(pa.positions(X[1:])[:, 2].min() for X in plans)),
        "raw_s": step,
        "prepare": stats_ms(res.prepare_s),
        "feedback": stats_ms(res.feedback_s),
        "wall_s": wall,
        "ocp": ocp,
    }


def bench_peer(arm, pa: PinArm, ocp, samples: int) -> dict:
    peer_arm = tp.urdf_arm(str(robot_urdf(CASE.robot)), arm.joint_names, arm.ee_frame)
    sphere = ((np.asarray(CASE.sphere[:3]), CASE.sphere[3]),)
    task = peer_task(peer_arm, ocp, CASE.target, sphere, (((0.0, 0.0, 1.0), FLOOR),))
    ctrl = tp.TermsNMPC(peer_arm, task, m=M)
    plant = Plant(arm, CASE.x0, dt=H, substeps=10)
    times, iters, statuses, plans = [], [], [], []
    x = plant.x
    t0 = time.perf_counter()
    for _ in range(samples):
        u, res = ctrl.step(x)
        times.append(res.solve_time_s)
        iters.append(res.iterations)
        statuses.append(res.status)
        plans.append(res.X)
        x = plant.step(u)
    wall = time.perf_counter() - t0
    return {
        "samples": samples,
        "ee_error_m": float(np.linalg.norm(pa.positions(x)[0] - CASE.target)),
        "min_plan_distance_m": float(min(pa.distances(CASE, X[1:]).min() for X in plans)),
        "first_step_ms": 1e3 * times[0],
        "raw_s": np.asarray(times[1:]),
        "iterations_median": float(np.median(iters[1:])),
        "statuses": sorted(set(statuses)),
        "wall_s": wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40, help="samples per loop (40)")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    args = parser.parse_args()
    print(
        f"arm_sqp {arm_sqp.__version__}, casadi {casadi.__version__}, numpy {np.__version__}, "
        f"python {platform.python_version()}, {platform.machine()}"
    )
    print(
        f"UR5 end-effector target + keep-out sphere + floor, RK4, N = {N}, h = {H:g} s, "
        f"sample {SAMPLE_TIME:g} s ({M} inputs), {args.samples} samples; times in ms\n"
    )
    arm, pa = load_robot(CASE.robot), PinArm.of(CASE.robot)
    runs = [bench_ours(arm, pa, args.samples)]
    peer = bench_peer(arm, pa, runs[0].pop("ocp"), args.samples)
    runs.append(bench_ours(arm, pa, args.samples))
    runs[1].pop("ocp")
    ours = stats_ms(np.concatenate([r.pop("raw_s") for r in runs]))
    free = bench_ours(arm, pa, args.samples, constrained=False)
    free.pop("ocp")
    free_step = stats_ms(free.pop("raw_s"))
    ps = stats_ms(peer.pop("raw_s"))
    for i, r in enumerate(runs):
        print(
            f"ours ({'before' if i == 0 else 'after'} the peer): {r['samples']} samples, "
            f"{r['dynamics']}, initial solve {r['init_status']}, {r['fallbacks']} fallbacks, "
            f"prepare median {r['prepare']['median']:.3f}, feedback median "
            f"{r['feedback']['median']:.3f}; final |p - p*| {r['ee_error_m']:.1e} m, "
            f"plans' min sphere distance {r['min_plan_distance_m']:.1e} m, min z "
            f"{r['min_floor_m']:.3f} m ({r['wall_s']:.1f} s)"
        )
    print(
        f"IPOPT NMPC: {peer['samples']} samples, first (cold) {peer['first_step_ms']:.0f} ms, "
        f"{peer['iterations_median']:.0f} iterations (median), {', '.join(peer['statuses'])}; "
        f"final |p - p*| {peer['ee_error_m']:.1e} m, plans' min sphere distance "
        f"{peer['min_plan_distance_m']:.1e} m ({peer['wall_s']:.1f} s)"
    )
    print(
        f"ours without the sphere and the floor (costs only): RTI step median "
        f"{free_step['median']:.3f} ms, p99 {free_step['p99']:.3f} ms (prepare median "
        f"{free['prepare']['median']:.3f}, feedback median {free['feedback']['median']:.3f}); "
        f"final |p - p*| {free['ee_error_m']:.1e} m"
    )
    verdict = "met" if ours["median"] <= TARGET_MS else "not met"
    print(
        f"\nRTI step (prepare + feedback): median {ours['median']:.3f} ms, p99 "
        f"{ours['p99']:.3f} ms\nIPOPT step (converged, warm):  median {ps['median']:.2f} ms, "
        f"p99 {ps['p99']:.2f} ms\nours / IPOPT: median {ours['median'] / ps['median']:.4f}, "
        f"p99 {ours['p99'] / ps['p99']:.4f}\ntarget: median <= {TARGET_MS} ms: {verdict} "
        f"({ours['median'] / TARGET_MS:.2f} x the target)"
    )
    if args.json:
        out = {"ours": ours, "ours_runs": runs, "ipopt": ps, "ipopt_run": peer,
               "ours_costs_only": {"step": free_step, **free}}  # fmt: skip
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
