"""Minimum-time solves from the default guess: the smoothing polish and the swings of long
moves (:func:`solve_min_time`, used by :meth:`arm_sqp.sqp.SQPSolver.solve` for a free-time OCP
with a final-time weight and no input cost -- the report's problem (20) -- when no ``z0`` is
given).

Why.  A minimum-time solution is bang-bang, and its transcription has many KKT points that
differ only in the node at which an input switches (an arc one node longer at one end, one
node shorter at the other; ``t_f`` 2e-6 to 5e-6 apart), and in which way a long move swings.
Which one an SQP ends at depends on the active sets its first steps pick; an interior-point
method's barrier smooths the inputs on its way and picks another.  So after the solve from the
default guess (the rollout, :mod:`arm_sqp.ocp.guess`):

1. **Smoothing polish.**  From that solution, when it converged, the OCP is solved with an
   input cost ``sum_k u_k' R u_k`` added, ``R_jj = eps w_T / (N u_half_j^2)`` (``eps =
   SQPOptions.min_time_smoothing``, ``u_half`` half the input range: full torque on one
   input over the whole horizon costs ``eps w_T``, the price of ``eps`` seconds), whose
   minimiser has smoother inputs; the minimum-time problem is then solved again from the
   smoothed solution, and the lower ``t_f`` of the two minimum-time solves is kept (so the
   polish never makes a solve worse).
2. **Swings of long moves.**  When ``t_f`` is at least ``SQPOptions.min_time_swings`` times
   the slowest pendulum period at the low poses (:func:`arm_sqp.ocp.guess.swing_period`,
   4.9 s for the report's arm), the problem is also solved from every swing
   (:func:`arm_sqp.ocp.guess.swing_guesses`) and the lowest converged ``t_f`` is kept: a move
   can use gravity as a pendulum does only when it lasts a good part of a swing.

Measured on the 200 random two-link (20) tasks of ``benchmarks/bench_random_tasks.py`` (IPOPT's
``t_f`` or a lower one, to 1e-6), without the swings: the rollout alone 189 (seed 1) and 189
(seed 2); with the polish at ``eps = 0.1`` (the default) 193 and 192, median 15 and 14 SQP
iterations in all instead of 8; ``eps = 0.3``: 192 (seed 1), ``eps = 1``: 192 and 192 in 22
and 21 iterations; at ``eps = 0.03`` the input cost's gradient (6e-7) is below the
stationarity tolerance and the polish does nothing.  The swings won on 3 tasks of seed 1 (2.6 %
to 5.4 % lower ``t_f``, each to IPOPT's), all with ``t_f`` above 2.1 s (0.43 periods); 30
tasks (15 %) have ``t_f`` above 0.4 periods, so they leave the median time nearly as it was.
With both, seed 1: 195 of 200 at 0.70x IPOPT's median time (196 with the line search's
watchdog, :meth:`arm_sqp.sqp.globalisation.Globalisation._watchdog`).  Solving the smoothed problem
first (from the rollout) instead of polishing gave as many on the random tasks, but ends the
report's own task at ``t_f`` 2.2126 s instead of IPOPT's 2.1733 s: the polish keeps the
better of both.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..ocp.guess import guess_kind, has_input_cost, low_pose_periods, swing_guesses, swing_period
from .multistart import chained, start_record, summed_timings
from .result import SQPResult


def is_min_time(ocp) -> bool:
    """Whether :func:`solve_min_time` is how ``ocp`` is solved from its default guess: free
    time with a final-time weight and no input cost (problem (20) and its variants)."""
    return ocp.free_time and ocp.w_T > 0 and not has_input_cost(ocp)


def smoothing_weights(ocp, eps: float) -> np.ndarray:
    """``R`` of the smoothing polish (module docstring): ``eps w_T / (N u_half_j^2)`` on the
    diagonal."""
    half = 0.5 * (ocp.u_upper - ocp.u_lower)
    return np.diag(eps * ocp.w_T / (ocp.N * half**2))


def _smoother(solver, R: np.ndarray):
    """The solver of the smoothed OCP, made once per options of ``solver`` and kept (every
    solve starts from the same state, so reuse changes nothing)."""
    cached = getattr(solver, "_smoother", None)
    if cached is None or cached[0] is not solver.options:
        stage = replace(solver.options, min_time_smoothing=0.0, verbose=False)
        cached = (solver.options, type(solver)(solver.ocp.with_options(R=R), stage))
        solver._smoother = cached
    smoother = cached[1]
    smoother.ms.set_initial_state(solver.ms.x0)  # the start this solve has, not ocp.x0
    return smoother


def _better(res: SQPResult, than: SQPResult) -> bool:
    tol = 1e-9 * max(1.0, abs(than.objective))
    return res.status == "converged" and (
        than.status != "converged" or res.objective < than.objective - tol
    )


def solve_min_time(solver, callback, t_start: float) -> SQPResult:
    """``solver`` (an :class:`~arm_sqp.sqp.SQPSolver` whose OCP is :func:`is_min_time`)
    solved from its default guess, then polished and, for a long move, solved from the swings
    (module docstring).  The result is the chosen solve's, with the log and the iteration
    count of its whole path (rollout, smoothed, minimum time again, where the polish won),
    ``timings`` summed over every solve (``total`` the whole call) and ``starts`` listing
    every solve (``guess`` the default guess's kind, ``smoothed``, ``polished``, then the
    swings' labels; ``chosen`` the one returned)."""
    opts = solver.options

    def in_time() -> bool:  # (``time_limit`` bounds the whole call: no new solve after it)
        return opts.time_limit is None or time.perf_counter() - t_start <= opts.time_limit

    first = solver._solve(None, None, None, callback, t_start)
    runs = [(guess_kind(solver.ocp, opts.initial_guess), first)]
    path, best = [first], first
    if opts.min_time_smoothing > 0 and first.status == "converged" and in_time():
        R = smoothing_weights(solver.ocp, opts.min_time_smoothing)
        smoothed = _smoother(solver, R).solve(first.z, first.y_eq, first.y_box)
        runs.append(("smoothed", smoothed))
        if smoothed.status == "converged" and in_time():
            again = solver._solve(smoothed.z, smoothed.y_eq, smoothed.y_box, callback, t_start)
            runs.append(("polished", again))
            if _better(again, first):
                path, best = [first, smoothed, again], again
    poses = low_pose_periods(solver.ms) if opts.min_time_swings > 0 else []
    period = swing_period(poses)
    if period is not None and best.converged and best.t_final >= opts.min_time_swings * period:
        for label, z in swing_guesses(solver.ms, poses):
            if not in_time():
                break
            res = solver._solve(z, None, None, callback, t_start)
            runs.append((label, res))
            if _better(res, best):
                path, best = [res], res
    out = best
    out.starts = [start_record(label, res, res is best) for label, res in runs]
    out.log, out.iterations, out.qp_iterations = chained(path)
    out.timings = summed_timings([res for _, res in runs], t_start)
    if out.status == "converged":
        out.message = f"converged in {out.iterations} iterations"
    label = next(label for label, res in runs if res is best)
    out.message += f" (start {label}, the best of {len(runs)} minimum-time solves)"
    return out
