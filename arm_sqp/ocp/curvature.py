"""Curvature of the multiple-shooting dynamics for the SQP's exact (Lagrangian) Hessian mode.

The dynamics rows ``c_k = x_{k+1} - F(x_k, u_k, h_k)`` are the only constraints whose
curvature the exact mode adds (see :mod:`arm_sqp.sqp.solver`, "Hessian"): the path
constraints' is omitted, and the cost terms contribute their Gauss-Newton blocks.

Two ways to the stage blocks: the exact Hessian generated as C
(:mod:`arm_sqp.dynamics.c_hessian`), one call for all intervals, used where the model is
compiled and that C is small (it is then cheaper than the differences and free of their
~1e-6 relative error); otherwise forward differences of the exact sensitivities
(:func:`fd_dynamics_curvature`: the interpreted model, no compiler, or a large generated
Hessian that would cost more than the ``nb`` sensitivity batches it replaces).
"""

from __future__ import annotations

import numpy as np

from ..dynamics.c_hessian import stage_hessian


def dynamics_curvature(
    ms, z: np.ndarray, y_cont: np.ndarray, lin, rel_step: float = 1e-6, *, compiled: bool = True
) -> np.ndarray:
    """Stage blocks of ``sum_k y_k' d^2 c_k`` (``c_k = x_{k+1} - F_k``), shape (N, nb, nb).

    On a compiled kernel (and ``compiled``) the generated exact Hessian of
    :mod:`arm_sqp.dynamics.c_hessian`, one call for all intervals; otherwise (the
    interpreted model, no compiler) forward differences of the exact first derivatives
    ``J_k' y_k`` along each stage variable, evaluated for all intervals in one batch.
    """
    X, U = z[ms.ix[:-1]], z[ms.iu]
    h = ms.interval_lengths(z)
    hess = stage_hessian(ms.kernel) if compiled else None
    if hess is not None:
        return -_stage_blocks(ms, hess(X, U, h, y_cont))
    return fd_dynamics_curvature(ms, X, U, h, y_cont, lin, rel_step)


def _stage_blocks(ms, H: np.ndarray) -> np.ndarray:
    """Blocks over ``[x, h, u]`` as blocks over the stage variables ``[x, (T), u]``."""
    nx = ms.nx
    if not ms.free_time:
        keep = np.r_[0:nx, nx + 1 : H.shape[1]]
        return H[:, keep[:, None], keep]
    scale = np.ones(H.shape[1])
    scale[nx] = 1.0 / ms.N  # h = T / N
    return H * scale[:, None] * scale


def fd_dynamics_curvature(ms, X, U, h, y_cont, lin, rel_step: float = 1e-6) -> np.ndarray:
    """:func:`dynamics_curvature` by forward differences (the fallback; ~1e-6 relative error)."""
    N, nx, nu, nb = ms.N, ms.nx, ms.nu, ms.nb
    # stage variables (x, T, u) and their steps
    W = np.concatenate([X, (h * N)[:, None], U] if ms.free_time else [X, U], axis=1)
    step = rel_step * np.maximum(1.0, np.abs(W))  # (N, nb)
    Xp = np.repeat(X[None], nb, axis=0)  # (nb, N, nx)
    Up = np.repeat(U[None], nb, axis=0)
    hp = np.repeat(h[None], nb, axis=0)
    for j in range(nb):
        if j < nx:
            Xp[j, :, j] += step[:, j]
        elif ms.free_time and j == nx:
            hp[j] += step[:, j] / N
        else:
            Up[j, :, j - ms.na] += step[:, j]
    _, Fx, Fu, Fh = ms.kernel.sensitivities(Xp.reshape(-1, nx), Up.reshape(-1, nu), hp.reshape(-1))
    Fx, Fu, Fh = Fx.reshape(nb, N, nx, nx), Fu.reshape(nb, N, nx, nu), Fh.reshape(nb, N, nx)
    base = _stage_grad(ms, lin.Fx, lin.Fu, lin.Ft, y_cont)  # (N, nb)
    # all nb perturbed gradients in one batch: (nb * N, nb), row j * N + k
    G = _stage_grad(
        ms,
        Fx.reshape(nb * N, nx, nx),
        Fu.reshape(nb * N, nx, nu),
        Fh.reshape(nb * N, nx) / N,
        np.tile(y_cont, (nb, 1)),
    ).reshape(nb, N, nb)
    H = ((G - base) / step.T[:, :, None]).transpose(1, 2, 0)  # H[k, :, j]
    H = 0.5 * (H + H.transpose(0, 2, 1))
    return -H


def _stage_grad(ms, Fx, Fu, Ft, y) -> np.ndarray:
    """``[Fx, (Ft), Fu]' y`` per interval: gradient of ``y_k' F_k`` wrt stage variables."""
    parts = [np.einsum("nij,ni->nj", Fx, y)]
    if ms.free_time:
        parts.append(np.einsum("ni,ni->n", Ft, y)[:, None])
    parts.append(np.einsum("nij,ni->nj", Fu, y))
    return np.concatenate(parts, axis=1)
