"""The ``arm-sqp`` command line.

Each command is one pair of functions, registered in :data:`COMMANDS`:

* ``_add_<cmd>_parser(subparsers)`` adds the sub-parser and its options, and sets
  ``func=_cmd_<cmd>`` on it;
* ``_cmd_<cmd>(args) -> int`` runs the command and returns the exit code (0 success, 1 ran but
  did not succeed, e.g. a solver that did not converge).

Adding a command means writing the pair and appending ``_add_<cmd>_parser`` to
:data:`COMMANDS`.  Vector options (``--q 0.3,-pi/2``) should be declared with
:func:`add_vector_argument` so that values starting with ``-`` are not taken for options.

Errors: every :class:`arm_sqp.errors.ArmSQPError`, usage error and bad value becomes one line
``arm-sqp: error: <message>`` on stderr and exit code 2; Ctrl-C exits with 130, SIGTERM and
SIGHUP with 128 + the signal number, after the ``finally`` blocks and context managers have
run (so a live Meshcat server is ended; it also ends by itself if this process is killed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from .. import __version__
from ..errors import ArmSQPError
from . import closed_loop, compare, demo, reproduce, solve, sweep, terminal
from .args import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    _add_arm_options,
    _check_length,
    _glue_vector_values,
    _jsonable,
    _load_arm,
    add_vector_argument,
)

PROG = "arm-sqp"


# -- errors and the parser --------------------------------------------------------------------
class UsageError(Exception):
    """A command-line usage error (unknown option, bad value, ...)."""


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived (a BaseException, like KeyboardInterrupt, so that no
    ``except Exception`` swallows it on the way out)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, _frame) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def _terminating_signals():
    """SIGTERM and SIGHUP raise :class:`Terminated` while the command runs (main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    names = [n for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n)]
    old = {n: signal.signal(getattr(signal, n), _raise_terminated) for n in names}
    try:
        yield
    finally:
        for n, handler in old.items():
            signal.signal(getattr(signal, n), handler)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that raises :class:`UsageError` instead of printing usage and exiting."""

    def error(self, message: str):
        raise UsageError(message)


# -- model ------------------------------------------------------------------------------------
def _add_model_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "model",
        help="print B(q), C(q, dq), G(q) and more for an arm",
        description=(
            "Print the joint-space model B(q) ddq + C(q, dq) dq + G(q) = tau of an arm at one "
            "state: B, C, G, ddq, armature, joint names and limits, end-effector position."
        ),
    )
    _add_arm_options(p)
    add_vector_argument(p, "--q", help="joint positions [rad or m], e.g. 0.3,-pi/2 (default 0)")
    add_vector_argument(p, "--v", help="joint velocities [rad/s or m/s] (default 0)")
    add_vector_argument(p, "--tau", help="joint torques [Nm or N] for ddq (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead")
    p.set_defaults(func=_cmd_model)
    return p


def _cmd_model(args: argparse.Namespace) -> int:
    arm = _load_arm(args)
    q = _check_length(args.q, arm.joint_names, "--q")
    v = _check_length(args.v, arm.joint_names, "--v")
    tau = _check_length(args.tau, arm.joint_names, "--tau")
    result = {
        "name": arm.name,
        "urdf": str(arm.urdf_path),
        "joint_names": list(arm.joint_names),
        "locked_joints": list(arm.locked_joints),
        "end_effector_frame": arm.ee_frame,
        "q": q,
        "v": v,
        "tau": tau,
        "B": arm.mass_matrix(q),
        "C": arm.coriolis_matrix(q, v),
        "G": arm.gravity(q),
        "ddq": arm.forward_dynamics(q, v, tau),
        "armature": arm.armature,
        "position_lower": arm.position_lower,
        "position_upper": arm.position_upper,
        "velocity_limit": arm.velocity_limit,
        "effort_limit": arm.effort_limit,
        "end_effector": arm.end_effector(q),
    }
    if args.json:
        print(json.dumps(_jsonable(result), allow_nan=False))
        return EXIT_OK
    with np.printoptions(precision=6, suppress=True, linewidth=100):
        print(f"arm        {arm.name}  ({arm.urdf_path})")
        print(f"joints     {', '.join(arm.joint_names)}")
        if arm.locked_joints:
            print(f"locked     {', '.join(arm.locked_joints)}")
        print(f"q          {q}")
        print(f"dq         {v}")
        print(f"tau        {tau}")
        for key, label in (("B", "B(q)"), ("C", "C(q, dq)")):
            print(label)
            print("  " + str(result[key]).replace("\n", "\n  "))
        print(f"G(q)       {result['G']}")
        print(f"ddq        {result['ddq']}   (B^-1 (tau - C dq - G))")
        print(f"armature   {result['armature']}   [kg m^2, on the diagonal of B]")
        print(f"q lower    {arm.position_lower}")
        print(f"q upper    {arm.position_upper}")
        print(f"|dq| max   {arm.velocity_limit}")
        print(f"|tau| max  {arm.effort_limit}")
        print(f"end effector '{arm.ee_frame}' at {result['end_effector']} [m] (world x, y, z)")
    return EXIT_OK


# -- registry and main ------------------------------------------------------------------------
COMMANDS: list[Callable] = [
    _add_model_parser,
    solve.add_parser,
    compare.add_parser,
    closed_loop.add_parser,
    demo.add_parser,
    reproduce.add_parser,
    sweep.add_parser,
    terminal.add_parser,
]
"""Sub-parser builders, one per command, in the order ``--help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every command of :data:`COMMANDS`."""
    import pinocchio

    parser = _Parser(
        prog=PROG,
        description=(
            "Nonlinear MPC for fixed-base robot arms (Pinocchio model, SQP, real-time "
            "iteration).  Start with 'arm-sqp demo'."
        ),
        epilog=f"Run '{PROG} <command> --help' for the options of a command.",
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"{PROG} {__version__} (pinocchio {pinocchio.__version__})",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="<command>", title="commands")
    for add in COMMANDS:
        add(subparsers)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings on the command line: one line ``arm-sqp: warning: ...``, no source lines."""
    print(f"{PROG}: warning: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (see module docstring).  Warnings (e.g. a
    URDF's ``effort="0"`` read as "no bound") are printed as one line each."""
    with warnings.catch_warnings():
        warnings.showwarning = _one_line_warning
        return _with_signals(list(sys.argv[1:] if argv is None else argv))


def _with_signals(argv: list[str]) -> int:
    with _terminating_signals():
        return _main(argv)


def _main(argv: list[str]) -> int:
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(_glue_vector_values(argv))
        except SystemExit as exc:  # --help, --version
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        if getattr(args, "func", None) is None:
            parser.print_help()
            return EXIT_USAGE
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated as exc:
        print(f"{PROG}: terminated by {signal.Signals(exc.signum).name}", file=sys.stderr)
        return 128 + exc.signum
    except (ArmSQPError, UsageError, OSError) as exc:
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
