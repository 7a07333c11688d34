"""``arm-sqp closed-loop``: one closed-loop NMPC scenario (RTI), its figures and animation.

The controller solves OCP (16) (the report's Table III: RK4, N = 60 intervals of h = 0.05 s,
sampling time 0.1 s) by real-time iteration against a separately simulated plant; the scenarios
and stopping rules are those of :mod:`arm_sqp.mpc.closed_loop`.  The helpers below (QP option,
summaries, table rows, figures, Meshcat page and live viewer) are in
:mod:`.closed_loop_config`, :mod:`.closed_loop_outputs` and :mod:`.closed_loop_text`, shared
with :mod:`arm_sqp.cli.demo`.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
import time
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ..mpc.closed_loop import (
    APPLY_MODES,
    CONTROLLER_INTEGRATOR,
    CONVERGE_RULES,
    SCENARIOS,
    STOP_ON,
    ClosedLoopConfig,
)
from ..mpc.qp_mode import QP_MODES
from ..mpc.rti import SHIFT_STRATEGIES
from . import args as cli_args
from .closed_loop_config import (
    EE_REFUSED,
    _task_summary,
    add_qp_solver_option,
    build_config,
    task_controller,
)
from .closed_loop_outputs import (
    PLOT_FILES,
    check_host,
    closed_loop_html,
    show_meshcat,
    write_closed_loop_plots,
)
from .closed_loop_text import (
    EE_PROBLEM,
    closed_loop_summary,
    offset_text,
    status_text,
    text_report,
)
from .ee_task import (
    add_task_options,
    refuse_with_ee_goal,
    task_of,
    task_rows,
)
from .estimator_options import add_estimator_options
from .plant_options import add_plant_options
from .report import json_line, number_text
from .solve_options import (
    add_model_option,
    add_save_option,
    check_save,
    integer,
    load_model,
    number,
)
from .terminal_options import add_terminal_options, check_terminal_options, terminal_controller

if TYPE_CHECKING:
    from ..model.base import ArmModel
    from ..mpc.closed_loop import ClosedLoopResult


STOP_ON_HELP = {"true": "the true plant state", "measured": "the measurement"}
"""What each ``--stop-on`` choice (:data:`arm_sqp.mpc.closed_loop.STOP_ON`) watches."""
CONVERGE_HELP = {
    "first": "at the first sample within --tol of the goal",
    "stay": "once within --tol of the goal for --stay-time",
}
"""When each ``--converge`` rule (:data:`arm_sqp.mpc.closed_loop.CONVERGE_RULES`) stops."""
APPLY_HELP = {
    "plan": "the plan's first sample-time/dt inputs, each for dt",
    "hold": "the first input for the whole sample",
}
"""What each ``--apply`` mode (:data:`arm_sqp.mpc.closed_loop.APPLY_MODES`) sends the plant."""


def _choices_help(texts: dict[str, str], default: str) -> str:
    return "; ".join(f"{k}: {v}" for k, v in texts.items()) + f" (default {default})"


def table_iii(d: ClosedLoopConfig) -> str:
    """The description's first paragraph: the controller and the loop of ``d`` (the
    defaults are the report's Table III), wrapped for ``--help``."""
    m = round(d.sample_time / d.h)
    apply = APPLY_HELP[d.apply].replace("sample-time/dt", str(m)).replace("dt", f"{d.h:g} s")
    text = (
        "Closed-loop NMPC by real-time iteration, the report's Table III: OCP (16) with "
        f"{CONTROLLER_INTEGRATOR.upper()}, N = {d.N} intervals of h = {d.h:g} s (a "
        f"{d.N * d.h:g} s horizon), Q = {number_text(d.Q)} I, R = {number_text(d.R)} I, "
        f"P = {number_text(d.P)} I, "
        f"sampling time {d.sample_time:g} s (--apply {d.apply}: {apply}), against a plant "
        f"simulated with its own model ({d.plant_substeps} {d.plant_method.upper()} steps per "
        f"interval).  The loop stops {CONVERGE_HELP[d.converge]} ({STOP_ON_HELP[d.stop_on]}'s "
        "error; convergence time: the first sample of that stretch), or after --max-samples "
        "samples.  The earlier 6 s-horizon controller is --dt 0.1 --sample-time 0.1 "
        "--substeps 2 (--dt alone keeps the 0.1 s sample, which must be a whole multiple of it)."
    )
    # no line break inside "N = 60", "0.05 s", "10 I": those spaces wrap as one word
    text = re.sub(r" = |(?<=\d) (?=s\b|I\b|s-)", lambda m: m[0].replace(" ", "\0"), text)
    return textwrap.fill(text, 86, break_on_hyphens=False).replace("\0", " ")


