"""``arm-sqp solve``: solve one of the report's open-loop OCPs by SQP, print, plot.

The helpers below (model loading, solver options, tables, JSON) are shared with
:mod:`arm_sqp.cli.compare`.  The CLI helpers of :mod:`arm_sqp.cli` are imported inside
the functions: ``cli`` imports this module to register it.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..dynamics.integrators import INTEGRATORS
from ..errors import InputError
from ..ocp.presets import OCP_NAMES
from ..ocp.problem import REPORT_GOAL, REPORT_X0

REPORT_TF = 3.0
"""Final time [s] of the report's fixed-time problems (12) and (16)."""
REPORT_EQUATION = {
    "terminal-constraint": "(12)",
    "terminal-penalty": "(16)",
    "min-time": "(20)",
    "energy-time": "(22)",
}
"""Equation number of each OCP in the report."""
FREE_TIME = ("min-time", "energy-time")
GOAL_STEP = 0.5
"""Default goal offset of each joint from the start for arms other than the report's [rad/m]."""
PLOT_FILES = ("states_inputs.png", "joint_plane.png", "ee_plane.png")


def _cli():
    from . import args as cli

    return cli


# -- argument types ---------------------------------------------------------------------------
def number(text: str) -> float:
    """argparse type: a finite number or expression such as ``pi/2`` or ``1e-3``."""
    try:
        return _cli().parse_number(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def integer(text: str) -> int:
    """argparse type: an integer (its range is checked by the command, with a message)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


# -- shared options ---------------------------------------------------------------------------
def add_model_option(parser: argparse.ArgumentParser) -> None:
    """``--model compiled|pinocchio|closed-form``."""
    parser.add_argument(
        "--model",
        choices=("compiled", "pinocchio", "closed-form"),
        default="compiled",
        help="dynamics: the URDF's model as generated C (default; needs a C compiler, else "
        "Pinocchio with a warning), Pinocchio called from Python, or the report's eq. 8 in "
        "closed form with unrounded parameters (LagrangianArm.exact(), two-link arm only)",
    )


def dynamics_of(args: argparse.Namespace) -> str:
    """``OCP.dynamics`` for the ``--model`` option: ``compiled`` or ``interpreted``."""
    return "compiled" if args.model == "compiled" else "interpreted"


def add_solver_options(parser: argparse.ArgumentParser) -> None:
    """``--qp-solver``, ``--max-iter``, ``--tol``."""
    from ..sqp.options import HESSIANS, SQPOptions

    defaults = SQPOptions()
    group = parser.add_argument_group("SQP solver")
    group.add_argument("--qp-solver", **_cli().qp_solver_option())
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
    return _cli()._load_arm(args), not custom


def model_description(model) -> str:
    kind = "closed form" if type(model).__name__ == "LagrangianArm" else "pinocchio"
    return f"{model.name} ({kind}, {model.nq} joints)"


# -- output helpers ---------------------------------------------------------------------------
def jsonable(value):
    """numpy scalars and arrays -> Python; non-finite floats -> None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return _cli()._jsonable(value)


def json_line(obj: dict) -> str:
    """One line of strict JSON (no NaN or infinity)."""
    return json.dumps(jsonable(obj), allow_nan=False)


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain text table: the first column left-aligned, the others right-aligned."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]

    def line(row) -> str:
        cells = [
            str(c).ljust(w) if i == 0 else str(c).rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(r) for r in rows)])


def result_row(label: str, res, x_goal: np.ndarray) -> list[str]:
    """Table row: label, status, iterations, objective, t_f [s], terminal error, solve [ms]."""
    err = float(np.linalg.norm(res.X[-1] - x_goal))
    return [
        label,
        res.status,
        str(res.iterations),
        f"{res.objective:.8g}",
        f"{res.t_final:.4f}",
        f"{err:.2e}",
        f"{1e3 * res.timings['total']:.1f}",
    ]


RESULT_HEADER = ("run", "status", "iter", "objective", "t_f [s]", "|x_N - x_g|", "solve [ms]")


def _fail_line(what: str, res) -> None:
    print(f"arm-sqp: {what} did not converge: {res.status}: {res.message}", file=sys.stderr)


