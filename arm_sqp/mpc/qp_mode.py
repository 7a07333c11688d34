"""How the RTI controller's QPs are solved: ``RTIOptions.qp_mode``.

* ``"polish"`` (default): the warm start's active set is polished first (the compiled Riccati
  recursion where the QP has a stage layout, else a band LU), and the RTI feedback mostly ends
  with one back-substitution on the active set factorised at the preparation; the backend's
  own solver (OSQP's ADMM) runs only where that fails.  On the report's loop OSQP then runs
  no ADMM iteration at all.
* ``"backend"``: the backend (``qp_solver``, OSQP by default) solves every QP itself,
  warm-started from the previous solution and multipliers, with no polish of ours
  (``refine=False``: no Riccati, no band LU, no prepared factorisation).  This is the design
  as specified, "solved with OSQP in RTI style", to compare against.

With OSQP, ``"backend"`` keeps OSQP's own solution polishing for the first plan's SQP solve
only (to convergence, once, before the loop): its termination (primal residual 1e-9) needs more
than ADMM's accuracy (``eps_abs = 1e-6``); with plain ADMM its line search failed on the report's
loop.  Then the same OSQP object (its step size and factorisation kept) solves every per-sample
QP by plain ADMM (``polishing`` off, OSQP's default), and no second solver is asked
(``fallback_solver=""``); a QP that ADMM does not solve falls back to the previous plan, as in
the default mode.  The SQP's elastic QPs (an infeasible subproblem of the
first solve) stay with their own solver (:mod:`arm_sqp.sqp.elastic`).  ``qp_settings`` override
all of these (``{"polishing": True}`` polishes every QP in OSQP).
"""

from __future__ import annotations

from ..qp.registry import DEFAULT_BACKEND

QP_MODES = ("polish", "backend")
"""The choices of ``RTIOptions.qp_mode`` (see the module doc)."""


def backend_settings(qp_mode: str, qp_solver: str, qp_settings: dict, initial: bool) -> dict:
    """The QP backend's settings in ``qp_mode``: those of the first plan's SQP solve
    (``initial``) or those of the per-sample QPs.  ``qp_settings`` (the caller's) win."""
    if qp_mode == "polish":
        return dict(qp_settings)
    out: dict = {"refine": False}
    if qp_solver == DEFAULT_BACKEND:  # OSQP
        out.update(polishing=initial, fallback_solver="")
    return out | dict(qp_settings)


__all__ = ["QP_MODES", "backend_settings"]
