"""Real-time iteration (RTI) NMPC controller with explicit preparation and feedback phases.

Per sample (Diehl, Bock, Schloeder 2005; the scheme acados implements):

* :meth:`RTIController.prepare` -- before the measurement arrives: shift the previous solution
  by one sample (warm start), linearise the dynamics at it and load the QP's values (Hessian,
  gradient, constraint Jacobian, right-hand sides), everything but the initial state.
* :meth:`RTIController.feedback` -- when ``x`` is measured: put it into the initial-state
  constraint ``x_0 = x``, solve the one prepared QP (warm-started), take the full step and
  return ``u_0`` (and the plan's first ``m`` inputs).  This is the only work between
  measurement and actuation.

Sampling time: the controller's interval is the OCP's ``h``; the sampling time is
``sample_time = m h`` with a positive integer ``m`` (:func:`sample_multiple`).  Between two
samples the plant gets the plan's first ``m`` inputs (:attr:`FeedbackResult.u_plan`), and
:meth:`RTIController.shift` moves the plan by ``m`` intervals.  ``m = 1`` is the classic RTI.

With ``sqp_iterations > 1`` the feedback phase goes on with further SQP iterations (merit line
search) on the same measurement, up to a converged NMPC.

Faults do not crash the loop: a non-finite measurement or a failed QP makes the controller fall
back to the next input of the previous plan (clipped into the bounds), flag the sample and carry
on; :attr:`FeedbackResult.fallback` says why.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError, ProblemError
from ..model.base import as_float_array
from ..ocp.problem import OCP
from ..sqp.solver import SQPOptions, SQPResult, SQPSolver
from .qp_mode import QP_MODES, backend_settings

SHIFT_STRATEGIES = ("shift", "none")
SAMPLE_RTOL = 1e-9
"""Relative tolerance on ``sample_time / h`` being an integer."""


def sample_multiple(h: float, sample_time: float) -> int:
    """The integer ``m`` with ``sample_time = m h``.

    Parameters
    ----------
    h : float
        Controller interval [s].
    sample_time : float
        Sampling time [s].

    Raises
    ------
    InputError
        If either is not a positive finite number, or ``sample_time`` is not a positive integer
        multiple of ``h`` (to :data:`SAMPLE_RTOL`); the message names both values.
    """
    try:
        h, sample_time = float(h), float(sample_time)
    except (TypeError, ValueError):
        raise InputError(
            f"interval h and sampling time must be numbers [s], got h = {h!r}, "
            f"sample time = {sample_time!r}"
        ) from None
    if not (np.isfinite(h) and h > 0 and np.isfinite(sample_time) and sample_time > 0):
        raise InputError(
            f"interval h and sampling time must be positive [s], got h = {h:g} s, "
            f"sample time = {sample_time:g} s"
        )
    ratio = sample_time / h
    m = round(ratio)
    if m < 1 or abs(ratio - m) > SAMPLE_RTOL * max(1.0, ratio):
        raise InputError(
            f"sampling time {sample_time:g} s must be a positive integer multiple of the "
            f"controller interval h = {h:g} s (their ratio is {ratio:.6g})"
        )
    return int(m)


@dataclass(frozen=True)
class RTIOptions:
    """Settings of :class:`RTIController`.

    Attributes
    ----------
    sqp_iterations : int
        QPs per sample: 1 is pure RTI; more iterate on the same measurement toward the
        converged NMPC (with line search).
    shift : {"shift", "none"}
        Warm start: move the previous solution one sample (``m`` intervals) forward (the last
        node and input repeated) or reuse it as it is.
    qp_solver : str
        QP backend name (``osqp`` default).
    qp_settings : dict
        Passed to the backend.
    init_iterations : int
        SQP iterations of the initial solve from the first measurement (done once, before the
        loop, as acados does with its first call).
    qp_mode : {"polish", "backend"}
        ``polish`` (default): the warm start's active set polished first (Riccati); ``backend``:
        the backend solves every QP itself, warm-started, no polish (:mod:`arm_sqp.mpc.qp_mode`).
    """

    sqp_iterations: int = 1
    shift: str = "shift"
    qp_solver: str = "osqp"
    qp_settings: dict = field(default_factory=dict)
    init_iterations: int = 200
    qp_mode: str = "polish"

    def __post_init__(self) -> None:
        if int(self.sqp_iterations) != self.sqp_iterations or self.sqp_iterations < 1:
            raise InputError(
                f"sqp_iterations must be a positive integer, got {self.sqp_iterations}"
            )
        if self.shift not in SHIFT_STRATEGIES:
            raise InputError(f"shift must be one of {SHIFT_STRATEGIES}, got {self.shift!r}")
        if self.qp_mode not in QP_MODES:
            raise InputError(f"qp_mode must be one of {', '.join(QP_MODES)}, got {self.qp_mode!r}")


@dataclass
class FeedbackResult:
    """What one feedback phase produced.

    Attributes
    ----------
    u : array (nu,)
        First input of the plan [Nm] (clipped into the bounds).
    u_plan : array (m, nu)
        The plan's first ``m`` inputs [Nm], each for one controller interval (clipped).
    qp_status : str
        Status of the (last) QP.
    qp_iterations : int
        Backend iterations in this feedback.
    feedback_s : float
        Wall time of the feedback phase [s].
    fallback : str
        ``""`` normally; ``"nan_measurement"`` or ``"qp_failed"`` when the previous plan was
        used.  ``"qp_failed"`` covers every QP result that is not ``solved``: a ``max_iter`` or
        ``inaccurate`` QP still carries an ``x``, but of unknown accuracy, so it is not applied.
    message : str
        Why the QP was not used (the backend's reason, see :attr:`arm_sqp.qp.QPResult.message`).
    qp_path : str
        Which path solved the QP (:attr:`arm_sqp.qp.QPResult.path`; ``"riccati"`` for the
        compiled prepared back-substitution).
    """

    u: np.ndarray
    u_plan: np.ndarray
    qp_status: str
    qp_iterations: int
    feedback_s: float
    fallback: str = ""
    message: str = ""
    qp_path: str = ""


class RTIController:
    """RTI NMPC for an :class:`~arm_sqp.ocp.OCP` (fixed final time; receding horizon).

    Parameters
    ----------
    ocp : OCP
        The controller's problem (its model may differ from the plant's).
    options : RTIOptions, optional
    sample_time : float, optional
        Sampling time [s], a positive integer multiple ``m`` of the OCP's interval ``h``
        (default ``h``, i.e. ``m = 1``); at most the horizon ``N h``.
    """

    def __init__(
        self, ocp: OCP, options: RTIOptions | None = None, sample_time: float | None = None
    ) -> None:
        if not isinstance(ocp, OCP):
            raise InputError(f"RTIController needs an OCP, got {ocp!r:.80}")
        if options is not None and not isinstance(options, RTIOptions):
            raise InputError(f"options must be RTIOptions or None, got {options!r:.80}")
        if ocp.free_time:
            raise InputError("the RTI controller needs a fixed-time OCP (free_time=False)")
        self.ocp = ocp
        self.options = options or RTIOptions()
        self.sample_time = float(ocp.h if sample_time is None else sample_time)
        self.m = sample_multiple(ocp.h, self.sample_time)
        if self.m > ocp.N:
            raise InputError(
                f"sampling time {self.sample_time:g} s spans {self.m} intervals, more than the "
                f"horizon of N = {ocp.N} intervals of h = {ocp.h:g} s"
            )
        o = self.options
        # the initial solve uses the exact Lagrangian Hessian and a continuation on the
        # terminal weight: from the straight-line guess a Gauss-Newton SQP crawls on this
        # problem (the P = 1e8 terminal multipliers make the neglected curvature large) and a
        # direct exact-Hessian solve can land in a poor local minimum (483934 instead of
        # IPOPT's 28403.9 with the mismatched model).  The RTI steps use Gauss-Newton.  The
        # continuation was tuned from the straight-line guess, which the first plan keeps (the
        # open-loop default, a tracking rollout, lands on 568,870 instead of 58,745.7 on the
        # 6 s horizon of (16) without the continuation; see the README, "Initial guess").
        # With nonlinear cost terms or path constraints (a frame target, an obstacle) the
        # initial solve is the open-loop default instead: Gauss-Newton ("auto": exact after
        # 20 iterations) from the tracking rollout.  On the two-link arm's target behind a
        # sphere (tests/test_terms.py, N = 30) the exact-Hessian solve from the line ended
        # max_iter after 200 iterations (72 s); Gauss-Newton from the line too (its first
        # QPs are infeasible: the line runs through the sphere and the elastic steps trade
        # dynamics violation for it), and Gauss-Newton from the rollout converges in 8.
        report_like = all(t.linear for t in ocp.cost_terms()) and not ocp.path_constraints()
        self._init_options = SQPOptions(
            qp_solver=o.qp_solver,
            qp_settings=backend_settings(o.qp_mode, o.qp_solver, o.qp_settings, initial=True),
            hessian="exact" if report_like else "auto",
            max_iter=o.init_iterations,
            terminal_continuation=1e4,
            initial_guess="line" if report_like else "rollout",
        )
        loop = backend_settings(o.qp_mode, o.qp_solver, o.qp_settings, initial=False)
        first = self._init_options.qp_settings
        self._loop_qp = {k: v for k, v in loop.items() if first.get(k) != v}  # (qp_mode)
        self.reset()

    # -- set-up -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state right after construction, so that a controller reused for another
        run behaves as a new one (the sweep engine reuses controllers per worker): a new solver
        on the controller's own OCP (after :meth:`initialize` the solver is the one built for
        the first measurement)."""
        self.solver = SQPSolver(self.ocp, self._init_options)
        self.ms = self.solver.ms
        self._clear()

    def _clear(self) -> None:
        """Plan and multipliers from the default guess; no prepared QP, no initial solve."""
        self.subproblem = self.solver.subproblem
        ms = self.ms
        self.z = ms.initial_guess()
        self.y_eq = np.zeros(ms.neq)
        self.y_box = np.zeros(ms.nz)
        self._lin = None
        self._shift_maps = None
        self._iu_first = ms.iu[: self.m]
        self.prepare_s = 0.0
        self.initial_result: SQPResult | None = None

    def initialize(self, x0: np.ndarray) -> SQPResult:
        """Solve the OCP from ``x0`` to convergence and use it as the first plan.

        The first plan is the OCP with ``x0`` as its start (``self.solver.ocp.x0 == x0``; the
        caller's :attr:`ocp` is left as it is), solved from its default guess so that the
        terminal-weight continuation runs.  A new solver is made for it: calling
        ``initialize`` again gives what a fresh controller gives.  A measurement outside the
        state bounds is no valid OCP start; the transcription has no box on ``x_0`` (it is
        pinned by ``x_0 = x``), so the caller's OCP is then solved with ``x_0 = x0``, as every
        feedback does.
        """
        x0 = as_float_array(x0, "x0")
        if x0.shape != (self.ms.nx,) or not np.all(np.isfinite(x0)):
            raise InputError(f"x0 must be a finite vector of length {self.ms.nx}, got {x0}")
        try:
            problem = self.ocp.with_options(x0=x0)
        except ProblemError:  # only x0 changed: it lies outside the state bounds
            problem = self.ocp
        self.solver = SQPSolver(problem, self._init_options)
        self.ms = self.solver.ms
        self.subproblem = self.solver.subproblem
        self._shift_maps, self._iu_first = None, self.ms.iu[: self.m]
        self.ms.set_initial_state(x0)
        res = self.solver.solve()  # no z0: the default guess, with the continuation
        self.z, self.y_eq, self.y_box = res.z.copy(), res.y_eq.copy(), res.y_box.copy()
        self.initial_result = res
        if self._loop_qp:  # qp_mode="backend": the loop's QPs without OSQP's own polish
            self.solver.backend.update_solver_settings(**self._loop_qp)
        self.prepare()
        return res

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """Current predicted ``(X (N+1, nx), U (N, nu))``."""
        X, U, _ = self.ms.unpack(self.z)
        return X, U

    # -- the two phases ---------------------------------------------------------------------
    def prepare(self) -> float:
        """Linearise at the current (shifted) guess and load the QP; returns its time [s]."""
        t0 = time.perf_counter()
        sub = self.subproblem
        # factorise for the active set of the shifted plan: the feedback then usually needs
        # one back-substitution (the QP only changes in the initial-state rows).  Gauss-Newton
        # Hessian: when constant (the objective's own 2Q, 2R, 2P) pushed once, after which
        # one sensitivity call and one compiled call refresh and factorise the QP; with frame
        # terms the linearisation's P and q are written first (Subproblem.prepare_gauss_newton),
        # and with path constraints their rows.  Without the stage-wise path (no compiler,
        # free time: no RTI) the general load and the band-LU preparation
        if sub.gauss_newton_hot_path:
            sub.prepare_gauss_newton(self.z, self.y_box)
        else:
            lin = self.ms.linearize(self.z)
            H = None
            if self.ms.nt:  # terminal inequalities: their curvature with the last multipliers
                Hs, Hf = lin.hessian
                H = (Hs, Hf + self.ms.terminal_curvature(self.z, self.y_eq))
            sub.load(self.z, lin, H)
            sub.prepare(self.z, self.y_box)
            self._lin = lin
        self.prepare_s = time.perf_counter() - t0
        return self.prepare_s

    def feedback(self, x_measured) -> FeedbackResult:
        """Embed the measured state, solve the prepared QP, return the input to apply."""
        if self.initial_result is None:
            raise InputError(
                "RTIController.feedback before initialize: call initialize(x0) once with the "
                "first measurement (it solves the first plan and prepares the QP)"
            )
        t0 = time.perf_counter()
        ms = self.ms
        x = as_float_array(x_measured, "measured state")
        if x.shape != (ms.nx,):
            raise InputError(f"measured state must have shape ({ms.nx},), got {x.shape}")
        if not all(map(math.isfinite, x.tolist())):  # (np.isfinite(x).all() costs 1-5 us)
            return self._fallback("nan_measurement", t0)
        sub = self.subproblem
        sub.set_initial_state(x)
        qp, z, y_eq, y_box = sub.solve(self.z, self.y_eq, self.y_box)
        iters = qp.iterations
        if not qp.ok:  # no x, or one of unknown accuracy (max_iter, inaccurate)
            return self._fallback("qp_failed", t0, qp.status, iters, qp.describe(), qp.path)
        self.z = np.minimum(np.maximum(z, ms.lb, out=z), ms.ub, out=z)  # z is ours: clip in place
        self.y_eq, self.y_box = y_eq, y_box
        if self.options.sqp_iterations > 1:
            iters += self._more_iterations()
        u_plan = self._first_inputs()
        dt = time.perf_counter() - t0
        return FeedbackResult(u_plan[0], u_plan, qp.status, iters, dt, qp_path=qp.path)

    def _more_iterations(self) -> int:
        """Further SQP iterations on the current measurement (converged-NMPC mode)."""
        s = self.solver
        opts = s.options
        s.options = replace(opts, max_iter=self.options.sqp_iterations - 1)
        try:
            res = s.solve(self.z, self.y_eq, self.y_box)
        finally:
            s.options = opts
        self.z, self.y_eq, self.y_box = res.z.copy(), res.y_eq.copy(), res.y_box.copy()
        return res.qp_iterations

    def _fallback(self, why: str, t0: float, status: str = "", iters: int = 0, message="", path=""):
        # the warm start already holds the previous plan shifted by one sample
        u_plan = self._first_inputs()
        dt = time.perf_counter() - t0
        return FeedbackResult(u_plan[0], u_plan, status or why, iters, dt, why, message, path)

    def shift(self) -> None:
        """Warm start for the next sample: move the plan (and multipliers) by ``m`` intervals.

        Stages ``m .. N-1`` move to ``0 .. N-m-1``; the last ``m`` stages take the old final
        node ``x_N`` and the old last input ``u_{N-1}`` (their multipliers the old last
        stage's); ``x_N`` stays: a resting goal is a fixed point, and the next linearisation
        corrects the rest.  The slacks of path constraints (nodes 1..N) and their rows'
        multipliers move the same way.  Every entry comes from one old entry, so the move is
        one gather per vector (:func:`shift_maps`, made once: 3 us where the block copies
        took 10-15 us on the UR5 loop).
        """
        if self.options.shift == "none":
            return
        if self._shift_maps is None:
            self._shift_maps = shift_maps(self.ms, self.m)
        iz, iy_box, iy_eq = self._shift_maps
        self.z, self.y_box, self.y_eq = self.z[iz], self.y_box[iy_box], self.y_eq[iy_eq]

    def _first_inputs(self) -> np.ndarray:
        """The plan's first ``m`` inputs, clipped into the bounds: shape ``(m, nu)``."""
        u = self.z[self._iu_first]  # a fresh array (fancy index): clip it in place
        return np.minimum(np.maximum(u, self.ocp.u_lower, out=u), self.ocp.u_upper, out=u)


