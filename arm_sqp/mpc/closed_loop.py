"""Closed-loop NMPC runs: the report's four scenarios, their settings and the loop.

Scenarios (SPEC section 4): ``nominal`` (exact model, exact state), ``mismatch`` (the
controller's model has b1 = 180, b2 = 45 while the plant is exact), ``noise`` (additive white
Gaussian measurement noise of standard deviation ``noise_std``), ``mismatch+noise``.

The controller is the report's Table III: OCP (16) with RK4, N = 60 intervals of h = 0.05 s
(a 3 s horizon, one RK4 step per interval), Q = 10 I, R = 0.1 I, P = 1e8 I, and a sampling time
of 0.1 s = 2 h.  Between two samples the plant gets the plan's first ``m = sample_time / h``
inputs, each held for h (``apply="plan"``), or the first input held for the whole sample
(``apply="hold"``); the warm start shifts the plan by ``m`` intervals.  The earlier reading of
the report (60 intervals of 0.1 s with two RK4 substeps: a 6 s horizon) is
``ClosedLoopConfig(h=0.1, sample_time=0.1, substeps=2)``.

Stopping (see :class:`ClosedLoopConfig`): the loop ends when the error of the state named by
``stop_on`` (the true plant state or the measurement) has converged, or after ``max_samples``
samples.  With ``converge="first"`` the first sample with ``||x - x_goal|| < tol`` ends it;
with ``converge="stay"`` the error must then stay below ``tol`` for ``stay_time`` seconds, and
the convergence time is the first sample of that stretch.  The defaults (true state, ``stay``
for 1 s) reproduce the report: nominal and mismatch converge at about 8 s (a staying rule
gives the same time as a first crossing when nothing disturbs the approach), and the noisy
runs never converge although their true error first dips below 1e-3 near 8 s (the noise kicks
it back to about 2e-3 at the next samples).

Models: with a :class:`~arm_sqp.LagrangianArm` plant the mismatched controller is the same with
b1 = 180, b2 = 45 (exactly the report's).  With an :class:`~arm_sqp.Arm` (any URDF) it is the
same URDF with masses, inertias and armature scaled by ``mismatch_scale`` (0.9 gives the
report's b1, b2 for the packaged arm), written by :func:`arm_sqp.model.urdf_tools.scale_inertia`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..dynamics.kernels import DYNAMICS
from ..errors import InputError
from ..model.arm import Arm
from ..model.base import ArmModel, as_count, as_float_array, as_scalar
from ..model.lagrangian import LagrangianArm
from ..ocp.presets import terminal_penalty_ocp
from ..ocp.problem import OCP, REPORT_GOAL, REPORT_X0
from .goal_error import GOAL_ERRORS, goal_errors
from .plant import Plant
from .result import ClosedLoopResult
from .rti import FeedbackResult, RTIController, RTIOptions, sample_multiple

SCENARIOS = ("nominal", "mismatch", "noise", "mismatch+noise")
APPLY_MODES = ("plan", "hold")
"""``plan``: the plan's first m inputs, each for h; ``hold``: the first input for m h."""
STOP_ON = ("true", "measured")
"""Which state's distance to the goal stops the loop."""
CONVERGE_RULES = ("first", "stay")
"""``first``: first sample within tol; ``stay``: within tol for ``stay_time`` seconds."""


