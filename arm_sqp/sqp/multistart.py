"""Several initial guesses for one solve: every start screened by a few SQP iterations, the
best-ranked one solved to the end (:func:`solve_starts`, used by
:meth:`arm_sqp.sqp.SQPSolver.solve` for ``SQPOptions.initial_guess`` ``"swing"`` and
``"multistart"``; the guesses are :func:`arm_sqp.ocp.guess.initial_guesses`).

Why screening: solving each of the 3-5 starts of an energy-time (22) task to the end costs
their sum; the objective after a few iterations already ranks them.  Measured on the 200
random two-link tasks of ``benchmarks/bench_random_tasks.py --seed 1`` (every start solved
to the end, its iterations recorded, the rankings replayed): the best converged start
matches or beats IPOPT on 198; ranked after 3 iterations on 191 at 0.99x the time of the
rollout alone, after 5 on 194 at 1.31x, after 8 on 196 at 1.61x, every start to the end
on 198 at about 3x.  The default is 5 (:class:`~arm_sqp.sqp.SQPOptions`).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .result import SQPResult


def solve_starts(solver, starts, y_eq0, y_box0, callback, t_start: float) -> SQPResult:
    """``solver`` (an :class:`~arm_sqp.sqp.SQPSolver`) solved from the best of several
    ``(label, z)`` starts (``SQPOptions.initial_guess``
    ``"swing"`` or ``"multistart"``).

    Screening: every start first runs ``options.multistart_screen`` iterations; a start
    that converged in them is ranked by its objective, one still running by the objective
    of its last iterate, and one that stopped otherwise (infeasible, line search failed,
    ...) is out.  The best-ranked start (the earliest on a tie to 1e-9 relative) then
    continues from its last iterate and multipliers (``solve(z, y_eq, y_box)``, a fresh
    penalty and QP setup) for the rest of ``max_iter``; its log and iteration count run on
    from the screening's.  When no start survives the screening, the first start's
    screened result is returned.  ``multistart_screen = 0`` solves every start to the end
    and keeps the converged one of least objective.  ``result.starts`` lists every start
    with its status after the screening (``screened``: still running) and the objective of
    its last iterate; ``timings`` are sums over every solve, ``total`` the whole call.
    """
    opts = solver.options
    k = opts.multistart_screen if opts.multistart_screen < opts.max_iter else 0
    screen = replace(opts, max_iter=k) if k else opts
    results = []
    try:
        solver.options = screen
        for _, z in starts:
            results.append(solver.solve(z, y_eq0, y_box0, callback=callback))
    finally:
        solver.options = opts
    # still running when the screening stopped it
    screened = [bool(k) and res.status == "max_iter" for res in results]
    ranks = [
        res.objective
        if (res.status == "converged" or running) and np.isfinite(res.objective)
        else np.inf
        for res, running in zip(results, screened, strict=True)
    ]
    best = 0
    for i, rank in enumerate(ranks):
        if rank < ranks[best] - 1e-9 * max(1.0, abs(ranks[best])):
            best = i
    solves = list(results)
    out = results[best]
    if k and np.isfinite(ranks[best]) and out.status != "converged":
        out = _resume(solver, results[best], k, callback)
        solves.append(out)
    out.starts = [
        start_record(label, res, i == best, "screened" if running else res.status)
        for i, ((label, _), res, running) in enumerate(zip(starts, results, screened, strict=True))
    ]
    out.timings = summed_timings(solves, t_start)
    out.message += f" (start {starts[best][0]}, the best of {len(starts)})"
    return out


def _resume(solver, screened: SQPResult, k: int, callback) -> SQPResult:
    """The screened start continued from its last iterate for ``max_iter - k`` iterations,
    with one log and iteration count from the start's guess on."""
    opts = solver.options
    try:
        solver.options = replace(opts, max_iter=opts.max_iter - k)
        out = solver.solve(screened.z, screened.y_eq, screened.y_box, callback=callback)
    finally:
        solver.options = opts
    out.log, out.iterations, out.qp_iterations = chained([screened, out])
    if out.status == "converged":
        out.message = f"converged in {out.iterations} iterations"
    elif out.status == "max_iter":
        out.message = f"no convergence in {opts.max_iter} iterations"
    else:
        out.message = (
            f"after {k} screening iterations and {out.iterations - k} more: " + out.message
        )
    return out


def start_record(label: str, res: SQPResult, chosen: bool, status: str | None = None) -> dict:
    """One entry of ``SQPResult.starts`` (``status`` default: the solve's own)."""
    return dict(
        guess=label,
        status=res.status if status is None else status,
        objective=res.objective,
        iterations=res.iterations,
        time_s=res.timings["total"],
        chosen=chosen,
    )


def summed_timings(results: list[SQPResult], t_start: float) -> dict:
    """The phases' timings summed over ``results``, ``total`` the time since ``t_start``."""
    keys = [key for key in results[0].timings if key != "total"]
    out = {key: sum(res.timings[key] for res in results) for key in keys}
    out["total"] = time.perf_counter() - t_start
    return out


def chained(results: list[SQPResult]) -> tuple[list, int, int]:
    """``(log, iterations, qp_iterations)`` of solves that each started where the one before
    ended: one log, numbered on (each solve's last entry is the next one's first)."""
    log = [entry for res in results[:-1] for entry in res.log[:-1]] + results[-1].log
    for i, entry in enumerate(log):
        entry.iteration = i
    its = sum(res.iterations for res in results)
    return log, its, sum(res.qp_iterations for res in results)
