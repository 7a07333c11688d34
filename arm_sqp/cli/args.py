"""Pieces of the command line that ``app`` and every command module share: exit codes,
vector options (``--q 0.3,-pi/2``), the options that choose an arm, and the defaults and
choices the options read from the library (its dataclasses and registries) instead of
restating them.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..expressions import MAX_NESTING, parse_number

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


# -- values -----------------------------------------------------------------------------------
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


# -- defaults and choices read from the library ------------------------------------------------
def default_of(cls: type, name: str):
    """The default of field ``name`` of the dataclass ``cls`` (a default factory's value), the
    one place an option's documented default comes from."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            break
    raise KeyError(f"{cls.__name__} has no field {name!r} with a default")


def qp_solver_option() -> dict:
    """Keywords of ``add_argument("--qp-solver", ...)``: the SQP's default backend and the
    names of the backend registry (:mod:`arm_sqp.qp.registry`), those installed here and
    those that are not with how to install them.  The name itself is checked by
    :func:`arm_sqp.qp.make_backend` (one line naming the choices and the install command)."""
    from ..qp.registry import registered_backends
    from ..sqp.options import SQPOptions

    default = default_of(SQPOptions, "qp_solver")
    specs = registered_backends()
    text = f"QP backend (default {default}); available: "
    text += ", ".join(s.name for s in specs if s.available)
    missing = [s for s in specs if not s.available and s.install_hint]
    if missing:
        hint = missing[0].install_hint
        text += f"; with {hint}: " + ", ".join(s.name for s in missing)
    return dict(default=default, metavar="NAME", help=text)


# -- shared arm options -----------------------------------------------------------------------
def _add_arm_options(parser: argparse.ArgumentParser) -> None:
    """``--urdf`` / ``--robot``, ``--lock``, ``--ee``: which arm a command works on."""
    from ..model.robots import robot_names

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
    from ..model.arm import Arm
    from ..model.robots import ROBOTS, load_robot

    if args.robot is not None:
        spec_locks = ROBOTS[args.robot].locked_joints if args.robot in ROBOTS else ()
        options = {"locked_joints": list(dict.fromkeys([*spec_locks, *args.lock]))}
        if args.ee:
            options["end_effector"] = args.ee
        return load_robot(args.robot, **options)
    return Arm.from_urdf(args.urdf, locked_joints=args.lock, end_effector=args.ee)


__all__ = [
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_USAGE",
    "MAX_NESTING",
    "add_vector_argument",
    "default_of",
    "parse_number",
    "parse_vector",
    "qp_solver_option",
]