# -- the command --------------------------------------------------------------------------------
def add_parser(subparsers) -> None:
    """Add ``closed-loop`` to the ``arm-sqp`` sub-parsers."""
    cli = cli_args
    d = ClosedLoopConfig()  # the documented defaults
    p = subparsers.add_parser(
        "closed-loop",
        help="run one closed-loop NMPC scenario (real-time iteration) against a simulated plant",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            f"{table_iii(d)}\n\n"
            "End-effector task: --ee-goal X,Y,Z makes the controller's OCP ee_goal_ocp on the\n"
            "same grid (its goal state the inverse-kinematics rest pose), and the stopping rule\n"
            "watches the end effector's distance to the target with its speed instead of the\n"
            "state error.  --obstacle and --floor constrain the end effector at every node.\n\n"
            "Scenarios: nominal (exact model, exact state); mismatch (controller model with\n"
            "b1 = 180, b2 = 45 for the closed form, masses/inertias x0.9 for a URDF);\n"
            "noise (white Gaussian noise of standard deviation --noise-std on the measured\n"
            "state); mismatch+noise.\n\n"
            "Exit code: 0 when the loop converged, 1 when it did not (or the controller\n"
            "failed), 2 for bad input."
        ),
        epilog=(
            "examples:\n"
            "  arm-sqp closed-loop --scenario mismatch --plot figures/\n"
            "  arm-sqp closed-loop --scenario noise --noise-std 1e-3 --seed 3 --json\n"
            "  arm-sqp closed-loop --dt 0.1 --sample-time 0.1 --substeps 2   # 6 s horizon\n"
            "  arm-sqp closed-loop --scenario nominal --html nominal.html --meshcat"
        ),
    )
    p.add_argument(
        "--scenario", choices=SCENARIOS, default=d.scenario,
        help=f"which scenario (default {d.scenario})",
    )  # fmt: skip
    loop = p.add_argument_group("loop")
    loop.add_argument(
        "--max-samples", dest="samples", type=integer, metavar="K",
        help=f"samples at most (default {d.max_samples})",
    )  # fmt: skip
    loop.add_argument(
        "--tol",
        type=number,
        metavar="T",
        help="converged when ||x - x_goal|| < T, with --ee-goal when the end effector's "
        "distance to the target and speed, sqrt(|p - p_target|^2 + |dp/dt|^2), is "
        f"(default {d.tol:g})",
    )
    loop.add_argument(
        "--stop-on", choices=STOP_ON, default=d.stop_on,
        help="whose error the rule watches: " + _choices_help(STOP_ON_HELP, d.stop_on),
    )  # fmt: skip
    loop.add_argument(
        "--converge", choices=CONVERGE_RULES, default=d.converge,
        help="when the loop stops: " + _choices_help(CONVERGE_HELP, d.converge),
    )  # fmt: skip
    loop.add_argument(
        "--stay-time",
        type=number,
        metavar="S",
        help=f"[s] of --converge stay (default {d.stay_time:g})",
    )
    loop.add_argument(
        "--noise-std",
        type=number,
        metavar="S",
        help="measurement noise standard deviation of the noise scenarios "
        f"(default {d.noise_std:g})",
    )
    loop.add_argument("--seed", type=integer, metavar="S", help=f"noise seed (default {d.seed})")
    ctrl = p.add_argument_group("controller")
    add_terminal_options(ctrl)
    ctrl.add_argument(
        "--N", type=integer, metavar="N", help=f"horizon in intervals (default {d.N})"
    )
    ctrl.add_argument(
        "--dt", type=number, metavar="H", help=f"controller interval h [s] (default {d.h:g})"
    )
    ctrl.add_argument(
        "--sample-time", type=number, metavar="T",
        help=f"sampling time [s], a whole multiple of --dt (default {d.sample_time:g})",
    )  # fmt: skip
    ctrl.add_argument(
        "--apply", choices=APPLY_MODES, default=d.apply,
        help="what the plant gets: " + _choices_help(APPLY_HELP, d.apply),
    )  # fmt: skip
    ctrl.add_argument(
        "--substeps",
        type=integer,
        metavar="K",
        help=f"{CONTROLLER_INTEGRATOR.upper()} steps per interval in the controller "
        f"(default {d.substeps})",
    )
    ctrl.add_argument(
        "--sqp-iterations",
        type=integer,
        metavar="K",
        help=f"QPs per sample (default {d.rti.sqp_iterations}): 1 is pure RTI, more iterate "
        "toward the converged NMPC",
    )
    ctrl.add_argument(
        "--shift",
        choices=SHIFT_STRATEGIES,
        default=d.rti.shift,
        help="warm start: shift the previous plan by one sample or reuse it as is (none); "
        f"default {d.rti.shift}",
    )
    add_qp_solver_option(ctrl)
    ctrl.add_argument(
        "--qp-mode",
        choices=QP_MODES,
        default=d.rti.qp_mode,
        help="polish: the warm start's active set is polished first (Riccati; the feedback is "
        "mostly one back-substitution), the --qp-solver's own solver runs where that fails; "
        "backend: the --qp-solver backend (OSQP's ADMM) solves every QP itself, warm-started, "
        f"with no polish, as specified ('OSQP in RTI style'); default {d.rti.qp_mode}",
    )
    add_estimator_options(p)
    add_task_options(p, "then they constrain the controller's OCP (16)")
    task = p.add_argument_group("start and goal")
    start = task.add_mutually_exclusive_group()
    cli.add_vector_argument(start, "--q0", help="start joint positions at rest [rad or m]")
    cli.add_vector_argument(start, "--x0", help="start state [q, dq]")
    goal = task.add_mutually_exclusive_group()
    cli.add_vector_argument(goal, "--qgoal", help="goal joint positions at rest [rad or m]")
    cli.add_vector_argument(goal, "--goal", help="goal state [q, dq]")
    arm = p.add_argument_group("arm")
    cli._add_arm_options(arm)
    add_model_option(arm)
    add_plant_options(p)
    out = p.add_argument_group("output")
    out.add_argument(
        "--json", action="store_true", help="last line of stdout: one JSON object with the result"
    )
    out.add_argument(
        "--verbose",
        action="store_true",
        help="print one line per sample: time, true error, RTI time, QP iterations, fallback "
        "(on stderr with --json)",
    )
    out.add_argument(
        "--plot", metavar="DIR", help=f"write {' and '.join(PLOT_FILES)} into DIR (created)"
    )
    out.add_argument(
        "--html", metavar="FILE", help="write an offline Meshcat page of the closed-loop motion"
    )
    add_save_option(out, "the true and measured states, inputs and per-sample timings")
    out.add_argument(
        "--meshcat",
        action="store_true",
        help="play the motion in a live Meshcat viewer (prints its URL; waits for Enter when "
        "stdin is a terminal, otherwise closes once the animation has played)",
    )
    out.add_argument(
        "--host",
        metavar="ADDR",
        help="address the --meshcat page listens on (default 127.0.0.1, this machine only); "
        "0.0.0.0 or a LAN address lets other machines see it (a warning is printed)",
    )
    p.set_defaults(func=run)


