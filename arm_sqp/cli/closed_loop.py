"""``arm-sqp closed-loop``: one closed-loop NMPC scenario (RTI), its figures and animation.

The controller solves OCP (16) (the report's Table III: RK4, N = 60 intervals of h = 0.05 s,
sampling time 0.1 s) by real-time iteration against a separately simulated plant; the scenarios
and stopping rules are those of :mod:`arm_sqp.mpc.closed_loop`.  The helpers below (QP option,
summaries, table rows, figures, Meshcat page and live viewer) are shared with
:mod:`arm_sqp.cli.demo`.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ..errors import InputError
from ..mpc.closed_loop import APPLY_MODES, CONVERGE_RULES, SCENARIOS, STOP_ON, ClosedLoopConfig
from ..mpc.rti import SHIFT_STRATEGIES
from .closed_loop_text import (
    SCENARIO_TEXT,
    closed_loop_summary,
    describe_controller,
    status_text,
    text_report,
)
from .solve import (
    _state,
    add_model_option,
    add_save_option,
    check_save,
    dynamics_of,
    integer,
    json_line,
    load_model,
    number,
)

if TYPE_CHECKING:
    from ..model.arm import Arm
    from ..model.base import ArmModel
    from ..mpc.closed_loop import ClosedLoopResult

PLOT_FILES = ("closed_loop.png", "states_inputs.png", "approach.png", "convergence.png")
"""Figures of ``--plot DIR``: planes against the prediction with the approach and the errors;
states and inputs; the approach to the goal per state; errors and RTI time per sample."""


def _cli():
    from . import args as cli

    return cli


# -- shared helpers -----------------------------------------------------------------------------
def add_qp_solver_option(parser: argparse.ArgumentParser) -> None:
    """``--qp-solver NAME`` (default and names from the backend registry)."""
    parser.add_argument("--qp-solver", **_cli().qp_solver_option())


def check_qp_solver(name: str) -> str:
    """``name`` after checking the backend exists (one clear error before any solve)."""
    from ..qp.backends import make_backend

    make_backend(name)
    return name


def display_arm(model: ArmModel) -> Arm:
    """The :class:`~arm_sqp.Arm` to draw in Meshcat: ``model`` itself, or for the closed-form
    model the packaged URDF of the same arm."""
    from ..model.arm import Arm

    return model if isinstance(model, Arm) else Arm.from_urdf()


def write_closed_loop_plots(
    res: ClosedLoopResult,
    model: ArmModel,
    directory: str | Path,
    names: tuple[str, ...] = PLOT_FILES,
    artifacts=None,
) -> list[Path]:
    """The four figures of :data:`PLOT_FILES` for one run, written into ``directory`` (each
    on its own through ``artifacts`` when given)."""
    from ..viz import plots
    from ..viz import plots_closed_loop as cl

    directory = Path(directory)
    runs = {res.config.scenario: res}
    figures = (
        cl.plot_closed_loop(res, model),
        cl.plot_scenarios(runs, model),
        cl.plot_approach(runs, model),
        cl.plot_convergence(runs, f"Closed-loop NMPC (RTI), {res.config.scenario}"),
    )
    pairs = zip(figures, names, strict=True)
    if artifacts is None:
        return [plots.save(fig, directory / n) for fig, n in pairs]
    return [p for fig, n in pairs for p in artifacts.figure("--plot", fig, directory / n)]


def closed_loop_html(res: ClosedLoopResult, model: ArmModel, path: str | Path) -> Path:
    """Offline Meshcat page animating the true closed-loop trajectory, end-effector path drawn."""
    from ..viz import viewer

    arm = display_arm(model)
    traj = res.trajectory()
    cfg = res.config
    title = f"{model.name}: closed-loop NMPC, scenario {cfg.scenario}"
    caption = (
        f"{SCENARIO_TEXT[cfg.scenario]}; {describe_controller(cfg, model)}; "
        f"{status_text(res)}. Green: end-effector path; magenta: end-effector goal."
    )
    return viewer.write_html(
        arm,
        traj.times,
        traj.X[:, : arm.nq],
        path,
        ee_path=arm.ee_frame,
        title=title,
        caption=caption,
        goal=np.asarray(res.x_goal)[: arm.nq],
    )


def show_meshcat(
    res: ClosedLoopResult,
    model: ArmModel,
    *,
    wait: bool | None = None,
    out: TextIO | None = None,
    host: str = "127.0.0.1",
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
    host : str
        Address the viewer's web page listens on (default 127.0.0.1: this machine only).
    """
    from ..viz import viewer

    out = sys.stdout if out is None else out
    if wait is None:
        wait = bool(getattr(sys.stdin, "isatty", lambda: False)())
    arm = display_arm(model)
    traj = res.trajectory()
    Q = traj.X[:, : arm.nq]
    with viewer.ArmViewer(arm, host=host) as live:
        url = live.url
        print(f"meshcat viewer at {url}", file=out, flush=True)
        live.show_path(viewer.frame_positions(arm, Q, arm.ee_frame))
        live.animate(traj.times, Q)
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
            "Closed-loop NMPC by real-time iteration, the report's Table III: OCP (16) with\n"
            "RK4, N = 60 intervals of h = 0.05 s (a 3 s horizon), Q = 10 I, R = 0.1 I,\n"
            "P = 1e8 I, sampling time 0.1 s (the plan's first two inputs applied, 0.05 s\n"
            "each), against a plant simulated with its own model (10 RK4 steps per interval).\n"
            "The loop stops when the true state has stayed within --tol of the goal for\n"
            "--stay-time (convergence time: the first sample of that stretch), or after\n"
            "--max-samples samples.  The earlier 6 s-horizon controller is\n"
            "--dt 0.1 --sample-time 0.1 --substeps 2 (--dt alone keeps the 0.1 s sample, which\n"
            "must be a whole multiple of it).\n\n"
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
    d = ClosedLoopConfig()  # the documented defaults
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
        help=f"converged when ||x - x_goal|| < T (default {d.tol:g})",
    )
    loop.add_argument(
        "--stop-on", choices=STOP_ON, default=d.stop_on,
        help="whose error the rule watches: the true plant state (default) or the measurement",
    )  # fmt: skip
    loop.add_argument(
        "--converge", choices=CONVERGE_RULES, default=d.converge,
        help="first: first sample within --tol; stay (default): within --tol for --stay-time",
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
        help="plan (default): the plan's first sample-time/dt inputs, each for dt; hold: the "
        "first input for the whole sample",
    )  # fmt: skip
    ctrl.add_argument(
        "--substeps",
        type=integer,
        metavar="K",
        help=f"RK4 steps per interval in the controller (default {d.substeps})",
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
    config: ClosedLoopConfig, model: ArmModel, verbose: bool, log: TextIO
) -> ClosedLoopResult:
    """:func:`~arm_sqp.mpc.closed_loop.run_closed_loop` with ``--verbose`` lines on ``log`` and,
    on a terminal, a progress line."""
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
        return run_closed_loop(config, model, on_sample=on_sample)
    finally:
        progress.done()