def shift_maps(ms, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index maps ``(iz, iy_box, iy_eq)`` of :meth:`RTIController.shift` on the layout of
    ``ms`` (a fixed-time :class:`~arm_sqp.ocp.transcription.MultipleShooting`) by ``m``
    intervals: the shifted ``z`` is ``z[iz]``, and so on.  Made by moving index vectors."""
    N, nb, na, nx = ms.N, ms.nb, ms.na, ms.nx
    z, y_box, y_eq = np.arange(ms.nz), np.arange(ms.nz), np.arange(ms.neq)

    def move(block):  # (N, ...) rows m.. forward, the last m rows the old last row
        block[: N - m] = block[m:].copy()
        block[N - m :] = block[-1]
        return block

    stages = z[: N * nb].reshape(N, nb)
    move(stages)
    stages[N - m :, :na] = z[N * nb : N * nb + na]  # (x_N; the inputs: the old last ones)
    move(y_box[: N * nb].reshape(N, nb))
    move(y_eq[nx : nx + ms.n_cont].reshape(N, na))
    if ms.ng:
        z[ms.i_s], y_box[ms.i_s] = move(z[ms.i_s]), move(y_box[ms.i_s])
        move(y_eq[ms.path_row0 : ms.term_row0].reshape(N, ms.ng))
    return z, y_box, y_eq
