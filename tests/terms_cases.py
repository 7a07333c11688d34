"""End-effector problems of issue 11's acceptance tests and of ``benchmarks/bench_terms.py``.

Each :class:`Case` is a robot of example-robot-data (its usual locked joints), a start at rest,
an end-effector target [m] and either a keep-out sphere on the way or the floor ``z >= 0``
(``--floor 0``).  The numbers were chosen so that the constraint matters: the solution without
it passes through the sphere or below the floor (the tests assert that, so a change of the
default weights that made a case trivial fails).

The path constraints hold at the nodes only; between two nodes the end effector moves on a
chord and cuts into a sphere by about ``d^2 / (8 r)`` for a step ``d`` along its surface.  With
the default weights the UR5's end effector moves at up to 4.4 m/s: on the upright-to-table
move of ``ur5-obstacle`` a sphere of radius 0.05 m at (0.58, 0.31, 0.14), where the arm is
fastest, is cut by 3-4 mm between nodes at h = 0.05 s (the nodes themselves keep out); the
sphere below sits where the arm passes slower (cut by 0.2-0.3 mm, within the 1 mm of issue
11's test).

The checks here use Pinocchio directly (its own model of the URDF, the locked joints reduced
away), never arm_sqp's kinematics or terms: :class:`PinArm` gives frame positions, signed
distances and a dense re-simulation of the plant between its samples.  :func:`case_ocp` and
:func:`run_case` pose and run the cases through arm_sqp (the code under test);
:func:`peer_task` writes the same problem for :mod:`casadi_terms_peer` from the documented
default weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

UR5_UPRIGHT = (0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0)
PANDA_READY = (0.0, -0.2191, 0.0, -2.0, 0.0, 1.8, 0.785)


@dataclass(frozen=True)
class Case:
    """One acceptance problem: robot, start pose [rad] (at rest), target [m], constraint."""

    robot: str
    q0: tuple
    target: tuple
    sphere: tuple | None = None  # (cx, cy, cz, radius) [m]
    floor: float | None = None  # z of the floor [m]

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate([self.q0, np.zeros(len(self.q0))])


CASES: dict[str, Case] = {
    "ur5-obstacle": Case("ur5", UR5_UPRIGHT, (0.45, 0.25, 0.08),
                         sphere=(0.672, 0.319, 0.397, 0.08)),
    "ur5-floor": Case("ur5", (math.pi, -0.3, 0.3, -math.pi / 2, 0.0, 0.0), (0.5, 0.2, 0.05),
                      floor=0.0),
    "panda-obstacle": Case("panda", PANDA_READY, (0.5, -0.3, 0.2),
                           sphere=(0.48, -0.16, 0.33, 0.08)),
    "panda-floor": Case("panda", (-1.5, 0.8, 0.0, -1.5, 0.0, 2.3, 0.785), (0.5, 0.3, 0.05),
                        floor=0.0),
}  # fmt: skip


class PinArm:
    """Pinocchio's own model of robot ``name``: the URDF, the locked joints reduced away at the
    neutral configuration clipped into the limits (as ``load_robot`` documents)."""

    def __init__(self, name: str, frame: str, locked: tuple[str, ...], urdf: str) -> None:
        full = pin.buildModelFromUrdf(urdf)
        if locked:
            q_ref = np.clip(pin.neutral(full), full.lowerPositionLimit, full.upperPositionLimit)
            full = pin.buildReducedModel(full, [full.getJointId(j) for j in locked], q_ref)
        self.model, self.name = full, name
        self.data = full.createData()
        self.frame_id = full.getFrameId(frame)
        self.joint_names = tuple(full.names[i] for i in range(1, full.njoints))

    @classmethod
    def of(cls, robot: str) -> PinArm:
        from arm_sqp.model.robots import ROBOTS, robot_urdf  # where the files are, nothing else

        spec = ROBOTS[robot]
        return cls(robot, spec.end_effector, spec.locked_joints, str(robot_urdf(robot)))

    def positions(self, Q: np.ndarray) -> np.ndarray:
        """Frame positions [m] at the configurations ``Q (K, >= nq)``: ``(K, 3)``."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))[:, : self.model.nq]
        out = np.empty((len(Q), 3))
        for k, q in enumerate(Q):
            pin.framesForwardKinematics(self.model, self.data, q)
            out[k] = self.data.oMf[self.frame_id].translation
        return out

    def distances(self, case: Case, X: np.ndarray) -> np.ndarray:
        """Signed distance [m] (>= 0 safe) of the case's sphere or floor at the states ``X``."""
        P = self.positions(X)
        if case.sphere is not None:
            return np.linalg.norm(P - np.asarray(case.sphere[:3]), axis=1) - case.sphere[3]
        return P[:, 2] - case.floor

    def dense_path(self, X_path: np.ndarray, U: np.ndarray, h: float, steps: int = 40):
        """The plant between its recorded states: each interval ``j`` re-simulated from
        ``X_path[j]`` with ``U[j]`` held, ``steps`` RK4 steps of Pinocchio's ABA.

        Returns the dense states ``(len(U) * steps + 1, nx)`` and the largest gap [-] between a
        re-simulated interval end and the plant's recorded ``X_path[j + 1]``.
        """
        nq, dt = self.model.nq, h / steps

        def f(x, u):
            a = pin.aba(self.model, self.data, x[:nq], x[nq:], u)
            return np.concatenate([x[nq:], a])

        out, gap = [np.asarray(X_path[0], float)], 0.0
        for j, u in enumerate(np.asarray(U, float)):
            x = np.asarray(X_path[j], float)
            for _ in range(steps):
                k1 = f(x, u)
                k2 = f(x + dt / 2 * k1, u)
                k3 = f(x + dt / 2 * k2, u)
                k4 = f(x + dt * k3, u)
                x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                out.append(x)
            gap = max(gap, float(np.max(np.abs(x - X_path[j + 1]))))
        return np.array(out), gap


