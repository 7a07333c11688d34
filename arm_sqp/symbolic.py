"""Symbolic rigid-body dynamics of an :class:`~arm_sqp.Arm` in CasADi SX, from Pinocchio's data.

The recursive Newton-Euler algorithm (RNEA, in Pinocchio's conventions) is written out
over the *reduced* ``pin.Model`` that :class:`~arm_sqp.Arm` integrates: its joint placements,
joint axes, link inertias, armature and gravity.  Locked joints are therefore reproduced
exactly as Pinocchio's ``buildReducedModel`` merged them (bodies fused, placements composed at
the reference configuration), and armature enters as in ``pin.aba`` (added to the diagonal of
the mass matrix).

Why not a library: ``pinocchio.casadi`` is not in the PyPI ``pin`` wheels.  adam-robotics 0.5
(CasADi backend) matches Pinocchio on the two-link arm, UR5 and Z1 (M and bias forces to
1e-15) but fails on the Panda with its finger joints locked (``crba``: "Matrix product with
incompatible dimensions. Lhs is 6x6 and rhs is 12x1"), ignores ``<armature>`` and can hold a
non-listed joint only at zero, not at a user's reference configuration.  The pass below reads
the model Pinocchio itself integrates, so none of those differences can arise; it is held
against ``pin.aba`` and ``pin.computeABADerivatives`` on every build
(:mod:`arm_sqp.compiled`).

Spatial vectors are ``[linear; angular]`` (Pinocchio's order); a joint's placement in its
parent's frame is ``jointPlacements[i] * M_J(q_i)`` with ``M_J`` a rotation about (revolute)
or a translation along (prismatic) the joint axis.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from .errors import ModelError


def _skew(p) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -p[2], p[1]),
        ca.horzcat(p[2], 0, -p[0]),
        ca.horzcat(-p[1], p[0], 0),
    )


def _cross_motion(v: ca.SX, m: ca.SX) -> ca.SX:
    """Spatial motion cross product ``v x m`` of ``[linear; angular]`` vectors."""
    lin, ang = v[:3], v[3:]
    return ca.vertcat(ca.cross(ang, m[:3]) + ca.cross(lin, m[3:]), ca.cross(ang, m[3:]))


def _cross_force(v: ca.SX, f: ca.SX) -> ca.SX:
    """Spatial force cross product ``v x* f``."""
    lin, ang = v[:3], v[3:]
    return ca.vertcat(ca.cross(ang, f[:3]), ca.cross(ang, f[3:]) + ca.cross(lin, f[:3]))


def _spatial_inertia(inertia: pin.Inertia) -> np.ndarray:
    """6x6 spatial inertia about the body frame's origin, ``[linear; angular]`` order."""
    m, c, Ic = float(inertia.mass), np.asarray(inertia.lever), np.asarray(inertia.inertia)
    cx = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:] = -m * cx
    out[3:, :3] = m * cx
    out[3:, 3:] = Ic - m * cx @ cx
    return out


def joint_axes(model: pin.Model) -> list[tuple[str, np.ndarray]]:
    """``(kind, unit axis)`` per joint, ``kind`` ``"revolute"`` or ``"prismatic"``.

    Read from the joint's motion subspace, which is constant in the joint frame for every
    1-DoF joint :class:`~arm_sqp.Arm` accepts.  Anything else (helical, ...) is refused.
    """
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    out = []
    for i in range(1, model.njoints):
        S = np.asarray(data.joints[i].S).reshape(6)
        lin, ang = S[:3], S[3:]
        if model.joints[i].nv != 1 or (np.any(lin) and np.any(ang)):
            raise ModelError(
                f"joint {model.names[i]!r} ({model.joints[i].shortname()}) has no symbolic "
                "model: only revolute and prismatic joints are supported"
            )
        out.append(("prismatic", lin) if np.any(lin) else ("revolute", ang))
    return out


def _joint_placement(model: pin.Model, i: int, kind: str, axis: np.ndarray, qi):
    """``(R, p)`` of joint ``i``'s frame in its parent joint's frame at angle/offset ``qi``."""
    M0 = model.jointPlacements[i]
    R0, p0 = ca.DM(M0.rotation), ca.DM(M0.translation)
    if kind == "prismatic":
        return R0, p0 + R0 @ ca.DM(axis) * qi
    K = _skew(ca.DM(axis))
    RJ = ca.DM.eye(3) + ca.sin(qi) * K + (1 - ca.cos(qi)) * (K @ K)
    return R0 @ RJ, p0


