"""``arm-sqp demo``: the report's results from one command, on the packaged two-link arm.

What it runs (every setting the report's):

* the open-loop comparisons of ``arm-sqp compare``: OCP (12) and (16) with Heun and RK4 at
  h = 0.05 s and 0.10 s, and OCP (12) against the free-time OCPs (20) and (22);
* from those solves, the figures ``arm-sqp solve --plot`` makes for each of the four OCPs
  ((12) and (16) with RK4 at h = 0.05 s, (20) and (22) with Heun, N = 100);
* the four closed-loop scenarios of ``arm-sqp closed-loop`` (RTI on OCP (16), the report's
  Table III: N = 60 intervals of h = 0.05 s, sampling time 0.1 s), each against its open-loop
  prediction, all four together over time, the approach to the goal, and the nominal run as
  an offline Meshcat page;
* with ``--reproduce``, also ``arm-sqp reproduce`` (the table of every number of the report
  beside the package's value, written as ``reproduction.md``).

Files written into ``--out`` (default ``./arm_sqp_out``)::

    ocp_<ocp>/states_inputs.png, joint_plane.png, ee_plane.png   one solve of each OCP
    compare_integrators_terminal-constraint.png                  (12): Heun/RK4, two steps
    compare_integrators_terminal-penalty.png                     (16): Heun/RK4, two steps
    compare_ocps.png                                             (12) vs (20) vs (22)
    closed_loop_<scenario>.png                                   q1-q2 and end-effector planes
    closed_loop_scenarios.png                                    states and inputs, 4 scenarios
    closed_loop_approach.png                                     the approach, deviations
    closed_loop_convergence.png                                  error and RTI time per sample
    closed_loop_nominal.html                                     Meshcat page (offline)
    reproduction.md                                              with --reproduce: the numbers

Exit code: 0 when every open-loop solve converged, the nominal and mismatch closed loops
reached ``||x - x_goal|| < 1e-3``, and each noise scenario either reached it or stayed within
:data:`NOISE_BAND` noise standard deviations per state component of the goal
(``final error <= NOISE_BAND * noise_std * sqrt(nx)``; with noise the true error hovers around
the noise level, so reaching 1e-3 is a matter of luck), with no input outside its bounds in any
scenario.  1 otherwise (the reasons on stderr); 2 for bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..ocp.presets import REPORT_EQUATION
from .closed_loop_config import add_qp_solver_option, check_qp_solver
from .closed_loop_outputs import closed_loop_html, display_arm
from .closed_loop_text import (
    SCENARIO_HEADER,
    closed_loop_summary,
    model_kind,
    scenario_row,
    status_text,
)
from .compare import comparisons
from .outputs import Artifacts, check_dir
from .report import RESULT_HEADER, format_table, json_line, result_row
from .solve import ocp_summary, plot_title, write_plots
from .solve_options import add_model_option, dynamics_of, model_description

if TYPE_CHECKING:
    from ..model.base import ArmModel
    from ..mpc.closed_loop import ClosedLoopResult

DEFAULT_OUT = "arm_sqp_out"
NOISE_BAND = 10.0
"""A noise scenario passes without converging if its final error is at most
``NOISE_BAND * noise_std * sqrt(nx)``."""
HTML_FILE = "closed_loop_nominal.html"
REPRODUCTION_FILE = "reproduction.md"


def add_parser(subparsers) -> None:
    """Add ``demo`` to the ``arm-sqp`` sub-parsers."""
    p = subparsers.add_parser(
        "demo",
        help="the report in one command: open-loop OCPs, comparisons, four closed-loop "
        "scenarios, every figure and a Meshcat page",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Reproduce the report on the packaged two-link arm: solve the open-loop OCPs\n"
            "(12), (16), (20), (22) and the integrator comparison, run the four closed-loop\n"
            "scenarios (nominal, mismatch, noise, mismatch+noise) by real-time iteration, and\n"
            "write every figure (PNG) and the nominal closed loop as an offline Meshcat page\n"
            f"into --out (default ./{DEFAULT_OUT}).  Takes 30-70 s on a shared 2-core machine.\n\n"
            "Exit code: 0 when every open-loop solve converged, the nominal and mismatch\n"
            "closed loops converged and the noise scenarios converged or stayed within\n"
            f"{NOISE_BAND:g} noise standard deviations of the goal; 1 otherwise; 2 for bad input."
        ),
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"folder for the figures and the page (default ./{DEFAULT_OUT}; created)",
    )
    p.add_argument(
        "--json", action="store_true", help="last line of stdout: one JSON object with all runs"
    )
    p.add_argument(
        "--reproduce",
        action="store_true",
        help=f"also run `arm-sqp reproduce` and write its table into --out as {REPRODUCTION_FILE}",
    )
    add_model_option(p)
    add_qp_solver_option(p)
    p.set_defaults(func=run)


def scenario_problems(res: ClosedLoopResult) -> list[str]:
    """Why a closed-loop run fails the demo (empty when it passes; see the module doc)."""
    cfg = res.config
    problems = []
    if res.max_input_violation > 0:
        problems.append(f"inputs left their bounds by {res.max_input_violation:.3g}")
    if not res.converged:
        band = NOISE_BAND * cfg.noise_std * np.sqrt(res.X.shape[1])
        if not cfg.has_noise:
            problems.append(f"did not converge: final error {res.final_error:.2e}")
        elif not res.final_error <= band:
            problems.append(f"final error {res.final_error:.2e} is above the noise band {band:.2e}")
    return problems


def _preferred(spec) -> bool:
    """The run of an OCP whose figures ``ocp_<name>/`` shows: RK4 at h = 0.05 s if it has one."""
    opts = spec.options
    return opts.get("integrator") == "rk4" and opts.get("h", 0.05) == 0.05


def _open_loop(
    model: ArmModel,
    dynamics: str,
    qp_solver: str,
    out: Path,
    say: Callable[[str], None],
    artifacts: Artifacts,
) -> tuple[list, list, list[str], list[Path]]:
    """The comparisons and one solve figure set per OCP; ``(rows, summaries, failed, files)``.

    Each file is written through ``artifacts`` (a failure is recorded, the rest still written).
    """
    from ..ocp.presets import make_ocp
    from ..sqp.solver import SQPOptions, SQPSolver
    from ..viz import plots

    options = SQPOptions(qp_solver=qp_solver)
    rows, summaries, failed, written = [], [], [], []
    shown: dict[str, tuple] = {}
    for comparison in comparisons("integrators") + comparisons("ocps"):
        results = {}
        for spec in comparison.runs:
            ocp = make_ocp(spec.ocp, model, dynamics=dynamics, **spec.options)
            t0 = time.perf_counter()
            res = SQPSolver(ocp, options).solve()
            label = spec.label
            if not label.startswith("("):
                label = f"{REPORT_EQUATION[spec.ocp]} {label}"
            say(f"  OCP {label}: {res.status} ({time.perf_counter() - t0:.1f} s)")
            results[spec.label] = res
            rows.append(result_row(label, res, ocp.x_goal))
            summary = ocp_summary(ocp, res, qp_solver)
            summary["label"] = label
            summaries.append(summary)
            if not res.converged:
                failed.append(f"open-loop {label}: {res.status}")
            if spec.ocp not in shown or (_preferred(spec) and not shown[spec.ocp][2]):
                shown[spec.ocp] = (ocp, res, _preferred(spec))
        fig = plots.plot_comparison(
            results, model, comparison.title, goal=ocp.x_goal, u_bounds=(ocp.u_lower, ocp.u_upper)
        )
        written.extend(artifacts.figure("--out", fig, out / comparison.filename))
    for name, (ocp, res, _) in shown.items():
        title = plot_title(ocp, res)
        written.extend(write_plots(ocp, res, out / f"ocp_{name}", title, artifacts, "--out"))
    return rows, summaries, failed, written


def _closed_loop(
    model: ArmModel,
    dynamics: str,
    qp_solver: str,
    out: Path,
    say: Callable[[str], None],
    artifacts: Artifacts,
) -> tuple[dict, list[str], list[Path]]:
    """The four scenarios, their figures and the Meshcat page; ``(results, failed, files)``.

    Each file is written through ``artifacts`` (a failure is recorded, the rest still written).
    """
    from ..mpc.closed_loop import SCENARIOS, ClosedLoopConfig, run_closed_loop
    from ..mpc.rti import RTIOptions
    from ..viz import plots_closed_loop as cl

    results, failed, written = {}, [], []
    for scenario in SCENARIOS:
        t0 = time.perf_counter()
        config = ClosedLoopConfig(
            scenario=scenario, rti=RTIOptions(qp_solver=qp_solver), dynamics=dynamics
        )
        res = run_closed_loop(config, model)
        results[scenario] = res
        say(f"  closed loop {scenario}: {status_text(res)} ({time.perf_counter() - t0:.1f} s)")
        failed.extend(f"closed loop {scenario}: {p}" for p in scenario_problems(res))
        if res.samples_run:
            name = f"closed_loop_{scenario.replace('+', '_')}.png"
            fig = cl.plot_closed_loop(res, model)
            written.extend(artifacts.figure("--out", fig, out / name))
    drawable = {k: r for k, r in results.items() if r.samples_run}
    if drawable:
        for fig, name in (
            (cl.plot_scenarios(drawable, model), "closed_loop_scenarios.png"),
            (cl.plot_approach(drawable, model), "closed_loop_approach.png"),
            (
                cl.plot_convergence(drawable, "Closed-loop NMPC (RTI): the four scenarios"),
                "closed_loop_convergence.png",
            ),
        ):
            written.extend(artifacts.figure("--out", fig, out / name))
    nominal = results["nominal"]
    if nominal.samples_run:
        say("  Meshcat page of the nominal closed loop")
        html = out / HTML_FILE
        page = artifacts.write("--out", HTML_FILE, closed_loop_html, nominal, model, html)
        written.extend([page] if page else [])
    return results, failed, written


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp demo``; 0 if everything passed (see the module doc), 1 if not."""
    from ..model.arm import Arm
    from ..model.lagrangian import LagrangianArm
    from . import args as cli

    t_start = time.perf_counter()
    out = check_dir(args.out, "--out")
    qp_solver = check_qp_solver(args.qp_solver)
    model = LagrangianArm.exact() if args.model == "closed-form" else Arm.from_urdf()
    display_arm(model)  # the packaged URDF must load before a minute of solving
    artifacts = Artifacts()

    def say(line: str) -> None:
        if not args.json:
            print(line, flush=True)

    say(
        f"arm-sqp demo: {model_description(model)}, model path {args.model}, "
        f"QP solver {qp_solver}, output in {out}/"
    )
    say("open-loop OCPs and comparisons")
    dynamics = dynamics_of(args)
    rows, ol_summaries, failed, written = _open_loop(
        model, dynamics, qp_solver, out, say, artifacts
    )
    say("closed-loop NMPC scenarios")
    results, cl_failed, cl_written = _closed_loop(model, dynamics, qp_solver, out, say, artifacts)
    failed += cl_failed
    written += cl_written
    if args.reproduce:
        from .reproduce import markdown, reproduction_rows

        say("the report's numbers (arm-sqp reproduce)")
        table = markdown(reproduction_rows(args.model == "closed-form", say))
        path = out / REPRODUCTION_FILE
        path.write_text("<!-- generated by `arm-sqp demo --reproduce` -->\n" + table, "utf-8")
        written.append(path)
    wall = time.perf_counter() - t_start
    if args.json:
        print(
            json_line(
                {
                    "out": str(out.resolve()),
                    "model": model_kind(model),
                    "arm": model.name,
                    "qp_solver": qp_solver,
                    "open_loop": ol_summaries,
                    "closed_loop": [closed_loop_summary(r, model) for r in results.values()],
                    "files": [str(p) for p in written],
                    "write_errors": artifacts.failed,
                    "ok": not failed,
                    "failures": failed,
                    "wall_time_s": wall,
                }
            )
        )
    else:
        print()
        print(
            "open loop (SQP from its default guess: the rollout; (20) polished, long moves "
            "also from the swings; (22) the best start)"
        )
        print(format_table(RESULT_HEADER, rows))
        print()
        print(
            "closed loop (RTI on OCP (16), RK4, N = 60, h = 0.05 s, sample 0.1 s; converged: "
            "true error below 1e-3 for 1 s)"
        )
        print(format_table(SCENARIO_HEADER, [scenario_row(r) for r in results.values()]))
        print()
        print(f"{len(written)} files in {out.resolve()}/:" if written else "no files written")
        for path in written:
            print(f"  {path.relative_to(out)}")
        print(f"done in {wall:.1f} s")
    delivered = artifacts.report()
    if failed:
        print(f"arm-sqp: demo: {len(failed)} checks failed: " + "; ".join(failed), file=sys.stderr)
        return cli.EXIT_FAILED
    return cli.EXIT_OK if delivered else cli.EXIT_FAILED
