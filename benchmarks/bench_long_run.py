"""A 10,000-sample closed loop: memory does not grow and the RTI step does not slow down.

Run ``python benchmarks/bench_long_run.py`` (a few minutes; ``--samples`` for another length,
``--json FILE`` to save the numbers).

Noise scenario around the goal: the report's controller (Table III: OCP (16), RK4, N = 60
intervals of 0.05 s, sampling time 0.1 s, RTI with OSQP) on the report's arm (closed form
``LagrangianArm.exact()`` by default, ``--model pinocchio`` for the packaged URDF), measurement
noise of standard deviation 1e-3, starting 1e-2 rad from the goal with ``tol = 1e-12`` so the
loop never stops.

Two passes of the same run (same seed, so the same samples):

1. **timing**, untraced: RTI step (preparation + feedback) and feedback phase per block of
   ``--block`` samples (median, 99th percentile, max), and the wall time of the block (plant
   included), plus the process's peak resident memory (``ru_maxrss``) at the end of each block;
2. **memory**, with tracemalloc from before the controller is built: traced current and peak
   memory at 1k, 5k and 10k samples (tracing slows Python down several times, which is why the
   timings come from pass 1).
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import resource
import sys
import time
import tracemalloc

import numpy as np

import arm_sqp
from arm_sqp import Arm, LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.plant import Plant
from arm_sqp.ocp import REPORT_GOAL


def config(samples: int, seed: int) -> ClosedLoopConfig:
    return ClosedLoopConfig(
        scenario="noise",
        x0=tuple(REPORT_GOAL + [1e-2, -1e-2, 0.0, 0.0]),
        x_goal=tuple(REPORT_GOAL),
        max_samples=samples,
        tol=1e-12,
        seed=seed,
    )


class SampleHook:
    """Wraps ``Plant.step`` (once per sample) to record something at given sample counts."""

    def __init__(self, at: set[int], record) -> None:
        self.at, self.record, self.count, self.marks = at, record, 0, {}
        self._step = Plant.step

    def __enter__(self) -> SampleHook:
        hook = self

        def step(plant, u):
            x = hook._step(plant, u)
            hook.count += 1
            if hook.count in hook.at:
                hook.marks[hook.count] = hook.record()
            return x

        Plant.step = step
        return self

    def __exit__(self, *exc) -> None:
        Plant.step = self._step


def rss_mb() -> float:
    """Peak resident set size of this process so far [MB] (Linux reports kB)."""
    scale = 1.0 / 1024 if sys.platform != "darwin" else 1.0 / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale


def timing_pass(model, samples: int, block: int, seed: int) -> list[dict]:
    ends = set(range(block, samples + 1, block))
    with SampleHook(ends, lambda: (time.perf_counter(), rss_mb())) as hook:
        t0 = time.perf_counter()
        res = run_closed_loop(config(samples, seed), model)
    assert res.samples_run == samples, res.samples_run
    rti = (res.prepare_s + res.feedback_s) * 1e3
    fb = res.feedback_s * 1e3
    rows, t_prev = [], t0
    for end in sorted(ends):
        sl = slice(end - block, end)
        t_end, rss = hook.marks[end]
        rows.append(
            dict(
                samples=f"{end - block + 1}-{end}",
                rti_median_ms=float(np.median(rti[sl])),
                rti_p99_ms=float(np.percentile(rti[sl], 99)),
                rti_max_ms=float(np.max(rti[sl])),
                feedback_median_ms=float(np.median(fb[sl])),
                wall_ms_per_sample=(t_end - t_prev) * 1e3 / block,
                peak_rss_mb=rss,
                fallbacks=sum(1 for f in res.fallback[sl] if f),
                error_median=float(np.median(res.errors[end - block + 1 : end + 1])),
            )
        )
        t_prev = t_end
    return rows


def memory_pass(model, samples: int, seed: int) -> list[dict]:
    at = {n for n in (1000, 5000, 10000, samples) if n <= samples}

    def record():
        gc.collect()
        return tracemalloc.get_traced_memory()

    gc.collect()
    tracemalloc.start()
    try:
        with SampleHook(at, record) as hook:
            res = run_closed_loop(config(samples, seed), model)
        after = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert res.samples_run == samples
    rows = [
        dict(samples=n, current_kb=cur / 1e3, peak_kb=peak / 1e3)
        for n, (cur, peak) in sorted(hook.marks.items())
    ]
    rows.append(dict(samples="result", current_kb=after[0] / 1e3, peak_kb=after[1] / 1e3))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000, help="closed-loop samples")
    parser.add_argument("--block", type=int, default=1000, help="samples per timing block")
    parser.add_argument("--model", choices=("closed-form", "pinocchio"), default="closed-form")
    parser.add_argument("--seed", type=int, default=0, help="noise seed")
    parser.add_argument("--skip-memory", action="store_true", help="timing pass only")
    parser.add_argument("--json", metavar="FILE", help="write both tables as JSON")
    args = parser.parse_args(argv)
    model = LagrangianArm.exact() if args.model == "closed-form" else Arm.from_urdf()
    print(
        f"arm_sqp {arm_sqp.__version__}, python {platform.python_version()}, "
        f"{platform.machine()}; {model.name}; noise scenario around the goal, "
        f"{args.samples} samples, N = 60, dt = 0.1 s, OSQP"
    )
    t = time.perf_counter()
    timing = timing_pass(model, args.samples, args.block, args.seed)
    print(f"\npass 1 (untraced, {time.perf_counter() - t:.0f} s): RTI step per block")
    header = (
        f"{'samples':<13}{'RTI med':>9}{'p99':>8}{'max':>8}{'feedback':>10}{'wall/sample':>13}"
        f"{'peak RSS':>10}{'fallbacks':>10}{'median |e|':>12}"
    )
    print(header)
    print(f"{'':<13}{'[ms]':>9}{'[ms]':>8}{'[ms]':>8}{'[ms]':>10}{'[ms]':>13}{'[MB]':>10}")
    print("-" * len(header))
    for r in timing:
        print(
            f"{r['samples']:<13}{r['rti_median_ms']:>9.3f}{r['rti_p99_ms']:>8.3f}"
            f"{r['rti_max_ms']:>8.2f}{r['feedback_median_ms']:>10.3f}"
            f"{r['wall_ms_per_sample']:>13.3f}{r['peak_rss_mb']:>10.1f}{r['fallbacks']:>10}"
            f"{r['error_median']:>12.2e}"
        )
    first, last = timing[0]["rti_median_ms"], timing[-1]["rti_median_ms"]
    print(f"last block / first block RTI median: {last / first:.3f}")
    memory: list[dict] = []
    if not args.skip_memory:
        t = time.perf_counter()
        memory = memory_pass(model, args.samples, args.seed)
        print(f"\npass 2 (tracemalloc, {time.perf_counter() - t:.0f} s): traced Python memory")
        print(f"{'after samples':<15}{'current [kB]':>14}{'peak [kB]':>12}")
        print("-" * 41)
        for r in memory:
            print(f"{r['samples']!s:<15}{r['current_kb']:>14.1f}{r['peak_kb']:>12.1f}")
        marks = [r for r in memory if isinstance(r["samples"], int)]
        if len(marks) >= 2:
            grow = marks[-1]["current_kb"] - marks[0]["current_kb"]
            span = marks[-1]["samples"] - marks[0]["samples"]
            print(
                f"growth from {marks[0]['samples']} to {marks[-1]['samples']} samples: "
                f"{grow:.1f} kB ({1e3 * grow / span:.1f} B per sample)"
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"timing": timing, "memory": memory}, fh, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
