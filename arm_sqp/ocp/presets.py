"""Preset problems: the report's four OCPs and the end-effector goal problem.

The report's problems (12), (16), (20), (22) are OCPs whose objective is made of the quadratic
terms of their ``Q, R, P, w_T, u_ref`` fields (:meth:`arm_sqp.ocp.OCP.cost_terms`):

=====================  ==========================================================  =========
problem                cost terms                                                  equality
=====================  ==========================================================  =========
terminal-constraint    StateCost(10 I, x_g), InputCost(0.1 I, G(q_g))              x_N = x_g
terminal-penalty       StateCost(10 I, x_g), InputCost(0.1 I, G(q_g)),
                       TerminalStateCost(1e8 I, x_g)
min-time               FinalTimeCost(1)                                            x_N = x_g
energy-time            InputCost(I, 0), FinalTimeCost(1e6)                         x_N = x_g
=====================  ==========================================================  =========

(kept as fields so that ``make_ocp("terminal-penalty", Q=5)`` changes the weight of the
state term rather than adding a second one; ``tests/test_terms.py`` holds each preset against
the same problem written with explicit terms and zero quadratic fields).

:func:`ee_goal_ocp` poses "bring a frame to (x, y, z) without hitting these": a frame
position target at the end and along the way, a small joint-velocity and input
regularisation, and path constraints (see :class:`EEGoalWeights` for the weights and why).
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

import numpy as np

from ..errors import InputError
from ..model.base import ArmModel, as_scalar, as_vector
from .problem import OCP, REPORT_GOAL, REPORT_X0
from .terms import FramePositionCost, HalfSpace, KeepOutSphere, PathConstraint

OCP_NAMES = ("terminal-constraint", "terminal-penalty", "min-time", "energy-time")
"""Names of the report's problems (12), (16), (20), (22)."""


def _model_or_default(model: ArmModel | None) -> ArmModel:
    if model is not None:
        return model
    from ..model.arm import Arm

    return Arm.from_urdf()


REPORT_PROBLEMS: dict[str, dict] = {
    # (12): quadratic cost, x_N = x_g, t_f = 3 s
    "terminal-constraint": dict(
        N=60, h=0.05, Q=10.0, R=0.1, P=0.0, terminal_constraint=True, u_ref="gravity"
    ),
    # (16): (12) with the terminal constraint replaced by P = 1e8 I
    "terminal-penalty": dict(
        N=60, h=0.05, Q=10.0, R=0.1, P=1e8, terminal_constraint=False, u_ref="gravity"
    ),
    # (20): minimise t_f, x_N = x_g, Heun, N = 100
    "min-time": dict(
        N=100, integrator="heun", free_time=True, Q=0.0, R=0.0, P=0.0, w_T=1.0,
        terminal_constraint=True,
    ),
    # (22): sum u'Ru + w_T t_f with R = I, w_T = 1e6, x_N = x_g, Heun, N = 100
    "energy-time": dict(
        N=100, integrator="heun", free_time=True, Q=0.0, R=1.0, P=0.0, w_T=1e6,
        terminal_constraint=True,
    ),
}  # fmt: skip
"""The report's settings of each problem (fields of :class:`OCP`); see :data:`OCP_NAMES`."""

REPORT_EQUATION = dict(zip(OCP_NAMES, ("(12)", "(16)", "(20)", "(22)"), strict=True))
"""Equation number of each problem in the report."""


def preset_value(problem: str, name: str):
    """The value ``make_ocp(problem)`` gives the :class:`OCP` field ``name``: the preset's
    (:data:`REPORT_PROBLEMS`), else the field's default.  Raises InputError for an unknown
    problem or field."""
    if problem not in REPORT_PROBLEMS:
        raise InputError(f"unknown OCP {problem!r}; choose one of {', '.join(OCP_NAMES)}")
    if name in REPORT_PROBLEMS[problem]:
        return REPORT_PROBLEMS[problem][name]
    for f in fields(OCP):
        if f.name == name and f.default is not MISSING:
            return f.default
        if f.name == name and f.default_factory is not MISSING:
            return f.default_factory()
    raise InputError(f"OCP has no field {name!r} with a default")


FREE_TIME_OCPS = tuple(n for n in OCP_NAMES if preset_value(n, "free_time"))
"""The report's problems with a free final time, (20) and (22)."""
FIXED_TIME_OCPS = tuple(n for n in OCP_NAMES if n not in FREE_TIME_OCPS)
"""The report's problems with t_f = N h fixed, (12) and (16)."""
REPORT_TF = float(preset_value(FIXED_TIME_OCPS[0], "N") * preset_value(FIXED_TIME_OCPS[0], "h"))
"""Final time t_f = N h [s] of the report's fixed-time problems (12) and (16): 3 s."""


