"""``arm-sqp closed-loop``: one closed-loop NMPC scenario (RTI), its figures and animation.

The controller solves OCP (16) (RK4, N = 60, sampling time 0.1 s, two substeps) by real-time
iteration against a separately simulated plant; the scenarios are those of
:mod:`arm_sqp.closed_loop`.  The helpers below (QP option, summaries, table rows, figures,
Meshcat page and live viewer) are shared with :mod:`arm_sqp.commands.demo`.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ..closed_loop import SCENARIOS
from ..errors import InputError
from .solve import (
    _state,
    add_model_option,
    dynamics_of,
    integer,
    json_line,
    load_model,
    model_description,
    number,
)

if TYPE_CHECKING:
    from ..arm import Arm
    from ..closed_loop import ClosedLoopConfig, ClosedLoopResult
    from ..model import ArmModel

PLOT_FILES = ("closed_loop.png", "states_inputs.png")
"""Figures of ``--plot DIR``: both planes against the prediction; states and inputs."""
SCENARIO_TEXT = {
    "nominal": "exact model, exact state",
    "mismatch": "controller model with the report's parametric error",
    "noise": "measurement noise",
    "mismatch+noise": "parametric error and measurement noise",
}
WARM_START = {"shift": "shifted plan", "none": "previous plan as is"}
SCENARIO_HEADER = (
    "scenario",
    "converged",
    "time to converge [s]",
    "final error",
    "RTI median [ms]",
    "RTI p99 [ms]",
    "feedback median [ms]",
)
"""Columns of :func:`scenario_row` (the demo's summary table)."""


def _cli():
    from .. import cli

    return cli


# -- shared helpers -----------------------------------------------------------------------------
def add_qp_solver_option(parser: argparse.ArgumentParser) -> None:
    """``--qp-solver NAME`` (default osqp)."""
    from ..qp import available_backends

    parser.add_argument(
        "--qp-solver",
        default="osqp",
        metavar="NAME",
        help=f"QP backend (default osqp); available: {', '.join(available_backends())}",
    )


def check_qp_solver(name: str) -> str:
    """``name`` after checking the backend exists (one clear error before any solve)."""
    from ..qp import make_backend

    make_backend(name)
    return name


def display_arm(model: ArmModel) -> Arm:
    """The :class:`~arm_sqp.Arm` to draw in Meshcat: ``model`` itself, or for the closed-form
    model the packaged URDF of the same arm."""
    from ..arm import Arm

    return model if isinstance(model, Arm) else Arm.from_urdf()


def model_kind(model: ArmModel) -> str:
    """``"pinocchio"`` or ``"closed-form"``."""
    return "closed-form" if type(model).__name__ == "LagrangianArm" else "pinocchio"


def describe_controller(config: ClosedLoopConfig, model: ArmModel) -> str:
    """One line: OCP, integrator, grid, QP and the controller model's error."""
    cfg, rti = config, config.rti
    its = "1 QP (RTI)" if rti.sqp_iterations == 1 else f"{rti.sqp_iterations} SQP iterations"
    text = (
        f"OCP (16), RK4 x {cfg.substeps}, N = {cfg.N}, dt = {cfg.dt:g} s; {its} per sample, "
        f"QP {rti.qp_solver}, warm start {WARM_START[rti.shift]}"
    )
    if cfg.has_mismatch:
        if model_kind(model) == "closed-form":
            error = ", ".join(f"{k} = {v:g}" for k, v in cfg.mismatch.items())
        else:
            error = f"masses, inertias and armature x{cfg.mismatch_scale:g}"
        text += f"; model error: {error}"
    return text


def closed_loop_summary(res: ClosedLoopResult, model: ArmModel) -> dict:
    """``res.summary()`` plus the settings that produced it (the JSON of ``closed-loop``)."""
    cfg = res.config
    out = dict(res.summary())
    out.update(
        model=model_kind(model),
        arm=model.name,
        N=cfg.N,
        dt=cfg.dt,
        substeps=cfg.substeps,
        samples=cfg.samples,
        tol=cfg.tol,
        qp_solver=cfg.rti.qp_solver,
        sqp_iterations=cfg.rti.sqp_iterations,
        shift=cfg.rti.shift,
        x0=np.asarray(cfg.x0, float),
        x_goal=np.asarray(cfg.x_goal, float),
        x_final=res.X[-1],
    )
    return out


def scenario_row(res: ClosedLoopResult) -> list[str]:
    """Row of :data:`SCENARIO_HEADER` for one run."""
    s = res.summary()

    def ms(value) -> str:
        return "-" if value is None else f"{value:.2f}"

    t_conv = s["convergence_time_s"]
    return [
        res.config.scenario,
        "yes" if s["converged"] else "no",
        "-" if t_conv is None else f"{t_conv:.1f}",
        f"{s['final_error']:.2e}",
        ms(s["rti_ms"]["median"]),
        ms(s["rti_ms"]["p99"]),
        ms(s["feedback_ms"]["median"]),
    ]


def write_closed_loop_plots(
    res: ClosedLoopResult,
    model: ArmModel,
    directory: str | Path,
    names: tuple[str, str] = PLOT_FILES,
) -> list[Path]:
    """The planes figure and the states-and-inputs figure of one run, written into
    ``directory`` under ``names``."""
    from .. import plots

    directory = Path(directory)
    figures = (
        plots.plot_closed_loop(res, model),
        plots.plot_scenarios({res.config.scenario: res}, model),
    )
    return [plots.save(fig, directory / n) for fig, n in zip(figures, names, strict=True)]


def closed_loop_html(res: ClosedLoopResult, model: ArmModel, path: str | Path) -> Path:
    """Offline Meshcat page animating the true closed-loop trajectory, end-effector path drawn."""
    from .. import viewer

    arm = display_arm(model)
    Q = res.X[:, : arm.nq]
    return viewer.write_html(arm, res.times, Q, path, ee_path=arm.ee_frame)


def show_meshcat(
    res: ClosedLoopResult, model: ArmModel, *, wait: bool | None = None, out: TextIO | None = None
) -> str:
    """Play the closed loop in a live Meshcat viewer; returns its URL.

    Parameters
    ----------
    res : ClosedLoopResult
    model : ArmModel
    wait : bool, optional
        Keep the server until Enter or Ctrl-C.  Default: when stdin is a terminal.  Otherwise
        the server is kept while the animation plays once (``res.times[-1]`` [s]) and then
        ended, so that a script or CI job never hangs.
    out : file, optional
        Where the URL and prompts are printed (default stdout).
    """
    from .. import viewer

    out = sys.stdout if out is None else out
    if wait is None:
        wait = bool(getattr(sys.stdin, "isatty", lambda: False)())
    arm = display_arm(model)
    Q = res.X[:, : arm.nq]
    with viewer.ArmViewer(arm) as live:
        url = live.url
        print(f"meshcat viewer at {url}", file=out, flush=True)
        live.show_path(viewer.frame_positions(arm, Q, arm.ee_frame))
        live.animate(res.times, Q)
        if wait:
            with contextlib.suppress(EOFError, KeyboardInterrupt):
                input("press Enter (or Ctrl-C) to close the viewer ")
        else:
            time.sleep(float(res.times[-1] - res.times[0]))
    return url


# -- the command --------------------------------------------------------------------------------
def add_parser(subparsers) -> None:
    """Add ``closed-loop`` to the ``arm-sqp`` sub-parsers."""
    cli = _cli()
    p = subparsers.add_parser(
        "closed-loop",
        help="run one closed-loop NMPC scenario (real-time iteration) against a simulated plant",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Closed-loop NMPC by real-time iteration: OCP (16) with RK4, N = 60, sampling time\n"
            "0.1 s, two substeps, Q = 10 I, R = 0.1 I, P = 1e8 I, against a plant simulated\n"
            "with its own model (10 RK4 steps per sample).  The loop stops when the true state\n"
            "is within --tol of the goal or after --samples samples.\n\n"
            "Scenarios: nominal (exact model, exact state); mismatch (controller model with\n"
            "b1 = 180, b2 = 45 for the closed form, masses/inertias x0.9 for a URDF);\n"
            "noise (white Gaussian noise of standard deviation --noise-std on the measured\n"
            "state); mismatch+noise.\n\n"
            "Exit code: 0 when the loop converged, 1 when it did not, 2 for bad input."
        ),
        epilog=(
            "examples:\n"
            "  arm-sqp closed-loop --scenario mismatch --plot figures/\n"
            "  arm-sqp closed-loop --scenario noise --noise-std 1e-3 --seed 3 --json\n"
            "  arm-sqp closed-loop --scenario nominal --html nominal.html --meshcat"
        ),
    )
    p.add_argument(
        "--scenario", choices=SCENARIOS, default="nominal", help="which scenario (default nominal)"
    )
    loop = p.add_argument_group("loop")
    loop.add_argument("--samples", type=integer, metavar="K", help="samples at most (150)")
    loop.add_argument(
        "--tol", type=number, metavar="T", help="stop when ||x - x_goal|| < T (default 1e-3)"
    )
    loop.add_argument(
        "--noise-std",
        type=number,
        metavar="S",
        help="measurement noise standard deviation of the noise scenarios (default 1e-3)",
    )
    loop.add_argument("--seed", type=integer, metavar="S", help="noise seed (default 0)")
    ctrl = p.add_argument_group("controller")
    ctrl.add_argument("--N", type=integer, metavar="N", help="horizon in intervals (60)")
    ctrl.add_argument(
        "--dt", type=number, metavar="H", help="sampling time = interval length [s] (0.1)"
    )
    ctrl.add_argument(
        "--substeps", type=integer, metavar="K", help="RK4 steps per interval in the controller (2)"
    )
    ctrl.add_argument(
        "--sqp-iterations",
        type=integer,
        metavar="K",
        help="QPs per sample: 1 is pure RTI (default), more iterate toward the converged NMPC",
    )
    ctrl.add_argument(
        "--shift",
        choices=("shift", "none"),
        default="shift",
        help="warm start: shift the previous plan one interval (default) or reuse it as is",
    )
    add_qp_solver_option(ctrl)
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
    out = p.add_argument_group("output")
    out.add_argument(
        "--json", action="store_true", help="last line of stdout: one JSON object with the result"
    )
    out.add_argument(
        "--plot", metavar="DIR", help=f"write {' and '.join(PLOT_FILES)} into DIR (created)"
    )
    out.add_argument(
        "--html", metavar="FILE", help="write an offline Meshcat page of the closed-loop motion"
    )
    out.add_argument(
        "--meshcat",
        action="store_true",
        help="play the motion in a live Meshcat viewer (prints its URL; waits for Enter when "
        "stdin is a terminal, otherwise closes once the animation has played)",
    )
    p.set_defaults(func=run)


