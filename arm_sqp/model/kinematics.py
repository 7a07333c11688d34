"""Frame kinematics through Pinocchio, and inverse kinematics for any :class:`ArmModel`.

:func:`pinocchio_frame_terms` is the interpreted path of :meth:`Arm.frame_position
<arm_sqp.model.ArmModel.frame_position>`, :meth:`~arm_sqp.model.ArmModel.frame_jacobian` and
:meth:`~arm_sqp.model.ArmModel.frame_velocity_jacobian` (the compiled path is
:mod:`arm_sqp.dynamics.frames`): world positions of frame origins, their translation
Jacobians in world axes (``LOCAL_WORLD_ALIGNED``) and the derivatives of the origin's world
velocity ``J(q) v``.

:func:`inverse_kinematics` finds joint positions that put a frame's origin at a target point:
damped least squares (Levenberg-Marquardt on ``|p(q) - target|^2``) within the position
limits, from ``q0`` and then from a fixed sequence of starts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InputError, ProblemError
from .base import ArmModel, as_count, as_float_array, as_scalar, as_vector

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL
_MAX_STEP = 0.5  # largest IK step [rad or m]


def frame_table(model) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """Frame names of a ``pin.Model`` once each, in Pinocchio's order, and the frame id of
    each (a fixed joint and its child link may share a name: the name is the link's frame)."""
    by_name: dict[str, list[int]] = {}
    for i, f in enumerate(model.frames):
        by_name.setdefault(f.name, []).append(i)
    bodies = {n: [i for i in ids if model.frames[i].type == pin.BODY] for n, ids in by_name.items()}
    return tuple(by_name), tuple((bodies[n] or ids)[0] for n, ids in by_name.items())


def pinocchio_frame_terms(model, data, fids: Sequence[int], Q: np.ndarray, order: int, V=None):
    """Frame kinematics of Pinocchio frames ``fids`` at the rows of ``Q (K, nq)``.

    Returns ``(P,)`` for ``order`` 0, ``(P, J)`` for 1 and ``(pdot, dpdot_dq, J)`` for 2 (at
    velocities ``V (K, nv)``), with ``P, pdot (K, F, 3)`` [m, m/s] and ``J, dpdot_dq
    (K, F, 3, nq)``, in world axes.
    """
    K, F, nq = Q.shape[0], len(fids), model.nq
    first = np.empty((K, F, 3))
    if order == 0:
        for k in range(K):
            pin.forwardKinematics(model, data, Q[k])
            for j, fid in enumerate(fids):
                first[k, j] = pin.updateFramePlacement(model, data, fid).translation
        return (first,)
    J = np.empty((K, F, 3, nq))
    if order == 1:
        for k in range(K):
            pin.computeJointJacobians(model, data, Q[k])
            for j, fid in enumerate(fids):
                first[k, j] = pin.updateFramePlacement(model, data, fid).translation
                J[k, j] = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
        return first, J
    # Pinocchio's LOCAL_WORLD_ALIGNED velocity derivatives are not those of the world velocity
    # of the origin (they differ by 0.2 on the UR5 against finite differences); the LOCAL
    # ones are: pdot = R v_local, so dpdot/dq_i = R dv_local/dq_i + omega_i x pdot with
    # omega_i the world angular Jacobian column (dR/dq_i = [omega_i]x R).
    dq = np.empty((K, F, 3, nq))
    zero = np.zeros(nq)
    for k in range(K):
        pin.computeForwardKinematicsDerivatives(model, data, Q[k], V[k], zero)
        for j, fid in enumerate(fids):
            d_dq = pin.getFrameVelocityDerivatives(model, data, fid, _LOCAL)[0]
            R = pin.updateFramePlacement(model, data, fid).rotation
            Jw = pin.getFrameJacobian(model, data, fid, _LWA)
            pdot = pin.getFrameVelocity(model, data, fid, _LWA).linear
            first[k, j] = pdot
            x, y, z = pdot
            skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
            dq[k, j] = R @ d_dq[:3] - skew @ Jw[3:]  # omega_i x pdot = -[pdot]x omega_i
            J[k, j] = Jw[:3]
    return first, dq, J


def inverse_kinematics(
    model: ArmModel,
    target,
    frame: str | None = None,
    q0=None,
    *,
    bounds=None,
    tol: float = 1e-10,
    max_iter: int = 200,
    restarts: int = 8,
    seed: int = 0,
) -> np.ndarray:
    """Joint positions ``q`` [rad or m] that put ``frame``'s origin at ``target`` [m].

    Damped least squares: at each iterate the step ``J' (J J' + lam^2 I)^-1 (target - p)``,
    shortened to 0.5 (rad or m) when longer and clipped into the bounds, is taken when it
    reduces the distance (then ``lam`` shrinks), else ``lam`` grows (Levenberg-Marquardt).
    The first start is ``q0`` (default: zero, clipped into the bounds); when it does not
    reach the target, ``restarts`` more starts drawn uniformly in the bounds (angles in
    ``[-pi, pi]`` where a joint is unbounded) from a generator seeded by ``seed``, so the
    result is the same at every call.  The first start that reaches ``tol`` gives the answer.

    Parameters
    ----------
    model : ArmModel
    target : (3,) world position [m]
    frame : str, optional
        Frame name (default the model's end effector ``model.ee_frame``).
    q0 : (nq,), optional
        First start [rad or m].
    bounds : (lower, upper), optional
        Position bounds [rad or m] (default ``model.position_lower``, ``position_upper``).
    tol : float
        Distance [m] at which the target counts as reached.
    max_iter, restarts, seed : int
        Iterations per start, starts after the first, seed of the starts.

    Raises
    ------
    ProblemError
        No start reached the target (out of reach, or blocked by the bounds); the message says
        how far the closest point found is.
    InputError
        Bad target, q0, bounds or frame.
    """
    target = as_vector(target, 3, "target")
    ids, _ = model.frame_ids(frame)
    name = model.frame_names[ids[0]]
    tol = as_scalar(tol, "tol")
    if tol <= 0:
        raise InputError(f"tol must be positive, got {tol}")
    max_iter, restarts = as_count(max_iter, "max_iter"), as_count(restarts, "restarts", 0)
    lo, hi = _bounds(model, bounds)
    start = np.zeros(model.nq) if q0 is None else as_vector(q0, model.nq, "q0")
    rng = np.random.default_rng(as_count(seed, "seed", 0))
    box_lo, box_hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    best_q, best = None, np.inf
    for attempt in range(restarts + 1):
        if attempt:
            start = rng.uniform(box_lo, box_hi)
        q, dist = _solve(model, ids, target, np.clip(start, lo, hi), lo, hi, tol, max_iter)
        if dist <= tol:
            return q
        if best_q is None or dist < best:
            best_q, best = q, dist
    raise ProblemError(
        f"frame {name!r} of {model.name} cannot reach target {target.tolist()} [m] within the "
        f"position limits: the closest point found is {best:.6g} m away (at q = "
        f"{np.round(best_q, 6).tolist()}, best of {restarts + 1} starts)"
    )


def _bounds(model: ArmModel, bounds) -> tuple[np.ndarray, np.ndarray]:
    if bounds is None:
        lo, hi = np.asarray(model.position_lower, float), np.asarray(model.position_upper, float)
    else:
        if isinstance(bounds, (str, bytes)) or len(bounds) != 2:
            raise InputError("bounds must be a pair (lower, upper) of joint-position arrays")
        lo, hi = as_float_array(bounds[0], "lower"), as_float_array(bounds[1], "upper")
        if lo.ndim == 0:
            lo = np.full(model.nq, float(lo))
        if hi.ndim == 0:
            hi = np.full(model.nq, float(hi))
        if lo.shape != (model.nq,) or hi.shape != (model.nq,):
            raise InputError(
                f"bounds must be two arrays of shape ({model.nq},), got {lo.shape}, {hi.shape}"
            )
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise InputError(f"bounds must satisfy lower <= upper, got {lo.tolist()}, {hi.tolist()}")
    return lo, hi


def _distance(e: np.ndarray) -> float:
    """``|e|`` without overflow (a target 1e300 m away is 1e300 m away, not inf)."""
    with np.errstate(over="ignore"):
        d = float(np.linalg.norm(e))
    return d if math.isfinite(d) else math.hypot(*(float(v) for v in e))


def _solve(model, ids, target, q, lo, hi, tol, max_iter) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt from ``q``: the last iterate and its distance to ``target`` [m]."""
    lam2 = 1e-4
    p, J = (a[0, 0] for a in model._frame_terms(q[None], ids, 1))
    dist = _distance(target - p)
    for _ in range(max_iter):
        if dist <= tol:
            break
        e = target - p
        # the direction only matters beyond the longest step: scale e so that J'(JJ' + l I)^-1 e
        # cannot overflow for a target far out of reach
        e = e * min(1.0, 1e6 / dist)
        step = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), e)
        size = float(np.linalg.norm(step))
        if size > _MAX_STEP:  # near a singularity the step is long: stay near the start
            step *= _MAX_STEP / size
        q_new = np.clip(q + step, lo, hi)
        p_new, J_new = (a[0, 0] for a in model._frame_terms(q_new[None], ids, 1))
        dist_new = _distance(target - p_new)
        if dist_new < dist:
            q, p, J, dist = q_new, p_new, J_new, dist_new
            lam2 = max(lam2 / 9.0, 1e-14)
        else:
            lam2 *= 25.0
            if lam2 > 1e12:  # no step in any direction reduces the distance: a minimum
                break
    return q, dist