def _choice(value, choices: tuple, name: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Settings of a closed-loop run (the report's Table III by default); plain frozen data.

    Attributes
    ----------
    scenario : str
        One of :data:`SCENARIOS`.
    x0, x_goal : tuple of float
        Start and goal state ``[q, dq]`` [rad, rad/s].
    max_samples : int
        Samples at most (the report's 150).
    tol : float
        Convergence tolerance on ``||x - x_goal||`` (the report's 1e-3).
    stop_on : {"true", "measured"}
        Whose error stops the loop: the true plant state's or the measurement's.
    converge : {"first", "stay"}
        ``first``: converged at the first sample within ``tol``; ``stay``: the error must stay
        within ``tol`` for ``stay_time`` (the loop runs on that long, and the convergence time
        is the first sample of the stretch).
    stay_time : float
        [s] for ``converge="stay"`` (default 1 s = 10 samples).
    h : float
        Controller interval [s] (Table III's integration step 0.05 s).
    sample_time : float
        Sampling time [s], a positive integer multiple ``m`` of ``h`` (Table III's 0.1 s).
    N : int
        Controller horizon [intervals] (60: 3 s at h = 0.05 s).
    substeps : int
        RK4 steps per controller interval (1).
    apply : {"plan", "hold"}
        ``plan``: the plan's first ``m`` inputs, each held for ``h``; ``hold``: the first input
        held for the whole sample.
    plant_substeps : int
        RK4 steps of the plant per controller interval (10, i.e. 20 per 0.1 s sample).
    plant_method : {"rk4", "adaptive"}
        Fixed-step RK4 or scipy's DOP853 (rtol 1e-10).
    noise_std : float
        Measurement noise standard deviation of the noise scenarios (1e-3).
    seed : int
        Noise seed (an integer >= 0).
    Q, R, P : float
        Weights of OCP (16).
    mismatch : dict
        Closed-form parameters of the mismatched controller model.
    mismatch_scale : float
        Inertia scale of the mismatched URDF controller model.
    max_fallbacks : int
        Stop with status ``controller_failed`` after this many consecutive fallback samples
        (the controller has no usable plan any more).
    rti : RTIOptions
    dynamics : "compiled" or "interpreted", the controller OCP's ``dynamics``
    goal_error : {"state", "end-effector"}
        What ``tol`` bounds (:data:`GOAL_ERRORS`): the state's distance to ``x_goal``, or
        the end effector's distance to its position at ``x_goal`` (a rest goal) with its
        speed (for an end-effector target, whose goal state is one of many rest poses with
        the frame there).
    """

    scenario: str = "nominal"
    x0: tuple = tuple(REPORT_X0)
    x_goal: tuple = tuple(REPORT_GOAL)
    max_samples: int = 150
    tol: float = 1e-3
    stop_on: str = "true"
    converge: str = "stay"
    stay_time: float = 1.0
    h: float = 0.05
    sample_time: float = 0.1
    N: int = 60
    substeps: int = 1
    apply: str = "plan"
    plant_substeps: int = 10
    plant_method: str = "rk4"
    noise_std: float = 1e-3
    seed: int = 0
    Q: float = 10.0
    R: float = 0.1
    P: float = 1e8
    mismatch: dict = field(default_factory=lambda: {"b1": 180.0, "b2": 45.0})
    mismatch_scale: float = 0.9
    max_fallbacks: int = 10
    rti: RTIOptions = field(default_factory=RTIOptions)
    dynamics: str = "compiled"
    goal_error: str = "state"

    def __post_init__(self) -> None:
        setv = object.__setattr__
        _choice(self.scenario, SCENARIOS, "scenario")
        _choice(self.goal_error, GOAL_ERRORS, "goal_error")
        _choice(self.apply, APPLY_MODES, "apply mode")
        _choice(self.stop_on, STOP_ON, "stop_on")
        _choice(self.converge, CONVERGE_RULES, "converge rule")
        for key in ("x0", "x_goal"):
            arr = as_float_array(getattr(self, key), key)
            if arr.ndim != 1 or arr.size < 2 or not np.all(np.isfinite(arr)):
                raise InputError(
                    f"{key} must be a finite state vector [q, dq], got {getattr(self, key)!r:.80}"
                )
            setv(self, key, tuple(float(v) for v in arr))
        if len(self.x0) != len(self.x_goal):
            raise InputError(
                f"x0 has {len(self.x0)} entries but x_goal has {len(self.x_goal)}: both are "
                "states [q, dq] of the same arm"
            )
        for name in ("max_samples", "N", "substeps", "plant_substeps", "max_fallbacks"):
            setv(self, name, as_count(getattr(self, name), name))
        setv(self, "seed", as_count(self.seed, "seed (of the measurement noise)", minimum=0))
        floats = ("tol", "stay_time", "h", "sample_time", "noise_std", "Q", "R", "P")
        for key in (*floats, "mismatch_scale"):
            setv(self, key, as_scalar(getattr(self, key), key, finite=False))
        _choice(self.dynamics, DYNAMICS, "dynamics")
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise InputError(f"tol must be positive, got {self.tol}")
        if not (np.isfinite(self.stay_time) and self.stay_time >= 0):
            raise InputError(f"stay_time must be a non-negative time [s], got {self.stay_time}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise InputError(f"noise_std must be a non-negative number, got {self.noise_std}")
        if not (np.isfinite(self.mismatch_scale) and self.mismatch_scale > 0):
            raise InputError(f"mismatch_scale must be positive, got {self.mismatch_scale}")
        _choice(self.plant_method, ("rk4", "adaptive"), "plant_method")
        if not isinstance(self.mismatch, dict):
            raise InputError(f"mismatch must be a dict of parameters, got {self.mismatch!r:.80}")
        m = sample_multiple(self.h, self.sample_time)
        if m > self.N:
            raise InputError(
                f"sampling time {self.sample_time:g} s spans {m} intervals of h = {self.h:g} s, "
                f"more than the horizon N = {self.N}"
            )
        if not isinstance(self.rti, RTIOptions):
            raise InputError(f"rti must be RTIOptions, got {type(self.rti).__name__}")

    @property
    def m(self) -> int:
        """Controller intervals per sample, ``sample_time / h``."""
        return sample_multiple(self.h, self.sample_time)

    @property
    def has_mismatch(self) -> bool:
        return "mismatch" in self.scenario

    @property
    def has_noise(self) -> bool:
        return "noise" in self.scenario

    @property
    def stay_samples(self) -> int:
        """Samples after the first one within ``tol`` that must stay within it (0: first)."""
        if self.converge == "first":
            return 0
        return int(np.ceil(self.stay_time / self.sample_time - 1e-9))


def scenario_models(config: ClosedLoopConfig, plant_model: ArmModel) -> ArmModel:
    """The controller's model for ``config.scenario`` given the plant's model."""
    if not config.has_mismatch:
        return plant_model
    if isinstance(plant_model, LagrangianArm):
        return plant_model.with_parameters(**config.mismatch)
    if isinstance(plant_model, Arm):
        from ..model.urdf_tools import scale_inertia

        path = scale_inertia(plant_model.urdf_path, config.mismatch_scale)
        try:
            return Arm.from_urdf(
                path,
                locked_joints=plant_model.locked_joints,
                reference_configuration=plant_model.reference_configuration
                if plant_model.locked_joints
                else None,
                end_effector=plant_model.ee_frame,
                package_dirs=plant_model.package_dirs,
                armature=plant_model.armature * config.mismatch_scale,
                name=f"{plant_model.name} (inertia x{config.mismatch_scale:g})",
            )
        finally:
            path.unlink(missing_ok=True)
    raise InputError(f"no mismatch rule for model type {type(plant_model).__name__}")


def controller_ocp(config: ClosedLoopConfig, model: ArmModel, **overrides) -> OCP:
    """OCP (16) as the closed loop uses it (RK4, N, h, substeps, weights from ``config``)."""
    opts = dict(
        x0=np.asarray(config.x0, float),
        x_goal=np.asarray(config.x_goal, float),
        N=config.N,
        h=config.h,
        integrator="rk4",
        substeps=config.substeps,
        Q=config.Q,
        R=config.R,
        P=config.P,
        name="closed-loop",
        dynamics=config.dynamics,
    )
    opts.update(overrides)
    return terminal_penalty_ocp(model, **opts)


def build_controller(
    config: ClosedLoopConfig,
    plant_model: ArmModel,
    controller_model: ArmModel | None = None,
    ocp_overrides: dict | None = None,
) -> RTIController:
    """The RTI controller of ``config``: on ``controller_model``, by default the scenario's
    model of ``plant_model`` (:func:`scenario_models`)."""
    ctrl_model = controller_model or scenario_models(config, plant_model)
    ocp = controller_ocp(config, ctrl_model, **(ocp_overrides or {}))
    return RTIController(ocp, config.rti, sample_time=config.sample_time)


INITIAL_SOLVE_USABLE = ("converged", "max_iter")
"""Initial-solve statuses whose plan the loop starts from (``max_iter``: close to converged,
still a dynamically consistent warm start); any other status stops the loop at once."""


def run_closed_loop(
    config: ClosedLoopConfig,
    plant_model: ArmModel,
    controller_model: ArmModel | None = None,
    ocp_overrides: dict | None = None,
    on_sample: Callable[[int, FeedbackResult, np.ndarray], None] | None = None,
    controller: RTIController | None = None,
) -> ClosedLoopResult:
    """Run the closed loop of ``config`` against a plant simulated with ``plant_model``.

    Per sample ``k`` (time ``k * sample_time``): measure, record the true and the measured
    error, check the stopping rule, run the RTI feedback, apply its inputs to the plant for one
    sample, shift the plan by ``m`` intervals and prepare the next QP.

    ``controller`` is an already built controller for ``config`` (:func:`build_controller`,
    reset by the caller), used instead of building one: the loop starts at ``config.x0`` and
    initialises it from there.

    Returns
    -------
    ClosedLoopResult
        With ``status`` one of ``converged``, ``max_samples``, ``initial_solve_failed`` (the
        first plan could not be computed: nothing was applied), ``controller_failed``
        (``max_fallbacks`` consecutive samples without a usable QP solution).

    ``on_sample(k, feedback, x)`` is called after each sample ``k`` with the controller's
    :class:`~arm_sqp.mpc.rti.FeedbackResult` and the plant's new true state ``x`` (progress
    displays use it).
    """
    cfg = config
    m = cfg.m
    if controller is None:
        ctrl = build_controller(cfg, plant_model, controller_model, ocp_overrides)
        x_start = ctrl.ocp.x0
    else:
        ctrl, x_start = controller, np.asarray(cfg.x0, dtype=float)
    ocp = ctrl.ocp
    plant = Plant(
        plant_model,
        x_start,
        dt=cfg.h,
        substeps=cfg.plant_substeps,
        method=cfg.plant_method,
        noise_std=cfg.noise_std if cfg.has_noise else 0.0,
        seed=cfg.seed,
    )
    nx, nu, K = ocp.model.nx, ocp.model.nu, cfg.max_samples
    X = np.empty((K + 1, nx))
    Y = np.empty((K + 1, nx))
    X_path = np.empty((K * m + 1, nx))
    U = np.empty((K * m, nu))
    prep, fb, qpi = np.empty(K), np.empty(K), np.empty(K, dtype=int)
    fallback: list[str] = []
    X[0] = X_path[0] = plant.x
    init = ctrl.initialize(plant.measure())
    prediction = ctrl.plan
    prep_time = ctrl.prepare_s
    goal = ocp.x_goal
    error = goal_errors(cfg, plant_model, goal)
    stay = cfg.stay_samples
    k, entry, status, streak = 0, None, "max_samples", 0
    if init.status not in INITIAL_SOLVE_USABLE:
        status = "initial_solve_failed"
    while status != "initial_solve_failed":
        Y[k] = plant.measure()
        watched = X[k] if cfg.stop_on == "true" else Y[k]
        inside = bool(error(watched)[0] < cfg.tol)
        entry = (k if entry is None else entry) if inside else None
        if entry is not None and k - entry >= stay:
            status = "converged"
            break
        if k == K:
            break
        if streak >= cfg.max_fallbacks:
            status = "controller_failed"
            break
        res = ctrl.feedback(Y[k])
        u = res.u_plan if cfg.apply == "plan" else np.repeat(res.u[None], m, axis=0)
        U[k * m : (k + 1) * m] = u
        X[k + 1] = plant.step(u)
        X_path[k * m + 1 : (k + 1) * m + 1] = plant.last_path
        prep[k], fb[k], qpi[k] = prep_time, res.feedback_s, res.qp_iterations
        fallback.append(res.fallback)
        streak = streak + 1 if res.fallback else 0
        if on_sample is not None:
            on_sample(k, res, X[k + 1])
        ctrl.shift()
        prep_time = ctrl.prepare()
        k += 1
    if status == "initial_solve_failed":
        Y[0] = plant.measure()
    return ClosedLoopResult(
        config=cfg,
        times=np.arange(k + 1) * cfg.sample_time,
        X=X[: k + 1],
        Y=Y[: k + 1],
        U=U[: k * m],
        X_path=X_path[: k * m + 1],
        prepare_s=prep[:k],
        feedback_s=fb[:k],
        qp_iterations=qpi[:k],
        fallback=fallback,
        status=status,
        converged_at=entry if status == "converged" else None,
        prediction=prediction,
        u_lower=ocp.u_lower,
        u_upper=ocp.u_upper,
        x_goal=goal,
        init_status=init.status,
        init_iterations=init.iterations,
        init_message=init.message,
        dynamics=init.dynamics,
        errors_true=error(X[: k + 1]),
        errors_measured=error(Y[: k + 1]),
    )
