"""``--ee-goal``, ``--obstacle``, ``--floor``: end-effector tasks on the command line.

``--ee-goal X,Y,Z`` replaces the report's goal state by a target of the end-effector frame:
the OCP becomes :func:`~arm_sqp.ocp.presets.ee_goal_ocp` (frame target, rest at the end, small
joint-velocity and input regularisation; weights :class:`~arm_sqp.ocp.presets.EEGoalWeights`).
``--obstacle X,Y,Z,R`` (repeatable) keeps the end effector out of a sphere, ``--floor Z``
above a height; they constrain the nodes ``1..N`` of whichever OCP the command poses.

Parsing is strict: each option has its number of finite values (a NaN or an infinity is
refused by :func:`arm_sqp.expressions.parse_number`); the library validates the rest when the OCP is
built, before anything is solved: the terms' radius and frame, and the start and the goal
state against each path constraint (an obstacle containing the end effector at the start or
at the goal, a floor above either).  The terms carry their option as their name
(``--obstacle 2``, ``--floor``), so each of those errors is one line naming the option,
exit 2.  :func:`task_summary` gives what the JSON
reports: the end-effector error at the end and the smallest signed distance to each
obstacle and the floor.
"""

from __future__ import annotations

import argparse
import inspect
from dataclasses import dataclass, fields

import numpy as np

from ..errors import InputError
from ..ocp import EEGoalWeights, HalfSpace, KeepOutSphere, ee_goal_ocp
from ..viz.task_geometry import TaskGeometry
from .args import add_vector_argument

FLOOR_NAME = "--floor"


def obstacle_name(k: int) -> str:
    """Name of the ``k``-th ``--obstacle`` term (0-based ``k``): ``--obstacle 1`` etc."""
    return f"--obstacle {k + 1}"


def weights_text() -> str:
    """The default weights of :class:`EEGoalWeights`, for ``--help``."""
    defaults = EEGoalWeights()
    return ", ".join(f"{f.name} {getattr(defaults, f.name):g}" for f in fields(defaults))


def ee_defaults() -> dict:
    """``N``, ``h`` [s] and ``integrator`` defaults of ``ee_goal_ocp`` (read from it)."""
    params = inspect.signature(ee_goal_ocp).parameters
    return {k: params[k].default for k in ("N", "h", "integrator")}


def add_task_options(parser: argparse.ArgumentParser, posed: str) -> None:
    """The ``end-effector task`` group: ``--ee-goal``, ``--obstacle``, ``--floor``.

    ``posed`` says, for the help texts, which OCP the obstacles constrain without
    ``--ee-goal``.
    """
    group = parser.add_argument_group(
        "end-effector task",
        "positions [m] in the world frame of the end-effector frame (--ee to choose it)",
    )
    add_vector_argument(
        group,
        "--ee-goal",
        metavar="X,Y,Z",
        help="end-effector target [m]: the OCP becomes ee_goal_ocp (target + rest at the end, "
        f"small joint-velocity and input regularisation; EEGoalWeights: {weights_text()}); "
        "its goal state is the inverse-kinematics rest pose; default: none (the report's "
        "goal state)",
    )
    add_vector_argument(
        group,
        "--obstacle",
        metavar="X,Y,Z,R",
        action="append",
        help="keep-out sphere: center [m] and radius R > 0 [m] the end effector stays out of "
        f"at every node (repeatable); default none; also without --ee-goal ({posed})",
    )
    add_vector_argument(
        group,
        "--floor",
        metavar="Z",
        help="the end effector stays at or above height Z [m] at every node; default none",
    )


@dataclass(frozen=True, eq=False)
class Task:
    """The parsed task options: target (3,) or None, spheres ``((center, radius), ...)``,
    floor height or None [m]."""

    target: np.ndarray | None
    obstacles: tuple
    floor: float | None

    @property
    def constrained(self) -> bool:
        return bool(self.obstacles) or self.floor is not None


def task_of(args: argparse.Namespace) -> Task:
    """The task options after checking their sizes (values are finite by parsing)."""
    target = getattr(args, "ee_goal", None)
    if target is not None and target.shape != (3,):
        raise InputError(f"--ee-goal takes X,Y,Z [m] (3 values), got {target.size}")
    obstacles = []
    for k, value in enumerate(getattr(args, "obstacle", None) or []):
        if value.shape != (4,):
            raise InputError(
                f"{obstacle_name(k)} takes X,Y,Z,R [m] (center and radius, 4 values), got "
                f"{value.size}: {','.join(f'{v:g}' for v in value)}"
            )
        obstacles.append((value[:3], float(value[3])))
    floor = getattr(args, "floor", None)
    if floor is not None:
        if floor.shape != (1,):
            raise InputError(f"--floor takes one height Z [m], got {floor.size} values")
        floor = float(floor[0])
    return Task(target, tuple(obstacles), floor)


