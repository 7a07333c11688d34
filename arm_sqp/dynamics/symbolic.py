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
(:mod:`arm_sqp.dynamics.compiled`).

Spatial vectors are ``[linear; angular]`` (Pinocchio's order); a joint's placement in its
parent's frame is ``jointPlacements[i] * M_J(q_i)`` with ``M_J`` a rotation about (revolute)
or a translation along (prismatic) the joint axis.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from ..errors import ModelError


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


def _snap(values) -> ca.DM:
    """Constant ``values`` with entries below 1e-14 in magnitude set to exactly zero.

    Rotations from URDF ``rpy`` angles such as pi/2 carry entries like 6e-17 where the exact
    value is 0; exact zeros let CasADi drop the products they are part of (the generated code
    shrinks by about a third on the Panda).  The change is at rounding level, far below the
    check against Pinocchio.
    """
    arr = np.array(values, dtype=float)
    arr[np.abs(arr) < 1e-14] = 0.0
    return ca.DM(arr)


def _joint_rotation(axis: np.ndarray, qi) -> ca.SX:
    """Rotation by ``qi`` about the unit ``axis`` (exact entries for coordinate axes)."""
    c, s = ca.cos(qi), ca.sin(qi)
    k = np.flatnonzero(axis)
    if len(k) == 1 and abs(axis[k[0]]) == 1.0:
        i, j = [(1, 2), (2, 0), (0, 1)][k[0]]  # the plane the axis turns
        s = s * axis[k[0]]
        R = ca.SX.eye(3)
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        return R
    K = _skew(ca.DM(axis))
    return ca.DM.eye(3) + s * K + (1 - c) * (K @ K)


def _inv_motion(R, p, m):
    """Motion ``m`` of the parent frame expressed in a child frame placed at ``(R, p)``."""
    lin, ang = m[:3], m[3:]
    return ca.vertcat(R.T @ (lin - ca.cross(p, ang)), R.T @ ang)


def _act_force(R, p, f):
    """Force ``f`` of a child frame placed at ``(R, p)`` expressed in the parent frame."""
    Rf = R @ f[:3]
    return ca.vertcat(Rf, R @ f[3:] + ca.cross(p, Rf))


def inverse_dynamics(model: pin.Model, q: ca.SX, v: ca.SX, a: ca.SX) -> ca.SX:
    """Joint torques ``tau = M(q) a + b(q, v)`` [Nm or N] by RNEA, as SX, *without* armature.

    Equal to ``pin.rnea(model, data, q, v, a) - model.armature * a`` (gravity included).
    A joint's frame is placed at ``jointPlacements[i] * M_J(q_i)``; the constant placement
    and the joint's own motion are applied one after the other, so the constant part keeps
    its exact zeros.
    """
    axes = joint_axes(model)
    nj = model.njoints
    parents = [int(p) for p in model.parents]
    frames, S, f = [None] * nj, [None] * nj, [None] * nj
    vel, acc = [None] * nj, [None] * nj
    vel[0] = ca.SX.zeros(6)
    acc[0] = ca.SX(ca.DM(np.concatenate([-np.asarray(model.gravity.linear), np.zeros(3)])))
    zero3 = ca.DM.zeros(3)
    for i in range(1, nj):
        kind, axis = axes[i - 1]
        iv = model.joints[i].idx_v
        M0 = model.jointPlacements[i]
        R0, p0 = _snap(M0.rotation), _snap(M0.translation)
        if kind == "prismatic":
            RJ, pJ = ca.DM.eye(3), ca.DM(axis) * q[iv]
            S[i] = ca.DM(np.concatenate([axis, np.zeros(3)]))
        else:
            RJ, pJ = _joint_rotation(axis, q[iv]), zero3
            S[i] = ca.DM(np.concatenate([np.zeros(3), axis]))
        frames[i] = (R0, p0, RJ, pJ)

        def to_child(m, R0=R0, p0=p0, RJ=RJ, pJ=pJ):
            return _inv_motion(RJ, pJ, _inv_motion(R0, p0, m))

        vJ = S[i] * v[iv]
        vel[i] = to_child(vel[parents[i]]) + vJ
        acc[i] = to_child(acc[parents[i]]) + S[i] * a[iv] + _cross_motion(vel[i], vJ)
        inertia = _snap(_spatial_inertia(model.inertias[i]))
        f[i] = inertia @ acc[i] + _cross_force(vel[i], inertia @ vel[i])
    tau = [None] * model.nv
    for i in range(nj - 1, 0, -1):
        tau[model.joints[i].idx_v] = S[i].T @ f[i]
        if parents[i] > 0:
            R0, p0, RJ, pJ = frames[i]
            f[parents[i]] = f[parents[i]] + _act_force(R0, p0, _act_force(RJ, pJ, f[i]))
    return ca.vertcat(*tau)


def dynamics_functions(model: pin.Model) -> tuple[ca.Function, ca.Function]:
    """CasADi functions from which the forward dynamics and its Jacobians follow.

    Returns
    -------
    dyn : ``(q, v) -> (M, b)``: the mass matrix ``M(q)`` with the armature on its diagonal
        [kg m^2] and the bias ``b(q, v) = C(q, v) v + G(q)`` [Nm], so ``ddq = M^-1 (tau - b)``.
    dyn_jac : ``([q, v], a) -> J'``: the transpose of ``d tau / d[q, v]`` of the inverse
        dynamics at acceleration ``a``, shape ``(2 nv, nv)`` (its column-major storage is the
        Jacobian row by row).  At ``a = ddq``: ``d ddq / d[q, v] = -M^-1 d tau / d[q, v]`` and
        ``d ddq / d tau = M^-1`` (the identity Pinocchio's ``computeABADerivatives`` uses).

    Differentiating the inverse dynamics in reverse mode rather than the articulated-body
    algorithm gives a sixth of the generated code (Panda: 7.8k against 47k instructions),
    which is what the C compiler's time grows with.
    """
    n = model.nv
    q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
    qv = ca.vertcat(q, v)
    tau = inverse_dynamics(model, q, v, a)
    zeros = ca.SX.zeros(n)
    M = ca.substitute(ca.jacobian(tau, a), ca.vertcat(v, a), ca.vertcat(zeros, zeros))
    M = ca.densify(M + ca.diag(ca.DM(np.asarray(model.armature, dtype=float))))
    b = ca.substitute(tau, a, zeros)
    rnea = ca.Function("rnea", [qv, a], [tau], {"ad_weight": 1, "ad_weight_sp": 1})
    J = ca.densify(rnea.jacobian()(qv, a, tau)[0])  # reverse mode: fewer instructions
    dyn = ca.Function("arm_dyn", [q, v], [M, b])
    dyn_jac = ca.Function("arm_dyn_jac", [qv, a], [J.T])
    return dyn, dyn_jac
