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

import numpy as np

from ..errors import InputError
from ..model.arm import Arm
from ..model.base import ArmModel
from ..model.lagrangian import LagrangianArm
from ..ocp.presets import terminal_penalty_ocp
from ..ocp.problem import OCP
from .config import (  # noqa: F401 (ClosedLoopConfig and its choices, re-exported)
    APPLY_MODES,
    CONVERGE_RULES,
    DEFAULT_MISMATCH,
    DEFAULT_MISMATCH_SCALE,
    SCENARIOS,
    STOP_ON,
    ClosedLoopConfig,
)
from .goal_error import goal_errors
from .plant_options import make_plant
from .result import ClosedLoopResult
from .rti import FeedbackResult, RTIController

CONTROLLER_INTEGRATOR = "rk4"
"""The integrator of the controller's OCP (16), as the report's Table III."""


def scenario_models(config: ClosedLoopConfig, plant_model: ArmModel) -> ArmModel:
    """The controller's model for ``config.scenario`` given the plant's model."""
    if not config.has_mismatch:
        return plant_model
    if isinstance(plant_model, LagrangianArm):
        if config.mismatch_scale != DEFAULT_MISMATCH_SCALE:
            raise InputError(
                f"mismatch_scale {config.mismatch_scale:g} scales the inertias of a URDF arm; "
                "the closed-form arm's controller model is set by mismatch (b1, b2, ...)"
            )
        return plant_model.with_parameters(**config.mismatch)
    if isinstance(plant_model, Arm):
        if config.mismatch != DEFAULT_MISMATCH:
            raise InputError(
                f"mismatch {config.mismatch} sets parameters of the closed-form arm; the "
                f"controller model of the URDF arm {plant_model.name} is set by mismatch_scale "
                "(its inertias scaled)"
            )
        from ..model.urdf_tools import scale_inertia

        path = scale_inertia(
            plant_model.urdf_path, config.mismatch_scale, locked=plant_model.locked_joints
        )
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
    """OCP (16) as the closed loop uses it (:data:`CONTROLLER_INTEGRATOR`; N, h, substeps and
    weights from ``config``; start and goal from ``config.resolved(model)``)."""
    config = config.resolved(model)
    opts = dict(
        x0=np.asarray(config.x0, float),
        x_goal=np.asarray(config.x_goal, float),
        N=config.N,
        h=config.h,
        integrator=CONTROLLER_INTEGRATOR,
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
    config = config.resolved(plant_model)  # the plant's default task, not the mismatched one's
    ctrl_model = controller_model or scenario_models(config, plant_model)
    ocp = controller_ocp(config, ctrl_model, **(ocp_overrides or {}))
    return RTIController(ocp, config.rti, sample_time=config.sample_time)


INITIAL_SOLVE_USABLE = ("converged", "max_iter")
"""Initial-solve statuses whose plan the loop starts from (``max_iter``: close to converged,
still a dynamically consistent warm start); any other status stops the loop at once."""


def run_closed_loop(
    config: ClosedLoopConfig,
    plant_model: ArmModel | None = None,
    controller_model: ArmModel | None = None,
    ocp_overrides: dict | None = None,
    on_sample: Callable[[int, FeedbackResult, np.ndarray], None] | None = None,
    controller: RTIController | None = None,
) -> ClosedLoopResult:
    """Run the closed loop of ``config`` against a plant simulated with ``plant_model``
    (default the packaged two-link arm, ``Arm.from_urdf()``).

    A start or goal that ``config`` leaves ``None`` is the plant model's default rest task
    (:meth:`ClosedLoopConfig.resolved`); the result's ``config`` holds the values used.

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
    plant_model = Arm.from_urdf() if plant_model is None else plant_model
    cfg = config.resolved(plant_model)
    m = cfg.m
    # the plant first: a plant option the arm cannot take stops the run before any solve
    noise = cfg.noise_std if cfg.has_noise else 0.0
    plant = make_plant(cfg, plant_model, np.asarray(cfg.x0, dtype=float), noise)
    if controller is None:
        ctrl = build_controller(cfg, plant_model, controller_model, ocp_overrides)
    else:
        ctrl = controller
    estimated = cfg.estimator.active  # the estimator in front (the report's loop: none)
    if estimated:
        from .offset_free import EstimatingController

        ctrl = EstimatingController(ctrl, cfg.estimator, cfg.x0, cfg.noise_std)
    ocp = ctrl.ocp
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
        sent = ctrl.send(u) if estimated else None  # (with a delay: the pieces the plant gets)
        if sent is None:
            X[k + 1] = plant.step(u)
            X_path[k * m + 1 : (k + 1) * m + 1] = plant.last_path
        else:
            X[k + 1] = plant.step(sent[0], durations=sent[1])
            X_path[k * m + 1 : (k + 1) * m + 1] = plant.last_path[sent[2]]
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
        joint_names=tuple(plant_model.joint_names),
        **(ctrl.result_fields(plant.rigid_body_model, X[:k]) if estimated else {}),
    )
