"""Step kernels: the integrator step with its sensitivities over all shooting intervals.

A *step kernel* is what the transcription calls in its hot path (:class:`StepKernel`): for
``n`` intervals with states ``X (n, nx)``, inputs ``U (n, nu)`` and lengths ``h (n,)`` [s]

* ``step(X, U, h)`` returns the end states ``F (n, nx)``;
* ``sensitivities(X, U, h)`` returns ``(F, Fx, Fu, Fh)``, shapes ``(n, nx)``, ``(n, nx, nx)``,
  ``(n, nx, nu)``, ``(n, nx)``: the exact derivatives of the discrete map (see
  :mod:`arm_sqp.dynamics.integrators`) with respect to the start state, the input and the length;
* ``rollout(x0, U, h)`` returns the states ``(n + 1, nx)`` of the step applied in sequence
  from ``x0`` (:meth:`arm_sqp.Integrator.simulate` of the same map).

Both accept ``out=`` (arrays of those shapes, C-contiguous float64) to write into preallocated
memory; without it they return fresh arrays, so a caller may keep results across calls.

Two implementations:

* :class:`InterpretedKernel` -- the model's Python path (Pinocchio calls for an
  :class:`~arm_sqp.Arm`, numpy for the closed form) through :class:`~arm_sqp.Integrator`;
* :class:`~arm_sqp.dynamics.compiled.CompiledKernel` -- generated C of the same step (an
  :class:`~arm_sqp.Arm` only), checked against the interpreted path on every build.

:func:`make_step_kernel` picks one: ``dynamics="compiled"`` (the default of
:class:`~arm_sqp.OCP`) takes the compiled kernel where it can be built and otherwise falls back
to the interpreted one, with a :class:`FallbackWarning` (once per reason and process) and the
reason in the kernel's ``note``; ``dynamics="interpreted"`` never compiles.
"""

from __future__ import annotations

import warnings
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import InputError
from ..model.base import ArmModel
from .integrators import Integrator

DYNAMICS = ("compiled", "interpreted")
"""Values of ``OCP.dynamics`` / ``make_step_kernel(..., dynamics=)``."""


class FallbackWarning(UserWarning):
    """The compiled path was asked for and could not be used (the message says why)."""


