"""Reuse of the Riccati factorisation between two polishes of the same indefinite QP.

The SQP's Newton step (:meth:`arm_sqp.sqp.steps.SQPSteps._newton_on_active_set`) polishes the
exact-Hessian QP on an active set; when its full step is rejected, its second-order correction
(:meth:`~arm_sqp.sqp.steps.SQPSteps._newton_correction`) polishes the same QP again with only
the constraint right-hand side moved, mostly from the very active set the first polish ended
on.  The factorisation depends on the Hessian and constraint values and on the active set
only, so the second polish may start from the one the workspace still holds instead of
factorising again (``rc_factor`` is about 60 us of the 100 us such a polish costs on a
free-time two-link problem, N = 100).  :class:`FactorReuse` decides it: the workspace holds
the factorisation of the last successful indefinite polish when no factorisation or interior
point has run since, and the values and the guessed active set are equal to that polish's
(compared entry by entry, a few microseconds).  The solve is then the one a fresh
factorisation would give, bit for bit (``tests/test_iteration_reuse.py``).
"""

from __future__ import annotations

import numpy as np


class FactorReuse:
    """Mixin of :class:`~arm_sqp.qp.riccati.RiccatiSolver` (uses its ``_arrays``)."""

    _kept_factor: tuple | None = None
    _workspace_version: int = 0
    """Counts the calls that change the factorisation in the workspace (see
    :meth:`_workspace_changed`)."""

    def _workspace_changed(self) -> None:
        """Record that the workspace no longer holds the kept factorisation."""
        self._workspace_version += 1

    def _holds_factor(self, P_data, A_data) -> bool:
        """Whether the workspace holds the factorisation of ``(P_data, A_data)`` on the active
        set just guessed (``fix``), from the last successful indefinite polish."""
        kept = self._kept_factor
        return (
            kept is not None
            and kept[0] == self._workspace_version
            and np.array_equal(kept[3], self._arrays["fix"])
            and np.array_equal(kept[1], P_data)
            and np.array_equal(kept[2], A_data)
        )

    def _keep_factor(self, out, P_data, A_data) -> None:
        """After an indefinite polish: keep what its factorisation was made of (or nothing)."""
        self._kept_factor = None
        if out is not None:
            fix = self._arrays["fix"].copy()
            P, A = np.array(P_data, dtype=float), np.array(A_data, dtype=float)
            self._kept_factor = (self._workspace_version, P, A, fix)
