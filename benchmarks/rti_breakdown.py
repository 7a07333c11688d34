"""Where the RTI step of ``bench_path_rows.py``'s loops goes: medians per call of its pieces.

Run ``python benchmarks/rti_breakdown.py`` (``--rounds R``, ``--samples K``).  The loops are
those of ``bench_path_rows.py`` (UR5, N = 40, compiled path, stage-wise QP): the report's
``quadratic`` controller, the end-effector ``target`` and ``sphere+floor``, the last two with
the compiled term kernel (``C``, :mod:`arm_sqp.sqp.term_kernel`) and with the numpy path it
replaces (``np``: :class:`~arm_sqp.sqp.hot_costs.HotCosts`, ``PathRows``, the model's
kinematics), interleaved in one run (the machine's load changes).  Each piece is timed with
``perf_counter`` around its call (about 0.3 us added per timed call); ``glue`` is what each
``prepare`` and ``feedback`` call spends outside the timed pieces (Python and numpy); ``step``
is the loop's own record (prepare plus feedback, as ``bench_path_rows.py`` reports it).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_path_rows as bench  # noqa: E402
from arm_sqp.model.robots import load_robot  # noqa: E402
from arm_sqp.mpc import rti  # noqa: E402
from arm_sqp.ocp import evaluation, make_ocp  # noqa: E402
from arm_sqp.sqp import hot_costs, subproblem, term_kernel  # noqa: E402

_ACTIVE: list = [None]  # the timing table of the loop running, None between samples
_INNER = [0.0]  # time of the timed pieces inside the phase (prepare, feedback) running


def _timed(owner, name: str, label: str, glue: str = "") -> None:
    """Replace ``owner.name`` by a wrapper that adds its wall time to ``_ACTIVE[0][label]``;
    with ``glue``, also the time outside the timed pieces it called to ``[glue]``."""
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def wrapper(*args, **kw):
        outer = _INNER[0]
        _INNER[0] = 0.0
        t0 = time.perf_counter()
        out = fn(*args, **kw)
        dt = time.perf_counter() - t0
        if _ACTIVE[0] is not None:
            _ACTIVE[0][label].append(dt)
            if glue:
                _ACTIVE[0][glue].append(dt - _INNER[0])
        _INNER[0] = outer + dt
        return out

    setattr(owner, name, wrapper)


PIECES = (
    "sensitivities", "riccati prepare", "term kernel (C)", "kinematics (np)", "P, q (np)",
    "path rows (np)", "backend.update", "prepare glue", "QP solve", "feedback glue", "shift",
    "prepare", "feedback", "step",
)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the loops (2)")
    parser.add_argument("--samples", type=int, default=40, help="samples per loop (40)")
    args = parser.parse_args()
    arm = load_robot(bench.CASE.robot)
    N, H = bench.N, bench.H
    task = bench.case_ocp(bench.CASE, arm, N, H, floor=0.0)
    ocps = {
        "quadratic": make_ocp("terminal-penalty", arm, x0=task.x0, x_goal=task.x_goal, N=N, h=H),
        "target": bench.case_ocp(bench.CASE, arm, N, H, constrained=False),
        "sphere+floor": task,
    }
    _timed(subproblem, "_sensitivities", "sensitivities")
    _timed(evaluation.TermObjective, "node_kinematics", "kinematics (np)")
    _timed(hot_costs.HotCosts, "values", "P, q (np)")
    _timed(subproblem.Subproblem, "_load_path_rows", "path rows (np)")
    _timed(term_kernel.TermKernel, "evaluate", "term kernel (C)")
    _timed(subproblem.Subproblem, "solve", "QP solve")
    _timed(rti.RTIController, "shift", "shift")
    _timed(rti.RTIController, "prepare", "prepare", glue="prepare glue")
    _timed(rti.RTIController, "feedback", "feedback", glue="feedback glue")
    backend = type(rti.RTIController(task, rti.RTIOptions(), bench.SAMPLE_TIME).subproblem.backend)
    _timed(backend, "prepare_dynamics", "riccati prepare")
    _timed(backend, "update", "backend.update")
    make = term_kernel.TermKernel.make
    configs = [("quadratic", True), ("target", True), ("target", False)]
    configs += [("sphere+floor", True), ("sphere+floor", False)]
    tables = {c: defaultdict(list) for c in configs}
    for _ in range(args.rounds):
        for name, compiled in configs:
            term_kernel.TermKernel.make = make if compiled else classmethod(lambda cls, sub: None)
            table = tables[(name, compiled)]
            ocp = ocps[name]
            ctrl = rti.RTIController(ocp, rti.RTIOptions(), bench.SAMPLE_TIME)
            config = bench.ClosedLoopConfig(
                x0=tuple(ocp.x0), x_goal=tuple(ocp.x_goal), N=N, h=H,
                sample_time=bench.SAMPLE_TIME, max_samples=args.samples, converge="first",
                tol=1e-6,
            )  # fmt: skip

            def on_sample(k, fb, x, table=table):  # (time from the third sample on)
                _ACTIVE[0] = table if k >= 2 else None

            res = bench.run_closed_loop(config, arm, controller=ctrl, on_sample=on_sample)
            _ACTIVE[0] = None
            table["step"] += list(res.prepare_s[3:] + res.feedback_s[3:])
    term_kernel.TermKernel.make = make
    med = {c: {k: 1e6 * float(np.median(v)) for k, v in t.items() if v} for c, t in tables.items()}
    print(f"UR5, N = {N}, RK4, sample {bench.SAMPLE_TIME:g} s; medians per call [us], "
          f"{args.rounds} x {args.samples} samples per loop")  # fmt: skip
    labels = [n if n == "quadratic" else n + (" C" if c else " np") for n, c in configs]
    print(f"{'':18s}" + "".join(f"{label:>16s}" for label in labels))
    for piece in PIECES:
        cells = "".join(f"{med[c].get(piece, float('nan')):16.1f}" for c in configs)
        print(f"{piece:18s}{cells}")


if __name__ == "__main__":
    main()