@runtime_checkable
class StepKernel(Protocol):
    """Batched integrator step with sensitivities (see the module docstring).

    Attributes
    ----------
    nx, nu : int
        State and input sizes.
    path : str
        ``"compiled"``, ``"pinocchio"`` or ``"closed-form"``: what evaluates the dynamics.
    note : str
        Why this path was taken instead of the one asked for (empty when as asked).
    """

    nx: int
    nu: int
    path: str
    note: str

    def step(self, X: np.ndarray, U: np.ndarray, h: np.ndarray, out=None) -> np.ndarray: ...

    def sensitivities(
        self, X: np.ndarray, U: np.ndarray, h: np.ndarray, out=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...

    def rollout(self, x0: np.ndarray, U: np.ndarray, h: np.ndarray) -> np.ndarray: ...


def model_path(model: ArmModel) -> str:
    """``"closed-form"`` for a :class:`~arm_sqp.LagrangianArm`, else ``"pinocchio"``."""
    return "closed-form" if type(model).__name__ == "LagrangianArm" else "pinocchio"


def check_batch(X, U, h, nx: int, nu: int):
    """``(X, U, h)`` as C-contiguous float arrays of shapes ``(n, nx)``, ``(n, nu)``, ``(n,)``.

    ``h`` may be a scalar.  Shapes are checked (the compiled kernel writes through raw
    pointers); values are not (hot path: the transcription's own iterates).
    """
    X = np.ascontiguousarray(X, dtype=float)
    U = np.ascontiguousarray(U, dtype=float)
    if X.ndim != 2 or X.shape[1] != nx or U.shape != (X.shape[0], nu):
        raise InputError(
            f"step kernel needs X (n, {nx}) and U (n, {nu}), got {X.shape} and {U.shape}"
        )
    h = np.asarray(h, dtype=float)
    h = np.full(X.shape[0], float(h)) if h.ndim == 0 else np.ascontiguousarray(h)
    if h.shape != (X.shape[0],):
        raise InputError(f"step kernel needs h of shape ({X.shape[0]},), got {h.shape}")
    return X, U, h


def output_state(n: int, nx: int, out=None) -> np.ndarray:
    """``(n, nx)`` array to write end states into: ``out`` after a check, else a fresh one."""
    if out is None:
        return np.empty((n, nx))
    if out.shape != (n, nx) or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise InputError(f"out must be a C-contiguous float64 array of shape {(n, nx)}")
    return out


def output_arrays(n: int, nx: int, nu: int, out=None):
    """``(F, Fx, Fu, Fh)`` to write into: ``out`` after a shape check, else fresh arrays."""
    if out is None:
        return np.empty((n, nx)), np.empty((n, nx, nx)), np.empty((n, nx, nu)), np.empty((n, nx))
    shapes = ((n, nx), (n, nx, nx), (n, nx, nu), (n, nx))
    for arr, shape in zip(out, shapes, strict=True):
        if arr.shape != shape or arr.dtype != np.float64 or not arr.flags.c_contiguous:
            raise InputError(f"out arrays must be C-contiguous float64 of shapes {shapes}")
    return tuple(out)


def gravity_rows(kernel, model: ArmModel, Q: np.ndarray) -> np.ndarray:
    """``G(q)`` [Nm] of every row of ``Q (n, nq)``: one call of the kernel's own ``gravity``
    where it has one (the compiled kernel), else the model's, row by row."""
    gravity = getattr(kernel, "gravity", None)
    if gravity is not None:
        return gravity(Q)
    return np.array([model.gravity(q) for q in Q]).reshape(len(Q), model.nq)


class InterpretedKernel:
    """:class:`StepKernel` on the model's own Python path (Pinocchio or closed form)."""

    def __init__(self, model: ArmModel, integrator: Integrator, note: str = "") -> None:
        self.model, self.integrator = model, integrator
        self.nx, self.nu = model.nx, model.nu
        self.path = model_path(model)
        self.note = note

    def step(self, X, U, h, out=None) -> np.ndarray:
        X, U, h = check_batch(X, U, h, self.nx, self.nu)
        F = self.integrator._step(self.model, X, U, h)
        if out is None:
            return F
        out = output_state(X.shape[0], self.nx, out)
        out[...] = F
        return out

    def sensitivities(self, X, U, h, out=None):
        X, U, h = check_batch(X, U, h, self.nx, self.nu)
        res = self.integrator._step_sens(self.model, X, U, h)
        if out is None:
            return res
        outs = output_arrays(X.shape[0], self.nx, self.nu, out)
        for dst, src in zip(outs, res, strict=True):
            dst[...] = src
        return outs

    def rollout(self, x0, U, h) -> np.ndarray:
        return self.integrator.simulate(self.model, x0, U, h)

    def __repr__(self) -> str:
        return f"InterpretedKernel({self.path}, {self.integrator.name} x{self.integrator.substeps})"


_WARNED: set[str] = set()


def _say_once(note: str) -> None:
    if note not in _WARNED:
        _WARNED.add(note)
        warnings.warn(note, FallbackWarning, stacklevel=3)


def make_step_kernel(
    model: ArmModel, integrator: Integrator, dynamics: str = "compiled"
) -> StepKernel:
    """The step kernel for ``model`` and ``integrator``.

    Parameters
    ----------
    model : ArmModel
    integrator : Integrator
    dynamics : {"compiled", "interpreted"}
        ``compiled``: generated C where it is available (an :class:`~arm_sqp.Arm` and a working
        C compiler, and the build agrees with Pinocchio to 1e-10), else the interpreted path
        with a :class:`FallbackWarning` (once per reason) and the reason in ``note``.  A
        closed-form model has no compiled path and is interpreted without a warning.
        ``interpreted``: the model's Python path.
    """
    if dynamics not in DYNAMICS:
        raise InputError(f"unknown dynamics {dynamics!r}; choose one of {DYNAMICS}")
    if dynamics == "interpreted":
        return InterpretedKernel(model, integrator)
    from ..model.arm import Arm

    if not isinstance(model, Arm):
        note = f"no compiled path for the {model_path(model)} model {model.name!r}"
        return InterpretedKernel(model, integrator, note=note)
    from .compiled import CompiledPathError, compiled_kernel

    try:
        kernel = compiled_kernel(model, integrator)
        model.compiled_frames = True  # its frame Jacobians go compiled too (dynamics.frames)
        return kernel
    except CompiledPathError as exc:
        note = f"compiled dynamics unavailable, using Pinocchio (slower): {exc}"
        _say_once(note)
        return InterpretedKernel(model, integrator, note=note)
