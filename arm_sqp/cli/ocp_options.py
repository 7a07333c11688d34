"""The OCP that ``solve``'s options describe: the report's problem ``--ocp`` (grid, start,
goal, bounds, weights) or the end-effector problem ``--ee-goal``, with the ``--obstacle`` and
``--floor`` constraints."""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..ocp.presets import FREE_TIME_OCPS, OCP_NAMES, REPORT_EQUATION, preset_value
from ..ocp.rest_task import default_rest_task
from . import args as cli_args
from .ee_task import constraint_terms, ee_defaults, ee_goal_ocp_of, refuse_with_ee_goal, task_of
from .report import number_text
from .solve_options import dynamics_of


def by_problem(name: str, problems=OCP_NAMES, index: int | None = None) -> str:
    """The presets' value of the OCP field ``name`` (item ``index`` of it) as ``--help``
    writes it: ``"0.05"`` when ``problems`` share it, else ``"60 for (12)/(16), 100 for
    (20)/(22)"`` (read from :func:`arm_sqp.ocp.presets.preset_value`)."""
    groups: dict[str, list[str]] = {}
    for problem in problems:
        value = preset_value(problem, name)
        value = value if index is None else value[index]
        text = value if isinstance(value, str) else number_text(value)
        groups.setdefault(text, []).append(REPORT_EQUATION[problem])
    if len(groups) == 1:
        return next(iter(groups))
    return ", ".join(f"{text} for {'/'.join(eqs)}" for text, eqs in groups.items())


def _vector_bound(value: np.ndarray, n: int, option: str, what: str) -> np.ndarray:
    if value.size == 1:
        value = np.full(n, float(value[0]))
    if value.shape != (n,):
        raise InputError(f"{option} needs one value or {n} (one per joint), got {value.size}")
    if np.any(value <= 0):
        raise InputError(f"{option} must be positive ({what}), got {value.tolist()}")
    return value


def _weight(value: np.ndarray | None):
    """One value -> scalar weight (times identity), several -> diagonal."""
    if value is None:
        return None
    return float(value[0]) if value.size == 1 else value


def default_start_goal(model, report_arm: bool) -> tuple[np.ndarray, np.ndarray]:
    """The report's x0 and goal for its arm; otherwise neutral q0 and a nearby goal at rest
    (:func:`arm_sqp.ocp.rest_task.default_rest_task`)."""
    return default_rest_task(model, report_arm)


def _state(args, model, report_arm: bool) -> tuple[np.ndarray, np.ndarray]:
    x0, xg = default_start_goal(model, report_arm)
    nq, nx = model.nq, model.nx
    names = list(model.joint_names)
    if args.q0 is not None:
        x0 = np.concatenate([cli_args._check_length(args.q0, names, "--q0"), np.zeros(nq)])
    if args.qgoal is not None:
        xg = np.concatenate([cli_args._check_length(args.qgoal, names, "--qgoal"), np.zeros(nq)])
    for value, option in ((args.x0, "--x0"), (args.goal, "--goal")):
        if value is not None and value.shape != (nx,):
            raise InputError(
                f"{option} has {value.size} values but the state of {model.name} has {nx} "
                f"(q then dq for joints {', '.join(names)})"
            )
    if args.x0 is not None:
        x0 = args.x0
    if args.goal is not None:
        xg = args.goal
    return x0, xg


def ee_help() -> str:
    """The ``--ee-goal`` paragraph of ``solve --help`` (defaults read from ee_goal_ocp)."""
    d = ee_defaults()
    return (
        "End-effector task: --ee-goal X,Y,Z instead of --ocp poses ee_goal_ocp, fixed time\n"
        f"(defaults {d['integrator']}, N = {d['N']}, h = {d['h']:g} s: t_f = "
        f"{d['N'] * d['h']:g} s; --dt, --N, --integrator,\n"
        "--substeps, --umax, --vmax, --q0/--x0 apply; --Q/--R/--P/--wT, --qgoal/--goal and\n"
        "--tf-* are refused).  --obstacle and --floor constrain the end effector at every\n"
        "node, with --ee-goal or with --ocp."
    )


def _grid(args: argparse.Namespace, kw: dict, tf: float) -> None:
    """``--dt``/``--N`` of a fixed-time problem whose default horizon is ``tf`` [s]."""
    if args.dt is not None:
        n = args.N if args.N is not None else round(tf / args.dt)
        if n < 1:
            raise InputError(
                f"--dt {args.dt:g} s is longer than the {tf:g} s horizon; give --N too"
            )
        kw.update(h=args.dt, N=n)
    elif args.N is not None:
        kw.update(N=args.N, h=tf / args.N)


