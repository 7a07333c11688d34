"""RTI step timings per phase on the report's closed loop, against a warm-started IPOPT NMPC.

Run ``python benchmarks/bench_rti.py`` (``--quick`` for N = 60 only and two QP backends,
``--json FILE`` to save the numbers).

The report's controller (Table III): OCP (16) with RK4, intervals of h = 0.05 s, sampling
time 0.1 s (the plan's first two inputs applied per sample, the warm start shifted by two
intervals).  For N = 30, 60, 120 intervals (horizons 1.5, 3 and 6 s; N = 60 is the report's),
both models (Pinocchio on the packaged URDF, closed form ``LagrangianArm.exact()``) and every
QP backend of :func:`arm_sqp.qp.available_backends`, the nominal closed loop runs from
x0 = (-5, -4, 0, 0) until ``||x - x_goal|| < 1e-3`` (first crossing, like the peer) or 150
samples.  Per sample it times the preparation (shift, linearise, load the QP, factorise
for the predicted active set), the feedback (embed the measurement, solve the QP, return u0)
and their sum, the RTI step; the table gives the median and the 99th percentile over the
samples.  The initial solve (to convergence, before the loop) is not part of these times.

In the same run, the independent CasADi + IPOPT peer (``tests/casadi_peer.py``,
:class:`CasadiNMPC`: closed form with the exact parameters, ``nlpsol`` built once, primal and
dual solution shifted as IPOPT's warm start) runs the same closed loop for each N, once before
and once after our runs of that N (pooled: the machine's load changes); its step is a
*converged* NMPC solve.  Its first, cold, step is left out of the statistics, as the initial
solve is for RTI.  The ratio ``ours / IPOPT`` compares median steps; ``ours / acados`` divides
our median RTI step by the 0.25-0.4 ms that acados' RTI needs on this problem (N = 60; quoted in
the issue, not measured here).

Beside every ``osqp`` row a row ``osqp/backend`` runs the same loop with
``RTIOptions(qp_mode="backend")``: OSQP solves every QP itself, warm-started, with no polish
(the default answers every QP of this loop by the Riccati polish, without an ADMM iteration);
a line per pair compares their outcomes (samples, convergence time, inputs) and times.

For N = 60 it also runs the report's loop on the compiled path (stage-wise Riccati QP path,
default dynamics) and on the interpreted path (band-LU polish, Pinocchio from Python), gives
their ratios, the time per piece of the compiled step (``rti_profile.py``: linearise,
factorise, solve, Python glue), the panda (7 DoF) at N = 40, and issue 10's targets; then the
same loop without and with the state estimator (issue 24: EKF, input disturbance, positions
only), alternating, and the target on the feedback with the EKF (``--estimator-only`` runs
just that part).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import casadi  # noqa: E402

import arm_sqp  # noqa: E402
import bench_scaling  # noqa: E402
import casadi_peer  # noqa: E402
import rti_profile  # noqa: E402
from arm_sqp import Arm, LagrangianArm  # noqa: E402
from arm_sqp.estimation import EstimatorOptions  # noqa: E402
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop  # noqa: E402
from arm_sqp.mpc.rti import RTIOptions  # noqa: E402
from arm_sqp.qp import available_backends  # noqa: E402

ACADOS_MS = (0.25, 0.4)
"""acados RTI step on this problem [ms] (quoted in the issue, not measured here)."""
SAMPLES = 150
TOL = 1e-3
H, M = 0.05, 2
"""Controller interval [s] and intervals per 0.1 s sample (the report's Table III)."""


def stats_ms(seconds: np.ndarray) -> dict[str, float]:
    """Median and 99th percentile [ms] of per-sample times given in [s]."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    if ms.size == 0:
        return {"median": float("nan"), "p99": float("nan")}
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99))}


def bench_rti(model, N: int, qp_solver: str, qp_mode: str = "polish") -> dict:
    """One nominal closed loop; per-phase statistics of its RTI steps."""
    config = ClosedLoopConfig(
        scenario="nominal", N=N, max_samples=SAMPLES, tol=TOL, converge="first",
        rti=RTIOptions(qp_solver=qp_solver, qp_mode=qp_mode),
    )  # fmt: skip
    t0 = time.perf_counter()
    res = run_closed_loop(config, model)
    wall = time.perf_counter() - t0
    return {
        "converged": res.converged,
        "steps": res.samples_run,
        "deadline_misses": res.deadline_misses,
        "final_error": res.final_error,
        "prepare": stats_ms(res.prepare_s),
        "feedback": stats_ms(res.feedback_s),
        "total": stats_ms(res.prepare_s + res.feedback_s),
        "fallbacks": int(sum(1 for f in res.fallback if f)),
        "wall_s": wall,
        "qp_mode": qp_mode,
        "convergence_time_s": res.convergence_time_s,
        "admm_iterations": {
            "median": float(np.median(res.qp_iterations)) if res.samples_run else 0.0,
            "max": int(res.qp_iterations.max()) if res.samples_run else 0,
        },
        "U": res.U,
    }


def bench_ipopt(N: int, dual_warm_start: bool = True) -> dict:
    """The peer's warm-started NMPC closed loop; statistics of its steps after the first.

    ``dual_warm_start=False`` shifts only the primal solution (the setup behind the issue's
    "23 ms"); with it, IPOPT also restarts from the shifted multipliers and is much faster.
    """
    ctrl = casadi_peer.CasadiNMPC(
        N=N, h=H, substeps=1, warm_start_ipopt=dual_warm_start, shift_by=M
    )
    t0 = time.perf_counter()
    run = casadi_peer.simulate_closed_loop(SAMPLES, nmpc=ctrl, stop_tol=TOL, sample_multiple=M)
    wall = time.perf_counter() - t0
    err = float(np.linalg.norm(run.X[-1] - np.asarray(casadi_peer.X_GOAL_DEFAULT)))
    steps = np.asarray(run.step_times[1:])
    return {
        "converged": err < TOL,
        "steps": len(run.step_times),
        "final_error": err,
        "step": stats_ms(steps),
        "raw_s": steps,
        "first_step_ms": 1e3 * run.step_times[0],
        "iterations_median": float(np.median(run.iterations[1:])),
        "statuses": sorted(set(run.statuses)),
        "wall_s": wall,
    }


def table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(r):
        cells = zip(r, widths, strict=True)
        return "  ".join(c.ljust(w) if i < 3 else c.rjust(w) for i, (c, w) in enumerate(cells))

    return "\n".join([line(header), "  ".join("-" * w for w in widths), *map(line, rows)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 60 only, osqp and piqp")
    parser.add_argument("--N", default=None, help="comma-separated horizons (30,60,120)")
    parser.add_argument("--qp", default=None, help="comma-separated QP backends (all here)")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    parser.add_argument(
        "--estimator-only", action="store_true", help="only the loop with and without the EKF"
    )
    args = parser.parse_args()
    if args.estimator_only:
        base = ClosedLoopConfig(max_samples=SAMPLES, tol=TOL, converge="first")
        out = bench_estimator(base, Arm.from_urdf())
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=1))
        return
    horizons = [60] if args.quick else [30, 60, 120]
    if args.N:
        horizons = [int(n) for n in args.N.split(",")]
    backends = available_backends()
    if args.quick:
        backends = [b for b in backends if b in ("osqp", "piqp")]
    if args.qp:
        backends = args.qp.split(",")
    models = {"pinocchio": Arm.from_urdf(), "closed-form": LagrangianArm.exact()}

    print(
        f"arm_sqp {arm_sqp.__version__}, casadi {casadi.__version__}, numpy {np.__version__}, "
        f"python {platform.python_version()}, {platform.machine()}"
    )
    print(
        f"nominal closed loop, OCP (16) RK4, h = {H:g} s, sample {M * H:g} s ({M} inputs), "
        f"until ||x - x_g|| < {TOL:g} or {SAMPLES} samples; times in ms (median / p99 over "
        "the samples)\n"
    )
    ipopt, results = {}, []
    for N in horizons:
        # two IPOPT runs bracket the RTI runs of the same N: the ratio compares times taken in
        # the same stretch of a machine whose load changes
        before = bench_ipopt(N)
        for model_name, model in models.items():
            for qp, mode in [(b, m) for b in backends for m in QP_MODE_ROWS.get(b, ["polish"])]:
                r = bench_rti(model, N, qp, mode)
                label = qp if mode == "polish" else f"{qp}/{mode}"
                r.update(N=N, model=model_name, qp_solver=label)
                results.append(r)
                print(
                    f"RTI N = {N:3d} {model_name:11s} {label:12s}: {r['steps']} samples, "
                    f"converged {r['converged']}, step median {r['total']['median']:.2f} ms, "
                    f"ADMM iterations median {r['admm_iterations']['median']:g} "
                    f"({r['wall_s']:.1f} s)",
                    flush=True,
                )
        after = bench_ipopt(N)
        r = dict(before)
        r["step"] = stats_ms(np.concatenate([before.pop("raw_s"), after.pop("raw_s")]))
        r.pop("raw_s", None)
        r["median_before_after_ms"] = [before["step"]["median"], after["step"]["median"]]
        ipopt[N] = r
        print(
            f"IPOPT NMPC N = {N:3d}: {r['steps']} steps, converged {r['converged']}, step "
            f"median {r['step']['median']:.2f} ms (before / after the RTI runs "
            f"{before['step']['median']:.2f} / {after['step']['median']:.2f}), p99 "
            f"{r['step']['p99']:.2f} ms, first (cold) {r['first_step_ms']:.0f} ms, "
            f"{r['iterations_median']:.0f} iterations (median), {', '.join(r['statuses'])}",
            flush=True,
        )
    primal_only = bench_ipopt(60, dual_warm_start=False) if 60 in horizons else None
    if primal_only:
        primal_only.pop("raw_s")
        print(
            f"IPOPT NMPC N =  60, primal warm start only: step median "
            f"{primal_only['step']['median']:.2f} ms, p99 {primal_only['step']['p99']:.2f} ms",
            flush=True,
        )
    paths = bench_paths(ipopt.get(60)) if 60 in horizons else {}
    header = [
        "model", "N", "QP", "samples", "prepare", "feedback", "RTI step", "IPOPT step",
        "ours/IPOPT", "ours/acados",
    ]  # fmt: skip
    rows = []
    for r in results:
        ip = ipopt[r["N"]]
        med = r["total"]["median"]
        conv = f"{r['steps']}" + ("" if r["converged"] else " (not conv.)")
        if r["fallbacks"]:
            conv += f" {r['fallbacks']} fb"
        if r["deadline_misses"]:
            conv += f" {r['deadline_misses']} late"
        rows.append(
            [
                r["model"],
                str(r["N"]),
                r["qp_solver"],
                conv,
                f"{r['prepare']['median']:.2f} / {r['prepare']['p99']:.2f}",
                f"{r['feedback']['median']:.3f} / {r['feedback']['p99']:.2f}",
                f"{med:.2f} / {r['total']['p99']:.2f}",
                f"{ip['step']['median']:.2f} / {ip['step']['p99']:.2f}",
                f"{med / ip['step']['median']:.3f}",
                f"{med / ACADOS_MS[1]:.1f}-{med / ACADOS_MS[0]:.1f}",
            ]
        )
    print()
    print(table(rows, header))
    print()
    for line in qp_mode_lines(results):
        print(line)
    if primal_only:
        for r in results:
            if r["N"] == 60 and r["qp_solver"] == "osqp":
                print(
                    f"N = 60 {r['model']}/osqp against IPOPT with a primal-only warm start "
                    f"({primal_only['step']['median']:.2f} ms): ratio "
                    f"{r['total']['median'] / primal_only['step']['median']:.3f}"
                )
    print(
        "\nprepare, feedback, RTI step = prepare + feedback, IPOPT step: median / p99 [ms];\n"
        "ours/IPOPT = median RTI step / median IPOPT step (closed form in CasADi, converged\n"
        "NMPC, warm-started); ours/acados = median RTI step / (0.4 ... 0.25 ms), acados' RTI\n"
        "step on this problem at N = 60 as quoted in the issue (not measured here)."
    )
    for r in results:
        r.pop("U")
    if args.json:
        out = {"ipopt": ipopt, "rti": results, "paths": paths}
        Path(args.json).write_text(json.dumps(out, indent=1))


def _time(t: float | None) -> str:
    return "-" if t is None else f"{t:.1f}"


QP_MODE_ROWS = {"osqp": ["polish", "backend"]}
"""Backends run in more than the default ``qp_mode`` (:mod:`arm_sqp.mpc.qp_mode`)."""


def qp_mode_lines(results: list[dict]) -> list[str]:
    """One line per (model, N): OSQP solving every QP itself against the default polish."""
    out = []
    for b in (r for r in results if r["qp_mode"] == "backend"):
        base = b["qp_solver"].split("/")[0]
        (p,) = [
            r for r in results if (r["model"], r["N"], r["qp_solver"]) == (b["model"], b["N"], base)
        ]
        same = p["U"].shape == b["U"].shape
        du = float(np.max(np.abs(p["U"] - b["U"]))) if same and p["U"].size else float("nan")
        rel = du / max(float(np.max(np.abs(p["U"]))), 1e-300) if same else float("nan")
        ratio = b["total"]["median"] / p["total"]["median"]
        out.append(
            f"{base}, N = {b['N']} {b['model']}: backend / polish: {b['steps']} / {p['steps']} "
            f"samples, converged {b['converged']} / {p['converged']} (first below {TOL:g} at "
            f"{_time(b['convergence_time_s'])} / {_time(p['convergence_time_s'])} s), "
            f"max |u_backend - u_polish| {du:.3g} Nm ({100 * rel:.2g} % of max |u|); ADMM "
            f"iterations median "
            f"{b['admm_iterations']['median']:g} (max {b['admm_iterations']['max']}) / "
            f"{p['admm_iterations']['median']:g}; RTI step median {b['total']['median']:.3f} / "
            f"{p['total']['median']:.3f} ms (ratio {ratio:.1f}), "
            f"feedback {b['feedback']['median']:.3f} / {p['feedback']['median']:.3f} ms"
        )
    return out


TARGETS_MS = {"step": 0.1, "feedback": 0.03, "panda N=40 step": 1.0}
"""Issue 10's targets [ms]."""


def bench_paths(ipopt: dict | None) -> dict:
    """The compiled path against the interpreted one on the report's loop (Pinocchio arm),
    where the compiled step's time goes, and the panda (7 DoF) at N = 40."""
    base = ClosedLoopConfig(max_samples=SAMPLES, tol=TOL, converge="first")
    arm = Arm.from_urdf()
    runs = {p: rti_profile.run_path(base, arm, p) for p in rti_profile.PATHS}
    print(f"\ncompiled vs interpreted path, report's loop (Pinocchio arm, N = {base.N}):")
    for p, r in runs.items():
        vs = f", ours/IPOPT {r['step_ms'] / ipopt['step']['median']:.3f}" if ipopt else ""
        print(
            f"  {p:11s}: {r['samples']} samples, converged {r['converged']}, RTI step median "
            f"{r['step_ms']:.3f} ms (p99 {r['step_p99_ms']:.3f}), feedback median "
            f"{r['feedback_ms']:.4f} ms, {r['fallbacks']} fallbacks{vs}"
        )
    c, i = runs["compiled"], runs["interpreted"]
    same = c["U"].shape == i["U"].shape
    du = float(np.max(np.abs(c["U"] - i["U"]))) if same else float("nan")
    print(
        f"  compiled / interpreted: step {c['step_ms'] / i['step_ms']:.3f}, feedback "
        f"{c['feedback_ms'] / i['feedback_ms']:.3f}; max |u_compiled - u_interpreted| = {du:.2e}"
    )
    prof = rti_profile.profile_step(base, arm)
    print(
        "  compiled step, per piece (median us): "
        + ", ".join(f"{k} {v:.1f}" for k, v in prof.items())
    )
    panda = bench_scaling.tasks()[-1]
    cfg = replace(base, x0=tuple(panda.x0), x_goal=tuple(panda.x_goal), N=40,
                  max_samples=40, tol=1e-12)  # fmt: skip
    pruns = {p: rti_profile.run_path(cfg, panda.arm, p) for p in rti_profile.PATHS}
    print(
        f"  panda N = 40 (h = {cfg.h:g} s, sample {cfg.sample_time:g} s): RTI step median "
        + ", ".join(f"{p} {r['step_ms']:.3f} ms" for p, r in pruns.items())
        + f"; ratio {pruns['compiled']['step_ms'] / pruns['interpreted']['step_ms']:.3f}"
    )
    reached = {
        "step": c["step_ms"], "feedback": c["feedback_ms"],
        "panda N=40 step": pruns["compiled"]["step_ms"],
    }  # fmt: skip
    verdict = {k: "met" if v <= TARGETS_MS[k] else "not met" for k, v in reached.items()}
    print(
        "  targets: "
        + "; ".join(
            f"{k} {v:.3f} ms (<= {TARGETS_MS[k]} ms: {verdict[k]})" for k, v in reached.items()
        )
    )
    for r in (*runs.values(), *pruns.values()):
        r.pop("U")
    estimator = bench_estimator(base, arm)
    return {"report_loop": runs, "profile_us": prof, "panda_N40": pruns, "reached_ms": reached,
            "estimator": estimator}  # fmt: skip


ESTIMATORS = {
    "none": EstimatorOptions(),
    "ekf": EstimatorOptions(kind="ekf"),
    "ekf+input": EstimatorOptions(kind="ekf", disturbance="input"),
    "ekf+input, positions": EstimatorOptions(kind="ekf", disturbance="input", measure="position"),
}
"""The report's loop without and with the estimator (issue 24), timed in alternation."""
EKF_FEEDBACK_TARGET_MS = 0.05


def bench_estimator(base: ClosedLoopConfig, arm, rounds: int = 5) -> dict:
    """The report's nominal loop with each of :data:`ESTIMATORS`, ``rounds`` times in
    alternation (the machine's load changes): medians over the pooled samples [ms] of the
    feedback (the filter's update, the input box moved by ``d``, the RTI feedback) and of the
    preparation (the filter's prediction and gain, then the RTI's)."""
    pooled = {k: {"feedback": [], "prepare": [], "samples": []} for k in ESTIMATORS}
    for _ in range(rounds):
        for name, est in ESTIMATORS.items():
            res = run_closed_loop(replace(base, estimator=est), arm)
            pooled[name]["feedback"].append(res.feedback_s)
            pooled[name]["prepare"].append(res.prepare_s)
            pooled[name]["samples"].append(res.samples_run)
    out = {}
    print(f"\nestimator on the report's loop ({rounds} alternating rounds, medians over samples):")
    ref = float(np.median(np.concatenate(pooled["none"]["feedback"]))) * 1e3
    for name, p in pooled.items():
        fb = float(np.median(np.concatenate(p["feedback"]))) * 1e3
        prep = float(np.median(np.concatenate(p["prepare"]))) * 1e3
        out[name] = {"feedback_ms": fb, "prepare_ms": prep, "samples": p["samples"][0]}
        print(f"  {name:21s}: feedback {fb:.4f} ms ({fb / ref:.2f}x none), prepare "
              f"{prep:.4f} ms, {p['samples'][0]} samples")  # fmt: skip
    ekf = out["ekf+input"]["feedback_ms"]
    verdict = "met" if ekf <= EKF_FEEDBACK_TARGET_MS else "not met"
    print(f"  target: feedback with the EKF {ekf:.4f} ms (<= {EKF_FEEDBACK_TARGET_MS} ms: "
          f"{verdict})")  # fmt: skip
    return out


if __name__ == "__main__":
    main()