def refuse_with_ee_goal(args: argparse.Namespace, options: dict[str, str]) -> None:
    """Refuse each option of ``options`` (flag -> argparse dest) given with ``--ee-goal``."""
    given = [flag for flag, dest in options.items() if getattr(args, dest, None) is not None]
    if given:
        raise InputError(
            f"{', '.join(given)} cannot be combined with --ee-goal: the OCP is then "
            "ee_goal_ocp, whose cost is the end-effector target with the EEGoalWeights "
            "regularisation and whose goal state is the inverse-kinematics rest pose"
        )


def constraint_terms(task: Task) -> tuple:
    """The path constraints of ``task``: one keep-out sphere per ``--obstacle``, a floor
    half-space for ``--floor``; each named by its option (library errors name it too)."""
    terms = [
        KeepOutSphere(center, radius, name=obstacle_name(k))
        for k, (center, radius) in enumerate(task.obstacles)
    ]
    if task.floor is not None:
        terms.append(HalfSpace((0.0, 0.0, 1.0), task.floor, name=FLOOR_NAME))
    return tuple(terms)


def ee_goal_ocp_of(task: Task, model, x0: np.ndarray, **kw):
    """:func:`~arm_sqp.ocp.presets.ee_goal_ocp` of ``task`` from ``x0`` (``kw``: grid,
    integrator, dynamics, bounds); the floor goes in as the ``--floor`` half-space."""
    return ee_goal_ocp(model, task.target, x0=x0, obstacles=constraint_terms(task), **kw)


def _path_terms(ocp) -> list:
    return [t for t in ocp.constraint_terms() if hasattr(t, "signed_distance")]


def distances(ocp, Q: np.ndarray) -> list[dict]:
    """Each path constraint of ``ocp`` with the smallest signed distance [m] of its frames
    over the joint positions ``Q (K, nq)`` (>= 0: never inside)."""
    out = []
    for term in _path_terms(ocp):
        d = float(np.min(term.signed_distance(ocp.model, Q)))
        entry: dict = {"name": term.name, "frames": list(term.frames)}
        if hasattr(term, "radius"):
            entry.update(type="sphere", center=np.asarray(term.center), radius=term.radius)
        else:
            entry.update(type="half_space", normal=np.asarray(term.normal), offset=term.offset)
        entry["min_distance"] = d
        out.append(entry)
    return out


def ee_error(ocp, q: np.ndarray) -> float | None:
    """``|p_frame(q) - target|`` [m] of the OCP's end-effector target (None without one)."""
    geometry = TaskGeometry.from_ocp(ocp)
    if geometry.target is None:
        return None
    p = np.asarray(ocp.model.frame_position(np.asarray(q)[: ocp.model.nq], geometry.frame))
    return float(np.linalg.norm(p.reshape(3) - geometry.target))


def task_summary(ocp, Q: np.ndarray, key: str = "min_distance") -> dict:
    """JSON fields of a task: ``ee_target``, ``ee_frame``, ``ee_error`` (last row of ``Q``)
    and ``constraints`` (each with ``key``: its smallest signed distance over ``Q``)."""
    geometry = TaskGeometry.from_ocp(ocp)
    out: dict = {
        "ee_target": geometry.target,
        "ee_frame": geometry.frame,
        "ee_error": ee_error(ocp, Q[-1]),
    }
    out["constraints"] = [
        {**{k: v for k, v in d.items() if k != "min_distance"}, key: d["min_distance"]}
        for d in distances(ocp, Q)
    ]
    return out


def task_rows(summary: dict) -> list[tuple[str, str]]:
    """Text-report rows of :func:`task_summary`'s fields."""
    rows = []
    if summary.get("ee_target") is not None:
        target = ", ".join(f"{v:g}" for v in summary["ee_target"])
        rows.append(("ee target", f"({target}) m, frame {summary['ee_frame']}"))
        rows.append(("|p_ee - target|", f"{summary['ee_error']:.3e} m (at the end)"))
    for c in summary.get("constraints", []):
        values = [f"{k.replace('_', ' ')} {v:.3e} m" for k, v in c.items() if "distance" in k]
        rows.append((c["name"], "smallest signed distance: " + ", ".join(values)))
    return rows


__all__ = [
    "Task",
    "add_task_options",
    "constraint_terms",
    "distances",
    "ee_defaults",
    "ee_error",
    "ee_goal_ocp_of",
    "refuse_with_ee_goal",
    "task_of",
    "task_rows",
    "task_summary",
]
