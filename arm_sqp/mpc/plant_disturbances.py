"""Disturbances of arm_sqp's own plant: a payload on the end effector, joint viscous and
Coulomb friction (MuJoCo's plant models the same ones in :mod:`arm_sqp.model.mujoco_model`).

Payload: a point mass ``m`` at ``offset`` in the end-effector frame, added to the spatial
inertia of the joint that carries the frame (:func:`with_payload`): the plant's Pinocchio
model is a copy with that inertia, the controller's model is untouched.

Viscous friction ``tau_v = -D dq`` enters the ODE that RK4 integrates
(:class:`DampedDynamics`: ABA at the torque ``u - D dq``).

Coulomb friction is exact, set-valued: ``tau_c in -F_c Sign(dq)`` with ``Sign(0) = [-1, 1]``,
so a joint sticks while the other torques on it stay within ``F_c`` (stiction) and slides
against ``F_c`` otherwise.  A smoothed law ``F_c tanh(dq / v_s)`` would be an ODE but not
this physics: near rest it is a viscous term ``F_c / v_s``, which holds nothing (a loaded
joint creeps), and it is stiff (RK4 is stable only for steps below about
``2.8 v_s m / F_c``: microseconds for a light wrist and ``v_s`` small enough to stick).  So
each plant step of length ``dt`` is a predictor and a corrector (the time-stepping of Moreau
and of MuJoCo for the friction, RK4 for the rest):

1. RK4 of everything else from ``(q, dq)`` gives ``(q*, dq*)``; the friction impulse over the
   step is then found implicitly,

       dq+ = argmin_w  1/2 (w - dq*)' M(q*) (w - dq*) + dt F_c' |w|,   z = M(q*) (dq* - dq+),

   i.e. ``M (dq+ - dq*) in -dt F_c Sign(dq+)``: a joint with ``dq+ = 0`` sticks, the others
   slide with ``z_i = dt F_c,i sign(dq+_i)``;
2. RK4 again from ``(q, dq)`` with the constant torque ``-z / dt`` added; a joint that
   sticks ends the step at rest, at ``q_i + dt dq_i / 2`` (slowed down evenly; a joint at
   rest stays where it is).

A sliding joint so gets the dry-friction torque as part of the integrated ODE (RK4 accurate
while its direction does not change within the step), a sticking joint does not move, and a
change between the two is resolved to within one step.  :func:`coulomb_velocity` solves the
implicit step exactly (which joints stick by an active-set iteration; its dual, a bounded
least-squares problem in the impulses ``z in [-dt F_c, dt F_c]``, as the fallback).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..model.arm import Arm
from ..model.base import ArmModel


def with_payload(model: ArmModel, mass: float, offset=(0.0, 0.0, 0.0)) -> Arm:
    """A copy of ``model`` carrying a point mass ``mass`` [kg] at ``offset`` [m] in its
    end-effector frame (``model.ee_frame``).  Raises InputError for a model without a
    Pinocchio model (the closed form)."""
    if not isinstance(model, Arm):
        raise InputError(
            f"a payload needs a URDF arm (Pinocchio model) to carry it; {model.name} is "
            f"{type(model).__name__}: load the arm from a URDF or a robot name"
        )
    pm = model.model.copy()
    frame = pm.frames[model.ee_frame_id]
    point = pin.Inertia(float(mass), np.asarray(offset, float), np.zeros((3, 3)))
    pm.inertias[frame.parentJoint] = pm.inertias[frame.parentJoint] + frame.placement.act(point)
    return model.with_model(pm, f"{model.name} + {mass:g} kg payload")


class DampedDynamics:
    """The state derivative of ``model`` with viscous joint friction ``viscous`` [Nm s/rad]:
    ABA at the torque ``u - viscous * dq`` (what :class:`~arm_sqp.dynamics.integrators.
    Integrator` steps call, ``_f``)."""

    def __init__(self, model: ArmModel, viscous: np.ndarray) -> None:
        self.model, self.viscous, self.nq = model, np.asarray(viscous, float), model.nq

    def _f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.model._f(x, u - self.viscous * x[:, self.nq :])


def coulomb_velocity(
    M: np.ndarray, v: np.ndarray, impulse: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The velocity after a dry-friction impulse, and the impulse: ``w = argmin_w 1/2 (w - v)'
    M (w - v) + impulse' |w|`` and ``z = M (v - w)`` (``impulse = dt F_c >= 0`` per joint,
    ``M`` symmetric positive definite).

    Optimality: ``z_i = impulse_i sign(w_i)`` where ``w_i != 0``, ``|z_i| <= impulse_i`` where
    ``w_i = 0``.  Solved by guessing which joints stick (``w_i = 0``) and which way the others
    slide, solving the linear system of that guess and correcting the joints that violate
    optimality (a primal-dual active-set iteration, from the guess "a joint sticks when its
    own impulse ``(M v)_i`` is within its bound"); if that does not settle within ``2 n + 2``
    guesses, the dual bounded least-squares problem by scipy's BVLS.  Sticking joints get
    ``w_i = 0`` exactly.
    """
    rough = impulse > 0
    if not rough.any():
        return v.copy(), np.zeros_like(v)
    Mv = M @ v
    stuck, sign = rough & (np.abs(Mv) <= impulse), np.sign(v)
    tol = 1e-12 * (1.0 + np.abs(Mv))
    for _ in range(2 * v.size + 2):
        free = ~stuck
        z = np.where(rough & free, impulse * sign, 0.0)
        w = np.zeros_like(v)
        w[free] = np.linalg.solve(M[np.ix_(free, free)], (Mv - z)[free])
        z[stuck] = (Mv - M @ w)[stuck]
        bad_stuck = stuck & (np.abs(z) > impulse + tol)
        bad_slide = rough & free & (np.sign(w) != sign)
        if not (bad_stuck.any() or bad_slide.any()):
            return w, z
        sign = np.where(bad_stuck, np.sign(z), sign)
        stuck = (stuck & ~bad_stuck) | bad_slide
    return _coulomb_bvls(M, v, Mv, impulse)


def _coulomb_bvls(M, v, Mv, impulse) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coulomb_velocity` by its dual: min over ``z_S in [-impulse_S, impulse_S]`` of
    ``1/2 (M v - E z_S)' M^-1 (M v - E z_S)``, a bounded least-squares problem (``M = L L'``)."""
    from scipy.linalg import solve_triangular
    from scipy.optimize import lsq_linear

    S = np.flatnonzero(impulse > 0)
    L = np.linalg.cholesky(M)
    E = np.zeros((v.size, S.size))
    E[S, np.arange(S.size)] = 1.0
    A = solve_triangular(L, E, lower=True)
    b = solve_triangular(L, Mv, lower=True)
    sol = lsq_linear(A, b, bounds=(-impulse[S], impulse[S]), method="bvls", tol=1e-14)
    z = E @ sol.x
    w = v - np.linalg.solve(M, z)
    w[S[np.abs(w[S]) <= 1e-12 * (1.0 + np.abs(v[S]))]] = 0.0  # stuck joints rest exactly
    return w, z
