"""Explicit Runge-Kutta steps with exact sensitivities, batched over shooting intervals.

One *interval* of length ``h`` is ``substeps`` equal steps of ``dt = h / substeps`` with the
input held constant (piecewise-constant control, as in the report).  For a step

    k_i = f(x + dt * sum_j a_ij k_j, u),        x+ = x + dt * sum_i b_i k_i

the sensitivities follow by differentiating the stages in order (forward mode), so they are the
exact derivatives of the discrete map, not of the ODE:

    dk_i/dx = A_i (I + dt sum_j a_ij dk_j/dx)
    dk_i/du = A_i dt sum_j a_ij dk_j/du + B_i
    dk_i/ddt = A_i (sum_j a_ij k_j + dt sum_j a_ij dk_j/ddt)

with ``A_i, B_i`` the model's Jacobians at stage i.  Substeps chain by the product rule; the
derivative with respect to the interval length is ``d/dh = (1/substeps) d/ddt`` accumulated
over the substeps (used by free-final-time problems, where ``h = t_f / N``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.base import ArmModel, as_batch, as_count

_TABLEAUS: dict[str, tuple[tuple[tuple[float, ...], ...], tuple[float, ...], int]] = {
    # name: (a rows for stages 2.., b weights, order)
    "euler": ((), (1.0,), 1),
    "heun": (((1.0,),), (0.5, 0.5), 2),
    "rk4": (((0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6), 4),
}

INTEGRATORS = tuple(_TABLEAUS)
"""Names accepted by :func:`get_integrator`."""
INTEGRATOR_LABELS = {"euler": "Euler", "heun": "Heun", "rk4": "RK4"}
"""How each integrator is written in titles, labels and tables (options stay lower case)."""


@dataclass(frozen=True)
class Integrator:
    """An explicit Runge-Kutta scheme applied ``substeps`` times per interval.

    Parameters
    ----------
    name : {"euler", "heun", "rk4"}
        Explicit Euler (order 1), Heun's explicit trapezoid (order 2) or classic RK4 (order 4).
    substeps : int
        Steps per interval (>= 1); the report's closed loop uses RK4 with 2 substeps.
    """

    name: str = "rk4"
    substeps: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or self.name not in _TABLEAUS:
            raise InputError(f"unknown integrator {self.name!r}; choose one of {INTEGRATORS}")
        object.__setattr__(self, "substeps", as_count(self.substeps, "substeps"))

    @property
    def order(self) -> int:
        """Order of accuracy of the scheme."""
        return _TABLEAUS[self.name][2]

    @property
    def stages(self) -> int:
        """Model evaluations per substep."""
        return len(_TABLEAUS[self.name][1])

    # -- public, checked -----------------------------------------------------------------
    def step(self, model: ArmModel, x, u, h) -> np.ndarray:
        """State after one interval of length ``h`` [s]; ``x (nx,)`` or ``(N, nx)``.

        ``h`` may be a scalar or one length per interval, shape ``(N,)``.
        """
        x_b, u_b, single = model._check_xu(x, u)
        h_b = self._check_h(h, x_b.shape[0])
        out = self._step(model, x_b, u_b, h_b)
        return out[0] if single else out

    def step_sensitivities(self, model: ArmModel, x, u, h):
        """``(x_next, dx_next/dx, dx_next/du, dx_next/dh)`` for one interval of length ``h``.

        Shapes ``(N, nx)``, ``(N, nx, nx)``, ``(N, nx, nu)``, ``(N, nx)`` (without the leading
        axis for a single state).
        """
        x_b, u_b, single = model._check_xu(x, u)
        h_b = self._check_h(h, x_b.shape[0])
        out = self._step_sens(model, x_b, u_b, h_b)
        return tuple(o[0] for o in out) if single else out

    def simulate(self, model: ArmModel, x0, U, h) -> np.ndarray:
        """Roll out ``x_{k+1} = F(x_k, u_k)`` for inputs ``U (N, nu)``; returns ``(N+1, nx)``."""
        x0_b, _ = as_batch(x0, model.nx, "x0")
        U_b, _ = as_batch(U, model.nu, "U")
        h_b = self._check_h(h, U_b.shape[0])
        X = np.empty((U_b.shape[0] + 1, model.nx))
        X[0] = x0_b[0]
        for k in range(U_b.shape[0]):
            X[k + 1] = self._step(model, X[k : k + 1], U_b[k : k + 1], h_b[k : k + 1])[0]
        return X

    @staticmethod
    def _check_h(h, n: int) -> np.ndarray:
        h_arr = np.asarray(h, dtype=float)
        h_arr = np.full(n, float(h_arr)) if h_arr.ndim == 0 else h_arr.reshape(-1)
        if h_arr.shape != (n,):
            raise InputError(f"h must be a scalar or have shape ({n},), got {np.shape(h)}")
        if not np.all(np.isfinite(h_arr)) or np.any(h_arr <= 0):
            raise InputError(f"interval length h must be positive and finite, got {h_arr.min()}")
        return h_arr

    # -- unchecked, batched (hot path) ------------------------------------------------------
    def _step(self, model: ArmModel, x: np.ndarray, u: np.ndarray, h: np.ndarray) -> np.ndarray:
        a_rows, b, _ = _TABLEAUS[self.name]
        dt = (h / self.substeps)[:, None]
        for _ in range(self.substeps):
            ks = [model._f(x, u)]
            for row in a_rows:
                xi = x + dt * sum(a * k for a, k in zip(row, ks, strict=False) if a != 0.0)
                ks.append(model._f(xi, u))
            x = x + dt * sum(bi * k for bi, k in zip(b, ks, strict=True))
        return x

    def _step_sens(self, model: ArmModel, x: np.ndarray, u: np.ndarray, h: np.ndarray):
        a_rows, b, _ = _TABLEAUS[self.name]
        n, nx, nu = x.shape[0], model.nx, model.nu
        K = self.substeps
        dt = h / K
        dt1, dt3 = dt[:, None], dt[:, None, None]
        eye = np.eye(nx)
        Sx = np.broadcast_to(eye, (n, nx, nx)).copy()  # d x / d x_start
        Su = np.zeros((n, nx, nu))
        Sh = np.zeros((n, nx))  # d x / d h
        for _ in range(K):
            f, A, B = model._f_jac(x, u)
            ks, kx, ku, kt = [f], [A], [B], [np.zeros((n, nx))]  # stage sensitivities
            for row in a_rows:
                terms = [(a, j) for j, a in enumerate(row) if a != 0.0]
                xi = x + dt1 * sum(a * ks[j] for a, j in terms)
                gx = eye + dt3 * sum(a * kx[j] for a, j in terms)
                gu = dt3 * sum(a * ku[j] for a, j in terms)
                gt = sum(a * (ks[j] + dt1 * kt[j]) for a, j in terms)
                f, A, B = model._f_jac(xi, u)
                ks.append(f)
                kx.append(A @ gx)
                ku.append(A @ gu + B)
                kt.append(np.einsum("nij,nj->ni", A, gt))
            incr = sum(bi * k for bi, k in zip(b, ks, strict=True))
            Phi_x = eye + dt3 * sum(bi * k for bi, k in zip(b, kx, strict=True))
            Phi_u = dt3 * sum(bi * k for bi, k in zip(b, ku, strict=True))
            Phi_t = incr + dt1 * sum(bi * k for bi, k in zip(b, kt, strict=True))
            # chain: x_new = Phi(x_old(x0, u, h), u, dt(h)),  ddt/dh = 1/K
            Sh = np.einsum("nij,nj->ni", Phi_x, Sh) + Phi_t / K
            Su = Phi_x @ Su + Phi_u
            Sx = Phi_x @ Sx
            x = x + dt1 * incr
        return x, Sx, Su, Sh


def get_integrator(name: str = "rk4", substeps: int = 1) -> Integrator:
    """The integrator ``name`` (``euler``, ``heun`` or ``rk4``) with ``substeps`` per interval."""
    return Integrator(name=name, substeps=substeps)
