"""``arm-sqp terminal``: stabilising terminal ingredients of a rest goal, with their certificate.

Prints ``P`` (its eigenvalues), the local gain ``K``, the level ``alpha`` of the terminal region
``X_f = {(x - x_g)' P (x - x_g) <= alpha}`` and the certificate (states checked, seed, worst
decrease margin); see :mod:`arm_sqp.ocp.terminal` for the method.  ``--json``: the last line of
stdout is one JSON object with all of it.
"""

from __future__ import annotations

import argparse

import numpy as np

from ..dynamics.integrators import INTEGRATORS
from ..errors import InputError
from ..limits import check_count
from ..ocp.terminal import DEFAULT_KAPPA, METHODS
from .ocp_options import _weight, default_start_goal
from .report import json_line
from .solve_options import add_model_option, dynamics_of, integer, load_model, number

DEFAULTS = {"h": 0.05, "Q": 10.0, "R": 0.1, "integrator": "rk4", "samples": 10_000}
"""The report's closed-loop settings (OCP (16): Q = 10 I, R = 0.1 I, RK4, h = 0.05 s)."""


def add_parser(subparsers) -> None:
    from . import args as cli

    p = subparsers.add_parser(
        "terminal",
        help="terminal cost, local law and certified terminal region of a rest goal",
        description=(
            "Linearise the discrete dynamics at a rest goal (holding torque G(q_goal)), compute "
            "the LQR gain K and the terminal weight P (Lyapunov equation with margin kappa, "
            "or the Riccati P), and the largest level alpha of {(x-x_g)'P(x-x_g) <= alpha} in "
            "which u = G(q_goal) + K (x - x_g) respects the bounds and the nonlinear step "
            "decreases V_f by at least the stage cost, checked on random states and by local "
            "search (the certificate)."
        ),
    )
    cli.add_vector_argument(
        p, "--qgoal", help="goal joint positions at rest [rad or m] (report: pi/2, 0)"
    )
    p.add_argument("--method", choices=METHODS, default="lyapunov", help="how P is computed")
    p.add_argument(
        "--kappa",
        type=number,
        default=None,
        help=f"Lyapunov margin of --method lyapunov (default {DEFAULT_KAPPA:g})",
    )
    p.add_argument("--dt", type=number, default=DEFAULTS["h"], help="interval h [s] (0.05)")
    p.add_argument("--integrator", choices=INTEGRATORS, default=DEFAULTS["integrator"])
    p.add_argument("--substeps", type=integer, default=1, help="integrator steps per interval")
    cli.add_vector_argument(p, "--Q", help="stage state weight: scalar or diagonal (10)")
    cli.add_vector_argument(p, "--R", help="stage input weight: scalar or diagonal (0.1)")
    p.add_argument(
        "--samples",
        type=integer,
        default=DEFAULTS["samples"],
        help="states of X_f checked at the final alpha (10000)",
    )
    p.add_argument("--seed", type=integer, default=0, help="seed of the sampled check (0)")
    cli._add_arm_options(p)
    add_model_option(p)
    p.add_argument("--plot", metavar="FILE.png", help="write the slice of X_f in the q1-q2 plane")
    p.add_argument("--json", action="store_true", help="last line of stdout: one JSON object")
    p.set_defaults(func=run)


def _weight_or(value, default: float):
    """``--Q`` / ``--R`` as ``solve`` reads them, or the report's weight when not given."""
    weight = _weight(value)
    return default if weight is None else weight


def goal_ocp(args: argparse.Namespace, model, report_arm: bool):
    """The fixed-time OCP whose goal, weights and discretisation the ingredients are for."""
    from ..ocp.presets import REPORT_GOAL, make_ocp

    xg = REPORT_GOAL.copy() if report_arm else default_start_goal(model, False)[1]
    if args.qgoal is not None:
        from .args import _check_length

        xg = np.concatenate([_check_length(args.qgoal, list(model.joint_names), "--qgoal"),
                             np.zeros(model.nq)])  # fmt: skip
    return make_ocp(
        "terminal-penalty", model, x0=xg, x_goal=xg, N=10, h=args.dt,
        integrator=args.integrator, substeps=args.substeps, Q=_weight_or(args.Q, DEFAULTS["Q"]),
        R=_weight_or(args.R, DEFAULTS["R"]), dynamics=dynamics_of(args), name="terminal",
    )  # fmt: skip


def summary_lines(ing) -> list[str]:
    c = ing.certificate
    eig = np.linalg.eigvalsh(ing.P)
    lines = [
        f"terminal ingredients ({ing.method}, kappa = {ing.kappa:g}; {ing.integrator}, "
        f"h = {ing.h:g} s) at x_goal = {np.array2string(ing.x_goal, precision=4)}",
        f"  P eigenvalues: {np.array2string(eig, precision=4)}",
        f"  K ({ing.K.shape[0]} x {ing.K.shape[1]}): {np.array2string(ing.K, precision=4)}",
        f"  spectral radius of A + B K: {ing.spectral_radius:.6f}",
        f"  alpha = {ing.alpha:.6g} (limited by {c.limited_by}; the bounds allow "
        f"{c.alpha_bounds:.6g})",
    ]
    if c.holds:
        lines.append(
            f"  certificate: {c.samples} states (seed {c.seed}) and {c.local_searches} local "
            f"searches; worst decrease margin {c.worst_margin:.3g} (relative "
            f"{c.worst_relative_margin:.3g}), successor level <= {c.max_successor_level:.3f} "
            "alpha"
        )
    else:
        lines.append("  no terminal region found: the decrease fails at every level tried")
    return lines


def run(args: argparse.Namespace) -> int:
    from ..ocp.terminal import terminal_ingredients

    if args.plot is not None and not args.plot.endswith(".png"):
        raise InputError(f"--plot must name a .png file, got {args.plot!r}")
    if args.samples < 1:
        raise InputError(f"--samples must be a positive integer, got {args.samples}")
    check_count("samples", args.samples, f"--samples {args.samples}")  # before the model
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.kappa is not None and args.method != "lyapunov":
        raise InputError(
            f"--kappa is the margin of --method lyapunov; --method {args.method} uses the "
            "Riccati P itself (kappa 0): leave --kappa out"
        )
    kappa = DEFAULT_KAPPA if args.kappa is None else args.kappa
    model, report_arm = load_model(args)
    ocp = goal_ocp(args, model, report_arm)
    ing = terminal_ingredients(ocp, args.method, kappa, samples=args.samples, seed=args.seed)
    for line in summary_lines(ing):
        print(line)
    if args.plot is not None:
        from ..viz.plots import save
        from ..viz.plots_terminal import plot_terminal_region

        path = save(plot_terminal_region(ing), args.plot)
        print(f"wrote {path}")
    if args.json:
        print(json_line({"model": model.name, **ing.to_dict()}))
    return 0 if ing.certificate.holds else 1


__all__ = ["add_parser", "goal_ocp", "run", "summary_lines"]