def _run_with_progress(
    config: ClosedLoopConfig, model: ArmModel, verbose: bool, log: TextIO, controller=None
) -> ClosedLoopResult:
    """:func:`~arm_sqp.mpc.closed_loop.run_closed_loop` (with ``controller`` when given) with
    ``--verbose`` lines on ``log`` and, on a terminal, a progress line."""
    from ..mpc.closed_loop import run_closed_loop
    from .progress import Progress

    progress = Progress()
    goal = np.asarray(config.x_goal, float)
    t0 = time.perf_counter()
    if verbose:
        print(
            "initial solve (SQP to convergence from the first measurement), then one line per "
            "sample:",
            file=log,
            flush=True,
        )
    progress.update("closed-loop: initial solve ...")

    def on_sample(k: int, fb, x) -> None:
        err = float(np.linalg.norm(x - goal))
        t = (k + 1) * config.sample_time
        if verbose:
            flag = f"  fallback: {fb.fallback}" if fb.fallback else ""
            print(
                f"sample {k + 1:4d}  t = {t:6.2f} s  ||x - x_goal|| = {err:.3e}  feedback "
                f"{1e3 * fb.feedback_s:6.2f} ms  QP iterations {fb.qp_iterations}{flag}",
                file=log,
                flush=True,
            )
        progress.update(
            f"closed-loop: sample {k + 1}/{config.max_samples}, t = {t:.1f} s, "
            f"||x - x_goal|| = {err:.2e}, {time.perf_counter() - t0:.0f} s"
        )

    try:
        return run_closed_loop(config, model, on_sample=on_sample, controller=controller)
    finally:
        progress.done()


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp closed-loop``; 0 if the loop converged, 1 if not (reason on stderr)."""
    from .. import trajectories
    from .outputs import Artifacts, check_dir, check_file, same_targets

    cli = cli_args
    host = check_host(args.host, args.meshcat)
    plot_dir = check_dir(args.plot, "--plot")
    html_path = check_file(args.html, "--html")
    save_path = check_save(args.save)
    same_targets(**{"--html": html_path, "--save": save_path})
    check_terminal_options(args)
    model, report_arm = load_model(args)
    task = task_of(args)
    if task.target is not None:
        refuse_with_ee_goal(args, EE_REFUSED)
    config = build_config(args, model, report_arm)
    controller, geometry, terminal_info = None, None, None
    if task.target is not None or task.constrained:
        from ..viz.task_geometry import TaskGeometry

        controller, config = task_controller(config, model, task)
        geometry = TaskGeometry.from_ocp(controller.ocp)
    if args.terminal == "lqr":
        controller, terminal_info = terminal_controller(args, config, model, controller)
    log = sys.stderr if args.json else sys.stdout
    res = _run_with_progress(config, model, args.verbose, log, controller)
    summary = closed_loop_summary(res, model)
    if terminal_info is not None:
        summary["terminal_ingredients"] = terminal_info
    if controller is not None:
        summary.update(_task_summary(res, controller.ocp, model.nq))
    drawable = res.samples_run > 0
    if not drawable and (args.plot or args.html or args.meshcat):
        why = (
            "the initial solve failed"
            if res.status == "initial_solve_failed"
            else f"x0 is within --tol {config.tol:g} of the goal"
        )
        print(
            f"arm-sqp: closed-loop: {why}, so the loop ran no sample: no figure, page or animation",
            file=sys.stderr,
        )
    artifacts = Artifacts()
    if plot_dir is not None and drawable:
        write_closed_loop_plots(res, model, plot_dir, artifacts=artifacts, geometry=geometry)
    if html_path is not None and drawable:
        artifacts.write("--html", html_path.name, closed_loop_html, res, model, html_path, geometry)
    if save_path is not None:
        traj = trajectories.from_closed_loop(res, model)
        artifacts.write("--save", save_path.name, trajectories.save, traj, save_path)
    summary["files"] = [str(p) for p in artifacts.written]
    summary["write_errors"] = artifacts.failed
    if not args.json:
        problem = EE_PROBLEM if task.target is not None else "OCP (16)"
        print(text_report(res, model, summary, problem, task_rows(summary)))
        for path in artifacts.written:
            print(f"wrote {path}")
    if args.meshcat and drawable:
        summary["meshcat_url"] = show_meshcat(
            res, model, out=sys.stderr if args.json else sys.stdout, host=host, geometry=geometry
        )
    if args.json:
        print(json_line(summary))
    delivered = artifacts.report()
    if not res.converged:
        offset = f"; {offset_text(res, model, short=True)}" if res.off_target else ""
        print(
            f"arm-sqp: closed-loop did not converge: {status_text(res)}; true error "
            f"{res.final_error:.3e}, measured {res.final_measured_error:.3e}, tol {config.tol:g}"
            f"{offset}",
            file=sys.stderr,
        )
        return cli.EXIT_FAILED
    return cli.EXIT_OK if delivered else cli.EXIT_FAILED
