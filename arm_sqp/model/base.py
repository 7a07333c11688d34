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

    def gravity_derivative(self, q) -> np.ndarray:
        """``dG/dq`` at ``q``, shape ``(nv, nq)`` [Nm/rad]: the Hessian of the potential
        energy.  Here central differences of :meth:`gravity` (step 1e-6); :class:`Arm` has
        Pinocchio's analytic derivative."""
        q = as_vector(q, self.nq, "q")
        eps = 1e-6
        dG = [
            (self.gravity(q + eps * e) - self.gravity(q - eps * e)) / (2 * eps)
            for e in np.eye(self.nq)
        ]
        return np.column_stack(dG)

    def inverse_dynamics(self, q, v, a) -> np.ndarray:
        """Joint torques ``tau = B(q) a + C(q, dq) dq + G(q)`` [Nm or N] for one state, ``q``
        [rad or m], ``v`` [rad/s or m/s] and ``a`` [rad/s^2 or m/s^2] of shape ``(nq,)``."""
        q = as_vector(q, self.nq, "q")
        return self._inverse_dynamics(q, as_vector(v, self.nv, "v"), as_vector(a, self.nv, "a"))

    def _inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Unchecked :meth:`inverse_dynamics` (a subclass may have one call for it)."""
        return self.gravity(q) + self.coriolis_matrix(q, v) @ v + self.mass_matrix(q) @ a

    def end_effector(self, q) -> np.ndarray:
        """World position [m] of the end effector: ``(3,)`` for ``(nq,)``, ``(N, 3)`` batched
        (:meth:`frame_position` at :attr:`ee_frame`)."""
        return self.frame_position(q)

    # -- frame kinematics (one forward-kinematics helper for the whole package) ---------
    #
    # Frames are named as in the model's URDF (:attr:`frame_names`); ``frame=None`` is the end
    # effector :attr:`ee_frame`; a sequence of names gives every result an extra axis of
    # frames after the node axis.  ``q`` of shape ``(nq,)`` gives results without the node
    # axis, ``(K, nq)`` with it.  Jacobians are those of the frame's origin in world
    # coordinates (Pinocchio's LOCAL_WORLD_ALIGNED translation rows).
    ee_frame: str
    frame_names: tuple[str, ...]

    def frame_position(self, q, frame=None) -> np.ndarray:
        """World position [m] of a frame's origin: ``(3,)`` for q ``(nq,)`` [rad or m],
        ``(K, 3)`` for ``(K, nq)``; ``(..., F, 3)`` for a sequence of F frame names."""
        Q, single = as_batch(q, self.nq, "q")
        ids, one = self.frame_ids(frame)
        return _unbatch(self._frame_terms(Q, ids, 0)[0], single, one)

    def frame_jacobian(self, q, frame=None) -> tuple[np.ndarray, np.ndarray]:
        """``(p, J)``: world position [m] of a frame's origin and its translation Jacobian
        ``dp/dq`` [m/rad or m/m] in world axes, shapes ``(K, 3)`` and ``(K, 3, nq)`` for q
        ``(K, nq)`` (``(3,)``, ``(3, nq)`` for ``(nq,)``; a frame axis after K for a list)."""
        Q, single = as_batch(q, self.nq, "q")
        ids, one = self.frame_ids(frame)
        return tuple(_unbatch(a, single, one) for a in self._frame_terms(Q, ids, 1))

    def frame_velocity_jacobian(self, q, v, frame=None) -> tuple[np.ndarray, ...]:
        """``(pdot, dpdot_dq, dpdot_dv)``: world velocity ``pdot = J(q) v`` [m/s] of a frame's
        origin at joint positions q [rad or m] and velocities v [rad/s or m/s], and its
        derivatives (``dpdot_dv = J``); shapes ``(K, 3)``, ``(K, 3, nq)``, ``(K, 3, nq)``
        for ``(K, nq)`` rows (no K axis for ``(nq,)`` inputs, a frame axis for a list)."""
        Q, single = as_batch(q, self.nq, "q")
        V, v_single = as_batch(v, self.nv, "v")
        if Q.shape[0] != V.shape[0]:
            raise InputError(
                f"q and v must have the same number of rows, got {Q.shape[0]} and {V.shape[0]}"
            )
        ids, one = self.frame_ids(frame)
        out = self._frame_terms(Q, ids, 2, V)
        return tuple(_unbatch(a, single and v_single, one) for a in out)

    def skeleton_points(self, q) -> np.ndarray:
        """What figures draw of the arm at q ``(nq,)`` [rad or m]: the base (world origin), the
        joint origins in tree order and the end effector, shape ``(n_points, 3)`` [m], with
        consecutive coincident points (within 1e-9 m) merged."""
        q = as_vector(q, self.nq, "q")
        points = self._skeleton(q)
        out = [points[0]]
        for p in points[1:]:
            if np.linalg.norm(p - out[-1]) > 1e-9:
                out.append(p)
        return np.array(out)

    def frame_ids(self, frame=None) -> tuple[tuple[int, ...], bool]:
        """Indices into :attr:`frame_names` of ``frame`` (a name, ``None`` for
        :attr:`ee_frame`, or a sequence of names), and whether one name was given.

        Raises InputError naming the frame and listing the model's frames when one is unknown.
        """
        one = frame is None or isinstance(frame, str)
        if not one and not isinstance(frame, (list, tuple, np.ndarray)):
            raise InputError(
                f"frame must be a frame name, None (the end effector) or a list of names, got "
                f"{frame!r:.80}"
            )
        names = [self.ee_frame if frame is None else frame] if one else list(frame)
        lookup = self._frame_lookup()
        ids = []
        for name in names:
            if not isinstance(name, str) or name not in lookup:
                raise InputError(
                    f"{self.name} has no frame {name!r}; frames are {list(self.frame_names)}"
                )
            ids.append(lookup[name])
        if not ids:
            raise InputError("frame must be a name, None (the end effector) or a non-empty list")
        return tuple(ids), one

    def _frame_lookup(self) -> dict[str, int]:
        lookup = self.__dict__.get("_frame_index")
        if lookup is None:
            lookup = {name: i for i, name in enumerate(self.frame_names)}
            object.__setattr__(self, "_frame_index", lookup)  # frozen dataclasses too
        return lookup

    @abstractmethod
    def _frame_terms(self, Q: np.ndarray, ids: tuple[int, ...], order: int, V=None) -> tuple:
        """Unchecked batched frame kinematics of frames ``ids`` at rows ``Q (K, nq)``.

        ``order`` 0: ``(P,)``; 1: ``(P, J)``; 2: ``(pdot, dpdot_dq, J)`` at velocities
        ``V (K, nv)``; ``P (K, F, 3)``, ``J (K, F, 3, nq)`` and so on.
        """

    @abstractmethod
    def _skeleton(self, q: np.ndarray) -> list[np.ndarray]:
        """Base, joint origins and end effector [m] at ``q``, unmerged."""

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


def _unbatch(arr: np.ndarray, single: bool, one: bool) -> np.ndarray:
    """Drop the frame axis (1) when one frame was asked for, the node axis when one q."""
    if one:
        arr = arr[:, 0]
    return arr[0] if single else arr
