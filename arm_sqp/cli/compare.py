"""``arm-sqp compare``: the report's comparison figures, integrators and OCPs side by side.

``--what integrators``: OCP (12) and OCP (16), each with Heun and RK4 at h = 0.05 s and
0.10 s (N = 60 and 30, t_f = 3 s), one figure per OCP.

``--what ocps``: OCP (12) (RK4, h = 0.05 s, N = 60, the factory's defaults) against the
free-time OCPs (20) and (22) (Heun, N = 100), one figure.

Every run solves on the report's two-link arm from x0 = (-5, -4, 0, 0) to (pi/2, 0, 0, 0).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field

from ..dynamics.integrators import INTEGRATOR_LABELS
from .report import RESULT_HEADER, format_table, json_line, result_row
from .solve import REPORT_EQUATION, ocp_summary
from .solve_options import add_model_option, add_solver_options, dynamics_of, solver_options

WHAT = ("integrators", "ocps")
STEPS = ((0.05, 60), (0.10, 30))
"""(h [s], N) pairs of the integrator comparison: t_f = 3 s."""
TITLES = {
    "terminal-constraint": "zero terminal constraint",
    "terminal-penalty": "terminal penalty",
    "min-time": "minimum time",
    "energy-time": "energy and time",
}


@dataclass(frozen=True)
class Run:
    """One solve of a comparison: a label and the ``make_ocp`` arguments."""

    label: str
    ocp: str
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Comparison:
    """One comparison figure: file name, title and its runs."""

    filename: str
    title: str
    runs: tuple[Run, ...]


def comparisons(what: str) -> list[Comparison]:
    """The figures (and their runs) of ``--what integrators`` or ``--what ocps``."""
    if what == "integrators":
        out = []
        for name in ("terminal-constraint", "terminal-penalty"):
            runs = tuple(
                Run(
                    f"{INTEGRATOR_LABELS[integ]}, h = {h:.2f} s (N = {n})",
                    name,
                    dict(integrator=integ, h=h, N=n),
                )
                for integ in ("heun", "rk4")
                for h, n in STEPS
            )
            title = (
                f"OCP {REPORT_EQUATION[name]} {TITLES[name]}: Heun vs RK4, "
                f"h = 0.05 s and 0.10 s ($t_f$ = 3 s)"
            )
            out.append(Comparison(f"compare_integrators_{name}.png", title, runs))
        return out
    runs = tuple(
        Run(f"{REPORT_EQUATION[name]} {TITLES[name]}, {label}", name, opts)
        for name, label, opts in (
            ("terminal-constraint", "RK4, h = 0.05 s (N = 60)", dict(integrator="rk4")),
            ("min-time", "Heun, N = 100", dict(integrator="heun", N=100)),
            ("energy-time", "Heun, N = 100", dict(integrator="heun", N=100)),
        )
    )
    title = "OCPs (12), (20), (22): zero terminal constraint, minimum time, energy and time"
    return [Comparison("compare_ocps.png", title, runs)]


def add_parser(subparsers) -> None:
    """Add ``compare`` to the ``arm-sqp`` sub-parsers."""
    p = subparsers.add_parser(
        "compare",
        help="the report's comparison figures: integrators and step sizes, or OCPs",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Solve several OCPs of the report on its two-link arm and draw them together\n"
            "(joint plane, end-effector plane, inputs, summary table).\n\n"
            "  --what integrators   OCP (12) and (16) with Heun and RK4 at h = 0.05 and 0.10 s\n"
            "                       (N = 60 and 30): compare_integrators_<ocp>.png\n"
            "  --what ocps          OCP (12) (RK4, h = 0.05 s) vs (20) and (22) (Heun, N = 100):\n"
            "                       compare_ocps.png\n\n"
            "Exit code: 0 when every run converged, 1 otherwise, 2 for bad input."
        ),
    )
    p.add_argument("--what", required=True, choices=WHAT, help="which comparison (required)")
    p.add_argument(
        "--out",
        default=".",
        metavar="DIR",
        help="folder for the PNG files (default: the current folder; created if needed)",
    )
    p.add_argument(
        "--json", action="store_true", help="last line of stdout: one JSON object with all runs"
    )
    add_solver_options(p)
    add_model_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp compare``; 0 if every run converged, 1 if not."""
    from ..model.arm import Arm
    from ..model.lagrangian import LagrangianArm
    from ..ocp.presets import make_ocp
    from ..sqp.solver import SQPSolver
    from ..viz import plots
    from . import args as cli
    from .outputs import Artifacts, check_dir

    out_dir = check_dir(args.out, "--out")
    options = solver_options(args)
    model = LagrangianArm.exact() if args.model == "closed-form" else Arm.from_urdf()
    artifacts = Artifacts()
    rows, summaries, failed = [], [], []
    for comparison in comparisons(args.what):
        results = {}
        for spec in comparison.runs:
            ocp = make_ocp(spec.ocp, model, dynamics=dynamics_of(args), **spec.options)
            res = SQPSolver(ocp, options).solve()
            results[spec.label] = res
            label = spec.label
            if args.what == "integrators":
                label = f"{REPORT_EQUATION[spec.ocp]} {label}"
            rows.append(result_row(label, res, ocp.x_goal))
            summary = ocp_summary(ocp, res, options.qp_solver)
            summary["label"] = label
            summaries.append(summary)
            if not res.converged:
                failed.append(f"{label}: {res.status}")
        fig = plots.plot_comparison(
            results, model, comparison.title, goal=ocp.x_goal, u_bounds=(ocp.u_lower, ocp.u_upper)
        )
        artifacts.figure("--out", fig, out_dir / comparison.filename)
    if args.json:
        print(
            json_line(
                {
                    "what": args.what,
                    "qp_solver": options.qp_solver,
                    "model": model.name,
                    "runs": summaries,
                    "figures": [str(p) for p in artifacts.written],
                    "write_errors": artifacts.failed,
                }
            )
        )
    else:
        print(f"model {model.name}, QP solver {options.qp_solver}")
        print(format_table(RESULT_HEADER, rows))
        for path in artifacts.written:
            print(f"wrote {path}")
    delivered = artifacts.report()
    if failed:
        print(
            f"arm-sqp: compare: {len(failed)} of {len(rows)} runs did not converge: "
            + "; ".join(failed),
            file=sys.stderr,
        )
        return cli.EXIT_FAILED
    return cli.EXIT_OK if delivered else cli.EXIT_FAILED
