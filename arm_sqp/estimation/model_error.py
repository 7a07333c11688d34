"""The true model error as an input disturbance: the torque offset with which the controller's
model reproduces the plant's motion, the quantity the filter's ``d`` estimates.

At a state ``x = [q, dq]`` under the input ``u`` the plant accelerates with
``ddq_p = FD_plant(q, dq, u)``; the controller's model accelerates the same way exactly when it
gets ``u + d`` with

    d(x, u) = ID_model(q, dq, ddq_p) - u = B_m(q) ddq_p + C_m(q, dq) dq + G_m(q) - u,

its inverse dynamics at the plant's acceleration.  At rest at the goal this is
``G_m(q_g) - G_plant(q_g)`` (constant: what offset-free control needs); while the arm moves it
changes with the state and the input, which a constant-disturbance model follows only with the
lag its random walk allows.  It is the continuous-time error: the filter's ``d`` also absorbs
what the controller's integrator step misses against the plant's finer integration (small at
rest, where the step is exact up to the rounding of a constant).
"""

from __future__ import annotations

import numpy as np

from ..model.base import ArmModel


def input_model_error(plant: ArmModel, model: ArmModel, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """``d(x_k, u_k)`` [Nm] of the module docstring for states ``X (K, nx)`` and inputs
    ``U (K, nu)``: shape ``(K, nq)``."""
    X, U = np.atleast_2d(np.asarray(X, float)), np.atleast_2d(np.asarray(U, float))
    nq = plant.nq
    if X.shape[0] == 0:
        return np.zeros((0, nq))
    acc = np.atleast_2d(plant.forward_dynamics(X[:, :nq], X[:, nq:], U))
    return np.array([
        model.inverse_dynamics(x[:nq], x[nq:], a) - u for x, a, u in zip(X, acc, U, strict=True)
    ])  # fmt: skip