# -- the command ------------------------------------------------------------------------------
def add_parser(subparsers) -> None:
    """Add ``solve`` to the ``arm-sqp`` sub-parsers."""
    cli = _cli()
    p = subparsers.add_parser(
        "solve",
        help="solve one of the report's open-loop OCPs by SQP",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Solve an open-loop optimal control problem of the report by SQP and print how it\n"
            "ended.  OCPs: terminal-constraint (12), terminal-penalty (16), min-time (20),\n"
            "energy-time (22); every default is the report's value.\n\n"
            "Start and goal: --q0/--qgoal are joint positions at rest (zero velocities),\n"
            "--x0/--goal full states [q, dq].  Defaults for the report's two-link arm:\n"
            "x0 = (-5, -4, 0, 0), goal = (pi/2, 0, 0, 0).  For other arms: q0 = the neutral\n"
            "configuration clipped into the joint limits, and the goal moves every joint by\n"
            f"min({GOAL_STEP}, range/4) [rad or m] from q0 toward the middle of its range.\n\n"
            "Time grid of (12)/(16): --dt H and --N N set h and N; with only --dt,\n"
            f"N = round({REPORT_TF:g} / H); with only --N, h = {REPORT_TF:g} s / N (t_f stays "
            f"{REPORT_TF:g} s).\n"
            "The free-time problems (20)/(22) use --N (default 100) and --tf-min/max/guess.\n\n"
            "Exit code: 0 when the SQP converged, 1 when it ran but did not, 2 for bad input."
        ),
        epilog=(
            "examples:\n"
            "  arm-sqp solve --ocp terminal-penalty --integrator heun --dt 0.1 --json\n"
            "  arm-sqp solve --ocp min-time --qp-solver piqp --plot figures/\n"
            "  arm-sqp solve --ocp terminal-penalty --q0 -pi/2,0 --qgoal pi/2,0 --umax 800"
        ),
    )
    p.add_argument("--ocp", required=True, choices=OCP_NAMES, help="which problem (required)")
    grid = p.add_argument_group("discretisation")
    grid.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        help="integrator (default rk4 for (12)/(16), heun for (20)/(22))",
    )
    grid.add_argument(
        "--dt", type=number, metavar="H", help="interval length [s] of (12)/(16) (default 0.05)"
    )
    grid.add_argument(
        "--N", type=integer, metavar="N", help="shooting intervals (default 60, or 100 free-time)"
    )
    grid.add_argument(
        "--substeps", type=integer, metavar="K", help="integrator steps per interval (default 1)"
    )
    grid.add_argument("--tf-min", type=number, metavar="T", help="free t_f lower bound [s] (0.1)")
    grid.add_argument("--tf-max", type=number, metavar="T", help="free t_f upper bound [s] (10)")
    grid.add_argument(
        "--tf-guess", type=number, metavar="T", help="initial guess of a free t_f [s] (3)"
    )
    task = p.add_argument_group("start and goal")
    start = task.add_mutually_exclusive_group()
    cli.add_vector_argument(start, "--q0", help="start joint positions at rest [rad or m]")
    cli.add_vector_argument(start, "--x0", help="start state [q, dq]")
    goal = task.add_mutually_exclusive_group()
    cli.add_vector_argument(goal, "--qgoal", help="goal joint positions at rest [rad or m]")
    cli.add_vector_argument(goal, "--goal", help="goal state [q, dq]")
    bw = p.add_argument_group("bounds and weights")
    cli.add_vector_argument(
        bw, "--umax", help="|tau| bound [Nm]: one value or one per joint (default: URDF effort)"
    )
    cli.add_vector_argument(
        bw, "--vmax", help="|dq| bound [rad/s]: one value or one per joint (default: URDF)"
    )
    cli.add_vector_argument(
        bw, "--Q", help="stage state weight: scalar or diagonal (10 for (12)/(16), else 0)"
    )
    cli.add_vector_argument(
        bw, "--R", help="stage input weight: scalar or diagonal (0.1 for (12)/(16), 0 (20), 1 (22))"
    )
    cli.add_vector_argument(
        bw, "--P", help="terminal weight: scalar or diagonal (1e8 for (16), else 0)"
    )
    bw.add_argument(
        "--wT",
        type=number,
        metavar="W",
        help="weight of t_f [1/s] (1 for (20), 1e6 for (22), else 0)",
    )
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
    add_save_option(out, "the nodes X, inputs U and the input rollout")
    out.add_argument("--verbose", action="store_true", help="print the per-iteration SQP log")
    p.set_defaults(func=run)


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
    """The report's x0 and goal for its arm; otherwise neutral q0 and a nearby goal at rest."""
    if report_arm:
        return REPORT_X0.copy(), REPORT_GOAL.copy()
    lo, hi = np.asarray(model.position_lower), np.asarray(model.position_upper)
    pin_model = getattr(model, "model", None)
    if pin_model is not None and hasattr(pin_model, "njoints"):
        import pinocchio as pin

        q0 = np.array(pin.neutral(pin_model), dtype=float)
    else:
        q0 = np.zeros(model.nq)
    q0 = np.clip(q0, lo, hi)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    span = np.where(bounded, hi - lo, np.inf)
    step = np.minimum(GOAL_STEP, 0.25 * span)
    mid = np.where(bounded, 0.5 * (np.where(bounded, lo, 0.0) + np.where(bounded, hi, 0.0)), np.inf)
    direction = np.where(mid >= q0, 1.0, -1.0)
    qg = np.clip(q0 + direction * step, lo, hi)
    zeros = np.zeros(model.nq)
    return np.concatenate([q0, zeros]), np.concatenate([qg, zeros])