def _positive_int(value: int | None, option: str, default: int) -> int:
    if value is None:
        return default
    if value < 1:
        raise InputError(f"{option} must be a positive integer, got {value}")
    return value


def build_config(args: argparse.Namespace, model: ArmModel, report_arm: bool) -> ClosedLoopConfig:
    """The :class:`~arm_sqp.closed_loop.ClosedLoopConfig` that the options describe."""
    from ..closed_loop import ClosedLoopConfig
    from ..rti import RTIOptions

    kw: dict = {"scenario": args.scenario}
    kw["samples"] = _positive_int(args.samples, "--samples", 150)
    kw["N"] = _positive_int(args.N, "--N (horizon in intervals)", 60)
    kw["substeps"] = _positive_int(args.substeps, "--substeps", 2)
    sqp_iterations = _positive_int(args.sqp_iterations, "--sqp-iterations", 1)
    if args.dt is not None:
        if not args.dt > 0:
            raise InputError(f"--dt (sampling time) must be positive [s], got {args.dt:g}")
        kw["dt"] = args.dt
    if args.tol is not None:
        if not args.tol > 0:
            raise InputError(f"--tol must be positive, got {args.tol:g}")
        kw["tol"] = args.tol
    if args.noise_std is not None:
        if args.noise_std < 0:
            raise InputError(f"--noise-std must be >= 0, got {args.noise_std:g}")
        if "noise" not in args.scenario:
            raise InputError(
                f"--noise-std is used by the noise scenarios only (noise, mismatch+noise); "
                f"scenario {args.scenario} measures the exact state"
            )
        kw["noise_std"] = args.noise_std
    if args.seed is not None:
        kw["seed"] = args.seed
    x0, xg = _state(args, model, report_arm)
    kw.update(x0=tuple(float(v) for v in x0), x_goal=tuple(float(v) for v in xg))
    kw["dynamics"] = dynamics_of(args)
    rti = RTIOptions(
        sqp_iterations=sqp_iterations, shift=args.shift, qp_solver=check_qp_solver(args.qp_solver)
    )
    return ClosedLoopConfig(rti=rti, **kw)


