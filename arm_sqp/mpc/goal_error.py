"""What a closed loop's distance to its goal measures (``ClosedLoopConfig.goal_error``).

``state`` is the report's ``||x - x_goal||``.  ``end-effector`` is for an end-effector target
(``ee_goal_ocp``): its goal state is one rest pose with the frame on the target, and on a
redundant arm the loop may come to rest at another, so the frame's distance to its goal
position is measured with its speed instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..model.base import ArmModel

GOAL_ERRORS = ("state", "end-effector")
"""What the loop's error measures: ``state``, ``||x - x_goal||``; ``end-effector``,
``sqrt(|p(q) - p(q_goal)|^2 + |J(q) dq|^2)`` with ``p`` the model's end-effector frame and
``J dq`` its velocity [m, m/s] (an end-effector target at rest: on a redundant arm any pose
with the frame there has reached it, and a slow drift of the joints that leaves the frame
in place is not counted)."""


def goal_errors(config, model: ArmModel, x_goal) -> Callable:
    """``errors(X)``: the distance to the goal of each row of ``X (K, nx)`` that
    ``config.goal_error`` names (see :data:`GOAL_ERRORS`), kinematics from ``model``."""
    x_goal = np.asarray(x_goal, dtype=float)
    if config.goal_error == "state":
        return lambda X: np.linalg.norm(np.atleast_2d(X) - x_goal, axis=1)
    nq, frame = model.nq, model.ee_frame
    p_goal = np.asarray(model.frame_position(x_goal[:nq], frame)).reshape(3)

    def errors(X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        P, J = model.frame_jacobian(X[:, :nq], frame)  # (K, 3), (K, 3, nq)
        v = np.einsum("kij,kj->ki", np.asarray(J).reshape(-1, 3, nq), X[:, nq:])
        dp = np.asarray(P).reshape(-1, 3) - p_goal
        return np.sqrt(np.sum(dp**2, axis=1) + np.sum(v**2, axis=1))

    return errors


__all__ = ["GOAL_ERRORS", "goal_errors"]
