"""The interface every arm model offers, and the input checks they share.

Two models implement it: :class:`arm_sqp.Arm` (any fixed-base URDF through Pinocchio) and
:class:`arm_sqp.LagrangianArm` (the report's eq. 8 in closed form).  Both describe

    B(q) ddq + C(q, dq) dq + G(q) = tau,        x = [q, dq],   u = tau,

and give the state derivative ``xdot = [dq, ddq]`` with its analytic Jacobians.  The
state-derivative path is batched: ``x`` may be one state ``(nx,)`` or a stack ``(N, nx)``
(every shooting interval is independent), ``u`` likewise ``(nu,)`` or ``(N, nu)``.

Solvers call the unchecked ``_f`` / ``_f_jac`` on 2-D arrays; the public methods check shapes
and finiteness first and raise :class:`arm_sqp.errors.InputError` with the offending value.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..errors import InputError


def as_float_array(value, name: str) -> np.ndarray:
    """``value`` as a float array, or InputError naming ``name``.

    Numbers, sequences of numbers and numpy arrays are accepted; text, mappings, sets, ragged
    nestings and anything numpy cannot read as numbers are refused (numpy would turn ``"1"``
    into 1.0 and a dict into an object array).
    """
    if isinstance(value, (str, bytes, dict, set, frozenset)) or value is None:
        raise InputError(f"{name} must be a number or an array of numbers, got {value!r:.80}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        shown = repr(value)
        shown = shown if len(shown) <= 80 else shown[:77] + "..."
        raise InputError(
            f"{name} must be a number or a rectangular array of numbers (no text, no ragged "
            f"rows), got {shown}"
        ) from None
    return arr


def as_scalar(value, name: str, *, finite: bool = True) -> float:
    """``value`` as one float, or InputError naming ``name`` (no text, no arrays).

    With ``finite=False`` NaN and infinity pass (for callers whose range check reports them).
    """
    if isinstance(value, (bool, np.bool_, str, bytes, dict, set, frozenset)) or value is None:
        raise InputError(f"{name} must be a number, got {value!r:.80}")
    arr = as_float_array(value, name)
    if arr.ndim != 0:
        raise InputError(f"{name} must be one number, got an array of shape {arr.shape}")
    out = float(arr)
    if finite and not np.isfinite(out):
        raise InputError(f"{name} must be finite, got {out}")
    return out


def as_count(value, name: str, minimum: int = 1) -> int:
    """``value`` as an integer ``>= minimum`` (``2.0`` is 2; ``2.5``, text, NaN are refused)."""
    ok = not isinstance(value, (str, bytes, bool, np.bool_))
    if ok:
        try:
            ok = int(value) == value and int(value) >= minimum
        except (TypeError, ValueError, OverflowError):  # NaN, inf, None, arrays
            ok = False
    if not ok:
        what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise InputError(f"{name} must be {what}, got {value!r}")
    return int(value)


def as_vector(value, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``size`` or raise InputError."""
    arr = as_float_array(value, name)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def as_batch(value, size: int, name: str) -> tuple[np.ndarray, bool]:
    """Return ``(array of shape (N, size), was_1d)`` after checking shape and finiteness."""
    arr = as_float_array(value, name)
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != size:
        raise InputError(
            f"{name} must have shape ({size},) or (N, {size}), got shape {np.shape(value)}"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name} has a non-finite entry at index {tuple(bad.tolist())}")
    return arr, single


