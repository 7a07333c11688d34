"""``--terminal penalty|lqr`` of ``solve`` and ``closed-loop``: the report's ``P = 1e8`` (the
default) or certified terminal ingredients (:mod:`arm_sqp.ocp.terminal`: the Lyapunov ``P``
with margin ``--kappa`` as terminal cost and the terminal region ``x_N in X_f`` as constraint).
"""

from __future__ import annotations

import argparse

import numpy as np

from ..errors import InputError
from ..mpc.stability import DEFAULT_TERMINAL, TERMINAL_CHOICES
from ..ocp.terminal import DEFAULT_KAPPA


def add_terminal_options(parser) -> None:
    from .solve_options import number

    parser.add_argument(
        "--terminal",
        choices=TERMINAL_CHOICES,
        default=DEFAULT_TERMINAL,
        help="terminal ingredients of OCP (16): penalty, the report's P = 1e8, or lqr: the "
        "Lyapunov P and the certified terminal region (see `arm-sqp terminal`; default "
        f"{DEFAULT_TERMINAL})",
    )
    parser.add_argument(
        "--kappa",
        type=number,
        default=None,
        help=f"Lyapunov margin of --terminal lqr (default {DEFAULT_KAPPA:g}; only with "
        "--terminal lqr)",
    )


def check_terminal_options(args: argparse.Namespace) -> None:
    """Refuse ``--kappa`` without ``--terminal lqr`` (nothing else reads it), before anything
    is loaded."""
    if getattr(args, "kappa", None) is not None and args.terminal != "lqr":
        raise InputError(
            f"--kappa is the Lyapunov margin of --terminal lqr, and --terminal is "
            f"{args.terminal}: add --terminal lqr, or leave --kappa out"
        )


def kappa_of(args: argparse.Namespace) -> float:
    """``--kappa``, or its default."""
    return DEFAULT_KAPPA if args.kappa is None else args.kappa


def with_terminal(args: argparse.Namespace, ocp):
    """``(ocp, info)``: ``ocp`` with the certified ingredients for ``--terminal lqr`` (info for
    the JSON output), unchanged with ``info = None`` for ``--terminal penalty``."""
    check_terminal_options(args)
    if getattr(args, "terminal", DEFAULT_TERMINAL) != "lqr":
        return ocp, None
    from ..mpc.stability import terminal_fields
    from ..ocp.terminal import terminal_ingredients

    if getattr(args, "ee_goal", None) is not None:
        raise InputError("--terminal lqr needs a state goal: it cannot be combined with --ee-goal")
    if ocp.free_time or ocp.terminal_constraint:
        raise InputError(
            f"--terminal lqr replaces the terminal penalty of OCP (16); {ocp.name!r} has "
            + ("a free final time" if ocp.free_time else "a terminal equality constraint")
        )
    ing = terminal_ingredients(ocp, "lyapunov", kappa_of(args))
    if ing.alpha <= 0:
        raise InputError(
            f"--terminal lqr: no terminal region found at this goal (kappa {ing.kappa:g})"
        )
    ocp = ocp.with_options(**terminal_fields(ing, ocp.constraints))
    info = {
        "terminal": "lqr",
        "kappa": ing.kappa,
        "alpha": ing.alpha,
        "P_eigenvalues": np.linalg.eigvalsh(ing.P).tolist(),
        "certificate_samples": ing.certificate.samples,
        "certificate_worst_margin": ing.certificate.worst_margin,
    }
    return ocp, info


def terminal_controller(args: argparse.Namespace, config, model, controller=None):
    """``(controller, info)`` of ``closed-loop --terminal lqr``: the RTI controller of OCP (16)
    (with the task's obstacles when ``controller`` was built for them) on the scenario's
    controller model, its terminal weight and region computed for that model."""
    from ..mpc.closed_loop import controller_ocp, scenario_models
    from ..mpc.rti import RTIController

    if controller is not None:
        ocp = controller.ocp
    else:
        ocp = controller_ocp(config, scenario_models(config, model))
    ocp, info = with_terminal(args, ocp)
    return RTIController(ocp, config.rti, sample_time=config.sample_time), info


__all__ = [
    "add_terminal_options",
    "check_terminal_options",
    "kappa_of",
    "terminal_controller",
    "with_terminal",
]
