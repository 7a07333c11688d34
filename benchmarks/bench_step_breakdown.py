"""Where the RTI step of bench_path_rows's task goes: the compiled calls timed inside the loop.

Run ``python benchmarks/bench_step_breakdown.py`` (``--rounds R``, ``--samples K``).  The task
and the controllers are those of ``benchmarks/bench_path_rows.py`` (UR5, RK4, N = 40,
``sphere+floor`` on the stage-wise path and the report's ``quadratic`` controller).  Each
sample's step is split into

* ``sensitivities`` -- the batched RK4 sensitivities of the 40 intervals (the compiled
  ``arm_step_sens`` call that precedes the preparation);
* ``rc_prepare_dynamics`` -- the compiled RTI preparation (dynamics rows, guess, Riccati
  factorisation with its Schur complement);
* ``feedback C`` -- the feedback's compiled ``rc_solve`` / ``rc_refactor`` calls;
* ``rest`` -- everything else (the costs' ``P`` and ``q``, the path rows, the frame
  kinematics, the Python around the calls): the step's median minus the three medians.

Medians over the samples of each round (the initial solve is not counted).  The wrappers add
about 1 us per timed call.  To compare with another checkout, run this file with
``PYTHONPATH`` pointing at it (``--root`` names its benchmarks).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--rounds", type=int, default=2, help="rounds of both loops (2)")
parser.add_argument("--samples", type=int, default=40, help="samples per loop (40)")
parser.add_argument(
    "--root", default=str(Path(__file__).resolve().parents[1]), help="checkout to measure"
)
ARGS = parser.parse_args()
sys.path.insert(0, ARGS.root + "/benchmarks")
sys.path.insert(0, ARGS.root + "/tests")

import bench_path_rows as bench  # noqa: E402
from arm_sqp.dynamics import compiled  # noqa: E402
from arm_sqp.qp import riccati_kernel  # noqa: E402

EVENTS: list[tuple[str, float]] = []


def timed(name: str, fn):
    """``fn`` with its wall time appended to EVENTS under ``name``."""

    def call(*args):
        t0 = time.perf_counter()
        out = fn(*args)
        EVENTS.append((name, time.perf_counter() - t0))
        return out

    return call


def split(events) -> tuple[list, list, list]:
    """Per sample: the sensitivity call just before each rc_prepare_dynamics, that call, and
    the sum of the rc_solve / rc_refactor calls after it."""
    sens, prep, feedback = [], [], []
    for i, (name, dt) in enumerate(events):
        if name != "rc_prepare_dynamics" or i == 0 or events[i - 1][0] != "sens":
            continue
        sens.append(events[i - 1][1])
        prep.append(dt)
        total, j = 0.0, i + 1
        while j < len(events) and events[j][0] in ("rc_solve", "rc_refactor"):
            total += events[j][1]
            j += 1
        feedback.append(total)
    return sens, prep, feedback


def main() -> None:
    arm = bench.load_robot(bench.CASE.robot)
    constrained = bench.case_ocp(bench.CASE, arm, bench.N, bench.H, floor=0.0)
    loops = {
        "sphere+floor": constrained,
        "quadratic": bench.make_ocp(
            "terminal-penalty", arm, x0=constrained.x0, x_goal=constrained.x_goal,
            N=bench.N, h=bench.H,
        ),
    }  # fmt: skip
    for ocp in loops.values():  # builds and loads every kernel
        bench.loop(ocp, arm, 2)
    for kernel in compiled._LOADED.values():
        kernel._sens = timed("sens", kernel._sens)
    for lib in riccati_kernel._LIBS.values():
        for name in ("rc_prepare_dynamics", "rc_solve", "rc_refactor"):
            setattr(lib, name, timed(name, getattr(lib, name)))
    print(f"{ARGS.root}: UR5, RK4, N = {bench.N}, {ARGS.samples} samples; medians in ms")
    for _ in range(ARGS.rounds):
        for label, ocp in loops.items():
            EVENTS.clear()
            res = bench.loop(ocp, arm, ARGS.samples)
            sens, prep, feedback = (1e3 * np.median(v) for v in split(EVENTS))
            step = 1e3 * np.median(res["step"])
            print(
                f"{label:13s} step {step:.3f} = sensitivities {sens:.3f} + rc_prepare_dynamics "
                f"{prep:.3f} + feedback C {feedback:.3f} + rest {step - sens - prep - feedback:.3f}"
            )


if __name__ == "__main__":
    main()
