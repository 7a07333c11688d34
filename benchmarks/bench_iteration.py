"""Cost of one SQP iteration on the free-time problems (20) and (22), and the kernels inside it.

Run ``python benchmarks/bench_iteration.py`` (``--tasks 30 --seed 1`` by default; ``--quick``
for 5 tasks)::

    python benchmarks/bench_iteration.py --tasks 30 --problems 20,22

Tasks are those of ``bench_random_tasks.py`` (same seed, same sequence: two-link arm, Heun,
N = 100).  For each problem it prints, over the tasks: SQP iterations, ms per iteration (the
solve's ``timings["total"]`` over its iterations, and per phase), the median solve time, and
IPOPT's median on the same tasks in the same run (``tests/casadi_peer.py``, as in
``bench_random_tasks.py``) with the ratio.  Each task is solved once to build and warm up,
then timed (the same solver: repeated solves are identical).

Then the kernels against what they replace, in the same run, on the exact-Hessian blocks the
solves convexified (recorded from ``SQPSteps._convexify``'s calls): the compiled eigenvalue
clipping (:mod:`arm_sqp.sqp.convexify`) against numpy's batched ``eigh`` (time per call of
101 blocks of 7 x 7, and their largest difference relative to each scaled block's norm).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from arm_sqp import Arm  # noqa: E402
from arm_sqp.ocp import make_ocp  # noqa: E402
from arm_sqp.sqp import SQPSolver, convexify, steps  # noqa: E402
from bench_random_tasks import PROBLEMS, _peer, random_tasks  # noqa: E402

PHASES = ("linearize", "hessian", "qp_update", "qp_solve", "line_search")


def run(label: str, arm, tasks, record: list | None) -> dict:
    kind, integrator, N, _ = PROBLEMS[label]
    ipopt = _peer("two-link", arm, kind, integrator, N, None)
    its, total, phases, t_sqp, t_ip = 0, 0.0, dict.fromkeys(PHASES, 0.0), [], []
    for x0, xg in tasks:
        ocp = make_ocp(kind, arm, integrator=integrator, N=N, x0=x0, x_goal=xg)
        solver = SQPSolver(ocp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solver.solve()  # build and warm up
            if record is not None:
                steps.clip_eigenvalues = _recording(record)
            res = solver.solve()
            steps.clip_eigenvalues = convexify.clip_eigenvalues
        its += res.iterations
        total += res.timings["total"]
        for p in PHASES:
            phases[p] += res.timings[p]
        t_sqp.append(res.timings["total"])
        t_ip.append(ipopt(x0, xg).solve_time_s)
    return dict(
        iterations=its,
        ms_per_iter=1e3 * total / its,
        phases={p: 1e3 * v / its for p, v in phases.items()},
        median_sqp_s=float(np.median(t_sqp)),
        median_ipopt_s=float(np.median(t_ip)),
    )


def _recording(record: list):
    def clip(H, d, reg):
        record.append((H.copy(), d.copy(), reg))
        return convexify.clip_eigenvalues(H, d, reg)

    return clip


def kernel_comparison(record: list, calls: int = 200) -> dict:
    """Compiled clipping against numpy's eigh on recorded calls (time per call, difference)."""
    sample = record[:: max(1, len(record) // calls)][:calls]
    err = 0.0
    for H, d, reg in sample:
        dd = d[:, :, None] * d[:, None, :]
        a = convexify.clip_eigenvalues(H, d, reg) * dd
        b = convexify.clip_eigenvalues_numpy(H, d, reg) * dd
        norm = np.maximum(np.linalg.norm(H * dd, axis=(1, 2)), reg)
        err = max(err, float((np.linalg.norm(a - b, axis=(1, 2)) / norm).max()))
    times = {}
    for name, fn in (
        ("compiled", convexify.clip_eigenvalues),
        ("numpy eigh", convexify.clip_eigenvalues_numpy),
    ):
        best = np.inf
        for _ in range(3):  # (interleaved repeats: the minimum is the least disturbed)
            t0 = time.process_time()
            for H, d, reg in sample:
                fn(H, d, reg)
            best = min(best, (time.process_time() - t0) / len(sample))
        times[name] = best
    lib, why = convexify.load_library(sample[0][0].shape[-1])
    return dict(times_s=times, max_rel_diff=err, compiled=lib is not None, why=why)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--problems", default="20,22")
    parser.add_argument("--quick", action="store_true", help="5 tasks")
    args = parser.parse_args(argv)
    labels = [p.strip() for p in args.problems.split(",") if p.strip()]
    if any(p not in ("20", "22") for p in labels):
        parser.error(f"problems must be among 20, 22 (free time), got {labels}")
    n = 5 if args.quick else args.tasks
    arm = Arm.from_urdf()
    tasks = random_tasks(arm, "two-link", n, args.seed)
    record: list = []
    print(f"two-link, Heun, N = 100, seed {args.seed}, {n} tasks")
    head = f"{'problem':<8}{'iters':>7}{'ms/iter':>9}" + "".join(f"{p:>12}" for p in PHASES)
    head += f"{'sqp [s]':>9}{'ipopt [s]':>10}{'ratio':>7}"
    print(head)
    print("-" * len(head))
    for label in labels:
        r = run(label, arm, tasks, record)
        print(
            f"({label}){'':<4}{r['iterations']:>7}{r['ms_per_iter']:>9.3f}"
            + "".join(f"{r['phases'][p]:>12.3f}" for p in PHASES)
            + f"{r['median_sqp_s']:>9.4f}{r['median_ipopt_s']:>10.4f}"
            + f"{r['median_sqp_s'] / r['median_ipopt_s']:>7.2f}"
        )
    if record:
        k = kernel_comparison(record)
        t = k["times_s"]
        where = "compiled" if k["compiled"] else f"numpy fallback ({k['why']})"
        print(
            f"\nconvexification ({where}), per call of {record[0][0].shape[0]} blocks: "
            f"compiled {1e6 * t['compiled']:.1f} us, numpy eigh {1e6 * t['numpy eigh']:.1f} us "
            f"({t['numpy eigh'] / t['compiled']:.2f}x); largest difference "
            f"{k['max_rel_diff']:.1e} of a scaled block's norm"
        )


if __name__ == "__main__":
    main()