def _text_report(res: ClosedLoopResult, model: ArmModel, summary: dict) -> str:
    cfg = res.config

    def ms(stats: dict) -> str:
        if stats["median"] is None:
            return "-"
        return f"median {stats['median']:.2f}, p99 {stats['p99']:.2f}, max {stats['max']:.2f} ms"

    status = (
        f"converged in {summary['convergence_time_s']:.1f} s ({res.steps} samples)"
        if res.converged
        else f"not converged after {res.steps} samples"
    )
    noise = f", noise std {cfg.noise_std:g}, seed {cfg.seed}" if cfg.has_noise else ""
    with np.printoptions(precision=6, suppress=True, linewidth=100):
        rows = [
            ("scenario", f"{cfg.scenario} ({SCENARIO_TEXT[cfg.scenario]}{noise})"),
            ("plant", model_description(model)),
            ("controller", describe_controller(cfg, model)),
            ("dynamics", res.dynamics),
            ("status", status),
            ("final error", f"{res.final_error:.3e} (tol {cfg.tol:g})"),
            ("x0", str(np.asarray(cfg.x0))),
            ("x_final", str(res.X[-1])),
            ("goal", str(res.x_goal)),
            ("RTI step", ms(summary["rti_ms"])),
            ("  preparation", ms(summary["prepare_ms"])),
            ("  feedback", ms(summary["feedback_ms"])),
            (
                "QP iterations",
                f"median {summary['qp_iterations']['median']}, "
                f"max {summary['qp_iterations']['max']} per sample",
            ),
            ("input bounds", f"max violation {summary['max_input_violation']:.3g}"),
            ("fallbacks", f"{summary['fallback_samples']} samples"),
            ("initial solve", summary["initial_solve"]),
        ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp closed-loop``; 0 if the loop converged, 1 if not (reason on stderr)."""
    from ..closed_loop import run_closed_loop

    cli = _cli()
    model, report_arm = load_model(args)
    config = build_config(args, model, report_arm)
    res = run_closed_loop(config, model)
    summary = closed_loop_summary(res, model)
    drawable = res.steps > 0
    if not drawable and (args.plot or args.html or args.meshcat):
        print(
            f"arm-sqp: closed-loop: x0 is within --tol {config.tol:g} of the goal, so the loop "
            "ran no sample: no figure, page or animation",
            file=sys.stderr,
        )
    written = write_closed_loop_plots(res, model, args.plot) if args.plot and drawable else []
    if args.html and drawable:
        written.append(closed_loop_html(res, model, args.html))
    summary["files"] = [str(p) for p in written]
    if not args.json:
        print(_text_report(res, model, summary))
        for path in written:
            print(f"wrote {path}")
    if args.meshcat and drawable:
        summary["meshcat_url"] = show_meshcat(
            res, model, out=sys.stderr if args.json else sys.stdout
        )
    if args.json:
        print(json_line(summary))
    if not res.converged:
        print(
            f"arm-sqp: closed-loop did not converge: ||x - x_goal|| = {res.final_error:.3e} "
            f">= tol {config.tol:g} after {res.steps} samples",
            file=sys.stderr,
        )
        return cli.EXIT_FAILED
    return cli.EXIT_OK
