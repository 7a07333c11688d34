"""The closed loop that ``closed-loop``'s options describe: the
:class:`~arm_sqp.mpc.closed_loop.ClosedLoopConfig`, and for ``--ee-goal``, ``--obstacle`` or
``--floor`` the RTI controller of that task and what its JSON reports."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from . import args as cli_args
from .ee_task import constraint_terms, distances, ee_goal_ocp_of, task_summary
from .estimator_options import estimator_of
from .ocp_options import _state
from .plant_options import check_plant, plant_of
from .solve_options import dynamics_of

if TYPE_CHECKING:
    from ..model.base import ArmModel
    from ..mpc.closed_loop import ClosedLoopConfig, ClosedLoopResult


# -- shared helpers -----------------------------------------------------------------------------
def add_qp_solver_option(parser: argparse.ArgumentParser) -> None:
    """``--qp-solver NAME`` (default and names from the backend registry)."""
    parser.add_argument("--qp-solver", **cli_args.qp_solver_option())


def check_qp_solver(name: str) -> str:
    """``name`` after checking the backend exists (one clear error before any solve)."""
    from ..qp.backends import make_backend

    make_backend(name)
    return name


def _positive_int(value: int | None, option: str, default: int) -> int:
    if value is None:
        return default
    if value < 1:
        raise InputError(f"{option} must be a positive integer, got {value}")
    return value


def _positive(value: float | None, option: str) -> float | None:
    if value is not None and not value > 0:
        raise InputError(f"{option} must be positive, got {value:g}")
    return value


def build_config(args: argparse.Namespace, model: ArmModel, report_arm: bool) -> ClosedLoopConfig:
    """The :class:`~arm_sqp.mpc.closed_loop.ClosedLoopConfig` that the options describe."""
    from ..mpc.closed_loop import ClosedLoopConfig
    from ..mpc.rti import RTIOptions, sample_multiple

    kw: dict = {"scenario": args.scenario}
    kw["max_samples"] = _positive_int(args.samples, "--max-samples", 150)
    kw["N"] = _positive_int(args.N, "--N (horizon in intervals)", 60)
    kw["substeps"] = _positive_int(args.substeps, "--substeps", 1)
    sqp_iterations = _positive_int(args.sqp_iterations, "--sqp-iterations", 1)
    h = _positive(args.dt, "--dt (controller interval) [s]")
    sample_time = _positive(args.sample_time, "--sample-time [s]")
    if h is not None or sample_time is not None:
        defaults = ClosedLoopConfig()
        h = defaults.h if h is None else h
        sample_time = defaults.sample_time if sample_time is None else sample_time
        try:
            sample_multiple(h, sample_time)
        except InputError:
            raise InputError(
                f"--sample-time {sample_time:g} s must be a whole multiple of --dt {h:g} s "
                "(the controller interval)"
            ) from None
        kw.update(h=h, sample_time=sample_time)
    if _positive(args.tol, "--tol") is not None:
        kw["tol"] = args.tol
    if args.stay_time is not None:
        if not args.stay_time >= 0:
            raise InputError(f"--stay-time must be >= 0 [s], got {args.stay_time:g}")
        kw["stay_time"] = args.stay_time
    # the noise options are refused alike where there is no noise (nothing is silently ignored)
    for option, key, value, what in (
        ("--noise-std", "noise_std", args.noise_std, "sets"),
        ("--seed", "seed", args.seed, "seeds"),
    ):
        if value is None:
            continue
        if value < 0:
            raise InputError(f"{option} must be >= 0, got {value:g}")
        if "noise" not in args.scenario:
            raise InputError(
                f"{option} {what} the measurement noise of the noise scenarios only (noise, "
                f"mismatch+noise); scenario {args.scenario} measures the exact state"
            )
        kw[key] = value
    x0, xg = _state(args, model, report_arm)
    kw.update(x0=tuple(float(v) for v in x0), x_goal=tuple(float(v) for v in xg))
    kw["dynamics"] = dynamics_of(args)
    kw.update(apply=args.apply, stop_on=args.stop_on, converge=args.converge)
    rti = RTIOptions(
        sqp_iterations=sqp_iterations,
        shift=args.shift,
        qp_solver=check_qp_solver(args.qp_solver),
        qp_mode=args.qp_mode,
    )
    config = ClosedLoopConfig(rti=rti, plant=plant_of(args), estimator=estimator_of(args), **kw)
    check_plant(config, model)  # MuJoCo missing, a payload the arm cannot carry: before solving
    return config


EE_REFUSED = {"--qgoal": "qgoal", "--goal": "goal"}
"""``closed-loop`` options refused with ``--ee-goal`` (the goal state is then the IK pose)."""


def task_controller(config: ClosedLoopConfig, model: ArmModel, task):
    """``(controller, config)`` of a task: the RTI controller on the scenario's controller
    model with the ``--ee-goal`` OCP (``ee_goal_ocp`` on the config's grid, RK4) or OCP (16)
    with the ``--obstacle``/``--floor`` constraints; the config's goal becomes the OCP's goal
    state (for ``--ee-goal`` the inverse-kinematics rest pose), and with ``--ee-goal`` the
    stopping rule watches the end effector's distance to the target with the joint
    velocities (``goal_error="end-effector"``: any rest pose with the frame on the target
    has arrived, on a redundant arm too)."""
    from ..mpc.closed_loop import controller_ocp, scenario_models
    from ..mpc.rti import RTIController

    ctrl_model = scenario_models(config, model)
    if task.target is not None:
        ocp = ee_goal_ocp_of(
            task,
            ctrl_model,
            np.asarray(config.x0, float),
            N=config.N,
            h=config.h,
            integrator="rk4",
            substeps=config.substeps,
            dynamics=config.dynamics,
        )
    else:
        ocp = controller_ocp(config, ctrl_model)
        ocp = replace(ocp, constraints=(*ocp.constraints, *constraint_terms(task)))
    goal_error = "end-effector" if task.target is not None else config.goal_error
    config = replace(config, x_goal=tuple(float(v) for v in ocp.x_goal), goal_error=goal_error)
    return RTIController(ocp, config.rti, sample_time=config.sample_time), config


def _task_summary(res: ClosedLoopResult, ocp, nq: int) -> dict:
    """:func:`task_summary` along the plant's path (every controller interval), with each
    constraint's smallest distance over the first plan's nodes beside it."""
    out = task_summary(ocp, res.X_path[:, :nq], key="min_distance_plant")
    plan = distances(ocp, np.asarray(res.prediction[0])[:, :nq])
    for entry, first in zip(out["constraints"], plan, strict=True):
        entry["min_distance_plan"] = first["min_distance"]
    return out
