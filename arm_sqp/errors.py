"""One exception hierarchy for arm_sqp.

Every error a user can cause derives from :class:`ArmSQPError`, so that the command-line
interface can turn it into a single line on stderr and a non-zero exit code.
"""

from __future__ import annotations


class ArmSQPError(Exception):
    """Base class of every error arm_sqp raises on purpose."""


class ModelError(ArmSQPError):
    """A robot description cannot be used: missing or malformed URDF, floating base, ..."""


class InputError(ArmSQPError, ValueError):
    """An argument has the wrong shape, a non-finite value, or is out of its range."""


class ProblemError(ArmSQPError, ValueError):
    """An optimal control problem is inconsistent (bounds, start outside them, horizon, ...)."""


class SolverError(ArmSQPError):
    """A QP backend cannot be created or used (unknown name, not installed, ...)."""


class DependencyError(ArmSQPError):
    """An optional dependency is missing; the message says which extra installs it."""


class ModelWarning(UserWarning):
    """A robot description was read in a way worth knowing (e.g. ``effort="0"`` as "no limit")."""