def case_ocp(case: Case, arm, N: int, h: float, constrained: bool = True, floor=None):
    """The case's OCP through ``ee_goal_ocp`` (the CLI's ``--ee-goal``, ``--obstacle``,
    ``--floor``); without its constraint when ``constrained`` is False; ``floor`` adds a floor
    to a sphere case."""
    from arm_sqp.ocp import ee_goal_ocp

    obstacles = [case.sphere] if constrained and case.sphere is not None else ()
    floor = (case.floor if case.floor is not None else floor) if constrained else None
    return ee_goal_ocp(arm, case.target, x0=case.x0, N=N, h=h, obstacles=obstacles, floor=floor)


def run_case(ocp, arm, samples: int, sample_time: float = 0.1):
    """The RTI closed loop (compiled path when the OCP's is) of ``ocp`` against a plant of
    ``arm``: ``(result, plans)``, ``plans`` the state trajectories ``X (N+1, nx)`` planned by
    the initial solve and after each sample's feedback."""
    from arm_sqp.mpc import ClosedLoopConfig, RTIController, RTIOptions, run_closed_loop

    ctrl = RTIController(ocp, RTIOptions(), sample_time=sample_time)
    config = ClosedLoopConfig(
        x0=tuple(ocp.x0), x_goal=tuple(ocp.x_goal), N=ocp.N, h=ocp.h, sample_time=sample_time,
        max_samples=samples, converge="first", tol=1e-6,
    )  # fmt: skip
    plans = []

    def keep(k, feedback, x):
        plans.append(ctrl.plan[0].copy())

    res = run_closed_loop(config, arm, controller=ctrl, on_sample=keep)
    return res, [res.prediction[0], *plans]


def peer_task(peer_arm, ocp, target, spheres=(), halfspaces=(), W_vel=0.0, weights=None):
    """:class:`casadi_terms_peer.EETask` of ``ee_goal_ocp``'s problem as its docstring writes
    it (from ``EEGoalWeights`` and the arm's limits, not from the OCP's terms): terminal and
    running target, joint velocities over their limits squared at every stage and at the end,
    inputs minus ``G(q_goal)`` (the peer's own gravity) over the effort limits squared."""
    import casadi_terms_peer as tp
    from arm_sqp.ocp import EEGoalWeights

    w = EEGoalWeights() if weights is None else weights
    v = 1.0 / np.asarray(ocp.model.velocity_limit, float) ** 2
    e = 1.0 / np.asarray(ocp.model.effort_limit, float) ** 2
    nq = ocp.model.nq
    q_goal, z = ocp.x_goal[:nq], np.zeros(nq)
    return tp.EETask(
        target=np.asarray(target, float), x0=ocp.x0, x_ref=np.r_[q_goal, z],
        u_ref=np.asarray(peer_arm.G(q_goal)).ravel(), N=ocp.N, h=ocp.h,
        Q=np.r_[z, w.velocity * v], R=w.input * e, P=np.r_[z, w.terminal_velocity * v],
        W_run=w.running_position, W_end=w.position, W_vel=W_vel, spheres=tuple(spheres),
        halfspaces=tuple(halfspaces), x_bounds=(ocp.x_lower, ocp.x_upper),
        u_bounds=(ocp.u_lower, ocp.u_upper),
    )  # fmt: skip
