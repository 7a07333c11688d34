"""Offset-free NMPC (issue 24): the mismatch scenario with and without the estimator on every
arm, and what the noise scenarios can reach at all.

Run ``python benchmarks/bench_offset_free.py`` (``--bound-only`` for the second part,
``--runs N`` Monte-Carlo runs of the bound, default 4000; ``--scan`` for the third).

1. **Mismatch** (the controller's masses, inertias and armature x0.9, 150 samples, the stay
   rule on the true state): the report's arm, the UR5, the Panda and the 3-link planar arm of
   ``examples/three_link.urdf`` with the full state measured, and the report's arm and the UR5
   with the positions only; each without an estimator and with ``--estimator ekf
   --disturbance input``.  Per run: status, convergence time, final true error, the final
   disturbance estimate against the true model error (the largest difference [Nm] and the
   largest true offset), the median feedback time.

2. **What noise allows** (the report's arm, noise std 1e-3 on each state component, sample
   0.1 s).  For any controller and any estimator, the state at sample k depends on the
   measurements up to k - 1 only, so ``E||x_k - x_g||^2 >= trace P_(k|k-1)``, the prior
   covariance of the optimal (Kalman) filter; at the upright goal the arm's unstable modes
   (eigenvalues 1.23 and 1.14 per sample) keep it away from zero even without process noise
   (the discrete Riccati equation with W -> 0).  A *perfect* controller, one that puts every
   predicted state on the goal, leaves exactly that prior error; the second table gives the
   share of its runs in which the prior error stays below tol for the stay rule's 11 samples
   within the samples a run has left after the nominal approach (the nominal loop first gets
   within 1e-3 at about 8 s of the 15 s), by Monte Carlo on the linearised model.  It bounds
   the success rate of the noise sweeps from above.

3. **The filter's noise levels** (``--scan``, behind the defaults of ``EstimatorOptions``):
   the report's arm, mismatch with the positions measured only for three values of
   ``d_std``; mismatch+noise (20 runs, ``mismatch.scale`` uniform in 0.8-1.2 and noise seeds
   drawn with seed 5) for the defaults and one changed value at a time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from arm_sqp import Arm
from arm_sqp.estimation import EstimatorOptions, propagate
from arm_sqp.model.robots import load_robot
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, build_controller, run_closed_loop

THREE_LINK = Path(__file__).resolve().parents[1] / "examples" / "three_link.urdf"
CASES = (
    ("two-link (report)", "state"),
    ("ur5", "state"),
    ("panda", "state"),
    ("three-link", "state"),
    ("two-link (report)", "position"),
    ("ur5", "position"),
)


def load(name: str):
    if name.startswith("two-link"):
        return Arm.from_urdf()
    if name == "three-link":
        return Arm.from_urdf(THREE_LINK)
    return load_robot(name)


def mismatch_table() -> None:
    print("mismatch scenario (controller inertias x0.9), 150 samples, stay rule on the true state")
    header = ("arm", "measure", "estimator", "status", "t_conv [s]", "final err",
              "|d_hat - d| [Nm]", "max |d| [Nm]", "feedback [ms]", "wall [s]")  # fmt: skip
    rows = []
    models = {}
    for name, measure in CASES:
        model = models.setdefault(name, load(name))
        runs = [("none", EstimatorOptions())] if measure == "state" else []
        runs.append(("ekf+input", EstimatorOptions(kind="ekf", disturbance="input",
                                                   measure=measure)))  # fmt: skip
        for label, est in runs:
            cfg = ClosedLoopConfig.for_model(model, scenario="mismatch", estimator=est)
            t0 = time.perf_counter()
            res = run_closed_loop(cfg, model, controller=build_controller(cfg, model))
            wall = time.perf_counter() - t0
            dd, dm = "-", "-"
            if res.disturbance_estimates is not None:
                dd = f"{np.abs(res.disturbance_estimates[-1] - res.model_errors[-1]).max():.1e}"
                dm = f"{np.abs(res.model_errors[-1]).max():.3g}"
            t = res.convergence_time_s
            rows.append((name, measure, label, res.status, "-" if t is None else f"{t:.1f}",
                         f"{res.final_error:.2e}", dd, dm,
                         f"{1e3 * np.median(res.feedback_s):.3f}", f"{wall:.1f}"))  # fmt: skip
            print("  " + " | ".join(rows[-1]), flush=True)
    print()
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(r) + " |")


def noise_bound(runs: int, seed: int = 0) -> None:
    import scipy.linalg as sl

    model = Arm.from_urdf()
    cfg = ClosedLoopConfig.for_model(model, scenario="noise")
    ctrl = build_controller(cfg, model)
    xg = np.asarray(cfg.x_goal)
    g = model.gravity(xg[: model.nq])
    m, h = cfg.m, cfg.h
    _, A, _ = propagate(ctrl.ms.kernel, xg, None, np.tile(g, (m, 1)), np.full(m, h))
    n = A.shape[0]
    V = cfg.noise_std**2 * np.eye(n)
    P = sl.solve_discrete_are(A.T, np.eye(n), 1e-16 * np.eye(n), V)  # prior, W -> 0
    K = P @ np.linalg.inv(P + V)
    nominal = run_closed_loop(ClosedLoopConfig.for_model(model, converge="first"), model)
    left = cfg.max_samples + 1 - nominal.samples_run
    print(
        f"report's arm at the goal, sample {cfg.sample_time:g} s, noise std {cfg.noise_std:g}: "
        f"eigenvalues {np.round(np.linalg.eigvals(A).real, 4)}; optimal prior std "
        f"{np.sqrt(np.diag(P))}, RMS ||x - x_g|| >= {np.sqrt(np.trace(P)):.2e} for any "
        f"controller; the nominal loop first within tol at sample {nominal.samples_run}, "
        f"{left} samples left"
    )
    rng = np.random.default_rng(seed)
    stay = cfg.stay_samples + 1
    L = np.linalg.cholesky(P)
    IK = np.eye(n) - K
    print("| samples left | perfect-control runs converged by the stay rule |")
    print("|---|---|")
    for avail in sorted({left - 20, left, left + 20, 140}):
        hit = 0
        for _ in range(runs):
            e, streak = L @ rng.standard_normal(n), 0
            for _ in range(avail):
                streak = streak + 1 if np.linalg.norm(e) < cfg.tol else 0
                if streak >= stay:
                    hit += 1
                    break
                e = A @ (IK @ e - K @ (cfg.noise_std * rng.standard_normal(n)))
        print(f"| {avail} | {hit / runs:.3f} ({runs} runs) |", flush=True)


SCAN = (
    {},
    {"d_std": 3e-5},
    {"d_std": 3e-4},
    {"d_std": 1e-3},
    {"dq_std": 3e-5},
    {"dq_std": 3e-4},
    {"dq_std": 1e-3},
    {"q_std": 1e-4},
)
"""Changes to the defaults tried by :func:`scan` on mismatch+noise."""


def scan(runs: int = 20) -> None:
    model = Arm.from_urdf()
    print("report's arm, mismatch, positions measured only:")
    for d_std in (1e-4, 3e-4, 1e-3):
        est = EstimatorOptions(kind="ekf", disturbance="input", measure="position", d_std=d_std)
        res = run_closed_loop(ClosedLoopConfig.for_model(model, scenario="mismatch",
                                                         estimator=est), model)  # fmt: skip
        t = res.convergence_time_s
        print(f"  d_std {d_std:g}: {res.status}, t_conv {t}, final error {res.final_error:.2e}")
    rng = np.random.default_rng(5)
    scales, seeds = rng.uniform(0.8, 1.2, runs), rng.integers(0, 1_000_000, runs)
    print(f"report's arm, mismatch+noise, {runs} runs (scale uniform 0.8-1.2, seeds drawn):")
    for change in SCAN:
        est = EstimatorOptions(kind="ekf", disturbance="input", **change)
        hits = 0
        for scale, seed in zip(scales, seeds, strict=True):
            cfg = ClosedLoopConfig.for_model(
                model, scenario="mismatch+noise", estimator=est,
                mismatch_scale=float(scale), seed=int(seed),
            )  # fmt: skip
            hits += run_closed_loop(cfg, model).converged
        print(f"  {change or 'defaults'}: {hits}/{runs} converged", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bound-only", action="store_true", help="only the noise bound")
    parser.add_argument("--runs", type=int, default=4000, help="Monte-Carlo runs of the bound")
    parser.add_argument("--scan", action="store_true", help="only the noise-level scan")
    args = parser.parse_args()
    if args.scan:
        scan()
        return
    if not args.bound_only:
        mismatch_table()
        print()
    noise_bound(args.runs)


if __name__ == "__main__":
    main()