def _state(args, model, report_arm: bool) -> tuple[np.ndarray, np.ndarray]:
    cli = _cli()
    x0, xg = default_start_goal(model, report_arm)
    nq, nx = model.nq, model.nx
    names = list(model.joint_names)
    if args.q0 is not None:
        x0 = np.concatenate([cli._check_length(args.q0, names, "--q0"), np.zeros(nq)])
    if args.qgoal is not None:
        xg = np.concatenate([cli._check_length(args.qgoal, names, "--qgoal"), np.zeros(nq)])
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


def build_ocp(args: argparse.Namespace, model, report_arm: bool):
    """The :class:`~arm_sqp.ocp.OCP` that ``solve``'s options describe."""
    from ..ocp.presets import make_ocp

    name = args.ocp
    free = name in FREE_TIME
    kw: dict = {}
    if args.integrator is not None:
        kw["integrator"] = args.integrator
    if args.substeps is not None:
        if args.substeps < 1:
            raise InputError(f"--substeps must be a positive integer, got {args.substeps}")
        kw["substeps"] = args.substeps
    if args.N is not None and args.N < 1:
        raise InputError(f"--N (number of intervals) must be a positive integer, got {args.N}")
    if args.dt is not None and not args.dt > 0:
        raise InputError(f"--dt (interval length) must be positive [s], got {args.dt:g}")
    tf_args = {"--tf-min": args.tf_min, "--tf-max": args.tf_max, "--tf-guess": args.tf_guess}
    if free:
        if args.dt is not None:
            raise InputError(
                f"OCP {name} has a free final time, so h = t_f / N is not fixed: drop --dt "
                "and use --N and --tf-min/--tf-max/--tf-guess"
            )
        if args.N is not None:
            kw["N"] = args.N
        lo = 0.1 if args.tf_min is None else args.tf_min
        hi = 10.0 if args.tf_max is None else args.tf_max
        if not 0 < lo <= hi:
            raise InputError(f"need 0 < --tf-min <= --tf-max [s], got {lo:g} and {hi:g}")
        guess = min(max(REPORT_TF, lo), hi) if args.tf_guess is None else args.tf_guess
        if not lo <= guess <= hi:
            raise InputError(f"--tf-guess {guess:g} s lies outside [{lo:g}, {hi:g}] s")
        kw.update(tf_bounds=(lo, hi), tf_guess=guess)
    else:
        given = [k for k, v in tf_args.items() if v is not None]
        if given:
            raise InputError(
                f"{', '.join(given)}: only for the free-time OCPs {' and '.join(FREE_TIME)}; "
                f"{name} has t_f = N * dt (use --dt and --N)"
            )
        if args.dt is not None:
            n = args.N if args.N is not None else round(REPORT_TF / args.dt)
            if n < 1:
                raise InputError(
                    f"--dt {args.dt:g} s is longer than the {REPORT_TF:g} s horizon; give --N too"
                )
            kw.update(h=args.dt, N=n)
        elif args.N is not None:
            kw.update(N=args.N, h=REPORT_TF / args.N)
    x0, xg = _state(args, model, report_arm)
    kw.update(x0=x0, x_goal=xg)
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
    for key in ("Q", "R", "P"):
        value = _weight(getattr(args, key))
        if value is not None:
            kw[key] = value
    if args.wT is not None:
        kw["w_T"] = args.wT
    return make_ocp(name, model, dynamics=dynamics_of(args), **kw)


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
    title = f"OCP {REPORT_EQUATION.get(ocp.name, '')} {ocp.name}: {describe_ocp(ocp)}"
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


