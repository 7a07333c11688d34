"""Where the feedback phase's time goes with the estimator (issue 24): the report's nominal loop
with ``--estimator ekf --disturbance input``, each sample's feedback timed whole and, by
timing shims around the library's own calls, its pieces: the filter's update (one product),
the input box moved by ``d`` (``Subproblem.set_input_bounds``) and the RTI feedback itself;
the rest is the wrapper (the inputs as sent, ``v - d``).  The plain RTI feedback of the loop
without the estimator runs in alternation.

Run ``python benchmarks/estimator_feedback_profile.py [--rounds 6]``; prints medians [us].
On a loaded machine the shares are what carries over (the plain feedback is 0.026 ms on a
quiet one); each shim adds a ``perf_counter`` pair (about 0.1 us).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from arm_sqp import Arm
from arm_sqp.estimation import EstimatorOptions
from arm_sqp.estimation.ekf import ExtendedKalmanFilter
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.rti import RTIController
from arm_sqp.sqp.subproblem import Subproblem

TIMED = {
    "filter update": (ExtendedKalmanFilter, "update"),
    "input box": (Subproblem, "set_input_bounds"),
    "RTI feedback": (RTIController, "feedback"),
}


def shim(cls, name: str, into: list):
    """Replace ``cls.name`` by a call of the original that appends its time to ``into``."""
    original = getattr(cls, name)

    def timed(self, *args):
        t0 = time.perf_counter()
        out = original(self, *args)
        into.append(time.perf_counter() - t0)
        return out

    setattr(cls, name, timed)
    return original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=6)
    args = parser.parse_args()
    arm = Arm.from_urdf()
    base = ClosedLoopConfig(max_samples=150, tol=1e-3, converge="first")
    est = EstimatorOptions(kind="ekf", disturbance="input")
    pieces = {k: [] for k in TIMED}
    plain, whole = [], []
    originals = {k: shim(cls, name, pieces[k]) for k, (cls, name) in TIMED.items()}
    try:
        for _ in range(args.rounds):
            n = len(pieces["RTI feedback"])
            run_closed_loop(base, arm)  # (its RTI feedback times are the plain loop's)
            plain += pieces["RTI feedback"][n:]
            del pieces["RTI feedback"][n:]
            res = run_closed_loop(replace(base, estimator=est), arm)
            whole += list(res.feedback_s)
    finally:
        for k, (cls, name) in TIMED.items():
            setattr(cls, name, originals[k])
    med = {k: float(np.median(v)) * 1e6 for k, v in pieces.items()}
    total, ref = float(np.median(whole)) * 1e6, float(np.median(plain)) * 1e6
    print(f"report's nominal loop, {args.rounds} rounds in alternation, medians [us]")
    print(f"  plain RTI feedback (no estimator): {ref:.1f}")
    print(f"  feedback with ekf + input disturbance: {total:.1f} ({total / ref:.2f}x)")
    for k, v in med.items():
        print(f"    {k}: {v:.1f}")
    rest = total - sum(med.values())
    print(f"    the rest (the inputs as sent, the wrapper): {rest:.1f}")
    print(f"  at a quiet machine's 26 us plain feedback: about {26.0 * total / ref:.0f} us")


if __name__ == "__main__":
    main()