def inverse_dynamics(model: pin.Model, q: ca.SX, v: ca.SX, a: ca.SX) -> ca.SX:
    """Joint torques ``tau = M(q) a + b(q, v)`` [Nm or N] by RNEA, as SX, *without* armature.

    Equal to ``pin.rnea(model, data, q, v, a) - model.armature * a`` (gravity included).
    """
    axes = joint_axes(model)
    nj = model.njoints
    parents = [int(p) for p in model.parents]
    X, S, f = [None] * nj, [None] * nj, [None] * nj
    vel, acc = [None] * nj, [None] * nj
    vel[0] = ca.SX.zeros(6)
    acc[0] = ca.SX(ca.DM(np.concatenate([-np.asarray(model.gravity.linear), np.zeros(3)])))
    for i in range(1, nj):
        kind, axis = axes[i - 1]
        iv = model.joints[i].idx_v
        R, p = _joint_placement(model, i, kind, axis, q[iv])
        Rt = R.T  # motion transform parent -> child: [[R', -R' [p]x], [0, R']]
        X[i] = ca.vertcat(ca.horzcat(Rt, -Rt @ _skew(p)), ca.horzcat(ca.SX.zeros(3, 3), Rt))
        zero = np.zeros(3)
        S[i] = ca.DM(np.concatenate([axis, zero] if kind == "prismatic" else [zero, axis]))
        vJ = S[i] * v[iv]
        vel[i] = X[i] @ vel[parents[i]] + vJ
        acc[i] = X[i] @ acc[parents[i]] + S[i] * a[iv] + _cross_motion(vel[i], vJ)
        inertia = ca.DM(_spatial_inertia(model.inertias[i]))
        f[i] = inertia @ acc[i] + _cross_force(vel[i], inertia @ vel[i])
    tau = [None] * model.nv
    for i in range(nj - 1, 0, -1):
        tau[model.joints[i].idx_v] = S[i].T @ f[i]
        if parents[i] > 0:
            f[parents[i]] = f[parents[i]] + X[i].T @ f[i]
    return ca.vertcat(*tau)


def dynamics_functions(model: pin.Model) -> tuple[ca.Function, ca.Function]:
    """CasADi functions from which the forward dynamics and its Jacobians follow.

    Returns
    -------
    dyn : ``(q, v) -> (M, b)``: the mass matrix ``M(q)`` with the armature on its diagonal
        [kg m^2] and the bias ``b(q, v) = C(q, v) v + G(q)`` [Nm], so ``ddq = M^-1 (tau - b)``.
    dyn_jac : ``(q, v, a) -> (Jq, Jv)``: the transposes of ``d tau / dq`` and ``d tau / dv`` of
        the inverse dynamics at acceleration ``a`` (column-major storage is then row by row).
        At ``a = ddq``: ``d ddq / dq = -M^-1 dtau/dq``, ``d ddq / dv = -M^-1 dtau/dv`` and
        ``d ddq / dtau = M^-1`` (Pinocchio's ``computeABADerivatives`` uses the same identity).

    Differentiating the inverse dynamics rather than the articulated-body algorithm gives a
    quarter of the generated code (panda: 13k against 47k instructions), which is what the
    C compiler's time grows with.
    """
    n = model.nv
    q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
    tau = inverse_dynamics(model, q, v, a)
    zeros = ca.SX.zeros(n)
    M = ca.substitute(ca.jacobian(tau, a), ca.vertcat(v, a), ca.vertcat(zeros, zeros))
    M = ca.densify(M + ca.diag(ca.DM(np.asarray(model.armature, dtype=float))))
    b = ca.substitute(tau, a, zeros)
    Jq = ca.densify(ca.jacobian(tau, q))
    Jv = ca.densify(ca.jacobian(tau, v))
    dyn = ca.Function("arm_dyn", [q, v], [M, b])
    dyn_jac = ca.Function("arm_dyn_jac", [q, v, a], [Jq.T, Jv.T])
    return dyn, dyn_jac
