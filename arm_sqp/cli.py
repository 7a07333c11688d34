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
import math
import re
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from . import __version__
from .commands import closed_loop, compare, demo, reproduce, solve, sweep
from .errors import ArmSQPError, InputError

PROG = "arm-sqp"
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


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


# -- values -----------------------------------------------------------------------------------
_TOKEN = re.compile(
    r"\s*(?:(\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)|([A-Za-z_]\w*)|(.))"
)
_NAMES = {"pi": math.pi}
MAX_NESTING = 100
"""Deepest nesting of parentheses and unary signs :func:`parse_number` accepts."""


def parse_number(text: str) -> float:
    """Evaluate a tiny arithmetic expression: numbers, ``pi``, ``+ - * /``, parentheses.

    ``"pi/2"``, ``"-pi"``, ``"2*pi/3"``, ``"1e-3"`` are accepted; nothing is ``eval``-ed.
    Raises InputError (a ValueError) for anything else and for non-finite results.
    """
    tokens: list[tuple[str, object]] = []
    for m in _TOKEN.finditer(text):
        number, name, other = m.groups()
        if number is not None:
            tokens.append(("num", float(number)))
        elif name is not None:
            if name.lower() in ("nan", "inf", "infinity"):
                raise InputError(f"{text!r} is not a finite number")
            if name.lower() not in _NAMES:
                raise InputError(
                    f"unknown name {name!r} in {text!r}: use numbers, pi, + - * / and parentheses"
                )
            tokens.append(("num", _NAMES[name.lower()]))
        elif other is not None and other.strip():
            if other not in "+-*/()":
                raise InputError(f"unexpected character {other!r} in {text!r}")
            tokens.append(("op", other))
    if not tokens:
        raise InputError(f"empty value {text!r}")
    pos = 0

    def peek():
        return tokens[pos] if pos < len(tokens) else ("end", None)

    def take():
        nonlocal pos
        token = peek()
        pos += 1
        return token

    def expr() -> float:
        value = term()
        while peek() in (("op", "+"), ("op", "-")):
            value = value + term() if take()[1] == "+" else value - term()
        return value

    def term() -> float:
        value = factor()
        while peek() in (("op", "*"), ("op", "/")):
            op = take()[1]
            rhs = factor()
            if op == "/" and rhs == 0:
                raise InputError(f"division by zero in {text!r}")
            value = value * rhs if op == "*" else value / rhs
        return value

    depth = 0

    def factor() -> float:
        nonlocal depth
        depth += 1
        if depth > MAX_NESTING:
            raise InputError(
                f"{text[:40]!r}... nests parentheses or signs deeper than {MAX_NESTING} levels"
            )
        try:
            return _factor()
        finally:
            depth -= 1

    def _factor() -> float:
        token = take()
        if token[0] == "num":
            return float(token[1])
        if token == ("op", "-"):
            return -factor()
        if token == ("op", "+"):
            return factor()
        if token == ("op", "("):
            inner = expr()
            if take() != ("op", ")"):
                raise InputError(f"missing ')' in {text!r}")
            return inner
        raise InputError(f"malformed number {text!r}")

    value = expr()
    if pos != len(tokens):
        raise InputError(f"malformed number {text!r}")
    if not math.isfinite(value):
        raise InputError(f"value {text!r} is not finite")
    return value


def parse_vector(text: str) -> np.ndarray:
    """Comma-separated numbers (each as in :func:`parse_number`) -> float array."""
    parts = text.split(",")
    if not text.strip():
        raise InputError("empty vector: give comma-separated numbers, e.g. 0.3,-pi/2")
    return np.array([parse_number(p) for p in parts], dtype=float)


def _vector_type(text: str) -> np.ndarray:
    try:
        return parse_vector(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _names_type(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give comma-separated joint names, e.g. j1,j2")
    return names


_VECTOR_OPTIONS: set[str] = set()


def add_vector_argument(parser: argparse.ArgumentParser, *flags: str, **kwargs) -> None:
    """``parser.add_argument`` for a comma-separated vector; ``--x -5,-4`` works unquoted."""
    _VECTOR_OPTIONS.update(f for f in flags if f.startswith("--"))
    kwargs.setdefault("metavar", "V1,V2,...")
    parser.add_argument(*flags, type=_vector_type, **kwargs)


def _glue_vector_values(argv: Sequence[str]) -> list[str]:
    """Turn ``--q -5,-4`` into ``--q=-5,-4`` (argparse would read ``-5,-4`` as an option)."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in _VECTOR_OPTIONS:
            nxt = next(it, None)
            if nxt is None:
                out.append(arg)
            elif nxt.startswith("-") and not nxt.startswith("--"):
                out.append(f"{arg}={nxt}")
            else:
                out.extend([arg, nxt])
        else:
            out.append(arg)
    return out


def _check_length(value: np.ndarray | None, names: Sequence[str], option: str) -> np.ndarray:
    """``value`` (zeros if None) after checking it has one entry per name."""
    if value is None:
        return np.zeros(len(names))
    if value.shape != (len(names),):
        raise InputError(
            f"{option} has {value.size} values but the arm has {len(names)} joints "
            f"({', '.join(names)})"
        )
    return value


def _jsonable(value):
    """numpy -> lists, non-finite floats -> None (JSON has no infinity)."""
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- shared arm options -----------------------------------------------------------------------
def _add_arm_options(parser: argparse.ArgumentParser) -> None:
    """``--urdf`` / ``--robot``, ``--lock``, ``--ee``: which arm a command works on."""
    from .robots import robot_names

    src = parser.add_mutually_exclusive_group()
    src.add_argument(
        "--urdf", metavar="PATH", help="URDF file (default: the packaged two-link arm)"
    )
    src.add_argument(
        "--robot",
        metavar="NAME",
        help="example-robot-data arm: " + ", ".join(robot_names()),
    )
    parser.add_argument(
        "--lock",
        type=_names_type,
        default=[],
        metavar="J1,J2",
        help="joints to lock at their neutral position (added to the robot's defaults)",
    )
    parser.add_argument("--ee", metavar="FRAME", help="end-effector frame name")


def _load_arm(args: argparse.Namespace):
    from .arm import Arm
    from .robots import ROBOTS, load_robot

    if args.robot is not None:
        spec_locks = ROBOTS[args.robot].locked_joints if args.robot in ROBOTS else ()
        options = {"locked_joints": list(dict.fromkeys([*spec_locks, *args.lock]))}
        if args.ee:
            options["end_effector"] = args.ee
        return load_robot(args.robot, **options)
    return Arm.from_urdf(args.urdf, locked_joints=args.lock, end_effector=args.ee)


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


if __name__ == "__main__":
    # run the package module, where the commands of arm_sqp.commands register their options
    from arm_sqp.cli import main as _main

    sys.exit(_main())