def _bounds(args: argparse.Namespace, model, kw: dict) -> None:
    """``--umax`` and ``--vmax`` as the OCP's bounds."""
    nq = model.nq
    if args.umax is not None:
        umax = _vector_bound(args.umax, nq, "--umax", "a torque bound [Nm]")
        kw.update(u_lower=-umax, u_upper=umax)
    if args.vmax is not None:
        vmax = _vector_bound(args.vmax, nq, "--vmax", "a velocity bound [rad/s]")
        kw.update(
            x_lower=np.concatenate([model.position_lower, -vmax]),
            x_upper=np.concatenate([model.position_upper, vmax]),
        )


EE_REFUSED = {
    "--ocp": "ocp", "--Q": "Q", "--R": "R", "--P": "P", "--wT": "wT", "--qgoal": "qgoal",
    "--goal": "goal", "--tf-min": "tf_min", "--tf-max": "tf_max", "--tf-guess": "tf_guess",
}  # fmt: skip
"""``solve`` options that fix a report OCP's cost, goal or free time: refused with --ee-goal."""


def _ee_ocp(args: argparse.Namespace, model, report_arm: bool, task):
    """``ee_goal_ocp`` of the ``--ee-goal`` task (start from ``--q0``/``--x0``)."""
    refuse_with_ee_goal(args, EE_REFUSED)
    kw: dict = {"dynamics": dynamics_of(args)}
    if args.integrator is not None:
        kw["integrator"] = args.integrator
    if args.substeps is not None:
        kw["substeps"] = args.substeps
    d = ee_defaults()
    _grid(args, kw, d["N"] * d["h"])
    _bounds(args, model, kw)
    x0, _ = _state(args, model, report_arm)
    return ee_goal_ocp_of(task, model, x0, **kw)


def build_ocp(args: argparse.Namespace, model, report_arm: bool):
    """The :class:`~arm_sqp.ocp.OCP` that ``solve``'s options describe, with the
    ``--obstacle``/``--floor`` constraints, checked against its start and goal."""
    task = task_of(args)
    if args.substeps is not None and args.substeps < 1:
        raise InputError(f"--substeps must be a positive integer, got {args.substeps}")
    if args.N is not None and args.N < 1:
        raise InputError(f"--N (number of intervals) must be a positive integer, got {args.N}")
    if args.dt is not None and not args.dt > 0:
        raise InputError(f"--dt (interval length) must be positive [s], got {args.dt:g}")
    if task.target is not None:
        ocp = _ee_ocp(args, model, report_arm, task)
    elif args.ocp is None:
        raise InputError("solve needs --ocp NAME (one of the report's problems) or --ee-goal X,Y,Z")
    else:
        ocp = _report_ocp(args, model, report_arm)
        if task.constrained:
            ocp = replace(ocp, constraints=(*ocp.constraints, *constraint_terms(task)))
    return ocp


def _report_ocp(args: argparse.Namespace, model, report_arm: bool):
    """The report's OCP ``--ocp`` with the grid, start, goal, bounds and weights given."""
    from ..ocp.presets import make_ocp

    name = args.ocp
    free = name in FREE_TIME_OCPS
    kw: dict = {}
    if args.integrator is not None:
        kw["integrator"] = args.integrator
    if args.substeps is not None:
        kw["substeps"] = args.substeps
    tf_args = {"--tf-min": args.tf_min, "--tf-max": args.tf_max, "--tf-guess": args.tf_guess}
    if free:
        if args.dt is not None:
            raise InputError(
                f"OCP {name} has a free final time, so h = t_f / N is not fixed: drop --dt "
                "and use --N and --tf-min/--tf-max/--tf-guess"
            )
        if args.N is not None:
            kw["N"] = args.N
        lo, hi = preset_value(name, "tf_bounds")
        lo = lo if args.tf_min is None else args.tf_min
        hi = hi if args.tf_max is None else args.tf_max
        if not 0 < lo <= hi:
            raise InputError(f"need 0 < --tf-min <= --tf-max [s], got {lo:g} and {hi:g}")
        guess = args.tf_guess
        if guess is None:  # the preset's guess, moved into the bounds given
            guess = min(max(preset_value(name, "tf_guess"), lo), hi)
        if not lo <= guess <= hi:
            raise InputError(f"--tf-guess {guess:g} s lies outside [{lo:g}, {hi:g}] s")
        kw.update(tf_bounds=(lo, hi), tf_guess=guess)
    else:
        given = [k for k, v in tf_args.items() if v is not None]
        if given:
            raise InputError(
                f"{', '.join(given)}: only for the free-time OCPs {' and '.join(FREE_TIME_OCPS)}; "
                f"{name} has t_f = N * dt (use --dt and --N)"
            )
        _grid(args, kw, preset_value(name, "N") * preset_value(name, "h"))
    x0, xg = _state(args, model, report_arm)
    kw.update(x0=x0, x_goal=xg)
    _bounds(args, model, kw)
    for key in ("Q", "R", "P"):
        value = _weight(getattr(args, key))
        if value is not None:
            kw[key] = value
    if args.wT is not None:
        kw["w_T"] = args.wT
    return make_ocp(name, model, dynamics=dynamics_of(args), **kw)