def check_host(host: str | None, meshcat: bool) -> str:
    """``--host`` as an IP address (default loopback); warns when it opens the page."""
    import ipaddress

    from ..viz.viewer_server import LOOPBACK

    if host is None:
        return LOOPBACK
    if not meshcat:
        raise InputError("--host is the address of the live viewer: give it with --meshcat")
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        raise InputError(
            f"--host {host!r} is not an IP address (e.g. 127.0.0.1, 0.0.0.0, 192.168.1.5)"
        ) from None
    if not address.is_loopback:
        print(
            f"arm-sqp: warning: the Meshcat page will listen on {address} "
            f"({'every interface' if address.is_unspecified else 'a network address'}): other "
            "machines that reach this one can open it; the scene control port stays on "
            "127.0.0.1",
            file=sys.stderr,
        )
    return str(address)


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
        sqp_iterations=sqp_iterations, shift=args.shift, qp_solver=check_qp_solver(args.qp_solver)
    )
    return ClosedLoopConfig(rti=rti, **kw)


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp closed-loop``; 0 if the loop converged, 1 if not (reason on stderr)."""
    from .. import trajectories
    from .outputs import Artifacts, check_dir, check_file, same_targets

    cli = _cli()
    host = check_host(args.host, args.meshcat)
    plot_dir = check_dir(args.plot, "--plot")
    html_path = check_file(args.html, "--html")
    save_path = check_save(args.save)
    same_targets(**{"--html": html_path, "--save": save_path})
    model, report_arm = load_model(args)
    config = build_config(args, model, report_arm)
    res = _run_with_progress(config, model, args.verbose, sys.stderr if args.json else sys.stdout)
    summary = closed_loop_summary(res, model)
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
        write_closed_loop_plots(res, model, plot_dir, artifacts=artifacts)
    if html_path is not None and drawable:
        artifacts.write("--html", html_path.name, closed_loop_html, res, model, html_path)
    if save_path is not None:
        traj = trajectories.from_closed_loop(res, model)
        artifacts.write("--save", save_path.name, trajectories.save, traj, save_path)
    summary["files"] = [str(p) for p in artifacts.written]
    summary["write_errors"] = artifacts.failed
    if not args.json:
        print(text_report(res, model, summary))
        for path in artifacts.written:
            print(f"wrote {path}")
    if args.meshcat and drawable:
        summary["meshcat_url"] = show_meshcat(
            res, model, out=sys.stderr if args.json else sys.stdout, host=host
        )
    if args.json:
        print(json_line(summary))
    delivered = artifacts.report()
    if not res.converged:
        print(
            f"arm-sqp: closed-loop did not converge: {status_text(res)}; true error "
            f"{res.final_error:.3e}, measured {res.final_measured_error:.3e}, tol {config.tol:g}",
            file=sys.stderr,
        )
        return cli.EXIT_FAILED
    return cli.EXIT_OK if delivered else cli.EXIT_FAILED