def write_plots(
    ocp, res, directory: str | Path, title: str, artifacts=None, option: str = "--plot"
) -> list[Path]:
    """The three figures of one solve, written into ``directory``.

    With an :class:`~arm_sqp.cli.outputs.Artifacts`, each figure is written on its own
    (a failure is recorded there under ``option`` and the others are still written).
    """
    from ..dynamics.integrators import INTEGRATOR_LABELS
    from ..viz import plots

    directory = Path(directory)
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
        plots.plot_ee_plane(runs, ocp.model, "auto", goal=ocp.x_goal, title=title),
    )
    pairs = zip(figures, PLOT_FILES, strict=True)
    if artifacts is None:
        return [plots.save(fig, directory / name) for fig, name in pairs]
    return [p for fig, name in pairs for p in artifacts.figure(option, fig, directory / name)]


def run(args: argparse.Namespace) -> int:
    """Run ``arm-sqp solve``; 0 if the SQP converged, 1 if not (reason on stderr)."""
    from .. import trajectories
    from ..sqp.solver import SQPSolver
    from .outputs import Artifacts, check_dir, same_targets
    from .progress import Progress

    cli = _cli()
    plot_dir = check_dir(args.plot, "--plot")
    save_path = check_save(args.save)
    same_targets(**{"--save": save_path})
    options = solver_options(args)
    model, report_arm = load_model(args)
    ocp = build_ocp(args, model, report_arm)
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
    if save_path is not None:
        traj = trajectories.from_solve(ocp, res, {"qp_solver": options.qp_solver})
        artifacts.write("--save", save_path.name, trajectories.save, traj, save_path)
    summary = ocp_summary(ocp, res, options.qp_solver)
    summary["plots"] = [str(p) for p in written]
    summary["files"] = [str(p) for p in artifacts.written]
    summary["write_errors"] = artifacts.failed
    if args.json:
        print(json_line(summary))
    else:
        err, err_rollout = summary["terminal_error"], summary["rollout_terminal_error"]
        with np.printoptions(precision=6, suppress=True, linewidth=100):
            rows = [
                ("OCP", f"{ocp.name} {eq}"),
                ("discretisation", describe_ocp(ocp)),
                ("model", model_description(model)),
                ("dynamics", res.dynamics),
                ("QP solver", options.qp_solver),
                ("status", f"{res.status} ({res.message})" if res.message else res.status),
                ("iterations", f"{res.iterations} SQP, {res.qp_iterations} QP"),
                ("objective", f"{res.objective:.10g}"),
                ("t_f", f"{res.t_final:.6g} s"),
                ("solve time", f"{1e3 * res.timings['total']:.1f} ms (solver only)"),
                ("x0", str(ocp.x0)),
                ("x_final", str(res.X[-1])),
                ("goal", str(ocp.x_goal)),
                ("|x_N - goal|", f"{err:.3e} (last node of the solution)"),
                ("|rollout - goal|", f"{err_rollout:.3e} (inputs U simulated from x0)"),
                ("max constraint violation", f"{res.max_constraint_violation:.3e}"),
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
