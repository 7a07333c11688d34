"""The controller's model over a stretch of piecewise-constant inputs, with its Jacobian: what
the filter predicts between two measurements and over a computation delay.

A stretch is a list of *pieces*: inputs ``U (s, nu)`` [Nm], each held for ``durations[i]``
[s].  The model input is ``u + d`` (an input disturbance ``d``, zero without one), and the map
of ``[x, d]`` over the stretch is the integrator step of the controller's OCP applied piece by
piece (its step kernel: the same generated C as the OCP's dynamics, with each piece's length as
the interval length).  Its Jacobian chains the step's exact sensitivities,
``A = Fx_s ... Fx_1`` and ``A_d = sum_i Fx_s ... Fx_(i+1) Fu_i``.
"""

from __future__ import annotations

import numpy as np

from ..dynamics.kernels import StepKernel

MIN_PIECE = 1e-12
"""Pieces shorter than this [s] are dropped (a delay of 0, a piece ending on a grid point)."""


def pieces(U: np.ndarray, h: float, start: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """The pieces of a sent input sequence that act on ``[start, start + length)``.

    ``U (m, nu)`` holds input ``i`` on ``[i h, (i + 1) h)`` after the sequence began, and its
    last input from ``(m - 1) h`` on until the next sequence arrives.  Returns ``(inputs
    (s, nu), durations (s,))``.
    """
    m = U.shape[0]
    end = start + length
    rows, durations = [], []
    t = start
    while t < end - MIN_PIECE:
        i = min(int(np.floor(t / h + 1e-9)), m - 1)
        stop = end if i == m - 1 else min(end, (i + 1) * h)
        if stop - t > MIN_PIECE:
            rows.append(i)
            durations.append(stop - t)
        t = stop
    return U[rows].reshape(len(rows), U.shape[1]), np.array(durations, dtype=float)


def propagate(
    kernel: StepKernel, x: np.ndarray, d: np.ndarray | None, U: np.ndarray, durations: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x_end, A, A_d)``: the state after the pieces ``(U, durations)`` from ``x`` with the
    model input ``U + d`` (``d`` None: no disturbance), and its derivatives with respect to
    ``x`` ``(nx, nx)`` and to ``d`` ``(nx, nu)`` (zeros without pieces or disturbance).

    Two kernel calls: the rollout of the pieces, then the sensitivities at its states.
    """
    nx, nu = kernel.nx, kernel.nu
    A, A_d = np.eye(nx), np.zeros((nx, nu))
    if durations.size == 0:
        return np.array(x, dtype=float), A, A_d
    V = np.ascontiguousarray(U if d is None else U + d, dtype=float)
    h = np.ascontiguousarray(durations, dtype=float)
    X = kernel.rollout(np.ascontiguousarray(x, dtype=float), V, h)
    _, Fx, Fu, _ = kernel.sensitivities(X[:-1], V, h)
    for Fx_i, Fu_i in zip(Fx, Fu, strict=True):
        A = Fx_i @ A
        A_d = Fx_i @ A_d + Fu_i
    return X[-1].copy(), A, A_d
