"""Options the solving commands share (``solve``, ``compare``, ``closed-loop``, ``demo``):
number and integer types, the dynamics model, the SQP solver, the arm, ``--save``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from . import args as cli_args


# -- argument types ---------------------------------------------------------------------------
def number(text: str) -> float:
    """argparse type: a finite number or expression such as ``pi/2`` or ``1e-3``."""
    try:
        return cli_args.parse_number(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def integer(text: str) -> int:
    """argparse type: an integer (its range is checked by the command, with a message)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


# -- shared options ---------------------------------------------------------------------------
MODEL_PATHS = {
    "compiled": ("pinocchio", "compiled"),
    "pinocchio": ("pinocchio", "interpreted"),
    "closed-form": ("closed-form", "interpreted"),
}
"""``--model`` choices: the model kind of each (:data:`arm_sqp.sweep.spec.MODEL_KINDS`: the URDF
through Pinocchio, or the report's eq. 8 in closed form) and its ``OCP.dynamics``
(:data:`arm_sqp.dynamics.DYNAMICS`)."""


def add_model_option(parser: argparse.ArgumentParser) -> None:
    """``--model compiled|pinocchio|closed-form``; the default is the choice whose dynamics
    are :class:`~arm_sqp.ocp.OCP`'s default."""
    from ..ocp.problem import OCP

    dynamics = OCP.__dataclass_fields__["dynamics"].default
    default = next(name for name, (_, dyn) in MODEL_PATHS.items() if dyn == dynamics)
    parser.add_argument(
        "--model",
        choices=tuple(MODEL_PATHS),
        default=default,
        help="dynamics: the URDF's model as generated C (compiled; needs a C compiler and a "
        "writable kernel cache, ~/.cache/arm_sqp or $ARM_SQP_CACHE, else Pinocchio with a "
        "warning), Pinocchio called from Python, or the report's eq. 8 in "
        "closed form with unrounded parameters (LagrangianArm.exact(), two-link arm only); "
        f"default {default}",
    )


def dynamics_of(args: argparse.Namespace) -> str:
    """``OCP.dynamics`` for the ``--model`` option: ``compiled`` or ``interpreted``."""
    return MODEL_PATHS[args.model][1]


def add_solver_options(parser: argparse.ArgumentParser) -> None:
    """``--qp-solver``, ``--max-iter``, ``--tol``, ``--hessian``, ``--initial-guess``,
    ``--continuation``."""
    from ..ocp.guess import GUESSES
    from ..sqp.options import HESSIANS, SQPOptions

    defaults = SQPOptions()
    group = parser.add_argument_group("SQP solver")
    group.add_argument("--qp-solver", **cli_args.qp_solver_option())
    group.add_argument(
        "--max-iter", type=integer, metavar="K",
        help=f"SQP iterations at most (default {defaults.max_iter})",
    )  # fmt: skip
    group.add_argument(
        "--time-limit",
        type=number,
        metavar="S",
        help="stop a solve after S seconds of wall time with status time_limit (exit 1); "
        "default none",
    )
    group.add_argument(
        "--tol",
        type=number,
        metavar="T",
        help="tolerance on the relative stationarity and complementarity residuals "
        f"(default {defaults.tol_stationarity:g}; the constraint residual tolerance stays "
        f"{defaults.tol_primal:g})",
    )
    group.add_argument(
        "--hessian",
        choices=HESSIANS,
        default=defaults.hessian,
        help="SQP Hessian: auto = Gauss-Newton for fixed time, regularised Lagrangian for "
        f"free time (default {defaults.hessian})",
    )
    group.add_argument(
        "--initial-guess",
        choices=GUESSES,
        default=defaults.initial_guess,
        help="the SQP's initial guess: the PD rollout along the straight line (rollout), the "
        "line itself, swings through the poses of least potential energy (swing), or the "
        "rollout and every swing, each screened by a few iterations and the best solved to "
        "the end (multistart: lower minima of energy-time problems, about 1.3x the time); "
        "auto = multistart for free time with an input cost, else rollout; default "
        f"{defaults.initial_guess}",
    )
    group.add_argument(
        "--continuation",
        type=number,
        metavar="P",
        help="approach a terminal weight above P from P first (e.g. 1e4; robust for long "
        "horizons from the straight-line guess; default off)",
    )


def solver_options(args: argparse.Namespace):
    """:class:`~arm_sqp.sqp.SQPOptions` from the ``add_solver_options`` arguments."""
    from ..qp.backends import make_backend
    from ..sqp.solver import SQPOptions

    make_backend(args.qp_solver)  # unknown or missing solver: one clear error, before solving
    kw = {"qp_solver": args.qp_solver}
    if args.max_iter is not None:
        if args.max_iter < 1:
            raise InputError(f"--max-iter must be a positive integer, got {args.max_iter}")
        kw["max_iter"] = args.max_iter
    if args.time_limit is not None:
        if not args.time_limit > 0:
            raise InputError(f"--time-limit must be positive [s], got {args.time_limit:g}")
        kw["time_limit"] = args.time_limit
    if args.tol is not None:
        if not args.tol > 0:
            raise InputError(f"--tol must be positive, got {args.tol}")
        kw["tol_stationarity"] = kw["tol_complementarity"] = args.tol
    kw["hessian"] = getattr(args, "hessian", "auto")
    kw["initial_guess"] = getattr(args, "initial_guess", "auto")
    continuation = getattr(args, "continuation", None)
    if continuation is not None:
        if not continuation > 0:
            raise InputError(f"--continuation must be positive, got {continuation}")
        kw["terminal_continuation"] = continuation
    return SQPOptions(**kw)


def load_model(args: argparse.Namespace):
    """``(model, is_report_arm)``: the arm the options name, and whether it is the report's."""
    from ..model.lagrangian import LagrangianArm

    custom = args.urdf is not None or args.robot is not None or bool(args.lock)
    if args.model == "closed-form":
        if custom or args.ee:
            raise InputError(
                "--model closed-form is the report's two-link arm: it cannot be combined "
                "with --urdf, --robot, --lock or --ee"
            )
        return LagrangianArm.exact(), True
    return cli_args._load_arm(args), not custom


def model_description(model) -> str:
    kind = "closed form" if type(model).__name__ == "LagrangianArm" else "pinocchio"
    return f"{model.name} ({kind}, {model.nq} joints)"


def add_save_option(group, what: str) -> None:
    """``--save FILE``: trajectories as .npz, .csv or .json (by extension)."""
    group.add_argument(
        "--save",
        metavar="FILE",
        help=f"write {what} with units to FILE: .npz, .csv or .json by its extension",
    )


def check_save(path: str | None) -> Path | None:
    """``--save`` after checking its format and that it can be written."""
    from ..trajectories import check_save_path
    from .outputs import check_file

    if path is None:
        return None
    check_save_path(path, "--save")
    return check_file(path, "--save")