def make_ocp(problem: str, model: ArmModel | None = None, /, **kw) -> OCP:
    """One of the report's problems (see :data:`OCP_NAMES`), with overrides ``kw``.

    ``model`` defaults to the packaged two-link arm through Pinocchio; the OCP's ``name`` is
    the problem's unless ``kw`` gives another.
    """
    try:
        opts = dict(REPORT_PROBLEMS[problem])
    except KeyError:
        known = ", ".join(OCP_NAMES)
        raise InputError(f"unknown OCP {problem!r}; choose one of {known}") from None
    opts["name"] = problem
    opts.update(kw)
    return OCP(_model_or_default(model), **opts)


def terminal_constraint_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (12): quadratic cost, ``x_N = x_g``, t_f = 3 s, h = 0.05 s, Q = 10, R = 0.1."""
    return make_ocp("terminal-constraint", model, **kw)


def terminal_penalty_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (16): OCP (12) with the terminal constraint replaced by P = 1e8 I."""
    return make_ocp("terminal-penalty", model, **kw)


def min_time_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (20): minimise t_f, ``x_N = x_g``, Heun, N = 100."""
    return make_ocp("min-time", model, **kw)


def energy_time_ocp(model: ArmModel | None = None, **kw) -> OCP:
    """Report's OCP (22): ``sum u'Ru + w_T t_f`` with R = I, w_T = 1e6, ``x_N = x_g``, N = 100."""
    return make_ocp("energy-time", model, **kw)


@dataclass(frozen=True)
class EEGoalWeights:
    """Weights of :func:`ee_goal_ocp` (plain sums over the stages, as every OCP here).

    Velocities and inputs are weighed relative to the arm's limits (``dq_i / dq_max,i``,
    ``(u_i - G_i(q_goal)) / tau_max,i``; a missing limit counts as 1 rad/s or 1 Nm), so the
    same numbers fit the two-link arm (1000 Nm) and the UR5 (28-150 Nm).

    Attributes
    ----------
    position : float
        Terminal frame position target [1/m^2]: 1e3 (a 1 mm error costs 1e-3).
    running_position : float
        The same target at every stage [1/m^2]: 10.  Without it a receding horizon
        plans to arrive only at its end and the closed loop creeps toward the target.
    velocity : float
        Joint velocities at every stage, relative to their limits: 1 (smooth moves).
    terminal_velocity : float
        Joint velocities at the last node, relative to their limits: 10 (arrive at rest).
    input : float
        Input at every stage, its difference to the torque that holds the goal pose
        relative to the effort limits: 0.1.

    Why these: at rest on the target every term is zero, so the closed loop's end point
    does not depend on them (only how it gets there); what they change is the QP's
    conditioning.  The first choice, ten times the position weights and a tenth of the input
    weight, spread the QP Hessian's diagonal over 2.5e6: with an obstacle (general QP path)
    OSQP then needed 24,000 ADMM iterations per QP, and the two-link obstacle solve took
    12.5 s (47 SQP iterations, elastic steps on OSQP's max_iter) where an interior-point
    backend took 7 iterations and 0.05 s.  With these (spread 4e4) OSQP's solve takes 0.25 s
    in 6 iterations, the same as clarabel's.  Measured in closed loop (README, "End-effector
    goals"): the RTI loop brings the end effector within 1e-3 m of the target on the UR5 and
    the Panda.
    """

    position: float = 1e3
    running_position: float = 10.0
    velocity: float = 1.0
    terminal_velocity: float = 10.0
    input: float = 0.1

    def __post_init__(self) -> None:
        for key in ("position", "running_position", "velocity", "terminal_velocity", "input"):
            value = as_scalar(getattr(self, key), f"EEGoalWeights.{key}")
            if value < 0:
                raise InputError(f"EEGoalWeights.{key} must be non-negative, got {value}")
            object.__setattr__(self, key, value)


def _limit_scale(limit) -> np.ndarray:
    """``1 / limit^2`` per joint, 1 where the limit is missing (inf or 0)."""
    lim = np.asarray(limit, dtype=float)
    return np.where(np.isfinite(lim) & (lim > 0), 1.0 / np.maximum(lim, 1e-300) ** 2, 1.0)


def _obstacle_list(obstacles) -> list:
    """``obstacles`` as a list: one term or one ``(x, y, z, radius)`` is a list of one."""
    if isinstance(obstacles, PathConstraint):
        return [obstacles]
    if isinstance(obstacles, (str, bytes)):
        raise InputError(
            "obstacles must be spheres (x, y, z, radius) [m] or PathConstraint terms, "
            f"got {obstacles!r:.80}"
        )
    try:
        items = list(obstacles)
    except TypeError:
        raise InputError(
            f"obstacles must be a sequence of spheres (x, y, z, radius) [m] or PathConstraint "
            f"terms, got {obstacles!r:.80}"
        ) from None
    if len(items) == 4 and all(isinstance(v, (int, float, np.number)) for v in items):
        return [items]  # one sphere's four numbers
    return items


def _obstacle(spec, frame) -> PathConstraint:
    if isinstance(spec, PathConstraint):
        return spec
    values = as_vector(spec, 4, "obstacle (x, y, z, radius) [m]")
    return KeepOutSphere(values[:3], values[3], frames=frame, name="obstacle")


def ee_goal_ocp(
    model: ArmModel,
    target_xyz,
    *,
    x0,
    frame: str | None = None,
    N: int = 40,
    h: float = 0.05,
    integrator: str = "rk4",
    obstacles=(),
    floor: float | None = None,
    weights: EEGoalWeights | None = None,
    q_goal=None,
    **kw,
) -> OCP:
    """Bring ``frame`` (default the end effector) to ``target_xyz`` [m] from ``x0`` and stop.

    Parameters
    ----------
    model : ArmModel
    target_xyz : (3,) world position [m] of the target.
    x0 : (nx,) start state [rad, rad/s].
    frame : str, optional
        URDF frame; None is the model's end effector.
    N, h, integrator : the horizon (N intervals of h [s]) and the integration scheme.
    obstacles : sequence of ``(x, y, z, radius)`` [m] or :class:`~arm_sqp.ocp.terms.PathConstraint`
        Spheres the frame keeps out of (:class:`~arm_sqp.ocp.terms.KeepOutSphere`); a single
        term or a single ``(x, y, z, radius)`` need not be in a list.
    floor : float, optional
        Height [m] the frame stays above (:class:`~arm_sqp.ocp.terms.HalfSpace`).
    weights : EEGoalWeights, optional
    q_goal : (nq,), optional
        The rest pose at the target; default the inverse kinematics from ``x0``'s positions
        (:func:`arm_sqp.model.kinematics.inverse_kinematics`, which raises ProblemError when the
        target is out of reach).
    **kw : further :class:`OCP` fields (``dynamics``, ``substeps``, bounds, ``name``, ...).

    The goal state ``x_goal = (q_goal, 0)`` is the reference of the input term (``u_ref =
    G(q_goal)``, the torque that holds it) and of the velocity terms, and the guess's end;
    the joint positions themselves are not weighed (any pose with the frame at the target
    is as good; on a redundant arm the input term settles the pose).
    """
    w = EEGoalWeights() if weights is None else weights
    if not isinstance(w, EEGoalWeights):
        raise InputError(f"weights must be EEGoalWeights, got {w!r:.80}")
    target = as_vector(target_xyz, 3, "target_xyz [m]")
    x0 = as_vector(x0, model.nx, "x0")
    nq = model.nq
    if q_goal is None:
        from ..model.kinematics import inverse_kinematics

        q_goal = inverse_kinematics(model, target, frame=frame, q0=x0[:nq])
    q_goal = as_vector(q_goal, nq, "q_goal")
    vel = _limit_scale(model.velocity_limit)
    eff = _limit_scale(model.effort_limit)
    zeros = np.zeros(nq)
    constraints = [_obstacle(o, frame) for o in _obstacle_list(obstacles)]
    if floor is not None:
        z = as_scalar(floor, "floor height [m]")
        constraints.append(HalfSpace((0.0, 0.0, 1.0), z, frames=frame, name="floor"))
    costs = [FramePositionCost(target, w.position, frame, "terminal", name="target")]
    if w.running_position > 0:
        costs.append(
            FramePositionCost(target, w.running_position, frame, "running", name="target_path")
        )
    opts = dict(
        x0=x0,
        x_goal=np.concatenate([q_goal, zeros]),
        N=N,
        h=h,
        integrator=integrator,
        Q=np.diag(np.concatenate([zeros, w.velocity * vel])),
        R=np.diag(w.input * eff),
        P=np.diag(np.concatenate([zeros, w.terminal_velocity * vel])),
        u_ref="gravity",
        costs=tuple(costs),
        constraints=tuple(constraints),
        name="ee-goal",
    )
    opts.update(kw)
    return OCP(model, **opts)


__all__ = [
    "FIXED_TIME_OCPS",
    "FREE_TIME_OCPS",
    "OCP_NAMES",
    "REPORT_GOAL",
    "REPORT_EQUATION",
    "REPORT_PROBLEMS",
    "REPORT_TF",
    "REPORT_X0",
    "EEGoalWeights",
    "ee_goal_ocp",
    "energy_time_ocp",
    "make_ocp",
    "min_time_ocp",
    "preset_value",
    "terminal_constraint_ocp",
    "terminal_penalty_ocp",
]