class ArmModel(ABC):
    """Joint-space rigid-body dynamics of a fixed-base arm with ``nq == nv`` joints.

    Attributes set by subclasses: ``nq``, ``joint_names``, ``position_lower``,
    ``position_upper`` [rad or m], ``velocity_limit`` [rad/s or m/s], ``effort_limit``
    [Nm or N] (``inf`` where unlimited) and ``name``.
    """

    nq: int
    name: str
    joint_names: tuple[str, ...]
    position_lower: np.ndarray
    position_upper: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray

    @property
    def nv(self) -> int:
        """Number of joint velocities (equal to ``nq``: only 1-DoF joints are supported)."""
        return self.nq

    @property
    def nx(self) -> int:
        """State dimension ``nq + nv``."""
        return 2 * self.nq

    @property
    def nu(self) -> int:
        """Input dimension: one torque (or force) per joint."""
        return self.nq

    # -- joint-space terms --------------------------------------------------------------
    @abstractmethod
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix B(q), shape ``(nv, nv)``, in [kg m^2]."""

    @abstractmethod
    def coriolis_matrix(self, q, v) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, dq), shape ``(nv, nv)``, with ``dB/dt - 2C`` skew."""

    @abstractmethod
    def gravity(self, q) -> np.ndarray:
        """Generalised gravity G(q), shape ``(nv,)``, in [Nm]."""

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """Joint torques ``tau = B(q) a + C(q, dq) dq + G(q)`` [Nm or N] for one state, ``q``
        [rad or m], ``v`` [rad/s or m/s] and ``a`` [rad/s^2 or m/s^2] of shape ``(nq,)``."""
        q = as_vector(q, self.nq, "q")
        return self._inverse_dynamics(q, as_vector(v, self.nv, "v"), as_vector(a, self.nv, "a"))

    def _inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Unchecked :meth:`inverse_dynamics` (a subclass may have one call for it)."""
        return self.gravity(q) + self.coriolis_matrix(q, v) @ v + self.mass_matrix(q) @ a

    @abstractmethod
    def end_effector(self, q) -> np.ndarray:
        """World position [m] of the end effector: ``(3,)`` for ``(nq,)``, ``(N, 3)`` batched."""

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        """Joint accelerations ``ddq = B^-1 (tau - C dq - G)`` [rad/s^2], batched like q."""
        q_b, single = as_batch(q, self.nq, "q")
        v_b, _ = as_batch(v, self.nv, "v")
        tau_b, _ = as_batch(tau, self.nu, "tau")
        x = np.hstack(np.broadcast_arrays(q_b, v_b))
        tau_b = np.broadcast_to(tau_b, (x.shape[0], self.nu))
        ddq = self._f(x, np.ascontiguousarray(tau_b))[:, self.nq :]
        return ddq[0] if single else ddq

    def energy(self, x) -> np.ndarray:
        """Total mechanical energy ``0.5 dq' B dq + potential`` [J] of state(s) ``x``."""
        x_b, single = as_batch(x, self.nx, "x")
        out = np.array([self._energy(xi[: self.nq], xi[self.nq :]) for xi in x_b])
        return out[0] if single else out

    @abstractmethod
    def _energy(self, q: np.ndarray, v: np.ndarray) -> float: ...

    # -- state-space path (batched) -----------------------------------------------------
    def dynamics(self, x, u) -> np.ndarray:
        """State derivative ``xdot = [dq, ddq]`` for ``x`` of shape ``(nx,)`` or ``(N, nx)``."""
        x_b, u_b, single = self._check_xu(x, u)
        f = self._f(x_b, u_b)
        return f[0] if single else f

    def dynamics_jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(xdot, dxdot/dx, dxdot/du)``: shapes ``(N, nx)``, ``(N, nx, nx)``, ``(N, nx, nu)``.

        One-dimensional inputs give results without the leading batch axis.
        """
        x_b, u_b, single = self._check_xu(x, u)
        f, A, B = self._f_jac(x_b, u_b)
        if single:
            return f[0], A[0], B[0]
        return f, A, B

    def _check_xu(self, x, u) -> tuple[np.ndarray, np.ndarray, bool]:
        x_b, single = as_batch(x, self.nx, "x")
        u_b, u_single = as_batch(u, self.nu, "u")
        if u_b.shape[0] != x_b.shape[0]:
            if u_single:
                u_b = np.repeat(u_b, x_b.shape[0], axis=0)
            else:
                raise InputError(
                    f"x and u must have the same number of rows, got {x_b.shape[0]} and "
                    f"{u_b.shape[0]}"
                )
        return x_b, u_b, single and u_single

    @abstractmethod
    def _f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Unchecked batched state derivative, ``x (N, nx)``, ``u (N, nu)`` -> ``(N, nx)``."""

    @abstractmethod
    def _f_jac(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unchecked batched state derivative and its Jacobians."""
