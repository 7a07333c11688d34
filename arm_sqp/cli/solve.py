"""``arm-sqp solve``: solve one of the report's open-loop OCPs, or the end-effector problem of
``--ee-goal``, by SQP; print, plot, save.

The pieces it shares with the other commands are in :mod:`.solve_options` (options),
:mod:`.report` (text and JSON) and :mod:`.ocp_options` (the OCP from the options).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..dynamics.integrators import INTEGRATORS
from ..ocp.presets import (
    FIXED_TIME_OCPS,
    FREE_TIME_OCPS,
    OCP_NAMES,
    REPORT_EQUATION,
    REPORT_TF,
)
from ..ocp.rest_task import GOAL_STEP
from . import args as cli_args
from .ee_task import add_task_options, task_rows, task_summary
from .ocp_options import build_ocp, by_problem, ee_help
from .report import _fail_line, json_line
from .solve_options import (
    add_model_option,
    add_save_option,
    add_solver_options,
    check_save,
    integer,
    load_model,
    model_description,
    number,
    solver_options,
)
from .terminal_options import add_terminal_options, check_terminal_options, with_terminal

PLOT_FILES = ("states_inputs.png", "joint_plane.png", "ee_plane.png")


# -- the command ------------------------------------------------------------------------------
def add_parser(subparsers) -> None:
    """Add ``solve`` to the ``arm-sqp`` sub-parsers."""
    cli = cli_args
    fixed = "/".join(REPORT_EQUATION[n] for n in FIXED_TIME_OCPS)
    free = "/".join(REPORT_EQUATION[n] for n in FREE_TIME_OCPS)
    ocps = ", ".join(f"{n} {REPORT_EQUATION[n]}" for n in OCP_NAMES)
    p = subparsers.add_parser(
        "solve",
        help="solve one of the report's open-loop OCPs by SQP",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Solve an open-loop optimal control problem of the report by SQP and print how it\n"
            "ended.  Every default is the report's value.\n"
            f"OCPs: {ocps}.\n\n"
            "Start and goal: --q0/--qgoal are joint positions at rest (zero velocities),\n"
            "--x0/--goal full states [q, dq].  Defaults for the report's two-link arm:\n"
            "x0 = (-5, -4, 0, 0), goal = (pi/2, 0, 0, 0).  For other arms: q0 = the neutral\n"
            "configuration clipped into the joint limits, and the goal moves every joint by\n"
            f"min({GOAL_STEP}, range/4) [rad or m] from q0 toward the middle of its range.\n\n"
            f"Time grid of {fixed}: --dt H and --N N set h and N; with only --dt,\n"
            f"N = round({REPORT_TF:g} / H); with only --N, h = {REPORT_TF:g} s / N (t_f stays "
            f"{REPORT_TF:g} s).\n"
            f"The free-time problems {free} use --N (default "
            f"{by_problem('N', FREE_TIME_OCPS)}) and --tf-min/max/guess.\n\n"
            f"{ee_help()}\n\n"
            "Exit code: 0 when the SQP converged, 1 when it ran but did not, 2 for bad input."
        ),
        epilog=(
            "examples:\n"
            "  arm-sqp solve --ocp terminal-penalty --integrator heun --dt 0.1 --json\n"
            "  arm-sqp solve --ocp min-time --qp-solver piqp --plot figures/\n"
            "  arm-sqp solve --ocp terminal-penalty --q0 -pi/2,0 --qgoal pi/2,0 --umax 800\n"
            "  arm-sqp solve --ee-goal 1.2,0,1.2 --obstacle 1.4,0,0.4,0.3 --floor -1.5 --json"
        ),
    )
    p.add_argument(
        "--ocp",
        choices=OCP_NAMES,
        help="which problem (required unless --ee-goal poses the end-effector OCP)",
    )
    grid = p.add_argument_group("discretisation")
    grid.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        help=f"integrator (default {by_problem('integrator')})",
    )
    grid.add_argument(
        "--dt", type=number, metavar="H",
        help=f"interval length [s] of {fixed} (default {by_problem('h', FIXED_TIME_OCPS)})",
    )  # fmt: skip
    grid.add_argument(
        "--N", type=integer, metavar="N",
        help=f"shooting intervals (default {by_problem('N')})",
    )  # fmt: skip
    grid.add_argument(
        "--substeps", type=integer, metavar="K",
        help=f"integrator steps per interval (default {by_problem('substeps')})",
    )  # fmt: skip
    for flag, what, index in (("--tf-min", "lower", 0), ("--tf-max", "upper", 1)):
        grid.add_argument(
            flag, type=number, metavar="T",
            help=f"free t_f {what} bound [s] "
            f"(default {by_problem('tf_bounds', FREE_TIME_OCPS, index)})",
        )  # fmt: skip
    grid.add_argument(
        "--tf-guess", type=number, metavar="T",
        help=f"initial guess of a free t_f [s] (default {by_problem('tf_guess', FREE_TIME_OCPS)}, "
        "clipped into the bounds)",
    )  # fmt: skip
    task = p.add_argument_group("start and goal")
    start = task.add_mutually_exclusive_group()
    cli.add_vector_argument(start, "--q0", help="start joint positions at rest [rad or m]")
    cli.add_vector_argument(start, "--x0", help="start state [q, dq]")
    goal = task.add_mutually_exclusive_group()
    cli.add_vector_argument(goal, "--qgoal", help="goal joint positions at rest [rad or m]")
    cli.add_vector_argument(goal, "--goal", help="goal state [q, dq]")
    bw = p.add_argument_group("bounds and weights")
    add_terminal_options(bw)
    cli.add_vector_argument(
        bw, "--umax", help="|tau| bound [Nm]: one value or one per joint (default: URDF effort)"
    )
    cli.add_vector_argument(
        bw, "--vmax", help="|dq| bound [rad/s]: one value or one per joint (default: URDF)"
    )
    for flag, what in (("--Q", "stage state"), ("--R", "stage input"), ("--P", "terminal")):
        cli.add_vector_argument(
            bw, flag,
            help=f"{what} weight: scalar or diagonal (default {by_problem(flag[2:])})",
        )  # fmt: skip
    bw.add_argument(
        "--wT", type=number, metavar="W",
        help=f"weight of t_f [1/s] (default {by_problem('w_T')})",
    )  # fmt: skip
    add_task_options(p, "then they constrain the --ocp problem")
    add_solver_options(p)
    arm = p.add_argument_group("arm")
    cli._add_arm_options(arm)
    add_model_option(arm)
    out = p.add_argument_group("output")
    out.add_argument(
        "--json", action="store_true", help="last line of stdout: one JSON object with the result"
    )
    out.add_argument(
        "--plot",
        metavar="DIR",
        help=f"write {', '.join(PLOT_FILES)} into DIR (created if needed)",
    )
    out.add_argument(
        "--html",
        metavar="FILE",
        help="write an offline Meshcat page of the solution's motion (its nodes) with the "
        "end-effector path, and the --ee-goal target, obstacles and floor",
    )
    add_save_option(out, "the nodes X, inputs U and the input rollout")
    out.add_argument("--verbose", action="store_true", help="print the per-iteration SQP log")
    p.set_defaults(func=run)


def describe_ocp(ocp) -> str:
    """One line: integrator, grid, final time."""
    from ..dynamics.integrators import INTEGRATOR_LABELS

    sub = f" x {ocp.substeps} substeps" if ocp.substeps > 1 else ""
    if ocp.free_time:
        lo, hi = ocp.tf_bounds
        grid = f"N = {ocp.N}, t_f free in [{lo:g}, {hi:g}] s (guess {ocp.tf_guess:g} s)"
    else:
        grid = f"N = {ocp.N}, h = {ocp.h:g} s, t_f = {ocp.N * ocp.h:g} s fixed"
    return f"{INTEGRATOR_LABELS[ocp.integrator]}{sub}, {grid}"


def plot_title(ocp, res) -> str:
    """Figure title of one solve: the OCP, its grid, the optimal ``t_f`` of a free-time
    problem, and the status when it did not converge."""
    eq = REPORT_EQUATION.get(ocp.name)
    title = f"OCP {eq} {ocp.name}" if eq else f"OCP {ocp.name}"
    title += f": {describe_ocp(ocp)}"
    if ocp.free_time:
        title += f"; optimal t_f = {res.t_final:.4g} s"
    if not res.converged:
        title += f"  [{res.status}]"
    return title


def ocp_summary(ocp, res, qp_solver: str) -> dict:
    """``res.summary()`` plus the settings that produced it."""
    out = dict(res.summary())
    out.update(
        ocp=ocp.name,
        equation=REPORT_EQUATION.get(ocp.name),
        integrator=ocp.integrator,
        substeps=ocp.substeps,
        N=ocp.N,
        h=res.t_final / ocp.N,
        free_time=ocp.free_time,
        qp_solver=qp_solver,
        model=ocp.model.name,
        x0=ocp.x0,
        x_goal=ocp.x_goal,
        # the solution's last node; the inputs simulated from x0 ("input rollout") are reported
        # apart: on an open-loop unstable arm (panda) the rollout leaves the nodes however
        # well the solve converged, while an unconverged iterate's nodes need not connect
        terminal_error=float(np.linalg.norm(res.X[-1] - ocp.x_goal)),
        rollout_terminal_error=float(np.linalg.norm(res.x_final_simulated - ocp.x_goal)),
    )
    return out


def write_plots(
    ocp, res, directory: str | Path, title: str, artifacts=None, option: str = "--plot"
) -> list[Path]:
    """The three figures of one solve, written into ``directory``.

    With an :class:`~arm_sqp.cli.outputs.Artifacts`, each figure is written on its own
    (a failure is recorded there under ``option`` and the others are still written).
    """
    from ..dynamics.integrators import INTEGRATOR_LABELS
    from ..viz import plots
    from ..viz.task_geometry import TaskGeometry

    directory = Path(directory)
    geometry = TaskGeometry.from_ocp(ocp)
    title = title.replace("t_f", "$t_f$")
    nq = ocp.model.nq
    runs = {f"{ocp.name}, {INTEGRATOR_LABELS[ocp.integrator]}": res}
    figures = (
        plots.plot_states_inputs(
            runs,
            ocp.model,
            title,
            u_bounds=(ocp.u_lower, ocp.u_upper),
            dq_bounds=(ocp.x_lower[nq:], ocp.x_upper[nq:]),
            goal=ocp.x_goal,
        ),
        plots.plot_joint_plane(runs, ocp.model, goal=ocp.x_goal, title=title),
        plots.plot_ee_plane(
            runs, ocp.model, "auto", goal=ocp.x_goal, title=title, geometry=geometry
        ),
    )
    pairs = zip(figures, PLOT_FILES, strict=True)
    if artifacts is None:
        return [plots.save(fig, directory / name) for fig, name in pairs]
    return [p for fig, name in pairs for p in artifacts.figure(option, fig, directory / name)]


def solve_html(ocp, res, path: str | Path, title: str) -> Path:
    """Offline Meshcat page of a solution's nodes, end-effector path drawn, with the OCP's
    target, obstacles and floor (:class:`~arm_sqp.viz.task_geometry.TaskGeometry`)."""
    from ..viz import viewer
    from ..viz.task_geometry import TaskGeometry
    from .closed_loop_outputs import display_arm

    arm = display_arm(ocp.model)
    geometry = TaskGeometry.from_ocp(ocp)
    parts = ["Green: end-effector path"]
    if geometry.target is not None:
        parts.append("magenta: end-effector target")
    if geometry.spheres:
        parts.append("red: obstacles")
    if geometry.planes:
        parts.append("brown: floor")
    caption = f"{res.status} in {res.iterations} SQP iterations. {'; '.join(parts)}."
    return viewer.write_html(
        arm,
        np.asarray(res.times),
        np.asarray(res.X)[:, : arm.nq],
        path,
        ee_path=arm.ee_frame,
        title=f"{ocp.model.name}: {title}",
        caption=caption,
        geometry=geometry,
    )


def iterations_text(res, qp_solver: str) -> str:
    """``"7 SQP iterations, 7 QPs solved (0 osqp ADMM iterations: ...)"``: the QPs the SQP
    solved (one per iteration that has one in the log) and the backend's own iterations, which
    are 0 when the warm-started active-set polish answered every QP without the backend."""
    qps = sum(1 for entry in res.log if entry.qp_status == "solved")
    unit = "ADMM iterations" if qp_solver == "osqp" else "iterations"
    text = (
        f"{res.iterations} SQP iterations, {qps} QPs solved ({res.qp_iterations} {qp_solver} {unit}"
    )
    if res.qp_iterations == 0 and qps:
        text += ": answered by the warm-started active-set polish"
    return text + ")"


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp solve``; 0 if the SQP converged, 1 if not (reason on stderr)."""
    from .. import trajectories
    from ..sqp.solver import SQPSolver
    from .outputs import Artifacts, check_dir, check_file, same_targets
    from .progress import Progress

    cli = cli_args
    plot_dir = check_dir(args.plot, "--plot")
    html_path = check_file(args.html, "--html")
    save_path = check_save(args.save)
    same_targets(**{"--html": html_path, "--save": save_path})
    options = solver_options(args)
    check_terminal_options(args)
    model, report_arm = load_model(args)
    ocp, terminal_info = with_terminal(args, build_ocp(args, model, report_arm))
    progress = Progress()

    def show(entry, elapsed: float) -> None:
        progress.update(
            f"solve: iteration {entry.iteration}/{options.max_iter}, f = {entry.objective:.6g}, "
            f"constraint {entry.primal:.1e}, {elapsed:.0f} s"
        )

    try:
        res = SQPSolver(ocp, options).solve(callback=show)
    finally:
        progress.done()
    if args.verbose:
        for entry in res.log:
            print(entry.line())
    eq = REPORT_EQUATION.get(ocp.name, "")
    title = plot_title(ocp, res)
    artifacts = Artifacts()
    written = write_plots(ocp, res, plot_dir, title, artifacts) if plot_dir else []
    if html_path is not None:
        artifacts.write("--html", html_path.name, solve_html, ocp, res, html_path, title)
    if save_path is not None:
        traj = trajectories.from_solve(ocp, res, {"qp_solver": options.qp_solver})
        artifacts.write("--save", save_path.name, trajectories.save, traj, save_path)
    summary = ocp_summary(ocp, res, options.qp_solver)
    summary.update(task_summary(ocp, res.X[:, : model.nq]))
    if terminal_info is not None:
        summary["terminal_ingredients"] = terminal_info
    summary["plots"] = [str(p) for p in written]
    summary["files"] = [str(p) for p in artifacts.written]
    summary["write_errors"] = artifacts.failed
    if args.json:
        print(json_line(summary))
    else:
        err, err_rollout = summary["terminal_error"], summary["rollout_terminal_error"]
        ik = "; goal: the inverse-kinematics rest pose" if summary["ee_target"] is not None else ""
        with np.printoptions(precision=6, suppress=True, linewidth=100):
            rows = [
                ("OCP", f"{ocp.name} {eq}"),
                ("discretisation", describe_ocp(ocp)),
                ("model", model_description(model)),
                ("dynamics", res.dynamics),
                ("QP solver", options.qp_solver),
                ("status", f"{res.status} ({res.message})" if res.message else res.status),
                ("iterations", iterations_text(res, options.qp_solver)),
                ("objective", f"{res.objective:.10g}"),
                ("t_f", f"{res.t_final:.6g} s"),
                ("solve time", f"{1e3 * res.timings['total']:.1f} ms (solver only)"),
                ("x0", str(ocp.x0)),
                ("x_final", str(res.X[-1])),
                ("goal", str(ocp.x_goal)),
                ("|x_N - goal|", f"{err:.3e} (last node of the solution{ik})"),
                ("|rollout - goal|", f"{err_rollout:.3e} (inputs U simulated from x0)"),
                ("max constraint violation", f"{res.max_constraint_violation:.3e}"),
                *task_rows(summary),
            ]
            width = max(len(k) for k, _ in rows)
            for key, value in rows:
                print(f"{key.ljust(width)}  {value}")
        for path in artifacts.written:
            print(f"wrote {path}")
    delivered = artifacts.report()
    if not res.converged:
        _fail_line("solve", res)
        return cli.EXIT_FAILED
    return cli.EXIT_OK if delivered else cli.EXIT_FAILED
